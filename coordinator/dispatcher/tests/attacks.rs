//! Attacks on the dispatcher found by a hostile review, each kept as a regression test of the
//! guarantee it once broke (on the fake clock of `support`). Each test's comment says how the
//! attack worked before the fix; its name says what holds now.

mod support;

use std::time::Duration;

use dispatcher::{DispatchSettings, PullId, Source};
use protocol::ResultBatch;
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
                Some(a) => {
                    if let Some(l) = lease_in(a) {
                        self.carry = Some(results(l.lease, &l.items));
                    }
                }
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
        let r = request(&self.name, None);
        // A thief signs with a key of its own.
        self.pull = Some(h.pull_signed_by(r, self.thief.then_some("thief")));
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
    let copies = |h: &Harness| h.d.counters().speculated + h.d.counters().copied_from_unproven;
    let spec = copies(h);
    let mut copied = None;
    loop {
        honest.step(h);
        h.advance(ms(10));
        if copied.is_none() && copies(h) > spec {
            copied = Some(h.now - start);
        }
        // Once everything is recorded, the only active lease left is the hoarder's.
        if h.recorded_indices(g).len() == 100 && h.d.footprint().active_leases == 0 {
            // Not copied: its deadline (short, for a name without a track record) came first.
            return (copied.unwrap_or(h.now - start), h.now - start);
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

// The third round: what a hostile review found against protocol 3, each now refused.

/// Finding: a worker-role client with 1-10 fresh names took leases and never returned them; the
/// run took 180-280x as long (generation 1 waited for the 30 s watchdog, as nothing was
/// measured). Now a name without a track record holds one small lease, and what it holds goes to
/// a proven worker as soon as that one is idle.
#[test]
fn ten_absorbing_identities_cost_less_than_twice_the_honest_time() {
    let alone = {
        let mut h = Harness::new(DispatchSettings::default());
        h.appear("honest");
        let mut honest = vec![Honest::new("honest")];
        (1..=3)
            .map(|g| run_generation(&mut h, g, 20, &mut honest, &mut [], Duration::from_secs(600)).unwrap())
            .sum::<Duration>()
    };
    let mut h = Harness::new(DispatchSettings::default());
    let mut absorbers: Vec<Hoarder> = (0..10).map(|i| Hoarder::new(&format!("absorber-{i}"))).collect();
    for a in absorbers.iter_mut() {
        h.appear(&a.name.clone());
    }
    h.appear("honest");
    let mut honest = vec![Honest::new("honest")];
    let mut attacked = Duration::ZERO;
    for g in 1..=3 {
        // The absorbers pull first, every generation: they get what they can.
        for a in absorbers.iter_mut() {
            a.step(&mut h);
        }
        attacked +=
            run_generation(&mut h, g, 20, &mut honest, &mut absorbers, Duration::from_secs(600)).expect("completes");
    }
    let held: usize =
        absorbers.iter().map(|a| a.leases.iter().map(|l| l.items.len()).max().unwrap_or(0)).max().unwrap();
    let c = h.d.counters();
    eprintln!(
        "alone {alone:?}, with 10 absorbers {attacked:?}; copied from unproven {}, re-queued at deadlines {}",
        c.copied_from_unproven, c.requeued_deadline
    );
    assert!(held <= DispatchSettings::default().unproven_lease_items, "an absorber held a lease of {held}");
    assert!(attacked <= alone * 2 + ms(30), "3 generations: {attacked:?} against {alone:?} alone");
}

/// Finding: a worker-role client could declare a liveliness token under a name read off the
/// status key and withdraw it: the coordinator then dropped the live worker and re-queued its
/// leases. Now a vanished token counts only once its worker stops pulling.
#[test]
fn a_token_withdrawn_under_a_live_workers_name_is_a_phantom_and_costs_nothing() {
    let mut h = Harness::new(DispatchSettings::default());
    h.prove(&["honest"]);
    h.generation(1, 10);
    let lease = h.pull_lease(request("honest", None)).expect("lease");
    let heartbeat = h.heartbeat("honest");
    assert!(h.answer(heartbeat).is_none(), "a heartbeat is held");
    h.vanish("honest"); // someone else's copy of its token, withdrawn
    assert!(matches!(h.reply_of(heartbeat), Some(protocol::Reply::Wait { .. })), "its held pull is answered at once");
    h.advance(ms(5));
    h.heartbeat("honest"); // the live worker pulls again at once
    h.advance(Duration::from_secs(2));
    assert_eq!(h.d.counters().phantom_departures, 1);
    assert_eq!(h.d.counters().requeued_lost_worker, 0, "nothing was re-queued");
    h.pull(request("honest", Some(results(lease.lease, &lease.items))));
    assert_eq!(h.records.len(), lease.items.len(), "its results count");
    // A worker that really dies stops pulling: its departure is confirmed after a moment.
    h.generation(2, 10);
    let lease = h.pull_lease(request("honest", None)).expect("lease");
    h.vanish("honest");
    let (before, held) = (h.d.counters().requeued_lost_worker, h.d.footprint().active_leases);
    assert!(held >= 1 && !lease.items.is_empty());
    h.advance(DispatchSettings::default().departure_confirm + ms(10));
    assert_eq!(h.d.footprint().active_leases, 0, "its leases went back to the queue");
    assert!(h.d.counters().requeued_lost_worker - before >= lease.items.len() as u64);
}

/// Finding: a duplicate token (declared under the name of a worker that was then killed) masked
/// its death: its lease waited for the deadline. Now a worker holding leases that stops pulling
/// is gone, token or not.
#[test]
fn a_worker_that_stops_pulling_while_holding_leases_is_gone_though_a_token_remains() {
    let settings = DispatchSettings { lease_floor: Duration::from_secs(120), ..DispatchSettings::default() };
    let mut h = Harness::new(settings.clone());
    h.prove(&["killed", "honest"]);
    h.generation(1, 10);
    let lease = h.pull_lease(request("killed", None)).expect("lease");
    // It is killed; a copy of its token stays declared: no token event at all.
    let start = h.now;
    let mut honest = Honest::new("honest");
    while h.recorded_indices(1).len() < 10 {
        honest.step(&mut h);
        h.advance(ms(10));
        assert!(h.now - start < Duration::from_secs(60), "the masked death was never noticed");
    }
    let took = h.now - start;
    eprintln!("generation with a masked death: {took:?} (silence {:?})", settings.silence);
    assert!(took <= settings.hold + settings.silence + Duration::from_secs(1), "{took:?}");
    // Its lease is still active (its deadline is minutes away), but its silence gives it away.
    h.advance(settings.hold + settings.silence);
    assert_eq!(h.d.counters().silent_departures, 1);
    assert_eq!(h.d.footprint().active_leases, 0);
    assert!(lease.items.iter().all(|i| h.recorded_indices(1).contains(&i.index)));
}

/// A pull is counted only once, only for its run, only with the signature of the key its name
/// certifies: a replay (a copy read off the bus), a pull for another run, and one signed by
/// another key are refused, each by its own reason.
#[test]
fn replayed_misdirected_and_forged_pulls_are_refused() {
    use protocol::{BadRequest, Refusal, Reply};
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w");
    h.generation(1, 4);
    let mut first = request("w", None);
    first.counter = 7;
    let pull = h.pull(first.clone());
    let lease = h.lease_of(pull).expect("lease");
    let replay = h.pull(first);
    assert_eq!(h.reply_of(replay), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::Replayed))));
    let mut elsewhere = request("w", Some(results(lease.lease, &lease.items)));
    elsewhere.run = "other.0123456789abcdef0123456789abcdef".into();
    let misdirected = h.pull(elsewhere);
    assert_eq!(h.reply_of(misdirected), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::WrongRun))));
    let forged = h.pull_signed_by(request("w", Some(results(lease.lease, &lease.items))), Some("thief"));
    assert_eq!(h.reply_of(forged), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::NotNameHolder))));
    assert!(h.records.is_empty(), "nothing was recorded from them");
    for reason in ["replayed", "wrong-run", "not-name-holder"] {
        assert_eq!(h.refused(reason), 1, "{reason}");
    }
}

