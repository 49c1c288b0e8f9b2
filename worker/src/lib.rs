//! The stateless worker: finds a run on the bus, builds its problem, pulls leases of candidates,
//! evaluates them on all its threads and hands the results back with its next pull.
//!
//! # Layout
//! - [`session`]: how a process joins the bus, and the Zenoh configuration made from that
//!   (shared with the coordinator).
//! - [`logging`]: log output of both binaries.
//! - [`serve`]: the worker loop, also run inside the coordinator in the in-process mode.
//!
//! A worker keeps no state a run depends on: the only thing it holds is the results of its
//! current lease until the coordinator acknowledges them. It survives a coordinator that dies (it
//! goes back to looking for a run) and a router that restarts (Zenoh reconnects; it resends).

pub mod logging;
pub mod session;

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use std::collections::HashMap;

use anyhow::Result;
use tracing::{info, warn};
use zenoh::query::ConsolidationMode;

use common::log_limit::{Level, LogLimiter};
use common::problems::{Problem, ProblemSpec};
use common::protocol::{self, Message, PullRequest, ResultBatch, ResultItem, RunMeta, WorkItem, keys, limits};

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

/// How serving one run ended badly.
enum RunError {
    /// This run cannot be served; others may.
    Refused(String),
    /// The session failed.
    Fatal(anyhow::Error),
}

impl From<anyhow::Error> for RunError {
    fn from(e: anyhow::Error) -> Self {
        RunError::Fatal(e)
    }
}

fn version_refusal(got: u32) -> RunError {
    RunError::Refused(format!(
        "the coordinator speaks protocol version {got}, this worker {}",
        protocol::PROTOCOL_VERSION
    ))
}

/// Runs this worker will not (or not yet) join again, each memory bounded: finished runs for
/// good; runs it could not serve, that gave no meta, or that gave it no work for long while other
/// runs were on the bus, for a while that doubles each time (an impostor can make a real run look
/// refused or silent, so nothing but a finished run is avoided forever).
#[derive(Default)]
struct RunMemory {
    finished: BoundedSet,
    /// Run: (avoided until, how long the last avoidance was).
    avoided: HashMap<String, (Instant, Duration)>,
}

/// Runs remembered per memory.
const REMEMBERED_RUNS: usize = 1024;
/// The longest a run is avoided for.
const LONGEST_AVOIDANCE: Duration = Duration::from_secs(600);

impl RunMemory {
    fn excludes(&self, run: &str) -> bool {
        self.finished.contains(run) || self.avoided.get(run).is_some_and(|(until, _)| Instant::now() < *until)
    }

    /// Avoids `run` for `first` (or twice as long as the last time, up to [`LONGEST_AVOIDANCE`]).
    fn avoid(&mut self, run: &str, first: Duration) {
        let now = Instant::now();
        if self.avoided.len() >= REMEMBERED_RUNS && !self.avoided.contains_key(run) {
            self.avoided.retain(|_, (until, _)| now < *until);
            if self.avoided.len() >= REMEMBERED_RUNS
                && let Some(soonest) = self.avoided.iter().min_by_key(|(_, (until, _))| *until).map(|(r, _)| r.clone())
            {
                self.avoided.remove(&soonest);
            }
        }
        let span = self.avoided.get(run).map_or(first, |(_, last)| (*last * 2).max(first)).min(LONGEST_AVOIDANCE);
        self.avoided.insert(run.to_string(), (now + span, span));
    }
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

/// A set that forgets its oldest entries beyond [`REMEMBERED_RUNS`].
#[derive(Default)]
struct BoundedSet {
    members: std::collections::HashSet<String>,
    order: std::collections::VecDeque<String>,
}

impl BoundedSet {
    fn insert(&mut self, run: &str) {
        if self.members.insert(run.to_string()) {
            self.order.push_back(run.to_string());
            while self.order.len() > REMEMBERED_RUNS {
                if let Some(old) = self.order.pop_front() {
                    self.members.remove(&old);
                }
            }
        }
    }

