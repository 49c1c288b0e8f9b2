//! A Python function as a [`Model`] of an external problem: `fn(X) -> (F, G)` on a 2-D float64
//! array (one row per candidate, columns in the order of the variables), or with `batch=False`
//! `fn(x) -> (f, g)` on one 1-D design. The same model serves a bus run (`serve`, through the
//! worker's own loop) and a local one (`optimize(problem=Problem(...))`).
//!
//! The GIL is taken only around each call. Whatever the function does fails only the candidates
//! of that call, each with a short reason, as a program model's faults do: an exception (the
//! whole call's candidates; with `batch=False` one design), an array of the wrong shape, a value
//! that is not a number; a NaN or infinite value, or a wrong count, fails only its row
//! ([`scores_from_values`]). Nothing here panics into the worker, and a panic in the binding is
//! caught and becomes the candidates' reason.

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use numpy::ndarray::Array2;
use numpy::{PyArray1, PyArray2, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyTuple};

use common::log_limit::{Level, LogLimiter};
use common::problems::external::{
    ExternalSpec, ExternalVariable, Model, ModelInterface, scores_from_values, valid_model_name,
};
use common::problems::{Candidate, Evaluation};
use worker::models::Registry;

use crate::errors::panic_message;

/// A variable as registered: its name and, for a local problem, its bounds.
pub type Variable = (String, Option<(f64, f64)>);

/// A Python callable registered as a model.
pub struct PyModel {
    name: String,
    function: Py<PyAny>,
    variables: Vec<Variable>,
    interface: ModelInterface,
    batch: bool,
    /// Set when the serving loop stops: calls not yet made fail at once instead of running on.
    stopping: AtomicBool,
    log: Mutex<LogLimiter>,
    start: Instant,
}

/// A call that failed as a whole: the reason its candidates get, and what the log adds.
struct Failure {
    key: &'static str,
    reason: String,
    detail: Option<String>,
}

impl Failure {
    fn result(reason: String) -> Self {
        Self { key: "python-result", reason, detail: None }
    }
}

/// Longest exception message kept in a reason (the wire bounds reasons anyway).
const MAX_MESSAGE_CHARS: usize = 200;

impl PyModel {
    /// Checks everything a run would refuse, naming it: `function` callable, every name an
    /// identifier given once, every range given (both bounds or neither) non-empty and finite.
    pub fn new(
        name: &str,
        function: &Bound<'_, PyAny>,
        variables: Vec<(String, Option<f64>, Option<f64>)>,
        objectives: Vec<String>,
        constraints: Vec<String>,
        batch: bool,
    ) -> Result<Self, String> {
        if !function.is_callable() {
            let shown = function.repr().map(|r| r.to_string()).unwrap_or_else(|_| "?".into());
            let shown: String = shown.chars().take(60).collect();
            let kind = function.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "?".into());
            return Err(format!("fn is not callable: got {kind} {shown}"));
        }
        if !valid_model_name(name) {
            return Err(format!("model name {name:?} is not 1 to 64 bytes of [A-Za-z0-9_.-]"));
        }
        let mut registered = Vec::with_capacity(variables.len());
        for (variable, lower, upper) in variables {
            let bounds = match (lower, upper) {
                (Some(lower), Some(upper)) => Some((lower, upper)),
                (None, None) => None,
                _ => return Err(format!("variable {variable:?}: give both bounds (name, lower, upper) or neither")),
            };
            registered.push((variable, bounds));
        }
        // The checks of a run's spec; a variable without bounds (a served model takes the run's)
        // is checked with a stand-in range.
        let spec = ExternalSpec {
            name: name.to_string(),
            variables: registered
                .iter()
                .map(|(n, b)| {
                    let (lower, upper) = b.unwrap_or((0.0, 1.0));
                    ExternalVariable { name: n.clone(), lower, upper }
                })
                .collect(),
            objectives: objectives.clone(),
            constraints: constraints.clone(),
        };
        spec.validate().map_err(|e| format!("model {name}: {e}"))?;
        Ok(Self {
            name: name.to_string(),
            function: function.clone().unbind(),
            interface: ModelInterface { variables: spec.variable_names(), objectives, constraints },
            variables: registered,
            batch,
            stopping: AtomicBool::new(false),
            log: Mutex::new(LogLimiter::new(Duration::from_secs(10))),
            start: Instant::now(),
        })
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn interface_names(&self) -> &ModelInterface {
        &self.interface
    }

    pub fn batch(&self) -> bool {
        self.batch
    }

