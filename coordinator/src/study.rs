//! A study: one optimisation per suspension kind (or one benchmark), then the chosen designs,
//! their time responses, plots and `report.md`. Progress, checkpoints and Ctrl-C live here.
//!
//! The report is built from the files the runs wrote (`front.json`, `history.csv`), so a resumed
//! study reports exactly like an uninterrupted one.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde_json::{Value, json};

use common::design::{DesignSpace, SuspensionKind};
use common::model::N_STATE;
use common::problems::{Benchmark, ProblemSpec, SuspensionSpec};
use common::simulate::{Trace, channel, simulate_traced};

use crate::bus::{DispatchSettings, ProblemShape, ZenohEvaluator, new_run_id};
use crate::checkpoint::{self, Checkpoint};
use crate::config::{Pick, RunConfig};
use crate::evaluator::{Evaluator, InProcessEvaluator};
use crate::plots::{self, Chart, Series};
use crate::run::{RunState, optimise_from, write_atomically, write_results, write_trace};

/// One optimisation of a study.
pub struct Job {
    pub kind: Option<SuspensionKind>,
    /// Scored over the robust roads too.
    pub robust: bool,
    pub out_dir: PathBuf,
    pub spec: ProblemSpec,
}

/// The problem of one job, as data workers can rebuild.
pub fn problem_spec(config: &RunConfig, kind: Option<SuspensionKind>, robust: bool) -> Result<ProblemSpec> {
    let name = config.problem.name.as_str();
    if Benchmark::from_name(name).is_some() {
        return Ok(ProblemSpec::Benchmark(name.to_string()));
    }
    match (name, kind) {
        ("suspension", Some(kind)) => Ok(ProblemSpec::Suspension(Box::new(SuspensionSpec {
            kind,
            scenario: config.scenario()?,
            design_space: config.design_space.clone(),
            objectives: config.objectives.objectives.clone(),
            constraints: config.objectives.constraints.clone(),
            robust: match (robust, config.robust.aggregate) {
                (true, Some(aggregate)) => Some(common::problems::Robust {
                    roads: config.robust.roads.iter().map(|r| config.named_road(r)).collect::<Result<_>>()?,
                    aggregate,
                }),
                _ => None,
            },
        }))),
        ("diagnostic", _) => Ok(ProblemSpec::Diagnostic(config.diagnostic.clone())),
        _ => bail!(
            "unknown problem `{name}` (expected zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension or diagnostic)"
        ),
    }
}

/// The jobs of a study: three kinds for `--suspension all`, else one; with robust design on,
/// each kind twice (on its road, and robust over more roads, into `<kind>-robust`).
pub fn jobs(config: &RunConfig) -> Result<Vec<Job>> {
    let out = &config.output.dir;
    if config.problem.name != "suspension" {
        return Ok(vec![Job {
            kind: None,
            robust: false,
            out_dir: out.clone(),
            spec: problem_spec(config, None, false)?,
        }]);
    }
    let kinds: Vec<SuspensionKind> = match config.problem.suspension.as_str() {
        "all" => SuspensionKind::ALL.to_vec(),
        one => vec![one.parse().map_err(anyhow::Error::msg)?],
    };
    let robust = config.robust.aggregate.is_some();
    let several = kinds.len() > 1 || robust;
    let mut jobs = Vec::new();
    for k in kinds {
        let out_dir = if several { out.join(k.name()) } else { out.clone() };
        jobs.push(Job { kind: Some(k), robust: false, out_dir, spec: problem_spec(config, Some(k), false)? });
        if robust {
            let out_dir = out.join(format!("{}-robust", k.name()));
            jobs.push(Job { kind: Some(k), robust: true, out_dir, spec: problem_spec(config, Some(k), true)? });
        }
    }
    Ok(jobs)
}

