//! Where the dashboard's samples come from: the bus (coordinator tokens, every run's status and
//! front keys; a run's meta and latest front asked for when it is new), or this process's tap.
//! Only I/O here: what a sample means is [`super::board`]'s.

use std::sync::Arc;
use std::time::Duration;

use anyhow::Result;
use tokio::sync::mpsc;
use zenoh::sample::SampleKind;

use protocol::keys;

use worker::session::{BusOptions, Role};

use super::Hub;
use crate::tap::Sample;

/// Samples of one subscription queued at most (the bus holds the rest back, or drops them).
const QUEUE: usize = 1024;

/// Feeds the hub from this process's tap until the process ends.
pub async fn from_tap(mut rx: mpsc::Receiver<Sample>, hub: Arc<Hub>) {
    while let Some(sample) = rx.recv().await {
        hub.apply(sample);
    }
}

/// Feeds the hub from the bus: waits for the router (for ever), then follows every run.
pub async fn from_bus(options: BusOptions, hub: Arc<Hub>) -> Result<()> {
    let config = options.zenoh_config(Role::ClientOrPeer)?;
    let endpoints = if options.connect.is_empty() { "the bus".to_string() } else { options.connect.join(", ") };
    hub.set_connection(false, format!("waiting for {endpoints}"));
    let session = options.open_retrying(config, None).await?;
    hub.set_connection(true, format!("connected to {endpoints}"));
    let zerr = |e: zenoh::Error| anyhow::anyhow!("{e}");
    let tokens = session
        .liveliness()
        .declare_subscriber(keys::all_coordinators())
        .history(true)
        .with(zenoh::handlers::FifoChannel::new(QUEUE))
        .await
        .map_err(zerr)?;
    let statuses = session
        .declare_subscriber(keys::of_every_run("status"))
        .with(zenoh::handlers::FifoChannel::new(QUEUE))
        .await
        .map_err(zerr)?;
    let fronts = session
        .declare_subscriber(keys::of_every_run("front"))
        .with(zenoh::handlers::FifoChannel::new(QUEUE))
        .await
        .map_err(zerr)?;
    let mut tick = tokio::time::interval(Duration::from_millis(500));
    let client = !options.connect.is_empty();
    loop {
        tokio::select! {
            sample = tokens.recv_async() => {
                let Ok(sample) = sample else { break };
                let Some(run) = keys::run_of_coordinator(sample.key_expr().as_str()).map(str::to_string) else { continue };
                let announced = sample.kind() == SampleKind::Put;
                hub.apply(if announced { Sample::Announced { run, meta: None } } else { Sample::Vanished { run } });
                // A new run's problem and front at once: a short run may be over by the next tick.
                if announced {
                    ask_for_wanted(&session, &hub);
                }
            }
            sample = statuses.recv_async() => {
                let Ok(sample) = sample else { break };
                hub.apply(put(&sample));
            }
            sample = fronts.recv_async() => {
                let Ok(sample) = sample else { break };
                hub.apply(put(&sample));
            }
            _ = tick.tick() => {
                if client {
                    let connected = session.info().routers_zid().await.next().is_some();
                    let state = if connected { "connected to" } else { "lost the router at" };
                    hub.set_connection(connected, format!("{state} {endpoints}"));
                }
                ask_for_wanted(&session, &hub);
            }
        }
    }
    Ok(())
}

/// Asks the runs for the meta and fronts the board wants.
fn ask_for_wanted(session: &zenoh::Session, hub: &Arc<Hub>) {
    let (metas, fronts) = hub.with_board(|b, now| b.wanted(now));
    for run in metas {
        tokio::spawn(ask(session.clone(), keys::meta(&run), hub.clone(), run, true));
    }
    for run in fronts {
        tokio::spawn(ask(session.clone(), keys::front(&run), hub.clone(), run, false));
    }
}

/// A put as a sample; an oversized payload is not copied (it goes on empty, to be refused).
fn put(sample: &zenoh::sample::Sample) -> Sample {
    let payload = sample.payload();
    let bytes =
        if payload.len() > super::messages::MAX_FRONT_BYTES { Vec::new() } else { payload.to_bytes().into_owned() };
    let attachment = sample.attachment().map(|a| a.to_bytes().into_owned());
    Sample::Put { key: sample.key_expr().as_str().to_string(), bytes, attachment }
}

/// Asks a run's queryable once (its meta, or its latest front) and hands the first answer on.
async fn ask(session: zenoh::Session, key: String, hub: Arc<Hub>, run: String, meta: bool) {
    let Ok(replies) =
        session.get(&key).consolidation(zenoh::query::ConsolidationMode::None).timeout(Duration::from_secs(2)).await
    else {
        return;
    };
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            if meta {
                let bytes = sample.payload().to_bytes();
                hub.with_board(|b, _| b.apply_meta(&run, &bytes));
            } else {
                hub.apply(put(sample));
            }
            return;
        }
    }
}
