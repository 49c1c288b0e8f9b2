//! The dispatcher: every decision the coordinator's end of the bus makes, as a pure state machine.
//! Events go in (a pull with the results it carries, a worker's liveliness token appearing or
//! vanishing, a new generation, the end of the run, a clock tick) and actions come out (replies to
//! pulls, recorded results, log lines). It never touches Zenoh, threads or a clock: the time is an
//! argument, so tests drive it with a fake one. `coordinator::bus` is the thin Zenoh adapter around it.
//!
//! Nothing a participant sends is trusted. What holds whatever arrives (checked after every step
//! of random interleavings of honest and hostile workers by `tests/dispatcher_model.rs`):
//! - each candidate of a generation is recorded exactly once, and only from a lease that
//!   contained it and was issued to the worker handing it in (lease ids are 128 random bits);
//!   several generations may be open at once (a pipelined run), each lease within one;
//! - every pull is answered exactly once (a lease, `Wait`, `Done`, or a refusal) or dropped
//!   over a rate limit, within a bounded time; held pulls are bounded in count and bytes;
//! - pulls count only with a valid signature by the key their worker's name certifies, for this
//!   run, with a counter above the last one seen (no replay);
//! - a worker without a track record holds at most one small lease, copied to a proven worker as
//!   soon as one is idle; a vanished token counts as a departure only if its worker stops pulling;
//! - a generation completes while one honest worker lives: candidates of a lease go back to the
//!   queue when its worker vanishes, its deadline passes, it is handed back without them, or the
//!   watchdog sees no progress;
//! - memory is O(population + `max_workers`): every table has a bound;
//! - no input panics it: every number from the wire is validated or clamped, deadline arithmetic
//!   saturates.
//!
//! The rooms: [`types`] (what goes in and comes out), `pulls` (answering a pull, the tick),
//! `admission` (checking a pull's signature, counter and allowance before it counts),
//! `generation` (the queue of a generation, recording, the watchdog), `leases` (making,
//! closing and losing leases, taking results in, tail copies), `workers` (the bounded table of
//! workers, their speeds and track records, departures), `votes` (redundant evaluation against
//! workers that lie: which candidates, agreement, the odd one out).

use std::collections::{BTreeMap, BTreeSet, HashMap, HashSet, VecDeque};
use std::time::Duration;

use rand::Rng;
use rand_chacha::ChaCha20Rng;

use common::log_limit::{Level, LogLimiter, LogLine};
use common::problems::Evaluation;
use protocol::identity::PublicKey;
use protocol::{self, Answer, DecodeError, LeaseId, Message, Pull, Refusal, Reply, ResultBatch, WorkItem, limits};

mod admission;
mod generation;
mod leases;
mod pulls;
mod types;
mod votes;
mod workers;

use admission::{Allowance, SeenCounters};
use votes::Votes;

pub use types::{
    Action, BusCounters, BusStatus, DispatchSettings, Event, Footprint, Now, ProblemShape, PullId, Source,
};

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
    /// Its worker stopped pulling while holding it (hung, cut off, or its token is masked by a
    /// copy someone else declared): no death, as for a deadline.
    Silent,
}

/// How a worker leaves the table.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Departure {
    /// Its liveliness token vanished (and it stopped pulling).
    Vanished { router_lost: bool },
    /// It stopped pulling while holding leases, token or not.
    Silent,
    /// The table was full and it had nothing under way worth keeping.
    Forgotten,
}

struct Lease {
    worker: Box<str>,
    /// The generation its items belong to.
    generation: u32,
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
    /// Its worker had a track record when it was issued (else its candidates are copied to a
    /// proven worker as soon as one is idle).
    proven: bool,
}

/// A lease no longer open: only who held it, to acknowledge a resend and classify stray results.
struct ClosedLease {
    worker: Box<str>,
}