/// The evaluator the configuration asks for: direct threads, or the bus (in-process worker
/// when neither `connect` nor `listen` is given).
fn make_evaluator(config: &RunConfig, spec: &ProblemSpec, shape: ProblemShape) -> Result<Box<dyn Evaluator>> {
    let t = &config.transport;
    if t.direct {
        return Ok(Box::new(InProcessEvaluator::new(t.threads)));
    }
    let bus = worker::bus::BusArgs {
        connect: t.connect.clone(),
        listen: t.listen.clone(),
        zenoh_config: t.zenoh_config.clone(),
        scout: t.scout,
    };
    let runtime = Arc::new(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?);
    let session = runtime.block_on(bus.open())?;
    let run = new_run_id();
    let settings = DispatchSettings {
        lease_floor: std::time::Duration::from_millis(t.lease_floor_ms),
        stall_timeout: t.stall_timeout_s.map(std::time::Duration::from_secs_f64),
        max_workers: t.max_workers,
        client_of_router: !t.connect.is_empty(),
        ..DispatchSettings::default()
    };
    let evaluator =
        ZenohEvaluator::start(runtime.clone(), session.clone(), run.clone(), spec.clone(), shape, settings)?;
    if bus.is_local() {
        // The in-process mode: a worker loop on the same session, the same code path as a remote one.
        let options = worker::WorkerOptions {
            threads: t.threads,
            once: true,
            run: Some(run),
            allow_aborting_problems: true,
            ..Default::default()
        };
        runtime.spawn(async move {
            if let Err(e) = worker::serve(session, options, std::future::pending::<()>()).await {
                tracing::error!("in-process worker: {e:#}");
            }
        });
    }
    Ok(Box::new(evaluator))
}

/// Set on Ctrl-C; a second Ctrl-C exits at once.
fn stop_flag() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        rt.block_on(async {
            loop {
                if tokio::signal::ctrl_c().await.is_err() {
                    return;
                }
                if f.swap(true, Ordering::SeqCst) {
                    eprintln!("second interrupt: exiting without writing results");
                    std::process::exit(130);
                }
                eprintln!("interrupt: finishing this generation, then writing the current front and report");
            }
        });
    });
    flag
}

/// Progress: a bar on a terminal, plain lines otherwise, nothing with `quiet`.
struct Progress {
    bar: Option<indicatif::ProgressBar>,
    quiet: bool,
    every: u32,
    label: String,
}

