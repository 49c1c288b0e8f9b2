//! The dispatcher on a fake clock: one scenario per way a participant can lie or fail, each
//! checked against what must hold (nothing forged recorded, nothing lost, nothing unbounded).

mod support;

use std::time::Duration;

use common::problems::{Evaluation, Scores};
use dispatcher::{DispatchSettings, Event, Source};
use protocol::{BadRequest, LeaseId, Refusal, Reply, ResultBatch, ResultItem, WorkItem, limits};
use support::*;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

/// An honest worker's whole generation: pull, evaluate, hand back, until nothing is left.
fn serve_all(h: &mut Harness, worker: &str, generation: u32, n: usize) {
    let mut carry = None;
    for _ in 0..1000 {
        if h.recorded_indices(generation).len() == n {
            return;
        }
        let pull = h.pull(request(worker, carry.take()));
        match h.lease_of(pull) {
            Some(lease) => {
                h.advance(ms(1));
                carry = Some(results(lease.lease, &lease.items));
            }
            None => h.advance(ms(1100)),
        }
    }
    panic!("the generation did not complete");
}

#[test]
fn an_honest_worker_completes_generations_and_each_candidate_is_recorded_once() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w1");
    for g in 1..=3 {
        h.generation(g, 50);
        serve_all(&mut h, "w1", g, 50);
        assert_eq!(h.recorded_indices(g), (0..50).collect::<Vec<_>>());
    }
    assert_eq!(h.d.counters().results, 150);
    assert!(h.d.counters().refused.is_empty(), "{:?}", h.d.counters().refused);
    for r in &h.records {
        assert!(matches!(&r.source, Source::Lease { worker, .. } if **worker == name("w1")));
    }
}

#[test]
fn a_generation_handed_out_in_part_records_its_candidates_by_index_and_refuses_the_others() {
    // After a resume, a pipelined generation is handed out without the candidates that have
    // results: indices 10 to 15 of generation 5, and the earlier ones again open beside it.
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w1");
    let part: Vec<WorkItem> = items(5, 16).into_iter().filter(|i| i.index >= 10).collect();
    h.handle(Event::Generation { generation: 5, items: part, oldest: 5 });
    h.handle(Event::Generation { generation: 6, items: items(6, 4)[1..].to_vec(), oldest: 5 });
    let lease = h.pull_lease(request("w1", None)).expect("lease");
    assert!(lease.items.iter().all(|i| i.generation == 5 && i.index >= 10), "{:?}", lease.items);
    // Forged results for candidates of generation 5 that were not handed out are refused.
    let mut forged = results(lease.lease, &lease.items);
    forged.items.extend(results(lease.lease, &items(5, 3)).items);
    h.pull(request("w1", Some(forged)));
    assert_eq!(h.refused("not-in-lease"), 3);
    for _ in 0..100 {
        if h.recorded_indices(5).len() == 6 && h.recorded_indices(6).len() == 3 {
            break;
        }
        let pull = h.pull(request("w1", None));
        match h.lease_of(pull) {
            Some(l) => {
                h.pull(request("w1", Some(results(l.lease, &l.items))));
            }
            None => h.advance(ms(1100)),
        }
    }
    assert_eq!(h.recorded_indices(5), (10..16).collect::<Vec<_>>());
    assert_eq!(h.recorded_indices(6), vec![1, 2, 3]);
    for r in &h.records {
        let x = vec![r.generation as f64, r.index as f64 / 1000.0];
        assert_eq!(r.evaluation, honest(&WorkItem { generation: r.generation, index: r.index, x }), "{r:?}");
    }
}

