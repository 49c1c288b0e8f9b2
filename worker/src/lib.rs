//! The stateless worker: finds a run on the bus, builds its problem, pulls leases of candidates,
//! evaluates them on all its threads and hands the results back with its next pull.
//!
//! # Layout
//! - [`bus`]: opening a Zenoh session from command-line options (shared with the coordinator).
//! - [`serve`]: the worker loop, also run inside the coordinator in the in-process mode.
//!
//! A worker keeps no state a run depends on: the only thing it holds is the results of its
//! current lease until the coordinator acknowledges them. It survives a coordinator that dies (it
//! goes back to looking for a run) and a router that restarts (Zenoh reconnects; it resends).

pub mod bus;

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use tracing::{info, warn};
use zenoh::query::ConsolidationMode;

use common::problems::Problem;
use common::protocol::{self, Message, PullRequest, ResultBatch, ResultItem, WorkItem, keys};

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
}

impl Default for WorkerOptions {
    fn default() -> Self {
        Self { threads: 0, once: false, run: None, pull_timeout: Duration::from_secs(10), name: None }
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

/// The coordinator refused this worker for good (for example another protocol version).
#[derive(Debug, thiserror::Error)]
#[error("refused by the coordinator of run {run}: {reason}")]
pub struct Refused {
    pub run: String,
    pub reason: String,
}

/// A coordinator that speaks another protocol version: this worker cannot serve it.
fn version_refusal(run: &str, got: u32) -> anyhow::Error {
    Refused {
        run: run.into(),
        reason: format!("the coordinator speaks protocol version {got}, this worker {}", protocol::PROTOCOL_VERSION),
    }
    .into()
}

type Shutdown<'a> = Pin<&'a mut (dyn Future<Output = ()> + Send)>;

/// A unique id for this worker incarnation: host, process, and random bits.
fn worker_id(name: Option<&str>) -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    let base = name.map(str::to_string).unwrap_or(host);
    let clean: String =
        base.chars().map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' { c } else { '_' }).collect();
    let random = std::collections::hash_map::RandomState::new();
    let bits = std::hash::BuildHasher::hash_one(&random, Instant::now());
    format!("{clean}-{}-{:08x}", std::process::id(), bits as u32)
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
    let wid = worker_id(options.name.as_deref());
    info!(worker = %wid, threads, "worker started");
    let mut carry: Option<(String, ResultBatch)> = None;
    let mut last_wait_log: Option<Instant> = None;
    // A finished run's coordinator stays on the bus a moment to tell everyone; do not rejoin it.
    let mut finished: std::collections::HashSet<String> = std::collections::HashSet::new();
    loop {
        let run = tokio::select! {
            _ = shutdown.as_mut() => return Ok(ServeEnd::Shutdown),
            run = find_run(&session, options.run.as_deref(), &finished) => run,
        };
        let Some(run) = run else {
            if last_wait_log.is_none_or(|t| t.elapsed() > Duration::from_secs(30)) {
                info!("waiting for a run: no coordinator on the bus");
                last_wait_log = Some(Instant::now());
            }
            tokio::select! {
                _ = shutdown.as_mut() => return Ok(ServeEnd::Shutdown),
                _ = tokio::time::sleep(Duration::from_millis(250)) => continue,
            }
        };
        last_wait_log = None;
        let kept = carry.take().filter(|(r, _)| *r == run).map(|(_, batch)| batch);
        match serve_run(&session, &run, &wid, threads, &options, kept, shutdown.as_mut()).await? {
            RunEnd::Finished => {
                info!(run = %run, "run finished");
                finished.insert(run);
                if options.once {
                    return Ok(ServeEnd::RunEnded);
                }
            }
            RunEnd::Shutdown => return Ok(ServeEnd::Shutdown),
            RunEnd::Lost(unsent) => {
                warn!(run = %run, "lost the coordinator; looking for a run again");
                carry = unsent.map(|b| (run, b));
            }
        }
    }
}

/// A random active run (or the requested one, once it is active).
async fn find_run(
    session: &zenoh::Session,
    wanted: Option<&str>,
    finished: &std::collections::HashSet<String>,
) -> Option<String> {
    let replies = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(2)).await.ok()?;
    let mut runs = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(run) = keys::run_of_coordinator(sample.key_expr().as_str())
        {
            runs.push(run.to_string());
        }
    }
    runs.sort();
    runs.dedup();
    runs.retain(|r| !finished.contains(r));
    match wanted {
        Some(w) => runs.into_iter().find(|r| r == w),
        // A random pick spreads workers over concurrent runs.
        None if !runs.is_empty() => {
            let pick =
                std::hash::BuildHasher::hash_one(&std::collections::hash_map::RandomState::new(), Instant::now());
            Some(runs.swap_remove(pick as usize % runs.len()))
        }
        None => None,
    }
}