impl Progress {
    fn new(label: String, generations: usize, quiet: bool) -> Self {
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

    fn update(&self, state: &RunState, workers: Option<usize>, generations: usize) {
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

    fn finish(&self) {
        if let Some(bar) = &self.bar {
            bar.finish();
        }
    }
}

/// Runs (or resumes) a study and writes everything into the output directory.
/// Returns true when it was stopped early by Ctrl-C.
pub fn run_study(config: &RunConfig, resume: Option<Checkpoint>, quiet: bool) -> Result<bool> {
    config.optimizer.validate().map_err(anyhow::Error::msg)?;
    let jobs = jobs(config)?;
    let out = &config.output.dir;
    std::fs::create_dir_all(out).with_context(|| format!("cannot create output directory {}", out.display()))?;
    // The effective configuration (and so the seed) next to the results: any run can be repeated.
    write_atomically(&out.join("config.toml"), toml::to_string(config)?.as_bytes())?;
    let stop = stop_flag();
    let (first_job, mut resumed) = match resume {
        Some(c) => (c.job, Some(c.state)),
        None => (0, None),
    };
    let generations = config.optimizer.generations;
    for (j, job) in jobs.iter().enumerate().skip(first_job) {
        let problem = job.spec.build().map_err(anyhow::Error::msg)?;
        let state = match resumed.take() {
            Some(s) => s,
            None => RunState::new(problem.as_ref(), config.optimizer.clone())?,
        };
        let shape = ProblemShape {
            n_vars: problem.variable_names().len(),
            n_objectives: problem.objective_names().len(),
            n_constraints: problem.constraint_names().len(),
        };
        let mut evaluator = make_evaluator(config, &job.spec, shape)?;
        let label = job.kind.map_or(problem.id(), |k| if job.robust { format!("{k} robust") } else { k.to_string() });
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
        let progress = Progress::new(label, generations, quiet);
        let started = Instant::now();
        let outcome = optimise_from(problem.as_ref(), state, evaluator.as_mut(), &mut |s, ev| {
            progress.update(s, ev.workers(), generations);
            let row = s.history.last().expect("a generation was recorded");
            ev.publish_status(&json!({
                "problem": problem.id(),
                "generation": row.generation,
                "generations": generations,
                "evaluations": row.evaluations,
                "evaluations_per_s": row.evaluations as f64 / row.elapsed_s.max(1e-9),
                "hypervolume": row.hypervolume,
                "n_feasible": row.n_feasible,
                "workers": ev.workers(),
                "elapsed_s": row.elapsed_s,
                "finished": s.optimizer.is_finished(),
            }));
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
            return Ok(true);
        }
        if let Some(dir) = &config.output.checkpoint
            && let Some(next) = jobs.get(j + 1)
        {
            let next_problem = next.spec.build().map_err(anyhow::Error::msg)?;
            checkpoint::save(dir, config, j + 1, &RunState::new(next_problem.as_ref(), config.optimizer.clone())?)?;
        }
    }
    write_report(config, &jobs)?;
    Ok(false)
}

/// A front read back from `front.json`: (variables, objectives, constraints) per design.
struct StoredFront {
    variables: Vec<String>,
    designs: Vec<(Vec<f64>, Vec<f64>, Vec<f64>)>,
}

fn load_front(dir: &Path) -> Result<StoredFront> {
    let path = dir.join("front.json");
    let doc: Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("cannot read {}", path.display()))?,
    )?;
    let names = |key: &str| -> Vec<String> {
        doc[key].as_array().map(|a| a.iter().filter_map(|v| v.as_str().map(String::from)).collect()).unwrap_or_default()
    };
    let (vars, objs, cons) = (names("variables"), names("objectives"), names("constraints"));
    let values = |d: &Value, group: &str, keys: &[String]| -> Vec<f64> {
        keys.iter().map(|k| d[group][k].as_f64().unwrap_or(f64::NAN)).collect()
    };
    let designs = doc["front"]
        .as_array()
        .map(|a| {
            a.iter()
                .map(|d| {
                    (values(d, "variables", &vars), values(d, "objectives", &objs), values(d, "constraints", &cons))
                })
                .collect()
        })
        .unwrap_or_default();
    Ok(StoredFront { variables: vars, designs })
}

fn load_history(dir: &Path) -> Result<Vec<(f64, f64)>> {
    let text = std::fs::read_to_string(dir.join("history.csv"))?;
    Ok(text
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<f64> = l.split(',').filter_map(|v| v.parse().ok()).collect();
            (f.len() >= 3).then(|| (f[1], f[2]))
        })
        .collect())
}

/// Index of the chosen design among objective vectors (first two objectives).
pub fn pick(objectives: &[Vec<f64>], how: Pick) -> Option<usize> {
    if objectives.is_empty() {
        return None;
    }
    let by = |k: usize| (0..objectives.len()).min_by(|&a, &b| objectives[a][k].total_cmp(&objectives[b][k]));
    match how {
        Pick::MinSeat => by(0),
        Pick::MinRoll => by(1),
        Pick::Knee => {
            let (a, b) = (by(0)?, by(1)?);
            let span = |k: usize| {
                let lo = objectives.iter().map(|o| o[k]).fold(f64::INFINITY, f64::min);
                let hi = objectives.iter().map(|o| o[k]).fold(f64::NEG_INFINITY, f64::max);
                (lo, if hi > lo { hi - lo } else { 1.0 })
            };
            let ((l0, s0), (l1, s1)) = (span(0), span(1));
            let norm = |o: &Vec<f64>| ((o[0] - l0) / s0, (o[1] - l1) / s1);
            let (pa, pb) = (norm(&objectives[a]), norm(&objectives[b]));
            let (dx, dy) = (pb.0 - pa.0, pb.1 - pa.1);
            let length = (dx * dx + dy * dy).sqrt();
            if length == 0.0 {
                return Some(a);
            }
            // Distance from the line through the two extremes, in normalised objectives.
            (0..objectives.len()).max_by(|&i, &k| {
                let d = |i: usize| {
                    let p = norm(&objectives[i]);
                    ((p.0 - pa.0) * dy - (p.1 - pa.1) * dx).abs() / length
                };
                d(i).total_cmp(&d(k)).then(k.cmp(&i))
            })
        }
    }
}

