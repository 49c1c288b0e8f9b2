//! A generation's queue: starting and finishing it, re-queueing items, recording results exactly
//! once, and the watchdog that re-queues everything when no progress is made.

use super::*;

impl Dispatcher {
    pub(super) fn start_generation(
        &mut self,
        now: Now,
        number: u32,
        items: Vec<WorkItem>,
        oldest: u32,
        out: &mut Vec<Action>,
    ) {
        // Generations that survived close (and any beyond the bound); a repeated number is ignored.
        while let Some(front) = self.generations.front()
            && (front.number < oldest.min(number) || self.generations.len() >= MAX_OPEN_GENERATIONS)
        {
            let done = self.generations.pop_front().expect("checked above");
            self.close_generation(now, done);
        }
        if self.generations.iter().any(|g| g.number >= number) {
            return;
        }
        // One entry per candidate index (the run loop never repeats one; a repeat is dropped).
        let mut position = HashMap::with_capacity(items.len());
        let mut items = items;
        items.retain(|item| {
            let next = position.len() as u32;
            match position.entry(item.index) {
                std::collections::hash_map::Entry::Vacant(slot) => {
                    slot.insert(next);
                    true
                }
                std::collections::hash_map::Entry::Occupied(_) => false,
            }
        });
        if self.generations.is_empty() {
            self.overdue.clear();
            self.overdue_items = 0;
            self.copyable.clear();
            self.suspects.clear();
        }
        self.stalled = false;
        let n = items.len();
        let (seed, fraction) = (self.settings.verify_seed, self.settings.verify_fraction);
        let needed =
            items.iter().map(|item| if votes::picked(seed, number, item.index, fraction) { 2 } else { 1 }).collect();
        self.generations.push_back(Generation {
            number,
            items,
            position,
            recorded: vec![false; n],
            digests: vec![0; n],
            holders: vec![0; n],
            proven_holders: vec![0; n],
            needed,
            votes: HashMap::new(),
            in_pending: vec![true; n],
            queued_at: vec![now; n],
            deaths: vec![0; n],
            record_deaths: vec![0; n],
            last_death: vec![None; n],
            lost_by: vec![None; n],
            pending: (0..n as u32).collect(),
            n_recorded: 0,
            started: now,
            last_progress: now,
        });
        self.serve_held(now, out);
    }

    /// A generation that survived: its leases close, so their results will count as late. A
    /// worker still holding one active (its candidates had to be copied to others) is put on
    /// probation: one candidate per lease until one comes back whole and in time.
    fn close_generation(&mut self, now: Now, done: Generation) {
        self.last_generation_time = Some(now.saturating_sub(done.started));
        let of_it: Vec<LeaseId> =
            self.leases.iter().filter(|(_, l)| l.generation == done.number).map(|(id, _)| *id).collect();
        for id in of_it {
            if let Some(lease) = self.close_lease(id)
                && lease.active
                && let Some(w) = self.workers.get_mut(&lease.worker)
            {
                w.probation = true;
            }
        }
        for (_, lost) in self.suspects.values_mut() {
            lost.retain(|(g, _)| *g != done.number);
        }
        let by_index = done.items.iter().map(|item| item.index).zip(done.digests).collect();
        self.past = Some((done.number, by_index));
    }

