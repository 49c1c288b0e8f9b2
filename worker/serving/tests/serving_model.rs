//! A model-based test of the serving policy against hostile coordinators: proptest generates
//! interleavings of runs appearing and vanishing, probes and builds answered any way, pulls
//! answered late, twice, out of order, not at all, or with absurd content (leases out of bounds,
//! oversized, repeated; waits of 49 days; refusals; done), evaluations finishing, and the time
//! passing. After every step:
//! - at most `max_pulls_out` pulls are out; while a run is served, one is out or due soon (the
//!   worker never looks gone to a live coordinator);
//! - pull counters strictly increase; each batch of results rides on at most one pull out; only
//!   evaluated leases' results are handed in, each lease is evaluated at most once, one at a time;
//! - every table is bounded; nothing panics; after a stop, nothing more is done.

mod support;

use std::collections::{BTreeMap, HashSet};
use std::time::Duration;

use proptest::prelude::*;
use protocol::{Answer, BadRequest, LeaseId, Pull, Refusal, Reply, WorkItem};
use serving::{Action, Event, NoAnswer, Probe, ServingSettings};
use support::*;

#[derive(Clone, Debug)]
enum Op {
    Advance(u64),
    /// Answer an outstanding find with these runs (indices).
    Runs(Vec<u8>),
    /// Answer an outstanding probe, each run with this outcome (0 servable, 1 refused, 2 silent).
    Probed(u8),
    /// Answer an outstanding build: ok, or a failure.
    Built(bool),
    /// Answer the pull out at this position (or one long gone, or never sent) this way.
    Answer(u8, Kind),
    /// The evaluation under way finishes.
    Evaluated,
    /// The coordinator's token check comes back.
    Checked(bool),
    Shutdown,
}

#[derive(Clone, Copy, Debug)]
enum Kind {
    Lease(u8),
    LeaseOutOfBounds,
    LeaseEmpty,
    LeaseHuge,
    LeaseRepeated,
    Wait(u32),
    Done,
    Refused(bool),
    NoAnswer,
    /// An answer for a counter never sent (or already answered).
    Stray(u64),
}

fn kind() -> impl Strategy<Value = Kind> {
    prop_oneof![
        6 => (1u8..20).prop_map(Kind::Lease),
        1 => Just(Kind::LeaseOutOfBounds),
        1 => Just(Kind::LeaseEmpty),
        1 => Just(Kind::LeaseHuge),
        2 => Just(Kind::LeaseRepeated),
        4 => prop_oneof![Just(0u32), Just(250), Just(u32::MAX), any::<u32>()].prop_map(Kind::Wait),
        1 => Just(Kind::Done),
        1 => any::<bool>().prop_map(Kind::Refused),
        3 => Just(Kind::NoAnswer),
        1 => any::<u64>().prop_map(Kind::Stray),
    ]
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        6 => (1u64..3000).prop_map(Op::Advance),
        2 => proptest::collection::vec(0u8..6, 0..4).prop_map(Op::Runs),
        2 => (0u8..3).prop_map(Op::Probed),
        2 => any::<bool>().prop_map(Op::Built),
        12 => (any::<u8>(), kind()).prop_map(|(a, k)| Op::Answer(a, k)),
        5 => Just(Op::Evaluated),
        1 => any::<bool>().prop_map(Op::Checked),
        1 => prop_oneof![49 => Just(Op::Advance(1)), 1 => Just(Op::Shutdown)],
    ]
}

struct World {
    h: Harness,
    s: ServingSettings,
    /// Pulls out: counter -> the pull.
    out: BTreeMap<u64, Pull>,
    last_counter: u64,
    find: bool,
    probe: Option<Vec<String>>,
    build: Option<String>,
    evaluating: Option<(LeaseId, Vec<WorkItem>)>,
    evaluated: HashSet<LeaseId>,
    delivered_ok: HashSet<LeaseId>,
    seen: usize,
    next_lease: u128,
    stopped: bool,
}