#[test]
fn absurd_claimed_speeds_never_panic_and_never_set_deadlines() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("liar");
    h.generation(1, 20);
    for claim in [1e300, f64::INFINITY, f64::MAX, 1e15, f64::MIN_POSITIVE] {
        let mut r = request("liar", None);
        r.seconds_per_candidate = claim;
        r.threads = u32::MAX;
        let pull = h.pull(r);
        if let Some(lease) = h.lease_of(pull) {
            // Handed back whole, so the next claim is tried on a fresh lease.
            h.pull(request("liar", Some(results(lease.lease, &lease.items))));
        }
    }
    for claim in [f64::NAN, -1.0, f64::NEG_INFINITY] {
        let mut r = request("liar", None);
        r.seconds_per_candidate = claim;
        let pull = h.pull(r);
        assert_eq!(h.reply_of(pull), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::BadNumber))));
    }
    assert_eq!(h.refused("bad-number"), 3);
    // Whatever was claimed, no lease outlives the longest deadline: ten minutes on, all are back.
    h.advance(Duration::from_secs(601));
    assert_eq!(h.d.footprint().active_leases, 0, "every lease is back in the queue");
}

#[test]
fn results_under_a_lease_never_issued_or_another_workers_name_are_refused() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    h.generation(1, 10);
    let pull = h.pull(request("honest", None));
    let lease = h.lease_of(pull).expect("a lease");
    let forged = |lease: LeaseId| ResultBatch {
        lease,
        items: (0..10)
            .map(|i| ResultItem {
                generation: 1,
                index: i,
                evaluation: Ok(Scores { objectives: vec![0.0, 0.0], constraints: vec![] }),
            })
            .collect(),
    };
    // A lease id nobody issued, under the honest worker's own name, without a token.
    let p = h.pull(request("honest", Some(forged(LeaseId(12345)))));
    let _ = p;
    // The real lease id, but under another name.
    h.pull(request("mallory", Some(forged(lease.lease))));
    assert!(h.records.is_empty(), "nothing forged is recorded: {:?}", h.records);
    assert_eq!(h.refused("unknown-lease"), 10);
    assert_eq!(h.refused("not-lease-holder"), 10);
    // The honest worker's results still count.
    h.pull(request("honest", Some(results(lease.lease, &lease.items))));
    assert_eq!(h.records.len(), lease.items.len());
    for r in &h.records {
        assert_eq!(r.evaluation, honest(&items(1, 10)[r.index as usize]));
    }
}

#[test]
fn items_outside_the_lease_and_malformed_results_are_refused_and_requeued() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w");
    h.generation(1, 8);
    let lease = h.pull_lease(request("w", None)).expect("lease");
    assert_eq!(lease.items.len(), 2, "a small first lease, to measure");
    let all = items(1, 8);
    let outside = all.iter().find(|i| !lease.items.iter().any(|l| l.index == i.index)).unwrap();
    let bad: Evaluation = Ok(Scores { objectives: vec![1.0], constraints: vec![] });
    let nan: Evaluation = Ok(Scores { objectives: vec![f64::NAN, 1.0], constraints: vec![] });
    let batch = ResultBatch {
        lease: lease.lease,
        items: vec![
            ResultItem { generation: 1, index: outside.index, evaluation: honest(outside) },
            ResultItem { generation: 1, index: lease.items[0].index, evaluation: bad },
            ResultItem { generation: 1, index: lease.items[1].index, evaluation: nan },
            ResultItem { generation: 9, index: lease.items[1].index, evaluation: honest(&lease.items[1]) },
        ],
    };
    let next = h.pull(request("w", Some(batch)));
    assert!(h.records.is_empty());
    assert_eq!(h.refused("not-in-lease"), 2);
    assert_eq!(h.refused("bad-result"), 2);
    // Both candidates are back in the queue at once; the worker is on probation (one per lease).
    let again = h.lease_of(next).expect("a new lease");
    assert_eq!(again.acked, Some(lease.lease));
    assert_eq!(again.items.len(), 1);
    assert_eq!(again.items[0].index, lease.items[0].index, "re-queued at the front");
}

