//! The worker binary: joins the bus and serves evaluations until stopped.

use std::process::ExitCode;

use clap::Parser;
use tracing::{error, info};

use worker::logging::init_logging;
use worker::session::{BusOptions, Role};
use worker::{Refused, ServeEnd, WorkerOptions, serve};

#[derive(Parser, Debug)]
#[command(name = "worker", version, about = "Evaluates suspension designs for a coordinator, over Zenoh")]
struct Args {
    #[command(flatten)]
    bus: BusOptions,
    /// Evaluation threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Exit when the run this worker served ends.
    #[arg(long)]
    once: bool,
    /// Serve only this run id.
    #[arg(long)]
    run: Option<String>,
    /// A name for this worker in logs (default: the host name).
    #[arg(long)]
    name: Option<String>,
    /// The most memory a run's problem may take to build, MB: a run asking more is skipped before
    /// anything is built (fake runs cannot make this worker grow).
    #[arg(long, default_value_t = 128.0, value_parser = positive_mb)]
    memory_budget_mb: f64,
    /// Only check that the bus can be joined (exit 0) or not (exit 1): a health check.
    #[arg(long)]
    probe: bool,
    /// Serve diagnostic problems that abort this process on chosen designs (deployment tests only).
    #[arg(long, hide = true)]
    allow_aborting_problems: bool,
    /// Models of external problems (`--problem external:NAME` runs): this worker serves such a
    /// run only with a model of its name.
    #[command(flatten)]
    models: worker::models::ModelOptions,
}

/// A finite number of megabytes above zero.
fn positive_mb(text: &str) -> Result<f64, String> {
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("`{text}` is not a number of megabytes above 0")),
    }
}

/// Resolves on Ctrl-C or SIGTERM.
async fn stop_signal() {
    let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()).expect("SIGTERM handler");
    tokio::select! {
        _ = tokio::signal::ctrl_c() => {}
        _ = term.recv() => {}
    }
}

async fn main_async(args: Args) -> ExitCode {
    let registry = match std::env::current_dir().map_err(|e| e.to_string()).and_then(|cwd| args.models.registry(&cwd)) {
        Ok(r) => r,
        Err(e) => {
            error!("{e}");
            return ExitCode::FAILURE;
        }
    };
    if !registry.is_empty() {
        info!(models = ?registry.names(), batch = args.models.batch, "models of external problems");
    }
    let options = WorkerOptions {
        threads: args.threads,
        once: args.once,
        run: args.run.clone(),
        name: args.name.clone(),
        allow_aborting_problems: args.allow_aborting_problems,
        memory_budget_bytes: args.memory_budget_mb * 1e6,
        models: worker::models::Models(std::sync::Arc::new(registry)),
        ..Default::default()
    };
    // A bad configuration is fatal; an unreachable router is retried: workers may start first.
    let config = match args.bus.zenoh_config(Role::ClientOrPeer) {
        Ok(c) => c,
        Err(e) => {
            error!("{e:#}");
            return ExitCode::FAILURE;
        }
    };
    if args.probe {
        return match args.bus.open_with(config).await {
            Ok(session) => {
                let _ = session.close().await;
                ExitCode::SUCCESS
            }
            Err(e) => {
                error!("{e:#}");
                ExitCode::FAILURE
            }
        };
    }
    let session = tokio::select! {
        _ = stop_signal() => return ExitCode::SUCCESS,
        session = args.bus.open_retrying(config, None) => match session {
            Ok(s) => s,
            Err(e) => {
                error!("{e:#}");
                return ExitCode::FAILURE;
            }
        },
    };
    let result = serve(session.clone(), options, stop_signal()).await;
    let _ = session.close().await;
    match result {
        Ok(ServeEnd::Shutdown) => {
            info!("stopped");
            ExitCode::SUCCESS
        }
        Ok(ServeEnd::RunEnded) => ExitCode::SUCCESS,
        Err(e) if e.downcast_ref::<Refused>().is_some() => {
            error!("{e:#}");
            ExitCode::from(2)
        }
        Err(e) => {
            error!("{e:#}");
            ExitCode::FAILURE
        }
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    init_logging();
    // A kernel variant forced by the environment must exist on this CPU, or nothing is served.
    match common::simulate::cpu::choose(std::env::var(common::simulate::cpu::ENV).ok().as_deref()) {
        Ok(variant) => tracing::debug!(kernel = variant.name(), "simulation kernel"),
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    }
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().expect("tokio runtime");
    runtime.block_on(main_async(args))
}
