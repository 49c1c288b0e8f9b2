//! Finding a run to serve: the runs on the bus, their problems fetched and checked, and the
//! bounded memory of runs this worker avoids (finished, refused, silent or idle ones).

use std::collections::HashMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

use tracing::warn;
use zenoh::query::ConsolidationMode;

use common::problems::{Problem, ProblemSpec};
use protocol::{self, Message, RunMeta, keys};

use crate::{Refused, Warnings, WorkerOptions, session};

/// How serving one run ended badly.
pub(crate) enum RunError {
    /// This run cannot be served; others may.
    Refused(String),
    /// The session failed.
    Fatal(anyhow::Error),
}

impl From<anyhow::Error> for RunError {
    fn from(e: anyhow::Error) -> Self {
        RunError::Fatal(e)
    }
}

pub(crate) fn version_refusal(got: u32) -> RunError {
    RunError::Refused(format!(
        "the coordinator speaks protocol version {got}, this worker {}",
        protocol::PROTOCOL_VERSION
    ))
}

/// Runs this worker will not (or not yet) join again, each memory bounded: finished runs for
/// good; runs it could not serve, that gave no meta, or that gave it no work for long while other
/// runs were on the bus, for a while that doubles each time (an impostor can make a real run look
/// refused or silent, so nothing but a finished run is avoided forever).
#[derive(Default)]
pub(crate) struct RunMemory {
    pub(crate) finished: BoundedSet,
    /// Run: (avoided until, how long the last avoidance was).
    avoided: HashMap<String, (Instant, Duration)>,
}

/// Runs remembered per memory.
pub(crate) const REMEMBERED_RUNS: usize = 1024;

/// The longest a run is avoided for.
pub(crate) const LONGEST_AVOIDANCE: Duration = Duration::from_secs(600);

impl RunMemory {
    fn excludes(&self, run: &str) -> bool {
        self.finished.contains(run) || self.avoided.get(run).is_some_and(|(until, _)| Instant::now() < *until)
    }

    /// Avoids `run` for `first` (or twice as long as the last time, up to [`LONGEST_AVOIDANCE`]).
    pub(crate) fn avoid(&mut self, run: &str, first: Duration) {
        let now = Instant::now();
        if self.avoided.len() >= REMEMBERED_RUNS && !self.avoided.contains_key(run) {
            self.avoided.retain(|_, (until, _)| now < *until);
            if self.avoided.len() >= REMEMBERED_RUNS
                && let Some(soonest) = self.avoided.iter().min_by_key(|(_, (until, _))| *until).map(|(r, _)| r.clone())
            {
                self.avoided.remove(&soonest);
            }
        }
        let span = self.avoided.get(run).map_or(first, |(_, last)| (*last * 2).max(first)).min(LONGEST_AVOIDANCE);
        self.avoided.insert(run.to_string(), (now + span, span));
    }
}

/// A set that forgets its oldest entries beyond [`REMEMBERED_RUNS`].
#[derive(Default)]
pub(crate) struct BoundedSet {
    members: std::collections::HashSet<String>,
    order: std::collections::VecDeque<String>,
}

impl BoundedSet {
    pub(crate) fn insert(&mut self, run: &str) {
        if self.members.insert(run.to_string()) {
            self.order.push_back(run.to_string());
            while self.order.len() > REMEMBERED_RUNS {
                if let Some(old) = self.order.pop_front() {
                    self.members.remove(&old);
                }
            }
        }
    }

    fn contains(&self, run: &str) -> bool {
        self.members.contains(run)
    }
}

/// Runs a worker looks at at once when choosing one.
pub(crate) const PROBED_RUNS: usize = 64;

/// A run to serve and its problem: among the announced runs this worker does not avoid (or just
/// the one it is pinned to), up to [`PROBED_RUNS`] are asked for their problem at once, and one of
/// those that answered with a problem it can serve is picked at random (which spreads workers over
/// concurrent runs). Runs that do not answer, or that it cannot serve, are avoided for a while, so
/// many silent or bad announcements cost a round each, not a timeout each. `Err` when the worker
/// is pinned to a run (`--run` or `--once`) it cannot serve.
pub(crate) async fn find_run(
    session: &zenoh::Session,
    options: &WorkerOptions,
    memory: &mut RunMemory,
    warnings: &mut Warnings,
) -> Result<Option<(String, Served)>, Refused> {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(2)).await else {
        return Ok(None);
    };
    let mut runs = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result()
            && let Some(run) = keys::run_of_coordinator(sample.key_expr().as_str())
        {
            runs.push(run.to_string());
        }
    }
    runs.sort();
    runs.dedup();
    runs.retain(|r| !memory.excludes(r) && options.run.as_ref().is_none_or(|w| w == r));
    let random = std::collections::hash_map::RandomState::new();
    runs.sort_by_key(|r| std::hash::BuildHasher::hash_one(&random, r));
    runs.truncate(PROBED_RUNS);
    let mut probes = tokio::task::JoinSet::new();
    for run in runs {
        let (session, allow) = (session.clone(), options.allow_aborting_problems);
        probes.spawn(async move {
            let outcome = fetch_meta(&session, &run, allow).await;
            (run, outcome)
        });
    }
    let mut servable = Vec::new();
    while let Some(Ok((run, (outcome, problems)))) = probes.join_next().await {
        for (reason, text) in problems {
            warnings.warn(&run, reason, || text);
        }
        match outcome {
            Ok(Some(served)) => servable.push((run, served)),
            Ok(None) => memory.avoid(&run, Duration::from_secs(10)),
            Err(RunError::Refused(reason)) => {
                if options.run.is_some() || options.once {
                    return Err(Refused { run, reason });
                }
                warn!(run = %run, "skipping this run: {reason}");
                memory.avoid(&run, Duration::from_secs(600));
            }
            Err(RunError::Fatal(e)) => warnings.warn(&run, "meta-failed", || format!("meta request failed: {e:#}")),
        }
    }
    Ok(servable.into_iter().next())
}