    /// The variables with their bounds, for a problem run here; one without bounds is refused.
    pub fn bounded_variables(&self) -> anyhow::Result<Vec<ExternalVariable>> {
        self.variables
            .iter()
            .map(|(name, bounds)| match bounds {
                Some((lower, upper)) => Ok(ExternalVariable { name: name.clone(), lower: *lower, upper: *upper }),
                None => Err(anyhow::anyhow!(
                    "variable {name:?} has no bounds: a Problem needs (name, lower, upper) for each variable"
                )),
            })
            .collect()
    }

    /// Calls not yet made fail at once from now on (`false`: they run again).
    pub fn set_stopping(&self, stopping: bool) {
        self.stopping.store(stopping, Ordering::SeqCst);
    }

    /// A registry holding this model under its name.
    pub fn registry(self: &Arc<Self>) -> Result<Registry, String> {
        let mut registry = Registry::default();
        registry.register(&self.name, self.clone())?;
        Ok(registry)
    }

    /// One call of the function on `part` (one design unless batched); results in order.
    fn evaluate_part(&self, spec: &ExternalSpec, part: &[Candidate<'_>]) -> Vec<Evaluation> {
        if self.stopping.load(Ordering::SeqCst) {
            return vec![Err("the worker is stopping".into()); part.len()];
        }
        let outcome = catch_unwind(AssertUnwindSafe(|| Python::attach(|py| self.call(py, spec, part))));
        let results = match outcome {
            Ok(Ok(results)) => results,
            Ok(Err(failure)) => {
                self.report(part, failure.key, &failure.reason, failure.detail.as_deref());
                return vec![Err(failure.reason); part.len()];
            }
            Err(payload) => {
                let reason = format!("internal error calling the Python model: {}", panic_message(&*payload));
                self.report(part, "python-panic", &reason, None);
                return vec![Err(reason); part.len()];
            }
        };
        for (c, result) in part.iter().zip(&results) {
            if let Err(reason) = result {
                self.report(std::slice::from_ref(c), "python-result", reason, None);
            }
        }
        results
    }

    /// Calls the function on `part` (one row each) with the GIL held.
    fn call(&self, py: Python<'_>, spec: &ExternalSpec, part: &[Candidate<'_>]) -> Result<Vec<Evaluation>, Failure> {
        let (n_var, n_obj, n_con) = (spec.variables.len(), spec.objectives.len(), spec.constraints.len());
        let function = self.function.bind(py);
        let output = if self.batch {
            let mut x = Array2::<f64>::zeros((part.len(), n_var));
            for (mut row, c) in x.rows_mut().into_iter().zip(part) {
                row.iter_mut().zip(c.x).for_each(|(to, from)| *to = *from);
            }
            function.call1((PyArray2::from_owned_array(py, x),))
        } else {
            let [c] = part else { return Err(Failure::result("one design per call without batch".into())) };
            function.call1((PyArray1::from_slice(py, c.x),))
        }
        .map_err(|e| raised(py, &e))?;
        let (f_name, g_name) = if self.batch { ("F", "G") } else { ("f", "g") };
        let (f, g) = split(&output, f_name)?;
        let rows = if self.batch { vec![part.len()] } else { vec![] };
        let shape = |columns: usize| {
            let mut shape = rows.clone();
            shape.push(columns);
            shape
        };
        let f = values(py, &f, f_name, &shape(n_obj))?;
        let g = match g {
            Some(g) => values(py, &g, g_name, &shape(n_con))?,
            None if n_con == 0 => Vec::new(),
            None => {
                return Err(Failure::result(format!(
                    "fn returned no {g_name}; the problem has {n_con} constraints: return ({f_name}, {g_name})"
                )));
            }
        };
        Ok((0..part.len())
            .map(|i| scores_from_values(spec, &f[i * n_obj..(i + 1) * n_obj], &g[i * n_con..(i + 1) * n_con]))
            .collect())
    }

