//! The live dashboard: runs discovered on the bus (or, for `coordinator run --dashboard`, this
//! process's own runs), served to a browser as one self-contained page that updates by
//! server-sent events. Read-only: no endpoint starts, stops or changes a run, and a run neither
//! waits for it nor sees it.
//!
//! # Layout
//! - [`messages`]: one message from the bus believed or not: its seal opened against the run id,
//!   then read through the run's own schema ([`crate::live::messages`]) and checked.
//! - [`board`]: what is known of the runs, a pure bounded struct fed by samples.
//! - [`places`]: who holds the board's 32 places when more runs want them.
//! - [`views`]: what the page is shown of the board (a run as JSON, a front as CSV).
//! - the in-process feed ([`crate::tap`]) hands this process's runs' messages over directly.
//! - [`feed`]: the Zenoh feed: coordinator tokens, status and front keys, meta and front queries.
//! - [`simulate`]: a clicked front member's time responses, simulated here, its cost checked first.
//! - [`slots`]: the simulation slots: a few at once, one per run.
//! - [`server`]: the HTTP server (axum on a bounded accept loop): the page, its events, the CSV
//!   and the simulation.
//! - `assets/`: the page (HTML, CSS, hand-written JavaScript drawing SVG), inside the binary.

pub mod board;
pub mod feed;
pub mod messages;
pub mod places;
#[cfg(test)]
mod published;
pub mod server;
pub mod simulate;
pub mod slots;
pub mod views;

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use serde_json::{Value, json};
use tokio::sync::watch;

use crate::tap::Sample;
use board::Board;

/// How the dashboard reaches its runs, for the page's header.
#[derive(Clone, Debug, Default)]
pub struct Connection {
    pub connected: bool,
    pub description: String,
}

/// The board shared by the feeds and the server, with a signal of every change.
pub struct Hub {
    board: Mutex<Board>,
    connection: Mutex<Connection>,
    changed: watch::Sender<u64>,
    started: Instant,
}

/// What a page has seen of each run: (version, front version).
pub type Seen = HashMap<String, (u64, u64)>;

impl Hub {
    pub fn new() -> Arc<Self> {
        Arc::new(Hub {
            board: Mutex::new(Board::default()),
            connection: Mutex::new(Connection::default()),
            changed: watch::channel(0).0,
            started: Instant::now(),
        })
    }

    fn now_s(&self) -> f64 {
        self.started.elapsed().as_secs_f64()
    }

    /// Runs `f` on the board, then tells the pages if anything changed.
    pub fn with_board<T>(&self, f: impl FnOnce(&mut Board, f64) -> T) -> T {
        let (out, version) = {
            let mut board = self.board.lock().expect("board lock");
            let out = f(&mut board, self.now_s());
            (out, board.version)
        };
        self.changed.send_if_modified(|v| std::mem::replace(v, version) != version);
        out
    }

    pub fn apply(&self, sample: Sample) {
        self.with_board(|b, now| b.apply(now, sample));
    }

    pub fn set_connection(&self, connected: bool, description: String) {
        let new = Connection { connected, description };
        let mut connection = self.connection.lock().expect("connection lock");
        if (connection.connected, &connection.description) != (new.connected, &new.description) {
            *connection = new;
            drop(connection);
            self.changed.send_modify(|_| ());
        }
    }

    pub fn subscribe(&self) -> watch::Receiver<u64> {
        self.changed.subscribe()
    }

    /// What changed since `seen` (which is updated): the bus line, the runs whose version is
    /// newer (their fronts when newer too), and the runs forgotten.
    pub fn update_since(&self, seen: &mut Seen) -> Value {
        let connection = self.connection.lock().expect("connection lock").clone();
        let board = self.board.lock().expect("board lock");
        let mut runs = Vec::new();
        for (id, run) in &board.runs {
            let (version, front_version) = seen.get(id).copied().unwrap_or((0, 0));
            if run.version > version || run.front_version > front_version || !seen.contains_key(id) {
                if let Some(view) = board.run_view(id, run.front_version > front_version) {
                    runs.push(view);
                }
                seen.insert(id.clone(), (run.version, run.front_version));
            }
        }
        let removed: Vec<String> = seen.keys().filter(|id| !board.runs.contains_key(*id)).cloned().collect();
        for id in &removed {
            seen.remove(id);
        }
        json!({
            "bus": {
                "connected": connection.connected,
                "description": connection.description,
                "malformed": board.malformed,
                "unverified": board.unverified,
                "runs_refused": board.runs_refused,
                "max_runs": board::MAX_RUNS,
            },
            "runs": runs,
            "removed": removed,
        })
    }
}

/// The dashboard of `coordinator run --dashboard ADDR`: the runs given the tap whose receiver
/// is `rx`, served from a thread of its own until the process exits.
pub fn serve_in_process(addr: SocketAddr, rx: tokio::sync::mpsc::Receiver<Sample>) -> anyhow::Result<SocketAddr> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(1).enable_all().build()?;
    let listener = runtime.block_on(server::bind(addr))?;
    let local = listener.local_addr()?;
    let hub = Hub::new();
    hub.set_connection(true, "this process's runs".into());
    std::thread::Builder::new().name("dashboard".into()).spawn(move || {
        runtime.block_on(async move {
            tokio::spawn(feed::from_tap(rx, hub.clone()));
            if let Err(e) = server::serve(listener, hub, std::future::pending()).await {
                tracing::error!("dashboard: {e:#}");
            }
        })
    })?;
    Ok(local)
}