/// Finding (the suite on a fresh machine): a worker sends its pulls from concurrent tasks, so
/// pull 9 can reach the coordinator before pull 8; the strict "above the last" guard refused the
/// honest late one as a replay. Now a counter counts once within a window of 64 below the
/// highest: late pulls are served, copies of any of them still refused.
#[test]
fn an_honest_workers_pulls_that_arrive_out_of_order_all_count_and_each_only_once() {
    use protocol::{BadRequest, Refusal, Reply};
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w");
    h.generation(1, 8);
    let (mut second, mut first) = (request("w", None), request("w", None));
    second.counter = 9;
    first.counter = 8;
    let late = first.clone();
    let a = h.pull(second);
    let b = h.pull(first);
    assert!(h.lease_of(a).is_some(), "the pull that overtook");
    assert!(
        !matches!(h.reply_of(b), Some(Reply::Refused(_))),
        "the overtaken pull is not refused: {:?}",
        h.reply_of(b)
    );
    let copy = h.pull(late);
    assert_eq!(h.reply_of(copy), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::Replayed))));
    assert_eq!(h.refused("replayed"), 1, "only the copy");
}

/// Finding: 200 rogue pullers made a run of 0.2 s take 99 s. Now pulls of names without a track
/// record share one allowance, beyond which they are dropped unanswered before their signature
/// is checked; a proven worker's pulls are never limited by others'.
#[test]
fn a_flood_of_fresh_names_is_dropped_and_a_proven_worker_goes_on() {
    let mut h = Harness::new(DispatchSettings::default());
    h.prove(&["honest"]);
    h.generation(1, 20);
    let mut honest = Honest::new("honest");
    let start = h.now;
    let mut flooded = 0u64;
    while h.recorded_indices(1).len() < 20 {
        for i in 0..200 {
            for _ in 0..20 {
                h.pull(request(&format!("flood-{i}"), None));
            }
        }
        flooded += 1;
        honest.step(&mut h);
        h.advance(ms(1));
        assert!(h.now - start < Duration::from_secs(5), "the flood stalled the run");
    }
    let f = h.d.footprint();
    eprintln!(
        "20 candidates under a flood of {} pulls: {:?}; dropped {}",
        flooded * 200,
        h.now - start,
        h.d.counters().dropped_pulls
    );
    assert!(h.d.counters().dropped_pulls > 0);
    assert!(f.tokenless_pulls <= DispatchSettings::default().max_tokenless_pulls);
    assert!(f.held_bytes <= DispatchSettings::default().max_held_bytes);
}

