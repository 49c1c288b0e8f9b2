//! A harness around the pure dispatcher: a fake clock, pull ids, and the actions of each step,
//! shared by the scenario tests and the model-based test.

#![allow(dead_code)]

use std::collections::HashMap;
use std::time::Duration;

use common::problems::{Evaluation, Scores};
use dispatcher::{Action, DispatchSettings, Dispatcher, Event, ProblemShape, PullId, Source};
use protocol::identity::{self, Identity};
use protocol::{Answer, LeaseId, Message, Pull, Reply, ResultBatch, ResultItem, WorkItem};
use rand::SeedableRng;

pub const DIGEST: u64 = 0xfeed;
pub const SHAPE: ProblemShape = ProblemShape { n_vars: 2, n_objectives: 2, n_constraints: 0 };

/// The one correct result of a candidate: what an honest worker computes.
pub fn honest(item: &WorkItem) -> Evaluation {
    Ok(Scores { objectives: vec![item.x[0], item.x[1]], constraints: vec![] })
}

pub fn items(generation: u32, n: u32) -> Vec<WorkItem> {
    (0..n).map(|i| WorkItem { generation, index: i, x: vec![generation as f64, i as f64 / 1000.0] }).collect()
}

pub fn results(lease: LeaseId, items: &[WorkItem]) -> ResultBatch {
    ResultBatch {
        lease,
        items: items
            .iter()
            .map(|w| ResultItem { generation: w.generation, index: w.index, evaluation: honest(w) })
            .collect(),
    }
}

/// The key pair of the test worker called `base` (any fixed function of the name will do).
pub fn identity_of(base: &str) -> Identity {
    let mut seed = [0u8; 32];
    for (i, b) in base.bytes().enumerate() {
        seed[i % 32] = seed[i % 32].wrapping_mul(31).wrapping_add(b);
    }
    seed[31] ^= base.len() as u8;
    Identity::from_seed(&seed)
}

/// The run the harness's dispatcher serves.
pub fn run_id() -> String {
    identity::run_id("test", &Identity::from_seed(&[42; 32]).public())
}

/// The name a test worker called `base` goes by: `base-` and its key's fingerprint.
pub fn name(base: &str) -> String {
    identity::worker_name(base, &identity_of(base).public())
}

/// A pull by the test worker `base` that wants work (its counter is set when it is sent).
pub fn request(base: &str, results: Option<ResultBatch>) -> PullRequest {
    Pull {
        run: run_id(),
        worker: name(base),
        counter: 0,
        threads: 1,
        problem_digest: DIGEST,
        seconds_per_candidate: 0.0,
        wants_work: true,
        results,
    }
}

/// A pull request as the tests build it: the protocol's pull, signed when sent.
pub type PullRequest = Pull;

/// A lease as a test sees it in an answer.
#[derive(Clone, Debug, PartialEq)]
pub struct LeaseReply {
    pub acked: Option<LeaseId>,
    pub lease: LeaseId,
    pub items: Vec<WorkItem>,
}

/// The lease an action answers with, if it does.
pub fn lease_in(action: &Action) -> Option<LeaseReply> {
    match action {
        Action::Reply { answer: Answer { acked, reply: Reply::Lease { lease, items }, .. }, .. } => {
            Some(LeaseReply { acked: *acked, lease: *lease, items: items.clone() })
        }
        _ => None,
    }
}

/// The reply of an answering action (none for a drop or an unreadable refusal).
pub fn reply_in(action: &Action) -> Option<&Reply> {
    match action {
        Action::Reply { answer, .. } => Some(&answer.reply),
        _ => None,
    }
}

/// What an answering action acknowledges.
pub fn acked_in(action: &Action) -> Option<LeaseId> {
    match action {
        Action::Reply { answer, .. } => answer.acked,
        _ => None,
    }
}

/// A record as the harness saw it.
#[derive(Clone, Debug)]
pub struct Recorded {
    pub generation: u32,
    pub index: u32,
    pub evaluation: Evaluation,
    pub source: Source,
}

pub struct Harness {
    pub d: Dispatcher,
    pub now: Duration,
    next_pull: u64,
    /// Answers by pull, in the order they came.
    pub answers: HashMap<PullId, Action>,
    pub records: Vec<Recorded>,
    pub logs: Vec<String>,
    pub stalls: usize,
    /// Names the dispatcher asked to look up on the bus, not yet answered.
    pub token_checks: Vec<String>,
    /// The last counter each worker's pulls carried.
    counters: HashMap<String, u64>,
    /// Key pairs of the test workers, by name, made once.
    identities: HashMap<String, Identity>,
    /// The last signed pull each name sent (what an eavesdropper could replay).
    pub last_messages: HashMap<String, Message>,
}

/// The test worker's base name in a name made by [`name`] (what precedes its fingerprint).
pub fn base_of(name: &str) -> String {
    name.rsplit_once('-').map_or(name, |(base, _)| base).to_string()
}

impl Harness {
    pub fn new(settings: DispatchSettings) -> Self {
        let d = Dispatcher::new(run_id(), DIGEST, SHAPE, settings, rand_chacha::ChaCha20Rng::seed_from_u64(7));
        Self {
            d,
            now: Duration::ZERO,
            next_pull: 0,
            answers: HashMap::new(),
            records: vec![],
            logs: vec![],
            stalls: 0,
            token_checks: vec![],
            counters: HashMap::new(),
            identities: HashMap::new(),
            last_messages: HashMap::new(),
        }
    }

