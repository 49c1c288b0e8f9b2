//! The coordinator binary: parses the command line, installs Ctrl-C and SIGTERM for studies, runs
//! the command and turns its outcome into an exit status (130 for a study stopped early).

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

use clap::Parser;

mod cli;

use cli::{Cli, Outcome, run};

/// Sets the returned flag on the first Ctrl-C or SIGTERM (what `docker stop`, `scancel` and
/// Kubernetes send); a second one exits at once.
fn stop_on_interrupt() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        rt.block_on(async {
            // Without a SIGTERM handler (it could not be installed), Ctrl-C still works.
            let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).ok();
            loop {
                let terminated = async {
                    match term.as_mut() {
                        Some(t) => drop(t.recv().await),
                        None => std::future::pending::<()>().await,
                    }
                };
                tokio::select! {
                    r = tokio::signal::ctrl_c() => if r.is_err() { return },
                    _ = terminated => {}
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    // In the in-process mode the bus's comings and goings are noise next to the progress bar;
    // `--quiet` keeps only what needs attention.
    worker::logging::init_logging_at(if cli.is_local_run() || cli.is_quiet() { "warn" } else { "info" });
    // A kernel variant forced by the environment must exist on this CPU, or nothing runs.
    if let Err(e) = common::simulate::cpu::choose(std::env::var(common::simulate::cpu::ENV).ok().as_deref()) {
        eprintln!("error: {e}");
        return ExitCode::from(2);
    }
    let stop = if cli.is_study() { stop_on_interrupt() } else { Arc::new(AtomicBool::new(false)) };
    match run(cli, &stop) {
        Ok(Outcome::Done) => ExitCode::SUCCESS,
        Ok(Outcome::Stopped) => ExitCode::from(130),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
