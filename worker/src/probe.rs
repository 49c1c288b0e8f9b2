//! Looking at runs without joining them: a run's meta fetched from whoever answers (every
//! queryable on its key: someone posing as its coordinator cannot silence the real one), the first
//! that is signed by the key its id certifies kept; then whether this worker can serve it
//! (version, budget, memory, aborting problems, the model of an external problem), all before
//! anything is built. Building happens
//! only for the run chosen.

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::query::{ConsolidationMode, QueryTarget};

use common::problems::{Problem, ProblemSpec};
use protocol::{DecodeError, RunMeta, keys};
use serving::{Probe, ProblemInfo};

use crate::session;

/// Metas of runs probed lately and found servable, until one is built (bounded by the probe
/// round's size).
#[derive(Clone, Default)]
pub(crate) struct Probed(Arc<Mutex<HashMap<String, RunMeta>>>);

impl Probed {
    fn keep(&self, meta: RunMeta, cap: usize) {
        let mut metas = self.0.lock().expect("probed metas lock");
        if metas.len() >= cap {
            metas.clear();
        }
        metas.insert(meta.run.clone(), meta);
    }

    pub(crate) fn take(&self, run: &str) -> Option<RunMeta> {
        self.0.lock().expect("probed metas lock").remove(run)
    }
}

/// What a worker allows a run to ask of it.
#[derive(Clone, Debug)]
pub(crate) struct Allowed {
    pub(crate) aborting_problems: bool,
    pub(crate) memory_bytes: f64,
    /// Models of external problems: a run needs its model, with the same names.
    pub(crate) models: crate::models::Models,
}

/// Probes runs at once, each within 2 s; the servable ones' metas are kept for building.
pub(crate) async fn probe(
    session: &zenoh::Session,
    runs: Vec<String>,
    allowed: &Allowed,
    probed: &Probed,
) -> Vec<(String, Probe)> {
    let mut tasks = tokio::task::JoinSet::new();
    for run in runs {
        let (session, allowed) = (session.clone(), allowed.clone());
        tasks.spawn(async move {
            let outcome = fetch_meta(&session, &run).await.map(|meta| meta.map(|m| (check(&m, &allowed), m)));
            (run, outcome)
        });
    }
    let cap = 2 * tasks.len() + 8;
    let mut out = Vec::new();
    while let Some(joined) = tasks.join_next().await {
        let Ok((run, outcome)) = joined else { continue };
        let probe = match outcome {
            Ok(Some((Ok(()), meta))) => {
                probed.keep(meta, cap);
                Probe::Servable
            }
            Ok(Some((Err(reason), _))) => Probe::Refused(reason),
            Ok(None) => Probe::Silent,
            Err(reason) => Probe::Refused(reason),
        };
        out.push((run, probe));
    }
    out
}

/// The run's meta from the first answer that is signed by the run's key; `None` when nobody
/// answered with one; `Err` for a coordinator of another protocol version.
async fn fetch_meta(session: &zenoh::Session, run: &str) -> Result<Option<RunMeta>, String> {
    let replies = session
        .get(keys::meta(run))
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(Duration::from_secs(2))
        .await
        .map_err(|e| format!("meta request failed: {e}"))?;
    let mut version = None;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        match protocol::open_meta(run, &session::payload_bytes(sample.payload())) {
            Ok(meta) => return Ok(Some(meta)),
            Err(DecodeError::Version { got }) => version = Some(got),
            // A forgery, or garbage: whoever sent it is not the run.
            Err(e) => tracing::debug!(run = %run, "a meta that does not open: {e}"),
        }
    }
    match version {
        Some(got) => {
            Err(format!("its coordinator speaks protocol version {got}, this worker {}", protocol::PROTOCOL_VERSION))
        }
        None => Ok(None),
    }
}

/// Whether this worker may serve the run's problem, before anything is built.
fn check(meta: &RunMeta, allowed: &Allowed) -> Result<(), String> {
    if let ProblemSpec::Diagnostic(d) = &meta.problem
        && d.abort_below.is_some()
        && !allowed.aborting_problems
    {
        return Err(
            "its problem aborts the evaluating process, and this worker was not started with --allow-aborting-problems"
                .into(),
        );
    }
    meta.problem.check_budget().map_err(|e| format!("its problem is over the wire budget: {e}"))?;
    if let ProblemSpec::External(spec) = &meta.problem {
        let model = allowed.models.0.model(&spec.name).ok_or_else(|| {
            format!(
                "its problem is external model {}, which this worker does not have (--model {}=PROGRAM)",
                spec.name, spec.name
            )
        })?;
        spec.check_model(model.as_ref()).map_err(|e| format!("its problem does not fit this worker's model: {e}"))?;
    }
    let needs = meta.problem.memory_bytes();
    if needs > allowed.memory_bytes {
        return Err(format!(
            "its problem needs about {:.0} MB to build, over this worker's budget of {:.0} MB (--memory-budget-mb)",
            needs / 1e6,
            allowed.memory_bytes / 1e6
        ));
    }
    Ok(())
}

/// Builds a probed run's problem (off the async threads: sampling roads takes a while), an
/// external one with its model from `models`.
pub(crate) async fn build(
    meta: RunMeta,
    models: crate::models::Models,
) -> Result<(Arc<dyn Problem>, ProblemInfo), String> {
    let digest = meta.problem_digest;
    let problem = tokio::task::spawn_blocking(move || meta.problem.build_with(models.0.as_ref()))
        .await
        .map_err(|e| format!("building its problem failed: {e}"))?
        .map_err(|e| format!("cannot build its problem: {e}"))?;
    let bounds = problem.bounds();
    Ok((Arc::from(problem), ProblemInfo { digest, bounds }))
}
