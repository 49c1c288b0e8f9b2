//! `coordinator run`: one optimisation, results into `--out DIR`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::Args;

use common::design::SuspensionKind;
use common::metrics::{ConstraintSpec, Metric};
use common::problems::{Benchmark, Diagnostic, ProblemSpec, SuspensionSpec};
use worker::bus::BusArgs;

use crate::bus::{BusSettings, ZenohEvaluator, new_run_id};
use crate::config::{RunConfig, ScenarioFlags, load_config};
use crate::evaluator::{Evaluator, InProcessEvaluator};
use crate::optimizer::Nsga2Params;
use crate::run::{optimise, write_results};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension, or diagnostic (a cheap test problem).
    #[arg(long, default_value = "suspension")]
    problem: String,
    /// Suspension law for `--problem suspension`: passive, active or semi-active.
    #[arg(long, default_value = "passive")]
    suspension: String,
    /// Population size.
    #[arg(long)]
    pop: Option<usize>,
    /// Generations, the initial population counting as the first.
    #[arg(long)]
    generations: Option<usize>,
    /// Stop before a generation that would exceed this many evaluations.
    #[arg(long)]
    max_evaluations: Option<u64>,
    /// Seed of the run's random stream.
    #[arg(long)]
    seed: Option<u64>,
    /// SBX crossover probability per pair (default 0.9).
    #[arg(long, allow_hyphen_values = true)]
    p_c: Option<f64>,
    /// SBX distribution index (default 15).
    #[arg(long, allow_hyphen_values = true)]
    eta_c: Option<f64>,
    /// Polynomial mutation probability per variable (default 1/n).
    #[arg(long, allow_hyphen_values = true)]
    p_m: Option<f64>,
    /// Polynomial mutation distribution index (default 20).
    #[arg(long, allow_hyphen_values = true)]
    eta_m: Option<f64>,
    /// Evaluation threads in this process (0 = one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Run configuration file (vehicle, road, simulation, design space).
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    scenario: ScenarioFlags,
    /// Output directory.
    #[arg(long, default_value = "out")]
    out: PathBuf,
    /// No progress lines.
    #[arg(long)]
    quiet: bool,
    #[command(flatten)]
    bus: BusArgs,
    /// Evaluate on this process's threads, without Zenoh.
    #[arg(long, conflicts_with_all = ["connect", "listen"])]
    direct: bool,
    /// Shortest lease deadline, ms: a worker that has not answered by then loses its lease.
    #[arg(long, default_value_t = 2000)]
    lease_floor_ms: u64,
    /// Diagnostic problem: variables.
    #[arg(long, default_value_t = 2, hide = true)]
    diagnostic_vars: usize,
    /// Diagnostic problem: CPU time per evaluation, microseconds.
    #[arg(long, default_value_t = 0.0, hide = true)]
    diagnostic_busy_us: f64,
    /// Diagnostic problem: the evaluating process aborts on designs with x1 below this.
    #[arg(long, hide = true)]
    diagnostic_abort_below: Option<f64>,
}

/// The optimizer settings: defaults, overridden by the flags given.
fn params(args: &RunArgs) -> Nsga2Params {
    let mut p = Nsga2Params::default();
    if let Some(v) = args.pop {
        p.pop_size = v;
    }
    if let Some(v) = args.generations {
        p.generations = v;
    }
    p.max_evaluations = args.max_evaluations.or(p.max_evaluations);
    if let Some(v) = args.seed {
        p.seed = v;
    }
    if let Some(v) = args.p_c {
        p.crossover.probability = v;
    }
    if let Some(v) = args.eta_c {
        p.crossover.eta = v;
    }
    if args.p_m.is_some() {
        p.mutation.variable_probability = args.p_m;
    }
    if let Some(v) = args.eta_m {
        p.mutation.eta = v;
    }
    p
}

/// The problem named on the command line, as data a worker can rebuild.
pub fn problem_spec(args: &RunArgs, config: &RunConfig) -> Result<ProblemSpec> {
    let name = args.problem.as_str();
    if Benchmark::from_name(name).is_some() {
        return Ok(ProblemSpec::Benchmark(name.to_string()));
    }
    match name {
        "suspension" => Ok(ProblemSpec::Suspension(Box::new(SuspensionSpec {
            kind: args.suspension.parse::<SuspensionKind>().map_err(anyhow::Error::msg)?,
            scenario: config.scenario()?,
            design_space: config.design_space.clone(),
            objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL],
            constraints: ConstraintSpec::paper(),
        }))),
        "diagnostic" => Ok(ProblemSpec::Diagnostic(Diagnostic {
            n_vars: args.diagnostic_vars,
            busy_us: args.diagnostic_busy_us,
            abort_below: args.diagnostic_abort_below,
        })),
        _ => bail!(
            "unknown problem `{name}` (expected zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension or diagnostic)"
        ),
    }
}

/// The evaluator the flags ask for: direct threads, or the bus (in-process worker when local).
fn evaluator(args: &RunArgs, spec: &ProblemSpec, n_vars: usize) -> Result<Box<dyn Evaluator>> {
    if args.direct {
        return Ok(Box::new(InProcessEvaluator::new(args.threads)));
    }
    let runtime = std::sync::Arc::new(
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("tokio runtime")?,
    );
    let session = runtime.block_on(args.bus.open())?;
    let run = new_run_id();
    let settings =
        BusSettings { lease_floor: std::time::Duration::from_millis(args.lease_floor_ms), ..BusSettings::default() };
    let evaluator =
        ZenohEvaluator::start(runtime.clone(), session.clone(), run.clone(), spec.clone(), n_vars, settings)?;
    if args.bus.is_local() {
        // The in-process mode: a worker loop on the same session, the same code path as a remote one.
        let options = worker::WorkerOptions { threads: args.threads, once: true, run: Some(run), ..Default::default() };
        runtime.spawn(async move {
            if let Err(e) = worker::serve(session, options, std::future::pending::<()>()).await {
                tracing::error!("in-process worker: {e:#}");
            }
        });
    }
    Ok(Box::new(evaluator))
}

pub fn run(args: RunArgs) -> Result<()> {
    let config = load_config(args.config.as_deref(), &args.scenario)?;
    let params = params(&args);
    params.validate().map_err(anyhow::Error::msg)?;
    let spec = problem_spec(&args, &config)?;
    let problem = spec.build().map_err(anyhow::Error::msg)?;
    let mut evaluator = evaluator(&args, &spec, problem.variable_names().len())?;
    let quiet = args.quiet;
    if !quiet {
        eprintln!(
            "run: {} | pop {} | {} generations | seed {} | {}",
            problem.id(),
            params.pop_size,
            params.generations,
            params.seed,
            evaluator.describe()
        );
    }
    let every = (params.generations / 10).max(1) as u32;
    let last = params.generations as u32;
    let outcome = optimise(problem.as_ref(), params, evaluator.as_mut(), &mut |row| {
        if !quiet && (row.generation % every == 0 || row.generation == last || row.generation == 1) {
            eprintln!(
                "gen {:>5} | evals {:>8} | hv {:.6} | feasible {:>5} | {:.2} s",
                row.generation, row.evaluations, row.hypervolume, row.n_feasible, row.elapsed_s
            );
        }
    })?;
    write_results(&args.out, problem.as_ref(), &outcome)?;
    if !quiet {
        let failed: u64 = outcome.optimizer.failures().values().sum();
        eprintln!(
            "done: {} designs on the front, {} evaluations ({} failed); results in {}",
            outcome.optimizer.front().len(),
            outcome.optimizer.evaluations(),
            failed,
            args.out.display()
        );
    }
    Ok(())
}