/// The paper's reported peaks (passive, active, semi-active) and stated reductions.
const PAPER_SEAT: [f64; 3] = [3.06, 1.08, 1.2];
const PAPER_ROLL: [f64; 3] = [0.13, 0.06, 0.05];
const PAPER_SEAT_REDUCTION: [&str; 3] = ["-", "65 %", "61 %"];
const PAPER_ROLL_REDUCTION: [&str; 3] = ["-", "52 %", "55 %"];

struct Chosen {
    kind: SuspensionKind,
    robust: bool,
    x: Vec<f64>,
    /// Names of the objectives, in order.
    objective_names: Vec<String>,
    /// Every front member's objectives.
    front_objectives: Vec<Vec<f64>>,
    objectives: Vec<f64>,
    variables: Vec<(String, f64)>,
    constraints: Vec<f64>,
    trace: Trace,
    front: Vec<(f64, f64)>,
    front_size: usize,
}

/// Writes the chosen designs, their responses, the plots and `report.md` from the files of `jobs`.
pub fn write_report(config: &RunConfig, jobs: &[Job]) -> Result<()> {
    let out = &config.output.dir;
    let mut hv_series = Vec::new();
    let mut chosen: Vec<Chosen> = Vec::new();
    for job in jobs {
        let Ok(front) = load_front(&job.out_dir) else { continue };
        let label = job.kind.map_or(config.problem.name.clone(), |k| k.name().to_string());
        hv_series.push(Series { label: label.clone(), points: load_history(&job.out_dir).unwrap_or_default() });
        let objectives: Vec<Vec<f64>> = front.designs.iter().map(|d| d.1.clone()).collect();
        let points: Vec<(f64, f64)> = objectives.iter().filter(|o| o.len() >= 2).map(|o| (o[0], o[1])).collect();
        let Some(kind) = job.kind else {
            if config.output.plots {
                let series = [Series { label, points }];
                let chart =
                    Chart { title: "Final front", x_label: "f1", y_label: "f2", series: &series, scatter: true };
                plots::save(&out.join("front"), &[chart], 1)?;
            }
            continue;
        };
        let Some(i) = pick(&objectives, config.output.pick) else { continue };
        let (x, f, g) = front.designs[i].clone();
        let space = DesignSpace::new(kind, &config.design_space)?;
        let prepared = config.scenario()?.prepare().map_err(anyhow::Error::msg)?;
        let (response, trace) = simulate_traced(&prepared, kind, &space.decode(&x), &[0.0; N_STATE]);
        write_trace(&job.out_dir.join("response.csv"), &trace)?;
        let report =
            crate::cli::simulate::report_json(&response, &config.objectives.objectives, &config.objectives.constraints);
        let chosen_doc = json!({
            "pick": config.output.pick,
            "variables": front.variables.iter().cloned().zip(x.iter().map(|v| json!(v))).collect::<serde_json::Map<String, Value>>(),
            "objectives": report["objectives"], "constraints": report["constraints"], "metrics": report["metrics"],
        });
        write_atomically(&job.out_dir.join("chosen.json"), serde_json::to_string_pretty(&chosen_doc)?.as_bytes())?;
        chosen.push(Chosen {
            kind,
            robust: job.robust,
            x: x.clone(),
            objective_names: config.objectives.objectives.iter().map(|m| m.name().to_string()).collect(),
            front_objectives: objectives.clone(),
            objectives: f,
            variables: front.variables.iter().cloned().zip(x.iter().copied()).collect(),
            constraints: g,
            trace,
            front: points,
            front_size: front.designs.len(),
        });
    }
    let (robust, chosen): (Vec<Chosen>, Vec<Chosen>) = chosen.into_iter().partition(|c| c.robust);
    if config.output.plots {
        let hv = Chart {
            title: "Hypervolume of the front",
            x_label: "evaluations",
            y_label: "hypervolume (normalised)",
            series: &hv_series,
            scatter: false,
        };
        plots::save(&out.join("hypervolume"), &[hv], 1)?;
        if !chosen.is_empty() {
            write_suspension_plots(out, &chosen)?;
        }
    }
    if !chosen.is_empty() {
        let mut report = suspension_report(config, &chosen);
        if !robust.is_empty() {
            report.push_str(&robust_section(config, &chosen, &robust)?);
        }
        write_atomically(&out.join("report.md"), report.as_bytes())?;
    }
    Ok(())
}

