//! The stateless worker: finds a run on the bus, builds its problem, pulls leases of candidates,
//! evaluates them on all its threads and hands the results back with its next pulls.
//!
//! # Layout
//! - [`serving`] (its own crate): every decision, as a pure state machine.
//! - this module: the thin adapter that carries out the policy's actions on Zenoh and the
//!   evaluation threads, and turns what comes back into its events; it sleeps until the policy's
//!   next deadline or an event.
//! - `bus`: the queries (runs announced, a signed pull and its verified answer, a token).
//! - `probe`: runs looked at without joining them: metas verified and checked, the chosen one built.
//! - [`models`]: models of external problems by name (external programs; any [`common::problems::Model`]).
//! - [`session`]: how a process joins the bus, and the Zenoh configuration made from that
//!   (shared with the coordinator).
//! - [`logging`]: log output of both binaries.
//!
//! A worker keeps no state a run depends on: it holds the results of the leases it evaluated (up
//! to `max_unacked` batches) and the leases at hand (up to `max_leases_at_hand`), until the
//! coordinator acknowledges them. It survives a coordinator that dies (it goes back to looking for
//! a run, its results kept in case it returns) and a router that restarts (Zenoh reconnects; it
//! resends).

mod bus;
pub mod logging;
pub mod models;
mod probe;
pub mod session;

use std::future::Future;
use std::pin::Pin;
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use tokio::sync::mpsc;
use tracing::{info, warn};

use common::log_limit::{Level, LogLimiter};
use common::problems::Problem;
use protocol::identity::{self, Identity};
use protocol::keys;
use serving::{Action, Event, Serving, ServingSettings, Stopped};

/// How a worker serves.
#[derive(Clone, Debug)]
pub struct WorkerOptions {
    /// Evaluation threads (0 = one per core).
    pub threads: usize,
    /// Exit when the run it served ends.
    pub once: bool,
    /// Serve only this run id.
    pub run: Option<String>,
    /// Longest wait for one pull's reply.
    pub pull_timeout: Duration,
    /// A name for this worker in logs and tokens (default: host and process id).
    pub name: Option<String>,
    /// Serve diagnostic problems that abort the evaluating process on chosen designs (for testing
    /// deployments; a run from the bus could otherwise make every worker abort).
    pub allow_aborting_problems: bool,
    /// The most memory a run's problem may take to build, bytes: a run asking more is skipped
    /// before anything is built.
    pub memory_budget_bytes: f64,
    /// The serving policy's durations and bounds.
    pub serving: ServingSettings,
    /// Models of external problems, by name: a run of an external problem is served only with
    /// its model (and the same names).
    pub models: models::Models,
}

impl Default for WorkerOptions {
    fn default() -> Self {
        Self {
            threads: 0,
            once: false,
            run: None,
            pull_timeout: Duration::from_secs(10),
            name: None,
            allow_aborting_problems: false,
            memory_budget_bytes: 128e6,
            serving: ServingSettings::default(),
            models: models::Models::default(),
        }
    }
}

/// Why serving stopped.
#[derive(Debug, PartialEq, Eq)]
pub enum ServeEnd {
    /// Asked to stop (Ctrl-C, SIGTERM, or the in-process coordinator is done).
    Shutdown,
    /// `--once`: the run this worker served ended.
    RunEnded,
}

/// A run this worker cannot serve: another protocol version, a problem it cannot or may not
/// build, a lease out of bounds, or the coordinator refused it. With `--run` or `--once` this
/// ends the worker (exit status 2); otherwise the run is skipped and others are served.
#[derive(Debug, thiserror::Error)]
#[error("cannot serve run {run}: {reason}")]
pub struct Refused {
    pub run: String,
    pub reason: String,
}

/// A fresh key pair for this worker incarnation (from the OS's randomness) and its certified
/// name: host or `--name`, process id, and the key's fingerprint.
fn worker_identity(name: Option<&str>) -> (Identity, String) {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_string())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "worker".into());
    let base = name.map(str::to_string).unwrap_or(host);
    // [A-Za-z0-9._-], at most 32 characters: with the suffixes, a valid name of at most 64 bytes.
    let clean: String = base
        .chars()
        .take(32)
        .map(|c| if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' { c } else { '_' })
        .collect();
    let mut rng: rand::rngs::StdRng = rand::make_rng();
    let mut seed = [0u8; 32];
    rand::Rng::fill_bytes(&mut rng, &mut seed);
    let key = Identity::from_seed(&seed);
    let name = identity::worker_name(&format!("{clean}-{}", std::process::id()), &key.public());
    (key, name)
}

