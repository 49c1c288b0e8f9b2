//! The model from Python: one design simulated as `coordinator simulate` does it, the design
//! space, and a batch evaluated as the optimizer evaluates it (the problem `coordinator run`
//! builds, on [`evaluate_in_parallel`]: the engine of `--direct` and of every worker).

use std::sync::Arc;
use std::time::Instant;

use anyhow::Result;
use numpy::ndarray::{Array2, ArrayView2};
use numpy::{PyArray1, PyArray2, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use common::design::{DesignError, DesignSpace};
use common::model::N_STATE;
use common::parallel::evaluate_in_parallel;
use common::problems::{Problem, ProblemSpec};
use common::simulate::{PreparedScenario, Scenario, channel, check_integrator, simulate_traced};
use coordinator::report::summary::DesignSummary;

use crate::cache::Recent;
use crate::chunks::Chunker;
use crate::errors::{bad_input, no_panic, value_error};
use crate::scenario::{ScenarioArgs, parse_kind, suspension_spec};

static PROBLEMS: Recent<ProblemSpec, Arc<dyn Problem>> = Recent::new();
static SCENARIOS: Recent<Scenario, Arc<PreparedScenario>> = Recent::new();

/// The problem `coordinator run` optimises for `kind` in this scenario, built once.
fn problem(kind: &str, scenario: &ScenarioArgs) -> Result<Arc<dyn Problem>> {
    let kind = parse_kind(kind)?;
    let spec = suspension_spec(&scenario.config()?, kind)?;
    PROBLEMS.get_or_build(&spec, |spec| Ok(Arc::from(spec.build()?)))
}

/// The design space's names and bounds, in order.
#[pyfunction]
#[pyo3(signature = (kind, layout))]
pub fn design_space(kind: &str, layout: &str) -> PyResult<Vec<(String, f64, f64)>> {
    no_panic("design_space", || {
        let scenario = ScenarioArgs { layout: Some(layout.to_string()), ..ScenarioArgs::default() };
        let config = scenario.config().map_err(bad_input)?;
        let space =
            DesignSpace::new(parse_kind(kind).map_err(bad_input)?, &config.design_space).map_err(value_error)?;
        Ok(space.variables().iter().map(|v| (v.name.clone(), v.lower, v.upper)).collect())
    })
}

/// A problem's variable names, bounds, objective names and constraint names.
type Description = (Vec<String>, Vec<(f64, f64)>, Vec<String>, Vec<String>);

/// Names of the variables, objectives and constraints, and the bounds, of `kind`'s problem.
#[pyfunction]
#[pyo3(signature = (kind, road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout))]
#[allow(clippy::too_many_arguments)]
pub fn describe(
    kind: &str,
    road: Option<String>,
    speed_mps: Option<f64>,
    t_end_s: Option<f64>,
    dt_s: Option<f64>,
    integrator: Option<String>,
    vehicle: Option<std::collections::BTreeMap<String, f64>>,
    layout: Option<String>,
) -> PyResult<Description> {
    no_panic("describe", || {
        let scenario = ScenarioArgs { road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout };
        let p = problem(kind, &scenario).map_err(bad_input)?;
        Ok((p.variable_names(), p.bounds(), p.objective_names(), p.constraint_names()))
    })
}

/// One design as `coordinator simulate` simulates it: `(objectives, constraints, metrics)` as
/// lists of `(name, value)`, and the trace `(t_s, channels, channel names)` when asked for.
#[pyfunction]
#[pyo3(signature = (kind, design, road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout, trace))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn simulate<'py>(
    py: Python<'py>,
    kind: &str,
    design: Vec<(String, f64)>,
    road: Option<String>,
    speed_mps: Option<f64>,
    t_end_s: Option<f64>,
    dt_s: Option<f64>,
    integrator: Option<String>,
    vehicle: Option<std::collections::BTreeMap<String, f64>>,
    layout: Option<String>,
    trace: bool,
) -> PyResult<(Bound<'py, PyDict>, Option<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray2<f64>>, Vec<&'static str>)>)> {
    no_panic("simulate", || {
        let scenario = ScenarioArgs { road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout };
        let kind = parse_kind(kind).map_err(bad_input)?;
        let config = scenario.config().map_err(bad_input)?;
        let space = DesignSpace::new(kind, &config.design_space).map_err(value_error)?;
        let x = design_vector(&space, &design).map_err(value_error)?;
        let design = space.decode(&x);
        let scenario = config.scenario(kind).map_err(bad_input)?;
        check_integrator(kind, scenario.sim.integrator).map_err(value_error)?;
        let prepared = SCENARIOS.get_or_build(&scenario, |s| s.prepare().map(Arc::new)).map_err(value_error)?;
        let (response, traced) = py.detach(|| simulate_traced(&prepared, kind, &design, &[0.0; N_STATE]));
        let summary = DesignSummary::new(&response, &config.objectives.objectives, &config.objectives.constraints);
        let out = PyDict::new(py);
        out.set_item("objectives", summary.objectives.into_iter().collect::<Vec<_>>())?;
        out.set_item("constraints", summary.constraints.into_iter().collect::<Vec<_>>())?;
        out.set_item("metrics", summary.metrics.into_iter().collect::<Vec<_>>())?;
        let trace = trace.then(|| {
            let rows = traced.channels.len();
            let flat: Vec<f64> = traced.channels.iter().flatten().copied().collect();
            let channels = Array2::from_shape_vec((rows, channel::COUNT), flat).expect("rows of COUNT channels");
            (PyArray1::from_vec(py, traced.t_s), PyArray2::from_owned_array(py, channels), channel::NAMES.to_vec())
        });
        Ok((out, trace))
    })
}