/// The report's comparison of each kind's paper optimum with its robust optimum on roads
/// neither was tuned on.
fn robust_section(config: &RunConfig, chosen: &[Chosen], robust: &[Chosen]) -> Result<String> {
    use std::fmt::Write;
    let mut r = String::new();
    let names: Vec<String> = config.objectives.objectives.iter().map(|m| m.name().to_string()).collect();
    let _ = writeln!(r, "\n## Robust designs on roads neither was tuned on\n");
    let aggregate = match config.robust.aggregate {
        Some(common::problems::Aggregate::Mean) => "mean",
        _ => "worst case",
    };
    let _ = writeln!(
        r,
        "Each kind was also optimised over its road plus {} ({aggregate} of each objective over the roads; constraints on every road). Both chosen designs are scored here on {}.\n",
        config.robust.roads.join(", "),
        config.robust.held_out.join(", ")
    );
    let header: String = names.iter().map(|n| format!(" paper's design: {n} | robust design: {n} |")).collect();
    let _ = writeln!(r, "| suspension | road |{header}");
    let _ = writeln!(r, "|---|---|{}", "---|---|".repeat(names.len()));
    for paper in chosen {
        let Some(rob) = robust.iter().find(|c| c.kind == paper.kind) else { continue };
        let mut worst = [vec![f64::NEG_INFINITY; names.len()], vec![f64::NEG_INFINITY; names.len()]];
        for road in &config.robust.held_out {
            let mut cfg = config.clone();
            cfg.road.name = road.clone();
            let problem = problem_spec(&cfg, Some(paper.kind), false)?.build().map_err(anyhow::Error::msg)?;
            let scores = problem.evaluate_batch(&[paper.x.clone(), rob.x.clone()]);
            let mut row = format!("| {} | {road} |", paper.kind);
            let values: Vec<Vec<f64>> = scores
                .iter()
                .map(|s| s.as_ref().map(|s| s.objectives.clone()).unwrap_or(vec![f64::NAN; names.len()]))
                .collect();
            for k in 0..names.len() {
                let _ = write!(row, " {:.4} | {:.4} |", values[0][k], values[1][k]);
                for d in 0..2 {
                    worst[d][k] = worst[d][k].max(values[d][k]);
                }
            }
            let _ = writeln!(r, "{row}");
        }
        let mut row = format!("| {} | **worst of these** |", paper.kind);
        for (paper_worst, robust_worst) in worst[0].iter().zip(&worst[1]) {
            let _ = write!(row, " **{paper_worst:.4}** | **{robust_worst:.4}** |");
        }
        let _ = writeln!(r, "{row}");
    }
    let _ = writeln!(r, "\nThe robust runs' files are in `<kind>-robust/`.");
    Ok(r)
}

/// An axis label for a metric: what it is, with its unit.
fn axis_label(name: &str) -> String {
    let unit = common::metrics::Metric::from_name(name).map(|m| m.unit().replace("^2", "²")).unwrap_or_default();
    let what = match name {
        "max_seat_acc" => "peak seat acceleration".to_string(),
        "max_roll" => "peak roll angle".to_string(),
        other => other.replace('_', " "),
    };
    format!("{what} ({unit})")
}