/// Serves runs until `shutdown` resolves (or, with `once`, the first run served ends).
pub async fn serve(
    session: zenoh::Session,
    options: WorkerOptions,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<ServeEnd> {
    let mut shutdown: Pin<Box<dyn Future<Output = ()> + Send>> = Box::pin(shutdown);
    let threads = if options.threads == 0 {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    } else {
        options.threads
    };
    let (key, name) = worker_identity(options.name.as_deref());
    info!(worker = %name, threads, "worker started");
    let me = serving::Identity {
        name: name.clone(),
        threads: threads as u32,
        pinned: options.run.clone(),
        once: options.once,
    };
    let mut machine = Serving::new(me, options.serving.clone(), rand::make_rng());
    let (inbox, mut arrivals) = mpsc::unbounded_channel::<Arrival>();
    let mut adapter = Adapter {
        session,
        key: Arc::new(key),
        name,
        threads,
        options,
        probed: probe::Probed::default(),
        built: None,
        problem: None,
        token: None,
        warnings: LogLimiter::new(Duration::from_secs(10)),
        inbox,
        start: Instant::now(),
    };
    let mut actions = Vec::new();
    machine.handle(adapter.start.elapsed(), Event::Tick, &mut actions);
    loop {
        for action in std::mem::take(&mut actions) {
            if let Some(end) = adapter.carry_out(action).await {
                return end;
            }
        }
        let now = adapter.start.elapsed();
        let sleep = machine.next_deadline(now).map_or(Duration::from_secs(3600), |t| t.saturating_sub(now));
        let event = tokio::select! {
            _ = shutdown.as_mut() => Event::Shutdown,
            Some(arrival) = arrivals.recv() => adapter.arrived(arrival),
            _ = tokio::time::sleep(sleep.max(Duration::from_millis(1))) => Event::Tick,
        };
        machine.handle(adapter.start.elapsed(), event, &mut actions);
    }
}

/// What comes back from the adapter's tasks.
enum Arrival {
    /// An event for the policy.
    Event(Event),
    /// A run's problem was built: kept here, its description goes to the policy.
    Built { run: String, outcome: Result<(Arc<dyn Problem>, serving::ProblemInfo), String> },
    /// Something others on the bus sent that did not verify: logged, rate-limited.
    Warning(&'static str, String),
}

/// Carries out the policy's actions; what comes back goes to the policy as events.
struct Adapter {
    session: zenoh::Session,
    key: Arc<Identity>,
    name: String,
    threads: usize,
    options: WorkerOptions,
    probed: probe::Probed,
    /// The problem built last, until its run is joined.
    built: Option<(String, Arc<dyn Problem>)>,
    /// The problem of the run being served.
    problem: Option<(String, Arc<dyn Problem>)>,
    token: Option<(String, zenoh::liveliness::LivelinessToken)>,
    warnings: LogLimiter,
    inbox: mpsc::UnboundedSender<Arrival>,
    start: Instant,
}

/// Sends events from the adapter's tasks.
#[derive(Clone)]
struct Events(mpsc::UnboundedSender<Arrival>);

impl Events {
    fn send(&self, event: Event) -> Result<(), ()> {
        self.0.send(Arrival::Event(event)).map_err(|_| ())
    }
}

impl Adapter {
    /// Takes in what a task sent back: the event for the policy.
    fn arrived(&mut self, arrival: Arrival) -> Event {
        match arrival {
            Arrival::Event(event) => event,
            Arrival::Built { run, outcome } => {
                let outcome = outcome.map(|(problem, info)| {
                    self.built = Some((run.clone(), problem));
                    info
                });
                Event::Built { run, outcome }
            }
            Arrival::Warning(reason, text) => {
                self.warn(reason, text);
                Event::Tick
            }
        }
    }

    /// Logs a line about what others on the bus sent, at most once per reason per 10 s.
    fn warn(&mut self, reason: &'static str, text: String) {
        let mut lines = Vec::new();
        self.warnings.log(self.start.elapsed(), Level::Warn, reason, || text, &mut lines);
        for line in lines {
            warn!("{}", line.text);
        }
    }

    /// Does what `action` asks; `Some` when serving is over.
    async fn carry_out(&mut self, action: Action) -> Option<Result<ServeEnd>> {
        let session = self.session.clone();
        let events = Events(self.inbox.clone());
        match action {
            Action::FindRuns => {
                tokio::spawn(async move {
                    let _ = events.send(Event::RunsFound(bus::find_runs(&session).await));
                });
            }
            Action::Probe(runs) => {
                let allowed = probe::Allowed {
                    aborting_problems: self.options.allow_aborting_problems,
                    memory_bytes: self.options.memory_budget_bytes,
                    models: self.options.models.clone(),
                };
                let probed = self.probed.clone();
                tokio::spawn(async move {
                    let _ = events.send(Event::Probed(probe::probe(&session, runs, &allowed, &probed).await));
                });
            }
            Action::Build(run) => {
                let meta = self.probed.take(&run);
                let inbox = self.inbox.clone();
                let models = self.options.models.clone();
                tokio::spawn(async move {
                    let outcome = match meta {
                        Some(meta) => probe::build(meta, models).await,
                        None => Err("its meta is no longer at hand".into()),
                    };
                    let _ = inbox.send(Arrival::Built { run, outcome });
                });
            }
            Action::Join(run) => {
                if let Some((built, problem)) = self.built.take()
                    && built == run
                {
                    self.problem = Some((run.clone(), problem));
                }
                match self.session.liveliness().declare_token(keys::worker(&run, &self.name)).await {
                    Ok(token) => self.token = Some((run, token)),
                    Err(e) => warn!(run = %run, "cannot announce this worker on the run: {e}"),
                }
            }
            Action::Leave(run) => {
                if self.token.as_ref().is_some_and(|(r, _)| *r == run) {
                    self.token = None;
                }
                if self.problem.as_ref().is_some_and(|(r, _)| *r == run) {
                    self.problem = None;
                }
            }
            Action::Pull(pull) => {
                let (key, timeout) = (self.key.clone(), self.options.pull_timeout);
                let inbox = self.inbox.clone();
                tokio::spawn(async move {
                    let (answer, warnings) = bus::pull(&session, &key, &pull, timeout).await;
                    let _ = events.send(Event::Answered { pull: pull.counter, answer });
                    for (reason, text) in warnings {
                        let _ = inbox.send(Arrival::Warning(reason, text));
                    }
                });
            }
            Action::Evaluate { lease, items } => {
                let Some((_, problem)) = self.problem.clone() else {
                    // No problem at hand (the run was left): nothing to evaluate it with.
                    return None;
                };
                let threads = self.threads;
                tokio::spawn(async move {
                    let started = Instant::now();
                    let results = evaluate(problem, items, threads).await;
                    let seconds = started.elapsed().as_secs_f64();
                    let _ = events.send(Event::Evaluated { lease, results, seconds });
                });
            }
            Action::CheckCoordinator(run) => {
                tokio::spawn(async move {
                    let alive = bus::coordinator_alive(&session, &run).await;
                    let _ = events.send(Event::CoordinatorChecked { run, alive });
                });
            }
            Action::Log(line) => match line.level {
                Level::Debug => tracing::debug!("{}", line.text),
                Level::Info => info!("{}", line.text),
                Level::Warn => warn!("{}", line.text),
            },
            Action::Stop(Stopped::Shutdown) => return Some(Ok(ServeEnd::Shutdown)),
            Action::Stop(Stopped::RunEnded) => return Some(Ok(ServeEnd::RunEnded)),
            Action::Stop(Stopped::Refused { run, reason }) => return Some(Err(Refused { run, reason }.into())),
        }
        None
    }
}

/// Evaluates a lease on `threads` threads with the engine `--direct` uses; results in lease order.
async fn evaluate(
    problem: Arc<dyn Problem>,
    items: Vec<protocol::WorkItem>,
    threads: usize,
) -> Vec<protocol::ResultItem> {
    tokio::task::spawn_blocking(move || {
        let candidates: Vec<common::problems::Candidate<'_>> = items
            .iter()
            .map(|w| common::problems::Candidate { generation: w.generation, index: w.index, x: &w.x })
            .collect();
        let evaluations = problem.evaluate_candidates(&candidates, threads);
        items
            .iter()
            .zip(evaluations)
            .map(|(w, evaluation)| protocol::ResultItem {
                generation: w.generation,
                index: w.index,
                evaluation: evaluation.map_err(protocol::bounded_reason),
            })
            .collect()
    })
    .await
    .unwrap_or_default()
}
