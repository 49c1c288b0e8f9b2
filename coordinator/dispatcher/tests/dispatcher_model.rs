//! A model-based test of the dispatcher: proptest generates interleavings of honest and faulty
//! workers (killed, hung, late, duplicating, losing replies, returning partial or empty leases,
//! forging results, hoarding, claiming absurd numbers, flooding tokens and names), and after every
//! step the invariants are checked:
//! - each candidate is recorded at most once, with the honest result, and only from a lease that
//!   contained it and was issued to the worker that handed it in (or marked failed as poison); with
//!   `--verify 1.0`, liars take part, and every record is the honest result two workers agreed on;
//! - pulls replayed, sent under a token someone withdrew, flooding from fresh names, oversized or
//!   from a worker killed behind a token it still seems to hold change nothing recorded;
//! - every pull is answered at most once (the harness asserts it), and all are answered at the end;
//! - the dispatcher's tables stay within O(population + worker cap);
//! - no input panics it.
//!
//! Then the faulty workers stop (hung ones keep their leases and tokens) and the run must complete
//! every generation, exactly once per candidate, within a bounded simulated time, as long as one
//! honest worker lives (one is started if every honest one was killed).

mod support;

use std::collections::{HashMap, HashSet};
use std::time::Duration;

use common::problems::Scores;
use dispatcher::{DispatchSettings, Event, PullId, Source};
use proptest::prelude::*;
use protocol::{LeaseId, Reply, ResultBatch, ResultItem, WorkItem};
use support::*;

const MAX_WORKERS: usize = 48;
/// A real worker's get gives up after this (Zenoh's query timeout); a later reply is lost.
const PULL_TIMEOUT: Duration = Duration::from_secs(10);

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Honest,
    /// Returns only part of its leases.
    Partial,
    /// Returns its leases empty.
    Empty,
    /// Sends every batch twice.
    Duplicating,
    /// Keeps results back for a long while before handing them in.
    Late,
    /// Takes leases and never returns them.
    Hoarder,
    /// Hands in wrong values for every third candidate (only in worlds with `--verify 1.0`).
    Liar,
}

#[derive(Clone, Debug)]
enum Op {
    /// One step of a worker's own loop.
    Step(usize),
    Advance(u64),
    Kill(usize),
    Hang(usize),
    Resume(usize),
    Spawn(Kind),
    /// The reply to this worker's current pull is lost on the way.
    LoseReply(usize),
    /// Results of a lease id nobody issued, under this worker's name or another's.
    ForgeUnknown(usize, bool),
    /// Results under another worker's real lease id, with its own name (the id leaked somehow).
    ForgeOthersLease(usize),
    /// Its own lease, handed in with results for candidates it does not hold, or malformed ones.
    ForgeOwnLease(usize, u8),
    /// A pull with absurd numbers or a bad name.
    Absurd(u8),
    /// Many tokens at once, none of which ever pulls.
    TokenFlood(u8),
    /// A pull from a name with no token.
    Tokenless,
    /// A pull under another worker's name, without its key, handing in forged results.
    Impersonate(usize),
    /// Someone declares and withdraws a token under a live worker's name.
    Phantom(usize),
    /// A worker's last pull, read off the bus, sent again verbatim.
    Replay(usize),
    /// Many pulls at once from fresh names.
    Flood(u8),
    /// A worker's pull arrives with a huge payload size.
    Oversized(usize),
    /// A worker dies and someone keeps a copy of its token declared: no token event.
    MaskedKill(usize),
}