    /// Logs a failure, at most one line per kind every 10 s.
    fn report(&self, part: &[Candidate<'_>], key: &'static str, reason: &str, detail: Option<&str>) {
        let what = match (part.first(), part.last()) {
            (Some(a), Some(b)) if part.len() > 1 => format!(
                "{} designs (generation {} index {} to generation {} index {})",
                part.len(),
                a.generation,
                a.index,
                b.generation,
                b.index
            ),
            (Some(a), _) => format!("generation {} index {}", a.generation, a.index),
            _ => return,
        };
        let text = || {
            let mut line = format!("model {}: {what}: {reason}", self.name);
            if let Some(detail) = detail {
                line.push_str("; ");
                line.push_str(detail);
            }
            line
        };
        let mut lines = Vec::new();
        self.log.lock().unwrap_or_else(|p| p.into_inner()).log(
            self.start.elapsed(),
            Level::Warn,
            key,
            text,
            &mut lines,
        );
        for line in lines {
            tracing::warn!("{}", line.text);
        }
    }
}

/// An exception from the function: its type and message as the reason, the traceback for the log.
fn raised(py: Python<'_>, error: &PyErr) -> Failure {
    let kind = error.get_type(py).name().map(|n| n.to_string()).unwrap_or_else(|_| "an exception".into());
    let message = error.value(py).str().map(|s| s.to_string()).unwrap_or_default();
    let message: String = message.chars().take(MAX_MESSAGE_CHARS).collect();
    let reason = if message.is_empty() { format!("fn raised {kind}") } else { format!("fn raised {kind}: {message}") };
    let detail = error.traceback(py).and_then(|t| t.format().ok()).map(|t| {
        let tail: Vec<char> = t.chars().collect();
        tail[tail.len().saturating_sub(2000)..].iter().collect::<String>().replace('\n', " | ")
    });
    Failure { key: "python-raised", reason, detail }
}

/// The function's output as (F, G): a tuple `(F, G)` or `(F,)`, or `F` alone; a `G` of `None` is none.
fn split<'py>(
    output: &Bound<'py, PyAny>,
    f_name: &str,
) -> Result<(Bound<'py, PyAny>, Option<Bound<'py, PyAny>>), Failure> {
    let Ok(tuple) = output.cast::<PyTuple>() else { return Ok((output.clone(), None)) };
    let item = |i| tuple.get_item(i).map_err(|e| Failure::result(format!("fn's result: {e}")));
    match tuple.len() {
        1 => Ok((item(0)?, None)),
        2 => {
            let g = item(1)?;
            Ok((item(0)?, (!g.is_none()).then_some(g)))
        }
        n => Err(Failure::result(format!("fn returned a tuple of {n}; expected ({f_name}, G) or {f_name}"))),
    }
}

