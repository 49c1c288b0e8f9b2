//! Answering pulls: a pull's results are taken in, then it gets a lease, is held, or is told to
//! wait or stop; the tick serves held pulls, expires deadlines and runs the watchdog.

use super::*;

impl Dispatcher {
    pub(super) fn on_pull(
        &mut self,
        now: Now,
        pull: PullId,
        message: Result<Message, DecodeError>,
        out: &mut Vec<Action>,
    ) {
        let request = match message {
            Ok(Message::Pull(r)) => r,
            Ok(other) => {
                self.refused(now, "unexpected", 1, || format!("a {} message on the pull key", other.kind()));
                out.push(Action::Refuse { pull, reason: "bad request: expected a pull".into() });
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
                out.push(Action::Refuse { pull, reason });
                return;
            }
        };
        if request.problem_digest != self.digest {
            self.refused(now, "digest", 1, || "a worker evaluates another problem".into());
            out.push(Action::Refuse { pull, reason: "refused: the worker's problem differs from this run's".into() });
            return;
        }
        if !protocol::valid_worker_name(&request.worker) {
            let shown = protocol::printable(&request.worker, 64);
            self.refused(now, "bad-name", 1, || format!("worker name `{shown}`"));
            out.push(Action::Refuse {
                pull,
                reason: format!(
                    "bad request: a worker name is 1 to {} bytes of [A-Za-z0-9._-]",
                    limits::MAX_NAME_BYTES
                ),
            });
            return;
        }
        if !protocol::name_certifies(&request.worker, request.key) {
            let name = request.worker.clone();
            self.refused(now, "not-name-holder", 1, || format!("a pull under the name {name} without its key"));
            out.push(Action::Refuse {
                pull,
                reason: "bad request: the pull's key is not the one its name certifies".into(),
            });
            return;
        }
        let claimed = request.seconds_per_candidate;
        if claimed.is_nan() || claimed < 0.0 {
            let name = request.worker.clone();
            self.refused(now, "bad-number", 1, || format!("worker {name} claims {claimed} s per candidate"));
            out.push(Action::Refuse { pull, reason: "bad request: seconds_per_candidate must be >= 0".into() });
            return;
        }
        let PullRequest { worker, threads, results, .. } = request;
        let worker: Box<str> = worker.into();
        let threads = threads.clamp(1, limits::MAX_THREADS);
        let claimed = (claimed > 0.0).then(|| claimed.clamp(1e-9, limits::MAX_SECONDS_PER_CANDIDATE));
        let requeued_before = self.counters.requeued_returned_without;
        let acked = results.map(|batch| self.take_results(now, &worker, batch));
        // Candidates this worker just handed back without results go first to pulls that were
        // already waiting.
        if self.counters.requeued_returned_without > requeued_before {
            self.serve_held(now, out);
        }
        let held = HeldPull { pull, worker: worker.clone(), threads, claimed, acked, since: now };
        if self.finished_at.is_some() {
            if let Some(w) = self.workers.get_mut(&worker) {
                w.owed_done = false;
            }
            out.push(Action::Reply { pull, message: Message::Done(DoneReply { acked }) });
            return;
        }
        let Some(w) = self.workers.get_mut(&worker) else {
            // No token known: it may be on its way, or forgotten; hold the pull a moment (within a
            // bound) and ask the bus, once per name at a time.
            if self.tokenless.len() < self.settings.max_tokenless_pulls {
                if !self.tokenless.values().any(|h| h.worker == worker) {
                    out.push(Action::CheckToken { name: worker.to_string() });
                }
                self.tokenless.insert((now, pull), held);
            } else {
                self.refused(now, "no-token", 1, || format!("worker {worker} pulled without a liveliness token"));
                out.push(Action::Reply { pull, message: Message::Wait(WaitReply { acked, retry_after_ms: 250 }) });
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
        let previous = w.last_pull.replace(now);
        let replaced = w.held.take();
        if let Some(t) = previous {
            self.activity.remove(&(t, worker.clone()));
        }
        self.activity.insert((now, worker.clone()));
        // One held pull per worker: an older one is answered now.
        if let Some(key) = replaced
            && let Some(old) = self.held.remove(&key)
        {
            out.push(Action::Reply {
                pull: old.pull,
                message: Message::Wait(WaitReply { acked: old.acked, retry_after_ms: 0 }),
            });
        }
        self.answer_or_hold(now, held, out);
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
            out.push(Action::Reply {
                pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 0 }),
            });
        }
        while let Some((&(since, pull), _)) = self.tokenless.first_key_value() {
            if now.saturating_sub(since) < hold {
                break;
            }
            let held = self.tokenless.remove(&(since, pull)).expect("first key");
            let name = held.worker.clone();
            self.refused(now, "no-token", 1, || format!("worker {name} pulled without a liveliness token"));
            out.push(Action::Reply {
                pull,
                message: Message::Wait(WaitReply { acked: held.acked, retry_after_ms: 250 }),
            });
        }
        self.serve_held(now, out);
        // Workers that stopped pulling no longer count towards fair shares.
        let window = self.settings.activity_window;
        while let Some((t, _)) = self.activity.first() {
            if now.saturating_sub(*t) <= window {
                break;
            }
            self.activity.pop_first();
        }
        self.summarise_workers(now);
        let left = self.open_work().1;
        if left > 0
            && self.workers.is_empty()
            && self.last_idle_log.is_none_or(|t| now.saturating_sub(t) >= Duration::from_secs(10))
        {
            let run = &self.run;
            self.out_log.push(LogLine {
                level: Level::Info,
                text: format!("run {run}: waiting for workers: none connected, {left} candidates to evaluate"),
            });
            self.last_idle_log = Some(now);
        }
        self.log.flush(now, &mut self.out_log);
    }

    /// Answers held pulls while there is work to hand out.
    pub(super) fn serve_held(&mut self, now: Now, out: &mut Vec<Action>) {
        // Work is queued, or a late lease could be copied.
        let has_work = |d: &Self| {
            d.finished_at.is_none()
                && d.generations.iter().any(|g| !g.is_complete())
                && (d.generations.iter().any(|g| !g.is_complete() && !g.pending.is_empty())
                    || d.copyable.first().is_some_and(|(t, _)| now.saturating_sub(*t) >= d.settings.speculate_after))
        };
        if !has_work(self) {
            return;
        }
        let keys: Vec<(Now, PullId)> = self.held.keys().copied().collect();
        for key in keys {
            if !has_work(self) {
                break;
            }
            let Some(held) = self.held.remove(&key) else { continue };
            if let Some(w) = self.workers.get_mut(&held.worker) {
                w.held = None;
            }
            self.answer_or_hold(now, held, out);
        }
    }

    /// Answers a pull with a lease if there is work for this worker, else holds it.
    pub(super) fn answer_or_hold(&mut self, now: Now, pull: HeldPull, out: &mut Vec<Action>) {
        if let Some(lease) = self.make_lease(now, &pull.worker, pull.acked) {
            out.push(Action::Reply { pull: pull.pull, message: Message::Lease(lease) });
            return;
        }
        let key = (pull.since, pull.pull);
        if let Some(w) = self.workers.get_mut(&pull.worker) {
            w.held = Some(key);
            self.held.insert(key, pull);
        } else {
            out.push(Action::Reply {
                pull: pull.pull,
                message: Message::Wait(WaitReply { acked: pull.acked, retry_after_ms: 0 }),
            });
        }
    }
}
