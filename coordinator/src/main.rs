//! The coordinator binary: simulates one design, runs and benchmarks the optimisation.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = coordinator::cli::Cli::parse();
    // In the in-process mode the bus's comings and goings are noise next to the progress bar.
    worker::bus::init_logging_at(if args.is_local_run() { "warn" } else { "info" });
    match coordinator::cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
