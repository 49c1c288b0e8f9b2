//! Leases: their size (fair shares), making and closing them, losing them (deadline, worker
//! gone), taking results in under a lease, and copies of late leases at a generation's tail.

use super::*;

/// A lease aims at this many times the worker's quickest return (its round trip plus a small
/// lease's compute).
const LEASE_TIME_IN_ROUND_TRIPS: f64 = 4.0;

/// What came back of an active lease, for [`Dispatcher::after_return`].
struct Returned<'a> {
    generation: u32,
    /// The lease's items, sorted.
    items: &'a [u32],
    /// Which of them came back with a valid result.
    returned: &'a [bool],
    complete: bool,
    on_time: bool,
    issued: Now,
}

impl Dispatcher {
    /// Removes a lease from the open table (whatever its state) and remembers who held it.
    pub(super) fn close_lease(&mut self, id: LeaseId) -> Option<Lease> {
        let lease = self.leases.remove(&id)?;
        if lease.active {
            self.deactivate(id, &lease);
        } else {
            self.overdue_items -= lease.items.len();
        }
        if let Some(seq) = lease.overdue_seq {
            self.overdue.remove(&seq);
        }
        self.closed.insert(id, ClosedLease { worker: lease.worker.clone() });
        self.closed_order.push_back(id);
        // Closed leases only serve acknowledgements: keep the most recent few.
        let cap = 2 * self.open_work().0 + 2 * self.settings.max_workers.min(4096);
        while self.closed_order.len() > cap.max(64) {
            if let Some(old) = self.closed_order.pop_front() {
                self.closed.remove(&old);
            }
        }
        Some(lease)
    }

    /// Bookkeeping of an active lease that stops being active: its worker's share and deadline,
    /// its candidates' holder counts.
    pub(super) fn deactivate(&mut self, id: LeaseId, lease: &Lease) {
        self.deadlines.remove(&(lease.deadline, id));
        self.copyable.remove(&(lease.issued, id));
        self.unproven_leases.remove(&(lease.issued, id));
        // What this lease held may now be held once only, by a related lease: copyable again.
        for other in &lease.related {
            if let Some(l) = self.leases.get(other)
                && l.active
            {
                self.copyable.insert((l.issued, *other));
            }
        }
        if let Some(w) = self.workers.get_mut(&lease.worker) {
            w.leases.retain(|l| *l != id);
            w.outstanding = w.outstanding.saturating_sub(lease.items.len());
        }
        if let Some(g) = open_generation(&mut self.generations, lease.generation) {
            for &i in &lease.items {
                g.holders[i as usize] = g.holders[i as usize].saturating_sub(1);
                if lease.proven {
                    g.proven_holders[i as usize] = g.proven_holders[i as usize].saturating_sub(1);
                }
            }
        }
    }

    /// An active lease's candidates go back to the queue; the lease stays open (overdue) so a late
    /// result is still taken. Returns its generation and candidates (none if it was not active).
    pub(super) fn lose_lease(&mut self, now: Now, id: LeaseId, why: Loss) -> (u32, Vec<u32>) {
        let Some(mut lease) = self.leases.remove(&id) else { return (0, vec![]) };
        if !lease.active {
            self.leases.insert(id, lease);
            return (0, vec![]);
        }
        self.deactivate(id, &lease);
        lease.active = false;
        lease.overdue_seq = Some(self.next_overdue_seq);
        self.overdue.insert(self.next_overdue_seq, id);
        self.next_overdue_seq += 1;
        let (generation, items) = (lease.generation, lease.items.clone());
        let loser = self.name_digest(&lease.worker);
        if let Some(g) = open_generation(&mut self.generations, generation) {
            for &i in &items {
                g.lost_by[i as usize] = Some(loser);
            }
        }
        self.overdue_items += items.len();
        if why == Loss::Deadline
            && let Some(w) = self.workers.get_mut(&lease.worker)
        {
            w.lapsed_at = Some(now);
        }
        self.leases.insert(id, lease);
        // Overdue leases are kept within a budget of twice the open generations' candidates.
        let budget = 2 * self.open_work().0;
        while self.overdue_items > budget {
            let Some((_, old)) = self.overdue.pop_first() else { break };
            if let Some(l) = self.leases.get_mut(&old) {
                l.overdue_seq = None;
            }
            self.close_lease(old);
        }
        self.requeue(now, generation, &items, why);
        (generation, items)
    }

