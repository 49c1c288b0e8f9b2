//! Progress of a run: a bar on a terminal, plain lines otherwise, nothing with `quiet`.

use std::io::IsTerminal;

use crate::run::RunState;

/// Progress: a bar on a terminal, plain lines otherwise, nothing with `quiet`.
pub struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    every: u32,
    label: String,
}

impl Progress {
    pub fn new(label: String, generations: usize, quiet: bool) -> Self {
        let bar = (!quiet && std::io::stderr().is_terminal()).then(|| {
            let bar = indicatif::ProgressBar::new(generations as u64);
            let style = indicatif::ProgressStyle::with_template("{prefix:>12} [{bar:30}] gen {pos}/{len} {msg}")
                .expect("valid template")
                .progress_chars("=> ");
            bar.set_style(style);
            bar.set_prefix(label.clone());
            bar
        });
        Self { bar, quiet, every: (generations / 10).max(1) as u32, label }
    }

    pub fn update(&self, state: &RunState, workers: Option<usize>, generations: usize) {
        let row = state.history.last().expect("a generation was recorded");
        let rate = row.evaluations as f64 / row.elapsed_s.max(1e-9);
        let workers = workers.map_or(String::new(), |w| format!(" | workers {w}"));
        let msg = format!(
            "| evals {} | {:.0} evals/s | hv {:.5} | feasible {}{workers}",
            row.evaluations, rate, row.hypervolume, row.n_feasible
        );
        if let Some(bar) = &self.bar {
            bar.set_position(row.generation as u64);
            bar.set_message(msg);
        } else if !self.quiet
            && (row.generation.is_multiple_of(self.every)
                || row.generation == 1
                || row.generation as usize == generations)
        {
            eprintln!("{}: gen {:>5}/{generations} {msg}", self.label, row.generation);
        }
    }

    pub fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}
