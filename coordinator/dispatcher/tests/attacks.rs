//! Attacks on the dispatcher found by a hostile review, each kept as a regression test of the
//! guarantee it once broke (on the fake clock of `support`). Each test's comment says how the
//! attack worked before the fix; its name says what holds now.

mod support;

use std::time::Duration;

use dispatcher::{Action, DispatchSettings, PullId, Source};
use protocol::{LeaseReply, Message, ResultBatch};
use support::*;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// An honest worker: one pull at a time; a lease is evaluated in 1 ms and handed back with the next pull.
struct Honest {
    name: String,
    pull: Option<PullId>,
    carry: Option<ResultBatch>,
}

impl Honest {
    fn new(name: &str) -> Self {
        Self { name: name.into(), pull: None, carry: None }
    }
    /// One step: if its pull was answered, act on the answer and pull again.
    fn step(&mut self, h: &mut Harness) {
        if let Some(p) = self.pull {
            match h.answer(p) {
                None => return, // still held
                Some(Action::Reply { message: Message::Lease(l), .. }) => {
                    let l = l.clone();
                    self.carry = Some(results(l.lease, &l.items));
                }
                Some(_) => {}
            }
        }
        self.pull = Some(h.pull(request(&self.name, self.carry.take())));
    }
}

/// A hostile name that pulls again whenever answered and never hands anything back.
struct Hoarder {
    name: String,
    pull: Option<PullId>,
    leases: Vec<LeaseReply>,
    /// Pulls under the name without its key (a thief of another worker's name).
    thief: bool,
}

impl Hoarder {
    fn new(name: &str) -> Self {
        Self { name: name.into(), pull: None, leases: vec![], thief: false }
    }
    fn step(&mut self, h: &mut Harness) {
        if let Some(p) = self.pull {
            if h.answer(p).is_none() {
                return;
            }
            if let Some(l) = h.lease_of(p) {
                self.leases.push(l);
            }
        }
        let mut r = request(&self.name, None);
        if self.thief {
            r.key ^= 1;
        }
        self.pull = Some(h.pull(r));
    }
}

/// Runs generation `g` of `n` candidates with the given actors, stepping every 10 ms; the simulated
/// time it took (or None after `limit`).
fn run_generation(
    h: &mut Harness,
    g: u32,
    n: u32,
    honest: &mut [Honest],
    hoarders: &mut [Hoarder],
    limit: Duration,
) -> Option<Duration> {
    let start = h.now;
    h.generation(g, n);
    while h.now - start < limit {
        for a in hoarders.iter_mut() {
            a.step(h);
        }
        for w in honest.iter_mut() {
            w.step(h);
        }
        if h.recorded_indices(g).len() == n as usize {
            return Some(h.now - start);
        }
        h.advance(ms(10));
    }
    None
}

/// Finding: tail speculation looks only at the 8 oldest active leases (`by_issue.iter().take(8)`),
/// and a lease whose candidates were all recorded through copies stays there until its deadline.
/// Twenty names that take leases and never return them keep a generation of 100 waiting for lease
/// deadlines, round after round, although an honest worker is idle all along.
#[test]
fn twenty_hoarders_do_not_make_a_generation_wait_for_lease_deadlines() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    let mut honest = vec![Honest::new("honest")];
    let alone = run_generation(&mut h, 1, 100, &mut honest, &mut [], Duration::from_secs(600)).unwrap();
    let mut hoarders: Vec<Hoarder> = (0..20).map(|i| Hoarder::new(&format!("hoarder-{i}"))).collect();
    for a in hoarders.iter_mut() {
        h.appear(&a.name.clone());
        a.step(&mut h);
    }
    let attacked = run_generation(&mut h, 2, 100, &mut honest, &mut hoarders, Duration::from_secs(600));
    let c = h.d.counters();
    eprintln!(
        "alone: {alone:?}; with 20 hoarders: {attacked:?}; speculated {}, requeued_deadline {}, leases {}",
        c.speculated, c.requeued_deadline, c.leases
    );
    let attacked = attacked.expect("generation 2 completes");
    assert!(attacked < Duration::from_secs(3), "a generation of 100 with an idle honest worker took {attacked:?}");
}