    /// Checks a batch of results against its lease and records what is new; the lease is closed
    /// and the candidates it had but that came back without a result are re-queued. Returns the
    /// lease id to acknowledge (always: resending would not change the verdict).
    pub(super) fn take_results(&mut self, now: Now, sender: &str, batch: ResultBatch) -> LeaseId {
        let id = batch.lease;
        let n_items = batch.items.len() as u64;
        let Some(lease) = self.leases.get(&id) else {
            match self.closed.get(&id) {
                Some(c) if *c.worker == *sender => {
                    self.counters.late += n_items;
                    self.compare_with_past(now, sender, &batch);
                }
                Some(_) => self.refused(now, "not-lease-holder", n_items.max(1), || {
                    format!("worker {sender} handed in results of a lease issued to another worker")
                }),
                None => self.refused(now, "unknown-lease", n_items.max(1), || {
                    format!(
                        "worker {sender} handed in results of lease {id}, which was never issued (or is long closed)"
                    )
                }),
            }
            return id;
        };
        if *lease.worker != *sender {
            self.refused(now, "not-lease-holder", n_items.max(1), || {
                format!("worker {sender} handed in results of a lease issued to another worker")
            });
            return id;
        }
        let was_active = lease.active;
        let on_time = now <= lease.deadline;
        let issued = lease.issued;
        let lease = self.close_lease(id).expect("looked up above");
        let generation = lease.generation;
        let mut items: Vec<u32> = lease.items.clone();
        items.sort_unstable();
        let mut returned = vec![false; items.len()];
        let mut complete = true;
        // The candidates' positions in their generation (leases hold positions; results name indices).
        let position_of =
            |index: u32| self.generations.iter().find(|g| g.number == generation).and_then(|g| g.position_of(index));
        let positions: Vec<Option<u32>> = batch
            .items
            .iter()
            .map(|item| (item.generation == generation).then(|| position_of(item.index)).flatten())
            .collect();
        for (item, position) in batch.items.into_iter().zip(positions) {
            let Some(p) = position.and_then(|at| items.binary_search(&at).ok()) else {
                complete = false;
                self.refused(now, "not-in-lease", 1, || {
                    format!(
                        "worker {sender} handed in candidate {}:{} under a lease without it",
                        item.generation, item.index
                    )
                });
                continue;
            };
            let Some(evaluation) = self.checked_result(now, sender, item.evaluation) else {
                complete = false;
                continue;
            };
            if returned[p] {
                self.counters.duplicates += 1;
                continue;
            }
            returned[p] = true;
            let source = Source::Lease { lease: id, worker: lease.worker.clone() };
            let bits = digest(&evaluation);
            let at = items[p];
            // A candidate picked for verification, or a worker whose results are not taken alone:
            // recorded once two workers agree.
            let needs_agreement = open_generation(&mut self.generations, generation)
                .is_some_and(|g| !g.recorded[at as usize] && (g.needed[at as usize] >= 2 || g.votes.contains_key(&at)))
                || !self.trusted(sender);
            if needs_agreement
                && open_generation(&mut self.generations, generation).is_some_and(|g| !g.recorded[at as usize])
            {
                self.vote(now, generation, at, sender, evaluation);
                continue;
            }
            if !self.record(now, generation, at, evaluation, source) {
                let first =
                    self.generations.iter().find(|g| g.number == generation).map_or(bits, |g| g.digests[at as usize]);
                if first != bits {
                    self.counters.mismatches += 1;
                    let index = item.index;
                    self.warn(now, "mismatch", || {
                        format!(
                            "worker {sender} sent a result for candidate {index} that differs from the one recorded"
                        )
                    });
                }
                if was_active {
                    self.counters.duplicates += 1;
                } else {
                    self.counters.late += 1;
                }
            }
        }
        complete &= returned.iter().all(|r| *r);
        if !was_active && complete {
            // Late but whole: it evaluates what it is given (its speed is not taken from it).
            self.grant_record(sender);
        }
        if was_active {
            let returned = Returned { generation, items: &items, returned: &returned, complete, on_time, issued };
            self.after_return(now, sender, returned);
        }
        id
    }