impl World {
    fn new() -> Self {
        let s = ServingSettings::default();
        let h = Harness::new(s.clone(), None, false);
        let mut w = Self {
            h,
            s,
            out: BTreeMap::new(),
            last_counter: 0,
            find: false,
            probe: None,
            build: None,
            evaluating: None,
            evaluated: HashSet::new(),
            delivered_ok: HashSet::new(),
            seen: 0,
            next_lease: 1,
            stopped: false,
        };
        w.absorb();
        w
    }

    /// Takes in the actions since the last look, checking each.
    fn absorb(&mut self) {
        let new: Vec<Action> = self.h.actions[self.seen..].to_vec();
        self.seen = self.h.actions.len();
        for a in new {
            assert!(!self.stopped, "acted after stopping: {a:?}");
            match a {
                Action::FindRuns => self.find = true,
                Action::Probe(runs) => {
                    assert!(!runs.is_empty() && runs.len() <= self.s.max_probed_runs);
                    self.probe = Some(runs);
                }
                Action::Build(run) => self.build = Some(run),
                Action::Join(_) | Action::CheckCoordinator(_) | Action::Log(_) => {}
                Action::Leave(_) => {
                    // Pulls of a run left are forgotten by the worker; their answers mean nothing.
                    self.out.clear();
                }
                Action::Pull(p) => {
                    assert!(
                        p.counter > self.last_counter,
                        "counters increase: {} after {}",
                        p.counter,
                        self.last_counter
                    );
                    self.last_counter = p.counter;
                    if let Some(b) = &p.results {
                        assert!(self.evaluated.contains(&b.lease), "results of a lease never evaluated");
                        assert!(
                            !self.out.values().any(|o| o.results.as_ref().map(|r| r.lease) == Some(b.lease)),
                            "a batch on two pulls at once"
                        );
                    }
                    self.out.insert(p.counter, p);
                    assert!(self.out.len() <= self.s.max_pulls_out, "{} pulls out", self.out.len());
                }
                Action::Evaluate { lease, items } => {
                    assert!(self.evaluating.is_none(), "two evaluations at once");
                    assert!(self.evaluated.insert(lease), "lease {lease:?} evaluated twice");
                    assert!(!items.is_empty() && items.len() <= protocol::limits::MAX_LEASE_ITEMS);
                    self.evaluating = Some((lease, items));
                }
                Action::Stop(_) => self.stopped = true,
            }
        }
        let f = self.h.s.footprint();
        assert!(f.at_hand <= self.s.max_leases_at_hand, "{f:?}");
        assert!(f.unacked <= self.s.max_unacked, "{f:?}");
        assert!(f.remembered_runs <= 2 * self.s.remembered_runs, "{f:?}");
        assert!(f.other_runs <= 6, "{f:?}");
        // Serving: a pull is out, or one is due soon (unless the run is lost and being left).
        if f.pulls_out == 0
            && !f.leaving_lost
            && self.h.s.run().is_some()
            && self.build.is_none()
            && let Some(next) = self.h.s.next_deadline(self.h.now)
        {
            let soon = self.s.longest_wait.max(self.s.backoff_max) + Duration::from_millis(1);
            assert!(next <= self.h.now + soon, "no pull out and none due until {next:?} (now {:?})", self.h.now);
        }
    }

