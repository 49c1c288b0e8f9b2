//! What a run publishes for live viewers, on its own keys: the status (the run loop's progress,
//! with the bus's counters and per-worker rows added) and the current front, which a queryable
//! also serves to viewers that join late. Best effort and off the run's path: puts are spawned,
//! droppable, and carry no result. Each status has a sequence number, so a viewer can drop one
//! that overtook a newer one. The same messages go to the in-process dashboard, when there is one
//! ([`crate::tap`]).

use std::sync::{Arc, Mutex};

use anyhow::Result;
use serde_json::Value;

use protocol::identity::{Identity, Seal};
use protocol::keys;

use crate::tap::{Sample, Tap};

#[derive(Default)]
struct Latest {
    seq: u64,
    status: Option<Value>,
    /// The latest front and its seal.
    front: Option<(String, Vec<u8>)>,
}

/// A run's live keys. Cheap to clone (the run loop and the bus adapter share one).
#[derive(Clone)]
pub struct LivePublisher {
    runtime: tokio::runtime::Handle,
    session: zenoh::Session,
    /// The run's key: every put carries its seal, so viewers can tell it from a forgery.
    identity: Arc<Identity>,
    run: String,
    latest: Arc<Mutex<Latest>>,
    tap: Option<Tap>,
}

impl LivePublisher {
    /// Declares the front queryable (inside the caller's runtime) and tells the in-process
    /// dashboard, if any, of the run and its meta.
    pub async fn start(
        session: zenoh::Session,
        identity: Arc<Identity>,
        run: String,
        meta: Vec<u8>,
        tap: Option<Tap>,
    ) -> Result<(Self, tokio::task::JoinHandle<()>)> {
        let latest = Arc::new(Mutex::new(Latest::default()));
        let queryable = session
            .declare_queryable(keys::front(&run))
            .complete(true)
            .with(zenoh::handlers::FifoChannel::new(64))
            .await
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let shared = latest.clone();
        let key = keys::front(&run);
        let task = tokio::spawn(async move {
            while let Ok(query) = queryable.recv_async().await {
                let front = shared.lock().expect("live state lock").front.clone();
                if let Some((front, seal)) = front {
                    let _ = query.reply(key.clone(), front).attachment(seal).await;
                }
            }
        });
        if let Some(tap) = &tap {
            tap.offer(Sample::Announced { run: run.clone(), meta: Some(meta) });
        }
        let publisher = Self { runtime: tokio::runtime::Handle::current(), session, identity, run, latest, tap };
        Ok((publisher, task))
    }

    /// Publishes `status` with `bus` (the bus's counters and workers) and the next sequence number.
    pub fn status(&self, status: Value, bus: Value) {
        let mut latest = self.latest.lock().expect("live state lock");
        self.stamp(&mut latest, status, bus);
    }

    /// Publishes the last status again with `bus`, and `stalled` when the watchdog fired (nothing
    /// before the run loop's first status).
    pub fn republish(&self, bus: Value, stalled: bool) {
        let mut latest = self.latest.lock().expect("live state lock");
        if let Some(mut status) = latest.status.clone() {
            if stalled {
                status["stalled"] = Value::Bool(true);
            }
            self.stamp(&mut latest, status, bus);
        }
    }

    /// Under the lock, so that sequence numbers follow the order of the statuses' contents.
    fn stamp(&self, latest: &mut Latest, mut status: Value, bus: Value) {
        status["bus"] = bus;
        latest.seq += 1;
        status["seq"] = latest.seq.into();
        let text = status.to_string();
        latest.status = Some(status);
        self.put(keys::status(&self.run), text);
    }

    pub fn front(&self, front: &Value) {
        let (key, text) = (keys::front(&self.run), front.to_string());
        let seal = Seal::new(&self.identity, &key, text.as_bytes()).to_bytes();
        self.latest.lock().expect("live state lock").front = Some((text.clone(), seal));
        self.put(key, text);
    }

    /// The run is over (its evaluator is dropped).
    pub fn vanish(&self) {
        if let Some(tap) = &self.tap {
            tap.offer(Sample::Vanished { run: self.run.clone() });
        }
    }

    fn put(&self, key: String, text: String) {
        let seal = Seal::new(&self.identity, &key, text.as_bytes()).to_bytes();
        if let Some(tap) = &self.tap {
            tap.offer(Sample::Put {
                key: key.clone(),
                bytes: text.clone().into_bytes(),
                attachment: Some(seal.clone()),
            });
        }
        let session = self.session.clone();
        self.runtime.spawn(async move {
            let _ = session.put(key, text).encoding(zenoh::bytes::Encoding::APPLICATION_JSON).attachment(seal).await;
        });
    }
}
