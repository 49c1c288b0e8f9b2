//! The serving policy on a fake clock: one scenario per rule, each against what a coordinator (or
//! someone posing as one) may do.

mod support;

use std::time::Duration;

use protocol::{LeaseId, Refusal, Reply};
use serving::{Action, Event, NoAnswer, Probe, ServingSettings, Stopped};
use support::*;

fn ms(n: u64) -> Duration {
    Duration::from_millis(n)
}

#[test]
fn a_worker_finds_probes_builds_and_joins_a_run_and_keeps_a_pull_out() {
    let mut h = Harness::new(ServingSettings::default(), None, false);
    assert_eq!(h.actions, vec![Action::FindRuns]);
    h.handle(Event::RunsFound(vec![]));
    let later = h.advance(ServingSettings::default().look_every);
    assert_eq!(later, vec![Action::FindRuns], "asks again after a while");
    let bad = "not a run".to_string();
    let out = h.handle(Event::RunsFound(vec![run_id(1), bad, run_id(1)]));
    assert_eq!(out, vec![Action::Probe(vec![run_id(1)])], "deduplicated and checked");
    let out = h.handle(Event::Probed(vec![(run_id(1), Probe::Servable)]));
    assert_eq!(out, vec![Action::Build(run_id(1))], "only the chosen run's problem is built");
    let out = h.handle(Event::Built { run: run_id(1), outcome: Ok(problem()) });
    assert!(out.contains(&Action::Join(run_id(1))));
    let pull = h.last_pull();
    assert!(pull.wants_work && pull.results.is_none() && pull.counter == 1 && pull.run == run_id(1));
}

#[test]
fn a_lease_is_evaluated_once_and_its_results_ride_on_a_pull_until_acknowledged() {
    let mut h = Harness::new(ServingSettings::default(), None, false);
    h.join(&run_id(1));
    let first = h.last_pull();
    h.answer(&first, Harness::lease(7, 3));
    assert_eq!(h.evaluations().len(), 1);
    // The next pull asks for more while the first lease is evaluated (prefetch).
    let ask = h.last_pull();
    assert!(ask.counter > first.counter && ask.wants_work);
    h.handle(Event::Evaluated { lease: LeaseId(7), results: results_of(&items(3)), seconds: 0.01 });
    let deliver = h.last_pull();
    assert_eq!(deliver.results.as_ref().map(|r| r.lease), Some(LeaseId(7)), "results go out at once");
    // No answer: the batch rides again, on one pull at a time.
    h.handle(Event::Answered { pull: deliver.counter, answer: Err(NoAnswer::Timeout) });
    h.advance(ms(100));
    let again = h.last_pull();
    assert_eq!(again.results.as_ref().map(|r| r.lease), Some(LeaseId(7)));
    let carrying = h.pulls().iter().filter(|p| p.results.is_some()).count();
    assert_eq!(carrying, 2, "sent twice in all, never on two pulls at once");
    h.answer(&again, Reply::Wait { retry_after_ms: 0 });
    h.answer(&ask, Reply::Wait { retry_after_ms: 0 });
    h.advance(ms(10));
    let carrying = h.pulls().iter().filter(|p| p.results.is_some()).count();
    assert_eq!(carrying, 2, "acknowledged: not sent again");
    // A second copy of the same lease (a coordinator's bug or a hostile one) is not evaluated.
    let p = h.last_pull();
    h.answer(&p, Harness::lease(7, 3));
    assert_eq!(h.evaluations().len(), 1);
}

#[test]
fn a_wait_is_capped_so_a_live_worker_never_looks_gone() {
    let s = ServingSettings::default();
    let mut h = Harness::new(s.clone(), None, false);
    h.join(&run_id(1));
    let p = h.last_pull();
    h.answer(&p, Reply::Wait { retry_after_ms: u32::MAX }); // "wait 49 days"
    let before = h.pulls().len();
    h.advance(s.longest_wait);
    assert_eq!(h.pulls().len(), before + 1, "asks again after at most longest_wait");
    assert!(h.s.next_deadline(h.now).is_some());
}

#[test]
fn a_coordinator_that_stops_answering_is_left_whatever_its_token_says_and_results_are_kept() {
    let s = ServingSettings::default();
    let mut h = Harness::new(s.clone(), None, false);
    h.join(&run_id(1));
    let p = h.last_pull();
    h.answer(&p, Harness::lease(3, 2));
    h.handle(Event::Evaluated { lease: LeaseId(3), results: results_of(&items(2)), seconds: 0.01 });
    // From now on nothing answers validly (forgeries are dropped by the adapter: no answer).
    let start = h.now;
    while h.s.run().is_some() {
        for pull in h.pulls().iter().filter(|p| p.counter > 1) {
            h.handle(Event::Answered { pull: pull.counter, answer: Err(NoAnswer::Nothing) });
        }
        if h.actions.contains(&Action::CheckCoordinator(run_id(1))) {
            h.handle(Event::CoordinatorChecked { run: run_id(1), alive: true }); // a copy of its token
        }
        h.advance(ms(100));
        assert!(h.now - start < s.lost_after + Duration::from_secs(2), "never left");
    }
    assert!(h.actions.contains(&Action::Leave(run_id(1))));
    // The run comes back (a restarted router): the kept results are delivered first.
    h.advance(s.longest_avoidance);
    h.join(&run_id(1));
    assert_eq!(h.last_pull().results.map(|r| r.lease), Some(LeaseId(3)));
}