    fn apply(&mut self, op: &Op) {
        if self.stopped {
            return;
        }
        match op {
            Op::Advance(ms) => {
                self.h.advance(Duration::from_millis(*ms));
            }
            Op::Runs(indices) => {
                if std::mem::take(&mut self.find) {
                    let runs = indices.iter().map(|i| run_id(*i)).collect();
                    self.h.handle(Event::RunsFound(runs));
                }
            }
            Op::Probed(how) => {
                if let Some(runs) = self.probe.take() {
                    let outcome = |_: &String| match how {
                        0 => Probe::Servable,
                        1 => Probe::Refused("a problem over the budget".into()),
                        _ => Probe::Silent,
                    };
                    self.h.handle(Event::Probed(runs.iter().map(|r| (r.clone(), outcome(r))).collect()));
                }
            }
            Op::Built(ok) => {
                if let Some(run) = self.build.take() {
                    let outcome = if *ok { Ok(problem()) } else { Err("cannot build".into()) };
                    self.h.handle(Event::Built { run, outcome });
                }
            }
            Op::Answer(at, k) => self.answer(*at, *k),
            Op::Evaluated => {
                if let Some((lease, items)) = self.evaluating.take() {
                    self.h.handle(Event::Evaluated { lease, results: results_of(&items), seconds: 0.002 });
                }
            }
            Op::Checked(alive) => {
                if let Some(run) = self.h.s.run().map(str::to_string) {
                    self.h.handle(Event::CoordinatorChecked { run, alive: *alive });
                }
            }
            Op::Shutdown => {
                self.h.handle(Event::Shutdown);
            }
        }
        self.absorb();
    }

    fn answer(&mut self, at: u8, k: Kind) {
        let (counter, pull) = match k {
            Kind::Stray(c) => (c, None),
            _ => match self.out.keys().nth(at as usize % self.out.len().max(1)).copied() {
                Some(c) => (c, self.out.remove(&c)),
                None => return,
            },
        };
        let run = pull.as_ref().map_or_else(|| run_id(0), |p| p.run.clone());
        let acked = pull.as_ref().and_then(|p| p.results.as_ref().map(|r| r.lease));
        let fresh = |w: &mut World| {
            w.next_lease += 1;
            LeaseId(w.next_lease)
        };
        let reply = match k {
            Kind::Lease(n) => Reply::Lease { lease: fresh(self), items: items(n as u32) },
            Kind::LeaseOutOfBounds => {
                let mut bad = items(3);
                bad[2].x[1] = f64::NAN;
                Reply::Lease { lease: fresh(self), items: bad }
            }
            Kind::LeaseEmpty => Reply::Lease { lease: fresh(self), items: vec![] },
            Kind::LeaseHuge => Reply::Lease { lease: fresh(self), items: items(2000) },
            Kind::LeaseRepeated => Reply::Lease { lease: LeaseId(self.next_lease), items: items(2) },
            Kind::Wait(ms) => Reply::Wait { retry_after_ms: ms },
            Kind::Done => Reply::Done,
            Kind::Refused(true) => Reply::Refused(Refusal::ProblemDiffers),
            Kind::Refused(false) => Reply::Refused(Refusal::BadRequest(BadRequest::Replayed)),
            Kind::NoAnswer | Kind::Stray(_) => {
                let answer = if matches!(k, Kind::NoAnswer) { Err(NoAnswer::Nothing) } else { Err(NoAnswer::Timeout) };
                self.h.handle(Event::Answered { pull: counter, answer });
                return;
            }
        };
        if let Some(lease) = acked {
            self.delivered_ok.insert(lease);
        }
        let answer = Answer { run, worker: ME.into(), pull: counter, acked, reply };
        self.h.handle(Event::Answered { pull: counter, answer: Ok(answer) });
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn no_coordinator_can_make_a_worker_lie_stall_or_grow(ops in proptest::collection::vec(op(), 0..300)) {
        let mut w = World::new();
        for op in &ops {
            w.apply(op);
        }
        // Whatever happened, time alone brings it back to looking for runs (or it stopped).
        for _ in 0..200 {
            if w.stopped {
                break;
            }
            w.apply(&Op::Advance(500));
            if let Some(first) = w.out.keys().next().copied() {
                w.h.handle(Event::Answered { pull: first, answer: Err(NoAnswer::Nothing) });
                w.out.remove(&first);
                w.absorb();
            }
            w.apply(&Op::Evaluated);
        }
        prop_assert!(w.stopped || w.h.s.run().is_none() || w.build.is_some(), "still serving a run that never answers");
    }
}