    fn contains(&self, run: &str) -> bool {
        self.members.contains(run)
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
    let mut carry: Option<(String, ResultBatch)> = None;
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
        let kept = carry.take().filter(|(r, _)| *r == run).map(|(_, batch)| batch);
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
                carry = unsent.map(|b| (run, b));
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

/// Runs a worker looks at at once when choosing one.
const PROBED_RUNS: usize = 64;

/// A run to serve and its problem: among the announced runs this worker does not avoid (or just
/// the one it is pinned to), up to [`PROBED_RUNS`] are asked for their problem at once, and one of
/// those that answered with a problem it can serve is picked at random (which spreads workers over
/// concurrent runs). Runs that do not answer, or that it cannot serve, are avoided for a while, so
/// many silent or bad announcements cost a round each, not a timeout each. `Err` when the worker
/// is pinned to a run (`--run` or `--once`) it cannot serve.
async fn find_run(
    session: &zenoh::Session,
    options: &WorkerOptions,
    memory: &mut RunMemory,
    warnings: &mut Warnings,
) -> Result<Option<(String, Served)>, Refused> {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(2)).await else {
        return Ok(None);
    };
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
    runs.retain(|r| !memory.excludes(r) && options.run.as_ref().is_none_or(|w| w == r));
    let random = std::collections::hash_map::RandomState::new();
    runs.sort_by_key(|r| std::hash::BuildHasher::hash_one(&random, r));
    runs.truncate(PROBED_RUNS);
    let mut probes = tokio::task::JoinSet::new();
    for run in runs {
        let (session, allow) = (session.clone(), options.allow_aborting_problems);
        probes.spawn(async move {
            let outcome = fetch_meta(&session, &run, allow).await;
            (run, outcome)
        });
    }
    let mut servable = Vec::new();
    while let Some(Ok((run, (outcome, problems)))) = probes.join_next().await {
        for (reason, text) in problems {
            warnings.warn(&run, reason, || text);
        }
        match outcome {
            Ok(Some(served)) => servable.push((run, served)),
            Ok(None) => memory.avoid(&run, Duration::from_secs(10)),
            Err(RunError::Refused(reason)) => {
                if options.run.is_some() || options.once {
                    return Err(Refused { run, reason });
                }
                warn!(run = %run, "skipping this run: {reason}");
                memory.avoid(&run, Duration::from_secs(600));
            }
            Err(RunError::Fatal(e)) => warnings.warn(&run, "meta-failed", || format!("meta request failed: {e:#}")),
        }
    }
    Ok(servable.into_iter().next())
}

enum RunEnd {
    Finished,
    Shutdown,
    /// No lease for a long while, and other runs are on the bus.
    NoWork,
    /// The coordinator went away; the results not yet delivered, if any.
    Lost(Option<ResultBatch>),
}

/// A run's problem, built and checked.
struct Served {
    problem: Arc<dyn Problem>,
    digest: u64,
    bounds: Vec<(f64, f64)>,
}

/// Fetches the run's problem and builds it, refusing one it cannot or may not serve; `None` when
/// nobody answered. Also what went wrong on the way, to be logged (rate-limited) by the caller.
async fn fetch_meta(
    session: &zenoh::Session,
    run: &str,
    allow_aborting_problems: bool,
) -> (Result<Option<Served>, RunError>, Vec<(&'static str, String)>) {
    let mut problems = Vec::new();
    let replies =
        match session.get(keys::meta(run)).consolidation(ConsolidationMode::None).timeout(Duration::from_secs(2)).await
        {
            Ok(r) => r,
            Err(e) => return (Err(RunError::Fatal(anyhow::anyhow!("{e}"))), problems),
        };
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => match protocol::decode(&session::payload_bytes(sample.payload())) {
                Ok(Message::Meta(meta)) => return (build_problem(run, meta, allow_aborting_problems).await, problems),
                Ok(other) => {
                    problems.push(("meta-unexpected", format!("a {} message answered a meta request", other.kind())))
                }
                Err(protocol::DecodeError::Version { got }) => return (Err(version_refusal(got)), problems),
                Err(e) => problems.push(("meta-bad", format!("bad meta reply: {e}"))),
            },
            Err(e) => {
                let text = protocol::printable(&String::from_utf8_lossy(&session::payload_bytes(e.payload())), 200);
                if text != "Timeout" {
                    problems.push(("meta-failed", format!("meta request failed: {text}")));
                }
            }
        }
    }
    (Ok(None), problems)
}

/// A run's meta made into the problem to serve, refusing one this worker cannot or may not serve.
async fn build_problem(run: &str, meta: RunMeta, allow_aborting_problems: bool) -> Result<Option<Served>, RunError> {
    if meta.run != run {
        return Err(RunError::Refused("its meta names another run".into()));
    }
    if meta.problem_digest != protocol::problem_digest(&meta.problem) {
        return Err(RunError::Refused("the problem's digest does not match its content".into()));
    }
    if let ProblemSpec::Diagnostic(d) = &meta.problem
        && d.abort_below.is_some()
        && !allow_aborting_problems
    {
        return Err(RunError::Refused(
            "its problem aborts the evaluating process, and this worker was not started with --allow-aborting-problems"
                .into(),
        ));
    }
    let spec = meta.problem.clone();
    let problem = tokio::task::spawn_blocking(move || spec.build())
        .await
        .map_err(|e| RunError::Fatal(e.into()))?
        .map_err(|e| RunError::Refused(format!("cannot build its problem: {e}")))?;
    let bounds = problem.bounds();
    Ok(Some(Served { problem: Arc::from(problem), digest: meta.problem_digest, bounds }))
}

/// A lease must fit the problem: 1 to [`limits::MAX_LEASE_ITEMS`] candidates of the right length,
/// every variable finite and within its bounds.
fn check_lease(items: &[WorkItem], bounds: &[(f64, f64)]) -> Result<(), String> {
    if items.is_empty() || items.len() > limits::MAX_LEASE_ITEMS {
        return Err(format!("a lease of {} candidates (1 to {} expected)", items.len(), limits::MAX_LEASE_ITEMS));
    }
    for item in items {
        if item.x.len() != bounds.len() {
            return Err(format!("a candidate of {} variables, the problem has {}", item.x.len(), bounds.len()));
        }
        for (i, (&v, &(lo, hi))) in item.x.iter().zip(bounds).enumerate() {
            if !(v.is_finite() && lo <= v && v <= hi) {
                return Err(format!("variable {i} of a candidate is {v}, outside [{lo}, {hi}]"));
            }
        }
    }
    Ok(())
}

/// Evaluates a lease on `threads` threads with the engine `--direct` uses; results in lease order.
async fn evaluate(problem: &Arc<dyn Problem>, items: Vec<WorkItem>, threads: usize) -> Vec<ResultItem> {
    let problem = Arc::clone(problem);
    tokio::task::spawn_blocking(move || {
        let xs: Vec<Vec<f64>> = items.iter().map(|w| w.x.clone()).collect();
        let evaluations = common::parallel::evaluate_in_parallel(problem.as_ref(), &xs, threads);
        items
            .iter()
            .zip(evaluations)
            .map(|(w, evaluation)| ResultItem {
                generation: w.generation,
                index: w.index,
                evaluation: evaluation.map_err(protocol::bounded_reason),
            })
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
/// Who this worker is on the bus.
struct Me<'a> {
    name: &'a str,
    /// The secret `name` certifies.
    key: u128,
    threads: usize,
}

/// How long a worker waits without a lease before it tries other runs on the bus.
const IDLE_BEFORE_LOOKING_ELSEWHERE: Duration = Duration::from_secs(30);
/// A coordinator's `retry_after_ms` is capped at this (a fake one could say 49 days).
const LONGEST_WAIT: Duration = Duration::from_secs(2);

/// True when a run other than `run` is announced on the bus.
async fn other_runs(session: &zenoh::Session, run: &str) -> bool {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(1)).await else {
        return false;
    };
    let mut other = false;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            other |= keys::run_of_coordinator(sample.key_expr().as_str()).is_some_and(|r| r != run);
        }
    }
    other
}

