//! `suspension_opt._native`: the project's model and optimizer for the Python package
//! `suspension_opt` (whose Python code gives these functions their keywords, types and progress).
//!
//! # Layout
//! - [`model`]: `simulate` (as `coordinator simulate`), `design_space`, `describe`, `evaluate`
//!   (a batch as the optimizer scores it, on every thread, with the GIL released).
//! - [`study`]: the study of `coordinator run`, on its own thread; progress and Ctrl-C.
//! - [`pymodel`]: a Python function as the model of an external problem (`Problem`, `serve`).
//! - [`serve`]: a Python function served over the bus by the worker's own loop.
//! - [`interrupt`]: waiting for our threads with the GIL released, answering Ctrl-C.
//! - [`scenario`]: the scenario keywords laid over a configuration by the CLI's flags.
//! - [`chunks`]: how a long `evaluate` is cut so that Ctrl-C is answered.
//! - [`cache`]: the last few problems and prepared scenarios.
//! - [`errors`]: `ValueError` for bad input, `RuntimeError` for failures and panics.

mod cache;
mod chunks;
mod errors;
mod interrupt;
mod model;
mod pymodel;
mod scenario;
mod serve;
mod study;

use std::collections::BTreeMap;
use std::path::PathBuf;

use pyo3::prelude::*;

use errors::{bad_input, no_panic};
use pymodel::NativeModel;
use scenario::ScenarioArgs;
use study::{BaseConfig, OptimizeArgs};

/// Runs a study as `coordinator run` does, writing its files into `out`; returns whether it was
/// stopped early (Ctrl-C or a failing callback).
#[pyfunction]
#[pyo3(signature = (
    out, *, problem, kind, pop, generations, seed, config_path, config_json, mode, connect,
    zenoh_config, pipeline, threads, plots, road, speed_mps, t_end_s, dt_s, integrator, vehicle,
    layout, on_event, model=None
))]
#[allow(clippy::too_many_arguments)]
fn optimize(
    py: Python<'_>,
    out: PathBuf,
    problem: Option<String>,
    kind: Option<String>,
    pop: Option<usize>,
    generations: Option<usize>,
    seed: Option<u64>,
    config_path: Option<PathBuf>,
    config_json: Option<String>,
    mode: Option<String>,
    connect: Vec<String>,
    zenoh_config: Option<PathBuf>,
    pipeline: Option<usize>,
    threads: Option<usize>,
    plots: Option<bool>,
    road: Option<String>,
    speed_mps: Option<f64>,
    t_end_s: Option<f64>,
    dt_s: Option<f64>,
    integrator: Option<String>,
    vehicle: Option<BTreeMap<String, f64>>,
    layout: Option<String>,
    on_event: Option<Bound<'_, PyAny>>,
    model: Option<PyRef<'_, NativeModel>>,
) -> PyResult<bool> {
    no_panic("optimize", || {
        let base = match (config_path, config_json) {
            (Some(path), _) => BaseConfig::File(path),
            (None, Some(json)) => BaseConfig::Json(json),
            (None, None) => BaseConfig::Default,
        };
        let mode = mode.map(|m| m.parse()).transpose().map_err(bad_input)?;
        let args = OptimizeArgs {
            base,
            problem,
            kind,
            pop,
            generations,
            seed,
            pipeline,
            mode,
            connect,
            zenoh_config,
            threads,
            out,
            plots,
            scenario: ScenarioArgs { road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout },
            model: model.map(|m| m.0.clone()),
        };
        study::run(py, &args, on_event)
    })
}

/// Serves `model` on the bus until Ctrl-C (then raises `KeyboardInterrupt`) or, with `once`, until
/// the run it served ends.
#[pyfunction(name = "serve")]
#[pyo3(signature = (model, *, connect, zenoh_config, threads, once, run, name))]
#[allow(clippy::too_many_arguments)]
fn serve_model(
    py: Python<'_>,
    model: PyRef<'_, NativeModel>,
    connect: Vec<String>,
    zenoh_config: Option<PathBuf>,
    threads: Option<usize>,
    once: bool,
    run: Option<String>,
    name: Option<String>,
) -> PyResult<()> {
    no_panic("serve", || serve::serve(py, &model, serve::ServeArgs { connect, zenoh_config, threads, once, run, name }))
}

/// Raises a Rust panic inside the module: the test that a panic reaches Python as an exception.
#[pyfunction]
fn _panic_for_test() -> PyResult<()> {
    no_panic("_panic_for_test", || panic!("a deliberate panic"))
}

#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(model::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(model::design_space, m)?)?;
    m.add_function(wrap_pyfunction!(model::describe, m)?)?;
    m.add_function(wrap_pyfunction!(model::evaluate, m)?)?;
    m.add_function(wrap_pyfunction!(model::_time_kernel, m)?)?;
    m.add_function(wrap_pyfunction!(optimize, m)?)?;
    m.add_function(wrap_pyfunction!(serve_model, m)?)?;
    m.add_class::<NativeModel>()?;
    m.add_function(wrap_pyfunction!(_panic_for_test, m)?)?;
    // The binaries' rule: SUSPENSION_SIMD forces a kernel variant; one the CPU lacks is refused.
    let variant =
        common::simulate::cpu::choose(std::env::var("SUSPENSION_SIMD").ok().as_deref()).map_err(errors::value_error)?;
    m.add("SIMD", variant.name())?;
    Ok(())
}
