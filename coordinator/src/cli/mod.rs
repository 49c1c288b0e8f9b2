//! Command-line interface: raw arguments become validated settings here, then each command runs.

mod bench;
mod bench_fleet;
mod bench_hostile;
mod bench_pipeline;
mod dashboard;
mod router;
pub mod run;
pub mod simulate;

use std::sync::atomic::AtomicBool;

use anyhow::Result;
use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(name = "coordinator", version, about = "Multi-objective optimisation of full-car suspensions")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Simulate one design over a road and print its objectives, constraints and metrics as JSON.
    Simulate(simulate::SimulateArgs),
    /// Optimise with NSGA-II (by default the paper study: three suspensions) and write fronts,
    /// histories, chosen designs, plots and report.md into --out.
    Run(Box<run::RunArgs>),
    /// Continue a run from its checkpoint directory.
    Resume(run::ResumeArgs),
    /// Run a Zenoh router (what zenohd is, without plugins), e.g. for tests and small setups.
    Router(router::RouterArgs),
    /// Measure the simulator's and the optimizer's speed and print a table.
    Bench(bench::BenchArgs),
    /// Serve a live dashboard of every run on a router (http://127.0.0.1:8080 by default).
    Dashboard(dashboard::DashboardArgs),
}

impl Cli {
    /// A `run` (or `resume`) without --connect or --listen: the in-process mode, most likely.
    pub fn is_local_run(&self) -> bool {
        match &self.command {
            Command::Run(args) => args.is_local(),
            Command::Resume(_) => true,
            _ => false,
        }
    }

    /// `--quiet`: warnings and errors only.
    pub fn is_quiet(&self) -> bool {
        match &self.command {
            Command::Run(args) => args.quiet,
            Command::Resume(args) => args.quiet,
            _ => false,
        }
    }

    /// A study (`run` or `resume`): Ctrl-C asks it to stop after the generation under way.
    pub fn is_study(&self) -> bool {
        matches!(self.command, Command::Run(_) | Command::Resume(_))
    }
}

/// How a command ended, when it did not fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Done,
    /// A study stopped early on request; its current results were written.
    Stopped,
}

/// Runs the command; `stop` is set (by the binary, on Ctrl-C) to stop a study early.
pub fn run(cli: Cli, stop: &AtomicBool) -> Result<Outcome> {
    let done = |r: Result<()>| r.map(|()| Outcome::Done);
    match cli.command {
        Command::Simulate(args) => done(simulate::run(args)),
        Command::Bench(args) => done(bench::run(args)),
        Command::Run(args) => run::run(*args, stop),
        Command::Router(args) => done(router::run(args)),
        Command::Resume(args) => run::resume(args, stop),
        Command::Dashboard(args) => done(dashboard::run(args)),
    }
}
