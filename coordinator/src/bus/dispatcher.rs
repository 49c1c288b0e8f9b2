//! The dispatcher: every decision the coordinator's end of the bus makes, as a pure state machine.
//! Events go in (a pull with the results it carries, a worker's liveliness token appearing or
//! vanishing, a new generation, the end of the run, a clock tick) and actions come out (replies to
//! pulls, recorded results, log lines). It never touches Zenoh, threads or a clock: the time is an
//! argument, so tests drive it with a fake one. [`super`] is the thin Zenoh adapter around it.
//!
//! Nothing a participant sends is trusted. What holds whatever arrives (checked after every step
//! of random interleavings of honest and hostile workers by `tests/dispatcher_model.rs`):
//! - each candidate of a generation is recorded exactly once, and only from a lease that
//!   contained it and was issued to the worker handing it in (lease ids are 128 random bits);
//! - every pull is answered exactly once: a lease, `Wait`, `Done`, or an error;
//! - a generation completes while one honest worker lives: candidates of a lease go back to the
//!   queue when its worker vanishes, its deadline passes, it is handed back without them, or the
//!   watchdog sees no progress;
//! - memory is O(population + `max_workers`): every table has a bound;
//! - no input panics it: every number from the wire is validated or clamped, deadline arithmetic
//!   saturates.

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet, VecDeque};
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha20Rng;
use serde::Serialize;

use common::problems::Evaluation;
use common::protocol::{
    self, DecodeError, DoneReply, LeaseId, LeaseReply, Message, PullRequest, ResultBatch, WaitReply, WorkItem, limits,
};

use common::log_limit::{Level, LogLimiter, LogLine};

/// Time on the dispatcher's clock: since an arbitrary start (the adapter's start, or a test's).
pub type Now = Duration;

/// The adapter's handle for a pull it holds (a Zenoh query) until the dispatcher answers it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct PullId(pub u64);

/// What results must look like: the problem's numbers of variables, objectives and constraints.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProblemShape {
    pub n_vars: usize,
    pub n_objectives: usize,
    pub n_constraints: usize,
}

/// Tuning of the dispatcher.
#[derive(Clone, Debug)]
pub struct DispatchSettings {
    /// No lease deadline is shorter than this.
    pub lease_floor: Duration,
    /// Deadline of a lease while nobody's speed has been measured in this run.
    pub unmeasured_deadline: Duration,
    /// No lease deadline is longer than this.
    pub max_deadline: Duration,
    /// A lease's deadline is this many times its expected time (at least `lease_floor`).
    pub deadline_factor: f64,
    /// Compute time a lease aims at, per worker.
    pub target_lease_time: Duration,
    /// A pull with nothing to hand out is held this long, then answered `Wait`.
    pub hold: Duration,
    /// At the tail of a generation, an idle worker gets a copy of another worker's lease once
    /// that lease is this old and three times its expected time (first result wins).
    pub speculate_after: Duration,
    /// Leases of a candidate that may die with their worker before it is marked failed.
    pub max_attempts: u32,
    /// How long a worker that vanished while the router was away may take to come back before its
    /// leases count as lost with it.
    pub mass_loss_grace: Duration,
    /// Largest encoded lease, bytes (kept under Zenoh's 64 KiB batch, so no fragmentation).
    pub max_lease_bytes: usize,
    /// Largest encoded results of one lease, bytes (well under the protocol's message limit).
    pub max_result_bytes: usize,
    /// Workers tracked at once; tokens beyond are ignored (counted).
    pub max_workers: usize,
    /// Active leases one worker may hold at once.
    pub max_leases_per_worker: usize,
    /// Pulls from workers whose token has not arrived yet that are held at once.
    pub max_tokenless_pulls: usize,
    /// A worker counts towards fair shares while it pulled within this window.
    pub activity_window: Duration,
    /// No progress for this long re-queues every lease of the generation. `None`: ten times the
    /// last generation's duration, at least `stall_floor`.
    pub stall_timeout: Option<Duration>,
    pub stall_floor: Duration,
    /// After the run, `Done` is served this long (or until every worker has left).
    pub done_linger: Duration,
    /// Log lines of one kind are written at most once per this period (the rest are counted).
    pub log_period: Duration,
    /// The session is a client of a router, which may restart.
    pub client_of_router: bool,
}

impl Default for DispatchSettings {
    fn default() -> Self {
        Self {
            lease_floor: Duration::from_secs(2),
            unmeasured_deadline: Duration::from_secs(60),
            max_deadline: Duration::from_secs(600),
            deadline_factor: 5.0,
            target_lease_time: Duration::from_millis(50),
            hold: Duration::from_secs(1),
            speculate_after: Duration::from_millis(500),
            max_attempts: 3,
            mass_loss_grace: Duration::from_secs(10),
            max_lease_bytes: 48 * 1024,
            max_result_bytes: 96 * 1024,
            max_workers: 16_384,
            max_leases_per_worker: 4,
            max_tokenless_pulls: 256,
            activity_window: Duration::from_secs(10),
            stall_timeout: None,
            stall_floor: Duration::from_secs(30),
            done_linger: Duration::from_secs(2),
            log_period: Duration::from_secs(10),
            client_of_router: false,
        }
    }
}

/// Something that happened, for the dispatcher to react to.
#[derive(Debug)]
pub enum Event {
    /// A pull arrived; `message` is what its bytes decoded to. It is answered now or later.
    Pull { pull: PullId, message: Result<Message, DecodeError> },
    /// A worker's liveliness token appeared (`name` as read from its key).
    WorkerAppeared { name: String },
    /// A worker's token vanished; `router_lost` when this coordinator had lost its router then.
    WorkerVanished { name: String, router_lost: bool },
    /// The run loop hands out a generation's candidates.
    Generation { generation: u32, items: Vec<WorkItem> },
    /// The run is over.
    Finish,
    /// Time passed.
    Tick,
}

/// Where a recorded result came from.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Source {
    /// Handed in under `lease`, by the worker it was issued to.
    Lease { lease: LeaseId, worker: Box<str> },
    /// Marked failed by the dispatcher: its leases died with `max_attempts` workers.
    Poisoned,
}

/// What the dispatcher wants done.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Answer a pull with a message.
    Reply {
        pull: PullId,
        message: Message,
    },
    /// Answer a pull with an error (`refused: ...` is permanent for the worker, `bad request: ...`
    /// is not).
    Refuse {
        pull: PullId,
        reason: String,
    },
    /// A candidate's result, recorded once.
    Record {
        generation: u32,
        index: u32,
        evaluation: Evaluation,
        source: Source,
    },
    Log(LogLine),
    /// The watchdog re-queued a stalled generation.
    Stalled,
    /// Ask the bus whether this worker has a liveliness token (a pull came from a name the
    /// dispatcher does not know: its token may be on its way, or was forgotten when the table was
    /// full); a token found comes back as [`Event::WorkerAppeared`].
    CheckToken {
        name: String,
    },
}

/// What happened on the bus, for logs, reports (`front.json`'s `transport`) and tests.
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
    /// Candidates re-queued because their lease was handed back without them.
    pub requeued_returned_without: u64,
    /// Candidates re-queued by the watchdog.
    pub requeued_stalled: u64,
    /// Times the watchdog found a generation without progress.
    pub stalls: u64,
    /// Candidates copied to an idle worker from a late lease at the tail of a generation.
    pub speculated: u64,
    /// Second results of a candidate whose bits differ from the first (a worker that lies, or
    /// evaluates another way).
    pub mismatches: u64,
    /// Candidates marked failed after killing `max_attempts` workers.
    pub poisoned: u64,
    /// Messages (or result items) refused, by reason.
    pub refused: BTreeMap<&'static str, u64>,
    /// Workers ever seen.
    pub workers_seen: u64,
}

