//! The Zenoh evaluator: hands a generation's candidates to workers that pull them, and collects
//! the results, exactly once per (run, generation, candidate), whatever the workers do.
//!
//! One dispatcher task owns all state (pending candidates, leases, held pulls, workers) and reacts
//! to pulls, worker liveliness, commands from the run loop and a clock tick. The run loop talks to
//! it through channels, behind the same [`Evaluator`] seam as the in-process evaluator.
//!
//! Failure handling (see ARCHITECTURE.md): a worker's death (its liveliness token goes) re-queues
//! its lease at once; a hang or a partition is caught by the lease's deadline; results arriving
//! for a closed lease or generation are counted and dropped; a candidate whose leases died with
//! [`BusSettings::max_attempts`] workers is recorded as failed.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use serde::Serialize;
use tokio::sync::mpsc;
use tracing::{info, warn};
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use common::problems::{Evaluation, Problem, ProblemSpec};
use common::protocol::{self, DoneReply, LeaseReply, Message, PullRequest, RunMeta, WaitReply, WorkItem, keys};
use worker::bus::payload_bytes;

use crate::evaluator::Evaluator;
use crate::optimizer::{Candidate, CandidateId};

/// Tuning of the dispatcher.
#[derive(Clone, Debug)]
pub struct BusSettings {
    /// No lease deadline is shorter than this.
    pub lease_floor: Duration,
    /// Deadline of a lease whose cost nobody has measured yet.
    pub unmeasured_deadline: Duration,
    /// Compute time a lease aims at, per worker.
    pub target_lease_time: Duration,
    /// A pull with nothing to hand out is held this long, then answered `Wait`.
    pub hold: Duration,
    /// Leases of a candidate that may die with their worker before it is marked failed.
    pub max_attempts: u32,
    /// How long a worker that vanished while the router was away may take to come back before its
    /// leases count as lost with it.
    pub mass_loss_grace: Duration,
    /// Largest encoded lease, bytes (kept under Zenoh's 64 KiB batch, so no fragmentation).
    pub max_lease_bytes: usize,
    /// The session is a client of a router (`--connect`), which may restart.
    pub client_of_router: bool,
}

impl Default for BusSettings {
    fn default() -> Self {
        Self {
            lease_floor: Duration::from_secs(2),
            unmeasured_deadline: Duration::from_secs(60),
            target_lease_time: Duration::from_millis(50),
            hold: Duration::from_secs(1),
            max_attempts: 3,
            mass_loss_grace: Duration::from_secs(10),
            max_lease_bytes: 48 * 1024,
            client_of_router: false,
        }
    }
}

/// What happened on the bus, for logs, reports and tests.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct BusCounters {
    pub leases: u64,
    pub results: u64,
    /// Results for a candidate already recorded, from a lease still open.
    pub duplicates: u64,
    /// Results from an expired lease or a closed generation.
    pub late: u64,
    /// Candidates re-queued because their lease's deadline passed.
    pub requeued_deadline: u64,
    /// Candidates re-queued because their worker left the bus.
    pub requeued_lost_worker: u64,
    /// Candidates re-queued because this coordinator lost its router (their workers may be fine).
    pub requeued_router_lost: u64,
    /// Candidates marked failed after killing `max_attempts` workers.
    pub poisoned: u64,
    /// Messages refused, by kind (foreign, malformed, oversized, version, unexpected, digest).
    pub refused: BTreeMap<String, u64>,
    /// Workers ever seen.
    pub workers_seen: u64,
}

enum Command {
    Generation { generation: u32, items: Vec<WorkItem>, results: mpsc::UnboundedSender<(u32, Evaluation)> },
    Finish,
}

/// The coordinator's end of the bus.
pub struct ZenohEvaluator {
    runtime: Arc<tokio::runtime::Runtime>,
    run: String,
    commands: mpsc::UnboundedSender<Command>,
    counters: Arc<Mutex<BusCounters>>,
    alive_workers: Arc<Mutex<usize>>,
    dispatcher: Option<tokio::task::JoinHandle<()>>,
    _meta: tokio::task::JoinHandle<()>,
    _token: zenoh::liveliness::LivelinessToken,
    /// Kept open for as long as the run: the last handle's drop closes the session.
    session: zenoh::Session,
}

