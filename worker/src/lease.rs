//! Serving one run: pull leases (delivering the last one's results with a pull), check them,
//! evaluate each on all threads while the next is on its way (prefetch, as deep as the round
//! trip needs), until the run is over, the coordinator is lost, or there is no work.

use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tokio::task::JoinSet;

use tracing::info;
use zenoh::query::ConsolidationMode;

use common::problems::Problem;
use protocol::{self, LeaseId, LeaseReply, Message, PullRequest, ResultBatch, ResultItem, WorkItem, keys, limits};

use crate::runs::{RunError, Served, coordinator_alive, other_runs, version_refusal};
use crate::{Shutdown, Warnings, WorkerOptions, session};

pub(crate) enum RunEnd {
    Finished,
    Shutdown,
    /// No lease for a long while, and other runs are on the bus.
    NoWork,
    /// The coordinator went away; the results not yet delivered, oldest first.
    Lost(Vec<ResultBatch>),
}

/// A lease must fit the problem: 1 to [`limits::MAX_LEASE_ITEMS`] candidates of the right length,
/// every variable finite and within its bounds.
pub(crate) fn check_lease(items: &[WorkItem], bounds: &[(f64, f64)]) -> Result<(), String> {
    if items.is_empty() || items.len() > limits::MAX_LEASE_ITEMS {
        return Err(format!("a lease of {} candidates (1 to {} expected)", items.len(), limits::MAX_LEASE_ITEMS));
    }
    for item in items {
        if item.x.len() != bounds.len() {
            return Err(format!("a candidate of {} variables, the problem has {}", item.x.len(), bounds.len()));
        }
        for (i, (&v, &(lo, hi))) in item.x.iter().zip(bounds).enumerate() {
            if !(v.is_finite() && lo <= v && v <= hi) {
                return Err(format!("variable {i} of a candidate is {v}, outside [{lo}, {hi}]"));
            }
        }
    }
    Ok(())
}

/// Evaluates a lease on `threads` threads with the engine `--direct` uses; results in lease order.
pub(crate) async fn evaluate(problem: &Arc<dyn Problem>, items: Vec<WorkItem>, threads: usize) -> Vec<ResultItem> {
    let problem = Arc::clone(problem);
    tokio::task::spawn_blocking(move || {
        let xs: Vec<Vec<f64>> = items.iter().map(|w| w.x.clone()).collect();
        let evaluations = common::parallel::evaluate_in_parallel(problem.as_ref(), &xs, threads);
        items
            .iter()
            .zip(evaluations)
            .map(|(w, evaluation)| ResultItem {
                generation: w.generation,
                index: w.index,
                evaluation: evaluation.map_err(protocol::bounded_reason),
            })
            .collect()
    })
    .await
    .expect("the evaluation task does not panic")
}

/// Who this worker is on the bus.
pub(crate) struct Me<'a> {
    pub(crate) name: &'a str,
    /// The secret `name` certifies.
    pub(crate) key: u128,
    pub(crate) threads: usize,
}

/// How long a worker waits without a lease before it tries other runs on the bus.
pub(crate) const IDLE_BEFORE_LOOKING_ELSEWHERE: Duration = Duration::from_secs(30);

/// A coordinator's `retry_after_ms` is capped at this (a fake one could say 49 days).
pub(crate) const LONGEST_WAIT: Duration = Duration::from_secs(2);

/// How many leases a worker keeps at hand (the one it evaluates and those queued behind it):
/// enough that the next lease arrives before the current one is done, so the worker never waits
/// a round trip for work. Measured: the quickest pull answered with a lease (a round trip from
/// above) and the last lease's evaluation time.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Prefetch {
    quickest_pull: Option<f64>,
    last_compute: Option<f64>,
}

/// Leases held at once, at most (the coordinator allows a worker four).
pub(crate) const MAX_LEASES_AT_HAND: usize = 3;

impl Prefetch {
    pub(crate) fn pull_answered_with_lease(&mut self, seconds: f64) {
        self.quickest_pull = Some(self.quickest_pull.map_or(seconds, |q| q.min(seconds)));
    }