    /// A result as the problem's shape allows it (reason strings bounded), or `None`, refused
    /// and counted.
    fn checked_result(&mut self, now: Now, sender: &str, evaluation: Evaluation) -> Option<Evaluation> {
        let shape = self.shape;
        match evaluation {
            Ok(s) if s.objectives.len() != shape.n_objectives || s.constraints.len() != shape.n_constraints => {
                self.refused(now, "bad-result", 1, || {
                    format!(
                        "worker {sender}: {} objectives and {} constraints, the problem has {} and {}",
                        s.objectives.len(),
                        s.constraints.len(),
                        shape.n_objectives,
                        shape.n_constraints
                    )
                });
                None
            }
            Ok(s) if !s.objectives.iter().chain(&s.constraints).all(|v| v.is_finite()) => {
                self.refused(now, "bad-result", 1, || format!("worker {sender}: a non-finite objective or constraint"));
                None
            }
            Ok(s) => Some(Ok(s)),
            Err(reason) => Some(Err(protocol::bounded_reason(reason))),
        }
    }

    /// After an active lease came back: its worker's track record and speed (only from a complete,
    /// on-time return) or probation (an incomplete one), and what it did not bring back re-queued.
    fn after_return(&mut self, now: Now, sender: &str, r: Returned) {
        if let Some(w) = self.workers.get_mut(sender) {
            if r.complete && r.on_time {
                w.probation = false;
                let elapsed = now.saturating_sub(r.issued).as_secs_f64();
                let n = r.items.len().max(1) as f64;
                // A return slower than the quickest one tells the compute beyond it; the first
                // return counts wholly (round trip included: small leases until measured), and one
                // that sets a new quickest tells nothing about compute.
                match w.quickest_return {
                    Some(q) if elapsed > q => {
                        let compute = (elapsed - q) / n;
                        w.compute = Some(w.compute.map_or(compute, |c| 0.5 * c + 0.5 * compute));
                    }
                    Some(_) => {}
                    None => w.compute = Some(elapsed / n),
                }
                w.quickest_return = Some(w.quickest_return.map_or(elapsed, |q| q.min(elapsed)));
                let per_candidate = elapsed / n;
                let previous = w.observed.replace(w.observed.map_or(per_candidate, |o| 0.5 * o + 0.5 * per_candidate));
                let observed = w.observed;
                self.change_speed(previous, observed);
                self.grant_record(sender);
            } else if !r.complete {
                w.probation = true;
            }
        }
        // What the lease had but did not bring back goes to others at once.
        let missing: Vec<u32> = r.items.iter().zip(r.returned).filter(|(_, r)| !**r).map(|(i, _)| *i).collect();
        if missing.is_empty() {
            return;
        }
        let loser = self.name_digest(sender);
        let Some(g) = open_generation(&mut self.generations, r.generation) else { return };
        for &i in &missing {
            g.lost_by[i as usize] = Some(loser);
        }
        let mut requeued = 0;
        for &i in missing.iter().rev() {
            if !g.recorded[i as usize] && g.holders[i as usize] == 0 && !g.in_pending[i as usize] {
                requeued += 1;
            }
            g.push_pending(i, now);
        }
        self.counters.requeued_returned_without += requeued;
    }

    /// A worker handed back a whole lease: from now on it has a track record in this run.
    fn grant_record(&mut self, sender: &str) {
        if let Some(w) = self.workers.get_mut(sender)
            && !std::mem::replace(&mut w.record, true)
        {
            self.record_holders += 1;
            let active = w.last_pull.is_some_and(|t| self.activity.contains(&(t, sender.into())));
            self.proven_active += usize::from(active);
        }
    }

    /// Late results of the previous generation, compared with what was recorded: a difference is
    /// a mismatch (a worker that lies, or evaluates another way).
    pub(super) fn compare_with_past(&mut self, now: Now, sender: &str, batch: &ResultBatch) {
        let Some((number, digests)) = &self.past else { return };
        let differing = batch
            .items
            .iter()
            .filter(|item| item.generation == *number)
            .filter(|item| digests.get(&item.index).is_some_and(|d| *d != digest(&item.evaluation)))
            .count() as u64;
        if differing > 0 {
            self.counters.mismatches += differing;
            self.warn(now, "mismatch", || {
                format!("worker {sender} sent {differing} late results that differ from the ones recorded")
            });
        }
    }

