//! Serving one run: keep a pull out (it asks for work while fewer leases are at hand than the
//! round trip needs, and otherwise only says the worker is alive), hand each lease's results back
//! on a pull until a reply acknowledges them, evaluate leases one after the other, and decide
//! when the run is over for this worker.

use std::collections::{BTreeMap, VecDeque};

use common::log_limit::{Level, LogLine};
use protocol::{Answer, LeaseId, Pull, Reply, ResultBatch, ResultItem, WorkItem};

use crate::deliveries::{Deliveries, Prefetch};
use crate::{Action, Identity, NoAnswer, Now, ProblemInfo, ServingSettings, check_lease};

/// How serving a run ended.
pub(crate) enum End {
    /// The coordinator said so.
    Finished,
    /// The coordinator stopped answering (validly): the results not yet delivered.
    Lost(Vec<ResultBatch>),
    /// No work for long, while other runs could be served.
    Idle,
    /// Its turn is over: other runs may be served too.
    Rotate,
    /// It cannot be served: why.
    Refused(String),
}

/// Why the worker is winding down its part in the run: it asks for no more work, and ends once
/// what it has is done (and, but for a lost run, delivered).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Leaving {
    Rotate,
    Lost,
}

/// A pull out and not answered yet.
struct PullOut {
    sent: Now,
    /// The lease whose results it carries.
    carried: Option<LeaseId>,
    wants_work: bool,
}

/// Leases remembered to refuse a second copy of one (a coordinator's bug or a hostile one).
pub(crate) const RECENT_LEASES: usize = 16;

pub(crate) struct Run {
    id: String,
    me: String,
    threads: u32,
    problem: ProblemInfo,
    joined_at: Now,
    deliveries: Deliveries,
    queued: VecDeque<(LeaseId, Vec<WorkItem>)>,
    evaluating: Option<LeaseId>,
    /// Pulls out, by counter.
    pulls: BTreeMap<u64, PullOut>,
    prefetch: Prefetch,
    /// No pull before this (a wait, or a backoff), unless results are ready.
    quiet_until: Now,
    backoff: std::time::Duration,
    /// The last valid answer (or the join).
    last_valid: Now,
    checking: bool,
    token_gone: bool,
    last_lease: Now,
    n_leases: u64,
    n_evaluated: u64,
    /// Thread-seconds spent evaluating, over the run.
    busy_seconds: f64,
    leaving: Option<Leaving>,
    ended: Option<End>,
    /// Lines to log about what happened (taken by the policy after each event).
    pub(crate) notes: Vec<LogLine>,
}

impl Run {
    pub(crate) fn new(
        id: String,
        problem: ProblemInfo,
        kept: Vec<ResultBatch>,
        me: &Identity,
        now: Now,
        s: &ServingSettings,
    ) -> Self {
        Self {
            id,
            me: me.name.clone(),
            threads: me.threads.max(1),
            problem,
            joined_at: now,
            deliveries: Deliveries::new(kept, s.max_unacked),
            queued: VecDeque::new(),
            evaluating: None,
            pulls: BTreeMap::new(),
            prefetch: Prefetch::new(s.max_leases_at_hand),
            quiet_until: now,
            backoff: s.backoff_min,
            last_valid: now,
            checking: false,
            token_gone: false,
            last_lease: now,
            n_leases: 0,
            n_evaluated: 0,
            busy_seconds: 0.0,
            leaving: None,
            ended: None,
            notes: Vec::new(),
        }
    }

    pub(crate) fn id(&self) -> &str {
        &self.id
    }

    fn at_hand(&self) -> usize {
        self.queued.len() + usize::from(self.evaluating.is_some())
    }

    /// Pulls out, leases at hand, batches unacknowledged, and whether the run is being left as
    /// lost (no pull goes out then: the worker only waits for its evaluation to end).
    pub(crate) fn footprint(&self) -> (usize, usize, usize, bool) {
        (self.pulls.len(), self.at_hand(), self.deliveries.len(), self.leaving == Some(Leaving::Lost))
    }