/// Sizes of the dispatcher's tables, to check that they stay bounded.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Footprint {
    pub leases: usize,
    pub active_leases: usize,
    pub lease_items: usize,
    pub closed_leases: usize,
    pub workers: usize,
    pub held_pulls: usize,
    pub tokenless_pulls: usize,
    pub active_workers: usize,
    pub pending: usize,
}

/// What the status key shows about the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStatus {
    /// Workers whose liveliness token is present.
    pub workers: usize,
    /// The watchdog re-queued the current generation and no result has come since.
    pub stalled: bool,
}

/// Why a lease stops being active.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Loss {
    Deadline,
    /// Its worker vanished: a death of its candidates (`record`: the worker had a track record).
    WorkerLost {
        record: bool,
    },
    /// Its worker was forgotten (a full table): no death.
    Forgotten,
    RouterLost,
    Stalled,
}

/// How a worker leaves the table.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Departure {
    /// Its liveliness token vanished.
    Vanished { router_lost: bool },
    /// The table was full and it had nothing under way worth keeping.
    Forgotten,
}

struct Lease {
    worker: Box<str>,
    items: Vec<u32>,
    issued: Now,
    deadline: Now,
    /// Active: its candidates count as held. Overdue: they were re-queued, but a late result is
    /// still taken (first result wins).
    active: bool,
    /// Its place in the queue of overdue leases, once overdue.
    overdue_seq: Option<u64>,
    /// The lease it copies, or the copies made of it: when one stops being active, the others'
    /// candidates may be copyable again.
    related: Vec<LeaseId>,
}

/// A lease no longer open: only who held it, to acknowledge a resend and classify stray results.
struct ClosedLease {
    worker: Box<str>,
}

struct Generation {
    number: u32,
    items: Vec<WorkItem>,
    recorded: Vec<bool>,
    /// A digest of each recorded result, to notice a second result that differs.
    digests: Vec<u64>,
    /// Active leases holding each candidate.
    holders: Vec<u16>,
    in_pending: Vec<bool>,
    /// Leases of each candidate that died with their worker, and how many of those workers had a
    /// track record.
    deaths: Vec<u32>,
    record_deaths: Vec<u32>,
    /// When each candidate was last queued: one refused to every worker that pulled (see
    /// `take_pending`) for `hold` goes to anyone.
    queued_at: Vec<Now>,
    /// The worker (by a digest of its name) that last lost each candidate: its lease came back
    /// without it, passed its deadline, or was stalled. It is not given that candidate again
    /// while another worker is active, so a worker cannot keep a candidate from the others by
    /// taking it back each time it loses it.
    lost_by: Vec<Option<u64>>,
    pending: VecDeque<u32>,
    n_recorded: usize,
    started: Now,
    last_progress: Now,
}

impl Generation {
    fn push_pending(&mut self, i: u32, now: Now) {
        let k = i as usize;
        if !self.recorded[k] && self.holders[k] == 0 && !self.in_pending[k] {
            self.in_pending[k] = true;
            self.queued_at[k] = now;
            self.pending.push_front(i);
        }
    }

    fn is_complete(&self) -> bool {
        self.n_recorded == self.items.len()
    }
}

struct Worker {
    /// Its active leases.
    leases: Vec<LeaseId>,
    /// Candidates in them.
    outstanding: usize,
    /// Wall time per candidate measured on the coordinator's clock (issue to return), s.
    observed: Option<f64>,
    /// Its own claim, thread-seconds per candidate (clamped).
    claimed: Option<f64>,
    threads: u32,
    last_pull: Option<Now>,
    /// A lease of it passed its deadline or came back incomplete: one candidate per lease until a
    /// lease comes back whole and in time.
    probation: bool,
    /// Key of its held pull in `held`, if any.
    held: Option<(Now, PullId)>,
    /// It pulled during this run and has not been told `Done` yet.
    owed_done: bool,
    /// It has handed back a whole lease in time: its death counts against a candidate, and it may
    /// evaluate candidates that killed others.
    record: bool,
}

struct HeldPull {
    pull: PullId,
    worker: Box<str>,
    threads: u32,
    claimed: Option<f64>,
    acked: Option<LeaseId>,
    /// When it arrived: it is answered `Wait` `hold` after this, however often it was re-held.
    since: Now,
}

/// The state machine. See the module's documentation.
pub struct Dispatcher {
    run: String,
    digest: u64,
    shape: ProblemShape,
    settings: DispatchSettings,
    ids: ChaCha20Rng,
    generation: Option<Generation>,
    finished_at: Option<Now>,
    /// Open leases of the current generation (active and overdue).
    leases: HashMap<LeaseId, Lease>,
    /// Active leases by deadline.
    deadlines: BTreeSet<(Now, LeaseId)>,
    /// Overdue leases, oldest first, and the candidates they name (evicted beyond a budget).
    overdue: BTreeMap<u64, LeaseId>,
    overdue_items: usize,
    next_overdue_seq: u64,
    /// Active leases that may still have a candidate to copy at a generation's tail, oldest first
    /// (pruned lazily: one found with nothing to copy leaves until a related lease changes).
    copyable: BTreeSet<(Now, LeaseId)>,
    closed: HashMap<LeaseId, ClosedLease>,
    closed_order: VecDeque<LeaseId>,
    workers: HashMap<Box<str>, Worker>,
    /// Workers in the order they joined, to find an idle one to forget when the table is full
    /// (a forgotten worker that pulls again is looked up on the bus: [`Action::CheckToken`]).
    join_order: VecDeque<Box<str>>,
    /// Workers by the time of their last pull, for the count of active ones.
    activity: BTreeSet<(Now, Box<str>)>,
    held: BTreeMap<(Now, PullId), HeldPull>,
    /// Pulls of names whose token has not been seen (yet).
    tokenless: BTreeMap<(Now, PullId), HeldPull>,
    /// Workers gone while we had lost the router: maybe only the router restarted.
    suspects: HashMap<Box<str>, (Now, Vec<u32>)>,
    /// The workers' measured wall times per candidate (as `f64` bits, which order like the
    /// numbers for these non-negative values), with how many workers have each: the fastest sets
    /// what a lease is expected to take when its own worker is unmeasured. A slow worker, honest or
    /// not, cannot raise it.
    speeds: BTreeMap<u64, usize>,
    /// Workers present that have handed back a whole lease in time, and when one of them last
    /// pulled: while one is around, it judges candidates that killed others.
    record_holders: usize,
    last_record_pull: Option<Now>,
    /// Keys the digests of worker names in `lost_by`.
    names: std::hash::RandomState,
    last_generation_time: Option<Duration>,
    /// The previous generation's number and the digests of its results, to compare late ones.
    past: Option<(u32, Vec<u64>)>,
    stalled: bool,
    counters: BusCounters,
    log: LogLimiter,
    joined_since_summary: u64,
    left_since_summary: u64,
    last_summary: Option<Now>,
    last_idle_log: Option<Now>,
    /// Lines and records made while handling an event, appended to its actions at the end.
    out_log: Vec<LogLine>,
    records: Vec<Action>,
}

