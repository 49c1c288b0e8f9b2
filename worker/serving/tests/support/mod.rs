//! A harness around the pure serving policy: a fake clock and what it asked for.

#![allow(dead_code)]

use std::time::Duration;

use common::problems::Scores;
use protocol::{Answer, LeaseId, Pull, Reply, ResultItem, WorkItem};
use rand::SeedableRng;
use serving::{Action, Event, Identity, ProblemInfo, Serving, ServingSettings};

pub const ME: &str = "test-worker-0123456789abcdef";

pub fn run_id(n: u8) -> String {
    format!("coordinator.{}", format!("{n:02x}").repeat(16))
}

pub fn problem() -> ProblemInfo {
    ProblemInfo { digest: 0xfeed, bounds: vec![(0.0, 1.0), (0.0, 1.0)] }
}

pub fn items(n: u32) -> Vec<WorkItem> {
    (0..n).map(|i| WorkItem { generation: 1, index: i, x: vec![0.5, i as f64 / 1000.0] }).collect()
}

pub fn results_of(items: &[WorkItem]) -> Vec<ResultItem> {
    items
        .iter()
        .map(|w| ResultItem {
            generation: w.generation,
            index: w.index,
            evaluation: Ok(Scores { objectives: w.x.clone(), constraints: vec![] }),
        })
        .collect()
}

pub struct Harness {
    pub s: Serving,
    pub now: Duration,
    /// Every action so far, in order.
    pub actions: Vec<Action>,
}

impl Harness {
    pub fn new(settings: ServingSettings, pinned: Option<String>, once: bool) -> Self {
        let me = Identity { name: ME.into(), threads: 2, pinned, once };
        let s = Serving::new(me, settings, rand_chacha::ChaCha8Rng::seed_from_u64(1));
        let mut h = Self { s, now: Duration::ZERO, actions: vec![] };
        h.handle(Event::Tick);
        h
    }

    pub fn handle(&mut self, event: Event) -> Vec<Action> {
        let mut out = Vec::new();
        self.s.handle(self.now, event, &mut out);
        self.actions.extend(out.iter().cloned());
        out
    }

    pub fn advance(&mut self, by: Duration) -> Vec<Action> {
        self.now += by;
        self.handle(Event::Tick)
    }

    /// Finds, probes and builds run `run`: serving it from now on.
    pub fn join(&mut self, run: &str) {
        self.handle(Event::RunsFound(vec![run.to_string()]));
        self.handle(Event::Probed(vec![(run.to_string(), serving::Probe::Servable)]));
        self.handle(Event::Built { run: run.to_string(), outcome: Ok(problem()) });
        assert_eq!(self.s.run(), Some(run));
    }

    /// The last pull sent.
    pub fn last_pull(&self) -> Pull {
        self.actions
            .iter()
            .rev()
            .find_map(|a| if let Action::Pull(p) = a { Some(p.clone()) } else { None })
            .expect("a pull")
    }

    /// The pulls sent so far.
    pub fn pulls(&self) -> Vec<Pull> {
        self.actions.iter().filter_map(|a| if let Action::Pull(p) = a { Some(p.clone()) } else { None }).collect()
    }

    /// Answers pull `p` with `reply` (acknowledging what it carried).
    pub fn answer(&mut self, p: &Pull, reply: Reply) -> Vec<Action> {
        let answer = Answer {
            run: p.run.clone(),
            worker: p.worker.clone(),
            pull: p.counter,
            acked: p.results.as_ref().map(|r| r.lease),
            reply,
        };
        self.handle(Event::Answered { pull: p.counter, answer: Ok(answer) })
    }

    pub fn lease(id: u128, n: u32) -> Reply {
        Reply::Lease { lease: LeaseId(id), items: items(n) }
    }

    /// The evaluations asked for so far.
    pub fn evaluations(&self) -> Vec<(LeaseId, Vec<WorkItem>)> {
        self.actions
            .iter()
            .filter_map(
                |a| if let Action::Evaluate { lease, items } = a { Some((*lease, items.clone())) } else { None },
            )
            .collect()
    }
}