/// Finding: names are free, so "3 identities dying on purpose get one candidate marked failed"
/// scales to a whole generation: 3 waves of fresh names, each holding a pull when the previous
/// wave's tokens vanish (`on_vanished` re-serves held pulls at once, oldest first), mark every
/// candidate of the generation failed while an honest worker waits.
#[test]
fn waves_of_fresh_names_vanishing_on_purpose_mark_no_candidate_failed() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    let mut honest = Honest::new("honest");
    let n = 20;
    let waves: Vec<Vec<String>> = (0..3).map(|w| (0..n).map(|i| format!("wave{w}-{i}")).collect()).collect();
    for name in waves.iter().flatten() {
        h.appear(name);
        h.pull(request(name, None));
    }
    honest.step(&mut h); // the honest worker's pull is held too, younger than the attackers'
    h.generation(1, n as u32);
    for wave in &waves {
        for name in wave {
            h.vanish(name);
        }
    }
    let poisoned = h.records.iter().filter(|r| r.source == Source::Poisoned).count();
    eprintln!("poisoned {poisoned} of {n}; recorded {}", h.records.len());
    assert!(poisoned <= 1, "{poisoned} of {n} candidates were marked failed by names that vanished on purpose");
}

/// Finding: a pull is bound to nothing but the name it claims, and names are visible to anyone
/// who can watch `suspension-opt/RUN/worker/*` (anyone on an open router). A client that pulls
/// under the honest worker's own name, and never returns, fills the worker's 4 lease slots (so it
/// gets no lease, and no copy: copies skip its "own" leases), puts it on probation at every
/// deadline, and takes a fair share meant for it.
#[test]
fn pulls_under_an_honest_workers_name_do_not_starve_it() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    let mut honest = vec![Honest::new("honest")];
    let alone = run_generation(&mut h, 1, 100, &mut honest, &mut [], Duration::from_secs(600)).unwrap();
    // The thief: no token of its own, the honest worker's name.
    let mut thief = Hoarder { thief: true, ..Hoarder::new("honest") };
    let mut times = vec![];
    for g in 2..=4 {
        // Each 10 ms the honest worker acts, then the thief pulls (it pulls as often as it likes;
        // here just after the honest worker, so its pull is the one held).
        let start = h.now;
        h.generation(g, 100);
        let mut took = None;
        while h.now - start < Duration::from_secs(3600) {
            honest[0].step(&mut h);
            thief.step(&mut h);
            if h.recorded_indices(g).len() == 100 {
                took = Some(h.now - start);
                break;
            }
            h.advance(ms(10));
        }
        times.push(took);
        eprintln!("generation {g}: {} of 100 recorded after {:?}", h.recorded_indices(g).len(), h.now - start);
    }
    let c = h.d.counters();
    eprintln!("alone: {alone:?}; with a thief of its name: {times:?}; requeued_deadline {}", c.requeued_deadline);
    for t in times {
        let t = t.expect("completes");
        assert!(t < Duration::from_secs(3), "a generation of 100 took {t:?} (alone: {alone:?})");
    }
}

