//! `serve`: a Python function served over the bus by the Rust worker's own loop
//! ([`worker::serve`]), the function registered under its model name ([`PyModel`]). The loop runs
//! on a thread of its own with a Tokio runtime; the calling thread waits with the GIL released and
//! answers Ctrl-C ([`crate::interrupt`]): the first stops serving (the worker leaves the bus, calls
//! not yet made are dropped) and `KeyboardInterrupt` is raised once it has; a second raises at once.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc;
use std::time::Duration;

use anyhow::Result;
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;

use worker::session::{BusOptions, Role};
use worker::{ServeEnd, WorkerOptions};

use crate::errors::{bad_input, failure, panic_message, value_error};
use crate::interrupt::{self, Step};
use crate::pymodel::NativeModel;

/// The longest wait for a call under way once serving stops (its results are not delivered).
const STOP_GRACE: Duration = Duration::from_millis(500);

/// What `serve` is asked, from its keywords.
pub struct ServeArgs {
    pub connect: Vec<String>,
    pub zenoh_config: Option<PathBuf>,
    pub threads: Option<usize>,
    pub once: bool,
    pub run: Option<String>,
    pub name: Option<String>,
}

/// Serves `model` until Ctrl-C (then raises `KeyboardInterrupt`) or, with `once`, until the run it
/// served ends (then returns).
pub fn serve(py: Python<'_>, model: &NativeModel, args: ServeArgs) -> PyResult<()> {
    if args.connect.is_empty() && args.zenoh_config.is_none() {
        return Err(value_error("serve needs a router: give connect=\"tcp/HOST:7447\" (or a zenoh_config naming one)"));
    }
    if args.threads == Some(0) {
        return Err(value_error("threads must be a whole number >= 1 or None"));
    }
    let bus = BusOptions { connect: args.connect, zenoh_config: args.zenoh_config, ..Default::default() };
    let config = bus.zenoh_config(Role::ClientOrPeer).map_err(bad_input)?;
    let registry = model.0.registry().map_err(value_error)?;
    let options = WorkerOptions {
        threads: args.threads.unwrap_or(1),
        once: args.once,
        run: args.run,
        name: args.name,
        models: worker::models::Models(Arc::new(registry)),
        ..Default::default()
    };
    worker::logging::init_logging();
    bus.warn_if_unauthenticated();
    let model = model.0.clone();
    model.set_stopping(false);
    let (stop, stopped) = tokio::sync::watch::channel(false);
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let end = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run(bus, config, options, stopped)))
            .unwrap_or_else(|payload| Err(anyhow::anyhow!("internal error: {}", panic_message(&*payload))));
        let _ = tx.send(end);
    });
    let on_stop = || {
        model.set_stopping(true);
        let _ = stop.send(true);
        Ok(())
    };
    let (end, interrupted) = interrupt::wait(py, "the worker", rx, |end| Ok(Step::Done(end)), on_stop)?;
    end.map_err(failure)?;
    if interrupted {
        return Err(PyKeyboardInterrupt::new_err("stopped serving"));
    }
    Ok(())
}

/// The worker's loop on its own runtime: the session opened (an unreachable router retried) and
/// served until `stopped` turns true or, with `once`, the run ends.
fn run(
    bus: BusOptions,
    config: zenoh::Config,
    options: WorkerOptions,
    stopped: tokio::sync::watch::Receiver<bool>,
) -> Result<ServeEnd> {
    let runtime = tokio::runtime::Builder::new_multi_thread().worker_threads(2).enable_all().build()?;
    let until = |mut stopped: tokio::sync::watch::Receiver<bool>| async move {
        let _ = stopped.wait_for(|s| *s).await;
    };
    let end = runtime.block_on(async {
        let session = tokio::select! {
            _ = until(stopped.clone()) => return Ok(ServeEnd::Shutdown),
            session = bus.open_retrying(config, None) => session?,
        };
        let end = worker::serve(session.clone(), options, until(stopped)).await;
        let _ = session.close().await;
        end
    });
    // An evaluation under way runs on a blocking thread: waited for a little, then left.
    runtime.shutdown_timeout(STOP_GRACE);
    end
}