fn op() -> impl Strategy<Value = Op> {
    let kind = prop_oneof![
        3 => Just(Kind::Honest),
        1 => Just(Kind::Partial),
        1 => Just(Kind::Empty),
        1 => Just(Kind::Duplicating),
        1 => Just(Kind::Late),
        1 => Just(Kind::Hoarder),
        1 => Just(Kind::Liar),
    ];
    prop_oneof![
        20 => (0usize..16).prop_map(Op::Step),
        6 => (1u64..4000).prop_map(Op::Advance),
        1 => (0usize..16).prop_map(Op::Kill),
        1 => (0usize..16).prop_map(Op::Hang),
        1 => (0usize..16).prop_map(Op::Resume),
        2 => kind.prop_map(Op::Spawn),
        1 => (0usize..16).prop_map(Op::LoseReply),
        1 => (0usize..16, any::<bool>()).prop_map(|(a, b)| Op::ForgeUnknown(a, b)),
        1 => (0usize..16).prop_map(Op::ForgeOthersLease),
        1 => (0usize..16, any::<u8>()).prop_map(|(a, b)| Op::ForgeOwnLease(a, b)),
        1 => any::<u8>().prop_map(Op::Absurd),
        1 => any::<u8>().prop_map(Op::TokenFlood),
        1 => Just(Op::Tokenless),
        1 => (0usize..16).prop_map(Op::Impersonate),
        1 => (0usize..16).prop_map(Op::Phantom),
        1 => (0usize..16).prop_map(Op::Replay),
        1 => any::<u8>().prop_map(Op::Flood),
        1 => (0usize..16).prop_map(Op::Oversized),
        1 => (0usize..16).prop_map(Op::MaskedKill),
    ]
}

struct Actor {
    name: String,
    kind: Kind,
    alive: bool,
    hung: bool,
    /// The pull it waits on, and when it was sent.
    waiting: Option<(PullId, Duration)>,
    lose_next_reply: bool,
    /// Leases it holds (a faulty one may hold several), with the time its evaluation is done.
    leases: Vec<(LeaseReply, Duration)>,
    /// Results not yet acknowledged, and when they may be handed in.
    carry: Option<(ResultBatch, Duration)>,
    done: bool,
}

struct World {
    h: Harness,
    actors: Vec<Actor>,
    n_items: u32,
    generations: u32,
    /// Generations bred ahead: up to `pipeline + 1` are open at once, as in a pipelined run.
    pipeline: u32,
    /// The oldest open generation, and the newest handed out.
    generation: u32,
    newest: u32,
    finished: bool,
    /// Every lease issued: who it went to and what it holds.
    issued: HashMap<LeaseId, (String, HashSet<(u32, u32)>)>,
    /// Who sent each pull (the name it claimed).
    pull_name: HashMap<PullId, String>,
    /// Pulls whose answer was looked at for leases.
    learned: HashSet<PullId>,
    recorded: HashSet<(u32, u32)>,
    checked_records: usize,
    spawned: usize,
    flood: usize,
    fakes: HashSet<String>,
    /// `--verify 1.0`: liars may join, and every record must be agreed by two workers.
    verify: bool,
}

impl World {
    fn new(n_items: u32, generations: u32, pipeline: u32, initial: &[Kind], verify: bool) -> Self {
        // With verification, the patience is longer than any run here: a candidate is only ever
        // recorded when two workers agree.
        let settings = DispatchSettings {
            max_workers: MAX_WORKERS,
            verify_fraction: if verify { 1.0 } else { 0.0 },
            verify_seed: 3,
            verify_patience: Duration::from_secs(1 << 30),
            ..DispatchSettings::default()
        };
        let mut w = World {
            h: Harness::new(settings),
            actors: vec![],
            n_items,
            generations,
            pipeline,
            generation: 1,
            newest: 1,
            finished: false,
            issued: HashMap::new(),
            pull_name: HashMap::new(),
            learned: HashSet::new(),
            recorded: HashSet::new(),
            checked_records: 0,
            spawned: 0,
            flood: 0,
            fakes: HashSet::new(),
            verify,
        };
        for &k in initial {
            w.spawn(k);
        }
        w.h.generation(1, n_items);
        w
    }

    fn spawn(&mut self, kind: Kind) {
        // At most two liars, and only where verification is on: with two, five results of one
        // candidate hold three honest ones, so no candidate is left undecided.
        let liars = self.actors.iter().filter(|a| a.kind == Kind::Liar).count();
        let kind = if kind == Kind::Liar && (!self.verify || liars >= 2) { Kind::Honest } else { kind };
        if self.actors.len() >= 16 {
            return;
        }
        let name = format!("w{}", self.spawned);
        self.spawned += 1;
        self.h.appear(&name);
        self.actors.push(Actor {
            name,
            kind,
            alive: true,
            hung: false,
            waiting: None,
            lose_next_reply: false,
            leases: vec![],
            carry: None,
            done: false,
        });
    }