enum RunEnd {
    Finished,
    Shutdown,
    /// The coordinator went away; the results not yet delivered, if any.
    Lost(Option<ResultBatch>),
}

/// Fetches the run's problem.
async fn fetch_meta(session: &zenoh::Session, run: &str) -> Result<Option<(Arc<dyn Problem>, u64)>> {
    let replies = session
        .get(keys::meta(run))
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(5))
        .await
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => match protocol::decode(&bus::payload_bytes(sample.payload())) {
                Ok(Message::Meta(meta)) => {
                    if meta.problem_digest != protocol::problem_digest(&meta.problem) {
                        bail!("run {run}: the problem's digest does not match its content");
                    }
                    let spec = meta.problem.clone();
                    let problem = tokio::task::spawn_blocking(move || spec.build()).await?;
                    let problem = problem.map_err(|e| anyhow::anyhow!("run {run}: cannot build its problem: {e}"))?;
                    return Ok(Some((Arc::from(problem), meta.problem_digest)));
                }
                Ok(other) => warn!(run = %run, kind = other.kind(), "unexpected reply to a meta request"),
                Err(protocol::DecodeError::Version { got }) => return Err(version_refusal(run, got)),
                Err(e) => warn!(run = %run, "bad meta reply: {e}"),
            },
            Err(e) => {
                warn!(run = %run, "meta request failed: {}", String::from_utf8_lossy(&bus::payload_bytes(e.payload())))
            }
        }
    }
    Ok(None)
}

