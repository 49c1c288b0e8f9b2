//! `optimize`: the study `coordinator run` runs ([`run_study`]), on a thread of its own so that the
//! calling (Python) thread stays free to show progress and to answer Ctrl-C: the first sets the
//! study's stop flag (it ends after the generation under way, its front written and marked
//! stopped), a second raises `KeyboardInterrupt` at once.

use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};

use anyhow::{Context, Result, bail};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;

use common::problems::external::ModelSource;
use coordinator::config::ExternalConfig;
use coordinator::config::{ProblemName, RunConfig, SuspensionChoice};
use coordinator::run::HistoryRow;
use coordinator::study::{StudyEnd, StudyHooks, run_study_with};

use crate::errors::{bad_input, failure, panic_message};
use crate::interrupt::{self, Step};
use crate::pymodel::PyModel;
use crate::scenario::ScenarioArgs;

/// The base configuration: a TOML file, a table given as JSON (from a Python dict), or the defaults.
pub enum BaseConfig {
    Default,
    File(PathBuf),
    Json(String),
}

/// Where evaluations run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Mode {
    /// This process's threads (`--direct`).
    Direct,
    /// A worker on the coordinator's own Zenoh session (the CLI's default).
    InProcess,
    /// Workers on a router (`--connect`).
    Bus,
}

impl std::str::FromStr for Mode {
    type Err = anyhow::Error;
    fn from_str(name: &str) -> Result<Self> {
        match name {
            "direct" => Ok(Self::Direct),
            "in-process" => Ok(Self::InProcess),
            "bus" => Ok(Self::Bus),
            _ => bail!("unknown mode `{name}` (expected direct, in-process or bus)"),
        }
    }
}

/// The keywords of `optimize`; `None` leaves the base configuration's value.
pub struct OptimizeArgs {
    pub base: BaseConfig,
    pub problem: Option<String>,
    pub kind: Option<String>,
    pub pop: Option<usize>,
    pub generations: Option<usize>,
    pub seed: Option<u64>,
    pub pipeline: Option<usize>,
    /// `None`: the bus when `connect` is given, else direct.
    pub mode: Option<Mode>,
    pub connect: Vec<String>,
    pub zenoh_config: Option<PathBuf>,
    pub threads: Option<usize>,
    pub out: PathBuf,
    pub plots: Option<bool>,
    pub scenario: ScenarioArgs,
    /// A Python function as the problem's model (`Problem`): the problem is `external:NAME` with
    /// its interface, evaluated in this process.
    pub model: Option<Arc<PyModel>>,
}

/// The effective configuration, refused (naming the setting) before anything runs or is written,
/// with the checks `coordinator run` makes.
pub fn effective_config(args: &OptimizeArgs) -> Result<RunConfig> {
    let mut c = match &args.base {
        BaseConfig::Default => RunConfig::default(),
        BaseConfig::File(path) => RunConfig::load(path)?,
        BaseConfig::Json(text) => serde_json::from_str(text).context("config")?,
    };
    args.scenario.apply(&mut c)?;
    if let Some(name) = &args.problem {
        c.problem.name = name.parse()?;
    }
    if let Some(kind) = &args.kind {
        c.problem.suspension = kind.parse::<SuspensionChoice>()?;
    }
    if let Some(model) = &args.model {
        anyhow::ensure!(
            args.problem.is_none() && args.kind.is_none(),
            "a Problem is the whole problem: give no kind (nor another problem) with it"
        );
        c.problem.name = ProblemName::External(model.name().to_string());
        c.problem.external = Some(ExternalConfig {
            variables: model.bounded_variables()?,
            objectives: model.interface_names().objectives.clone(),
            constraints: model.interface_names().constraints.clone(),
        });
    }
    let o = &mut c.optimizer;
    o.pop_size = args.pop.unwrap_or(o.pop_size);
    o.generations = args.generations.unwrap_or(o.generations);
    o.seed = args.seed.unwrap_or(o.seed);
    o.pipeline = args.pipeline.unwrap_or(o.pipeline);
    let t = &mut c.transport;
    if args.zenoh_config.is_some() {
        t.bus.zenoh_config = args.zenoh_config.clone();
    }
    let mode = args.mode.unwrap_or(if args.connect.is_empty() { Mode::Direct } else { Mode::Bus });
    anyhow::ensure!(
        args.model.is_none() || mode == Mode::Direct,
        "a Problem's function is evaluated in this process (mode direct, not {mode:?}); for workers on a bus, serve it there (suspension_opt.serve or python -m suspension_opt.worker) and run the coordinator with connect="
    );
    match mode {
        Mode::Direct | Mode::InProcess => {
            if !args.connect.is_empty() {
                bail!("connect is given, so the mode is the bus (not {mode:?})");
            }
            t.direct = mode == Mode::Direct;
            t.bus.connect.clear();
            t.bus.listen.clear();
        }
        Mode::Bus => {
            t.direct = false;
            if !args.connect.is_empty() {
                t.bus.connect = args.connect.clone();
            }
            anyhow::ensure!(!t.bus.connect.is_empty(), "the bus mode needs a router: give connect=\"tcp/HOST:7447\"");
        }
    }
    // A Python function holds the GIL: one thread unless asked (for one that releases it).
    t.threads = args.threads.or(if args.model.is_some() { Some(1) } else { t.threads });
    c.output.dir = std::path::absolute(&args.out)?;
    c.output.plots = args.plots.unwrap_or(c.output.plots);
    c.output.checkpoint = None;
    c.optimizer.validate()?;
    anyhow::ensure!(
        c.problem.name != ProblemName::Suspension || c.objectives.objectives.len() >= 2,
        "give two or more objectives (got {})",
        c.objectives.objectives.len()
    );
    coordinator::jobs::jobs(&c)?;
    Ok(c)
}