/// Finding: `run_observed` (which sets every unmeasured worker's deadline, and when a lease counts
/// as late for a copy) is an average of what *any* lease holder's timing says. Names that take
/// one candidate each (they claim 600 s per candidate) and hand it back complete just before it
/// would be copied (0.9 x 3 x the speed they themselves taught it) triple it every generation;
/// the honest worker, left idle, never dilutes it. Generations then take minutes, and afterwards
/// a single hoarder's lease is copied only after minutes.
#[test]
fn slow_but_complete_leases_do_not_inflate_the_runs_speed() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    let mut honest = Honest::new("honest");
    let n = 100u32;
    let before = hoarder_cost(&mut h, &mut honest, 1, "hoarder-before");
    let pumpers: Vec<String> = (0..n).map(|i| format!("pump-{i}")).collect();
    for p in &pumpers {
        h.appear(p);
    }
    let mut durations = vec![];
    let mut taught = Duration::from_millis(150); // so the first return is at 0.9 x 3 x 150 ms < 0.5 s
    for g in 2..=9u32 {
        let start = h.now;
        let records_before = h.records.len();
        let pulls: Vec<(String, PullId)> = pumpers
            .iter()
            .map(|p| {
                let mut r = request(p, None);
                r.seconds_per_candidate = 600.0;
                (p.clone(), h.pull(r))
            })
            .collect();
        h.generation(g, n);
        let leases: Vec<(String, LeaseReply)> =
            pulls.into_iter().filter_map(|(p, pull)| h.lease_of(pull).map(|l| (p, l))).collect();
        let back_at = start + taught.mul_f64(2.7);
        let mut returned = false;
        while h.records.len() - records_before < n as usize {
            if !returned && h.now >= back_at {
                for (p, l) in &leases {
                    h.pull(request(p, Some(results(l.lease, &l.items))));
                }
                returned = true;
            }
            honest.step(&mut h);
            h.advance(ms(10));
            assert!(h.now - start < Duration::from_secs(7200), "generation {g} did not end");
        }
        durations.push((h.now - start).as_secs_f64());
        taught = taught.mul_f64(2.7);
    }
    for p in &pumpers {
        h.vanish(p);
    }
    h.advance(Duration::from_secs(11));
    let after = hoarder_cost(&mut h, &mut honest, 10, "hoarder-after");
    eprintln!("pumped generations took (s): {durations:.2?}; stalls {}", h.stalls);
    eprintln!("one hoarder's lease (copied after, deadline): before {before:?}, after {after:?}");
    assert!(durations.iter().all(|d| *d < 5.0), "generations of 100 with an idle honest worker took {durations:.1?} s");
    assert!(after.0 < before.0 * 4, "the hoarder's lease was copied after {:?}, not {:?}", after.0, before.0);
}

/// A fresh name takes a lease and keeps it while the honest worker serves the rest: when its
/// candidates were first copied, and when its deadline passed (its lease stopped being active).
fn hoarder_cost(h: &mut Harness, honest: &mut Honest, g: u32, name: &str) -> (Duration, Duration) {
    h.appear(name);
    let pull = h.pull(request(name, None));
    let start = h.now;
    h.generation(g, 100);
    assert!(h.lease_of(pull).is_some());
    let spec = h.d.counters().speculated;
    let mut copied = None;
    loop {
        honest.step(h);
        h.advance(ms(10));
        let c = h.d.counters();
        if copied.is_none() && c.speculated > spec {
            copied = Some(h.now - start);
        }
        // Once everything is recorded, the only active lease left is the hoarder's.
        if h.recorded_indices(g).len() == 100 && h.d.footprint().active_leases == 0 {
            return (copied.unwrap_or(Duration::MAX), h.now - start);
        }
        assert!(h.now - start < Duration::from_secs(700));
    }
}

/// Finding: at the worker cap, a newcomer is admitted only by forgetting an *idle* worker (no
/// lease, no held pull, no pull for 10 s). Names that merely pull every few seconds are never
/// idle, so an attacker with `max_workers` tokens (16,384 by default) that each pull every ~5 s
/// locks out every honest worker that joins after it: its pulls get `Wait` forever.
#[test]
fn active_names_at_the_worker_cap_do_not_lock_out_an_honest_worker() {
    let cap = 64;
    let settings = DispatchSettings { max_workers: cap, ..DispatchSettings::default() };
    let mut h = Harness::new(settings);
    let names: Vec<String> = (0..cap).map(|i| format!("squatter-{i}")).collect();
    for n in &names {
        h.appear(n);
    }
    h.generation(1, 10);
    let mut honest = Honest::new("honest");
    for step in 0..6000u64 {
        // Every 5 s each squatter pulls once (it takes a lease the first time and keeps it).
        if step % 500 == 0 {
            for n in &names {
                h.pull(request(n, None));
            }
        }
        if step == 0 {
            h.appear("honest"); // refused: worker-cap
        }
        honest.step(&mut h);
        // The adapter answers token checks: the honest worker's token is there.
        for name in std::mem::take(&mut h.token_checks) {
            h.appear(&name);
        }
        h.advance(ms(10));
    }
    eprintln!(
        "after 60 s: {} of 10 recorded; refused {:?}; footprint {:?}",
        h.recorded_indices(1).len(),
        h.d.counters().refused,
        h.d.footprint()
    );
    assert_eq!(h.recorded_indices(1).len(), 10, "the honest worker was never admitted");
}