/// Evaluates a lease on `threads` threads, results in lease order.
async fn evaluate(problem: &Arc<dyn Problem>, items: Vec<WorkItem>, threads: usize) -> Vec<ResultItem> {
    let problem = Arc::clone(problem);
    tokio::task::spawn_blocking(move || {
        let lanes = common::simulate::LANES;
        let chunk = items.len().div_ceil(threads).div_ceil(lanes).max(1) * lanes;
        let evaluations: Vec<common::problems::Evaluation> = if chunk >= items.len() {
            // One chunk: evaluate on this (blocking-pool) thread.
            problem.evaluate_batch(&items.iter().map(|w| w.x.clone()).collect::<Vec<_>>())
        } else {
            std::thread::scope(|scope| {
                let handles: Vec<_> = items
                    .chunks(chunk)
                    .map(|part| {
                        let problem = &problem;
                        scope.spawn(move || {
                            problem.evaluate_batch(&part.iter().map(|w| w.x.clone()).collect::<Vec<_>>())
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .zip(items.chunks(chunk))
                    .flat_map(|(h, part)| {
                        h.join().unwrap_or_else(|_| vec![Err("the evaluation panicked".into()); part.len()])
                    })
                    .collect()
            })
        };
        items
            .iter()
            .zip(evaluations)
            .map(|(w, evaluation)| ResultItem { generation: w.generation, index: w.index, evaluation })
            .collect()
    })
    .await
    .expect("the evaluation task does not panic")
}

/// Is the run's coordinator still announced on the bus?
async fn coordinator_alive(session: &zenoh::Session, run: &str) -> bool {
    match session.liveliness().get(keys::coordinator(run)).timeout(Duration::from_secs(1)).await {
        Ok(replies) => {
            let mut alive = false;
            while let Ok(reply) = replies.recv_async().await {
                alive |= reply.result().is_ok();
            }
            alive
        }
        Err(_) => false,
    }
}

#[allow(clippy::too_many_arguments)]
async fn serve_run(
    session: &zenoh::Session,
    run: &str,
    wid: &str,
    threads: usize,
    options: &WorkerOptions,
    mut carry: Option<ResultBatch>,
    mut shutdown: Shutdown<'_>,
) -> Result<RunEnd> {
    let Some((problem, digest)) = fetch_meta(session, run).await? else {
        return Ok(RunEnd::Lost(carry));
    };
    let _token =
        session.liveliness().declare_token(keys::worker(run, wid)).await.map_err(|e| anyhow::anyhow!("{e}"))?;
    info!(run = %run, problem = %problem.id(), "serving run");
    let mut seconds_per_candidate = 0.0f64;
    let (mut n_leases, mut n_evaluated, mut busy_seconds) = (0u64, 0u64, 0.0f64);
    let mut silent_since: Option<Instant> = None;
    let mut backoff = Duration::from_millis(50);
    loop {
        let request = PullRequest {
            worker: wid.to_string(),
            threads: threads as u32,
            problem_digest: digest,
            seconds_per_candidate,
            results: carry.clone(),
        };
        let get = session
            .get(keys::pull(run))
            .payload(protocol::encode(&Message::Pull(request)))
            .consolidation(ConsolidationMode::None)
            .timeout(options.pull_timeout);
        let reply = tokio::select! {
            _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
            reply = async {
                let replies = get.await.ok()?;
                replies.recv_async().await.ok()
            } => reply,
        };
        let message = match reply.as_ref().map(|r| r.result()) {
            Some(Ok(sample)) => protocol::decode(&bus::payload_bytes(sample.payload())),
            Some(Err(e)) => {
                let text = String::from_utf8_lossy(&bus::payload_bytes(e.payload())).to_string();
                if let Some(reason) = text.strip_prefix("refused: ") {
                    return Err(Refused { run: run.into(), reason: reason.into() }.into());
                }
                if text != "Timeout" {
                    warn!(run = %run, "pull failed: {text}");
                }
                Err(protocol::DecodeError::Malformed(text))
            }
            None => Err(protocol::DecodeError::Malformed("no reply".into())),
        };
        let message = match message {
            Ok(m) => {
                silent_since = None;
                backoff = Duration::from_millis(50);
                m
            }
            Err(protocol::DecodeError::Version { got }) => return Err(version_refusal(run, got)),
            Err(_) => {
                // No answer: the coordinator is gone, restarting, or the router is. Keep the results
                // and ask again, unless the coordinator's token stays gone.
                let since = *silent_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_secs(3) && !coordinator_alive(session, run).await {
                    return Ok(RunEnd::Lost(carry));
                }
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
                    _ = tokio::time::sleep(backoff) => {}
                }
                backoff = (backoff * 2).min(Duration::from_secs(1));
                continue;
            }
        };
        let acked = match &message {
            Message::Lease(l) => l.acked,
            Message::Wait(w) => w.acked,
            Message::Done(d) => d.acked,
            other => {
                warn!(run = %run, kind = other.kind(), "unexpected reply to a pull");
                continue;
            }
        };
        if acked.is_some() && acked == carry.as_ref().map(|c| c.lease) {
            carry = None;
        }
        match message {
            Message::Lease(lease) => {
                let n = lease.items.len();
                if n_leases == 0 {
                    info!(run = %run, candidates = n, "first lease");
                }
                tracing::debug!(run = %run, lease = lease.lease, candidates = n, "lease received");
                n_leases += 1;
                n_evaluated += n as u64;
                let start = Instant::now();
                let items = evaluate(&problem, lease.items, threads).await;
                // Thread-seconds per candidate over the whole run: the small first leases, whose
                // time is mostly overhead, weigh as little as their few candidates.
                busy_seconds += start.elapsed().as_secs_f64() * threads.min(n) as f64;
                seconds_per_candidate = busy_seconds / n_evaluated.max(1) as f64;
                // An unacknowledged older batch is dropped here: its candidates were re-leased.
                carry = Some(ResultBatch { lease: lease.lease, items });
            }
            Message::Wait(w) => {
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
                    _ = tokio::time::sleep(Duration::from_millis(w.retry_after_ms as u64)) => {}
                }
            }
            Message::Done(_) => {
                info!(run = %run, leases = n_leases, evaluated = n_evaluated, "run over");
                return Ok(RunEnd::Finished);
            }
            _ => unreachable!("filtered above"),
        }
    }
}
