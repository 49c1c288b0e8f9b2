//! Serving one run: pull a lease (delivering the last one's results with the pull), check it,
//! evaluate it on all threads, until the run is over, the coordinator is lost, or there is no work.

use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::info;
use zenoh::query::ConsolidationMode;

use common::problems::Problem;
use common::protocol::{self, Message, PullRequest, ResultBatch, ResultItem, WorkItem, keys, limits};

use crate::runs::{RunError, Served, coordinator_alive, other_runs, version_refusal};
use crate::{Shutdown, Warnings, WorkerOptions, session};

pub(crate) enum RunEnd {
    Finished,
    Shutdown,
    /// No lease for a long while, and other runs are on the bus.
    NoWork,
    /// The coordinator went away; the results not yet delivered, if any.
    Lost(Option<ResultBatch>),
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

#[allow(clippy::too_many_arguments)]
pub(crate) async fn serve_run(
    session: &zenoh::Session,
    run: &str,
    served: Served,
    me: &Me<'_>,
    options: &WorkerOptions,
    mut carry: Option<ResultBatch>,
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
    loop {
        let request = PullRequest {
            worker: wid.to_string(),
            key: me.key,
            threads: threads as u32,
            problem_digest: digest,
            seconds_per_candidate,
            results: carry.clone(),
        };
        let message = tokio::select! {
            _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
            message = pull(session, run, request, options.pull_timeout, warnings) => message?,
        };
        let message = match message {
            Ok(m) => {
                silent_since = None;
                backoff = Duration::from_millis(50);
                m
            }
            Err(protocol::DecodeError::Version { got }) => return Err(version_refusal(got)),
            Err(_) => {
                // No answer: the coordinator is gone, restarting, or the router is. Keep the results
                // and ask again, unless the coordinator's token stays gone.
                let since = *silent_since.get_or_insert_with(Instant::now);
                if since.elapsed() > Duration::from_secs(3) && !coordinator_alive(session, run).await {
                    return Ok(RunEnd::Lost(carry));
                }
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
                    _ = tokio::time::sleep(backoff) => {}
                }
                backoff = (backoff * 2).min(Duration::from_secs(1));
                continue;
            }
        };
        let acked = match &message {
            Message::Lease(l) => l.acked,
            Message::Wait(w) => w.acked,
            Message::Done(d) => d.acked,
            _ => unreachable!("only these pass the filter above"),
        };
        if acked.is_some() && acked == carry.as_ref().map(|c| c.lease) {
            carry = None;
        }
        match message {
            Message::Lease(lease) => {
                last_lease = Instant::now();
                check_lease(&lease.items, &bounds)
                    .map_err(|e| RunError::Refused(format!("the coordinator sent a lease out of bounds: {e}")))?;
                let n = lease.items.len();
                if n_leases == 0 {
                    info!(run = %run, candidates = n, "first lease");
                }
                tracing::debug!(run = %run, lease = %lease.lease, candidates = n, "lease received");
                n_leases += 1;
                n_evaluated += n as u64;
                let start = Instant::now();
                let items = evaluate(&problem, lease.items, threads).await;
                // Thread-seconds per candidate over the whole run: the small first leases, whose
                // time is mostly overhead, weigh as little as their few candidates.
                busy_seconds += start.elapsed().as_secs_f64() * threads.min(n) as f64;
                seconds_per_candidate = busy_seconds / n_evaluated.max(1) as f64;
                // An unacknowledged older batch is dropped here: its candidates were re-leased.
                carry = Some(ResultBatch { lease: lease.lease, items });
            }
            Message::Wait(w) => {
                // Waiting is not serving: now and then, check that the run is still there, and
                // after long without work, whether another run has some.
                if last_check.elapsed() > Duration::from_secs(10) {
                    last_check = Instant::now();
                    if !coordinator_alive(session, run).await {
                        return Ok(RunEnd::Lost(carry));
                    }
                    if last_lease.elapsed() > IDLE_BEFORE_LOOKING_ELSEWHERE
                        && carry.is_none()
                        && options.run.is_none()
                        && other_runs(session, run).await
                    {
                        return Ok(RunEnd::NoWork);
                    }
                }
                let wait = Duration::from_millis(w.retry_after_ms as u64).min(LONGEST_WAIT);
                tokio::select! {
                    _ = shutdown.as_mut() => return Ok(RunEnd::Shutdown),
                    _ = tokio::time::sleep(wait) => {}
                }
            }
            Message::Done(_) => {
                info!(run = %run, leases = n_leases, evaluated = n_evaluated, "run over");
                return Ok(RunEnd::Finished);
            }
            _ => unreachable!("filtered above"),
        }
    }
}

/// Sends one pull and reads its answer: a lease, a wait or the end; `Err(DecodeError)` for no
/// usable answer (none, a failure, or another message), `Err(RunError)` when the coordinator
/// refused this worker.
async fn pull(
    session: &zenoh::Session,
    run: &str,
    request: PullRequest,
    timeout: Duration,
    warnings: &mut Warnings,
) -> Result<Result<Message, protocol::DecodeError>, RunError> {
    let get = session
        .get(keys::pull(run))
        .payload(protocol::encode(&Message::Pull(request)))
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    let reply = async { get.await.ok()?.recv_async().await.ok() }.await;
    let message = match reply.as_ref().map(|r| r.result()) {
        Some(Ok(sample)) => protocol::decode(&session::payload_bytes(sample.payload())),
        Some(Err(e)) => {
            let text = String::from_utf8_lossy(&session::payload_bytes(e.payload())).to_string();
            if let Some(reason) = text.strip_prefix("refused: ") {
                return Err(RunError::Refused(format!(
                    "the coordinator refused it: {}",
                    protocol::printable(reason, 200)
                )));
            }
            if text != "Timeout" {
                let text = protocol::printable(&text, 200);
                warnings.warn(run, "pull-failed", || format!("pull failed: {text}"));
            }
            Err(protocol::DecodeError::Malformed(text))
        }
        None => Err(protocol::DecodeError::Malformed("no reply".into())),
    };
    // Only a lease, a wait or the end answer a pull; anything else counts as no answer.
    Ok(message.and_then(|m| match m {
        Message::Lease(_) | Message::Wait(_) | Message::Done(_) => Ok(m),
        other => {
            let kind = other.kind();
            warnings.warn(run, "unexpected", || format!("a {kind} message answered a pull"));
            Err(protocol::DecodeError::Malformed(kind.into()))
        }
    }))
}