    pub fn handle(&mut self, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        self.d.handle(self.now, event, &mut out);
        for a in &out {
            match a {
                Action::Reply { pull, .. } | Action::RefuseUnreadable { pull, .. } | Action::Drop { pull } => {
                    let previous = self.answers.insert(*pull, a.clone());
                    assert!(previous.is_none(), "pull {pull:?} answered twice: {previous:?} then {a:?}");
                }
                Action::Record { generation, index, evaluation, source } => self.records.push(Recorded {
                    generation: *generation,
                    index: *index,
                    evaluation: evaluation.clone(),
                    source: source.clone(),
                }),
                Action::Log(line) => self.logs.push(line.text.clone()),
                Action::Stalled => self.stalls += 1,
                Action::CheckToken { name } => self.token_checks.push(name.clone()),
            }
        }
        out
    }

    pub fn advance(&mut self, by: Duration) {
        self.now += by;
        self.handle(Event::Tick);
    }

    /// The token of test worker `base` appears.
    pub fn appear(&mut self, base: &str) {
        self.handle(Event::WorkerAppeared { name: name(base) });
    }

    pub fn vanish(&mut self, base: &str) {
        self.handle(Event::WorkerVanished { name: name(base), router_lost: false });
    }

    pub fn generation(&mut self, generation: u32, n: u32) {
        self.handle(Event::Generation { generation, items: items(generation, n), oldest: generation });
    }

    /// A generation added while the generations from `oldest` on stay open (a pipelined run).
    pub fn generation_pipelined(&mut self, generation: u32, n: u32, oldest: u32) {
        self.handle(Event::Generation { generation, items: items(generation, n), oldest });
    }

    /// Sends a message as a pull's payload; its id (the answer may come now or later).
    pub fn pull_raw(&mut self, message: Result<Message, protocol::DecodeError>) -> PullId {
        let bytes = message.as_ref().map_or(0, |m| protocol::encode(m).len());
        self.pull_sized(message, bytes)
    }

    /// As [`Self::pull_raw`], with the payload's size as the adapter would give it.
    pub fn pull_sized(&mut self, message: Result<Message, protocol::DecodeError>, bytes: usize) -> PullId {
        let pull = PullId(self.next_pull);
        self.next_pull += 1;
        self.handle(Event::Pull { pull, message, bytes });
        pull
    }

    /// Sends a worker's pull, signed by the key of the test worker its name was made for (by
    /// `signer`'s when given: an impostor), numbered after its last pull unless it has a counter.
    pub fn pull_signed_by(&mut self, request: PullRequest, signer: Option<&str>) -> PullId {
        self.pull_signed_sized(request, signer, None)
    }

    /// As [`Self::pull_signed_by`], the adapter claiming `bytes` for its payload when given.
    pub fn pull_signed_sized(
        &mut self,
        mut request: PullRequest,
        signer: Option<&str>,
        bytes: Option<usize>,
    ) -> PullId {
        if request.counter == 0 {
            let counter = self.counters.entry(request.worker.clone()).or_default();
            *counter += 1;
            request.counter = *counter;
        }
        let base = signer.map(str::to_string).unwrap_or_else(|| base_of(&request.worker));
        let identity = self.identities.entry(base.clone()).or_insert_with(|| identity_of(&base));
        let message = protocol::pull_message(identity, &request);
        self.last_messages.insert(request.worker.clone(), message.clone());
        match bytes {
            Some(bytes) => self.pull_sized(Ok(message), bytes),
            None => self.pull_raw(Ok(message)),
        }
    }

    pub fn pull(&mut self, request: PullRequest) -> PullId {
        self.pull_signed_by(request, None)
    }

    /// Pulls, and the lease the pull was answered with at once, if it was.
    pub fn pull_lease(&mut self, request: PullRequest) -> Option<LeaseReply> {
        let pull = self.pull(request);
        self.lease_of(pull)
    }

    /// The lease a pull was answered with, if it was.
    pub fn lease_of(&self, pull: PullId) -> Option<LeaseReply> {
        self.answers.get(&pull).and_then(lease_in)
    }

    /// The reply a pull was answered with, if it was.
    pub fn reply_of(&self, pull: PullId) -> Option<&Reply> {
        self.answers.get(&pull).and_then(reply_in)
    }

    /// Gives the test workers `bases` a track record in this run: their tokens appear and each
    /// hands back a whole lease of generation 0, in time (before the run's first generation).
    pub fn prove(&mut self, bases: &[&str]) {
        for base in bases {
            self.appear(base);
        }
        // Pulls held first: the generation is then shared out, one candidate each.
        let pulls: Vec<PullId> = bases.iter().map(|b| self.pull(request(b, None))).collect();
        self.generation(0, bases.len() as u32);
        for (base, pull) in bases.iter().zip(pulls) {
            let lease = self.lease_of(pull).expect("a lease of generation 0");
            assert_eq!(lease.items.len(), 1, "one candidate each");
            self.advance(Duration::from_millis(1));
            let mut back = request(base, Some(results(lease.lease, &lease.items)));
            back.wants_work = false;
            self.pull(back);
        }
        assert_eq!(self.recorded_indices(0).len(), bases.len(), "generation 0 recorded");
        self.records.retain(|r| r.generation != 0);
    }

    /// A pull of the test worker `base` that only says it is alive (its heartbeat).
    pub fn heartbeat(&mut self, base: &str) -> PullId {
        let mut r = request(base, None);
        r.wants_work = false;
        self.pull(r)
    }

    pub fn answer(&self, pull: PullId) -> Option<&Action> {
        self.answers.get(&pull)
    }

    pub fn refused(&self, reason: &str) -> u64 {
        self.d.counters().refused.get(reason).copied().unwrap_or(0)
    }

    pub fn recorded_indices(&self, generation: u32) -> Vec<u32> {
        let mut v: Vec<u32> = self.records.iter().filter(|r| r.generation == generation).map(|r| r.index).collect();
        v.sort_unstable();
        v
    }
}
