//! `coordinator router`: a Zenoh router in this process, until Ctrl-C or SIGTERM.

use anyhow::{Context, Result};
use clap::Args;
use worker::session::{BusOptions, Role};

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long = "listen", value_name = "ENDPOINT", required = true)]
    listen: Vec<String>,
    /// A Zenoh configuration file (json5); --listen overrides its endpoints.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    zenoh_config: Option<std::path::PathBuf>,
}

/// Opens a router session listening on `listen` (what zenohd is, without plugins).
pub async fn open_router(listen: &[String], zenoh_config: Option<std::path::PathBuf>) -> Result<zenoh::Session> {
    let options = BusOptions { listen: listen.to_vec(), zenoh_config, ..BusOptions::default() };
    options.warn_if_unauthenticated();
    let config = options.zenoh_config(Role::Router)?;
    zenoh::open(config).await.map_err(|e| anyhow::anyhow!("cannot start the router: {e}"))
}

pub fn run(args: RouterArgs) -> Result<()> {
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("tokio runtime")?;
    runtime.block_on(async {
        let session = open_router(&args.listen, args.zenoh_config).await?;
        tracing::info!("router listening on {}", args.listen.join(", "));
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())?;
        tokio::select! {
            _ = tokio::signal::ctrl_c() => {}
            _ = term.recv() => {}
        }
        let _ = session.close().await;
        anyhow::Ok(())
    })
}