/// Lease ids are drawn from a ChaCha20 stream the adapter seeds from the OS.
fn next_id(ids: &mut ChaCha20Rng) -> LeaseId {
    LeaseId(((ids.next_u64() as u128) << 64) | ids.next_u64() as u128)
}

/// `seconds` as a duration, saturating at `max` (and 0 for anything not positive).
fn saturating_duration(seconds: f64, max: Duration) -> Duration {
    if seconds.is_nan() || seconds <= 0.0 {
        return Duration::ZERO;
    }
    Duration::try_from_secs_f64(seconds).map_or(max, |d| d.min(max))
}

impl Dispatcher {
    pub fn new(run: String, digest: u64, shape: ProblemShape, settings: DispatchSettings, ids: ChaCha20Rng) -> Self {
        let log = LogLimiter::new(settings.log_period);
        Self {
            run,
            digest,
            shape,
            settings,
            ids,
            generation: None,
            finished_at: None,
            leases: HashMap::new(),
            deadlines: BTreeSet::new(),
            overdue: BTreeMap::new(),
            overdue_items: 0,
            next_overdue_seq: 0,
            copyable: BTreeSet::new(),
            closed: HashMap::new(),
            closed_order: VecDeque::new(),
            workers: HashMap::new(),
            join_order: VecDeque::new(),
            activity: BTreeSet::new(),
            held: BTreeMap::new(),
            tokenless: BTreeMap::new(),
            suspects: HashMap::new(),
            speeds: BTreeMap::new(),
            record_holders: 0,
            last_record_pull: None,
            names: std::hash::RandomState::new(),
            last_generation_time: None,
            past: None,
            stalled: false,
            counters: BusCounters::default(),
            log,
            joined_since_summary: 0,
            left_since_summary: 0,
            last_summary: None,
            last_idle_log: None,
            out_log: Vec::new(),
            records: Vec::new(),
        }
    }

    pub fn counters(&self) -> &BusCounters {
        &self.counters
    }

    pub fn status(&self) -> BusStatus {
        BusStatus { workers: self.workers.len(), stalled: self.stalled }
    }

    pub fn footprint(&self) -> Footprint {
        Footprint {
            leases: self.leases.len(),
            active_leases: self.deadlines.len(),
            lease_items: self.leases.values().map(|l| l.items.len()).sum(),
            closed_leases: self.closed.len(),
            workers: self.workers.len(),
            held_pulls: self.held.len(),
            tokenless_pulls: self.tokenless.len(),
            active_workers: self.activity.len(),
            pending: self.generation.as_ref().map_or(0, |g| g.pending.len()),
        }
    }

    /// The run is over and every worker that took part has been told so (or has left, or the
    /// linger has passed). Tokens that never pulled are not waited for.
    pub fn is_done(&self, now: Now) -> bool {
        self.finished_at.is_some_and(|t| {
            !self.workers.values().any(|w| w.owed_done) || now.saturating_sub(t) >= self.settings.done_linger
        })
    }

    /// Reacts to one event; the actions it takes are appended to `out`.
    pub fn handle(&mut self, now: Now, event: Event, out: &mut Vec<Action>) {
        match event {
            Event::Pull { pull, message } => self.on_pull(now, pull, message, out),
            Event::WorkerAppeared { name } => self.on_appeared(now, name, out),
            Event::WorkerVanished { name, router_lost } => self.on_vanished(now, &name, router_lost, out),
            Event::Generation { generation, items } => self.start_generation(now, generation, items, out),
            Event::Finish => self.finish(now, out),
            Event::Tick => self.on_tick(now, out),
        }
        out.append(&mut self.records);
        out.extend(self.out_log.drain(..).map(Action::Log));
    }

    fn refuse_count(&mut self, reason: &'static str, n: u64) {
        *self.counters.refused.entry(reason).or_default() += n;
    }

    /// Counts a refusal and logs it (rate-limited per reason).
    fn refused(&mut self, now: Now, reason: &'static str, n: u64, detail: impl FnOnce() -> String) {
        self.refuse_count(reason, n);
        let run = &self.run;
        self.log.log(
            now,
            Level::Warn,
            reason,
            || format!("run {run}: refused ({reason}): {}", detail()),
            &mut self.out_log,
        );
    }

    fn warn(&mut self, now: Now, reason: &'static str, text: impl FnOnce() -> String) {
        let run = &self.run;
        self.log.log(now, Level::Warn, reason, || format!("run {run}: {}", text()), &mut self.out_log);
    }

    fn start_generation(&mut self, now: Now, number: u32, items: Vec<WorkItem>, out: &mut Vec<Action>) {
        if let Some(previous) = &self.generation {
            self.last_generation_time = Some(now.saturating_sub(previous.started));
            self.past = Some((previous.number, previous.digests.clone()));
        }
        // Leases of the previous generation are closed: their results will count as late. A
        // worker still holding one active (its candidates had to be copied to others) is put on
        // probation: one candidate per lease until one comes back whole and in time.
        let open: Vec<LeaseId> = self.leases.keys().copied().collect();
        for id in open {
            if let Some(lease) = self.close_lease(id)
                && lease.active
                && let Some(w) = self.workers.get_mut(&lease.worker)
            {
                w.probation = true;
            }
        }
        self.overdue.clear();
        self.overdue_items = 0;
        self.copyable.clear();
        self.suspects.clear();
        self.stalled = false;
        let n = items.len();
        self.generation = Some(Generation {
            number,
            items,
            recorded: vec![false; n],
            digests: vec![0; n],
            holders: vec![0; n],
            in_pending: vec![true; n],
            queued_at: vec![now; n],
            deaths: vec![0; n],
            record_deaths: vec![0; n],
            lost_by: vec![None; n],
            pending: (0..n as u32).collect(),
            n_recorded: 0,
            started: now,
            last_progress: now,
        });
        self.serve_held(now, out);
    }

