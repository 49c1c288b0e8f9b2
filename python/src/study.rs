//! `optimize`: the study `coordinator run` runs ([`run_study`]), on a thread of its own so that the
//! calling (Python) thread stays free to show progress and to answer Ctrl-C: the first sets the
//! study's stop flag (it ends after the generation under way, its front written and marked
//! stopped), a second raises `KeyboardInterrupt` at once.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result, bail};
use pyo3::exceptions::PyKeyboardInterrupt;
use pyo3::prelude::*;

use coordinator::config::{ProblemName, RunConfig, SuspensionChoice};
use coordinator::run::HistoryRow;
use coordinator::study::{StudyEnd, StudyHooks, run_study};

use crate::errors::{bad_input, failure, panic_message};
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
    t.threads = args.threads.or(t.threads);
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

/// Starts the study on its own thread.
fn start(config: RunConfig, stop: Arc<AtomicBool>) -> Receiver<Event> {
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let progress = tx.clone();
        let observe = move |label: &str, row: &HistoryRow| {
            let _ = progress.send(Event::Generation { label: label.to_string(), row: row.clone() });
        };
        let hooks = StudyHooks { stop: &stop, quiet: true, tap: None, observer: Some(&observe) };
        let end = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| run_study(&config, None, &hooks)))
            .unwrap_or_else(|payload| Err(anyhow::anyhow!("internal error: {}", panic_message(&*payload))));
        let _ = tx.send(Event::Done(end));
    });
    rx
}

/// How often the waiting thread looks at Python's signals: Ctrl-C is answered within this.
const POLL: Duration = Duration::from_millis(100);

/// Runs the study; `on_event(name, payload)` hears `("generation", dict)` after every generation and
/// `("stopping", None)` on the first Ctrl-C. Returns whether the study was stopped early.
pub fn run(py: Python<'_>, args: &OptimizeArgs, on_event: Option<Bound<'_, PyAny>>) -> PyResult<bool> {
    let config = effective_config(args).map_err(bad_input)?;
    let generations = config.optimizer.generations;
    let stop = Arc::new(AtomicBool::new(false));
    // In a mutex: the receiver is not Sync, and the wait runs on this thread with the GIL released.
    let events = Mutex::new(start(config, stop.clone()));
    let mut callback_error: Option<PyErr> = None;
    let mut interrupted = false;
    // A KeyboardInterrupt raised inside the callback (Python checks signals as it runs it).
    let mut signal: Option<PyErr> = None;
    let end = loop {
        match py.detach(|| events.lock().unwrap_or_else(|p| p.into_inner()).recv_timeout(POLL)) {
            Ok(Event::Generation { label, row }) => {
                if let (Some(callback), None) = (&on_event, &callback_error) {
                    let payload = pyo3::types::PyDict::new(py);
                    payload.set_item("label", label)?;
                    payload.set_item("generation", row.generation)?;
                    payload.set_item("generations", generations)?;
                    payload.set_item("evaluations", row.evaluations)?;
                    payload.set_item("hypervolume", row.hypervolume)?;
                    payload.set_item("n_feasible", row.n_feasible)?;
                    payload.set_item("elapsed_s", row.elapsed_s)?;
                    if let Err(e) = callback.call1(("generation", payload)) {
                        if e.is_instance_of::<PyKeyboardInterrupt>(py) {
                            // Ctrl-C seen by Python while it ran the callback: handled below.
                            signal = Some(e);
                        } else {
                            // The study ends after this generation; the error is raised then.
                            stop.store(true, Ordering::SeqCst);
                            callback_error = Some(e);
                        }
                    }
                }
            }
            Ok(Event::Done(end)) => break end,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                break Err(anyhow::anyhow!("the study's thread ended without a word"));
            }
        }
        if let Some(e) = signal.take().or_else(|| py.check_signals().err()) {
            if !e.is_instance_of::<PyKeyboardInterrupt>(py) || interrupted {
                // A second Ctrl-C: the study's thread stops after its generation, unwaited for.
                return Err(e);
            }
            interrupted = true;
            stop.store(true, Ordering::SeqCst);
            if let Some(callback) = &on_event {
                callback.call1(("stopping", py.None()))?;
            }
        }
    };
    if let Some(e) = callback_error {
        return Err(e);
    }
    match end.map_err(failure)? {
        StudyEnd::Finished => Ok(false),
        StudyEnd::Stopped => Ok(true),
    }
}
