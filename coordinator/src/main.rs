//! The coordinator binary: parses the command line, installs Ctrl-C and SIGTERM for studies, runs
//! the command and turns its outcome into an exit status (130 for a study stopped early).

use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::Parser;

use coordinator::cli::{Cli, Outcome, run};

/// Sets the returned flag on the first Ctrl-C or SIGTERM (what `docker stop`, `scancel` and
/// Kubernetes send); a second one exits at once.
fn stop_on_interrupt() -> Arc<AtomicBool> {
    let flag = Arc::new(AtomicBool::new(false));
    let f = flag.clone();
    std::thread::spawn(move || {
        let Ok(rt) = tokio::runtime::Builder::new_current_thread().enable_all().build() else { return };
        rt.block_on(async {
            let Ok(mut term) = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) else {
                return;
            };
            loop {
                tokio::select! {
                    r = tokio::signal::ctrl_c() => if r.is_err() { return },
                    _ = term.recv() => {}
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

/// `coordinator run` with --connect, when COORDINATOR_WAIT_FOR_ROUTER_S=N is set (the cluster
/// engines' files set it: they start the router and the coordinator together): waits up to N s
/// for the router, one log line per attempt, instead of failing at once. Then the run starts (and
/// fails as usual if the router is still unreachable). False when `stop` was set while waiting.
fn wait_for_router(stop: &AtomicBool) -> bool {
    let Some(limit) = std::env::var("COORDINATOR_WAIT_FOR_ROUTER_S").ok().and_then(|s| s.parse::<u64>().ok()) else {
        return true;
    };
    #[derive(Parser)]
    struct RunOnly {
        #[command(flatten)]
        args: coordinator::cli::run::RunArgs,
    }
    let mut argv = std::env::args_os().skip(1);
    if argv.next().is_none_or(|command| command != "run") {
        return true;
    }
    // Anything wrong with the arguments is left for the run to report.
    let Ok(only) = RunOnly::try_parse_from(std::iter::once("run".into()).chain(argv)) else { return true };
    let Ok(config) = coordinator::cli::run::effective_config(&only.args) else { return true };
    let bus = config.transport.bus;
    if bus.connect.is_empty() || config.transport.direct {
        return true;
    }
    let Ok(rt) = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build() else {
        return true;
    };
    let deadline = Instant::now() + Duration::from_secs(limit);
    let mut backoff = Duration::from_secs(1);
    loop {
        match rt.block_on(bus.open()) {
            Ok(session) => {
                let _ = rt.block_on(async { session.close().await });
                return true;
            }
            Err(e) if Instant::now() + backoff < deadline => {
                tracing::warn!(
                    "waiting for the router: {e:#}; retrying in {} s (COORDINATOR_WAIT_FOR_ROUTER_S={limit})",
                    backoff.as_secs()
                );
                let wake = Instant::now() + backoff;
                while Instant::now() < wake {
                    if stop.load(Ordering::SeqCst) {
                        return false;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
                backoff = (backoff * 2).min(Duration::from_secs(5));
            }
            Err(_) => return true,
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // In the in-process mode the bus's comings and goings are noise next to the progress bar.
    worker::logging::init_logging_at(if cli.is_local_run() { "warn" } else { "info" });
    let stop = if cli.is_study() { stop_on_interrupt() } else { Arc::new(AtomicBool::new(false)) };
    if !wait_for_router(&stop) {
        eprintln!("stopped while waiting for the router: nothing was run");
        return ExitCode::from(130);
    }
    match run(cli, &stop) {
        Ok(Outcome::Done) => ExitCode::SUCCESS,
        Ok(Outcome::Stopped) => ExitCode::from(130),
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