    pub(crate) fn lease_evaluated(&mut self, seconds: f64) {
        self.last_compute = Some(seconds);
    }

    /// One lease evaluating, and as many queued as its round trip takes evaluation times
    /// (at least one, so the next pull overlaps the evaluation).
    pub(crate) fn depth(&self) -> usize {
        match (self.quickest_pull, self.last_compute) {
            (Some(rtt), Some(compute)) if compute > 0.0 => {
                // Bounded before the conversion (a tiny compute time makes the ratio huge).
                let ahead = (rtt / compute).ceil().min(MAX_LEASES_AT_HAND as f64);
                (1 + ahead as usize).clamp(2, MAX_LEASES_AT_HAND)
            }
            _ => 2,
        }
    }
}

/// Every result not yet acknowledged, the lease being evaluated included (it is waited for: a
/// coordinator that comes back takes its results).
async fn undelivered(
    deliveries: Deliveries,
    evaluating: Option<tokio::task::JoinHandle<(LeaseId, Vec<ResultItem>, f64)>>,
) -> Vec<ResultBatch> {
    let mut batches = deliveries.into_batches();
    if let Some(task) = evaluating
        && let Ok((lease, items, _)) = task.await
    {
        batches.push(ResultBatch { lease, items });
    }
    batches.drain(..batches.len().saturating_sub(MAX_UNACKED));
    batches
}

/// What comes back from one pull task: its answer, or why there is none, and how long it took.
struct PullDone {
    sent: Instant,
    /// The lease whose results it carried.
    carried: Option<LeaseId>,
    answer: Result<Result<Message, protocol::DecodeError>, RunError>,
    warning: Option<(&'static str, String)>,
}

/// Results not yet acknowledged, oldest first (kept within a bound: an older batch dropped has
/// had its candidates re-leased by then).
const MAX_UNACKED: usize = 4;

/// A batch of results to deliver, and whether a pull out now carries it.
struct Unacked {
    batch: ResultBatch,
    carried: bool,
}

/// The results a worker has to hand in: each batch rides on one pull at a time until a reply
/// acknowledges it (pure: the serve loop does the pulling).
#[derive(Default)]
pub(crate) struct Deliveries {
    unacked: VecDeque<Unacked>,
    /// A batch came in since the last pull: it goes out now, even while pulls are held back.
    fresh: bool,
}

impl Deliveries {
    pub(crate) fn new(carried_over: Vec<ResultBatch>) -> Self {
        let fresh = !carried_over.is_empty();
        Self { unacked: carried_over.into_iter().map(|batch| Unacked { batch, carried: false }).collect(), fresh }
    }

    /// A lease's results, ready to go.
    pub(crate) fn push(&mut self, batch: ResultBatch) {
        self.unacked.push_back(Unacked { batch, carried: false });
        while self.unacked.len() > MAX_UNACKED {
            self.unacked.pop_front();
        }
        self.fresh = true;
    }

    /// Some batch is waiting for a pull to carry it.
    pub(crate) fn waiting(&self) -> bool {
        self.unacked.iter().any(|u| !u.carried)
    }

    pub(crate) fn is_fresh(&self) -> bool {
        self.fresh
    }

    /// The oldest batch no pull carries, now carried by the pull about to go.
    pub(crate) fn take_for_pull(&mut self) -> Option<ResultBatch> {
        self.fresh = false;
        let u = self.unacked.iter_mut().find(|u| !u.carried)?;
        u.carried = true;
        Some(u.batch.clone())
    }

    /// A pull came back: what it carried may ride again, unless its reply acknowledged it.
    pub(crate) fn pull_returned(&mut self, carried: Option<LeaseId>, acked: Option<LeaseId>) {
        if let Some(u) = self.unacked.iter_mut().find(|u| Some(u.batch.lease) == carried) {
            u.carried = false;
        }
        if let Some(acked) = acked {
            self.unacked.retain(|u| u.batch.lease != acked);
        }
    }

    /// A pull task failed, carrying something unknown: every batch may ride again (a result
    /// handed in twice is counted, never recorded twice).
    pub(crate) fn pull_failed(&mut self) {
        self.unacked.iter_mut().for_each(|u| u.carried = false);
    }