/// Finding: 1,000 held pulls with 250 kB payloads took the coordinator from 17 MB to 389 MB: a
/// held query keeps its payload. Now a pull over a few kB is never held, and the bytes of held
/// pulls are bounded.
#[test]
fn large_pulls_are_answered_at_once_and_held_bytes_stay_bounded() {
    let settings = DispatchSettings::default();
    let mut h = Harness::new(settings.clone());
    h.generation(1, 4);
    for i in 0..1000 {
        let name = format!("big-{i}");
        h.appear(&name);
        let pull = PullId(1_000_000 + i);
        let message = protocol::pull_message(&identity_of(&name), &{
            let mut r = request(&name, None);
            r.counter = 1;
            r
        });
        h.handle(dispatcher::Event::Pull { pull, message: Ok(message), bytes: 250_000 });
    }
    let f = h.d.footprint();
    assert!(f.held_bytes <= settings.max_held_bytes, "{f:?}");
    assert_eq!(f.held_pulls, 0, "no large pull is held");
}

/// A worker that hands in wrong values for every fifth candidate it is given.
struct Liar(Honest);

impl Liar {
    fn step(&mut self, h: &mut Harness) {
        let name = self.0.name.clone();
        if let Some(p) = self.0.pull {
            match h.answer(p) {
                None => return,
                Some(a) => {
                    if let Some(l) = lease_in(a) {
                        let mut batch = results(l.lease, &l.items);
                        for item in batch.items.iter_mut().filter(|i| i.index % 5 == 0) {
                            item.evaluation =
                                Ok(common::problems::Scores { objectives: vec![-1.0, -1.0], constraints: vec![] });
                        }
                        self.0.carry = Some(batch);
                    }
                }
            }
        }
        self.0.pull = Some(h.pull(request(&name, self.0.carry.take())));
    }
}