    fn finish(&mut self, now: Now, out: &mut Vec<Action>) {
        self.finished_at = Some(now);
        let open: Vec<LeaseId> = self.leases.keys().copied().collect();
        for id in open {
            self.close_lease(id);
        }
        self.generation = None;
        for (_, held) in std::mem::take(&mut self.held).into_iter().chain(std::mem::take(&mut self.tokenless)) {
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.owed_done = false;
            }
            out.push(Action::Reply { pull: held.pull, message: Message::Done(DoneReply { acked: held.acked }) });
        }
        for w in self.workers.values_mut() {
            w.held = None;
        }
    }

    /// Removes a lease from the open table (whatever its state) and remembers who held it.
    fn close_lease(&mut self, id: LeaseId) -> Option<Lease> {
        let lease = self.leases.remove(&id)?;
        if lease.active {
            self.deactivate(id, &lease);
        } else {
            self.overdue_items -= lease.items.len();
        }
        if let Some(seq) = lease.overdue_seq {
            self.overdue.remove(&seq);
        }
        self.closed.insert(id, ClosedLease { worker: lease.worker.clone() });
        self.closed_order.push_back(id);
        // Closed leases only serve acknowledgements: keep the most recent few.
        let cap = 2 * self.generation.as_ref().map_or(0, |g| g.items.len()) + 2 * self.settings.max_workers.min(4096);
        while self.closed_order.len() > cap.max(64) {
            if let Some(old) = self.closed_order.pop_front() {
                self.closed.remove(&old);
            }
        }
        Some(lease)
    }

    /// Bookkeeping of an active lease that stops being active: its worker's share and deadline,
    /// its candidates' holder counts.
    fn deactivate(&mut self, id: LeaseId, lease: &Lease) {
        self.deadlines.remove(&(lease.deadline, id));
        self.copyable.remove(&(lease.issued, id));
        // What this lease held may now be held once only, by a related lease: copyable again.
        for other in &lease.related {
            if let Some(l) = self.leases.get(other)
                && l.active
            {
                self.copyable.insert((l.issued, *other));
            }
        }
        if let Some(w) = self.workers.get_mut(&lease.worker) {
            w.leases.retain(|l| *l != id);
            w.outstanding = w.outstanding.saturating_sub(lease.items.len());
        }
        if let Some(g) = self.generation.as_mut() {
            for &i in &lease.items {
                g.holders[i as usize] = g.holders[i as usize].saturating_sub(1);
            }
        }
    }

    /// An active lease's candidates go back to the queue; the lease stays open (overdue) so a late
    /// result is still taken.
    fn lose_lease(&mut self, now: Now, id: LeaseId, why: Loss) -> Vec<u32> {
        let Some(mut lease) = self.leases.remove(&id) else { return vec![] };
        if !lease.active {
            self.leases.insert(id, lease);
            return vec![];
        }
        self.deactivate(id, &lease);
        lease.active = false;
        lease.overdue_seq = Some(self.next_overdue_seq);
        self.overdue.insert(self.next_overdue_seq, id);
        self.next_overdue_seq += 1;
        let items = lease.items.clone();
        let loser = self.name_digest(&lease.worker);
        if let Some(g) = self.generation.as_mut() {
            for &i in &items {
                g.lost_by[i as usize] = Some(loser);
            }
        }
        self.overdue_items += items.len();
        self.leases.insert(id, lease);
        // Overdue leases are kept within a budget of twice the generation's candidates.
        let budget = 2 * self.generation.as_ref().map_or(0, |g| g.items.len());
        while self.overdue_items > budget {
            let Some((_, old)) = self.overdue.pop_first() else { break };
            if let Some(l) = self.leases.get_mut(&old) {
                l.overdue_seq = None;
            }
            self.close_lease(old);
        }
        self.requeue(now, &items, why);
        items
    }

    /// Puts candidates that nobody holds any more back at the front of the queue; with a worker
    /// death, counts it against each, and marks failed those that reached `max_attempts`.
    fn requeue(&mut self, now: Now, items: &[u32], why: Loss) {
        let max_attempts = self.settings.max_attempts;
        let Some(g) = self.generation.as_mut() else { return };
        let mut requeued = 0;
        let mut poisoned = Vec::new();
        for &i in items.iter().rev() {
            let k = i as usize;
            if g.recorded[k] || g.holders[k] > 0 {
                continue;
            }
            if let Loss::WorkerLost { record } = why {
                g.deaths[k] += 1;
                g.record_deaths[k] += u32::from(record);
                // Fresh names that vanish on purpose cannot get a candidate marked failed: one of
                // its deaths at least must be of a worker with a track record.
                if g.deaths[k] >= max_attempts && g.record_deaths[k] > 0 {
                    poisoned.push(i);
                    continue;
                }
            }
            if !g.in_pending[k] {
                requeued += 1;
            }
            g.push_pending(i, now);
        }
        let generation = g.number;
        match why {
            Loss::WorkerLost { .. } | Loss::Forgotten => self.counters.requeued_lost_worker += requeued,
            Loss::Deadline => self.counters.requeued_deadline += requeued,
            Loss::RouterLost => self.counters.requeued_router_lost += requeued,
            Loss::Stalled => self.counters.requeued_stalled += requeued,
        }
        for i in poisoned {
            self.counters.poisoned += 1;
            let run = &self.run;
            self.log.log(
                now,
                Level::Warn,
                "poisoned",
                || {
                    format!(
                        "run {run}: generation {generation}, candidate {i} lost {max_attempts} workers: marked failed"
                    )
                },
                &mut self.out_log,
            );
            let reason = format!("evaluation lost {max_attempts} workers (each died or vanished while evaluating it)");
            self.record(now, generation, i, Err(reason), Source::Poisoned);
        }
    }

    /// Records a result unless the candidate has one; returns whether it was recorded.
    fn record(&mut self, now: Now, generation: u32, index: u32, evaluation: Evaluation, source: Source) -> bool {
        let Some(g) = self.generation.as_mut().filter(|g| g.number == generation) else { return false };
        let Some(slot) = g.recorded.get_mut(index as usize) else { return false };
        if *slot {
            return false;
        }
        *slot = true;
        g.digests[index as usize] = digest(&evaluation);
        g.n_recorded += 1;
        g.last_progress = now;
        self.stalled = false;
        self.counters.results += 1;
        self.records.push(Action::Record { generation, index, evaluation, source });
        true
    }

    fn on_pull(&mut self, now: Now, pull: PullId, message: Result<Message, DecodeError>, out: &mut Vec<Action>) {
        let request = match message {
            Ok(Message::Pull(r)) => r,
            Ok(other) => {
                self.refused(now, "unexpected", 1, || format!("a {} message on the pull key", other.kind()));
                out.push(Action::Refuse { pull, reason: "bad request: expected a pull".into() });
                return;
            }
            Err(e) => {
                let kind = e.kind();
                self.refused(now, kind, 1, || e.to_string());
                let reason = match e {
                    DecodeError::Version { got } => format!(
                        "refused: this worker speaks protocol version {got}, the coordinator version {}",
                        protocol::PROTOCOL_VERSION
                    ),
                    other => format!("bad request: {other}"),
                };
                out.push(Action::Refuse { pull, reason });
                return;
            }
        };
        if request.problem_digest != self.digest {
            self.refused(now, "digest", 1, || "a worker evaluates another problem".into());
            out.push(Action::Refuse { pull, reason: "refused: the worker's problem differs from this run's".into() });
            return;
        }
        if !protocol::valid_worker_name(&request.worker) {
            let shown = protocol::printable(&request.worker, 64);
            self.refused(now, "bad-name", 1, || format!("worker name `{shown}`"));
            out.push(Action::Refuse {
                pull,
                reason: format!(
                    "bad request: a worker name is 1 to {} bytes of [A-Za-z0-9._-]",
                    limits::MAX_NAME_BYTES
                ),
            });
            return;
        }
        if !protocol::name_certifies(&request.worker, request.key) {
            let name = request.worker.clone();
            self.refused(now, "not-name-holder", 1, || format!("a pull under the name {name} without its key"));
            out.push(Action::Refuse {
                pull,
                reason: "bad request: the pull's key is not the one its name certifies".into(),
            });
            return;
        }
        let claimed = request.seconds_per_candidate;
        if claimed.is_nan() || claimed < 0.0 {
            let name = request.worker.clone();
            self.refused(now, "bad-number", 1, || format!("worker {name} claims {claimed} s per candidate"));
            out.push(Action::Refuse { pull, reason: "bad request: seconds_per_candidate must be >= 0".into() });
            return;
        }
        let PullRequest { worker, threads, results, .. } = request;
        let worker: Box<str> = worker.into();
        let threads = threads.clamp(1, limits::MAX_THREADS);
        let claimed = (claimed > 0.0).then(|| claimed.clamp(1e-9, limits::MAX_SECONDS_PER_CANDIDATE));
        let requeued_before = self.counters.requeued_returned_without;
        let acked = results.map(|batch| self.take_results(now, &worker, batch));
        // Candidates this worker just handed back without results go first to pulls that were
        // already waiting.
        if self.counters.requeued_returned_without > requeued_before {
            self.serve_held(now, out);
        }
        let held = HeldPull { pull, worker: worker.clone(), threads, claimed, acked, since: now };
        if self.finished_at.is_some() {
            if let Some(w) = self.workers.get_mut(&worker) {
                w.owed_done = false;
            }
            out.push(Action::Reply { pull, message: Message::Done(DoneReply { acked }) });
            return;
        }
        let Some(w) = self.workers.get_mut(&worker) else {
            // No token known: it may be on its way, or forgotten; hold the pull a moment (within a
            // bound) and ask the bus, once per name at a time.
            if self.tokenless.len() < self.settings.max_tokenless_pulls {
                if !self.tokenless.values().any(|h| h.worker == worker) {
                    out.push(Action::CheckToken { name: worker.to_string() });
                }
                self.tokenless.insert((now, pull), held);
            } else {
                self.refused(now, "no-token", 1, || format!("worker {worker} pulled without a liveliness token"));
                out.push(Action::Reply { pull, message: Message::Wait(WaitReply { acked, retry_after_ms: 250 }) });
            }
            return;
        };
        w.threads = threads;
        w.owed_done = true;
        if w.record {
            self.last_record_pull = Some(now);
        }
        if claimed.is_some() {
            w.claimed = claimed;
        }
        let previous = w.last_pull.replace(now);
        let replaced = w.held.take();
        if let Some(t) = previous {
            self.activity.remove(&(t, worker.clone()));
        }
        self.activity.insert((now, worker.clone()));
        // One held pull per worker: an older one is answered now.
        if let Some(key) = replaced
            && let Some(old) = self.held.remove(&key)
        {
            out.push(Action::Reply {
                pull: old.pull,
                message: Message::Wait(WaitReply { acked: old.acked, retry_after_ms: 0 }),
            });
        }
        self.answer_or_hold(now, held, out);
    }

    /// Checks a batch of results against its lease and records what is new; the lease is closed
    /// and the candidates it had but that came back without a result are re-queued. Returns the
    /// lease id to acknowledge (always: resending would not change the verdict).
    fn take_results(&mut self, now: Now, sender: &str, batch: ResultBatch) -> LeaseId {
        let id = batch.lease;
        let n_items = batch.items.len() as u64;
        let Some(lease) = self.leases.get(&id) else {
            match self.closed.get(&id) {
                Some(c) if *c.worker == *sender => {
                    self.counters.late += n_items;
                    self.compare_with_past(now, sender, &batch);
                }
                Some(_) => self.refused(now, "not-lease-holder", n_items.max(1), || {
                    format!("worker {sender} handed in results of a lease issued to another worker")
                }),
                None => self.refused(now, "unknown-lease", n_items.max(1), || {
                    format!(
                        "worker {sender} handed in results of lease {id}, which was never issued (or is long closed)"
                    )
                }),
            }
            return id;
        };
        if *lease.worker != *sender {
            self.refused(now, "not-lease-holder", n_items.max(1), || {
                format!("worker {sender} handed in results of a lease issued to another worker")
            });
            return id;
        }
        let was_active = lease.active;
        let on_time = now <= lease.deadline;
        let issued = lease.issued;
        let lease = self.close_lease(id).expect("looked up above");
        let Some(generation) = self.generation.as_ref().map(|g| g.number) else { return id };
        let mut items: Vec<u32> = lease.items.clone();
        items.sort_unstable();
        let mut returned = vec![false; items.len()];
        let mut complete = true;
        let shape = self.shape;
        for item in batch.items {
            let position = (item.generation == generation).then(|| items.binary_search(&item.index).ok()).flatten();
            let Some(p) = position else {
                complete = false;
                self.refused(now, "not-in-lease", 1, || {
                    format!(
                        "worker {sender} handed in candidate {}:{} under a lease without it",
                        item.generation, item.index
                    )
                });
                continue;
            };
            let evaluation = match item.evaluation {
                Ok(s) if s.objectives.len() != shape.n_objectives || s.constraints.len() != shape.n_constraints => {
                    complete = false;
                    self.refused(now, "bad-result", 1, || {
                        format!(
                            "worker {sender}: {} objectives and {} constraints, the problem has {} and {}",
                            s.objectives.len(),
                            s.constraints.len(),
                            shape.n_objectives,
                            shape.n_constraints
                        )
                    });
                    continue;
                }
                Ok(s) if !s.objectives.iter().chain(&s.constraints).all(|v| v.is_finite()) => {
                    complete = false;
                    self.refused(now, "bad-result", 1, || {
                        format!("worker {sender}: a non-finite objective or constraint")
                    });
                    continue;
                }
                Ok(s) => Ok(s),
                Err(reason) => Err(protocol::bounded_reason(reason)),
            };
            if returned[p] {
                self.counters.duplicates += 1;
                continue;
            }
            returned[p] = true;
            let source = Source::Lease { lease: id, worker: lease.worker.clone() };
            let bits = digest(&evaluation);
            if !self.record(now, generation, item.index, evaluation, source) {
                let first = self.generation.as_ref().map_or(bits, |g| g.digests[item.index as usize]);
                if first != bits {
                    self.counters.mismatches += 1;
                    let index = item.index;
                    self.warn(now, "mismatch", || {
                        format!(
                            "worker {sender} sent a result for candidate {index} that differs from the one recorded"
                        )
                    });
                }
                if was_active {
                    self.counters.duplicates += 1;
                } else {
                    self.counters.late += 1;
                }
            }
        }
        complete &= returned.iter().all(|r| *r);
        if was_active {
            if let Some(w) = self.workers.get_mut(sender) {
                if complete && on_time {
                    w.probation = false;
                    let per_candidate = now.saturating_sub(issued).as_secs_f64() / items.len().max(1) as f64;
                    let previous =
                        w.observed.replace(w.observed.map_or(per_candidate, |o| 0.5 * o + 0.5 * per_candidate));
                    let first_record = !std::mem::replace(&mut w.record, true);
                    let observed = w.observed;
                    self.record_holders += usize::from(first_record);
                    self.change_speed(previous, observed);
                } else if !complete {
                    w.probation = true;
                }
            }
            // What the lease had but did not bring back goes to others at once.
            let missing: Vec<u32> = items.iter().zip(&returned).filter(|(_, r)| !**r).map(|(i, _)| *i).collect();
            if !missing.is_empty() {
                let loser = self.name_digest(sender);
                let g = self.generation.as_mut().expect("checked above");
                for &i in &missing {
                    g.lost_by[i as usize] = Some(loser);
                }
                let mut requeued = 0;
                for &i in missing.iter().rev() {
                    if !g.recorded[i as usize] && g.holders[i as usize] == 0 && !g.in_pending[i as usize] {
                        requeued += 1;
                    }
                    g.push_pending(i, now);
                }
                self.counters.requeued_returned_without += requeued;
            }
        }
        id
    }

    /// A worker with a track record is present and pulled within the activity window.
    fn record_holder_around(&self, now: Now) -> bool {
        self.record_holders > 0
            && self.last_record_pull.is_some_and(|t| now.saturating_sub(t) <= self.settings.activity_window)
    }

    /// The fastest worker's measured wall time per candidate, s.
    fn run_speed(&self) -> Option<f64> {
        self.speeds.first_key_value().map(|(bits, _)| f64::from_bits(*bits))
    }

    /// A worker's measured speed changed (or it left: `new` is None).
    fn change_speed(&mut self, old: Option<f64>, new: Option<f64>) {
        if let Some(old) = old
            && let Some(n) = self.speeds.get_mut(&old.to_bits())
        {
            *n -= 1;
            if *n == 0 {
                self.speeds.remove(&old.to_bits());
            }
        }
        if let Some(new) = new {
            *self.speeds.entry(new.max(0.0).to_bits()).or_default() += 1;
        }
    }

    /// Takes what a worker that leaves the table counted for out of the run's figures.
    fn forget_stats(&mut self, worker: &Worker) {
        self.change_speed(worker.observed, None);
        self.record_holders -= usize::from(worker.record);
    }

    fn name_digest(&self, name: &str) -> u64 {
        std::hash::BuildHasher::hash_one(&self.names, name)
    }

    /// Late results of the previous generation, compared with what was recorded: a difference is
    /// a mismatch (a worker that lies, or evaluates another way).
    fn compare_with_past(&mut self, now: Now, sender: &str, batch: &ResultBatch) {
        let Some((number, digests)) = &self.past else { return };
        let differing = batch
            .items
            .iter()
            .filter(|item| item.generation == *number)
            .filter(|item| digests.get(item.index as usize).is_some_and(|d| *d != digest(&item.evaluation)))
            .count() as u64;
        if differing > 0 {
            self.counters.mismatches += differing;
            self.warn(now, "mismatch", || {
                format!("worker {sender} sent {differing} late results that differ from the ones recorded")
            });
        }
    }

    fn on_appeared(&mut self, now: Now, name: String, out: &mut Vec<Action>) {
        if !protocol::valid_worker_name(&name) {
            let shown = protocol::printable(&name, 64);
            self.refused(now, "bad-name", 1, || format!("a worker token named `{shown}`"));
            return;
        }
        let name: Box<str> = name.into();
        // Back within the grace: it was the router, not the worker. No death is counted.
        self.suspects.remove(&name);
        if self.workers.contains_key(&name) || !self.admit(now, name.clone(), out) {
            return;
        }
        // Pulls that arrived before the token are now served like any other.
        let waiting: Vec<(Now, PullId)> =
            self.tokenless.iter().filter(|(_, h)| h.worker == name).map(|(k, _)| *k).collect();
        for key in waiting {
            let held = self.tokenless.remove(&key).expect("listed above");
            let w = self.workers.get_mut(&name).expect("inserted above");
            w.threads = held.threads;
            w.owed_done = true;
            if held.claimed.is_some() {
                w.claimed = held.claimed;
            }
            if let Some(t) = w.last_pull.replace(key.0) {
                self.activity.remove(&(t, name.clone()));
            }
            self.activity.insert((key.0, name.clone()));
            if let Some(old_key) = w.held.take()
                && let Some(old) = self.held.remove(&old_key)
            {
                out.push(Action::Reply {
                    pull: old.pull,
                    message: Message::Wait(WaitReply { acked: old.acked, retry_after_ms: 0 }),
                });
            }
            self.answer_or_hold(now, held, out);
        }
    }

    /// Enters a worker with a token into the table. At the cap, the longest-known idle worker
    /// (no lease, no held pull, no pull within the activity window) is forgotten to make room; with
    /// none idle, this one is not entered (it is looked up again when it pulls).
    fn admit(&mut self, now: Now, name: Box<str>, out: &mut Vec<Action>) -> bool {
        if self.workers.len() >= self.settings.max_workers && !self.make_room(now, out) {
            let cap = self.settings.max_workers;
            self.refused(now, "worker-cap", 1, || format!("{cap} active workers: {name} waits for room"));
            return false;
        }
        self.workers.insert(
            name.clone(),
            Worker {
                leases: Vec::new(),
                outstanding: 0,
                observed: None,
                claimed: None,
                threads: 1,
                last_pull: None,
                probation: false,
                held: None,
                owed_done: false,
                record: false,
            },
        );
        self.join_order.push_back(name);
        self.counters.workers_seen += 1;
        self.joined_since_summary += 1;
        true
    }

    /// Makes room in a full worker table: forgets idle workers (no lease, no held pull, no pull
    /// within the activity window), else workers that never handed back a whole lease, oldest
    /// first, a batch at a time so that a flood of tokens costs O(1) each on average. A forgotten
    /// worker that pulls again is looked up on the bus and comes back.
    fn make_room(&mut self, now: Now, out: &mut Vec<Action>) -> bool {
        let window = self.settings.activity_window;
        let batch = (self.settings.max_workers / 16).max(1);
        let is_idle = |w: &Worker| {
            w.leases.is_empty() && w.held.is_none() && w.last_pull.is_none_or(|t| now.saturating_sub(t) > window)
        };
        let mut chosen: Vec<Box<str>> = Vec::new();
        for pass in 0..2 {
            for name in &self.join_order {
                if chosen.len() == batch {
                    break;
                }
                let Some(w) = self.workers.get(name) else { continue };
                let pick = if pass == 0 { is_idle(w) } else { !w.record && !chosen.contains(name) };
                if pick {
                    chosen.push(name.clone());
                }
            }
            if !chosen.is_empty() {
                break;
            }
        }
        for name in &chosen {
            self.remove_worker(now, name, Departure::Forgotten, out);
        }
        !chosen.is_empty()
    }

    fn on_vanished(&mut self, now: Now, name: &str, router_lost: bool, out: &mut Vec<Action>) {
        if self.workers.contains_key(name) {
            self.remove_worker(now, name, Departure::Vanished { router_lost }, out);
            self.serve_held(now, out);
        }
    }

    /// Takes a worker out of the table: its held pull is answered, its leases' candidates
    /// re-queued (a vanishing counts as a death of each).
    fn remove_worker(&mut self, now: Now, name: &str, how: Departure, out: &mut Vec<Action>) {
        let Some(worker) = self.workers.remove(name) else { return };
        // `join_order` forgets departed names lazily; compact it when it has grown stale.
        if self.join_order.len() > 2 * self.workers.len() + 64 {
            let workers = &self.workers;
            let mut seen = HashSet::new();
            self.join_order.retain(|n| workers.contains_key(n) && seen.insert(n.clone()));
        }
        if let Some(t) = worker.last_pull {
            self.activity.remove(&(t, name.into()));
        }
        if let Some(key) = worker.held
            && let Some(held) = self.held.remove(&key)
        {
            out.push(Action::Reply {
                pull: held.pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 0 }),
            });
        }
        self.forget_stats(&worker);
        let why = match how {
            Departure::Vanished { router_lost: true } => Loss::RouterLost,
            Departure::Vanished { router_lost: false } => Loss::WorkerLost { record: worker.record },
            Departure::Forgotten => Loss::Forgotten,
        };
        if let Departure::Vanished { .. } = how {
            self.left_since_summary += 1;
        }
        let mut lost = Vec::new();
        for id in worker.leases {
            // The worker entry is gone, so `deactivate` only has the candidates' counts to fix.
            lost.extend(self.lose_lease(now, id, why));
        }
        if !lost.is_empty() {
            let n = lost.len();
            self.warn(now, "worker-lost", || format!("worker {name} left holding {n} candidates: re-queued"));
            if why == Loss::RouterLost {
                // We lost the router, not necessarily the worker: judge after the grace.
                self.suspects.insert(name.into(), (now, lost));
            }
        }
    }

    fn on_tick(&mut self, now: Now, out: &mut Vec<Action>) {
        // Hung or cut-off workers: their leases' deadlines pass.
        while let Some(&(deadline, id)) = self.deadlines.first() {
            if deadline > now {
                break;
            }
            let worker = self.leases.get(&id).map(|l| l.worker.clone());
            let items = self.lose_lease(now, id, Loss::Deadline);
            if let Some(worker) = worker {
                if let Some(w) = self.workers.get_mut(&worker) {
                    w.probation = true;
                }
                let n = items.len();
                self.warn(now, "deadline", || {
                    format!("lease deadline passed (worker {worker}): re-queued {n} candidates")
                });
            }
        }
        // Workers that vanished with the router and did not come back: their leases died with them.
        let grace = self.settings.mass_loss_grace;
        let judged: Vec<Box<str>> =
            self.suspects.iter().filter(|(_, (t, _))| now.saturating_sub(*t) > grace).map(|(w, _)| w.clone()).collect();
        for name in judged {
            let (_, items) = self.suspects.remove(&name).expect("listed above");
            if let Some(g) = self.generation.as_mut() {
                for &i in &items {
                    if !g.recorded[i as usize] {
                        g.deaths[i as usize] += 1;
                    }
                }
            }
        }
        self.watchdog(now, out);
        // Pulls held past `hold` are told to ask again (their worker may have given up on them);
        // then the rest get what was re-queued.
        let hold = self.settings.hold;
        while let Some((&(since, pull), _)) = self.held.first_key_value() {
            if now.saturating_sub(since) < hold {
                break;
            }
            let held = self.held.remove(&(since, pull)).expect("first key");
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.held = None;
            }
            out.push(Action::Reply {
                pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 0 }),
            });
        }
        while let Some((&(since, pull), _)) = self.tokenless.first_key_value() {
            if now.saturating_sub(since) < hold {
                break;
            }
            let held = self.tokenless.remove(&(since, pull)).expect("first key");
            let name = held.worker.clone();
            self.refused(now, "no-token", 1, || format!("worker {name} pulled without a liveliness token"));
            out.push(Action::Reply {
                pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 250 }),
            });
        }
        self.serve_held(now, out);
        // Workers that stopped pulling no longer count towards fair shares.
        let window = self.settings.activity_window;
        while let Some((t, _)) = self.activity.first() {
            if now.saturating_sub(*t) <= window {
                break;
            }
            self.activity.pop_first();
        }
        self.summarise_workers(now);
        let waiting = self.generation.as_ref().is_some_and(|g| !g.is_complete());
        if waiting
            && self.workers.is_empty()
            && self.last_idle_log.is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(10))
        {
            let left = self.generation.as_ref().map_or(0, |g| g.items.len() - g.n_recorded);
            let run = &self.run;
            self.out_log.push(LogLine {
                level: Level::Info,
                text: format!("run {run}: waiting for workers: none connected, {left} candidates to evaluate"),
            });
            self.last_idle_log = Some(now);
        }
        self.log.flush(now, &mut self.out_log);
    }

    /// Joins and departures, summarised at most every 2 s (the log grows with time, not workers).
    fn summarise_workers(&mut self, now: Now) {
        let (joined, left) = (self.joined_since_summary, self.left_since_summary);
        if joined + left == 0 || self.last_summary.is_some_and(|t| now.saturating_sub(t) < Duration::from_secs(2)) {
            return;
        }
        let run = &self.run;
        self.out_log.push(LogLine {
            level: Level::Info,
            text: format!("run {run}: workers: {} connected ({joined} joined, {left} left)", self.workers.len()),
        });
        self.joined_since_summary = 0;
        self.left_since_summary = 0;
        self.last_summary = Some(now);
    }

    /// A generation without any result for the stall timeout: every active lease is re-queued.
    fn watchdog(&mut self, now: Now, out: &mut Vec<Action>) {
        let Some(g) = self.generation.as_ref() else { return };
        let timeout = self.settings.stall_timeout.unwrap_or_else(|| {
            let typical = self.last_generation_time.map_or(Duration::ZERO, |t| t.saturating_mul(10));
            typical.max(self.settings.stall_floor)
        });
        if g.is_complete() || now.saturating_sub(g.last_progress) < timeout || self.deadlines.is_empty() {
            return;
        }
        let number = g.number;
        let left = g.items.len() - g.n_recorded;
        let active: Vec<LeaseId> = self.deadlines.iter().map(|(_, id)| *id).collect();
        let mut holders: BTreeMap<Box<str>, usize> = BTreeMap::new();
        for id in active {
            if let Some(l) = self.leases.get(&id) {
                *holders.entry(l.worker.clone()).or_default() += l.items.len();
            }
            self.lose_lease(now, id, Loss::Stalled);
        }
        let shown: Vec<String> = holders.iter().take(10).map(|(w, n)| format!("{w} ({n})")).collect();
        let more = holders.len().saturating_sub(10);
        let run = &self.run;
        self.out_log.push(LogLine {
            level: Level::Warn,
            text: format!(
                "run {run}: generation {number} stalled: no result for {:.0} s, {left} candidates missing; re-queued the leases of {}{}",
                timeout.as_secs_f64(),
                shown.join(", "),
                if more > 0 { format!(" and {more} more workers") } else { String::new() }
            ),
        });
        self.counters.stalls += 1;
        self.stalled = true;
        if let Some(g) = self.generation.as_mut() {
            g.last_progress = now;
        }
        out.push(Action::Stalled);
    }

    /// Answers held pulls while there is work to hand out.
    fn serve_held(&mut self, now: Now, out: &mut Vec<Action>) {
        // Work is queued, or a late lease could be copied.
        let has_work = |d: &Self| {
            d.finished_at.is_none()
                && d.generation.as_ref().is_some_and(|g| {
                    !g.is_complete()
                        && (!g.pending.is_empty()
                            || d.copyable
                                .first()
                                .is_some_and(|(t, _)| now.saturating_sub(*t) >= d.settings.speculate_after))
                })
        };
        if !has_work(self) {
            return;
        }
        let keys: Vec<(Now, PullId)> = self.held.keys().copied().collect();
        for key in keys {
            if !has_work(self) {
                break;
            }
            let Some(held) = self.held.remove(&key) else { continue };
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.held = None;
            }
            self.answer_or_hold(now, held, out);
        }
    }

    /// Answers a pull with a lease if there is work for this worker, else holds it.
    fn answer_or_hold(&mut self, now: Now, pull: HeldPull, out: &mut Vec<Action>) {
        if let Some(lease) = self.make_lease(now, &pull.worker, pull.acked) {
            out.push(Action::Reply { pull: pull.pull, message: Message::Lease(lease) });
            return;
        }
        let key = (pull.since, pull.pull);
        if let Some(w) = self.workers.get_mut(&pull.worker) {
            w.held = Some(key);
            self.held.insert(key, pull);
        } else {
            out.push(Action::Reply {
                pull: pull.pull,
                message: Message::Wait(WaitReply { acked: pull.acked, retry_after_ms: 0 }),
            });
        }
    }

    /// How many candidates a worker gets now: enough for about `target_lease_time` of its measured
    /// speed, within its fair share of the generation, a share of the remaining queue, and the
    /// size limits. A worker on probation gets one.
    fn lease_size(&self, w: &Worker, pending: usize, n_items: usize) -> usize {
        if w.probation {
            return 1;
        }
        let target = self.settings.target_lease_time.as_secs_f64();
        let by_time = match (w.observed, w.claimed) {
            (Some(per_candidate), _) => (target / per_candidate.max(1e-9)).min(1e9) as usize,
            (None, Some(thread_seconds)) => (w.threads as f64 * target / thread_seconds).min(1e9) as usize,
            // Unmeasured: a small first lease, to measure.
            (None, None) => 2 * w.threads as usize,
        };
        let by_lease_bytes = self.settings.max_lease_bytes / (8 * self.shape.n_vars + 24);
        let by_result_bytes = self.settings.max_result_bytes
            / (8 * (self.shape.n_objectives + self.shape.n_constraints) + 24 + limits::MAX_REASON_BYTES / 8);
        let active = self.activity.len().max(1);
        let by_tail = pending.div_ceil(active);
        let fair_share = n_items.div_ceil(active).saturating_sub(w.outstanding);
        by_time
            .max(1)
            .min(by_lease_bytes)
            .min(by_result_bytes)
            .min(by_tail)
            .min(fair_share)
            .min(limits::MAX_LEASE_ITEMS)
    }

    fn make_lease(&mut self, now: Now, worker: &str, acked: Option<LeaseId>) -> Option<LeaseReply> {
        let g = self.generation.as_ref()?;
        let w = self.workers.get(worker)?;
        if w.leases.len() >= self.settings.max_leases_per_worker {
            return None;
        }
        let per_candidate = w.observed.or(self.run_speed());
        let size = self.lease_size(w, g.pending.len(), g.items.len());
        let excluded = (self.activity.len() > 1).then(|| self.name_digest(worker));
        // Candidates that lost a worker go to workers with a track record while one is around.
        let deaths_allowed = w.record || !self.record_holder_around(now);
        let mut picked = self.take_pending(now, size, excluded, deaths_allowed);
        let mut copy_of = None;
        if picked.is_empty()
            && let Some((original, items)) = self.late_copies(now, worker)
        {
            self.counters.speculated += items.len() as u64;
            copy_of = Some(original);
            picked = items;
        }
        if picked.is_empty() {
            return None;
        }
        let g = self.generation.as_mut()?;
        for &i in &picked {
            g.holders[i as usize] += 1;
        }
        let items: Vec<WorkItem> = picked.iter().map(|&i| g.items[i as usize].clone()).collect();
        let s = &self.settings;
        let span = match per_candidate {
            Some(per) => saturating_duration(s.deadline_factor * per * picked.len() as f64, s.max_deadline),
            None => s.unmeasured_deadline,
        };
        let deadline = now.saturating_add(span.clamp(s.lease_floor, s.max_deadline.max(s.lease_floor)));
        let id = next_id(&mut self.ids);
        let w = self.workers.get_mut(worker)?;
        w.leases.push(id);
        w.outstanding += picked.len();
        if let Some(original) = copy_of
            && let Some(o) = self.leases.get_mut(&original)
        {
            o.related.push(id);
        }
        let lease = Lease {
            worker: worker.into(),
            items: picked,
            issued: now,
            deadline,
            active: true,
            overdue_seq: None,
            related: copy_of.into_iter().collect(),
        };
        self.leases.insert(id, lease);
        self.deadlines.insert((deadline, id));
        self.copyable.insert((now, id));
        self.counters.leases += 1;
        Some(LeaseReply { acked, lease: id, items })
    }

    /// Up to `size` candidates from the front of the queue, skipping what was recorded or leased
    /// since it was queued, and, within a few: what the `excluded` worker lost last; unless
    /// `deaths_allowed`, candidates whose lease died with a worker, for the first `hold` after they
    /// were queued (so that the two rules together cannot keep a candidate from everyone).
    fn take_pending(&mut self, now: Now, size: usize, excluded: Option<u64>, deaths_allowed: bool) -> Vec<u32> {
        let hold = self.settings.hold;
        let Some(g) = self.generation.as_mut() else { return vec![] };
        let mut picked = Vec::with_capacity(size.min(g.pending.len()));
        let mut skipped = Vec::new();
        while let Some(&i) = g.pending.front() {
            let k = i as usize;
            if g.recorded[k] || g.holders[k] > 0 {
                g.pending.pop_front();
                g.in_pending[k] = false;
                continue;
            }
            if picked.len() == size {
                break;
            }
            let refused = (excluded.is_some() && g.lost_by[k] == excluded)
                || (g.deaths[k] > 0 && !deaths_allowed && now.saturating_sub(g.queued_at[k]) < hold);
            if refused {
                if skipped.len() >= 64 {
                    break;
                }
                skipped.push(g.pending.pop_front().expect("front"));
                continue;
            }
            // A candidate whose lease died with its worker goes out alone: if it kills workers,
            // it kills no other candidate's lease.
            if g.deaths[k] > 0 {
                if picked.is_empty() {
                    picked.push(i);
                    g.pending.pop_front();
                    g.in_pending[k] = false;
                }
                break;
            }
            picked.push(i);
            g.pending.pop_front();
            g.in_pending[k] = false;
        }
        for i in skipped.into_iter().rev() {
            g.pending.push_front(i);
        }
        picked
    }

    /// At the tail of a generation (nothing queued), candidates of another worker's late lease
    /// (a straggler, a hung worker, a hoarder) for this idle one, and the lease they copy: the
    /// first result wins, so a generation never waits for a deadline while a worker is free. A
    /// lease is late once `speculate_after` and three times its expected time (at the fastest
    /// worker's speed) have passed; each candidate is copied once, never to a worker on probation.
    /// Leases with nothing left to copy are dropped from the scan as they are met.
    fn late_copies(&mut self, now: Now, worker: &str) -> Option<(LeaseId, Vec<u32>)> {
        let w = self.workers.get(worker)?;
        if w.probation || w.leases.len() >= self.settings.max_leases_per_worker {
            return None;
        }
        let per = self.run_speed().unwrap_or(0.0);
        let g = self.generation.as_ref()?;
        let (mut exhausted, mut found, mut looked_at) = (Vec::new(), None, 0);
        for &(issued, id) in &self.copyable {
            if now.saturating_sub(issued) < self.settings.speculate_after || looked_at == 64 {
                break;
            }
            let Some(lease) = self.leases.get(&id) else {
                exhausted.push((issued, id));
                continue;
            };
            let late: Vec<u32> = lease
                .items
                .iter()
                .copied()
                .filter(|&i| !g.recorded[i as usize] && g.holders[i as usize] == 1 && g.deaths[i as usize] == 0)
                .collect();
            if late.is_empty() {
                exhausted.push((issued, id));
                continue;
            }
            looked_at += 1;
            let expected = saturating_duration(3.0 * per * lease.items.len() as f64, self.settings.max_deadline);
            if &*lease.worker == worker || now.saturating_sub(issued) < expected {
                continue;
            }
            let size = self.lease_size(w, late.len(), g.items.len());
            found = Some((id, late.into_iter().take(size).collect()));
            break;
        }
        for key in exhausted {
            self.copyable.remove(&key);
        }
        found
    }
}

/// A 64-bit digest of a result's exact bits (FNV-1a), to compare two results of one candidate.
fn digest(evaluation: &Evaluation) -> u64 {
    let fnv = |h: u64, bytes: &[u8]| bytes.iter().fold(h, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3));
    let h = 0xcbf2_9ce4_8422_2325u64;
    match evaluation {
        Ok(s) => {
            s.objectives.iter().chain(&s.constraints).fold(fnv(h, b"ok"), |h, v| fnv(h, &v.to_bits().to_le_bytes()))
        }
        Err(reason) => fnv(fnv(h, b"err"), reason.as_bytes()),
    }
}