    pub(crate) fn is_empty(&self) -> bool {
        self.unacked.is_empty()
    }

    pub(crate) fn into_batches(self) -> Vec<ResultBatch> {
        self.unacked.into_iter().map(|u| u.batch).collect()
    }
}

#[allow(clippy::too_many_arguments)]
pub(crate) async fn serve_run(
    session: &zenoh::Session,
    run: &str,
    served: Served,
    me: &Me<'_>,
    options: &WorkerOptions,
    carry: Vec<ResultBatch>,
    warnings: &mut Warnings,
    mut shutdown: Shutdown<'_>,
) -> Result<RunEnd, RunError> {
    let (wid, threads) = (me.name, me.threads);
    let Served { problem, digest, bounds } = served;
    let _token = session
        .liveliness()
        .declare_token(keys::worker(run, wid))
        .await
        .map_err(|e| RunError::Fatal(anyhow::anyhow!("{e}")))?;
    info!(run = %run, problem = %problem.id(), "serving run");
    let mut seconds_per_candidate = 0.0f64;
    let (mut n_leases, mut n_evaluated, mut busy_seconds) = (0u64, 0u64, 0.0f64);
    let mut silent_since: Option<Instant> = None;
    let mut backoff = Duration::from_millis(50);
    let (mut last_lease, mut last_check) = (Instant::now(), Instant::now());
    let mut deliveries = Deliveries::new(carry);
    let mut queued: VecDeque<LeaseReply> = VecDeque::new();
    let mut evaluating: Option<tokio::task::JoinHandle<(LeaseId, Vec<ResultItem>, f64)>> = None;
    let mut pulls: JoinSet<PullDone> = JoinSet::new();
    // No pull before this (a `Wait`, or a backoff after no answer), unless results are ready.
    let mut quiet_until = Instant::now();
    let mut prefetch = Prefetch::default();
    loop {
        if evaluating.is_none()
            && let Some(lease) = queued.pop_front()
        {
            let (problem, id) = (Arc::clone(&problem), lease.lease);
            evaluating = Some(tokio::spawn(async move {
                let start = Instant::now();
                let items = evaluate(&problem, lease.items, threads).await;
                (id, items, start.elapsed().as_secs_f64())
            }));
        }
        // Pull now with results that are ready (whatever else is out: a newer pull answers an
        // older one held at the coordinator), or for more work while fewer leases are at hand
        // than the round trip needs. Each batch rides on one pull at a time.
        let at_hand = queued.len() + usize::from(evaluating.is_some());
        let may_pull = Instant::now() >= quiet_until;
        let deliver = deliveries.waiting() && pulls.len() < 2 && (deliveries.is_fresh() || may_pull);
        let want_work = at_hand < prefetch.depth() && pulls.is_empty() && may_pull;
        if deliver || want_work {
            let results = deliveries.take_for_pull();
            let carried = results.as_ref().map(|b| b.lease);
            let request = PullRequest {
                worker: wid.to_string(),
                key: me.key,
                threads: threads as u32,
                problem_digest: digest,
                seconds_per_candidate,
                results,
            };
            let (session, run, timeout) = (session.clone(), run.to_string(), options.pull_timeout);
            pulls.spawn(async move {
                let sent = Instant::now();
                let (answer, warning) = pull(&session, &run, request, timeout).await;
                PullDone { sent, carried, answer, warning }
            });
        }
        // Wake when the next pull is allowed, if one is wanted and none stops it.
        let at_hand = queued.len() + usize::from(evaluating.is_some());
        let wanted = (deliveries.waiting() && pulls.len() < 2) || (pulls.is_empty() && at_hand < prefetch.depth());
        let wake =
            if wanted { quiet_until.saturating_duration_since(Instant::now()) } else { Duration::from_secs(3600) };
        tokio::select! {
            _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
            done = async { evaluating.as_mut().expect("guarded").await }, if evaluating.is_some() => {
                evaluating = None;
                let (lease, items, seconds) =
                    done.map_err(|e| RunError::Fatal(anyhow::anyhow!("the evaluation task failed: {e}")))?;
                let n = items.len();
                prefetch.lease_evaluated(seconds);
                // Thread-seconds per candidate over the whole run: the small first leases, whose
                // time is mostly overhead, weigh as little as their few candidates.
                busy_seconds += seconds * threads.min(n) as f64;
                n_evaluated += n as u64;
                seconds_per_candidate = busy_seconds / n_evaluated.max(1) as f64;
                deliveries.push(ResultBatch { lease, items });
            }
            Some(joined) = pulls.join_next(), if !pulls.is_empty() => {
                let Ok(PullDone { sent, carried, answer, warning }) = joined else {
                    deliveries.pull_failed();
                    continue;
                };
                if let Some((reason, text)) = warning {
                    warnings.warn(run, reason, || text);
                }
                let message = match answer? {
                    Ok(m) => {
                        silent_since = None;
                        backoff = Duration::from_millis(50);
                        m
                    }
                    Err(protocol::DecodeError::Version { got }) => return Err(version_refusal(got)),
                    Err(_) => {
                        // No answer: the coordinator is gone, restarting, or the router is. Keep the
                        // results and ask again, unless the coordinator's token stays gone.
                        deliveries.pull_returned(carried, None);
                        let since = *silent_since.get_or_insert_with(Instant::now);
                        if since.elapsed() > Duration::from_secs(3) && !coordinator_alive(session, run).await {
                            return Ok(RunEnd::Lost(undelivered(deliveries, evaluating).await));
                        }
                        quiet_until = Instant::now() + backoff;
                        backoff = (backoff * 2).min(Duration::from_secs(1));
                        continue;
                    }
                };
                let acked = match &message {
                    Message::Lease(l) => l.acked,
                    Message::Wait(w) => w.acked,
                    Message::Done(d) => d.acked,
                    _ => unreachable!("only these pass the filter in `pull`"),
                };
                deliveries.pull_returned(carried, acked);
                match message {
                    Message::Lease(lease) => {
                        prefetch.pull_answered_with_lease(sent.elapsed().as_secs_f64());
                        last_lease = Instant::now();
                        check_lease(&lease.items, &bounds).map_err(|e| {
                            RunError::Refused(format!("the coordinator sent a lease out of bounds: {e}"))
                        })?;
                        if n_leases == 0 {
                            info!(run = %run, candidates = lease.items.len(), "first lease");
                        }
                        tracing::debug!(run = %run, lease = %lease.lease, candidates = lease.items.len(), "lease received");
                        n_leases += 1;
                        queued.push_back(lease);
                    }
                    Message::Wait(w) => {
                        // Waiting is not serving: now and then, check that the run is still there,
                        // and after long without work, whether another run has some.
                        let idle = queued.is_empty() && evaluating.is_none();
                        if idle && last_check.elapsed() > Duration::from_secs(10) {
                            last_check = Instant::now();
                            if !coordinator_alive(session, run).await {
                                return Ok(RunEnd::Lost(undelivered(deliveries, evaluating).await));
                            }
                            if last_lease.elapsed() > IDLE_BEFORE_LOOKING_ELSEWHERE
                                && deliveries.is_empty()
                                && options.run.is_none()
                                && other_runs(session, run).await
                            {
                                return Ok(RunEnd::NoWork);
                            }
                        }
                        quiet_until = Instant::now() + Duration::from_millis(w.retry_after_ms as u64).min(LONGEST_WAIT);
                    }
                    Message::Done(_) => {
                        info!(run = %run, leases = n_leases, evaluated = n_evaluated, "run over");
                        return Ok(RunEnd::Finished);
                    }
                    _ => unreachable!("filtered in `pull`"),
                }
            }
            _ = tokio::time::sleep(wake) => {}
        }
    }
}

/// Sends one pull and reads its answer: a lease, a wait or the end; `Err(DecodeError)` for no
/// usable answer (none, a failure, or another message), `Err(RunError)` when the coordinator
/// refused this worker; and a warning to log, if any.
async fn pull(
    session: &zenoh::Session,
    run: &str,
    request: PullRequest,
    timeout: Duration,
) -> (Result<Result<Message, protocol::DecodeError>, RunError>, Option<(&'static str, String)>) {
    let get = session
        .get(keys::pull(run))
        .payload(protocol::encode(&Message::Pull(request)))
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    let reply = async { get.await.ok()?.recv_async().await.ok() }.await;
    let mut warning = None;
    let message = match reply.as_ref().map(|r| r.result()) {
        Some(Ok(sample)) => protocol::decode(&session::payload_bytes(sample.payload())),
        Some(Err(e)) => {
            let text = String::from_utf8_lossy(&session::payload_bytes(e.payload())).to_string();
            if let Some(reason) = text.strip_prefix("refused: ") {
                let refusal = format!("the coordinator refused it: {}", protocol::printable(reason, 200));
                return (Err(RunError::Refused(refusal)), None);
            }
            if text != "Timeout" {
                warning = Some(("pull-failed", format!("pull failed: {}", protocol::printable(&text, 200))));
            }
            Err(protocol::DecodeError::Malformed(text))
        }
        None => Err(protocol::DecodeError::Malformed("no reply".into())),
    };
    // Only a lease, a wait or the end answer a pull; anything else counts as no answer.
    let message = message.and_then(|m| match m {
        Message::Lease(_) | Message::Wait(_) | Message::Done(_) => Ok(m),
        other => {
            let kind = other.kind();
            warning = Some(("unexpected", format!("a {kind} message answered a pull")));
            Err(protocol::DecodeError::Malformed(kind.into()))
        }
    });
    (Ok(message), warning)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(lease: u128) -> ResultBatch {
        ResultBatch { lease: LeaseId(lease), items: vec![] }
    }

    #[test]
    fn each_batch_rides_on_one_pull_at_a_time_until_a_reply_acknowledges_it() {
        let mut d = Deliveries::new(vec![]);
        assert!(!d.waiting() && !d.is_fresh() && d.take_for_pull().is_none());
        d.push(batch(1));
        d.push(batch(2));
        assert!(d.is_fresh());
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(1)), "oldest first");
        assert!(!d.is_fresh(), "a pull went");
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(2)), "the next pull carries the next batch");
        assert!(!d.waiting() && d.take_for_pull().is_none(), "nothing rides twice at once");
        d.pull_returned(Some(LeaseId(1)), Some(LeaseId(1)));
        assert!(!d.waiting(), "acknowledged: gone");
        d.pull_returned(Some(LeaseId(2)), None);
        assert_eq!(d.take_for_pull().map(|b| b.lease), Some(LeaseId(2)), "no answer: it rides again");
        d.pull_failed();
        assert!(d.waiting(), "a failed pull task frees what it carried");
        for lease in 3..10 {
            d.push(batch(lease));
        }
        let kept: Vec<u128> = d.into_batches().iter().map(|b| b.lease.0).collect();
        assert_eq!(kept, vec![6, 7, 8, 9], "bounded: the oldest give way");
    }

    #[test]
    fn a_worker_keeps_one_lease_queued_and_more_when_its_round_trip_outlasts_a_lease() {
        let mut p = Prefetch::default();
        assert_eq!(p.depth(), 2, "unmeasured: one evaluating, one on its way");
        p.pull_answered_with_lease(0.002);
        p.lease_evaluated(0.050);
        assert_eq!(p.depth(), 2, "a quick link: one queued is enough");
        p.lease_evaluated(0.020);
        p.pull_answered_with_lease(0.050);
        assert_eq!(p.depth(), 2, "the quickest pull counts: 2 ms against 20 ms");
        let mut slow = Prefetch::default();
        slow.pull_answered_with_lease(0.060);
        slow.lease_evaluated(0.025);
        assert_eq!(slow.depth(), MAX_LEASES_AT_HAND, "a 60 ms round trip against 25 ms leases");
        slow.lease_evaluated(0.0);
        assert_eq!(slow.depth(), 2, "a zero time tells nothing");
        slow.lease_evaluated(f64::MIN_POSITIVE);
        assert_eq!(slow.depth(), MAX_LEASES_AT_HAND, "bounded");
    }
}