fn write_suspension_plots(out: &Path, chosen: &[Chosen]) -> Result<()> {
    let names = &chosen[0].objective_names;
    let (x_label, y_label) = (axis_label(&names[0]), axis_label(&names[1]));
    let (x, y) = (x_label.as_str(), y_label.as_str());
    if names.len() >= 3 {
        // Three or more objectives: every pair of them, each front projected.
        let pairs: Vec<(usize, usize)> =
            (0..names.len()).flat_map(|i| (i + 1..names.len()).map(move |j| (i, j))).collect();
        let series: Vec<Vec<Series>> = pairs
            .iter()
            .map(|&(i, j)| {
                chosen
                    .iter()
                    .map(|c| Series {
                        label: c.kind.name().into(),
                        points: c.front_objectives.iter().map(|o| (o[i], o[j])).collect(),
                    })
                    .collect()
            })
            .collect();
        let labels: Vec<(String, String)> =
            pairs.iter().map(|&(i, j)| (axis_label(&names[i]), axis_label(&names[j]))).collect();
        let charts: Vec<Chart> = series
            .iter()
            .zip(&labels)
            .map(|(s, (a, b))| Chart {
                title: "Pareto fronts, projected",
                x_label: a,
                y_label: b,
                series: s,
                scatter: true,
            })
            .collect();
        plots::save(&out.join("fronts-pairs"), &charts, 2)?;
    }
    let all: Vec<Series> =
        chosen.iter().map(|c| Series { label: c.kind.name().into(), points: c.front.clone() }).collect();
    plots::save(
        &out.join("fronts"),
        &[Chart { title: "Pareto fronts", x_label: x, y_label: y, series: &all, scatter: true }],
        1,
    )?;
    for (c, s) in chosen.iter().zip(&all) {
        let title = format!("Pareto front, {}", c.kind);
        plots::save(
            &out.join(format!("front-{}", c.kind)),
            &[Chart { title: &title, x_label: x, y_label: y, series: std::slice::from_ref(s), scatter: true }],
            1,
        )?;
    }
    let panels: [(&str, &str, usize); 6] = [
        ("Seat acceleration", "acceleration (m/s²)", channel::SEAT_ACC),
        ("Roll angle", "roll (rad)", channel::ROLL),
        ("Body acceleration", "acceleration (m/s²)", channel::BODY_ACC),
        ("Pitch acceleration", "pitch acceleration (rad/s²)", channel::PITCH_ACC),
        ("Suspension deflection d11 (front left)", "deflection (m)", channel::SUSPENSION[0]),
        ("Suspension deflection d22 (rear right)", "deflection (m)", channel::SUSPENSION[3]),
    ];
    let series: Vec<Vec<Series>> = panels
        .iter()
        .map(|&(_, _, ch)| {
            chosen
                .iter()
                .map(|c| Series {
                    label: c.kind.name().into(),
                    points: c
                        .trace
                        .t_s
                        .iter()
                        .zip(&c.trace.channels)
                        .step_by(2)
                        .map(|(&t, row)| (t, row[ch]))
                        .collect(),
                })
                .collect()
        })
        .collect();
    let charts: Vec<Chart> = panels
        .iter()
        .zip(&series)
        .map(|(&(title, y_label, _), s)| Chart { title, x_label: "time (s)", y_label, series: s, scatter: false })
        .collect();
    plots::save(&out.join("responses"), &charts, 2)
}

