//! `coordinator router`: a Zenoh router in this process, until Ctrl-C or SIGTERM.

use anyhow::{Context, Result};
use clap::Args;

#[derive(Args, Debug)]
pub struct RouterArgs {
    /// Endpoint to listen on (repeatable), e.g. tcp/127.0.0.1:7447.
    #[arg(long = "listen", value_name = "ENDPOINT", required = true)]
    listen: Vec<String>,
    /// A Zenoh configuration file (json5); --listen overrides its endpoints.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    zenoh_config: Option<std::path::PathBuf>,
}

/// A router's configuration: the file's (if any), in router mode, listening on `listen`, without
/// multicast scouting.
pub fn router_config(listen: &[String], zenoh_config: Option<&std::path::Path>) -> Result<zenoh::Config> {
    let mut config = match zenoh_config {
        Some(p) => zenoh::Config::from_file(p).map_err(|e| anyhow::anyhow!("zenoh config {}: {e}", p.display()))?,
        None => zenoh::Config::default(),
    };
    let set = |c: &mut zenoh::Config, k: &str, v: &str| {
        c.insert_json5(k, v).map_err(|e| anyhow::anyhow!("zenoh config {k}: {e}"))
    };
    set(&mut config, "mode", "\"router\"")?;
    set(&mut config, "listen/endpoints", &serde_json::to_string(listen)?)?;
    set(&mut config, "scouting/multicast/enabled", "false")?;
    // Messages over the protocol's limit are dropped here, before they are reassembled.
    set(&mut config, "transport/link/rx/max_message_size", &common::protocol::ZENOH_MAX_MESSAGE_BYTES.to_string())?;
    Ok(config)
}

pub fn run(args: RouterArgs) -> Result<()> {
    let config = router_config(&args.listen, args.zenoh_config.as_deref())?;
    let runtime =
        tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build().context("tokio runtime")?;
    runtime.block_on(async {
        let session = zenoh::open(config).await.map_err(|e| anyhow::anyhow!("cannot start the router: {e}"))?;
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
