//! The worker's serving policy as a pure state machine: which run to serve, probing other runs
//! while one is served, how many leases to keep at hand, delivering results until acknowledged,
//! backing off, and when to leave a run. Events go in (runs found, probes answered, a problem
//! built, a pull answered, a lease evaluated, the time) and actions come out (find runs, probe,
//! build, join, pull, evaluate, leave, log). It never touches Zenoh, threads or a clock: the time
//! is an argument, so tests drive it with a fake one. `worker::serve` is the thin Zenoh adapter.
//!
//! Nothing a coordinator sends is trusted: answers reach it only once the adapter has checked
//! their signature against the run's id and that they answer the pull they name; what they say is
//! bounded here (a wait is capped, a lease out of bounds refuses the run). What holds whatever
//! coordinators do (checked by `tests/serving_model.rs`):
//! - while it serves a run, a pull is out (or due within `longest_wait` or the backoff), so the
//!   coordinator can tell it alive, unless it is leaving the run as lost (it then only waits for
//!   the evaluation under way); at most `max_pulls_out` are out at once;
//! - each result batch rides on one pull at a time, and is kept until a reply acknowledges it
//!   (within `max_unacked`); every lease taken is evaluated exactly once;
//! - it leaves a run whose coordinator stops answering validly, token or not, and comes back to
//!   looking for runs; every table is bounded; no input panics it.
//!
//! # Layout
//! - [`settings`]: every duration and bound.
//! - `memory`: the runs it avoids (finished, refused, silent, idle), bounded.
//! - `deliveries`: results on their way back, and the prefetch depth.
//! - `run`: serving one run, pull after pull.
//! - this module: the phases (looking for a run, building its problem, serving it), and
//!   choosing among runs.

mod deliveries;
mod memory;
mod run;
pub mod settings;

use std::collections::HashMap;
use std::time::Duration;

use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use common::log_limit::{Level, LogLimiter, LogLine};
use protocol::{Answer, LeaseId, Pull, ResultBatch, ResultItem, WorkItem};

use memory::RunMemory;
use run::Run;
pub use settings::ServingSettings;

/// Time on the worker's clock: since an arbitrary start.
pub type Now = Duration;

/// What a probed run turned out to be (the adapter fetched its meta, checked its signature, its
/// problem's budget and whether this worker can build it).
#[derive(Clone, Debug, PartialEq)]
pub enum Probe {
    /// Its problem can be served.
    Servable,
    /// It cannot be served (another protocol version, a problem over the budget or of a model this
    /// worker does not have, a forged meta): the reason.
    Refused(String),
    /// Nobody answered.
    Silent,
}

/// What serving a run needs to know of its problem.
#[derive(Clone, Debug, PartialEq)]
pub struct ProblemInfo {
    pub digest: u64,
    /// (lower, upper) per variable: leases are checked against them.
    pub bounds: Vec<(f64, f64)>,
}

/// Why a pull has no answer.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum NoAnswer {
    /// The query ended without a valid answer (nobody answered, or only forgeries did).
    Nothing,
    /// Its timeout passed.
    Timeout,
}

/// Something that happened, for the policy to react to.
#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    /// Time passed.
    Tick,
    /// The answer to [`Action::FindRuns`]: the run ids announced on the bus.
    RunsFound(Vec<String>),
    /// The answer to [`Action::Probe`], per run.
    Probed(Vec<(String, Probe)>),
    /// The answer to [`Action::Build`].
    Built { run: String, outcome: Result<ProblemInfo, String> },
    /// The answer to a pull (numbered by its counter), checked by the adapter.
    Answered { pull: u64, answer: Result<Answer, NoAnswer> },
    /// A lease was evaluated: its results, and how long it took (wall seconds).
    Evaluated { lease: LeaseId, results: Vec<ResultItem>, seconds: f64 },
    /// The answer to [`Action::CheckCoordinator`].
    CoordinatorChecked { run: String, alive: bool },
    /// Stop serving (Ctrl-C, SIGTERM, or the in-process coordinator is done).
    Shutdown,
}