#[test]
fn a_lease_handed_back_empty_is_requeued_at_once() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("a");
    h.appear("b");
    h.generation(1, 4);
    let lease = h.pull_lease(request("a", None)).expect("lease");
    let back = h.pull_lease(request("a", Some(ResultBatch { lease: lease.lease, items: vec![] }))).expect("lease");
    assert_eq!(h.d.counters().requeued_returned_without, lease.items.len() as u64);
    assert_eq!(back.items.len(), 1, "a worker that handed back an empty lease is on probation");
    // The rest goes to another worker without waiting for any deadline.
    let got = h.pull_lease(request("b", None)).expect("lease for b");
    for item in &lease.items {
        assert!(back.items.iter().chain(&got.items).any(|i| i.index == item.index), "{item:?} not re-leased");
    }
}

#[test]
fn a_pull_without_a_token_gets_no_lease_and_a_late_token_is_served() {
    let mut h = Harness::new(DispatchSettings::default());
    h.generation(1, 10);
    let ghost = h.pull(request("ghost", None));
    assert!(h.answer(ghost).is_none(), "held a moment, in case its token is on its way");
    h.advance(ms(1100));
    assert!(matches!(h.reply_of(ghost), Some(Reply::Wait { .. })));
    assert_eq!(h.refused("no-token"), 1);
    // The race of an honest worker: its pull arrives before its token.
    let early = h.pull(request("honest", None));
    h.appear("honest");
    assert!(h.lease_of(early).is_some());
    // A flood of tokenless pulls is bounded.
    let cap = DispatchSettings::default().max_tokenless_pulls;
    for i in 0..3 * cap {
        h.pull(request(&format!("ghost-{i}"), None));
    }
    assert_eq!(h.d.footprint().tokenless_pulls, cap);
    assert_eq!(h.refused("no-token"), 1 + 2 * cap as u64);
}

#[test]
fn huge_names_are_refused_and_cost_nothing() {
    let mut h = Harness::new(DispatchSettings::default());
    h.generation(1, 10);
    // Long, but within the message limit (a name too long for it is refused as malformed).
    let name = "n".repeat(100_000);
    for _ in 0..400 {
        let pull = h.pull(request(&name, None));
        assert_eq!(h.reply_of(pull), Some(&Reply::Refused(Refusal::BadRequest(BadRequest::BadName))));
        h.handle(Event::WorkerAppeared { name: name.clone() });
    }
    assert_eq!(h.refused("bad-name"), 800);
    let f = h.d.footprint();
    assert_eq!((f.workers, f.tokenless_pulls, f.held_pulls), (0, 0, 0));
    // The log names the problem once, shortened and escaped; the rest is counted.
    let logged: usize = h.logs.iter().map(String::len).sum();
    assert!(logged < 1000, "{logged} bytes of log");
}

#[test]
fn thousands_of_idle_tokens_do_not_shrink_the_leases_of_working_workers() {
    let mut h = Harness::new(DispatchSettings::default());
    for i in 0..2000 {
        h.appear(&format!("fake-{i}"));
    }
    h.appear("w");
    h.generation(1, 200);
    serve_all(&mut h, "w", 1, 200);
    h.generation(2, 200);
    let before = h.d.counters().leases;
    serve_all(&mut h, "w", 2, 200);
    let leases = h.d.counters().leases - before;
    assert!(leases <= 3, "a measured worker takes the generation in a few leases, not {leases}");
}

#[test]
fn no_worker_holds_more_than_its_fair_share_and_a_hoarder_is_put_on_probation() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("honest");
    h.appear("hoarder");
    h.generation(1, 100);
    // Both measured once, so their leases are sized by speed (the hoarder claims to be very fast).
    let first = h.pull_lease(request("hoarder", None)).expect("lease");
    h.advance(ms(1));
    h.pull(request("hoarder", Some(results(first.lease, &first.items))));
    serve_all(&mut h, "honest", 1, 100);
    h.generation(2, 100);
    let mut claim = request("hoarder", None);
    claim.seconds_per_candidate = 1e-9;
    claim.threads = limits::MAX_THREADS;
    let lease = h.pull_lease(claim).expect("lease");
    assert!(lease.items.len() <= 50, "at most half of 100 with two active workers: {}", lease.items.len());
    // It never hands them back: they return with the deadline and it gets one at a time after.
    h.advance(Duration::from_secs(61));
    assert!(h.d.counters().requeued_deadline >= lease.items.len() as u64);
    let next = h.pull_lease(request("hoarder", None)).expect("lease");
    assert_eq!(next.items.len(), 1, "probation");
}