    /// How many candidates a worker gets now: enough for about `target_lease_time` of its measured
    /// compute (and several of its round trips), within its fair share of the generation, its
    /// share of the `remaining` work (what it already holds counted: a share of the queue alone
    /// would count busy workers as takers, and halve each lease at a generation's end, a round
    /// trip each), and the size limits. A worker on probation gets one.
    pub(super) fn lease_size(&self, w: &Worker, remaining: usize, n_items: usize) -> usize {
        if w.probation {
            return 1;
        }
        // No track record: a small lease (its first, to measure it; an identity that keeps
        // leases buys at most this much).
        let unproven_cap = if w.record { usize::MAX } else { self.settings.unproven_lease_items.max(1) };
        // A lease should outlast the worker's round trip, or the round trip is paid per few
        // candidates: measured per candidate, a lease's time includes it, and sizing by that time
        // alone shrinks leases to one candidate behind a slow link.
        let target = self
            .settings
            .target_lease_time
            .as_secs_f64()
            .max(LEASE_TIME_IN_ROUND_TRIPS * w.quickest_return.unwrap_or(0.0));
        let by_time = match (w.compute, w.claimed) {
            (Some(per_candidate), _) => (target / per_candidate.max(1e-9)).min(1e9) as usize,
            (None, Some(thread_seconds)) => (w.threads as f64 * target / thread_seconds).min(1e9) as usize,
            // Unmeasured: a small first lease, to measure.
            (None, None) => 2 * w.threads as usize,
        };
        let by_lease_bytes = self.settings.max_lease_bytes / (8 * self.shape.n_vars + 24);
        let by_result_bytes = self.settings.max_result_bytes
            / (8 * (self.shape.n_objectives + self.shape.n_constraints) + 24 + limits::MAX_REASON_BYTES / 8);
        let active = self.sharers();
        // An idle worker always gets something while something is left.
        let by_tail = remaining.div_ceil(active).saturating_sub(w.outstanding).max(usize::from(w.outstanding == 0));
        let fair_share = n_items.div_ceil(active).saturating_sub(w.outstanding);
        by_time
            .max(1)
            .min(unproven_cap)
            .min(by_lease_bytes)
            .min(by_result_bytes)
            .min(by_tail)
            .min(fair_share)
            .min(limits::MAX_LEASE_ITEMS)
    }