/// Finding (cost per event an attacker can make large): at the worker cap with nobody idle, each
/// token that appears scans the whole join order (`forget_an_idle_worker`, O(max_workers)); and
/// `serve_held` (every tick, every vanish, every lease handed back short) copies every held
/// pull's key and re-holds with a fresh key every one that gets no work (O(held log held)), so
/// while any lease is out a held pull's `hold` never runs out.
#[test]
fn at_the_worker_cap_a_held_pull_is_still_answered_after_its_hold() {
    let mut h = Harness::new(DispatchSettings::default());
    let cap = DispatchSettings::default().max_workers;
    h.generation(1, 100);
    for i in 0..cap {
        let name = format!("s-{i}");
        h.appear(&name);
        h.pull(request(&name, None)); // the first 100 take a lease; every one is then held
    }
    assert_eq!(h.d.footprint().workers, cap);
    // Newcomers at the cap evict in batches; the cost per event is measured by
    // `coordinator bench --part dispatcher` (a speed target, not a test).
    for i in 0..2000 {
        h.appear(&format!("newcomer-{i}"));
    }
    assert!(h.d.footprint().workers <= cap);
    // A held pull that gets no work is answered `Wait` after `hold`, ticks or not.
    let held_pull = (0..cap as u64).map(PullId).rev().find(|&p| h.answer(p).is_none()).expect("a held pull");
    for _ in 0..20 {
        h.advance(ms(100));
    }
    assert!(h.answer(held_pull).is_some(), "a pull held past `hold` was not answered");
}

/// Finding (detection): an honest worker's result that arrives after the generation closed was
/// only counted `late`, never compared with what had been recorded, so a liar whose copy won was
/// never noticed. Late results of the previous generation are now compared. (A worker holding a
/// lease alone can still return wrong values for it undetected: that is trusted computation, the
/// threat model's residual risk for the worker role.)
#[test]
fn a_late_honest_result_that_differs_from_the_recorded_one_is_a_mismatch() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    h.appear("liar");
    h.generation(1, 4);
    let slow = h.pull_lease(request("honest", None)).expect("a lease for the honest worker");
    // The liar takes the rest, lies about it, and then gets a copy of the honest worker's lease.
    let lie = |l: &LeaseReply| ResultBatch {
        lease: l.lease,
        items: l
            .items
            .iter()
            .map(|w| protocol::ResultItem {
                generation: w.generation,
                index: w.index,
                evaluation: Ok(common::problems::Scores { objectives: vec![-1e9, -1e9], constraints: vec![] }),
            })
            .collect(),
    };
    let mut pull = h.pull(request("liar", None));
    while h.records.len() < 4 {
        if let Some(l) = h.lease_of(pull) {
            pull = h.pull(request("liar", Some(lie(&l))));
        } else {
            h.advance(ms(100));
        }
    }
    h.generation(2, 4);
    // The honest worker's result for its own lease comes back, late: it differs.
    h.pull(request("honest", Some(results(slow.lease, &slow.items))));
    assert!(h.d.counters().mismatches > 0, "{:?}", h.d.counters());
}

/// Finding (minor): a pull that arrived before its worker's token and is served when the token
/// appears (`on_appeared`) does not set `owed_done`, so `is_done` does not wait for that worker:
/// the coordinator may stop before telling it `Done` (a `--once` worker then waits for the next
/// run instead of exiting).
#[test]
fn a_worker_served_from_a_pull_before_its_token_is_waited_for_at_the_end() {
    let mut h = Harness::new(DispatchSettings::default());
    h.generation(1, 2);
    let early = h.pull(request("w", None));
    h.appear("w");
    let lease = h.lease_of(early).expect("served when the token appears");
    assert_eq!(lease.items.len(), 2);
    h.handle(dispatcher::Event::Finish);
    assert!(!h.d.is_done(h.now), "the worker holds a lease and was never told Done, yet is_done is true");
}
