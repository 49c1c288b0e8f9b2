//! A study: the jobs of [`crate::jobs`] run one after the other, each the run loop of
//! [`crate::run`] with progress, the status key, checkpoints and a stop flag set by the caller
//! (the binary sets it on Ctrl-C); then the report of [`crate::report`] from the files written.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use common::problems::Problem;
use common::problems::external::ModelSource;

use crate::bus::ProblemShape;
use crate::checkpoint::{self, Checkpoint};
use crate::config::RunConfig;
use crate::files::write_atomically;
use crate::jobs::jobs;
use crate::live::messages::StatusMessage;
use crate::live::{FrontContext, FrontPublisher, evaluation_budget};
use crate::progress::Progress;
use crate::report::{files::write_results, write_report};
use crate::run::{HistoryRow, RunState, optimise_from};
use crate::tap::Tap;
use crate::transport::make_evaluator;

/// How a study ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StudyEnd {
    Finished,
    /// `stop` was set: the generation under way was finished and the current fronts and report
    /// written.
    Stopped,
}

/// A fresh study id from the OS's randomness (see [`crate::live::valid_study_id`]).
fn new_study_id() -> String {
    let mut rng: rand_chacha::ChaCha20Rng = rand::make_rng();
    format!("{:016x}{:016x}", rand::Rng::next_u64(&mut rng), rand::Rng::next_u64(&mut rng))
}

/// What the caller of a study hands it besides the configuration.
pub struct StudyHooks<'a> {
    /// Set (on Ctrl-C, say) to stop after the generation under way.
    pub stop: &'a AtomicBool,
    /// No progress output.
    pub quiet: bool,
    /// The feed of a dashboard in this process that shows the study's runs, if any.
    pub tap: Option<Tap>,
    /// Told each job's label and history row after every generation (the Python package's progress).
    pub observer: Option<GenerationObserver<'a>>,
}

/// Told a job's label and its history row after every generation.
pub type GenerationObserver<'a> = &'a dyn Fn(&str, &HistoryRow);

/// Runs (or resumes) a study and writes everything into the output directory, stopping after the
/// generation under way once `hooks.stop` is set.
pub fn run_study(config: &RunConfig, resume: Option<Checkpoint>, hooks: &StudyHooks) -> Result<StudyEnd> {
    run_study_with(config, resume, hooks, None)
}

/// As [`run_study`], with the models of external problems taken from `models` (a Python function,
/// say) instead of `--model`, when given.
pub fn run_study_with(
    config: &RunConfig,
    resume: Option<Checkpoint>,
    hooks: &StudyHooks,
    models: Option<&dyn ModelSource>,
) -> Result<StudyEnd> {
    let (stop, quiet) = (hooks.stop, hooks.quiet);
    let jobs = jobs(config)?;
    let out = &config.output.dir;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    // The effective configuration (and so the seed) next to the results: any run can be repeated.
    write_atomically(&out.join("config.toml"), toml::to_string(config)?.as_bytes())?;
    let (first_job, mut resumed) = match resume {
        Some(c) => (c.job, Some(c.state)),
        None => (0, None),
    };
    let generations = config.optimizer.generations;
    // Names this study's runs for live viewers, who show its kinds together (it steers nothing).
    let study = new_study_id();
    for (j, job) in jobs.iter().enumerate().skip(first_job) {
        let problem: Arc<dyn Problem> = Arc::from(crate::models::build_from(config, &job.spec, models)?);
        let state = match resumed.take() {
            Some(s) => s,
            None => RunState::new(problem.as_ref(), config.optimizer.clone())?,
        };
        let shape = ProblemShape {
            n_vars: problem.variable_names().len(),
            n_objectives: problem.objective_names().len(),
            n_constraints: problem.constraint_names().len(),
        };
        let mut evaluator = make_evaluator(config, problem.clone(), &job.spec, shape, hooks.tap.clone())?;
        if !quiet {
            eprintln!(
                "run: {} | pop {} | {} generations | seed {} | {}",
                problem.id(),
                config.optimizer.pop_size,
                generations,
                config.optimizer.seed,
                evaluator.describe()
            );
        }
        let progress = Progress::new(job.label(&problem.id()), generations, quiet);
        let started = Instant::now();
        let mut front = FrontPublisher::new(FrontContext::new(problem.as_ref(), job.kind.map(|_| config.output.pick)));
        let outcome = optimise_from(state, evaluator.as_mut(), &mut |s, ev| {
            progress.update(s, ev.workers(), generations);
            let row = s.history.last().expect("a generation was recorded");
            if let Some(observe) = hooks.observer {
                observe(&job.label(&problem.id()), row);
            }
            let status = StatusMessage {
                problem: problem.id(),
                generation: u64::from(row.generation),
                generations: generations as u64,
                evaluations: row.evaluations,
                evaluations_per_s: row.evaluations as f64 / row.elapsed_s.max(1e-9),
                hypervolume: row.hypervolume,
                n_feasible: row.n_feasible as u64,
                workers: ev.workers().map(|w| w as u64),
                elapsed_s: row.elapsed_s,
                finished: s.optimizer.is_finished(),
                // The bus adds these three: its watchdog, its counters, its sequence.
                stalled: false,
                study: Some(study.clone()),
                job: Some(j as u64),
                jobs: Some(jobs.len() as u64),
                label: Some(job.label(&problem.id())),
                evaluation_budget: Some(evaluation_budget(&config.optimizer)),
                failed: Some(s.optimizer.failures().values().sum::<u64>()),
                seq: None,
                bus: None,
            };
            ev.publish_status(&serde_json::to_value(&status).expect("a status is JSON"));
            let last = s.optimizer.is_finished() || stop.load(Ordering::SeqCst);
            front.after_generation(started.elapsed().as_secs_f64(), s, last, &mut |f| ev.publish_front(f));
            if let Some(dir) = &config.output.checkpoint {
                checkpoint::save(dir, config, j, s)?;
            }
            Ok(!stop.load(Ordering::SeqCst))
        })?;
        progress.finish();
        write_results(&job.out_dir, problem.as_ref(), &outcome)?;
        if !quiet {
            let failed: u64 = outcome.optimizer.failures().values().sum();
            eprintln!(
                "{}: {} designs on the front, {} evaluations ({failed} failed) in {:.2} s; results in {}",
                problem.id(),
                outcome.optimizer.front().len(),
                outcome.optimizer.evaluations(),
                started.elapsed().as_secs_f64(),
                job.out_dir.display()
            );
        }
        if outcome.stopped {
            write_report(config, &jobs[..=j])?;
            eprintln!(
                "stopped at generation {}: wrote the current front and report into {}{}",
                outcome.optimizer.generation(),
                out.display(),
                config
                    .output
                    .checkpoint
                    .as_ref()
                    .map_or(String::new(), |d| format!("; continue with `coordinator resume {}`", d.display()))
            );
            return Ok(StudyEnd::Stopped);
        }
        if let Some(dir) = &config.output.checkpoint
            && let Some(next) = jobs.get(j + 1)
        {
            let next_problem = crate::models::build_from(config, &next.spec, models)?;
            checkpoint::save(dir, config, j + 1, &RunState::new(next_problem.as_ref(), config.optimizer.clone())?)?;
        }
    }
    write_report(config, &jobs)?;
    Ok(StudyEnd::Finished)
}
