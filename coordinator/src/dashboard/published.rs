//! The two ends of the live messages held together: a real study's run (in-process bus, its own
//! worker) publishes through the tap exactly what it puts on the bus, statuses and fronts with
//! their seals and its meta, and the dashboard's board takes every one of them in.

use std::collections::BTreeSet;
use std::sync::atomic::AtomicBool;

use common::design::SuspensionKind;

use super::board::{Board, Phase};
use crate::config::{RunConfig, SuspensionChoice};
use crate::study::{StudyHooks, run_study};
use crate::tap::{Sample, Tap};

/// The fields of a status that the README documents for outside clients.
const DOCUMENTED: [&str; 19] = [
    "problem",
    "generation",
    "generations",
    "evaluations",
    "evaluations_per_s",
    "hypervolume",
    "n_feasible",
    "workers",
    "elapsed_s",
    "finished",
    "stalled",
    "study",
    "job",
    "jobs",
    "label",
    "evaluation_budget",
    "failed",
    "seq",
    "bus",
];

#[test]
fn what_a_run_publishes_the_dashboard_believes_and_shows() {
    let out = std::env::temp_dir().join(format!("live-messages-{}", std::process::id()));
    let mut config = RunConfig::default();
    config.problem.suspension = SuspensionChoice::One(SuspensionKind::Passive);
    config.optimizer.pop_size = 8;
    config.optimizer.generations = 3;
    config.output.dir = out.clone();
    config.output.plots = false;
    config.transport.threads = Some(1);
    let (tap, mut feed) = Tap::new();
    let stop = AtomicBool::new(false);
    run_study(&config, None, &StudyHooks { stop: &stop, quiet: true, tap: Some(tap), observer: None })
        .expect("the study runs");
    let _ = std::fs::remove_dir_all(&out);

    let mut samples = Vec::new();
    while let Ok(sample) = feed.try_recv() {
        samples.push(sample);
    }
    let statuses: Vec<serde_json::Value> = samples
        .iter()
        .filter_map(|s| match s {
            Sample::Put { key, bytes, .. } if key.ends_with("/status") => serde_json::from_slice(bytes).ok(),
            _ => None,
        })
        .collect();
    assert!(statuses.len() >= 3, "a status per generation at least: {}", statuses.len());
    let last = statuses.last().unwrap();
    let fields: BTreeSet<&str> = last.as_object().unwrap().keys().map(String::as_str).collect();
    assert_eq!(fields, DOCUMENTED.into_iter().collect(), "the status keeps the README's fields");

    let mut board = Board::default();
    for (i, sample) in samples.into_iter().enumerate() {
        board.apply(i as f64 * 0.01, sample);
    }
    assert_eq!((board.malformed, board.unverified, board.runs.len()), (0, 0, 1), "every message believed");
    let run = board.runs.values().next().unwrap();
    assert_eq!(run.phase, Phase::Finished);
    let status = run.status.as_ref().expect("its status");
    assert_eq!((status.generation, status.generations, status.evaluations), (3, 3, 24));
    assert_eq!(status.label.as_deref(), Some("passive"));
    let bus = status.bus.as_ref().expect("the bus's section");
    assert_eq!(bus.workers.len(), 1, "the in-process worker");
    let front = run.front.as_ref().expect("its front");
    assert!(front.finished && front.chosen.is_some(), "the last front, with the chosen design");
    assert_eq!(front.objectives, ["max_seat_acc", "max_roll"]);
    let id = board.runs.keys().next().unwrap().clone();
    let (problem, point) = board.point(&id, 0).expect("its meta opened, and a front member");
    let shown = super::simulate::simulate(problem, &point.x).expect("a member of a verified run simulates");
    let seat = shown["objectives"][0]["value"].as_f64().unwrap();
    assert_eq!(seat, point.f[0], "the dashboard simulates what the run scored");
}