/// What the policy wants done.
#[derive(Clone, Debug, PartialEq)]
pub enum Action {
    /// Ask the bus which runs are announced (an [`Event::RunsFound`] follows).
    FindRuns,
    /// Fetch and check these runs' metas (one [`Event::Probed`] follows, for all of them).
    Probe(Vec<String>),
    /// Build this probed run's problem (an [`Event::Built`] follows).
    Build(String),
    /// Announce this worker on the run (its liveliness token).
    Join(String),
    /// Withdraw the token and drop the run's problem.
    Leave(String),
    /// Sign and send this pull (an [`Event::Answered`] follows, with its counter).
    Pull(Pull),
    /// Evaluate these candidates of a lease (an [`Event::Evaluated`] follows).
    Evaluate {
        lease: LeaseId,
        items: Vec<WorkItem>,
    },
    /// Ask the bus whether the run's coordinator token is still there.
    CheckCoordinator(String),
    Log(LogLine),
    /// Serving is over.
    Stop(Stopped),
}

/// Why serving stopped.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Stopped {
    Shutdown,
    /// `--once`: the run served ended.
    RunEnded,
    /// Pinned to a run (`--run`, `--once`) this worker cannot serve: why.
    Refused {
        run: String,
        reason: String,
    },
}

/// Who this worker is and what it is told to do.
#[derive(Clone, Debug)]
pub struct Identity {
    /// Its certified name.
    pub name: String,
    pub threads: u32,
    /// Serve only this run.
    pub pinned: Option<String>,
    /// Stop when the run served ends.
    pub once: bool,
}

enum Phase {
    /// No run: looking for one.
    Looking {
        next_look: Now,
        asked: bool,
        probing: bool,
    },
    /// A run was chosen: its problem is being built.
    Building {
        run: String,
    },
    Serving(Box<Run>),
    Stopped,
}

/// The state machine. See the module's documentation.
pub struct Serving {
    s: ServingSettings,
    me: Identity,
    phase: Phase,
    memory: RunMemory,
    /// The counter of the last pull sent (strictly increasing for this incarnation).
    counter: u64,
    /// Other runs found servable while serving one, when they were last probed.
    others: HashMap<String, Now>,
    /// While serving: when the bus was last asked for runs, and whether an answer is awaited.
    last_scan: Option<Now>,
    scanning: bool,
    /// Results of a run that was lost, kept in case it comes back.
    carry: Option<(String, Vec<ResultBatch>)>,
    /// The lease being evaluated, whatever run it is of: one evaluation at a time uses the
    /// cores, so a run joined while one of a run left is still evaluating waits for it.
    evaluating: Option<LeaseId>,
    /// Leases taken lately, in any run: a second copy of one is not evaluated.
    recent_leases: std::collections::VecDeque<LeaseId>,
    last_waiting_log: Option<Now>,
    rng: ChaCha8Rng,
    log: LogLimiter,
    out: Vec<Action>,
}

impl Serving {
    /// `rng` picks among runs (the adapter seeds it from the OS: it steers no result).
    pub fn new(me: Identity, settings: ServingSettings, rng: ChaCha8Rng) -> Self {
        let memory = RunMemory::new(settings.remembered_runs);
        Self {
            s: settings,
            me,
            phase: Phase::Looking { next_look: Duration::ZERO, asked: false, probing: false },
            memory,
            counter: 0,
            others: HashMap::new(),
            last_scan: None,
            scanning: false,
            carry: None,
            evaluating: None,
            recent_leases: std::collections::VecDeque::new(),
            last_waiting_log: None,
            rng,
            log: LogLimiter::new(Duration::from_secs(10)),
            out: Vec::new(),
        }
    }

    /// The run being served, if any.
    pub fn run(&self) -> Option<&str> {
        match &self.phase {
            Phase::Serving(r) => Some(r.id()),
            Phase::Building { run } => Some(run),
            _ => None,
        }
    }

