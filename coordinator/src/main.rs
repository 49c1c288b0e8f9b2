//! The coordinator binary: simulates one design, runs and benchmarks the optimisation.

use std::process::ExitCode;

use clap::Parser;

fn main() -> ExitCode {
    let args = coordinator::cli::Cli::parse();
    worker::bus::init_logging();
    match coordinator::cli::run(args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
