//! The bounded table of workers: admission by liveliness token, eviction at the cap, departures
//! (a vanished token counts once its worker has stopped pulling; a worker that stops pulling
//! while holding leases is gone, token or not), speeds and track records.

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

    /// A worker pulled at `now` (its previous pull at `previous`): it counts as active, and
    /// towards the proven workers that fair shares are divided among when it has a record.
    pub(super) fn mark_active(&mut self, name: &str, previous: Option<Now>, now: Now) {
        let was_active = previous.is_some_and(|t| self.activity.remove(&(t, name.into())));
        self.activity.insert((now, name.into()));
        if !was_active && self.workers.get(name).is_some_and(|w| w.record) {
            self.proven_active += 1;
        }
    }

    /// Workers that fair shares are divided among: the active ones with a track record (a
    /// worker without one is capped by `unproven_lease_items`, so a crowd of new identities does
    /// not shrink every proven worker's leases), or all active ones while none has one.
    pub(super) fn sharers(&self) -> usize {
        if self.proven_active > 0 { self.proven_active } else { self.activity.len().max(1) }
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
            self.held_bytes = self.held_bytes.saturating_sub(held.bytes);
            let w = self.workers.get_mut(&name).expect("inserted above");
            w.threads = held.threads;
            w.owed_done = true;
            if held.claimed.is_some() {
                w.claimed = held.claimed;
            }
            let previous = w.last_pull.replace(key.0);
            let old_held = w.held.take();
            self.mark_active(&name, previous, key.0);
            if let Some(old_key) = old_held
                && let Some(old) = self.held.remove(&old_key)
            {
                self.release(&old, Reply::Wait { retry_after_ms: 0 }, out);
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
                lapsed_at: None,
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
                key: None,
                allowance: Allowance::full(self.settings.pulls_per_worker_per_s),
                vanished_at: None,
                confirmed: 0,
                caught: false,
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

    /// A worker's token vanished. Anyone with the worker role may declare a token under a name
    /// read off the bus and withdraw it, so a vanishing is taken as a departure only once the
    /// worker has stopped pulling: its held pull (a live worker keeps one out) is answered at
    /// once, and a live worker pulls again within a round trip. (When this coordinator has lost
    /// its router, every worker vanishes from its view at once: that is judged after a grace.)
    pub(super) fn on_vanished(&mut self, now: Now, name: &str, router_lost: bool, out: &mut Vec<Action>) {
        let Some(w) = self.workers.get_mut(name) else { return };
        if router_lost {
            self.remove_worker(now, name, Departure::Vanished { router_lost }, out);
            self.serve_held(now, out);
            return;
        }
        w.vanished_at = Some(now);
        if let Some(key) = w.held.take()
            && let Some(held) = self.held.remove(&key)
        {
            self.release(&held, Reply::Wait { retry_after_ms: 0 }, out);
        }
    }

    /// Departures confirmed by silence: a vanished token whose worker has not pulled for
    /// `departure_confirm` since, and a worker holding leases that has not pulled for `hold` plus
    /// `silence` (hung, cut off, or dead behind a token someone else keeps declared).
    pub(super) fn confirm_departures(&mut self, now: Now, out: &mut Vec<Action>) {
        let (confirm, silent_after) =
            (self.settings.departure_confirm, self.settings.hold.saturating_add(self.settings.silence));
        let mut gone = Vec::new();
        for (name, w) in &self.workers {
            let quiet_since = w.last_pull.unwrap_or(Duration::ZERO);
            if let Some(at) = w.vanished_at
                && now.saturating_sub(at) >= confirm
                && quiet_since <= at
            {
                gone.push((name.clone(), Departure::Vanished { router_lost: false }));
            } else if !w.leases.is_empty() && w.held.is_none() && now.saturating_sub(quiet_since) >= silent_after {
                gone.push((name.clone(), Departure::Silent));
            }
        }
        for (name, how) in gone {
            if how == Departure::Silent {
                self.counters.silent_departures += 1;
                let shown = name.clone();
                self.warn(now, "silent", || {
                    format!("worker {shown} stopped pulling while holding leases: taken as gone")
                });
            }
            self.remove_worker(now, &name, how, out);
        }
        self.serve_held(now, out);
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
        if let Some(t) = worker.last_pull
            && self.activity.remove(&(t, name.into()))
            && worker.record
        {
            self.proven_active -= 1;
        }
        if let Some(key) = worker.held
            && let Some(held) = self.held.remove(&key)
        {
            self.release(&held, Reply::Wait { retry_after_ms: 0 }, out);
        }
        self.forget_stats(&worker);
        let why = match how {
            Departure::Vanished { router_lost: true } => Loss::RouterLost,
            Departure::Vanished { router_lost: false } => Loss::WorkerLost { record: worker.record },
            Departure::Forgotten => Loss::Forgotten,
            Departure::Silent => Loss::Silent,
        };
        if matches!(how, Departure::Vanished { .. } | Departure::Silent) {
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