/// A fresh 128-bit run id from the OS's randomness (it names the run, it does not steer it).
pub fn new_run_id() -> String {
    let mut bytes = [0u8; 16];
    if let Ok(mut f) = std::fs::File::open("/dev/urandom") {
        let _ = std::io::Read::read_exact(&mut f, &mut bytes);
    }
    let time = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos());
    let mixed = u128::from_le_bytes(bytes) ^ time ^ ((std::process::id() as u128) << 64);
    format!("{mixed:032x}")
}

impl ZenohEvaluator {
    /// Announces a run on `session` and starts serving its pulls.
    pub fn start(
        runtime: Arc<tokio::runtime::Runtime>,
        session: zenoh::Session,
        run: String,
        problem: ProblemSpec,
        n_vars: usize,
        settings: BusSettings,
    ) -> Result<Self> {
        let counters = Arc::new(Mutex::new(BusCounters::default()));
        let alive_workers = Arc::new(Mutex::new(0));
        let (commands, command_rx) = mpsc::unbounded_channel();
        let meta =
            Message::Meta(RunMeta { run: run.clone(), problem_digest: protocol::problem_digest(&problem), problem });
        let digest = protocol::problem_digest(match &meta {
            Message::Meta(m) => &m.problem,
            _ => unreachable!(),
        });
        let (token, meta_task, dispatcher) = runtime.block_on(async {
            let zerr = |e: zenoh::Error| anyhow::anyhow!("{e}");
            let pulls = session
                .declare_queryable(keys::pull(&run))
                .complete(true)
                .with(zenoh::handlers::FifoChannel::new(4096))
                .await
                .map_err(zerr)?;
            let meta_queryable = session.declare_queryable(keys::meta(&run)).complete(true).await.map_err(zerr)?;
            let workers = session
                .liveliness()
                .declare_subscriber(keys::all_workers(&run))
                .history(true)
                .with(zenoh::handlers::FifoChannel::new(4096))
                .await
                .map_err(zerr)?;
            let meta_bytes = protocol::encode(&meta);
            let meta_task = tokio::spawn(async move {
                while let Ok(query) = meta_queryable.recv_async().await {
                    let _ = query.reply(query.key_expr().clone(), meta_bytes.clone()).await;
                }
            });
            let state = Dispatcher::new(
                run.clone(),
                digest,
                n_vars,
                settings,
                counters.clone(),
                alive_workers.clone(),
                session.clone(),
            );
            let dispatcher = tokio::spawn(state.run(pulls, workers, command_rx));
            // Announce the run last, once every queryable is in place.
            let token = session.liveliness().declare_token(keys::coordinator(&run)).await.map_err(zerr)?;
            anyhow::Ok((token, meta_task, dispatcher))
        })?;
        info!(run = %run, "run announced on the bus");
        Ok(Self {
            runtime,
            run,
            commands,
            counters,
            alive_workers,
            dispatcher: Some(dispatcher),
            _meta: meta_task,
            _token: token,
            session,
        })
    }

    pub fn counters(&self) -> BusCounters {
        self.counters.lock().expect("counters lock").clone()
    }

    pub fn alive_workers(&self) -> usize {
        *self.alive_workers.lock().expect("workers lock")
    }
}

impl Evaluator for ZenohEvaluator {
    fn evaluate(
        &mut self,
        _problem: &dyn Problem,
        candidates: &[Candidate],
        report: &mut dyn FnMut(CandidateId, Evaluation),
    ) -> Result<()> {
        let Some(first) = candidates.first() else { return Ok(()) };
        let generation = first.id.generation;
        let (tx, mut rx) = mpsc::unbounded_channel();
        let items: Vec<WorkItem> =
            candidates.iter().map(|c| WorkItem { generation, index: c.id.index, x: c.x.clone() }).collect();
        self.commands
            .send(Command::Generation { generation, items, results: tx })
            .map_err(|_| anyhow::anyhow!("the bus dispatcher has stopped"))?;
        let by_index: HashMap<u32, CandidateId> = candidates.iter().map(|c| (c.id.index, c.id)).collect();
        let mut received = 0;
        while received < candidates.len() {
            let Some((index, evaluation)) = self.runtime.block_on(rx.recv()) else {
                anyhow::bail!("the bus dispatcher stopped in generation {generation}");
            };
            let id = *by_index.get(&index).context("the dispatcher returned an unknown candidate")?;
            report(id, evaluation);
            received += 1;
        }
        Ok(())
    }

    fn describe(&self) -> String {
        format!("zenoh bus, run {}", self.run)
    }