#[test]
fn a_resend_after_a_lost_ack_is_acknowledged_and_counted_once() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w");
    h.generation(1, 6);
    let lease = h.pull_lease(request("w", None)).expect("lease");
    let batch = results(lease.lease, &lease.items);
    h.pull(request("w", Some(batch.clone())));
    let again = h.pull(request("w", Some(batch)));
    h.advance(ms(1100));
    let acked = h.answer(again).and_then(acked_in);
    assert_eq!(acked, Some(lease.lease));
    assert_eq!(h.records.len(), lease.items.len(), "recorded once");
    assert_eq!(h.d.counters().late, lease.items.len() as u64);
}

#[test]
fn a_late_result_from_an_overdue_lease_is_still_taken_first_result_wins() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("slow");
    h.appear("fast");
    h.generation(1, 4);
    let slow = h.pull_lease(request("slow", None)).expect("lease");
    h.advance(Duration::from_secs(61));
    assert!(h.d.counters().requeued_deadline > 0);
    // The slow worker comes back with the result after all: it counts, nothing is redone.
    h.pull(request("slow", Some(results(slow.lease, &slow.items))));
    assert_eq!(h.records.len(), slow.items.len());
    assert_eq!(h.d.counters().late, 0);
    let fast = h.pull_lease(request("fast", None)).expect("lease");
    assert!(fast.items.iter().all(|i| !slow.items.iter().any(|s| s.index == i.index)));
}

#[test]
fn workers_lost_together_do_not_mark_the_candidates_they_held_failed() {
    let mut h = Harness::new(DispatchSettings::default());
    let names: Vec<String> = (0..6).map(|i| format!("w{i}")).collect();
    for n in &names {
        h.appear(n);
    }
    h.generation(1, 60);
    // Everyone earns a track record.
    let leases: Vec<LeaseReply> = names.iter().map(|n| h.pull_lease(request(n, None)).expect("lease")).collect();
    for (name, lease) in names.iter().zip(&leases) {
        h.pull(request(name, Some(results(lease.lease, &lease.items))));
    }
    h.generation(2, 6);
    // Each takes work; then five die at once (a node lost): each one's candidates pass from lease
    // to lease among the dying before the survivor gets them.
    for n in &names {
        let _ = h.pull_lease(request(n, None));
    }
    for i in 1..names.len() {
        h.vanish(&names[i]);
        let _ = h.pull_lease(request(&names[(i + 1) % names.len()], None));
    }
    assert_eq!(h.d.counters().poisoned, 0, "a burst of deaths says nothing about a candidate");
    assert!(h.records.iter().all(|r| r.source != Source::Poisoned));
}

#[test]
fn a_worker_that_vanishes_loses_its_lease_to_others_and_a_killer_candidate_is_marked_failed() {
    let mut h = Harness::new(DispatchSettings::default());
    // Three workers earn a track record in a first generation: only deaths of such workers can
    // mark a candidate failed (names that were never seen to deliver could be vanishing on purpose).
    for round in 0..3 {
        h.appear(&format!("w{round}"));
    }
    h.generation(1, 30);
    let names: Vec<String> = (0..3).map(|round| format!("w{round}")).collect();
    let leases: Vec<LeaseReply> = names.iter().map(|n| h.pull_lease(request(n, None)).expect("lease")).collect();
    for (name, lease) in names.iter().zip(&leases) {
        h.pull(request(name, Some(results(lease.lease, &lease.items))));
    }
    h.generation(2, 3);
    for round in 0..3 {
        let name = format!("w{round}");
        let lease = h.pull_lease(request(&name, None)).expect("lease");
        if round > 0 {
            assert_eq!(lease.items.len(), 1, "a candidate that lost a worker goes out alone");
        }
        h.vanish(&name);
        // A killer kills one worker after another; deaths closer than `death_window` count once.
        h.advance(DispatchSettings::default().death_window);
    }
    assert_eq!(h.d.counters().poisoned, 1);
    let failed: Vec<&Recorded> = h.records.iter().filter(|r| r.source == Source::Poisoned).collect();
    assert_eq!(failed.len(), 1);
    assert!(failed[0].evaluation.as_ref().unwrap_err().contains("lost 3 workers"));
}