    pub(super) fn make_lease(&mut self, now: Now, worker: &str) -> Option<(LeaseId, Vec<WorkItem>)> {
        let w = self.workers.get(worker)?;
        // Without a track record: one lease at a time, none for a moment after one lapsed.
        let max_leases = if w.record { self.settings.max_leases_per_worker } else { 1 };
        let lapsed = !w.record && w.lapsed_at.is_some_and(|t| now.saturating_sub(t) < self.settings.lease_floor);
        if w.leases.len() >= max_leases || lapsed {
            return None;
        }
        let proven = w.record;
        let per_candidate = w.observed.or(self.run_speed());
        let (n_items, remaining) = self.open_work();
        let size = self.lease_size(w, remaining, n_items);
        let excluded = (self.activity.len() > 1).then(|| self.name_digest(worker));
        // Candidates that lost a worker go to workers with a track record while one is around.
        let deaths_allowed = w.record || !self.record_holder_around(now);
        let (mut generation, mut picked) = self.take_pending(now, size, excluded, deaths_allowed, worker);
        let mut copy_of = None;
        // Nothing queued: what workers without a track record hold goes to a proven one at once;
        // then copies of leases that are late.
        if picked.is_empty()
            && proven
            && let Some((original, of_generation, items)) = self.unproven_copies(worker, size)
        {
            self.counters.copied_from_unproven += items.len() as u64;
            copy_of = Some(original);
            (generation, picked) = (of_generation, items);
        }
        if picked.is_empty()
            && let Some((original, of_generation, items)) = self.late_copies(now, worker)
        {
            self.counters.speculated += items.len() as u64;
            copy_of = Some(original);
            (generation, picked) = (of_generation, items);
        }
        if picked.is_empty() {
            return None;
        }
        let g = open_generation(&mut self.generations, generation)?;
        for &i in &picked {
            g.holders[i as usize] += 1;
            g.proven_holders[i as usize] += u16::from(proven);
        }
        let items: Vec<WorkItem> = picked.iter().map(|&i| g.items[i as usize].clone()).collect();
        let age = now.saturating_sub(g.started);
        let s = &self.settings;
        let span = match (per_candidate, proven) {
            (Some(per), true) => saturating_duration(s.deadline_factor * per * picked.len() as f64, s.max_deadline)
                .clamp(s.lease_floor, s.max_deadline.max(s.lease_floor)),
            (None, true) => s.unmeasured_deadline.clamp(s.lease_floor, s.max_deadline.max(s.lease_floor)),
            // No track record: the fleet's measured speed, or (nothing measured yet) the
            // generation's age, at least `unproven_floor`; never longer than a proven worker's.
            (Some(per), false) => saturating_duration(s.deadline_factor * per * picked.len() as f64, s.lease_floor),
            (None, false) => age.min(s.unmeasured_deadline),
        };
        let span = if proven { span } else { span.clamp(s.unproven_floor, s.lease_floor.max(s.unproven_floor)) };
        let deadline = now.saturating_add(span);
        let id = next_id(&mut self.ids);
        let w = self.workers.get_mut(worker)?;
        w.leases.push(id);
        w.outstanding += picked.len();
        if let Some(original) = copy_of
            && let Some(o) = self.leases.get_mut(&original)
        {
            o.related.push(id);
        }
        let lease = Lease {
            worker: worker.into(),
            generation,
            items: picked,
            issued: now,
            deadline,
            active: true,
            overdue_seq: None,
            related: copy_of.into_iter().collect(),
            proven,
        };
        self.leases.insert(id, lease);
        self.deadlines.insert((deadline, id));
        self.copyable.insert((now, id));
        if !proven {
            self.unproven_leases.insert((now, id));
        }
        self.counters.leases += 1;
        Some((id, items))
    }

    /// Candidates held only by workers without a track record, for an idle proven worker (no
    /// age required: an identity that takes leases and keeps them delays nothing while a proven
    /// worker is free), and the lease they copy. Leases whose candidates all have a proven holder
    /// (or a result) leave the set as they are met.
    pub(super) fn unproven_copies(&mut self, worker: &str, size: usize) -> Option<(LeaseId, u32, Vec<u32>)> {
        let mut exhausted = Vec::new();
        // The first lease copied from, its generation, and what is copied (from several of that
        // generation's unproven leases, up to `size`).
        let mut found: Option<(LeaseId, u32, Vec<u32>)> = None;
        for &(issued, id) in &self.unproven_leases {
            let Some(lease) = self.leases.get(&id).filter(|l| l.active) else {
                exhausted.push((issued, id));
                continue;
            };
            if &*lease.worker == worker || found.as_ref().is_some_and(|(_, g, _)| *g != lease.generation) {
                continue;
            }
            let Some(g) = self.generations.iter().find(|g| g.number == lease.generation) else {
                exhausted.push((issued, id));
                continue;
            };
            let taken = found.as_ref().map_or(0, |(_, _, c)| c.len());
            let copy: Vec<u32> = lease
                .items
                .iter()
                .copied()
                .filter(|&i| {
                    let k = i as usize;
                    !g.recorded[k] && g.proven_holders[k] == 0 && !g.votes.get(&i).is_some_and(|v| v.has(worker))
                })
                .take(size.max(1) - taken)
                .collect();
            if copy.is_empty() {
                exhausted.push((issued, id));
                continue;
            }
            match &mut found {
                Some((_, _, items)) => items.extend(copy),
                None => found = Some((id, lease.generation, copy)),
            }
            if found.as_ref().is_some_and(|(_, _, c)| c.len() >= size.max(1)) {
                break;
            }
        }
        for key in exhausted {
            self.unproven_leases.remove(&key);
        }
        found
    }