    fn workers(&self) -> Option<usize> {
        Some(self.alive_workers())
    }

    fn publish_status(&self, status: &serde_json::Value) {
        let key = keys::status(&self.run);
        let text = status.to_string();
        let session = self.session.clone();
        // Best effort, off the run loop's path: a status that cannot be delivered is not retried.
        self.runtime.spawn(async move {
            let _ = session.put(key, text).encoding(zenoh::bytes::Encoding::APPLICATION_JSON).await;
        });
    }

    fn report(&self) -> Option<serde_json::Value> {
        let mut value = serde_json::to_value(self.counters()).ok()?;
        value["run"] = serde_json::Value::String(self.run.clone());
        Some(value)
    }

    fn finish(&mut self) {
        let _ = self.commands.send(Command::Finish);
        if let Some(d) = self.dispatcher.take() {
            // Let the workers' next pulls see `Done`.
            let _ = self.runtime.block_on(async { tokio::time::timeout(Duration::from_secs(3), d).await });
        }
    }
}

impl Drop for ZenohEvaluator {
    fn drop(&mut self) {
        if let Some(d) = self.dispatcher.take() {
            d.abort();
        }
        self._meta.abort();
    }
}

/// Why a lease's candidates go back to the queue.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Requeue {
    Deadline,
    WorkerLost,
    RouterLost,
}

struct Lease {
    worker: String,
    generation: u32,
    items: Vec<u32>,
    deadline: Instant,
}

struct GenerationState {
    generation: u32,
    items: Vec<WorkItem>,
    recorded: Vec<bool>,
    /// Leases of each candidate that died with their worker.
    deaths: Vec<u32>,
    pending: VecDeque<u32>,
    n_recorded: usize,
    results: mpsc::UnboundedSender<(u32, Evaluation)>,
}

struct WorkerState {
    seconds_per_candidate: f64,
}

struct HeldPull {
    query: Query,
    worker: String,
    threads: u32,
    acked: Option<u64>,
    since: Instant,
}

struct Dispatcher {
    run: String,
    digest: u64,
    n_vars: usize,
    settings: BusSettings,
    counters: Arc<Mutex<BusCounters>>,
    alive_count: Arc<Mutex<usize>>,
    generation: Option<GenerationState>,
    finished: bool,
    leases: HashMap<u64, Lease>,
    expired: HashSet<u64>,
    next_lease: u64,
    held: VecDeque<HeldPull>,
    alive: HashSet<String>,
    workers: HashMap<String, WorkerState>,
    /// Workers gone while we had lost the router: maybe only the router restarted.
    /// (since, their leases' items)
    suspects: HashMap<String, (Instant, Vec<u32>)>,
    /// Run-wide smoothed time per candidate per thread, s.
    seconds_per_candidate: Option<f64>,
    logged_refusals: HashSet<String>,
    last_idle_log: Option<Instant>,
    /// The coordinator's session, to tell a worker's death from our own loss of the router.
    session: zenoh::Session,
}

impl Dispatcher {
    fn new(
        run: String,
        digest: u64,
        n_vars: usize,
        settings: BusSettings,
        counters: Arc<Mutex<BusCounters>>,
        alive_count: Arc<Mutex<usize>>,
        session: zenoh::Session,
    ) -> Self {
        Self {
            run,
            digest,
            n_vars,
            settings,
            counters,
            alive_count,
            generation: None,
            finished: false,
            leases: HashMap::new(),
            expired: HashSet::new(),
            next_lease: 1,
            held: VecDeque::new(),
            alive: HashSet::new(),
            workers: HashMap::new(),
            suspects: HashMap::new(),
            seconds_per_candidate: None,
            logged_refusals: HashSet::new(),
            last_idle_log: None,
            session,
        }
    }

    fn count(&self, f: impl FnOnce(&mut BusCounters)) {
        f(&mut self.counters.lock().expect("counters lock"));
    }