/// A generation's candidates as handed out: all of it, or (after a resume) those still without a
/// result. Its tables are by position in `items`; candidates are named on the wire by their
/// index in the generation, which `position` maps back.
struct Generation {
    number: u32,
    items: Vec<WorkItem>,
    position: HashMap<u32, u32>,
    recorded: Vec<bool>,
    /// A digest of each recorded result, to notice a second result that differs.
    digests: Vec<u64>,
    /// Active leases holding each candidate, and those of them whose worker has a track record.
    holders: Vec<u16>,
    proven_holders: Vec<u16>,
    /// Results each candidate needs in agreement (2 when `--verify` picked it).
    needed: Vec<u8>,
    /// The results of candidates that wait for agreement (`--verify`, or from a worker whose
    /// results are not taken alone).
    votes: HashMap<u32, Votes>,
    in_pending: Vec<bool>,
    /// Leases of each candidate that died with their worker, and how many of those workers had a
    /// track record.
    deaths: Vec<u32>,
    record_deaths: Vec<u32>,
    /// When each candidate's last counted death was (see `death_window`).
    last_death: Vec<Option<Now>>,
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
    /// The position of the candidate of this index, if the generation holds it.
    fn position_of(&self, index: u32) -> Option<u32> {
        self.position.get(&index).copied()
    }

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
    /// A lease of it passed its deadline then: without a track record it gets no other for
    /// `lease_floor` after (an identity that keeps what it takes holds one lease at a time, and an
    /// honest one whose lease reply was lost waits a moment, not a generation).
    lapsed_at: Option<Now>,
    /// Candidates in them.
    outstanding: usize,
    /// Wall time per candidate measured on the coordinator's clock (issue to return), s.
    observed: Option<f64>,
    /// The quickest whole, in-time return of a lease (issue to return), s: its round trip plus
    /// the compute of a small lease, and so an estimate of the round trip from above.
    quickest_return: Option<f64>,
    /// Compute time per candidate: a lease's time beyond the quickest return, per candidate, s.
    /// Leases are sized by it (the raw `observed` time would count the round trip as compute and
    /// shrink leases to one candidate behind a slow link).
    compute: Option<f64>,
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
    /// The key its name certifies, from its first pull with a valid signature.
    key: Option<PublicKey>,
    /// How many more pulls it may send now (refilled with time).
    allowance: Allowance,
    /// Its token vanished then: it departs unless it pulls again soon (someone else may have
    /// declared and withdrawn a token under its name).
    vanished_at: Option<Now>,
    /// Its results that another worker confirmed (`--verify`).
    confirmed: u32,
    /// It was the odd one out of a disagreement: its results are no longer taken alone.
    caught: bool,
}

struct HeldPull {
    pull: PullId,
    worker: Box<str>,
    threads: u32,
    claimed: Option<f64>,
    acked: Option<LeaseId>,
    /// When it arrived: it is answered `Wait` `hold` after this, however often it was re-held.
    since: Now,
    /// The pull's counter, which its answer names.
    counter: u64,
    /// Its payload's size: what holding it costs.
    bytes: usize,
    /// It asked for work (a pull without only says the worker is alive).
    wants_work: bool,
}