/// A run's problem, built and checked.
pub(crate) struct Served {
    pub(crate) problem: Arc<dyn Problem>,
    pub(crate) digest: u64,
    pub(crate) bounds: Vec<(f64, f64)>,
}

/// Fetches the run's problem and builds it, refusing one it cannot or may not serve; `None` when
/// nobody answered. Also what went wrong on the way, to be logged (rate-limited) by the caller.
pub(crate) async fn fetch_meta(
    session: &zenoh::Session,
    run: &str,
    allow_aborting_problems: bool,
) -> (Result<Option<Served>, RunError>, Vec<(&'static str, String)>) {
    let mut problems = Vec::new();
    let replies =
        match session.get(keys::meta(run)).consolidation(ConsolidationMode::None).timeout(Duration::from_secs(2)).await
        {
            Ok(r) => r,
            Err(e) => return (Err(RunError::Fatal(anyhow::anyhow!("{e}"))), problems),
        };
    while let Ok(reply) = replies.recv_async().await {
        match reply.result() {
            Ok(sample) => match protocol::decode(&session::payload_bytes(sample.payload())) {
                Ok(Message::Meta(meta)) => return (build_problem(run, meta, allow_aborting_problems).await, problems),
                Ok(other) => {
                    problems.push(("meta-unexpected", format!("a {} message answered a meta request", other.kind())))
                }
                Err(protocol::DecodeError::Version { got }) => return (Err(version_refusal(got)), problems),
                Err(e) => problems.push(("meta-bad", format!("bad meta reply: {e}"))),
            },
            Err(e) => {
                let text = protocol::printable(&String::from_utf8_lossy(&session::payload_bytes(e.payload())), 200);
                if text != "Timeout" {
                    problems.push(("meta-failed", format!("meta request failed: {text}")));
                }
            }
        }
    }
    (Ok(None), problems)
}

/// A run's meta made into the problem to serve, refusing one this worker cannot or may not serve.
pub(crate) async fn build_problem(
    run: &str,
    meta: RunMeta,
    allow_aborting_problems: bool,
) -> Result<Option<Served>, RunError> {
    if meta.run != run {
        return Err(RunError::Refused("its meta names another run".into()));
    }
    if meta.problem_digest != protocol::problem_digest(&meta.problem) {
        return Err(RunError::Refused("the problem's digest does not match its content".into()));
    }
    if let ProblemSpec::Diagnostic(d) = &meta.problem
        && d.abort_below.is_some()
        && !allow_aborting_problems
    {
        return Err(RunError::Refused(
            "its problem aborts the evaluating process, and this worker was not started with --allow-aborting-problems"
                .into(),
        ));
    }
    let spec = meta.problem.clone();
    let problem = tokio::task::spawn_blocking(move || spec.build())
        .await
        .map_err(|e| RunError::Fatal(e.into()))?
        .map_err(|e| RunError::Refused(format!("cannot build its problem: {e}")))?;
    let bounds = problem.bounds();
    Ok(Some(Served { problem: Arc::from(problem), digest: meta.problem_digest, bounds }))
}

/// Is the run's coordinator still announced on the bus?
pub(crate) async fn coordinator_alive(session: &zenoh::Session, run: &str) -> bool {
    match session.liveliness().get(keys::coordinator(run)).timeout(Duration::from_secs(1)).await {
        Ok(replies) => {
            let mut alive = false;
            while let Ok(reply) = replies.recv_async().await {
                alive |= reply.result().is_ok();
            }
            alive
        }
        Err(_) => false,
    }
}

/// True when a run other than `run` is announced on the bus.
pub(crate) async fn other_runs(session: &zenoh::Session, run: &str) -> bool {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).timeout(Duration::from_secs(1)).await else {
        return false;
    };
    let mut other = false;
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            other |= keys::run_of_coordinator(sample.key_expr().as_str()).is_some_and(|r| r != run);
        }
    }
    other
}