    pub fn is_stopped(&self) -> bool {
        matches!(self.phase, Phase::Stopped)
    }

    /// Sizes of its tables, to check that they stay bounded.
    pub fn footprint(&self) -> Footprint {
        let (pulls_out, at_hand, unacked, leaving_lost) = match &self.phase {
            Phase::Serving(r) => r.footprint(),
            _ => (0, 0, 0, false),
        };
        Footprint {
            remembered_runs: self.memory.len(),
            other_runs: self.others.len(),
            pulls_out,
            at_hand,
            unacked,
            leaving_lost,
        }
    }

    /// When the policy next has something to do without an event (the adapter sleeps until then).
    pub fn next_deadline(&self, now: Now) -> Option<Now> {
        match &self.phase {
            Phase::Looking { next_look, asked, probing } => (!asked && !probing).then_some(*next_look),
            Phase::Building { .. } | Phase::Stopped => None,
            Phase::Serving(r) => {
                let scan = self.last_scan.map_or(now, |t| t + self.s.scan_every);
                Some(r.next_deadline(now, &self.s).min(scan.max(now)))
            }
        }
    }

    /// Reacts to one event; the actions it takes are appended to `out`.
    pub fn handle(&mut self, now: Now, event: Event, out: &mut Vec<Action>) {
        match event {
            Event::Shutdown => {
                self.leave_run();
                self.phase = Phase::Stopped;
                self.out.push(Action::Stop(Stopped::Shutdown));
            }
            _ if self.is_stopped() => {}
            Event::Tick => {}
            Event::RunsFound(runs) => self.on_runs_found(now, runs),
            Event::Probed(outcomes) => self.on_probed(now, outcomes),
            Event::Built { run, outcome } => self.on_built(now, run, outcome),
            Event::Answered { pull, answer } => {
                if let Phase::Serving(r) = &mut self.phase {
                    r.answered(now, pull, answer, &self.s, &mut self.recent_leases);
                    self.out.extend(r.notes.drain(..).map(Action::Log));
                }
            }
            Event::Evaluated { lease, results, seconds } => {
                if self.evaluating == Some(lease) {
                    self.evaluating = None;
                }
                if let Phase::Serving(r) = &mut self.phase {
                    r.evaluated(lease, results, seconds);
                }
            }
            Event::CoordinatorChecked { run, alive } => {
                if let Phase::Serving(r) = &mut self.phase
                    && r.id() == run
                {
                    r.checked(now, alive);
                }
            }
        }
        if !self.is_stopped() {
            self.step(now);
        }
        out.append(&mut self.out);
    }

    fn warn(&mut self, now: Now, reason: &'static str, text: impl FnOnce() -> String) {
        let mut lines = Vec::new();
        self.log.log(now, Level::Warn, reason, text, &mut lines);
        self.out.extend(lines.into_iter().map(Action::Log));
    }

    fn info(&mut self, text: String) {
        self.out.push(Action::Log(LogLine { level: Level::Info, text }));
    }

    /// What the current phase wants now.
    fn step(&mut self, now: Now) {
        match &mut self.phase {
            Phase::Looking { next_look, asked, probing } => {
                if !*asked && !*probing && now >= *next_look {
                    *asked = true;
                    self.out.push(Action::FindRuns);
                }
            }
            Phase::Building { .. } | Phase::Stopped => {}
            Phase::Serving(_) => self.serve(now),
        }
    }

    fn serve(&mut self, now: Now) {
        let Phase::Serving(r) = &mut self.phase else { return };
        let others_known = !self.others.is_empty() && self.me.pinned.is_none();
        let mut counter = self.counter;
        let mut slot = self.evaluating;
        let end = r.step(now, &self.s, &mut counter, &mut slot, others_known, &mut self.out);
        self.counter = counter;
        self.evaluating = slot;
        if let Some(end) = end {
            self.end_run(now, end);
            return;
        }
        // Other runs are looked at while this one is served (never joined until it is left).
        if self.me.pinned.is_none()
            && !self.scanning
            && self.last_scan.is_none_or(|t| now.saturating_sub(t) >= self.s.scan_every)
        {
            self.scanning = true;
            self.last_scan = Some(now);
            self.out.push(Action::FindRuns);
        }
    }