    async fn run(
        mut self,
        pulls: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
        workers: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
        mut commands: mpsc::UnboundedReceiver<Command>,
    ) {
        let mut tick = tokio::time::interval(Duration::from_millis(100));
        let mut done_until: Option<Instant> = None;
        loop {
            tokio::select! {
                query = pulls.recv_async() => match query {
                    Ok(q) => self.on_pull(q).await,
                    Err(_) => break,
                },
                sample = workers.recv_async() => match sample {
                    Ok(s) => {
                        let router_lost = self.router_lost().await;
                        self.on_liveliness(s.key_expr().as_str(), s.kind(), router_lost)
                    }
                    Err(_) => break,
                },
                command = commands.recv(), if done_until.is_none() => match command {
                    Some(Command::Generation { generation, items, results }) => {
                        self.start_generation(generation, items, results);
                        self.serve_held().await;
                    }
                    Some(Command::Finish) | None => {
                        self.finished = true;
                        self.generation = None;
                        self.serve_held().await;
                        done_until = Some(Instant::now() + Duration::from_secs(2));
                    }
                },
                _ = tick.tick() => {
                    // After the run: serve `Done` until every worker has left, or 2 s.
                    if done_until.is_some_and(|t| Instant::now() > t || self.alive.is_empty()) {
                        break;
                    }
                    self.on_tick().await;
                }
            }
        }
    }

    fn start_generation(
        &mut self,
        generation: u32,
        items: Vec<WorkItem>,
        results: mpsc::UnboundedSender<(u32, Evaluation)>,
    ) {
        let n = items.len();
        // Leases of earlier generations are void: their results will count as late.
        self.expired.extend(self.leases.drain().map(|(id, _)| id));
        self.suspects.clear();
        self.generation = Some(GenerationState {
            generation,
            items,
            recorded: vec![false; n],
            deaths: vec![0; n],
            pending: (0..n as u32).collect(),
            n_recorded: 0,
            results,
        });
    }

    /// Records one result, exactly once per candidate of the open generation.
    fn record(&mut self, generation: u32, index: u32, evaluation: Evaluation, from_expired: bool) {
        let Some(state) = self.generation.as_mut().filter(|g| g.generation == generation) else {
            self.count(|c| c.late += 1);
            return;
        };
        let Some(slot) = state.recorded.get_mut(index as usize) else {
            self.count(|c| *c.refused.entry("unknown-candidate".into()).or_default() += 1);
            return;
        };
        if *slot {
            self.count(|c| if from_expired { c.late += 1 } else { c.duplicates += 1 });
            return;
        }
        *slot = true;
        state.n_recorded += 1;
        let _ = state.results.send((index, evaluation));
        self.count(|c| c.results += 1);
    }

    fn refuse_kind(&mut self, kind: &str, detail: &str) {
        self.count(|c| *c.refused.entry(kind.to_string()).or_default() += 1);
        if self.logged_refusals.insert(kind.to_string()) {
            warn!(run = %self.run, "ignoring a {kind} message on the pull key: {detail} (further ones are only counted)");
        }
    }

    async fn on_pull(&mut self, query: Query) {
        let bytes = query.payload().map(|p| payload_bytes(p).into_owned()).unwrap_or_default();
        let request = match protocol::decode(&bytes) {
            Ok(Message::Pull(r)) => r,
            Ok(other) => {
                self.refuse_kind("unexpected", other.kind());
                let _ = query.reply_err("bad request: expected a pull").await;
                return;
            }
            Err(e) => {
                self.refuse_kind(e.kind(), &e.to_string());
                let reply = match e {
                    protocol::DecodeError::Version { got } => format!(
                        "refused: this worker speaks protocol version {got}, the coordinator version {}",
                        protocol::PROTOCOL_VERSION
                    ),
                    other => format!("bad request: {other}"),
                };
                let _ = query.reply_err(reply).await;
                return;
            }
        };
        if request.problem_digest != self.digest {
            self.refuse_kind("digest", "the worker evaluates another problem");
            let _ = query.reply_err("refused: the worker's problem differs from this run's").await;
            return;
        }
        let PullRequest { worker, threads, seconds_per_candidate, results, .. } = request;
        if seconds_per_candidate > 0.0 && seconds_per_candidate.is_finite() {
            self.workers.entry(worker.clone()).or_insert(WorkerState { seconds_per_candidate }).seconds_per_candidate =
                seconds_per_candidate;
            self.seconds_per_candidate = Some(
                self.seconds_per_candidate.map_or(seconds_per_candidate, |s| 0.8 * s + 0.2 * seconds_per_candidate),
            );
        }
        let acked = results.as_ref().map(|b| b.lease);
        if let Some(batch) = results {
            let from_expired = self.expired.contains(&batch.lease);
            self.leases.remove(&batch.lease);
            for item in batch.items {
                self.record(item.generation, item.index, item.evaluation, from_expired);
            }
        }
        let held = HeldPull { query, worker, threads: threads.max(1), acked, since: Instant::now() };
        self.answer_or_hold(held).await;
    }