    /// Sends a pull, remembering which name sent it.
    fn send(&mut self, request: PullRequest) -> PullId {
        let name = request.worker.clone();
        let pull = self.h.pull(request);
        self.pull_name.insert(pull, name);
        pull
    }

    /// Notes every lease issued so far, whoever it went to; and answers the dispatcher's token
    /// checks as the bus would (a token exists for living workers and flooded fakes).
    fn learn_leases(&mut self) {
        for name in std::mem::take(&mut self.h.token_checks) {
            let alive =
                self.actors.iter().any(|a| a.alive && support::name(&a.name) == name) || self.fakes.contains(&name);
            if alive {
                self.h.handle(Event::WorkerAppeared { name });
            }
        }
        for (pull, action) in &self.h.answers {
            if !self.learned.insert(*pull) {
                continue;
            }
            if let Some(l) = lease_in(action) {
                let owner = self.pull_name.get(pull).cloned().unwrap_or_default();
                let items = l.items.iter().map(|i| (i.generation, i.index)).collect();
                self.issued.insert(l.lease, (owner, items));
            }
        }
    }

    fn step(&mut self, a: usize) {
        let now = self.h.now;
        let actor = &mut self.actors[a];
        if !actor.alive || actor.hung || actor.done {
            return;
        }
        // A pull in flight: its answer, if any has come.
        if let Some((pull, sent)) = actor.waiting {
            match self.h.answers.get(&pull).cloned() {
                None if now.saturating_sub(sent) < PULL_TIMEOUT => {}
                None => actor.waiting = None,
                Some(action) => {
                    actor.waiting = None;
                    if std::mem::take(&mut actor.lose_next_reply) {
                        return;
                    }
                    if matches!(reply_in(&action), Some(Reply::Done)) {
                        actor.done = true;
                    }
                    let acked = acked_in(&action);
                    if acked.is_some() && actor.carry.as_ref().map(|c| c.0.lease) == acked {
                        actor.carry = None;
                    }
                    if let Some(l) = lease_in(&action) {
                        let busy = Duration::from_micros(500 * l.items.len() as u64);
                        actor.leases.push((l, now + busy));
                    }
                }
            }
            return;
        }
        let kind = actor.kind;
        // Evaluation finished: the results become the carry (hoarders never return anything).
        if actor.carry.is_none() && kind != Kind::Hoarder {
            if let Some(i) = actor.leases.iter().position(|(_, t)| *t <= now) {
                let (lease, _) = actor.leases.remove(i);
                let mut batch = results(lease.lease, &lease.items);
                match kind {
                    Kind::Partial => batch.items.truncate(batch.items.len() / 2),
                    Kind::Empty => batch.items.clear(),
                    Kind::Liar => {
                        // Each liar its own lie, so two liars never agree.
                        let lie = 10.0 + a as f64;
                        for item in batch.items.iter_mut().filter(|i| i.index % 3 == 0) {
                            item.evaluation = Ok(Scores { objectives: vec![lie, lie], constraints: vec![] });
                        }
                    }
                    _ => {}
                }
                let when = if kind == Kind::Late { now + Duration::from_secs(70) } else { now };
                actor.carry = Some((batch, when));
            } else if !actor.leases.is_empty() {
                return; // still evaluating
            }
        }
        let ready = actor.carry.as_ref().filter(|(_, when)| *when <= now).map(|(b, _)| b.clone());
        // Late workers keep asking for more while they sit on results; the others wait for them.
        if actor.carry.is_some() && ready.is_none() && kind != Kind::Late {
            return;
        }
        let name = actor.name.clone();
        if kind == Kind::Duplicating
            && let Some(b) = &ready
        {
            self.send(request(&name, Some(b.clone())));
        }
        let pull = self.send(request(&name, ready));
        self.actors[a].waiting = Some((pull, now));
    }