    fn on_runs_found(&mut self, now: Now, mut runs: Vec<String>) {
        runs.sort();
        runs.dedup();
        let current = self.run().map(str::to_string);
        let pinned = self.me.pinned.clone();
        runs.retain(|r| {
            protocol::valid_run_id(r)
                && !self.memory.excludes(r, now)
                && pinned.as_ref().is_none_or(|p| p == r)
                && current.as_ref() != Some(r)
        });
        // A random subset when there are many: announcements are free to make.
        let key: u64 = self.rng.random();
        runs.sort_by_key(|r| fnv(r, key));
        runs.truncate(self.s.max_probed_runs);
        match &mut self.phase {
            Phase::Looking { next_look, asked, probing } => {
                *asked = false;
                if runs.is_empty() {
                    *next_look = now + self.s.look_every;
                    if self.last_waiting_log.is_none_or(|t| now.saturating_sub(t) >= self.s.waiting_log_every) {
                        self.last_waiting_log = Some(now);
                        self.info("waiting for a run: no coordinator on the bus".into());
                    }
                } else {
                    *probing = true;
                    self.out.push(Action::Probe(runs));
                }
            }
            Phase::Serving(_) | Phase::Building { .. } => {
                self.scanning = false;
                // Forget runs gone from the bus; probe the ones not looked at lately.
                self.others.retain(|r, _| runs.contains(r));
                let stale: Vec<String> = runs
                    .into_iter()
                    .filter(|r| self.others.get(r).is_none_or(|t| now.saturating_sub(*t) >= self.s.scan_every * 4))
                    .collect();
                if !stale.is_empty() {
                    self.scanning = true;
                    self.out.push(Action::Probe(stale));
                }
            }
            Phase::Stopped => {}
        }
    }

    fn on_probed(&mut self, now: Now, outcomes: Vec<(String, Probe)>) {
        let mut servable = Vec::new();
        for (run, probe) in outcomes {
            match probe {
                Probe::Servable => servable.push(run),
                Probe::Silent => self.memory.avoid(&run, now, self.s.avoid_silent, self.s.longest_avoidance),
                Probe::Refused(reason) => {
                    if self.me.pinned.as_ref() == Some(&run) || (self.me.once && self.run().is_none()) {
                        self.leave_run();
                        self.phase = Phase::Stopped;
                        self.out.push(Action::Stop(Stopped::Refused { run, reason }));
                        return;
                    }
                    let shown = run.clone();
                    self.warn(now, "skip-run", || format!("run {shown}: skipping this run: {reason}"));
                    self.memory.avoid(&run, now, self.s.avoid_refused, self.s.longest_avoidance);
                }
            }
        }
        match &mut self.phase {
            Phase::Looking { next_look, probing, .. } => {
                *probing = false;
                if servable.is_empty() {
                    *next_look = now + self.s.look_every;
                    return;
                }
                let run = servable.swap_remove(self.rng.random_range(0..servable.len()));
                for other in servable {
                    self.others.insert(other, now);
                }
                self.out.push(Action::Build(run.clone()));
                self.phase = Phase::Building { run };
            }
            Phase::Serving(_) | Phase::Building { .. } => {
                self.scanning = false;
                for run in servable {
                    self.others.insert(run, now);
                }
            }
            Phase::Stopped => {}
        }
    }