/// The design vector of `name: value` pairs: every variable of the space exactly once, finite and
/// within its bounds (the checks and messages of `coordinator simulate --design`).
fn design_vector(space: &DesignSpace, design: &[(String, f64)]) -> Result<Vec<f64>, DesignError> {
    let names = space.names();
    let mut x: Vec<Option<f64>> = vec![None; names.len()];
    for (name, value) in design {
        let i = names.iter().position(|n| n == name).ok_or_else(|| DesignError::UnknownVariable {
            name: name.clone(),
            kind: space.kind(),
            valid: names.join(" "),
        })?;
        if x[i].replace(*value).is_some() {
            return Err(DesignError::Duplicate(name.clone()));
        }
    }
    let missing: Vec<&str> = names.iter().zip(&x).filter(|(_, v)| v.is_none()).map(|(n, _)| *n).collect();
    if !missing.is_empty() {
        return Err(DesignError::Missing(missing.join(" ")));
    }
    let x: Vec<f64> = x.into_iter().flatten().collect();
    space.validate(&x)?;
    Ok(x)
}

/// Rows of `x`, refused whole (naming the row, the column's variable and its bound) unless every
/// value is finite and within bounds.
fn checked_rows(x: ArrayView2<f64>, names: &[String], bounds: &[(f64, f64)]) -> Result<Vec<Vec<f64>>, String> {
    if x.ncols() != names.len() {
        return Err(format!(
            "X has {} columns; the design space has {} variables: {}",
            x.ncols(),
            names.len(),
            names.join(", ")
        ));
    }
    let mut rows = Vec::with_capacity(x.nrows());
    for (i, row) in x.rows().into_iter().enumerate() {
        for (j, &v) in row.iter().enumerate() {
            let (name, (lower, upper)) = (&names[j], bounds[j]);
            if !v.is_finite() {
                return Err(format!("X[{i}, {j}] ({name}) is {v}: values must be finite"));
            }
            if v < lower {
                return Err(format!("X[{i}, {j}] ({name}) = {v} is below its lower bound {lower}"));
            }
            if v > upper {
                return Err(format!("X[{i}, {j}] ({name}) = {v} is above its upper bound {upper}"));
            }
        }
        rows.push(row.to_vec());
    }
    Ok(rows)
}

