//! Answering pulls: a pull that counts (see `admission`) has its results taken in, then gets a
//! lease, is held, or is told to wait or stop; the tick serves held pulls, expires deadlines,
//! confirms departures and runs the watchdog.

use super::*;

use admission::Verdict;

impl Dispatcher {
    pub(super) fn on_pull(
        &mut self,
        now: Now,
        pull: PullId,
        message: Result<Message, DecodeError>,
        bytes: usize,
        out: &mut Vec<Action>,
    ) {
        let signed = match message {
            Ok(Message::Pull(s)) => s,
            Ok(other) => {
                self.refused(now, "unexpected", 1, || format!("a {} message on the pull key", other.kind()));
                out.push(Action::RefuseUnreadable { pull, reason: "bad request: expected a pull".into() });
                return;
            }
            Err(e) => {
                let kind = e.kind();
                self.refused(now, kind, 1, || e.to_string());
                let reason = match e {
                    DecodeError::Version { got } => format!(
                        "refused: this worker speaks protocol version {got}, the coordinator version {}",
                        protocol::PROTOCOL_VERSION
                    ),
                    other => format!("bad request: {other}"),
                };
                out.push(Action::RefuseUnreadable { pull, reason });
                return;
            }
        };
        // What it claims, read before anything is trusted: the name and counter to answer to.
        let claimed: Pull = match signed.peek() {
            Ok(p) => p,
            Err(e) => {
                self.refused(now, "malformed", 1, || e.to_string());
                out.push(Action::RefuseUnreadable { pull, reason: format!("bad request: {e}") });
                return;
            }
        };
        let request = match self.admit_pull(now, &signed, &claimed) {
            Ok(request) => request,
            Err(Verdict::Drop) => {
                self.counters.dropped_pulls += 1;
                out.push(Action::Drop { pull });
                return;
            }
            Err(Verdict::Refuse(refusal)) => {
                let name = protocol::printable(&claimed.worker, 64);
                self.refused(now, refusal.kind(), 1, || format!("a pull under the name {name}: {refusal}"));
                let worker = if protocol::valid_worker_name(&claimed.worker) { claimed.worker.as_str() } else { "" };
                out.push(Action::Reply {
                    pull,
                    answer: self.answer(worker, claimed.counter, None, Reply::Refused(refusal)),
                });
                return;
            }
        };
        let (worker, counter) = (request.worker.clone(), request.counter);
        if request.problem_digest != self.digest {
            self.refused(now, "digest", 1, || "a worker evaluates another problem".into());
            let answer = self.answer(&worker, counter, None, Reply::Refused(Refusal::ProblemDiffers));
            out.push(Action::Reply { pull, answer });
            return;
        }
        let claimed_time = request.seconds_per_candidate;
        if claimed_time.is_nan() || claimed_time < 0.0 {
            self.refused(now, "bad-number", 1, || format!("worker {worker} claims {claimed_time} s per candidate"));
            let refusal = Refusal::BadRequest(protocol::BadRequest::BadNumber);
            out.push(Action::Reply { pull, answer: self.answer(&worker, counter, None, Reply::Refused(refusal)) });
            return;
        }
        let Pull { threads, results, wants_work, .. } = request;
        let worker: Box<str> = worker.into();
        let threads = threads.clamp(1, limits::MAX_THREADS);
        let claimed = (claimed_time > 0.0).then(|| claimed_time.clamp(1e-9, limits::MAX_SECONDS_PER_CANDIDATE));
        let requeued_before = self.counters.requeued_returned_without;
        let acked = results.map(|batch| self.take_results(now, &worker, batch));
        // Candidates this worker just handed back without results go first to pulls that were
        // already waiting.
        if self.counters.requeued_returned_without > requeued_before {
            self.serve_held(now, out);
        }
        let held =
            HeldPull { pull, worker: worker.clone(), threads, claimed, acked, since: now, counter, bytes, wants_work };
        if self.finished_at.is_some() {
            if let Some(w) = self.workers.get_mut(&worker) {
                w.owed_done = false;
            }
            out.push(Action::Reply { pull, answer: self.answer(&worker, counter, acked, Reply::Done) });
            return;
        }
        let Some(w) = self.workers.get_mut(&worker) else {
            // No token known: it may be on its way, or forgotten; hold the pull a moment (within a
            // bound) and ask the bus, once per name at a time.
            if self.tokenless.len() < self.settings.max_tokenless_pulls && self.may_hold(&held) {
                if !self.tokenless.values().any(|h| h.worker == worker) {
                    out.push(Action::CheckToken { name: worker.to_string() });
                }
                self.held_bytes += held.bytes;
                self.tokenless.insert((now, pull), held);
            } else {
                self.refused(now, "no-token", 1, || format!("worker {worker} pulled without a liveliness token"));
                let answer = self.answer(&worker, counter, acked, Reply::Wait { retry_after_ms: 250 });
                out.push(Action::Reply { pull, answer });
            }
            return;
        };
        w.threads = threads;
        w.owed_done = true;
        if w.record {
            self.last_record_pull = Some(now);
        }
        if claimed.is_some() {
            w.claimed = claimed;
        }
        // It pulls: a vanished token under its name was not its departure.
        let phantom = w.vanished_at.take().is_some();
        let previous = w.last_pull.replace(now);
        let replaced = w.held.take();
        if phantom {
            self.counters.phantom_departures += 1;
            let name = worker.clone();
            self.warn(now, "phantom-departure", || {
                format!(
                    "worker {name}'s token vanished, but it kept pulling: someone else withdrew a token of its name"
                )
            });
        }
        self.mark_active(&worker, previous, now);
        // One held pull per worker: an older one is answered now.
        if let Some(key) = replaced
            && let Some(old) = self.held.remove(&key)
        {
            self.release(&old, Reply::Wait { retry_after_ms: 0 }, out);
        }
        self.answer_or_hold(now, held, out);
    }