    /// Answers a pull with a lease if there is work, `Done` if the run is over, else holds it.
    async fn answer_or_hold(&mut self, pull: HeldPull) {
        if self.finished {
            let reply = Message::Done(DoneReply { acked: pull.acked });
            let _ = pull.query.reply(pull.query.key_expr().clone(), protocol::encode(&reply)).await;
            return;
        }
        if let Some(lease) = self.make_lease(&pull.worker, pull.threads, pull.acked) {
            let _ = pull.query.reply(pull.query.key_expr().clone(), protocol::encode(&Message::Lease(lease))).await;
            return;
        }
        self.held.push_back(pull);
    }

    async fn serve_held(&mut self) {
        for pull in std::mem::take(&mut self.held) {
            self.answer_or_hold(pull).await;
        }
    }

    fn lease_size(&self, worker: &str, threads: u32, pending: usize) -> usize {
        let per_candidate = self.workers.get(worker).map(|w| w.seconds_per_candidate).or(self.seconds_per_candidate);
        let by_time = match per_candidate {
            Some(s) if s > 0.0 => (threads as f64 * self.settings.target_lease_time.as_secs_f64() / s) as usize,
            // Unmeasured: a small first lease, to measure.
            _ => 2 * threads as usize,
        };
        let by_bytes = self.settings.max_lease_bytes / (8 * self.n_vars + 24);
        // Near the end of a generation, share the tail instead of giving it to one worker.
        let by_tail = pending.div_ceil(self.alive.len().max(1));
        by_time.min(by_bytes).min(by_tail).max(1)
    }

    fn make_lease(&mut self, worker: &str, threads: u32, acked: Option<u64>) -> Option<LeaseReply> {
        let pending = self.generation.as_ref()?.pending.len();
        if pending == 0 {
            return None;
        }
        let size = self.lease_size(worker, threads, pending);
        let state = self.generation.as_mut()?;
        let mut picked = Vec::with_capacity(size);
        while let Some(&i) = state.pending.front() {
            if state.recorded[i as usize] {
                state.pending.pop_front();
                continue;
            }
            // A candidate whose lease died with its worker goes out alone: if it kills workers,
            // it kills no other candidate's lease.
            if state.deaths[i as usize] > 0 {
                if picked.is_empty() {
                    picked.push(i);
                    state.pending.pop_front();
                }
                break;
            }
            if picked.len() == size {
                break;
            }
            picked.push(i);
            state.pending.pop_front();
        }
        if picked.is_empty() {
            return None;
        }
        let estimate = self.workers.get(worker).map(|w| w.seconds_per_candidate).or(self.seconds_per_candidate);
        let deadline = match estimate {
            Some(s) => {
                self.settings.lease_floor.max(Duration::from_secs_f64(5.0 * s * picked.len() as f64 / threads as f64))
            }
            None => self.settings.unmeasured_deadline,
        };
        let id = self.next_lease;
        self.next_lease += 1;
        let items: Vec<WorkItem> = picked.iter().map(|&i| state.items[i as usize].clone()).collect();
        self.leases.insert(
            id,
            Lease {
                worker: worker.to_string(),
                generation: state.generation,
                items: picked,
                deadline: Instant::now() + deadline,
            },
        );
        self.count(|c| c.leases += 1);
        Some(LeaseReply { acked, lease: id, items })
    }

    /// Puts a lease's unrecorded candidates back at the front of the queue.
    fn requeue(&mut self, items: &[u32], why: Requeue) {
        let died = why == Requeue::WorkerLost;
        let max_attempts = self.settings.max_attempts;
        let mut poisoned = Vec::new();
        let Some(state) = self.generation.as_mut() else { return };
        let mut requeued = 0;
        for &i in items.iter().rev() {
            if state.recorded[i as usize] {
                continue;
            }
            if died {
                state.deaths[i as usize] += 1;
                if state.deaths[i as usize] >= max_attempts {
                    poisoned.push(i);
                    continue;
                }
            }
            state.pending.push_front(i);
            requeued += 1;
        }
        let generation = state.generation;
        self.count(|c| match why {
            Requeue::WorkerLost => c.requeued_lost_worker += requeued,
            Requeue::Deadline => c.requeued_deadline += requeued,
            Requeue::RouterLost => c.requeued_router_lost += requeued,
        });
        for i in poisoned {
            warn!(run = %self.run, generation, candidate = i, "candidate lost {max_attempts} workers: marked failed");
            self.count(|c| c.poisoned += 1);
            let reason = format!("evaluation lost {max_attempts} workers (each died or vanished while evaluating it)");
            self.record(generation, i, Err(reason), false);
        }
    }

