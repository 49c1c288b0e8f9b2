//! `coordinator dashboard`: the live dashboard of every run on a router, until Ctrl-C.

use std::net::SocketAddr;
use std::path::PathBuf;

use anyhow::Result;
use clap::Args;

use worker::session::BusOptions;

use coordinator::dashboard::{Hub, feed, server};

#[derive(Args, Debug)]
pub struct DashboardArgs {
    /// The Zenoh router to watch, e.g. tcp/127.0.0.1:7447 (repeatable: failover).
    #[arg(long = "connect", value_name = "ENDPOINT")]
    connect: Vec<String>,
    /// Where the page is served. Beyond loopback anyone who reaches it sees the runs.
    #[arg(long, value_name = "ADDR", default_value = "127.0.0.1:8080")]
    listen: SocketAddr,
    /// A Zenoh configuration file (json5), for TLS, user/password or anything Zenoh supports.
    #[arg(long = "zenoh-config", value_name = "FILE")]
    zenoh_config: Option<PathBuf>,
    /// Allow multicast scouting (off by default).
    #[arg(long)]
    scout: bool,
}

/// A warning for a page served beyond this host, if it is.
pub fn exposure_warning(addr: &SocketAddr) -> Option<String> {
    (!server::is_loopback(addr)).then(|| {
        format!(
            "warning: the dashboard listens on {addr}, beyond this host: anyone who reaches it sees every run on the bus (it is read-only and has no authentication); prefer 127.0.0.1 and an SSH tunnel"
        )
    })
}

pub fn run(args: DashboardArgs) -> Result<()> {
    anyhow::ensure!(
        !args.connect.is_empty() || args.zenoh_config.is_some() || args.scout,
        "give the router to watch: --connect tcp/HOST:7447 (or --zenoh-config FILE)"
    );
    let bus = BusOptions { connect: args.connect, listen: vec![], zenoh_config: args.zenoh_config, scout: args.scout };
    // A bad Zenoh configuration is refused before anything listens.
    bus.zenoh_config(worker::session::Role::ClientOrPeer)?;
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    runtime.block_on(async move {
        let listener = server::bind(args.listen).await?;
        let local = listener.local_addr()?;
        if let Some(w) = exposure_warning(&local) {
            eprintln!("{w}");
        }
        let hub = Hub::new();
        let feed_hub = hub.clone();
        tokio::spawn(async move {
            if let Err(e) = feed::from_bus(bus, feed_hub).await {
                tracing::error!("dashboard feed: {e:#}");
            }
        });
        eprintln!("dashboard: http://{local}/");
        let shutdown = async {
            let _ = tokio::signal::ctrl_c().await;
        };
        server::serve(listener, hub, shutdown).await
    })
}