    fn apply(&mut self, op: &Op) {
        let n = self.actors.len().max(1);
        match *op {
            Op::Step(a) => self.step(a % n),
            Op::Advance(ms) => self.h.advance(Duration::from_millis(ms)),
            Op::Kill(a) => {
                if let Some(actor) = self.actors.get_mut(a % n)
                    && actor.alive
                {
                    actor.alive = false;
                    let name = actor.name.clone();
                    self.h.vanish(&name);
                }
            }
            Op::Hang(a) => {
                if let Some(actor) = self.actors.get_mut(a % n) {
                    actor.hung = true;
                }
            }
            Op::Resume(a) => {
                if let Some(actor) = self.actors.get_mut(a % n) {
                    actor.hung = false;
                }
            }
            Op::Spawn(kind) => self.spawn(kind),
            Op::LoseReply(a) => {
                if let Some(actor) = self.actors.get_mut(a % n) {
                    actor.lose_next_reply = true;
                }
            }
            Op::ForgeUnknown(a, other_name) => {
                let name = if other_name { "w0".to_string() } else { format!("mallory{}", a) };
                let batch = self.forged(LeaseId(0xdead_0000 + a as u128), 0..self.n_items);
                self.send(request(&name, Some(batch)));
            }
            Op::ForgeOthersLease(a) => {
                let me = self.actors.get(a % n).map(|x| x.name.clone()).unwrap_or_default();
                let certified = support::name(&me);
                if let Some((&id, (_, items))) = self.issued.iter().find(|(_, (owner, _))| *owner != certified) {
                    let items: Vec<u32> = items.iter().map(|&(_, i)| i).collect();
                    let batch = self.forged(id, items.into_iter());
                    self.send(request(&me, Some(batch)));
                }
            }
            Op::ForgeOwnLease(a, how) => {
                let Some(actor) = self.actors.get_mut(a % n) else { return };
                if !actor.alive || actor.leases.is_empty() {
                    return;
                }
                let (lease, _) = actor.leases.remove(0);
                let name = actor.name.clone();
                let mut batch = results(lease.lease, &lease.items);
                match how % 4 {
                    // Candidates it does not hold.
                    0 => {
                        for item in &mut batch.items {
                            item.index = (item.index + 1) % self.n_items;
                            item.evaluation = Ok(Scores { objectives: vec![-1.0, -1.0], constraints: vec![] });
                        }
                        batch.items.retain(|i| !lease.items.iter().any(|l| l.index == i.index));
                    }
                    // Wrong number of objectives.
                    1 => {
                        for item in &mut batch.items {
                            item.evaluation = Ok(Scores { objectives: vec![-1.0], constraints: vec![-1.0] });
                        }
                    }
                    // Non-finite.
                    2 => {
                        for item in &mut batch.items {
                            item.evaluation = Ok(Scores { objectives: vec![f64::NAN, -1.0], constraints: vec![] });
                        }
                    }
                    // Another generation's candidates.
                    _ => {
                        for item in &mut batch.items {
                            item.generation += 1;
                            item.evaluation = Ok(Scores { objectives: vec![-1.0, -1.0], constraints: vec![] });
                        }
                    }
                }
                let pull = self.send(request(&name, Some(batch)));
                if self.actors[a % n].waiting.is_none() {
                    self.actors[a % n].waiting = Some((pull, self.h.now));
                }
            }
            Op::Absurd(v) => {
                let name = self.actors.get(v as usize % n).map(|x| x.name.clone()).unwrap_or_else(|| "w0".into());
                let mut r = request(&name, None);
                match v % 6 {
                    0 => r.seconds_per_candidate = f64::NAN,
                    1 => r.seconds_per_candidate = 1e300,
                    2 => r.threads = u32::MAX,
                    3 => r.worker = "x".repeat(5000),
                    4 => r.worker = "bad/name*".into(),
                    _ => r.problem_digest ^= 1,
                }
                self.send(r);
            }
            Op::TokenFlood(k) => {
                for _ in 0..(k as usize % 40) {
                    self.flood += 1;
                    let name = format!("fake{}", self.flood);
                    self.h.appear(&name);
                    self.fakes.insert(support::name(&name));
                }
            }
            Op::Impersonate(a) => {
                let victim = self.actors.get(a % n).map(|x| x.name.clone()).unwrap_or_else(|| "w0".into());
                let lease = self.issued.keys().next().copied().unwrap_or(LeaseId(1));
                let r = request(&victim, Some(self.forged(lease, 0..self.n_items)));
                let name = r.worker.clone();
                let pull = self.h.pull_signed_by(r, Some("impostor"));
                self.pull_name.insert(pull, name);
            }
            Op::Phantom(a) => {
                if let Some(actor) = self.actors.get(a % n).filter(|x| x.alive) {
                    let name = actor.name.clone();
                    self.h.vanish(&name);
                }
            }
            Op::Replay(a) => {
                let Some(actor) = self.actors.get(a % n) else { return };
                if let Some(message) = self.h.last_messages.get(&support::name(&actor.name)).cloned() {
                    let name = support::name(&actor.name);
                    let pull = self.h.pull_raw(Ok(message));
                    self.pull_name.insert(pull, name);
                }
            }
            Op::Flood(k) => {
                for i in 0..(k as usize % 8) * 50 {
                    self.flood += 1;
                    let name = format!("flood{}-{i}", self.flood);
                    self.send(request(&name, None));
                }
            }
            Op::Oversized(a) => {
                // One of its pulls arrives claiming 250 kB: never held, answered at once.
                let Some(actor) = self.actors.get(a % n).filter(|x| x.alive && x.waiting.is_none()) else { return };
                let r = request(&actor.name.clone(), None);
                let name = r.worker.clone();
                let pull = self.h.pull_signed_sized(r, None, Some(250_000));
                self.pull_name.insert(pull, name);
            }
            Op::MaskedKill(a) => {
                if let Some(actor) = self.actors.get_mut(a % n) {
                    actor.alive = false;
                }
            }
            Op::Tokenless => {
                self.flood += 1;
                let name = format!("ghost{}", self.flood);
                self.send(request(&name, None));
            }
        }
        self.learn_leases();
        self.check();
        self.advance_run();
    }

