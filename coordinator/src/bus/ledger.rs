//! Per-worker counters for live viewers, kept beside the dispatcher (never inside it: nothing
//! here decides anything). Fed by the adapter with the events it hands the dispatcher and the
//! actions it carries out; pure, with the time as an argument; bounded.

use std::collections::{HashMap, VecDeque};
use std::time::Duration;

use serde::Serialize;

use protocol::{Answer, Reply};

use super::dispatcher::{Action, Source};

/// Workers tracked at once (the dispatcher's own table may be larger; the rest are counted).
pub const MAX_TRACKED: usize = 1024;
/// Workers listed in a status (the busiest first).
pub const MAX_LISTED: usize = 64;
/// Throughput is measured over this window.
const WINDOW: Duration = Duration::from_secs(10);

#[derive(Debug, Default)]
struct WorkerRow {
    joined: Duration,
    leases: u64,
    candidates_leased: u64,
    results: u64,
    /// Results per whole second of the run, the last [`WINDOW`] of them.
    recent: VecDeque<(u64, u64)>,
}

/// One worker as a status shows it.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WorkerView {
    pub name: String,
    pub leases: u64,
    pub candidates_leased: u64,
    pub results: u64,
    pub results_per_s: f64,
}

/// The bus section of a status.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LedgerView {
    /// Workers whose token is present (tracked).
    pub present: usize,
    /// The busiest of them, at most [`MAX_LISTED`].
    pub workers: Vec<WorkerView>,
    /// Workers whose token vanished while this coordinator had its router.
    pub deaths: u64,
    /// Tokens beyond [`MAX_TRACKED`], not tracked.
    pub untracked: u64,
}

#[derive(Debug, Default)]
pub struct Ledger {
    workers: HashMap<Box<str>, WorkerRow>,
    deaths: u64,
    untracked: u64,
    changed: bool,
    /// The run is over: workers that leave now are done, not dead, and keep their rows.
    finished: bool,
}

impl Ledger {
    pub fn appeared(&mut self, now: Duration, name: &str) {
        if !protocol::valid_worker_name(name) || self.workers.contains_key(name) {
            return;
        }
        if self.workers.len() >= MAX_TRACKED {
            self.untracked += 1;
            return;
        }
        self.workers.insert(name.into(), WorkerRow { joined: now, ..WorkerRow::default() });
        self.changed = true;
    }

    pub fn vanished(&mut self, name: &str, router_lost: bool) {
        if !self.finished && self.workers.remove(name).is_some() {
            self.deaths += u64::from(!router_lost);
            self.changed = true;
        }
    }

    /// An action the adapter carries out. A lease answers only a pull whose signature showed it
    /// comes from the worker it names, so the answer's worker is the lease's holder.
    pub fn action(&mut self, now: Duration, action: &Action) {
        match action {
            Action::Reply { answer: Answer { worker, reply: Reply::Lease { items, .. }, .. }, .. } => {
                if let Some(w) = self.workers.get_mut(worker.as_str()) {
                    w.leases += 1;
                    w.candidates_leased += items.len() as u64;
                    self.changed = true;
                }
            }
            Action::Record { source: Source::Lease { worker, .. }, .. } => {
                if let Some(w) = self.workers.get_mut(worker) {
                    w.results += 1;
                    let second = now.as_secs();
                    match w.recent.back_mut() {
                        Some((s, n)) if *s == second => *n += 1,
                        _ => w.recent.push_back((second, 1)),
                    }
                    while w.recent.front().is_some_and(|(s, _)| second - s >= WINDOW.as_secs()) {
                        w.recent.pop_front();
                    }
                    self.changed = true;
                }
            }
            _ => {}
        }
    }

    /// The run is over (its last generation recorded).
    pub fn finish(&mut self) {
        self.finished = true;
    }

    /// True once since the last call when anything shown changed.
    pub fn take_changed(&mut self) -> bool {
        std::mem::take(&mut self.changed)
    }

    pub fn view(&self, now: Duration) -> LedgerView {
        let second = now.as_secs();
        let mut workers: Vec<WorkerView> = self
            .workers
            .iter()
            .map(|(name, w)| {
                let recent: u64 =
                    w.recent.iter().filter(|(s, _)| second.saturating_sub(*s) < WINDOW.as_secs()).map(|(_, n)| n).sum();
                // Over the window, or over the time since it joined when that is shorter.
                let span = now.saturating_sub(w.joined).min(WINDOW).as_secs_f64().max(1.0);
                WorkerView {
                    name: name.to_string(),
                    leases: w.leases,
                    candidates_leased: w.candidates_leased,
                    results: w.results,
                    results_per_s: recent as f64 / span,
                }
            })
            .collect();
        workers.sort_by(|a, b| b.results.cmp(&a.results).then_with(|| a.name.cmp(&b.name)));
        workers.truncate(MAX_LISTED);
        LedgerView { present: self.workers.len(), workers, deaths: self.deaths, untracked: self.untracked }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bus::dispatcher::PullId;
    use common::problems::Scores;
    use protocol::{LeaseId, WorkItem};

    #[test]
    fn leases_results_and_deaths_are_counted_per_worker_and_departed_workers_leave() {
        let mut l = Ledger::default();
        let t = Duration::from_secs;
        l.appeared(t(0), "a-1-00");
        l.appeared(t(0), "b-2-00");
        l.appeared(t(0), "bad name");
        let items = (0..3).map(|index| WorkItem { generation: 0, index, x: vec![] }).collect();
        let answer = Answer {
            run: "r".into(),
            worker: "a-1-00".into(),
            pull: 1,
            acked: None,
            reply: Reply::Lease { lease: LeaseId(9), items },
        };
        l.action(t(1), &Action::Reply { pull: PullId(1), answer });
        for index in 0..3 {
            l.action(
                t(2),
                &Action::Record {
                    generation: 0,
                    index,
                    evaluation: Ok(Scores { objectives: vec![], constraints: vec![] }),
                    source: Source::Lease { lease: LeaseId(9), worker: "a-1-00".into() },
                },
            );
        }
        let v = l.view(t(2));
        assert_eq!(v.present, 2);
        let a = &v.workers[0];
        assert_eq!((a.name.as_str(), a.leases, a.candidates_leased, a.results), ("a-1-00", 1, 3, 3));
        assert!((a.results_per_s - 1.5).abs() < 1e-12, "3 results in the 2 s since it joined");
        l.vanished("a-1-00", false);
        l.vanished("b-2-00", true);
        l.vanished("never-seen", false);
        let v = l.view(t(30));
        assert!(v.workers.is_empty());
        assert_eq!(v.deaths, 1, "a worker lost with the router is not a death");
        l.appeared(t(31), "c-3-00");
        l.finish();
        l.vanished("c-3-00", false);
        let v = l.view(t(32));
        assert_eq!((v.deaths, v.workers.len()), (1, 1), "after the run, leaving is not dying, and the row stays");
    }

    #[test]
    fn the_table_is_bounded() {
        let mut l = Ledger::default();
        for i in 0..MAX_TRACKED + 10 {
            l.appeared(Duration::ZERO, &format!("w-{i}"));
        }
        let v = l.view(Duration::ZERO);
        assert_eq!((v.present, v.untracked, v.workers.len()), (MAX_TRACKED, 10, MAX_LISTED));
    }
}