    /// Does what is due now; `Some` when the run is over for this worker.
    pub(crate) fn step(
        &mut self,
        now: Now,
        s: &ServingSettings,
        counter: &mut u64,
        slot: &mut Option<LeaseId>,
        others_known: bool,
        out: &mut Vec<Action>,
    ) -> Option<End> {
        if let Some(end) = self.ended.take() {
            return Some(end);
        }
        // A coordinator that stops answering validly: its token may say it is gone, or someone
        // may keep a copy of it declared; either way the run is lost after `lost_after`.
        let silent = now.saturating_sub(self.last_valid);
        // (A turn that ends waiting for acknowledgements ends this way too when none comes.)
        if self.leaving != Some(Leaving::Lost)
            && (silent >= s.lost_after || (self.token_gone && silent >= s.check_coordinator_after))
        {
            self.leaving = Some(Leaving::Lost);
        }
        if silent >= s.check_coordinator_after && !self.checking && !self.token_gone {
            self.checking = true;
            out.push(Action::CheckCoordinator(self.id.clone()));
        }
        let idle = self.at_hand() == 0 && self.deliveries.is_empty();
        if idle && others_known && now.saturating_sub(self.last_lease) >= s.idle_before_leaving {
            return Some(End::Idle);
        }
        if self.leaving.is_none() && others_known && now.saturating_sub(self.joined_at) >= s.run_slice {
            self.leaving = Some(Leaving::Rotate);
        }
        match self.leaving {
            Some(Leaving::Lost) if self.evaluating.is_none() => {
                let mut batches = std::mem::replace(&mut self.deliveries, Deliveries::new(vec![], 1)).into_batches();
                batches.drain(..batches.len().saturating_sub(s.max_unacked));
                return Some(End::Lost(batches));
            }
            Some(Leaving::Rotate) if idle => return Some(End::Rotate),
            _ => {}
        }
        if self.evaluating.is_none()
            && slot.is_none()
            && self.leaving != Some(Leaving::Lost)
            && let Some((lease, items)) = self.queued.pop_front()
        {
            self.evaluating = Some(lease);
            *slot = Some(lease);
            out.push(Action::Evaluate { lease, items });
        }
        if self.leaving == Some(Leaving::Lost) {
            return None;
        }
        self.pull(now, s, counter, out);
        None
    }

    /// Sends the pulls due now: results that are ready (at most `max_pulls_out` out), one asking
    /// for work while fewer leases are at hand than the round trip needs, or a heartbeat when none
    /// is out.
    fn pull(&mut self, now: Now, s: &ServingSettings, counter: &mut u64, out: &mut Vec<Action>) {
        let want_work = self.leaving.is_none() && self.at_hand() < self.prefetch.depth();
        let quiet = now < self.quiet_until;
        loop {
            let wanting_out = self.pulls.values().any(|p| p.wants_work);
            let room = self.pulls.len() < s.max_pulls_out;
            let deliver = self.deliveries.waiting() && room && (self.deliveries.is_fresh() || !quiet);
            let ask = want_work && !wanting_out && room && !quiet;
            let heartbeat = self.pulls.is_empty() && !quiet;
            if !(deliver || ask || heartbeat) {
                return;
            }
            let results = if deliver { self.deliveries.take_for_pull() } else { None };
            let wants_work = want_work && !wanting_out;
            *counter += 1;
            let carried = results.as_ref().map(|b| b.lease);
            self.pulls.insert(*counter, PullOut { sent: now, carried, wants_work });
            out.push(Action::Pull(Pull {
                run: self.id.clone(),
                worker: self.me.clone(),
                counter: *counter,
                threads: self.threads,
                problem_digest: self.problem.digest,
                seconds_per_candidate: if self.n_evaluated == 0 {
                    0.0
                } else {
                    self.busy_seconds / self.n_evaluated as f64
                },
                wants_work,
                results,
            }));
        }
    }