    /// Up to `size` candidates of one generation, from the oldest open generation that has some
    /// to give, and that generation's number.
    pub(super) fn take_pending(
        &mut self,
        now: Now,
        size: usize,
        excluded: Option<u64>,
        deaths_allowed: bool,
        worker: &str,
    ) -> (u32, Vec<u32>) {
        let hold = self.settings.hold;
        for g in self.generations.iter_mut() {
            let picked = take_from(g, now, hold, size, excluded, deaths_allowed, worker);
            if !picked.is_empty() {
                return (g.number, picked);
            }
        }
        (0, vec![])
    }
    /// At the tail of a generation (nothing queued), candidates of another worker's late lease
    /// (a straggler, a hung worker, a hoarder) for this idle one, and the lease they copy: the
    /// first result wins, so a generation never waits for a deadline while a worker is free. A
    /// lease is late once `speculate_after` and three times its expected time (at the fastest
    /// worker's speed) have passed; each candidate is copied once, never to a worker on probation.
    /// Leases with nothing left to copy are dropped from the scan as they are met.
    pub(super) fn late_copies(&mut self, now: Now, worker: &str) -> Option<(LeaseId, u32, Vec<u32>)> {
        let w = self.workers.get(worker)?;
        if w.probation || w.leases.len() >= self.settings.max_leases_per_worker {
            return None;
        }
        let per = self.run_speed().unwrap_or(0.0);
        let n_items = self.open_work().0;
        let (mut exhausted, mut found, mut looked_at) = (Vec::new(), None, 0);
        for &(issued, id) in &self.copyable {
            if now.saturating_sub(issued) < self.settings.speculate_after || looked_at == 64 {
                break;
            }
            let Some(lease) = self.leases.get(&id) else {
                exhausted.push((issued, id));
                continue;
            };
            let Some(g) = self.generations.iter().find(|g| g.number == lease.generation) else {
                exhausted.push((issued, id));
                continue;
            };
            let late: Vec<u32> = lease
                .items
                .iter()
                .copied()
                .filter(|&i| !g.recorded[i as usize] && g.holders[i as usize] == 1 && g.deaths[i as usize] == 0)
                .collect();
            if late.is_empty() {
                exhausted.push((issued, id));
                continue;
            }
            looked_at += 1;
            let expected = saturating_duration(3.0 * per * lease.items.len() as f64, self.settings.max_deadline);
            if &*lease.worker == worker || now.saturating_sub(issued) < expected {
                continue;
            }
            let size = self.lease_size(w, late.len(), n_items);
            found = Some((id, lease.generation, late.into_iter().take(size).collect()));
            break;
        }
        for key in exhausted {
            self.copyable.remove(&key);
        }
        found
    }
}

/// Up to `size` candidates from the front of a generation's queue, skipping what was recorded or
/// leased since it was queued, and, within a few, for the first `hold` after they were queued:
/// what the `excluded` worker lost last; unless `deaths_allowed`, candidates whose lease died
/// with a worker (so that these rules and a worker's own vote, which always excludes it, cannot
/// together keep a candidate from everyone for longer).
fn take_from(
    g: &mut Generation,
    now: Now,
    hold: Duration,
    size: usize,
    excluded: Option<u64>,
    deaths_allowed: bool,
    worker: &str,
) -> Vec<u32> {
    let mut picked = Vec::with_capacity(size.min(g.pending.len()));
    let mut skipped = Vec::new();
    while let Some(&i) = g.pending.front() {
        let k = i as usize;
        if g.recorded[k] || g.holders[k] > 0 {
            g.pending.pop_front();
            g.in_pending[k] = false;
            continue;
        }
        if picked.len() == size {
            break;
        }
        let fresh = now.saturating_sub(g.queued_at[k]) < hold;
        let refused = (excluded.is_some() && g.lost_by[k] == excluded && fresh)
            || (g.deaths[k] > 0 && !deaths_allowed && fresh)
            // A worker does not vote twice on one candidate.
            || g.votes.get(&i).is_some_and(|v| v.has(worker));
        if refused {
            if skipped.len() >= 64 {
                break;
            }
            skipped.push(g.pending.pop_front().expect("front"));
            continue;
        }
        // A candidate whose lease died with its worker goes out alone: if it kills workers,
        // it kills no other candidate's lease.
        if g.deaths[k] > 0 {
            if picked.is_empty() {
                picked.push(i);
                g.pending.pop_front();
                g.in_pending[k] = false;
            }
            break;
        }
        picked.push(i);
        g.pending.pop_front();
        g.in_pending[k] = false;
    }
    for i in skipped.into_iter().rev() {
        g.pending.push_front(i);
    }
    picked
}