    fn forged(&self, lease: LeaseId, indices: impl Iterator<Item = u32>) -> ResultBatch {
        ResultBatch {
            lease,
            items: indices
                .map(|index| ResultItem {
                    generation: self.generation,
                    index,
                    evaluation: Ok(Scores { objectives: vec![-1.0, -1.0], constraints: vec![] }),
                })
                .collect(),
        }
    }

    /// The run loop: once the oldest open generation is complete it survives, and the next ones
    /// are handed out (up to `pipeline` ahead of the new oldest, as `Nsga2` breeds them); then
    /// the end.
    fn advance_run(&mut self) {
        while !self.finished && (0..self.n_items).all(|i| self.recorded.contains(&(self.generation, i))) {
            if self.generation == self.generations {
                self.finished = true;
                self.h.handle(Event::Finish);
            } else {
                self.generation += 1;
                let last = (self.generation + self.pipeline).min(self.generations);
                while self.newest < last {
                    self.newest += 1;
                    let (newest, oldest) = (self.newest, self.generation);
                    self.h.generation_pipelined(newest, self.n_items, oldest);
                }
            }
            self.learn_leases();
            self.check();
        }
    }

    fn check(&mut self) {
        let item = |g: u32, i: u32| WorkItem { generation: g, index: i, x: vec![g as f64, i as f64 / 1000.0] };
        for r in &self.h.records[self.checked_records..] {
            assert!(r.index < self.n_items, "{r:?}");
            assert!(self.recorded.insert((r.generation, r.index)), "recorded twice: {r:?}");
            match &r.source {
                Source::Lease { lease, worker } => {
                    assert!(!self.verify, "with --verify 1.0 every record is agreed: {r:?}");
                    let (owner, items) = self.issued.get(lease).unwrap_or_else(|| panic!("never issued: {r:?}"));
                    assert_eq!(&**worker, owner.as_str(), "recorded from a lease held by another: {r:?}");
                    assert!(items.contains(&(r.generation, r.index)), "not in its lease: {r:?}");
                    assert_eq!(r.evaluation, honest(&item(r.generation, r.index)), "a forged value got in");
                }
                Source::Poisoned => assert!(r.evaluation.as_ref().is_err_and(|e| e.contains("lost"))),
                Source::Agreed { workers } => {
                    assert!(self.verify, "no candidate is voted on without --verify: {r:?}");
                    assert!(workers.len() >= 2, "recorded without two workers agreeing: {r:?}");
                    assert_eq!(r.evaluation, honest(&item(r.generation, r.index)), "a lie got in: {r:?}");
                }
            }
        }
        self.checked_records = self.h.records.len();
        let f = self.h.d.footprint();
        // Candidates of the open generations.
        let n = self.n_items as usize * (self.pipeline as usize + 1);
        assert!(f.workers <= MAX_WORKERS, "{f:?}");
        assert!(f.active_leases <= 2 * n, "each candidate is in at most two active leases: {f:?}");
        assert!(f.lease_items <= 4 * n, "two active copies at most, and an overdue budget of 2n: {f:?}");
        assert!(f.closed_leases <= 2 * n + 2 * MAX_WORKERS + 64, "{f:?}");
        assert!(f.held_pulls <= f.workers && f.active_workers <= f.workers, "{f:?}");
        assert!(f.tokenless_pulls <= DispatchSettings::default().max_tokenless_pulls, "{f:?}");
        assert!(f.held_bytes <= DispatchSettings::default().max_held_bytes, "{f:?}");
        assert!(f.votes <= n, "{f:?}");
        assert!(f.pending <= n, "{f:?}");
    }

