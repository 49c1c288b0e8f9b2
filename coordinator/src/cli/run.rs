//! `coordinator run` and `coordinator resume`: flags over a config file make the effective
//! configuration, which the study then follows.

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::Args;

use common::metrics::{ConstraintSpec, Metric};
use common::problems::Aggregate;

use super::Outcome;
use coordinator::config::{ExternalConfig, ProblemName, ScenarioFlags, SuspensionChoice, TransportConfig, load_config};
use coordinator::report::pick::Pick;
use coordinator::study::{StudyEnd, StudyHooks, run_study};

#[derive(Args, Debug)]
pub struct RunArgs {
    /// zdt1, zdt2, zdt3, zdt4, zdt6, bnh, osy, suspension, diagnostic (a cheap test problem), or
    /// external:NAME (your own model, registered as NAME where it is evaluated: --model).
    #[arg(long)]
    problem: Option<ProblemName>,
    /// For external:NAME: the variables and their bounds, name=lower:upper, comma-separated
    /// (a=0:1,b=-2:2).
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    variables: Vec<String>,
    /// Suspension law for `--problem suspension`: passive, active, semi-active, or all (default).
    #[arg(long)]
    suspension: Option<SuspensionChoice>,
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
    /// Generations bred ahead, 0 (standard NSGA-II, the default) to 8: with N, up to N + 1
    /// generations are evaluated at once, so workers do not wait at a generation's end. Same
    /// seed, same front, whatever the workers; the search differs from N = 0.
    #[arg(long, allow_hyphen_values = true, value_parser = clap::value_parser!(u64).range(0..=coordinator::optimizer::MAX_PIPELINE as u64))]
    pipeline: Option<u64>,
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
    /// Run configuration file (TOML): problem, optimizer, vehicle, road, simulation, design space,
    /// objectives, transport, output. Flags override it.
    #[arg(long)]
    config: Option<PathBuf>,
    #[command(flatten)]
    scenario: ScenarioFlags,
    /// Output directory.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Objectives to minimise, two or more metric names: max_seat_acc,max_roll (default), or any of
    /// the metrics `simulate` prints (weighted_rms_seat_acc, vdv_seat, rms_tyre_deflection, ...).
    /// For external:NAME, the names the model writes.
    #[arg(long, value_delimiter = ',')]
    objectives: Vec<String>,
    /// Constraints as metric<=limit, comma-separated (default: the paper's tyre deflection <= 0.05 m
    /// and suspension travel <= 0.127 m). `none` for no constraint. For external:NAME, the names
    /// the model writes (g <= 0 is feasible), or `none`.
    #[arg(long, value_delimiter = ',')]
    constraints: Vec<String>,
    /// Robust design: also optimise each kind over more roads, aggregating each objective as the
    /// worst case or the mean over the roads.
    #[arg(long)]
    robust: Option<Aggregate>,
    /// Roads for robust design besides the main one (default: iso8608:C:1,iso8608:C:2,iso8608:C:3).
    #[arg(long, value_delimiter = ',')]
    robust_roads: Vec<String>,
    /// Which design of each front to simulate and report: knee, min-seat or min-roll.
    #[arg(long, value_enum)]
    pick: Option<Pick>,
    /// Write no plots.
    #[arg(long)]
    no_plots: bool,
    /// Write the complete state into this directory after every generation (`coordinator resume`).
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Serve a live dashboard of this run at this address (e.g. 127.0.0.1:8080) while it runs.
    #[arg(long, value_name = "ADDR")]
    dashboard: Option<std::net::SocketAddr>,
    /// Print the effective configuration as TOML and exit.
    #[arg(long)]
    print_config: bool,
    /// No progress output and no log lines but warnings and errors.
    #[arg(long)]
    pub quiet: bool,
    #[command(flatten)]
    transport: TransportConfig,
    /// Diagnostic problem: variables.
    #[arg(long, hide = true)]
    diagnostic_vars: Option<usize>,
    /// Diagnostic problem: CPU time per evaluation, microseconds.
    #[arg(long, hide = true)]
    diagnostic_busy_us: Option<f64>,
    /// Diagnostic problem: wall time per evaluation spent waiting (a remote machine's compute), us.
    #[arg(long, hide = true)]
    diagnostic_wait_us: Option<f64>,
    /// Diagnostic problem: the evaluating process aborts on designs with x1 below this.
    #[arg(long, hide = true)]
    diagnostic_abort_below: Option<f64>,
}