/// What the study's thread reports.
enum Event {
    Generation { label: String, row: HistoryRow },
    Done(Result<StudyEnd>),
}

/// Starts the study on its own thread, external problems' models taken from `models` when given.
fn start(config: RunConfig, stop: Arc<AtomicBool>, models: Option<Arc<dyn ModelSource>>) -> Receiver<Event> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let progress = tx.clone();
        let observe = move |label: &str, row: &HistoryRow| {
            let _ = progress.send(Event::Generation { label: label.to_string(), row: row.clone() });
        };
        let hooks = StudyHooks { stop: &stop, quiet: true, tap: None, observer: Some(&observe) };
        let end = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            run_study_with(&config, None, &hooks, models.as_deref())
        }))
        .unwrap_or_else(|payload| Err(anyhow::anyhow!("internal error: {}", panic_message(&*payload))));
        let _ = tx.send(Event::Done(end));
    });
    rx
}

/// Runs the study; `on_event(name, payload)` hears `("generation", dict)` after every generation and
/// `("stopping", None)` on the first Ctrl-C. Returns whether the study was stopped early.
pub fn run(py: Python<'_>, args: &OptimizeArgs, on_event: Option<Bound<'_, PyAny>>) -> PyResult<bool> {
    let config = effective_config(args).map_err(bad_input)?;
    let generations = config.optimizer.generations;
    let stop = Arc::new(AtomicBool::new(false));
    let models = match &args.model {
        Some(m) => Some(Arc::new(m.registry().map_err(crate::errors::value_error)?) as Arc<dyn ModelSource>),
        None => None,
    };
    let events = start(config, stop.clone(), models);
    let mut callback_error: Option<PyErr> = None;
    let handle = |event: Event| -> PyResult<Step<Result<StudyEnd>>> {
        let (label, row) = match event {
            Event::Done(end) => return Ok(Step::Done(end)),
            Event::Generation { label, row } => (label, row),
        };
        if let (Some(callback), None) = (&on_event, &callback_error) {
            let payload = pyo3::types::PyDict::new(py);
            payload.set_item("label", label)?;
            payload.set_item("generation", row.generation)?;
            payload.set_item("generations", generations)?;
            payload.set_item("evaluations", row.evaluations)?;
            payload.set_item("hypervolume", row.hypervolume)?;
            payload.set_item("n_feasible", row.n_feasible)?;
            payload.set_item("elapsed_s", row.elapsed_s)?;
            match callback.call1(("generation", payload)) {
                // Ctrl-C seen by Python while it ran the callback: the wait handles it.
                Err(e) if e.is_instance_of::<PyKeyboardInterrupt>(py) => return Err(e),
                Err(e) => {
                    // The study ends after this generation; the error is raised then.
                    stop.store(true, Ordering::SeqCst);
                    callback_error = Some(e);
                }
                Ok(_) => {}
            }
        }
        Ok(Step::Wait)
    };
    let on_stop = || -> PyResult<()> {
        stop.store(true, Ordering::SeqCst);
        if let Some(callback) = &on_event {
            callback.call1(("stopping", py.None()))?;
        }
        Ok(())
    };
    // A second Ctrl-C raises at once: the study's thread stops after its generation, unwaited for.
    let (end, _) = interrupt::wait(py, "the study", events, handle, on_stop)?;
    if let Some(e) = callback_error {
        return Err(e);
    }
    match end.map_err(failure)? {
        StudyEnd::Finished => Ok(false),
        StudyEnd::Stopped => Ok(true),
    }
}