/// The state machine. See the module's documentation.
pub struct Dispatcher {
    run: String,
    digest: u64,
    shape: ProblemShape,
    settings: DispatchSettings,
    ids: ChaCha20Rng,
    /// Open generations, oldest first: one, or up to [`MAX_OPEN_GENERATIONS`] when pipelined.
    generations: VecDeque<Generation>,
    finished_at: Option<Now>,
    /// Open leases of the open generations (active and overdue).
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
    /// Those of them with a track record.
    proven_active: usize,
    held: BTreeMap<(Now, PullId), HeldPull>,
    /// Pulls of names whose token has not been seen (yet).
    tokenless: BTreeMap<(Now, PullId), HeldPull>,
    /// Bytes of the pulls held (`held` and `tokenless`).
    held_bytes: usize,
    /// The last pull counter of every name seen lately (bounded), against replays.
    counters_seen: SeenCounters,
    /// Pulls workers without a track record may still send, all together.
    unproven_allowance: Allowance,
    /// Active leases held by workers without a track record, oldest first: their candidates go to
    /// a proven worker as soon as one is idle.
    unproven_leases: BTreeSet<(Now, LeaseId)>,
    /// Workers gone while we had lost the router: maybe only the router restarted. Their
    /// candidates as (generation, index).
    suspects: HashMap<Box<str>, (Now, Vec<Held>)>,
    /// The workers' measured wall times per candidate (as `f64` bits, which order like the
    /// numbers for these non-negative values), with how many workers have each: the fastest sets
    /// what a lease is expected to take when its own worker is unmeasured. A slow worker, honest or
    /// not, cannot raise it.
    speeds: BTreeMap<u64, usize>,
    /// Workers present that have handed back a whole lease in time, and when one of them last
    /// pulled: while one is around, it judges candidates that killed others.
    record_holders: usize,
    last_record_pull: Option<Now>,
    /// Keys the digests of worker names in `lost_by` (drawn from the id stream: not guessable by
    /// a worker choosing names that collide).
    names: (u64, u64),
    last_generation_time: Option<Duration>,
    /// The last closed generation's number and the digests of its results by candidate index, to
    /// compare late ones.
    past: Option<(u32, HashMap<u32, u64>)>,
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

/// A candidate as (generation, index).
type Held = (u32, u32);

/// Generations open at once, at most (a pipeline of 8 keeps 9 open): beyond, the oldest closes.
const MAX_OPEN_GENERATIONS: usize = 16;

/// The open generation `number`, if any.
fn open_generation(generations: &mut VecDeque<Generation>, number: u32) -> Option<&mut Generation> {
    generations.iter_mut().find(|g| g.number == number)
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
        let mut ids = ids;
        let names = (ids.next_u64(), ids.next_u64());
        let counters_seen = SeenCounters::new(4 * settings.max_workers.min(65_536));
        let unproven_allowance = Allowance::full(settings.unproven_pulls_per_s);
        Self {
            run,
            digest,
            shape,
            settings,
            ids,
            generations: VecDeque::new(),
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
            proven_active: 0,
            held: BTreeMap::new(),
            tokenless: BTreeMap::new(),
            held_bytes: 0,
            counters_seen,
            unproven_allowance,
            unproven_leases: BTreeSet::new(),
            suspects: HashMap::new(),
            speeds: BTreeMap::new(),
            record_holders: 0,
            last_record_pull: None,
            names,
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

    /// Candidates of the open generations, and how many of them still lack a result.
    fn open_work(&self) -> (usize, usize) {
        self.generations.iter().fold((0, 0), |(n, left), g| (n + g.items.len(), left + g.items.len() - g.n_recorded))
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
            held_bytes: self.held_bytes,
            seen_counters: self.counters_seen.len(),
            votes: self.generations.iter().map(|g| g.votes.len()).sum(),
            active_workers: self.activity.len(),
            pending: self.generations.iter().map(|g| g.pending.len()).sum(),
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
            Event::Pull { pull, message, bytes } => self.on_pull(now, pull, message, bytes, out),
            Event::WorkerAppeared { name } => self.on_appeared(now, name, out),
            Event::WorkerVanished { name, router_lost } => self.on_vanished(now, &name, router_lost, out),
            Event::Generation { generation, items, oldest } => {
                self.start_generation(now, generation, items, oldest, out)
            }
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

    /// The answer to a pull of `worker` numbered `counter`.
    fn answer(&self, worker: &str, counter: u64, acked: Option<LeaseId>, reply: Reply) -> Answer {
        Answer { run: self.run.clone(), worker: worker.to_string(), pull: counter, acked, reply }
    }

    /// Answers a held pull (`Wait` if nothing else), freeing what holding it cost.
    fn release(&mut self, held: &HeldPull, reply: Reply, out: &mut Vec<Action>) {
        self.held_bytes = self.held_bytes.saturating_sub(held.bytes);
        out.push(Action::Reply { pull: held.pull, answer: self.answer(&held.worker, held.counter, held.acked, reply) });
    }

    fn warn(&mut self, now: Now, reason: &'static str, text: impl FnOnce() -> String) {
        let run = &self.run;
        self.log.log(now, Level::Warn, reason, || format!("run {run}: {}", text()), &mut self.out_log);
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
