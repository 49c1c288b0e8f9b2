//! The in-process feed: what this process's runs publish on the bus, handed to the dashboard of
//! `coordinator run --dashboard` directly. An in-process run's bus is a peer session nobody else
//! can reach, so a dashboard in the same process could not see it through Zenoh. Nothing is
//! offered until a dashboard installs the tap; offering never blocks (a full queue drops).

use std::sync::OnceLock;

use tokio::sync::mpsc;

/// Bus traffic of a run, as the dashboard's state takes it in.
#[derive(Clone, Debug, PartialEq)]
pub enum Sample {
    /// A run's coordinator token appeared; its meta (the protocol's `Meta` message), when known.
    Announced { run: String, meta: Option<Vec<u8>> },
    /// A run's coordinator token vanished.
    Vanished { run: String },
    /// A message on a run's key (`status`, `front`).
    Put { key: String, bytes: Vec<u8> },
}

/// Samples queued for the dashboard at most (status and front messages of a few seconds).
pub const CAPACITY: usize = 4096;

static TAP: OnceLock<mpsc::Sender<Sample>> = OnceLock::new();

/// Starts the tap; its samples come out of the receiver. Once per process (None after).
pub fn install() -> Option<mpsc::Receiver<Sample>> {
    let (tx, rx) = mpsc::channel(CAPACITY);
    TAP.set(tx).ok().map(|()| rx)
}

/// Offers a sample to the dashboard, if one is installed.
pub fn offer(sample: Sample) {
    if let Some(tx) = TAP.get() {
        let _ = tx.try_send(sample);
    }
}
