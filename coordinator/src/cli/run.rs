//! `coordinator run`: one optimisation, results into `--out DIR`.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;

use common::design::{DesignSpace, SuspensionKind};
use common::metrics::{ConstraintSpec, Metric};
use common::problems::{Benchmark, Problem, SuspensionProblem};
use common::simulate::check_integrator;

use crate::config::{RunConfig, ScenarioFlags, load_config};
use crate::evaluator::InProcessEvaluator;
use crate::optimizer::Nsga2Params;
use crate::run::{optimise, write_results};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy or suspension.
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

/// The problem named on the command line.
pub fn build_problem(name: &str, suspension: &str, config: &RunConfig) -> Result<Box<dyn Problem>> {
    if let Some(b) = Benchmark::from_name(name) {
        return Ok(Box::new(b));
    }
    if name != "suspension" {
        bail!(
            "unknown problem `{name}` (expected zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy or suspension)"
        );
    }
    let kind: SuspensionKind = suspension.parse().map_err(anyhow::Error::msg)?;
    let scenario = config.scenario()?;
    check_integrator(kind, scenario.sim.integrator).map_err(anyhow::Error::msg)?;
    Ok(Box::new(SuspensionProblem {
        space: DesignSpace::new(kind, &config.design_space)?,
        scenario: scenario.prepare().map_err(anyhow::Error::msg)?,
        objectives: vec![Metric::MAX_SEAT_ACC, Metric::MAX_ROLL],
        constraints: ConstraintSpec::paper(),
    }))
}

pub fn run(args: RunArgs) -> Result<()> {
    let config = load_config(args.config.as_deref(), &args.scenario)?;
    let params = params(&args);
    params.validate().map_err(anyhow::Error::msg)?;
    let problem = build_problem(&args.problem, &args.suspension, &config)?;
    let mut evaluator = InProcessEvaluator::new(args.threads);
    let quiet = args.quiet;
    if !quiet {
        eprintln!(
            "run: {} | pop {} | {} generations | seed {} | {}",
            problem.id(),
            params.pop_size,
            params.generations,
            params.seed,
            crate::evaluator::Evaluator::describe(&evaluator)
        );
    }
    let every = (params.generations / 10).max(1) as u32;
    let last = params.generations as u32;
    let outcome = optimise(problem.as_ref(), params, &mut evaluator, &mut |row| {
        if !quiet && (row.generation % every == 0 || row.generation == last || row.generation == 1)
        {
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