#[test]
fn a_lease_out_of_bounds_refuses_the_run_and_a_pinned_worker_stops() {
    let mut h = Harness::new(ServingSettings::default(), Some(run_id(1)), false);
    h.join(&run_id(1));
    let p = h.last_pull();
    let mut bad = items(2);
    bad[1].x[0] = 7.0;
    h.answer(&p, Reply::Lease { lease: LeaseId(1), items: bad });
    h.advance(ms(1));
    assert!(h.evaluations().is_empty());
    assert!(
        matches!(h.actions.last(), Some(Action::Stop(Stopped::Refused { reason, .. })) if reason.contains("out of bounds")),
        "{:?}",
        h.actions.last()
    );
}

#[test]
fn a_permanent_refusal_skips_the_run_and_another_is_served() {
    let mut h = Harness::new(ServingSettings::default(), None, false);
    h.join(&run_id(1));
    let p = h.last_pull();
    h.answer(&p, Reply::Refused(Refusal::ProblemDiffers));
    h.advance(ms(1));
    assert!(h.actions.contains(&Action::Leave(run_id(1))));
    h.handle(Event::RunsFound(vec![run_id(1), run_id(2)]));
    assert_eq!(h.actions.last(), Some(&Action::Probe(vec![run_id(2)])), "the refused run is avoided");
}

#[test]
fn other_runs_are_probed_while_serving_and_the_worker_takes_turns() {
    let s = ServingSettings::default();
    let mut h = Harness::new(s.clone(), None, false);
    h.join(&run_id(1));
    h.advance(s.scan_every);
    assert!(h.actions.iter().filter(|a| **a == Action::FindRuns).count() >= 2, "looks while it serves");
    h.handle(Event::RunsFound(vec![run_id(1), run_id(2)]));
    assert_eq!(h.actions.last(), Some(&Action::Probe(vec![run_id(2)])));
    assert!(!h.actions.iter().any(|a| matches!(a, Action::Leave(_))), "probing never interrupts serving");
    // After its slice, with nothing at hand, it chooses again among both.
    let (mut turns, mut seen) = (0, h.actions.len());
    h.handle(Event::Probed(vec![(run_id(2), Probe::Servable)]));
    for _ in 0..400 {
        if let Some(p) = h.pulls().last().cloned() {
            h.answer(&p, Reply::Wait { retry_after_ms: 0 });
        }
        h.advance(ms(100));
        let new: Vec<Action> = h.actions[seen..].to_vec();
        seen = h.actions.len();
        for a in new {
            if let Action::Build(run) = a {
                turns += 1;
                h.handle(Event::Built { run, outcome: Ok(problem()) });
            }
        }
    }
    assert!(turns >= 3, "took {turns} turns in 40 s");
}

#[test]
fn done_ends_the_run_and_once_stops_the_worker() {
    let mut h = Harness::new(ServingSettings::default(), None, true);
    h.join(&run_id(1));
    let p = h.last_pull();
    h.answer(&p, Reply::Done);
    h.advance(ms(1));
    assert_eq!(h.actions.last(), Some(&Action::Stop(Stopped::RunEnded)));
    assert!(h.s.is_stopped());
}

#[test]
fn a_coordinator_that_attaches_work_to_every_answer_cannot_keep_the_worker_from_other_runs() {
    let s = ServingSettings::default();
    let mut h = Harness::new(s.clone(), None, false);
    h.join(&run_id(1));
    h.handle(Event::RunsFound(vec![run_id(1), run_id(2)]));
    h.handle(Event::Probed(vec![(run_id(2), Probe::Servable)]));
    let (mut lease, mut seen, mut answered) = (100u128, 0, std::collections::HashSet::new());
    let mut left = false;
    for _ in 0..200 {
        // Every pull, delivery-only or not, gets a fresh lease; every lease is evaluated at once.
        for p in h.pulls() {
            if p.run == run_id(1) && answered.insert(p.counter) {
                lease += 1;
                h.answer(&p, Harness::lease(lease, 2));
            }
        }
        let new: Vec<Action> = h.actions[seen..].to_vec();
        seen = h.actions.len();
        for a in new {
            match a {
                Action::Evaluate { lease, items } => {
                    h.handle(Event::Evaluated { lease, results: results_of(&items), seconds: 0.001 });
                }
                Action::Leave(run) if run == run_id(1) => left = true,
                _ => {}
            }
        }
        h.advance(ms(100));
    }
    assert!(left, "the worker never left the run that hands out endless work");
    let unasked = h.pulls().iter().filter(|p| !p.wants_work).count();
    assert!(unasked > 0, "no delivery-only pull was sent, so nothing was tested");
}