#[allow(clippy::too_many_arguments)]
async fn serve_run(
    session: &zenoh::Session,
    run: &str,
    served: Served,
    me: &Me<'_>,
    options: &WorkerOptions,
    mut carry: Option<ResultBatch>,
    warnings: &mut Warnings,
    mut shutdown: Shutdown<'_>,
) -> Result<RunEnd, RunError> {
    let (wid, threads) = (me.name, me.threads);
    let Served { problem, digest, bounds } = served;
    let _token = session
        .liveliness()
        .declare_token(keys::worker(run, wid))
        .await
        .map_err(|e| RunError::Fatal(anyhow::anyhow!("{e}")))?;
    info!(run = %run, problem = %problem.id(), "serving run");
    let mut seconds_per_candidate = 0.0f64;
    let (mut n_leases, mut n_evaluated, mut busy_seconds) = (0u64, 0u64, 0.0f64);
    let mut silent_since: Option<Instant> = None;
    let mut backoff = Duration::from_millis(50);
    let (mut last_lease, mut last_check) = (Instant::now(), Instant::now());
    loop {
        let request = PullRequest {
            worker: wid.to_string(),
            key: me.key,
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
            Some(Ok(sample)) => protocol::decode(&session::payload_bytes(sample.payload())),
            Some(Err(e)) => {
                let text = String::from_utf8_lossy(&session::payload_bytes(e.payload())).to_string();
                if let Some(reason) = text.strip_prefix("refused: ") {
                    return Err(RunError::Refused(format!(
                        "the coordinator refused it: {}",
                        protocol::printable(reason, 200)
                    )));
                }
                if text != "Timeout" {
                    let text = protocol::printable(&text, 200);
                    warnings.warn(run, "pull-failed", || format!("pull failed: {text}"));
                }
                Err(protocol::DecodeError::Malformed(text))
            }
            None => Err(protocol::DecodeError::Malformed("no reply".into())),
        };
        // Only a lease, a wait or the end answer a pull; anything else counts as no answer.
        let message = message.and_then(|m| match m {
            Message::Lease(_) | Message::Wait(_) | Message::Done(_) => Ok(m),
            other => {
                let kind = other.kind();
                warnings.warn(run, "unexpected", || format!("a {kind} message answered a pull"));
                Err(protocol::DecodeError::Malformed(kind.into()))
            }
        });
        let message = match message {
            Ok(m) => {
                silent_since = None;
                backoff = Duration::from_millis(50);
                m
            }
            Err(protocol::DecodeError::Version { got }) => return Err(version_refusal(got)),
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
            _ => unreachable!("only these pass the filter above"),
        };
        if acked.is_some() && acked == carry.as_ref().map(|c| c.lease) {
            carry = None;
        }
        match message {
            Message::Lease(lease) => {
                last_lease = Instant::now();
                check_lease(&lease.items, &bounds)
                    .map_err(|e| RunError::Refused(format!("the coordinator sent a lease out of bounds: {e}")))?;
                let n = lease.items.len();
                if n_leases == 0 {
                    info!(run = %run, candidates = n, "first lease");
                }
                tracing::debug!(run = %run, lease = %lease.lease, candidates = n, "lease received");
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
                // Waiting is not serving: now and then, check that the run is still there, and
                // after long without work, whether another run has some.
                if last_check.elapsed() > Duration::from_secs(10) {
                    last_check = Instant::now();
                    if !coordinator_alive(session, run).await {
                        return Ok(RunEnd::Lost(carry));
                    }
                    if last_lease.elapsed() > IDLE_BEFORE_LOOKING_ELSEWHERE
                        && carry.is_none()
                        && options.run.is_none()
                        && other_runs(session, run).await
                    {
                        return Ok(RunEnd::NoWork);
                    }
                }
                let wait = Duration::from_millis(w.retry_after_ms as u64).min(LONGEST_WAIT);
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
                    _ = tokio::time::sleep(wait) => {}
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
