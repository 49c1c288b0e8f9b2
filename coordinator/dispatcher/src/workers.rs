//! The bounded table of workers: admission by liveliness token, eviction at the cap, departure,
//! speeds (the run's speed is the slowest honest observation) and track records.

use super::*;

impl Dispatcher {
    /// A worker with a track record is present and pulled within the activity window.
    pub(super) fn record_holder_around(&self, now: Now) -> bool {
        self.record_holders > 0
            && self.last_record_pull.is_some_and(|t| now.saturating_sub(t) <= self.settings.activity_window)
    }

    /// The fastest worker's measured wall time per candidate, s.
    pub(super) fn run_speed(&self) -> Option<f64> {
        self.speeds.first_key_value().map(|(bits, _)| f64::from_bits(*bits))
    }

    /// A worker's measured speed changed (or it left: `new` is None).
    pub(super) fn change_speed(&mut self, old: Option<f64>, new: Option<f64>) {
        if let Some(old) = old
            && let Some(n) = self.speeds.get_mut(&old.to_bits())
        {
            *n -= 1;
            if *n == 0 {
                self.speeds.remove(&old.to_bits());
            }
        }
        if let Some(new) = new {
            *self.speeds.entry(new.max(0.0).to_bits()).or_default() += 1;
        }
    }

    /// Takes what a worker that leaves the table counted for out of the run's figures.
    pub(super) fn forget_stats(&mut self, worker: &Worker) {
        self.change_speed(worker.observed, None);
        self.record_holders -= usize::from(worker.record);
    }

    pub(super) fn name_digest(&self, name: &str) -> u64 {
        use std::hash::{Hash, Hasher};
        let mut hasher = std::hash::DefaultHasher::new();
        (self.names, name).hash(&mut hasher);
        hasher.finish()
    }

    pub(super) fn on_appeared(&mut self, now: Now, name: String, out: &mut Vec<Action>) {
        if !protocol::valid_worker_name(&name) {
            let shown = protocol::printable(&name, 64);
            self.refused(now, "bad-name", 1, || format!("a worker token named `{shown}`"));
            return;
        }
        let name: Box<str> = name.into();
        // Back within the grace: it was the router, not the worker. No death is counted.
        self.suspects.remove(&name);
        if self.workers.contains_key(&name) || !self.admit(now, name.clone(), out) {
            return;
        }
        // Pulls that arrived before the token are now served like any other.
        let waiting: Vec<(Now, PullId)> =
            self.tokenless.iter().filter(|(_, h)| h.worker == name).map(|(k, _)| *k).collect();
        for key in waiting {
            let held = self.tokenless.remove(&key).expect("listed above");
            let w = self.workers.get_mut(&name).expect("inserted above");
            w.threads = held.threads;
            w.owed_done = true;
            if held.claimed.is_some() {
                w.claimed = held.claimed;
            }
            if let Some(t) = w.last_pull.replace(key.0) {
                self.activity.remove(&(t, name.clone()));
            }
            self.activity.insert((key.0, name.clone()));
            if let Some(old_key) = w.held.take()
                && let Some(old) = self.held.remove(&old_key)
            {
                out.push(Action::Reply {
                    pull: old.pull,
                    message: Message::Wait(WaitReply { acked: old.acked, retry_after_ms: 0 }),
                });
            }
            self.answer_or_hold(now, held, out);
        }
    }

    /// Enters a worker with a token into the table. At the cap, the longest-known idle worker
    /// (no lease, no held pull, no pull within the activity window) is forgotten to make room; with
    /// none idle, this one is not entered (it is looked up again when it pulls).
    pub(super) fn admit(&mut self, now: Now, name: Box<str>, out: &mut Vec<Action>) -> bool {
        if self.workers.len() >= self.settings.max_workers && !self.make_room(now, out) {
            let cap = self.settings.max_workers;
            self.refused(now, "worker-cap", 1, || format!("{cap} active workers: {name} waits for room"));
            return false;
        }
        self.workers.insert(
            name.clone(),
            Worker {
                leases: Vec::new(),
                outstanding: 0,
                observed: None,
                quickest_return: None,
                compute: None,
                claimed: None,
                threads: 1,
                last_pull: None,
                probation: false,
                held: None,
                owed_done: false,
                record: false,
            },
        );
        self.join_order.push_back(name);
        self.counters.workers_seen += 1;
        self.joined_since_summary += 1;
        true
    }

