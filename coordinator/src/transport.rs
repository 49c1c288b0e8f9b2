//! Where evaluations happen, as the configuration's `[transport]` table says: this process's
//! threads (`--direct`), or the bus (in-process worker when neither `connect` nor `listen` is
//! given). The one place an evaluator is made from a configuration.

use std::sync::Arc;

use anyhow::Result;

use common::problems::{Problem, ProblemSpec};

use crate::bus::{BusRun, ProblemShape, ZenohEvaluator, new_run_identity};
use crate::config::RunConfig;
use crate::evaluator::{DirectEvaluator, Evaluator};
use crate::tap::Tap;

/// The evaluator the configuration asks for: direct threads, or the bus (in-process worker
/// when neither `connect` nor `listen` is given).
pub fn make_evaluator(
    config: &RunConfig,
    problem: Arc<dyn Problem>,
    spec: &ProblemSpec,
    shape: ProblemShape,
    tap: Option<Tap>,
) -> Result<Box<dyn Evaluator>> {
    let t = &config.transport;
    if t.direct {
        return Ok(Box::new(DirectEvaluator::new(problem, t.threads())));
    }
    let runtime = Arc::new(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?);
    let session = match t.wait_for_router_s.filter(|_| !t.bus.connect.is_empty()) {
        Some(wait) => {
            let config = t.bus.zenoh_config(worker::session::Role::ClientOrPeer)?;
            runtime.block_on(t.bus.open_retrying(config, Some(std::time::Duration::from_secs_f64(wait))))?
        }
        None => runtime.block_on(t.bus.open())?,
    };
    let identity = Arc::new(new_run_identity());
    let owner = match &t.owner {
        Some(owner) => owner.clone(),
        None => t.bus.owner()?,
    };
    let run = protocol::identity::run_id(&owner, &identity.public());
    let bus_run = BusRun {
        identity,
        run: run.clone(),
        problem: spec.clone(),
        shape,
        settings: t.dispatch_settings(config.optimizer.seed),
    };
    let evaluator = ZenohEvaluator::start(runtime.clone(), session.clone(), bus_run, tap)?;
    if t.bus.is_local() {
        // The in-process mode: a worker loop on the same session, the same code path as a remote one.
        let options = worker::WorkerOptions {
            threads: t.threads(),
            once: true,
            run: Some(run),
            allow_aborting_problems: true,
            // Its own coordinator's problem, already built once in this process.
            memory_budget_bytes: f64::INFINITY,
            models: crate::models::worker_models(config)?,
            ..Default::default()
        };
        runtime.spawn(async move {
            if let Err(e) = worker::serve(session, options, std::future::pending::<()>()).await {
                tracing::error!("in-process worker: {e:#}");
            }
        });
    }
    Ok(Box::new(evaluator))
}