    /// True when this coordinator is a client that has lost its router: then workers vanish from
    /// its view without having died.
    async fn router_lost(&self) -> bool {
        self.settings.client_of_router && self.session.info().routers_zid().await.next().is_none()
    }

    fn on_liveliness(&mut self, key: &str, kind: SampleKind, router_lost: bool) {
        let Some(worker) = keys::worker_of(key).map(str::to_string) else { return };
        match kind {
            SampleKind::Put => {
                if self.alive.insert(worker.clone()) {
                    self.count(|c| c.workers_seen += 1);
                    info!(run = %self.run, worker = %worker, workers = self.alive.len(), "worker joined");
                }
                // Back within the grace: it was the router, not the worker. Its leases were re-queued
                // already; no death is counted.
                self.suspects.remove(&worker);
            }
            SampleKind::Delete => {
                if !self.alive.remove(&worker) {
                    return;
                }
                let lost: Vec<u64> =
                    self.leases.iter().filter(|(_, l)| l.worker == worker).map(|(&id, _)| id).collect();
                let mut items = Vec::new();
                for id in lost {
                    let lease = self.leases.remove(&id).expect("listed above");
                    self.expired.insert(id);
                    if self.generation.as_ref().is_some_and(|g| g.generation == lease.generation) {
                        items.extend(lease.items);
                    }
                }
                if items.is_empty() {
                    info!(run = %self.run, worker = %worker, workers = self.alive.len(), "worker left");
                } else {
                    warn!(run = %self.run, worker = %worker, workers = self.alive.len(), requeued = items.len(), "worker left holding a lease");
                }
                if router_lost && !items.is_empty() {
                    // We lost the router, not necessarily the worker. Re-queue now, judge later.
                    self.requeue(&items, Requeue::RouterLost);
                    self.suspects.insert(worker, (Instant::now(), items));
                } else {
                    self.requeue(&items, Requeue::WorkerLost);
                }
            }
        }
        *self.alive_count.lock().expect("workers lock") = self.alive.len();
    }

    async fn on_tick(&mut self) {
        let now = Instant::now();
        // Hung or cut-off workers: their leases' deadlines pass.
        let overdue: Vec<u64> = self.leases.iter().filter(|(_, l)| l.deadline <= now).map(|(&id, _)| id).collect();
        for id in overdue {
            let lease = self.leases.remove(&id).expect("listed above");
            self.expired.insert(id);
            warn!(run = %self.run, worker = %lease.worker, lease = id, "lease deadline passed: re-queueing {} candidates", lease.items.len());
            self.requeue(&lease.items, Requeue::Deadline);
        }
        // The last workers did not come back: their leases count as lost with them.
        let grace = self.settings.mass_loss_grace;
        let judged: Vec<String> =
            self.suspects.iter().filter(|(_, (t, _))| now - *t > grace).map(|(w, _)| w.clone()).collect();
        for worker in judged {
            let (_, items) = self.suspects.remove(&worker).expect("listed above");
            if let Some(state) = self.generation.as_mut() {
                for &i in &items {
                    if !state.recorded[i as usize] {
                        state.deaths[i as usize] += 1;
                    }
                }
            }
        }
        if !self.held.is_empty() {
            self.serve_held().await;
        }
        let hold = self.settings.hold;
        while self.held.front().is_some_and(|p| now - p.since >= hold) {
            let pull = self.held.pop_front().expect("checked");
            let reply = Message::Wait(WaitReply { acked: pull.acked, retry_after_ms: 0 });
            let _ = pull.query.reply(pull.query.key_expr().clone(), protocol::encode(&reply)).await;
        }
        let waiting = self.generation.as_ref().is_some_and(|g| g.n_recorded < g.items.len());
        if waiting && self.alive.is_empty() && self.last_idle_log.is_none_or(|t| t.elapsed() > Duration::from_secs(10))
        {
            let left = self.generation.as_ref().map_or(0, |g| g.items.len() - g.n_recorded);
            info!(run = %self.run, "waiting for workers: none connected, {left} candidates to evaluate");
            self.last_idle_log = Some(now);
        }
    }
}
