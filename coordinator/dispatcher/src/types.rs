//! What goes into the dispatcher and comes out of it, and what it reports.

use std::collections::BTreeMap;
use std::time::Duration;

use serde::Serialize;

use common::log_limit::LogLine;
use common::problems::Evaluation;
use protocol::{Answer, DecodeError, LeaseId, Message, WorkItem};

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
    /// Deaths of one candidate's leases closer together than this count once: a burst of workers
    /// lost together (a node, a mass kill) hands the candidate from one dead worker's held pull to
    /// the next, which says nothing about the candidate; one that kills each worker it reaches
    /// still reaches `max_attempts` after a few windows.
    pub death_window: Duration,
    /// How long a worker that vanished while the router was away may take to come back before its
    /// leases count as lost with it.
    pub mass_loss_grace: Duration,
    /// Largest encoded lease, bytes (kept under Zenoh's 64 KiB batch, so no fragmentation).
    pub max_lease_bytes: usize,
    /// Largest encoded results of one lease, bytes (well under the protocol's message limit).
    pub max_result_bytes: usize,
    /// Workers tracked at once; tokens beyond are ignored (counted).
    pub max_workers: usize,
    /// Active leases one worker may hold at once (one for a worker without a track record).
    pub max_leases_per_worker: usize,
    /// Most candidates in a lease of a worker without a track record in this run.
    pub unproven_lease_items: usize,
    /// No deadline of such a lease is shorter than this (nor longer than `lease_floor`).
    pub unproven_floor: Duration,
    /// A worker's vanished token counts as its departure only once it has not pulled for this
    /// long since (a live worker keeps a pull out): a token declared and withdrawn under its name
    /// by someone else then costs nothing. A worker holding leases that has not pulled for
    /// `hold` plus this long is taken as gone, token or not.
    pub silence: Duration,
    /// A vanished token counts as its worker's departure when the worker has not pulled for this
    /// long since (its held pull was answered at once, so a live worker pulls again within a
    /// round trip).
    pub departure_confirm: Duration,
    /// Pulls per second one worker may send (a burst of as many is allowed); beyond, they are
    /// dropped unanswered.
    pub pulls_per_worker_per_s: f64,
    /// Pulls per second from workers without a track record, all together; beyond, they are
    /// dropped unanswered (workers with one are never limited by others).
    pub unproven_pulls_per_s: f64,
    /// Held pulls carry their payload until answered: at most this many bytes of them are held;
    /// a larger pull is answered at once.
    pub max_held_bytes: usize,
    /// A pull larger than this is never held (it is answered at once, `Wait` if need be): an
    /// honest held pull carries no results.
    pub max_held_pull_bytes: usize,
    /// Candidates evaluated by a second worker, as a fraction (0: none), chosen by a seeded
    /// hash of the run seed and the candidate (`verify_seed`); a mismatch goes to a third worker.
    pub verify_fraction: f64,
    pub verify_seed: u64,
    /// A worker's results are all checked by another worker until this many of them were
    /// confirmed (with `verify_fraction > 0`): a liar is caught among its first results.
    pub verify_newcomer_results: u32,
    /// A candidate that waits this long for a second worker (none other comes: a fleet of one)
    /// is recorded with the result most workers handed in (counted as `unconfirmed`).
    pub verify_patience: Duration,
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
            death_window: Duration::from_secs(1),
            mass_loss_grace: Duration::from_secs(10),
            max_lease_bytes: 48 * 1024,
            max_result_bytes: 96 * 1024,
            max_workers: 16_384,
            max_leases_per_worker: 4,
            unproven_lease_items: 4,
            unproven_floor: Duration::from_millis(50),
            silence: Duration::from_secs(2),
            departure_confirm: Duration::from_millis(500),
            pulls_per_worker_per_s: 2000.0,
            unproven_pulls_per_s: 2000.0,
            max_held_bytes: 8 << 20,
            max_held_pull_bytes: 4096,
            verify_fraction: 0.0,
            verify_seed: 0,
            verify_newcomer_results: 10,
            verify_patience: Duration::from_secs(10),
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
    /// A pull arrived; `message` is what its bytes decoded to (signatures not yet checked),
    /// `bytes` its payload's size. It is answered (or dropped) now or later.
    Pull { pull: PullId, message: Result<Message, DecodeError>, bytes: usize },
    /// A worker's liveliness token appeared (`name` as read from its key).
    WorkerAppeared { name: String },
    /// A worker's token vanished; `router_lost` when this coordinator had lost its router then.
    WorkerVanished { name: String, router_lost: bool },
    /// The run loop hands out a generation's candidates. Generations before `oldest` survived:
    /// their leases close (late results are counted, not recorded). Standard NSGA-II has
    /// `oldest == generation`; a pipelined run keeps several generations open.
    Generation { generation: u32, items: Vec<WorkItem>, oldest: u32 },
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
    /// Confirmed by workers that agree (`--verify`): the result of the majority.
    Agreed { workers: Vec<Box<str>> },
}

/// What the dispatcher wants done.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Answer a pull (the adapter signs the answer with the run's key).
    Reply {
        pull: PullId,
        answer: Answer,
    },
    /// Answer a pull that is no message of this protocol version with an error text (no answer
    /// of ours could be read by its sender).
    RefuseUnreadable {
        pull: PullId,
        reason: String,
    },
    /// Drop a pull unanswered (over a rate limit): its sender's query ends empty.
    Drop {
        pull: PullId,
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
    /// Candidates held only by workers without a track record, copied to a proven idle worker.
    pub copied_from_unproven: u64,
    /// Pulls dropped unanswered over a rate limit.
    pub dropped_pulls: u64,
    /// Tokens that vanished while their worker kept pulling (a token withdrawn by someone else).
    pub phantom_departures: u64,
    /// Workers taken as gone because they stopped pulling while holding leases.
    pub silent_departures: u64,
    /// Candidates evaluated twice to check a worker (`--verify`), and those whose results
    /// disagreed.
    pub verified: u64,
    pub disagreements: u64,
    /// Workers caught in a disagreement as the odd one out: their results are no longer taken
    /// alone.
    pub caught_lying: u64,
    /// Candidates that waited for agreement in vain (no second worker) and were recorded with the
    /// result most workers handed in.
    pub unconfirmed: u64,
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
    pub held_bytes: usize,
    pub seen_counters: usize,
    pub votes: usize,
}

/// What the status key shows about the bus.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct BusStatus {
    /// Workers whose liveliness token is present.
    pub workers: usize,
    /// The watchdog re-queued the current generation and no result has come since.
    pub stalled: bool,
}