    pub(super) fn finish(&mut self, now: Now, out: &mut Vec<Action>) {
        self.finished_at = Some(now);
        // The joins and departures not yet summarised, whatever the time since the last summary.
        self.last_summary = None;
        self.summarise_workers(now);
        let open: Vec<LeaseId> = self.leases.keys().copied().collect();
        for id in open {
            self.close_lease(id);
        }
        self.generations.clear();
        for (_, held) in std::mem::take(&mut self.held).into_iter().chain(std::mem::take(&mut self.tokenless)) {
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.owed_done = false;
            }
            self.release(&held, Reply::Done, out);
        }
        for w in self.workers.values_mut() {
            w.held = None;
        }
    }

    /// Puts candidates that nobody holds any more back at the front of the queue; with a worker
    /// death, counts it against each, and marks failed those that reached `max_attempts`.
    pub(super) fn requeue(&mut self, now: Now, generation: u32, items: &[u32], why: Loss) {
        let (max_attempts, death_window) = (self.settings.max_attempts, self.settings.death_window);
        let Some(g) = open_generation(&mut self.generations, generation) else { return };
        let mut requeued = 0;
        let mut poisoned = Vec::new();
        for &i in items.iter().rev() {
            let k = i as usize;
            if g.recorded[k] || g.holders[k] > 0 {
                continue;
            }
            if let Loss::WorkerLost { record } = why {
                if g.last_death[k].is_none_or(|t| now.saturating_sub(t) >= death_window) {
                    g.deaths[k] += 1;
                    g.last_death[k] = Some(now);
                }
                g.record_deaths[k] += u32::from(record);
                // Fresh names that vanish on purpose cannot get a candidate marked failed: one of
                // its deaths at least must be of a worker with a track record.
                if g.deaths[k] >= max_attempts && g.record_deaths[k] > 0 {
                    poisoned.push(i);
                    continue;
                }
            }
            if !g.in_pending[k] {
                requeued += 1;
            }
            g.push_pending(i, now);
        }
        match why {
            Loss::WorkerLost { .. } | Loss::Forgotten => self.counters.requeued_lost_worker += requeued,
            Loss::Deadline => self.counters.requeued_deadline += requeued,
            Loss::RouterLost => self.counters.requeued_router_lost += requeued,
            Loss::Stalled => self.counters.requeued_stalled += requeued,
            Loss::Silent => self.counters.requeued_lost_worker += requeued,
        }
        for i in poisoned {
            self.counters.poisoned += 1;
            let run = &self.run;
            self.log.log(
                now,
                Level::Warn,
                "poisoned",
                || {
                    format!(
                        "run {run}: generation {generation}, candidate {i} lost {max_attempts} workers: marked failed"
                    )
                },
                &mut self.out_log,
            );
            let reason = format!("evaluation lost {max_attempts} workers (each died or vanished while evaluating it)");
            self.record(now, generation, i, Err(reason), Source::Poisoned);
        }
    }

    /// Records the result of the candidate at `position` unless it has one; returns whether it
    /// was recorded. The record names the candidate by its index.
    pub(super) fn record(
        &mut self,
        now: Now,
        generation: u32,
        position: u32,
        evaluation: Evaluation,
        source: Source,
    ) -> bool {
        let Some(g) = open_generation(&mut self.generations, generation) else { return false };
        let Some(slot) = g.recorded.get_mut(position as usize) else { return false };
        if *slot {
            return false;
        }
        *slot = true;
        g.votes.remove(&position);
        let index = g.items[position as usize].index;
        g.digests[position as usize] = digest(&evaluation);
        g.n_recorded += 1;
        g.last_progress = now;
        self.stalled = false;
        self.counters.results += 1;
        self.records.push(Action::Record { generation, index, evaluation, source });
        true
    }

    /// A generation without any result for the stall timeout: every active lease is re-queued.
    pub(super) fn watchdog(&mut self, now: Now, out: &mut Vec<Action>) {
        // The last progress of any open generation still missing results.
        let Some(last_progress) = self.generations.iter().filter(|g| !g.is_complete()).map(|g| g.last_progress).max()
        else {
            return;
        };
        let timeout = self.settings.stall_timeout.unwrap_or_else(|| {
            let typical = self.last_generation_time.map_or(Duration::ZERO, |t| t.saturating_mul(10));
            typical.max(self.settings.stall_floor)
        });
        if now.saturating_sub(last_progress) < timeout || self.deadlines.is_empty() {
            return;
        }
        let numbers: Vec<String> = self.generations.iter().map(|g| g.number.to_string()).collect();
        let left = self.open_work().1;
        let active: Vec<LeaseId> = self.deadlines.iter().map(|(_, id)| *id).collect();
        let mut holders: BTreeMap<Box<str>, usize> = BTreeMap::new();
        for id in active {
            if let Some(l) = self.leases.get(&id) {
                *holders.entry(l.worker.clone()).or_default() += l.items.len();
            }
            self.lose_lease(now, id, Loss::Stalled);
        }
        let shown: Vec<String> = holders.iter().take(10).map(|(w, n)| format!("{w} ({n})")).collect();
        let more = holders.len().saturating_sub(10);
        let run = &self.run;
        self.out_log.push(LogLine {
            level: Level::Warn,
            text: format!(
                "run {run}: generation {} stalled: no result for {:.0} s, {left} candidates missing; re-queued the leases of {}{}",
                numbers.join(", "),
                timeout.as_secs_f64(),
                shown.join(", "),
                if more > 0 { format!(" and {more} more workers") } else { String::new() }
            ),
        });
        self.counters.stalls += 1;
        self.stalled = true;
        for g in self.generations.iter_mut() {
            g.last_progress = now;
        }
        out.push(Action::Stalled);
    }
}
