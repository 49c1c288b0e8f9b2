//! The in-process feed: what this process's runs publish on the bus, handed to a dashboard in the
//! same process (`coordinator run --dashboard`) directly. An in-process run's bus is a peer
//! session nobody else can reach, so a dashboard in the same process could not see it through
//! Zenoh. A [`Tap`] is made by whoever serves the dashboard and passed to the runs it should see;
//! offering never blocks (a full queue drops).

use tokio::sync::mpsc;

/// Bus traffic of a run, as the dashboard's state takes it in.
#[derive(Clone, Debug, PartialEq)]
pub enum Sample {
    /// A run's coordinator token appeared; its meta (the protocol's `Meta` message), when known.
    Announced { run: String, meta: Option<Vec<u8>> },
    /// A run's coordinator token vanished.
    Vanished { run: String },
    /// A message on a run's key (`status`, `front`), with the attachment it carries (its
    /// signature), if any.
    Put { key: String, bytes: Vec<u8>, attachment: Option<Vec<u8>> },
}

/// Samples queued for the dashboard at most (status and front messages of a few seconds).
pub const CAPACITY: usize = 4096;

/// The sending end of a feed. Cheap to clone: every run of a study holds one.
#[derive(Clone, Debug)]
pub struct Tap(mpsc::Sender<Sample>);

impl Tap {
    /// A new feed: samples offered to the tap come out of the receiver.
    pub fn new() -> (Tap, mpsc::Receiver<Sample>) {
        let (tx, rx) = mpsc::channel(CAPACITY);
        (Tap(tx), rx)
    }

    /// Offers a sample (dropped when the dashboard is behind by [`CAPACITY`]).
    pub fn offer(&self, sample: Sample) {
        let _ = self.0.try_send(sample);
    }
}