/// `(F, G)` of every row of `x`, as the optimizer scores them; a design whose simulation did not
/// stay finite has NaN objectives and infinite constraints (infeasible, as the optimizer counts it).
#[pyfunction]
#[pyo3(signature = (kind, x, road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout, threads))]
#[allow(clippy::too_many_arguments, clippy::type_complexity)]
pub fn evaluate<'py>(
    py: Python<'py>,
    kind: &str,
    x: PyReadonlyArray2<'py, f64>,
    road: Option<String>,
    speed_mps: Option<f64>,
    t_end_s: Option<f64>,
    dt_s: Option<f64>,
    integrator: Option<String>,
    vehicle: Option<std::collections::BTreeMap<String, f64>>,
    layout: Option<String>,
    threads: Option<usize>,
) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
    no_panic("evaluate", || {
        let scenario = ScenarioArgs { road, speed_mps, t_end_s, dt_s, integrator, vehicle, layout };
        let problem = problem(kind, &scenario).map_err(bad_input)?;
        let rows = checked_rows(x.as_array(), &problem.variable_names(), &problem.bounds()).map_err(value_error)?;
        let threads = match threads {
            Some(0) => return Err(value_error("threads must be at least 1 (None: one per core)")),
            Some(t) => t,
            None => std::thread::available_parallelism().map_or(1, |n| n.get()),
        };
        let (n_obj, n_con) = (problem.objective_names().len(), problem.constraint_names().len());
        let mut f = Vec::with_capacity(rows.len() * n_obj);
        let mut g = Vec::with_capacity(rows.len() * n_con);
        let mut chunker = Chunker::new(threads);
        let mut done = 0;
        while done < rows.len() {
            let part = &rows[done..done + chunker.next(rows.len() - done)];
            let started = Instant::now();
            let results = py.detach(|| evaluate_in_parallel(problem.as_ref(), part, threads));
            chunker.measured(part.len(), started.elapsed().as_secs_f64());
            for result in results {
                match result {
                    Ok(scores) => {
                        f.extend(scores.objectives);
                        g.extend(scores.constraints);
                    }
                    Err(_) => {
                        f.extend(std::iter::repeat_n(f64::NAN, n_obj));
                        g.extend(std::iter::repeat_n(f64::INFINITY, n_con));
                    }
                }
            }
            done += part.len();
            // Ctrl-C between chunks: KeyboardInterrupt within one chunk's time.
            py.check_signals()?;
        }
        let n = rows.len();
        let f = Array2::from_shape_vec((n, n_obj), f).expect("n rows of the objectives");
        let g = Array2::from_shape_vec((n, n_con), g).expect("n rows of the constraints");
        Ok((PyArray2::from_owned_array(py, f), PyArray2::from_owned_array(py, g)))
    })
}

/// Seconds of each of `repeats` calls of the engine `evaluate` runs on, from Rust, on the rows of
/// `x` (already checked and copied): the Rust side of `bench.py`'s overhead and throughput.
#[pyfunction]
#[pyo3(signature = (kind, x, threads, repeats))]
pub fn _time_kernel(
    py: Python<'_>,
    kind: &str,
    x: PyReadonlyArray2<'_, f64>,
    threads: usize,
    repeats: usize,
) -> PyResult<Vec<f64>> {
    no_panic("_time_kernel", || {
        let problem = problem(kind, &ScenarioArgs::default()).map_err(bad_input)?;
        let rows = checked_rows(x.as_array(), &problem.variable_names(), &problem.bounds()).map_err(value_error)?;
        Ok(py.detach(|| {
            (0..repeats)
                .map(|_| {
                    let started = Instant::now();
                    std::hint::black_box(evaluate_in_parallel(problem.as_ref(), &rows, threads.max(1)));
                    started.elapsed().as_secs_f64()
                })
                .collect()
        }))
    })
}