/// `(3, 2)`, `(3,)`, `()`, as numpy prints shapes.
fn shape_text(shape: &[usize]) -> String {
    match shape {
        [one] => format!("({one},)"),
        _ => format!("({})", shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    }
}

/// `value` as float64 numbers of `shape`, row by row; a last axis of length 1 may be left out.
fn values(py: Python<'_>, value: &Bound<'_, PyAny>, what: &str, shape: &[usize]) -> Result<Vec<f64>, Failure> {
    let not_numbers = |e: PyErr| Failure::result(format!("fn's {what} is not an array of numbers ({e})"));
    let kwargs = PyDict::new(py);
    kwargs.set_item("dtype", "float64").map_err(not_numbers)?;
    let array =
        py.import("numpy").and_then(|np| np.call_method("asarray", (value,), Some(&kwargs))).map_err(not_numbers)?;
    let array = array.extract::<PyReadonlyArrayDyn<'_, f64>>().map_err(not_numbers)?;
    let got = array.shape().to_vec();
    let fits = got == shape || (shape.last() == Some(&1) && got == shape[..shape.len() - 1]);
    if !fits {
        return Err(Failure::result(format!(
            "fn returned {what} of shape {}, expected {}",
            shape_text(&got),
            shape_text(shape)
        )));
    }
    Ok(array.as_array().iter().copied().collect())
}

impl Model for PyModel {
    fn interface(&self) -> Option<&ModelInterface> {
        Some(&self.interface)
    }

    /// One call per design, or with `batch` one per part of the batch split over `threads`; the
    /// calls run on up to `threads` threads, each taking the GIL for its call only (more than one
    /// pays only for a function that releases the GIL: I/O, sleeps, native code).
    fn evaluate(&self, spec: &ExternalSpec, candidates: &[Candidate<'_>], threads: usize) -> Vec<Evaluation> {
        let size = if self.batch { candidates.len().div_ceil(threads.max(1)).max(1) } else { 1 };
        let parts: Vec<&[Candidate<'_>]> = candidates.chunks(size).collect();
        let threads = threads.clamp(1, parts.len().max(1));
        if threads == 1 {
            return parts.iter().flat_map(|part| self.evaluate_part(spec, part)).collect();
        }
        // A pool of `threads` runners taking parts in turn: a slow part holds one thread.
        let next = AtomicUsize::new(0);
        let results: Vec<Mutex<Option<Vec<Evaluation>>>> = parts.iter().map(|_| Mutex::new(None)).collect();
        std::thread::scope(|scope| {
            for _ in 0..threads {
                scope.spawn(|| {
                    loop {
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(part) = parts.get(i) else { break };
                        let evaluated = self.evaluate_part(spec, part);
                        *results[i].lock().unwrap_or_else(|p| p.into_inner()) = Some(evaluated);
                    }
                });
            }
        });
        results
            .into_iter()
            .zip(&parts)
            .flat_map(|(slot, part)| {
                slot.into_inner()
                    .ok()
                    .flatten()
                    .unwrap_or_else(|| vec![Err("the Python model's runner panicked".into()); part.len()])
            })
            .collect()
    }
}

/// `(F, G, reasons)` of candidates scored through the model.
type Scored<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>, Vec<Option<String>>);

/// A model for Python: made (and checked) by `Problem` and `serve`, handed back to `optimize` and
/// `serve`.
#[pyclass(name = "_Model", module = "suspension_opt._native", frozen)]
pub struct NativeModel(pub Arc<PyModel>);

#[pymethods]
impl NativeModel {
    #[new]
    #[pyo3(signature = (name, function, variables, objectives, constraints, batch))]
    fn new(
        name: String,
        function: &Bound<'_, PyAny>,
        variables: Vec<(String, Option<f64>, Option<f64>)>,
        objectives: Vec<String>,
        constraints: Vec<String>,
        batch: bool,
    ) -> PyResult<Self> {
        PyModel::new(&name, function, variables, objectives, constraints, batch)
            .map(|m| Self(Arc::new(m)))
            .map_err(crate::errors::value_error)
    }

    #[getter]
    fn name(&self) -> &str {
        self.0.name()
    }

    #[getter]
    fn batch(&self) -> bool {
        self.0.batch()
    }

    /// `[(name, lower, upper)]` (`None` bounds for a variable given by name only).
    #[getter]
    fn variables(&self) -> Vec<(String, Option<f64>, Option<f64>)> {
        self.0.variables.iter().map(|(n, b)| (n.clone(), b.map(|b| b.0), b.map(|b| b.1))).collect()
    }

    #[getter]
    fn objectives(&self) -> Vec<String> {
        self.0.interface.objectives.clone()
    }

    #[getter]
    fn constraints(&self) -> Vec<String> {
        self.0.interface.constraints.clone()
    }

    /// Evaluates the rows of `x` through the model as a run does: `(F, G)` with NaN rows for failed
    /// candidates, and their reasons (`None` where it succeeded). For tests and checks.
    fn _evaluate<'py>(
        &self,
        py: Python<'py>,
        x: numpy::PyReadonlyArray2<'py, f64>,
        threads: usize,
    ) -> PyResult<Scored<'py>> {
        let rows: Vec<Vec<f64>> = x.as_array().rows().into_iter().map(|r| r.to_vec()).collect();
        let spec = ExternalSpec {
            name: self.0.name.clone(),
            variables: self
                .0
                .interface
                .variables
                .iter()
                .map(|n| ExternalVariable { name: n.clone(), lower: f64::MIN, upper: f64::MAX })
                .collect(),
            objectives: self.0.interface.objectives.clone(),
            constraints: self.0.interface.constraints.clone(),
        };
        if let Some(row) = rows.iter().find(|r| r.len() != spec.variables.len()) {
            return Err(crate::errors::value_error(format!(
                "x has {} columns; the model has {} variables",
                row.len(),
                spec.variables.len()
            )));
        }
        let model = self.0.clone();
        let results = py.detach(move || {
            let candidates: Vec<Candidate<'_>> =
                rows.iter().enumerate().map(|(i, x)| Candidate { generation: 0, index: i as u32, x }).collect();
            model.evaluate(&spec, &candidates, threads.max(1))
        });
        let (n_obj, n_con) = (self.0.interface.objectives.len(), self.0.interface.constraints.len());
        let mut f = Array2::from_elem((results.len(), n_obj), f64::NAN);
        let mut g = Array2::from_elem((results.len(), n_con), f64::NAN);
        let mut reasons = Vec::with_capacity(results.len());
        for (i, result) in results.into_iter().enumerate() {
            match result {
                Ok(scores) => {
                    f.row_mut(i).iter_mut().zip(&scores.objectives).for_each(|(to, v)| *to = *v);
                    g.row_mut(i).iter_mut().zip(&scores.constraints).for_each(|(to, v)| *to = *v);
                    reasons.push(None);
                }
                Err(reason) => reasons.push(Some(reason)),
            }
        }
        Ok((PyArray2::from_owned_array(py, f), PyArray2::from_owned_array(py, g), reasons))
    }
}