    /// Faulty workers stop; the honest ones (one more if none lives; two with verification,
    /// which needs two to agree) must finish the run. Liars go on lying.
    fn drain(&mut self) {
        for actor in &mut self.actors {
            if actor.kind != Kind::Honest && actor.kind != Kind::Liar {
                actor.done = true;
            }
        }
        let needed = if self.verify { 2 } else { 1 };
        while self.actors.iter().filter(|a| a.kind == Kind::Honest && a.alive && !a.hung).count() < needed {
            if self.actors.len() >= 16 {
                let i = self.actors.iter().position(|a| a.kind != Kind::Honest || !a.alive || a.hung).unwrap_or(0);
                self.actors.remove(i);
            }
            self.spawn(Kind::Honest);
        }
        let budget = Duration::from_secs(200) * self.generations;
        let start = self.h.now;
        while !(self.finished && self.h.d.is_done(self.h.now)) {
            assert!(
                self.h.now - start < budget,
                "no progress: generation {} with {} of {} recorded after {:?}; {:?}",
                self.generation,
                (0..self.n_items).filter(|&i| self.recorded.contains(&(self.generation, i))).count(),
                self.n_items,
                self.h.now - start,
                self.h.d.footprint()
            );
            for a in 0..self.actors.len() {
                if matches!(self.actors[a].kind, Kind::Honest | Kind::Liar) {
                    self.step(a);
                    self.learn_leases();
                    self.check();
                    self.advance_run();
                }
            }
            self.h.advance(Duration::from_millis(100));
            self.learn_leases();
            self.check();
            self.advance_run();
            // Honest workers that are done leave, as real ones do.
            for actor in &mut self.actors {
                if actor.done && actor.alive && matches!(actor.kind, Kind::Honest | Kind::Liar) {
                    actor.alive = false;
                    let name = actor.name.clone();
                    self.h.vanish(&name);
                }
            }
        }
        for g in 1..=self.generations {
            for i in 0..self.n_items {
                assert!(self.recorded.contains(&(g, i)), "generation {g}, candidate {i} never recorded");
            }
        }
        // Every pull was answered.
        for pull in self.pull_name.keys() {
            assert!(self.h.answer(*pull).is_some(), "pull {pull:?} never answered");
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 300, ..ProptestConfig::default() })]

    #[test]
    fn any_interleaving_records_each_candidate_once_from_its_lease_and_completes(
        n_items in 3u32..40,
        generations in 1u32..5,
        pipeline in prop_oneof![2 => Just(0u32), 1 => 1u32..3],
        initial in proptest::collection::vec(prop_oneof![3 => Just(Kind::Honest), 1 => Just(Kind::Hoarder), 1 => Just(Kind::Late), 1 => Just(Kind::Partial), 1 => Just(Kind::Liar)], 1..5),
        ops in proptest::collection::vec(op(), 0..250),
        verify in prop_oneof![3 => Just(false), 1 => Just(true)],
    ) {
        let mut world = World::new(n_items, generations, pipeline, &initial, verify);
        for op in &ops {
            world.apply(op);
        }
        world.drain();
    }
}
