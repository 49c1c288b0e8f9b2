//! Where evaluations happen, as the configuration's `[transport]` table says: this process's
//! threads (`--direct`), or the bus (in-process worker when neither `connect` nor `listen` is
//! given). The one place an evaluator is made from a configuration.

use std::sync::Arc;

use anyhow::Result;

use common::problems::ProblemSpec;

use crate::bus::{DispatchSettings, ProblemShape, ZenohEvaluator, new_run_id};
use crate::config::RunConfig;
use crate::evaluator::{Evaluator, InProcessEvaluator};

/// The evaluator the configuration asks for: direct threads, or the bus (in-process worker
/// when neither `connect` nor `listen` is given).
pub fn make_evaluator(config: &RunConfig, spec: &ProblemSpec, shape: ProblemShape) -> Result<Box<dyn Evaluator>> {
    let t = &config.transport;
    if t.direct {
        return Ok(Box::new(InProcessEvaluator::new(t.threads)));
    }
    let bus = worker::bus::BusArgs {
        connect: t.connect.clone(),
        listen: t.listen.clone(),
        zenoh_config: t.zenoh_config.clone(),
        scout: t.scout,
    };
    let runtime = Arc::new(tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?);
    let session = runtime.block_on(bus.open())?;
    let run = new_run_id();
    let settings = DispatchSettings {
        lease_floor: std::time::Duration::from_millis(t.lease_floor_ms),
        stall_timeout: t.stall_timeout_s.map(std::time::Duration::from_secs_f64),
        max_workers: t.max_workers,
        client_of_router: !t.connect.is_empty(),
        ..DispatchSettings::default()
    };
    let evaluator =
        ZenohEvaluator::start(runtime.clone(), session.clone(), run.clone(), spec.clone(), shape, settings)?;
    if bus.is_local() {
        // The in-process mode: a worker loop on the same session, the same code path as a remote one.
        let options = worker::WorkerOptions {
            threads: t.threads,
            once: true,
            run: Some(run),
            allow_aborting_problems: true,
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