    fn on_built(&mut self, now: Now, run: String, outcome: Result<ProblemInfo, String>) {
        if !matches!(&self.phase, Phase::Building { run: r } if *r == run) {
            return;
        }
        match outcome {
            Ok(problem) => {
                self.others.remove(&run);
                let kept = self.carry.take().filter(|(r, _)| *r == run).map(|(_, b)| b).unwrap_or_default();
                self.out.push(Action::Join(run.clone()));
                self.info(format!("serving run {run}"));
                let r = Run::new(run, problem, kept, &self.me, now, &self.s);
                self.phase = Phase::Serving(Box::new(r));
            }
            Err(reason) => {
                self.phase = Phase::Looking { next_look: now, asked: false, probing: false };
                self.on_probed(now, vec![(run, Probe::Refused(reason))]);
            }
        }
    }

    /// Withdraws from the run being served, if any.
    fn leave_run(&mut self) {
        if let Some(run) = self.run().map(str::to_string) {
            self.out.push(Action::Leave(run));
        }
    }

    /// The run being served is over for this worker: why, and what follows.
    fn end_run(&mut self, now: Now, end: run::End) {
        let Phase::Serving(r) = std::mem::replace(&mut self.phase, Phase::Stopped) else { return };
        let run = r.id().to_string();
        self.out.push(Action::Leave(run.clone()));
        let looking = Phase::Looking { next_look: now, asked: false, probing: false };
        match end {
            run::End::Finished => {
                self.info(format!("run {run} finished"));
                self.memory.finish(&run);
                if self.me.once {
                    self.out.push(Action::Stop(Stopped::RunEnded));
                    return;
                }
            }
            run::End::Lost(unsent) => {
                self.warn(now, "lost", || format!("lost the coordinator of run {run}; looking for a run again"));
                self.carry = (!unsent.is_empty()).then_some((run.clone(), unsent));
                self.memory.avoid(&run, now, self.s.backoff_max, self.s.longest_avoidance);
            }
            run::End::Idle => {
                self.info(format!("no work from run {run} for a while and other runs are on the bus: trying them"));
                self.memory.avoid(&run, now, self.s.avoid_idle, self.s.longest_avoidance);
            }
            run::End::Rotate => {
                // Its turn is over; it may be chosen again at once, as any other.
                self.others.insert(run.clone(), now);
            }
            run::End::Refused(reason) => {
                if self.me.pinned.is_some() || self.me.once {
                    self.out.push(Action::Stop(Stopped::Refused { run, reason }));
                    return;
                }
                let shown = run.clone();
                self.warn(now, "skip-run", || format!("run {shown}: skipping this run: {reason}"));
                self.memory.avoid(&run, now, self.s.avoid_refused, self.s.longest_avoidance);
            }
        }
        self.phase = looking;
        // Runs already known servable are chosen among at once, without a round of probes.
        self.others.retain(|r, _| !self.memory.excludes(r, now));
        if !self.others.is_empty() && self.me.pinned.is_none() {
            let known: Vec<String> = self.others.keys().cloned().collect();
            let pick = known[self.rng.random_range(0..known.len())].clone();
            self.others.remove(&pick);
            self.out.push(Action::Build(pick.clone()));
            self.phase = Phase::Building { run: pick };
        }
    }
}

/// Sizes of the policy's tables.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Footprint {
    pub remembered_runs: usize,
    pub other_runs: usize,
    pub pulls_out: usize,
    pub at_hand: usize,
    pub unacked: usize,
    /// The run served is lost and being left (after the evaluation under way).
    pub leaving_lost: bool,
}

/// A keyed FNV-1a of a run id, to order runs at random.
fn fnv(text: &str, key: u64) -> u64 {
    text.bytes().fold(0xcbf2_9ce4_8422_2325u64 ^ key, |h, b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// A lease must fit the problem: 1 to [`protocol::limits::MAX_LEASE_ITEMS`] candidates of the
/// right length, every variable finite and within its bounds.
pub fn check_lease(items: &[WorkItem], bounds: &[(f64, f64)]) -> Result<(), String> {
    let max = protocol::limits::MAX_LEASE_ITEMS;
    if items.is_empty() || items.len() > max {
        return Err(format!("a lease of {} candidates (1 to {max} expected)", items.len()));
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