impl RunArgs {
    /// Neither --connect nor --listen on the command line.
    pub fn is_local(&self) -> bool {
        self.transport.bus.is_local()
    }
}

fn set<T>(target: &mut T, value: Option<T>) {
    if let Some(v) = value {
        *target = v;
    }
}

/// The effective configuration: defaults, then the config file, then the flags.
pub fn effective_config(args: &RunArgs) -> Result<coordinator::config::RunConfig> {
    let mut c = load_config(args.config.as_deref(), &args.scenario)?;
    set(&mut c.problem.name, args.problem.clone());
    set(&mut c.problem.suspension, args.suspension);
    let o = &mut c.optimizer;
    set(&mut o.pop_size, args.pop);
    set(&mut o.generations, args.generations);
    if args.max_evaluations.is_some() {
        o.max_evaluations = args.max_evaluations;
    }
    set(&mut o.seed, args.seed);
    set(&mut o.pipeline, args.pipeline.map(|n| n as usize));
    set(&mut o.crossover.probability, args.p_c);
    set(&mut o.crossover.eta, args.eta_c);
    if args.p_m.is_some() {
        o.mutation.variable_probability = args.p_m;
    }
    set(&mut o.mutation.eta, args.eta_m);
    c.transport = args.transport.over(&c.transport);
    set(&mut c.diagnostic.n_vars, args.diagnostic_vars);
    set(&mut c.diagnostic.busy_us, args.diagnostic_busy_us);
    set(&mut c.diagnostic.wait_us, args.diagnostic_wait_us);
    if args.diagnostic_abort_below.is_some() {
        c.diagnostic.abort_below = args.diagnostic_abort_below;
    }
    if let ProblemName::External(_) = c.problem.name {
        // The flags name what the model reads and writes, not the suspension's metrics.
        let external = c.problem.external.get_or_insert_with(ExternalConfig::default);
        if !args.variables.is_empty() {
            external.variables = ExternalConfig::parse_variables(&args.variables)?;
        }
        if !args.objectives.is_empty() {
            external.objectives = ExternalConfig::parse_names(&args.objectives);
        }
        if !args.constraints.is_empty() {
            external.constraints = ExternalConfig::parse_names(&args.constraints);
        }
    } else {
        anyhow::ensure!(args.variables.is_empty(), "--variables is for --problem external:NAME");
        if !args.objectives.is_empty() {
            c.objectives.objectives =
                args.objectives.iter().map(|n| Metric::from_name(n.trim())).collect::<Result<_, _>>()?;
        }
        if !args.constraints.is_empty() {
            c.objectives.constraints = parse_constraints(&args.constraints)?;
        }
    }
    if args.robust.is_some() {
        c.robust.aggregate = args.robust;
    }
    if !args.robust_roads.is_empty() {
        c.robust.roads = args.robust_roads.clone();
    }
    set(&mut c.output.dir, args.out.clone());
    set(&mut c.output.pick, args.pick);
    c.output.plots &= !args.no_plots;
    if args.checkpoint.is_some() {
        c.output.checkpoint = args.checkpoint.clone();
    }
    Ok(c)
}