fn suspension_report(config: &RunConfig, chosen: &[Chosen]) -> String {
    use std::fmt::Write;
    let mut r = String::new();
    let o = &config.optimizer;
    let _ = writeln!(r, "# Suspension study\n");
    let _ = writeln!(
        r,
        "NSGA-II, population {}, {} generations ({} evaluations per suspension), seed {}; road `{}` at {} m/s, {} s at dt = {} s. \
         The full configuration is in `config.toml`.\n",
        o.pop_size,
        o.generations,
        o.pop_size * o.generations,
        o.seed,
        config.road.name,
        config.road.speed_mps,
        config.simulation.t_end_s,
        config.simulation.dt_s
    );
    let _ = writeln!(
        r,
        "**Our road is not the paper's.** The paper's double-bump road (its Figure 2) is not published; \
         this study uses a documented reconstruction (R1: a 0.1 m x 5 m (1 - cos) bump under the left wheels at 10 m \
         and under the right wheels at 60 m), and the paper's equations corrected for their sign and index errors. \
         Our numbers therefore differ from the paper's; both are shown side by side.\n"
    );
    let _ = writeln!(r, "## Chosen designs compared with the paper\n");
    let _ = writeln!(
        r,
        "The chosen design of each front is its **{}** (knee: the member farthest from the straight line through the \
         front's two extreme designs, with both objectives scaled to [0, 1] over the front).\n",
        match config.output.pick {
            Pick::Knee => "knee",
            Pick::MinSeat => "lowest peak seat acceleration",
            Pick::MinRoll => "lowest peak roll",
        }
    );
    let _ = writeln!(
        r,
        "| suspension | peak seat acc. (m/s²) | paper | peak roll (rad) | paper | seat reduction vs passive | paper | roll reduction vs passive | paper |"
    );
    let _ = writeln!(r, "|---|---|---|---|---|---|---|---|---|");
    let passive = chosen.iter().find(|c| c.kind == SuspensionKind::Passive);
    for c in chosen {
        let i = SuspensionKind::ALL.iter().position(|k| *k == c.kind).expect("a kind");
        let reduction = |k: usize| match passive {
            Some(p) if c.kind != SuspensionKind::Passive => {
                format!("{:.0} %", 100.0 * (1.0 - c.objectives[k] / p.objectives[k]))
            }
            _ => "-".into(),
        };
        let _ = writeln!(
            r,
            "| {} | {:.3} | {} | {:.4} | {} | {} | {} | {} | {} |",
            c.kind,
            c.objectives[0],
            PAPER_SEAT[i],
            c.objectives[1],
            PAPER_ROLL[i],
            reduction(0),
            PAPER_SEAT_REDUCTION[i],
            reduction(1),
            PAPER_ROLL_REDUCTION[i]
        );
    }
    let _ = writeln!(r, "\n## The chosen designs\n");
    let mut header = "| variable |".to_string();
    let mut rule = "|---|".to_string();
    for c in chosen {
        let _ = write!(header, " {} |", c.kind);
        rule.push_str("---|");
    }
    let _ = writeln!(r, "{header}\n{rule}");
    for (v, (name, _)) in chosen[0].variables.iter().enumerate() {
        let mut row = format!("| {name} |");
        for c in chosen {
            let value = c.variables.iter().find(|(n, _)| n == name).map(|(_, x)| *x);
            let _ = write!(row, " {} |", value.map_or("-".into(), |x| format!("{x:.4}")));
        }
        let _ = v;
        let _ = writeln!(r, "{row}");
    }
    let names: Vec<&str> = config.objectives.constraints.iter().map(|c| c.name.as_str()).collect();
    for (k, name) in names.iter().enumerate() {
        let mut row = format!("| constraint {name} (<= 0) |");
        for c in chosen {
            let _ = write!(row, " {:.4} |", c.constraints.get(k).copied().unwrap_or(f64::NAN));
        }
        let _ = writeln!(r, "{row}");
    }
    let mut sizes = "| designs on the front |".to_string();
    for c in chosen {
        let _ = write!(sizes, " {} |", c.front_size);
    }
    let _ = writeln!(r, "{sizes}");
    let _ = writeln!(r, "\n## Figures\n");
    let _ = writeln!(
        r,
        "- Pareto fronts, overlaid: ![fronts](fronts.svg) (`fronts.png`); one per kind: `front-<kind>.svg`."
    );
    let _ = writeln!(r, "- Time responses of the chosen designs: ![responses](responses.svg) (`responses.png`).");
    let _ = writeln!(r, "- Hypervolume against evaluations: ![hypervolume](hypervolume.svg).");
    let _ = writeln!(
        r,
        "\nPer kind, `front.csv`/`front.json` hold the front, `history.csv` the history, `chosen.json` and `response.csv` the chosen design and its time response."
    );
    r
}