    /// Whether holding this pull stays within the bounds on what held pulls cost.
    pub(super) fn may_hold(&self, pull: &HeldPull) -> bool {
        pull.bytes <= self.settings.max_held_pull_bytes && self.held_bytes + pull.bytes <= self.settings.max_held_bytes
    }

    pub(super) fn on_tick(&mut self, now: Now, out: &mut Vec<Action>) {
        // Hung or cut-off workers: their leases' deadlines pass.
        while let Some(&(deadline, id)) = self.deadlines.first() {
            if deadline > now {
                break;
            }
            let worker = self.leases.get(&id).map(|l| l.worker.clone());
            let (_, items) = self.lose_lease(now, id, Loss::Deadline);
            if let Some(worker) = worker {
                if let Some(w) = self.workers.get_mut(&worker) {
                    w.probation = true;
                }
                let n = items.len();
                self.warn(now, "deadline", || {
                    format!("lease deadline passed (worker {worker}): re-queued {n} candidates")
                });
            }
        }
        self.confirm_departures(now, out);
        // Workers that vanished with the router and did not come back: their leases died with them.
        let grace = self.settings.mass_loss_grace;
        let judged: Vec<Box<str>> =
            self.suspects.iter().filter(|(_, (t, _))| now.saturating_sub(*t) > grace).map(|(w, _)| w.clone()).collect();
        for name in judged {
            let (_, items) = self.suspects.remove(&name).expect("listed above");
            for (generation, i) in items {
                if let Some(g) = open_generation(&mut self.generations, generation)
                    && !g.recorded[i as usize]
                {
                    g.deaths[i as usize] += 1;
                }
            }
        }
        self.settle_votes(now);
        self.watchdog(now, out);
        // Pulls held past `hold` are told to ask again (their worker may have given up on them);
        // then the rest get what was re-queued.
        let hold = self.settings.hold;
        while let Some((&(since, pull), _)) = self.held.first_key_value() {
            if now.saturating_sub(since) < hold {
                break;
            }
            let held = self.held.remove(&(since, pull)).expect("first key");
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.held = None;
            }
            self.release(&held, Reply::Wait { retry_after_ms: 0 }, out);
        }
        while let Some((&(since, pull), _)) = self.tokenless.first_key_value() {
            if now.saturating_sub(since) < hold {
                break;
            }
            let held = self.tokenless.remove(&(since, pull)).expect("first key");
            let name = held.worker.clone();
            self.refused(now, "no-token", 1, || format!("worker {name} pulled without a liveliness token"));
            self.release(&held, Reply::Wait { retry_after_ms: 250 }, out);
        }
        self.serve_held(now, out);
        // Workers that stopped pulling no longer count towards fair shares.
        let window = self.settings.activity_window;
        while let Some((t, _)) = self.activity.first() {
            if now.saturating_sub(*t) <= window {
                break;
            }
            if let Some((_, name)) = self.activity.pop_first()
                && self.workers.get(&name).is_some_and(|w| w.record)
            {
                self.proven_active -= 1;
            }
        }
        self.summarise_workers(now);
        let left = self.open_work().1;
        if left > 0
            && self.workers.is_empty()
            && self.last_idle_log.is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(10))
        {
            let run = &self.run;
            // Behind a router with access control, a coordinator whose owner the router does not
            // know has its keys dropped silently: the most likely cause of a long wait.
            let hint = if self.settings.client_of_router && now >= Duration::from_secs(10) {
                let owner = protocol::identity::owner_of(run).unwrap_or("?");
                format!(
                    " (if the router has access control, its configuration must give `{owner}` the keys suspension-opt/{owner}.*: see --owner)"
                )
            } else {
                String::new()
            };
            self.out_log.push(LogLine {
                level: Level::Info,
                text: format!("run {run}: waiting for workers: none connected, {left} candidates to evaluate{hint}"),
            });
            self.last_idle_log = Some(now);
        }
        self.log.flush(now, &mut self.out_log);
    }

    /// When the dispatcher next has something to do without an event: a held pull's `hold`
    /// ends, a lease's deadline, a departure to confirm, the watchdog, a vote's patience. The
    /// adapter sleeps until then (or an event), instead of ticking at a fixed rate.
    pub fn next_deadline(&self, now: Now) -> Option<Now> {
        let hold = self.settings.hold;
        let mut soonest: Option<Now> = None;
        let mut at = |t: Now| soonest = Some(soonest.map_or(t, |s: Now| s.min(t)));
        if let Some(((since, _), _)) = self.held.first_key_value() {
            at(since.saturating_add(hold));
        }
        if let Some(((since, _), _)) = self.tokenless.first_key_value() {
            at(since.saturating_add(hold));
        }
        if let Some((deadline, _)) = self.deadlines.first() {
            at(*deadline);
        }
        if !self.suspects.is_empty() {
            at(now.saturating_add(Duration::from_millis(500)));
        }
        if self.workers.values().any(|w| w.vanished_at.is_some() || !w.leases.is_empty()) {
            // Departures are confirmed and silence noticed within a tenth of `silence`.
            at(now.saturating_add(self.settings.silence / 10));
        }
        if self.generations.iter().any(|g| !g.votes.is_empty()) {
            at(now.saturating_add(self.settings.verify_patience / 10));
        }
        if self.generations.iter().any(|g| !g.is_complete()) {
            // The watchdog, log summaries, tail copies: coarse.
            at(now.saturating_add(Duration::from_millis(250)));
        }
        if self.finished_at.is_some() {
            at(now.saturating_add(Duration::from_millis(100)));
        }
        soonest
    }

    /// Answers held pulls while there is work to hand out.
    pub(super) fn serve_held(&mut self, now: Now, out: &mut Vec<Action>) {
        // Work is queued, or a late lease could be copied.
        let has_work = |d: &Self| {
            d.finished_at.is_none()
                && d.generations.iter().any(|g| !g.is_complete())
                && (d.generations.iter().any(|g| !g.is_complete() && !g.pending.is_empty())
                    || !d.unproven_leases.is_empty()
                    || d.copyable.first().is_some_and(|(t, _)| now.saturating_sub(*t) >= d.settings.speculate_after))
        };
        if !has_work(self) {
            return;
        }
        let keys: Vec<(Now, PullId)> = self.held.iter().filter(|(_, h)| h.wants_work).map(|(k, _)| *k).collect();
        for key in keys {
            if !has_work(self) {
                break;
            }
            let Some(held) = self.held.remove(&key) else { continue };
            self.held_bytes = self.held_bytes.saturating_sub(held.bytes);
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.held = None;
            }
            self.answer_or_hold(now, held, out);
        }
    }

    /// Answers a pull with a lease if it wants one and there is work for its worker; else holds it
    /// (a pull that waits for work, or only says the worker is alive) when holding stays within
    /// the bounds, and answers `Wait` when not. A pull that only hands in results is answered
    /// at once.
    pub(super) fn answer_or_hold(&mut self, now: Now, pull: HeldPull, out: &mut Vec<Action>) {
        if pull.wants_work
            && let Some((lease, items)) = self.make_lease(now, &pull.worker)
        {
            let answer = self.answer(&pull.worker, pull.counter, pull.acked, Reply::Lease { lease, items });
            out.push(Action::Reply { pull: pull.pull, answer });
            return;
        }
        let key = (pull.since, pull.pull);
        let delivery_only = !pull.wants_work && pull.acked.is_some();
        if !delivery_only
            && self.may_hold(&pull)
            && let Some(w) = self.workers.get_mut(&pull.worker)
        {
            w.held = Some(key);
            self.held_bytes += pull.bytes;
            self.held.insert(key, pull);
        } else {
            let answer = self.answer(&pull.worker, pull.counter, pull.acked, Reply::Wait { retry_after_ms: 0 });
            out.push(Action::Reply { pull: pull.pull, answer });
        }
    }
}