    /// Makes room in a full worker table: forgets idle workers (no lease, no held pull, no pull
    /// within the activity window), else workers that never handed back a whole lease, oldest
    /// first, a batch at a time so that a flood of tokens costs O(1) each on average. A forgotten
    /// worker that pulls again is looked up on the bus and comes back.
    pub(super) fn make_room(&mut self, now: Now, out: &mut Vec<Action>) -> bool {
        let window = self.settings.activity_window;
        let batch = (self.settings.max_workers / 16).max(1);
        let is_idle = |w: &Worker| {
            w.leases.is_empty() && w.held.is_none() && w.last_pull.is_none_or(|t| now.saturating_sub(t) > window)
        };
        let mut chosen: Vec<Box<str>> = Vec::new();
        for pass in 0..2 {
            for name in &self.join_order {
                if chosen.len() == batch {
                    break;
                }
                let Some(w) = self.workers.get(name) else { continue };
                let pick = if pass == 0 { is_idle(w) } else { !w.record && !chosen.contains(name) };
                if pick {
                    chosen.push(name.clone());
                }
            }
            if !chosen.is_empty() {
                break;
            }
        }
        for name in &chosen {
            self.remove_worker(now, name, Departure::Forgotten, out);
        }
        !chosen.is_empty()
    }

    pub(super) fn on_vanished(&mut self, now: Now, name: &str, router_lost: bool, out: &mut Vec<Action>) {
        if self.workers.contains_key(name) {
            self.remove_worker(now, name, Departure::Vanished { router_lost }, out);
            self.serve_held(now, out);
        }
    }

    /// Takes a worker out of the table: its held pull is answered, its leases' candidates
    /// re-queued (a vanishing counts as a death of each).
    pub(super) fn remove_worker(&mut self, now: Now, name: &str, how: Departure, out: &mut Vec<Action>) {
        let Some(worker) = self.workers.remove(name) else { return };
        // `join_order` forgets departed names lazily; compact it when it has grown stale.
        if self.join_order.len() > 2 * self.workers.len() + 64 {
            let workers = &self.workers;
            let mut seen = HashSet::new();
            self.join_order.retain(|n| workers.contains_key(n) && seen.insert(n.clone()));
        }
        if let Some(t) = worker.last_pull {
            self.activity.remove(&(t, name.into()));
        }
        if let Some(key) = worker.held
            && let Some(held) = self.held.remove(&key)
        {
            out.push(Action::Reply {
                pull: held.pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 0 }),
            });
        }
        self.forget_stats(&worker);
        let why = match how {
            Departure::Vanished { router_lost: true } => Loss::RouterLost,
            Departure::Vanished { router_lost: false } => Loss::WorkerLost { record: worker.record },
            Departure::Forgotten => Loss::Forgotten,
        };
        if let Departure::Vanished { .. } = how {
            self.left_since_summary += 1;
        }
        let mut lost = Vec::new();
        for id in worker.leases {
            // The worker entry is gone, so `deactivate` only has the candidates' counts to fix.
            let (generation, items) = self.lose_lease(now, id, why);
            lost.extend(items.into_iter().map(|i| (generation, i)));
        }
        if !lost.is_empty() {
            let n = lost.len();
            self.warn(now, "worker-lost", || format!("worker {name} left holding {n} candidates: re-queued"));
            if why == Loss::RouterLost {
                // We lost the router, not necessarily the worker: judge after the grace.
                self.suspects.insert(name.into(), (now, lost));
            }
        }
    }

    /// Joins and departures, summarised at most every 2 s (the log grows with time, not workers).
    pub(super) fn summarise_workers(&mut self, now: Now) {
        let (joined, left) = (self.joined_since_summary, self.left_since_summary);
        if joined + left == 0 || self.last_summary.is_some_and(|t| now.saturating_sub(t) < Duration::from_secs(2)) {
            return;
        }
        let run = &self.run;
        self.out_log.push(LogLine {
            level: Level::Info,
            text: format!("run {run}: workers: {} connected ({joined} joined, {left} left)", self.workers.len()),
        });
        self.joined_since_summary = 0;
        self.left_since_summary = 0;
        self.last_summary = Some(now);
    }
}