    /// A pull's answer; `recent` holds the leases taken lately (by this worker, in any run).
    pub(crate) fn answered(
        &mut self,
        now: Now,
        pull: u64,
        answer: Result<Answer, NoAnswer>,
        s: &ServingSettings,
        recent: &mut VecDeque<LeaseId>,
    ) {
        // An answer to a pull not out (a second one, or one long given up) means nothing.
        let Some(sent) = self.pulls.remove(&pull) else { return };
        let answer = match answer {
            Ok(a) => a,
            Err(_) => {
                self.deliveries.pull_returned(sent.carried, None);
                self.quiet_until = self.quiet_until.max(now + self.backoff);
                self.backoff = (self.backoff * 2).min(s.backoff_max);
                return;
            }
        };
        self.deliveries.pull_returned(sent.carried, answer.acked);
        self.last_valid = now;
        self.token_gone = false;
        self.backoff = s.backoff_min;
        match answer.reply {
            Reply::Lease { lease, items } => {
                if let Err(e) = check_lease(&items, &self.problem.bounds) {
                    self.ended = Some(End::Refused(format!("the coordinator sent a lease out of bounds: {e}")));
                    return;
                }
                // A lease seen before, one beyond what may be at hand, or one it did not ask for
                // (a pull that only delivered, or a turn that is ending: a coordinator that
                // attaches work to every answer must not keep a worker from other runs) is not
                // taken; its candidates come back to the coordinator with its deadline.
                if recent.contains(&lease)
                    || self.at_hand() >= s.max_leases_at_hand
                    || !sent.wants_work
                    || self.leaving.is_some()
                {
                    return;
                }
                recent.push_back(lease);
                if recent.len() > RECENT_LEASES {
                    recent.pop_front();
                }
                self.prefetch.pull_answered_with_lease(now.saturating_sub(sent.sent).as_secs_f64());
                self.last_lease = now;
                self.n_leases += 1;
                let (run, n) = (&self.id, items.len());
                if self.n_leases == 1 {
                    self.notes
                        .push(LogLine { level: Level::Info, text: format!("run {run}: first lease, {n} candidates") });
                }
                self.notes.push(LogLine {
                    level: Level::Debug,
                    text: format!("run {run}: lease received: {lease}, {n} candidates"),
                });
                self.queued.push_back((lease, items));
            }
            Reply::Wait { retry_after_ms } => {
                let wait = std::time::Duration::from_millis(retry_after_ms as u64).min(s.longest_wait);
                self.quiet_until = self.quiet_until.max(now + wait);
            }
            Reply::Done => {
                let (run, leases, evaluated) = (&self.id, self.n_leases, self.n_evaluated);
                self.notes.push(LogLine {
                    level: Level::Info,
                    text: format!("run {run} over: {leases} leases, {evaluated} candidates evaluated"),
                });
                self.ended = Some(End::Finished);
            }
            Reply::Refused(refusal) => {
                if refusal.is_permanent() {
                    self.ended = Some(End::Refused(format!("the coordinator refused it: {refusal}")));
                } else {
                    self.quiet_until = self.quiet_until.max(now + self.backoff);
                    self.backoff = (self.backoff * 2).min(s.backoff_max);
                }
            }
        }
    }

    pub(crate) fn evaluated(&mut self, lease: LeaseId, results: Vec<ResultItem>, seconds: f64) {
        if self.evaluating != Some(lease) {
            return;
        }
        self.evaluating = None;
        let n = results.len();
        let seconds = if seconds.is_finite() { seconds.max(0.0) } else { 0.0 };
        self.prefetch.lease_evaluated(seconds);
        // Thread-seconds per candidate over the whole run: the small first leases, whose time is
        // mostly overhead, weigh as little as their few candidates.
        self.busy_seconds += seconds * (self.threads as usize).min(n) as f64;
        self.n_evaluated += n as u64;
        self.deliveries.push(ResultBatch { lease, items: results });
    }

    pub(crate) fn checked(&mut self, _now: Now, alive: bool) {
        self.checking = false;
        self.token_gone = !alive;
    }

    /// When something is next due without an event.
    pub(crate) fn next_deadline(&self, now: Now, s: &ServingSettings) -> Now {
        let mut at = vec![
            self.last_valid + s.check_coordinator_after,
            self.last_valid + s.lost_after,
            self.joined_at + s.run_slice,
            self.last_lease + s.idle_before_leaving,
        ];
        if self.quiet_until > now {
            at.push(self.quiet_until);
        }
        at.into_iter().filter(|t| *t > now).min().unwrap_or(now + s.look_every)
    }
}
