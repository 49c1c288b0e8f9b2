//! The stateless worker: finds a run on the bus, builds its problem, pulls leases of candidates,
//! evaluates them on all its threads and hands the results back with its next pull.
//!
//! # Layout
//! - [`session`]: how a process joins the bus, and the Zenoh configuration made from that
//!   (shared with the coordinator).
//! - [`logging`]: log output of both binaries.
//! - [`serve`] (here): the worker loop, also run inside the coordinator in the in-process mode.
//! - `runs`: finding a run to serve, and the bounded memory of runs to avoid.
//! - `lease`: serving one run, lease after lease.
//!
//! A worker keeps no state a run depends on: the only thing it holds is the results of its
//! current lease until the coordinator acknowledges them. It survives a coordinator that dies (it
//! goes back to looking for a run) and a router that restarts (Zenoh reconnects; it resends).

mod lease;
pub mod logging;
mod runs;
pub mod session;

use std::future::Future;
use std::pin::Pin;
use std::time::{Duration, Instant};

use anyhow::Result;
use tracing::{info, warn};

use common::log_limit::{Level, LogLimiter};
use protocol::{self, ResultBatch};

use lease::{Me, RunEnd, serve_run};
use runs::{RunError, RunMemory, find_run};

/// How a worker serves.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    /// Evaluation threads (0 = one per core).
    pub threads: usize,
    /// Exit when the run it served ends.
    pub once: bool,
    /// Serve only this run id.
    pub run: Option<String>,
    /// Longest wait for one pull's reply.
    pub pull_timeout: Duration,
    /// A name for this worker in logs and tokens (default: host and process id).
    pub name: Option<String>,
    /// Serve diagnostic problems that abort the evaluating process on chosen designs (for testing
    /// deployments; a run from the bus could otherwise make every worker abort).
    pub allow_aborting_problems: bool,
}

impl Default for WorkerOptions {
    fn default() -> Self {
        Self {
            threads: 0,
            once: false,
            run: None,
            pull_timeout: Duration::from_secs(10),
            name: None,
            allow_aborting_problems: false,
        }
    }
}

/// Why serving stopped.
#[derive(Debug, PartialEq, Eq)]
pub enum ServeEnd {
    /// Asked to stop (Ctrl-C, SIGTERM, or the in-process coordinator is done).
    Shutdown,
    /// `--once`: the run this worker served ended.
    RunEnded,
}

/// A run this worker cannot serve: another protocol version, a problem it cannot or may not
/// build, a lease out of bounds, or the coordinator refused it. With `--run` or `--once` this
/// ends the worker (exit status 2); otherwise the run is skipped and others are served.
#[derive(Debug, thiserror::Error)]
#[error("cannot serve run {run}: {reason}")]
pub struct Refused {
    pub run: String,
    pub reason: String,
}

/// Warnings about what others on the bus send, written once per kind per 10 s (the rest counted).
struct Warnings {
    limiter: LogLimiter,
    lines: Vec<common::log_limit::LogLine>,
    started: Instant,
}

impl Warnings {
    fn new() -> Self {
        Self { limiter: LogLimiter::new(Duration::from_secs(10)), lines: Vec::new(), started: Instant::now() }
    }

    fn warn(&mut self, run: &str, reason: &'static str, text: impl FnOnce() -> String) {
        self.limiter.log(self.started.elapsed(), Level::Warn, reason, text, &mut self.lines);
        for line in self.lines.drain(..) {
            warn!(run = %run, "{}", line.text);
        }
    }
}

type Shutdown<'a> = Pin<&'a mut (dyn Future<Output = ()> + Send)>;

/// A unique id for this worker incarnation (host or `--name`, and process), certifying a fresh
/// random key that its pulls carry; and the key.
fn worker_id(name: Option<&str>) -> (String, u128) {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    let base = name.map(str::to_string).unwrap_or(host);
    // [A-Za-z0-9._-], at most 32 characters: with the suffixes, a valid name of at most 64 bytes.
    let clean: String = base
        .chars()
        .take(32)
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' })
        .collect();
    let mut rng: rand::rngs::StdRng = rand::make_rng();
    let key = ((rand::Rng::next_u64(&mut rng) as u128) << 64) | rand::Rng::next_u64(&mut rng) as u128;
    (protocol::certified_name(&format!("{clean}-{}", std::process::id()), key), key)
}

/// Serves runs until `shutdown` resolves (or, with `once`, the first run served ends).
pub async fn serve(
    session: zenoh::Session,
    options: WorkerOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<ServeEnd> {
    let mut shutdown: Pin<Box<dyn Future<Output = ()> + Send>> = Box::pin(shutdown);
    let threads = if options.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        options.threads
    };
    let (wid, key) = worker_id(options.name.as_deref());
    info!(worker = %wid, threads, "worker started");
    let mut warnings = Warnings::new();
    let mut carry: Option<(String, Vec<ResultBatch>)> = None;
    let mut last_wait_log: Option<Instant> = None;
    // A finished run's coordinator stays on the bus a moment to tell everyone; do not rejoin it.
    let mut memory = RunMemory::default();
    loop {
        let found = tokio::select! {
            _ = shutdown.as_mut() => return Ok(ServeEnd::Shutdown),
            found = find_run(&session, &options, &mut memory, &mut warnings) => found,
        };
        let (run, served) = match found {
            Ok(Some(found)) => found,
            Ok(None) => {
                if last_wait_log.is_none_or(|t| t.elapsed() > Duration::from_secs(30)) {
                    info!("waiting for a run: no coordinator on the bus");
                    last_wait_log = Some(Instant::now());
                }
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(ServeEnd::Shutdown),
                    _ = tokio::time::sleep(Duration::from_millis(250)) => continue,
                }
            }
            Err(refused @ Refused { .. }) => return Err(refused.into()),
        };
        last_wait_log = None;
        let kept = carry.take().filter(|(r, _)| *r == run).map(|(_, batches)| batches).unwrap_or_default();
        let me = Me { name: &wid, key, threads };
        match serve_run(&session, &run, served, &me, &options, kept, &mut warnings, shutdown.as_mut()).await {
            Ok(RunEnd::Finished) => {
                info!(run = %run, "run finished");
                memory.finished.insert(&run);
                if options.once {
                    return Ok(ServeEnd::RunEnded);
                }
            }
            Ok(RunEnd::Shutdown) => return Ok(ServeEnd::Shutdown),
            Ok(RunEnd::NoWork) => {
                info!(run = %run, "no work from this run for a while and other runs are on the bus: trying them");
                memory.avoid(&run, Duration::from_secs(10));
            }
            Ok(RunEnd::Lost(unsent)) => {
                warn!(run = %run, "lost the coordinator; looking for a run again");
                carry = (!unsent.is_empty()).then_some((run, unsent));
            }
            Err(RunError::Refused(reason)) => {
                if options.run.is_some() || options.once {
                    return Err(Refused { run, reason }.into());
                }
                warn!(run = %run, "skipping this run: {reason}");
                memory.avoid(&run, Duration::from_secs(600));
            }
            Err(RunError::Fatal(e)) => return Err(e),
        }
    }
}