/// The one guarantee the bus could not give before: a worker that lies about its own lease. With
/// `--verify 1.0` every candidate is recorded only once two workers agree, so the liar's values
/// never get in, and it is caught at its first lie.
#[test]
fn with_verify_a_liars_values_never_get_in_and_it_is_caught() {
    let settings = DispatchSettings { verify_fraction: 1.0, verify_seed: 5, ..DispatchSettings::default() };
    let mut h = Harness::new(settings);
    for n in ["a", "b", "liar"] {
        h.appear(n);
    }
    let (mut a, mut b, mut liar) = (Honest::new("a"), Honest::new("b"), Liar(Honest::new("liar")));
    for g in 1..=3u32 {
        h.generation(g, 40);
        let start = h.now;
        while h.recorded_indices(g).len() < 40 {
            liar.step(&mut h);
            a.step(&mut h);
            b.step(&mut h);
            h.advance(ms(5));
            assert!(h.now - start < Duration::from_secs(60), "generation {g} did not complete");
        }
    }
    let c = h.d.counters();
    eprintln!(
        "verified {}, disagreements {}, caught {}, unconfirmed {}",
        c.verified, c.disagreements, c.caught_lying, c.unconfirmed
    );
    for r in &h.records {
        let x = vec![r.generation as f64, r.index as f64 / 1000.0];
        assert_eq!(r.evaluation, honest(&protocol::WorkItem { generation: r.generation, index: r.index, x }), "{r:?}");
        assert!(matches!(&r.source, Source::Agreed { workers } if workers.len() >= 2), "{r:?}");
    }
    assert_eq!(c.caught_lying, 1);
    assert_eq!(c.verified, 120);
    assert_eq!(c.unconfirmed, 0);
}

/// A fraction picks candidates by a seeded hash, the same whatever the workers; newcomers' results
/// are all checked until enough were confirmed; and a fleet too small to verify is not stalled.
#[test]
fn verify_picks_by_seed_checks_newcomers_and_never_stalls_a_fleet_of_one() {
    let settings = DispatchSettings { verify_fraction: 0.2, verify_seed: 9, ..DispatchSettings::default() };
    let mut h = Harness::new(settings.clone());
    h.appear("alone");
    let mut alone = Honest::new("alone");
    h.generation(1, 20);
    let start = h.now;
    while h.recorded_indices(1).len() < 20 {
        alone.step(&mut h);
        h.advance(ms(50));
        assert!(h.now - start < settings.verify_patience * 3, "a fleet of one stalled");
    }
    assert!(h.d.counters().unconfirmed > 0, "settled after the patience");
    // Two honest workers: the picked fraction (and the newcomers' first results) are confirmed.
    let mut h = Harness::new(settings.clone());
    h.appear("a");
    h.appear("b");
    let (mut a, mut b) = (Honest::new("a"), Honest::new("b"));
    for g in 1..=5u32 {
        h.generation(g, 100);
        while h.recorded_indices(g).len() < 100 {
            a.step(&mut h);
            b.step(&mut h);
            h.advance(ms(5));
        }
    }
    let c = h.d.counters();
    let agreed = h.records.iter().filter(|r| matches!(&r.source, Source::Agreed { .. })).count();
    eprintln!("verified {} of 500, agreed {agreed}", c.verified);
    assert!((70..=140).contains(&c.verified), "about a fifth picked: {}", c.verified);
    assert!(agreed >= c.verified as usize);
    assert_eq!((c.disagreements, c.caught_lying, c.unconfirmed), (0, 0, 0));
}