/// `metric<=limit` items; `none` alone means no constraints.
fn parse_constraints(items: &[String]) -> Result<Vec<ConstraintSpec>> {
    if items.len() == 1 && items[0].trim() == "none" {
        return Ok(vec![]);
    }
    items
        .iter()
        .map(|item| {
            let (name, limit) = item
                .split_once("<=")
                .ok_or_else(|| anyhow::anyhow!("constraint `{item}` is not of the form metric<=limit"))?;
            let metric = Metric::from_name(name.trim())?;
            let limit: f64 =
                limit.trim().parse().map_err(|_| anyhow::anyhow!("constraint `{item}`: `{limit}` is not a number"))?;
            anyhow::ensure!(limit.is_finite(), "constraint `{item}`: the limit must be finite");
            // The paper's two constraints keep their names.
            let paper = ConstraintSpec::paper().into_iter().find(|c| c.metric == metric && c.limit == limit);
            Ok(paper.unwrap_or(ConstraintSpec { name: metric.name().to_string(), metric, limit }))
        })
        .collect()
}

/// What a study's end means for the command.
fn outcome(end: StudyEnd) -> Outcome {
    match end {
        StudyEnd::Finished => Outcome::Done,
        StudyEnd::Stopped => Outcome::Stopped,
    }
}

pub fn run(args: RunArgs, stop: &AtomicBool) -> Result<Outcome> {
    let mut config = effective_config(&args)?;
    if args.print_config {
        print!("{}", toml::to_string(&config)?);
        return Ok(Outcome::Done);
    }
    // Refuse bad settings before anything is created or written.
    config.optimizer.validate()?;
    anyhow::ensure!(
        config.problem.name != ProblemName::Suspension || config.objectives.objectives.len() >= 2,
        "give two or more objectives (got {})",
        config.objectives.objectives.len()
    );
    coordinator::jobs::jobs(&config)?;
    coordinator::models::check(&config)?;
    // Absolute paths, so that `coordinator resume` works from any directory.
    config.output.dir = std::path::absolute(&config.output.dir)?;
    if let Some(dir) = &config.output.checkpoint {
        config.output.checkpoint = Some(std::path::absolute(dir)?);
    }
    let tap = args.dashboard.map(|addr| -> Result<_> {
        anyhow::ensure!(
            !config.transport.direct,
            "--dashboard shows what a run publishes on its bus; --direct has none"
        );
        let (tap, feed) = coordinator::tap::Tap::new();
        let local = coordinator::dashboard::serve_in_process(addr, feed)?;
        if let Some(w) = super::dashboard::exposure_warning(&local) {
            eprintln!("{w}");
        }
        eprintln!("dashboard: http://{local}/");
        Ok(tap)
    });
    let tap = tap.transpose()?;
    run_study(&config, None, &StudyHooks { stop, quiet: args.quiet, tap, observer: None }).map(outcome)
}

#[derive(Args, Debug)]
pub struct ResumeArgs {
    /// The checkpoint directory given to `run --checkpoint`.
    dir: PathBuf,
    /// No progress output and no log lines but warnings and errors.
    #[arg(long)]
    pub quiet: bool,
}

pub fn resume(args: ResumeArgs, stop: &AtomicBool) -> Result<Outcome> {
    let checkpoint = coordinator::checkpoint::load(&args.dir)?;
    let config = checkpoint.config.clone();
    let jobs = coordinator::jobs::jobs(&config)?;
    anyhow::ensure!(
        checkpoint.job <= jobs.len(),
        "checkpoint {} names job {} of a study with {} jobs",
        args.dir.display(),
        checkpoint.job,
        jobs.len()
    );
    if let Some(job) = jobs.get(checkpoint.job) {
        let problem = coordinator::models::build(&config, &job.spec)?;
        let bounds = problem.bounds();
        anyhow::ensure!(
            checkpoint.state.optimizer.bounds() == bounds.as_slice(),
            "checkpoint {} does not match its configuration's problem (different design space)",
            args.dir.display()
        );
    }
    if !args.quiet {
        eprintln!(
            "resuming from {} (job {}, generation {})",
            args.dir.display(),
            checkpoint.job,
            checkpoint.state.optimizer.generation()
        );
    }
    run_study(&config, Some(checkpoint), &StudyHooks { stop, quiet: args.quiet, tap: None, observer: None })
        .map(outcome)
}
