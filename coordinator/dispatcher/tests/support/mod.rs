//! A harness around the pure dispatcher: a fake clock, pull ids, and the actions of each step,
//! shared by the scenario tests and the model-based test.

#![allow(dead_code)]

use std::collections::HashMap;
use std::time::Duration;

use common::problems::{Evaluation, Scores};
use dispatcher::{Action, DispatchSettings, Dispatcher, Event, ProblemShape, PullId, Source};
use protocol::{LeaseId, LeaseReply, Message, PullRequest, ResultBatch, ResultItem, WorkItem};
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

/// The secret a test worker's name certifies: any fixed function of the name will do.
pub fn key_of(base: &str) -> u128 {
    base.bytes().fold(0x6c62_272e_07bb_0142_62b8_2175_6295_c58d_u128, |h, b| {
        (h ^ b as u128).wrapping_mul(0x0000_0000_0100_0000_0000_0000_0000_013b)
    })
}

/// The name a test worker called `base` goes by: `base-` and the digest of its key.
pub fn name(base: &str) -> String {
    protocol::certified_name(base, key_of(base))
}

/// A pull by the test worker `base` (its certified name and key).
pub fn request(base: &str, results: Option<ResultBatch>) -> PullRequest {
    PullRequest {
        worker: name(base),
        key: key_of(base),
        threads: 1,
        problem_digest: DIGEST,
        seconds_per_candidate: 0.0,
        results,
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
}

impl Harness {
    pub fn new(settings: DispatchSettings) -> Self {
        let d = Dispatcher::new("run".into(), DIGEST, SHAPE, settings, rand_chacha::ChaCha20Rng::seed_from_u64(7));
        Self {
            d,
            now: Duration::ZERO,
            next_pull: 0,
            answers: HashMap::new(),
            records: vec![],
            logs: vec![],
            stalls: 0,
            token_checks: vec![],
        }
    }

    pub fn handle(&mut self, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        self.d.handle(self.now, event, &mut out);
        for a in &out {
            match a {
                Action::Reply { pull, .. } | Action::Refuse { pull, .. } => {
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

    /// Sends a pull; its id (the answer may come now or later).
    pub fn pull_raw(&mut self, message: Result<Message, protocol::DecodeError>) -> PullId {
        let pull = PullId(self.next_pull);
        self.next_pull += 1;
        self.handle(Event::Pull { pull, message });
        pull
    }

    pub fn pull(&mut self, request: PullRequest) -> PullId {
        self.pull_raw(Ok(Message::Pull(request)))
    }

    /// Pulls, and the lease the pull was answered with at once, if it was.
    pub fn pull_lease(&mut self, request: PullRequest) -> Option<LeaseReply> {
        let pull = self.pull(request);
        self.lease_of(pull)
    }

    /// The lease a pull was answered with, if it was.
    pub fn lease_of(&self, pull: PullId) -> Option<LeaseReply> {
        match self.answers.get(&pull) {
            Some(Action::Reply { message: Message::Lease(l), .. }) => Some(l.clone()),
            _ => None,
        }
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