#[test]
fn the_watchdog_requeues_a_stalled_generation_and_says_who_held_it() {
    // Deadlines longer than the stall timeout, and a proven worker that stays alive (its
    // heartbeat pulls) but never hands its lease back: only the watchdog can see it.
    let settings = DispatchSettings {
        stall_timeout: Some(Duration::from_secs(30)),
        lease_floor: Duration::from_secs(120),
        ..DispatchSettings::default()
    };
    let mut h = Harness::new(settings);
    h.prove(&["stuck"]);
    h.generation(1, 4);
    let _ = h.pull_lease(request("stuck", None)).expect("lease");
    for _ in 0..29 {
        h.advance(Duration::from_secs(1));
        h.heartbeat("stuck");
    }
    assert_eq!(h.stalls, 0);
    h.advance(Duration::from_secs(1));
    h.heartbeat("stuck");
    h.advance(Duration::from_secs(1));
    assert_eq!(h.stalls, 1);
    assert!(h.d.status().stalled);
    assert!(
        h.logs.iter().any(|l| l.contains("stalled") && l.contains(&format!("{} (4)", name("stuck")))),
        "{:?}",
        h.logs
    );
    assert_eq!(h.d.counters().requeued_stalled, 4);
    // A result clears it.
    h.appear("helper");
    let lease = h.pull_lease(request("helper", None)).expect("lease");
    h.pull(request("helper", Some(results(lease.lease, &lease.items))));
    assert!(!h.d.status().stalled);
}

#[test]
fn a_flood_of_bad_messages_writes_a_line_per_reason_and_counts_the_rest() {
    let mut h = Harness::new(DispatchSettings::default());
    h.generation(1, 4);
    for _ in 0..10_000 {
        h.pull_raw(Err(protocol::DecodeError::NotOurs));
        let mut r = request("w", None);
        r.problem_digest = 1;
        h.pull(r);
    }
    assert_eq!(h.refused("foreign"), 10_000);
    // A name without a track record shares the unproven allowance: beyond its burst the pulls
    // are dropped unanswered, before their signatures are checked.
    let burst = DispatchSettings::default().unproven_pulls_per_s as u64;
    assert_eq!(h.refused("digest"), burst);
    assert_eq!(h.d.counters().dropped_pulls, 10_000 - burst);
    let about = |h: &Harness| h.logs.iter().filter(|l| l.contains("foreign") || l.contains("digest")).count();
    assert_eq!(about(&h), 2, "{:?}", h.logs);
    h.advance(Duration::from_secs(11));
    assert_eq!(about(&h), 4, "one summary per reason: {:?}", h.logs);
    assert!(h.logs.iter().any(|l| l.contains("9999 more `foreign`")));
    assert!(h.logs.iter().any(|l| l.contains(&format!("{} more `digest`", burst - 1))));
}

#[test]
fn every_pull_is_answered_and_the_run_ends_with_done() {
    let mut h = Harness::new(DispatchSettings::default());
    h.appear("w");
    h.generation(1, 2);
    let lease = h.pull_lease(request("w", None)).expect("lease");
    let held = h.pull(request("w", Some(results(lease.lease, &lease.items))));
    assert!(h.answer(held).is_none(), "nothing left: held");
    let ghost = h.pull(request("ghost", None));
    h.handle(Event::Finish);
    for pull in [held, ghost] {
        assert_eq!(h.reply_of(pull), Some(&Reply::Done));
    }
    let after = h.pull(request("w", None));
    assert_eq!(h.reply_of(after), Some(&Reply::Done));
    h.vanish("w");
    assert!(h.d.is_done(h.now));
}

#[test]
fn at_the_tail_an_idle_worker_gets_a_copy_of_a_late_lease_and_the_first_result_wins() {
    // Both have a track record (a hoarder without one has its candidates copied at once: see
    // `what_a_new_identity_holds_goes_to_an_idle_proven_worker_at_once`).
    let mut h = Harness::new(DispatchSettings::default());
    h.prove(&["honest", "hoarder"]);
    h.generation(1, 20);
    let hoarded = h.pull_lease(request("hoarder", None)).expect("lease");
    // The honest worker takes and returns everything else, quickly.
    let mut carry = None;
    let early = loop {
        let pull = h.pull(request("honest", carry.take()));
        let Some(lease) = h.lease_of(pull) else { break pull };
        h.advance(ms(1));
        carry = Some(results(lease.lease, &lease.items));
    };
    assert_eq!(h.records.len(), 20 - hoarded.items.len());
    // Nothing is queued and the hoarder's lease is young: the honest worker's pull is held.
    assert!(h.answer(early).is_none());
    h.advance(ms(600));
    let mut copy = h.lease_of(early).expect("a copy of the late lease");
    // Copies until every hoarded candidate has its result.
    while h.records.len() < 20 {
        assert!(copy.items.iter().all(|c| hoarded.items.contains(c)), "only the late lease is copied");
        let pull = h.pull(request("honest", Some(results(copy.lease, &copy.items))));
        if h.records.len() < 20 {
            copy = h.lease_of(pull).expect("the next copy");
        }
    }
    assert_eq!(h.d.counters().speculated, hoarded.items.len() as u64);
    assert_eq!(h.recorded_indices(1), (0..20).collect::<Vec<_>>());
    assert_eq!(h.d.counters().requeued_deadline, 0, "no deadline was waited for");
    // The hoarder's late return is a duplicate; a lying one is noticed.
    let mut lie = results(hoarded.lease, &hoarded.items);
    lie.items[0].evaluation = Ok(Scores { objectives: vec![-1.0, -1.0], constraints: vec![] });
    h.pull(request("hoarder", Some(lie)));
    assert_eq!(h.d.counters().mismatches, 1);
}

#[test]
fn a_worker_that_hands_candidates_back_empty_cannot_keep_them_from_a_waiting_worker() {
    let mut h = Harness::new(DispatchSettings::default());
    h.prove(&["empty", "honest"]);
    h.generation(1, 4);
    let mut lease = h.pull_lease(request("empty", None)).expect("lease");
    // The honest worker takes the rest and then waits, held.
    let mut carry = None;
    let waiting = loop {
        let pull = h.pull(request("honest", carry.take()));
        let Some(l) = h.lease_of(pull) else { break pull };
        carry = Some(results(l.lease, &l.items));
    };
    // Handing back empty, again and again: the candidates go to the waiting worker, not back.
    for _ in 0..10 {
        let back = ResultBatch { lease: lease.lease, items: vec![] };
        match h.pull_lease(request("empty", Some(back))) {
            Some(l) => {
                assert!(l.items.iter().all(|i| !lease.items.contains(i)), "got its own candidates back");
                lease = l;
            }
            None => break,
        }
    }
    let got = h.lease_of(waiting).expect("the waiting worker was served");
    assert!(!got.items.is_empty());
    h.pull(request("honest", Some(results(got.lease, &got.items))));
    // Whatever the empty worker still holds is copied to the honest one once it is late.
    for _ in 0..20 {
        if h.records.len() == 4 {
            break;
        }
        h.advance(ms(600));
        if let Some(l) = h.pull_lease(request("honest", None)) {
            h.pull(request("honest", Some(results(l.lease, &l.items))));
        }
    }
    assert_eq!(h.recorded_indices(1), vec![0, 1, 2, 3]);
}
