//! The Zenoh evaluator: the coordinator's end of the bus. It announces a run, serves its pulls
//! and tells the run loop each candidate's result, exactly once per (run, generation, candidate),
//! whatever the workers (or anyone else on the bus) do.
//!
//! # Layout
//! - [`dispatcher`]: every decision, as a pure state machine (events in, actions out, time as an
//!   argument): leases, deadlines, fair shares, the watchdog, what is refused and why.
//! - this module: the thin adapter that turns Zenoh queries and liveliness samples into the
//!   dispatcher's events and carries out its actions.

pub use ::dispatcher;
mod ledger;
mod publish;

use std::collections::HashMap;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::Result;
use tokio::sync::mpsc;
use tracing::{info, warn};
use zenoh::query::Query;
use zenoh::sample::SampleKind;

use common::problems::{Evaluation, ProblemSpec};
use protocol::identity::Identity;
use protocol::{self, RunMeta, WorkItem, keys};
use worker::session::payload_bytes;

use crate::evaluator::Evaluator;
use crate::optimizer::{Candidate, CandidateId};
use crate::tap::Tap;
use common::log_limit::Level;
use dispatcher::{Action, BusStatus, Dispatcher, Event, PullId};
pub use dispatcher::{BusCounters, DispatchSettings, ProblemShape};
use ledger::{Ledger, LedgerView};
use publish::LivePublisher;

enum Command {
    /// A generation's candidates; generations before `oldest` are no longer wanted.
    Generation {
        generation: u32,
        items: Vec<WorkItem>,
        oldest: u32,
    },
    Finish,
}

/// A recorded result: generation, candidate index, evaluation.
type Recorded = (u32, u32, Evaluation);

/// What the dispatcher task shares with the run loop.
#[derive(Default)]
struct Shared {
    counters: BusCounters,
    status: BusStatus,
    /// Per-worker counters for live viewers, refreshed by the adapter's tick.
    workers: Option<LedgerView>,
}

impl Shared {
    /// The bus section of a status: the counters and the workers.
    fn bus_section(&self) -> serde_json::Value {
        let mut bus = serde_json::to_value(&self.counters).unwrap_or_default();
        if let Some(w) = &self.workers {
            bus["workers"] = serde_json::to_value(w).unwrap_or_default();
        }
        bus
    }
}

/// The coordinator's end of the bus.
pub struct ZenohEvaluator {
    runtime: Arc<tokio::runtime::Runtime>,
    run: String,
    commands: mpsc::UnboundedSender<Command>,
    /// Results as the dispatcher records them (each candidate once).
    results: mpsc::UnboundedReceiver<Recorded>,
    shared: Arc<Mutex<Shared>>,
    dispatcher: Option<tokio::task::JoinHandle<()>>,
    meta: tokio::task::JoinHandle<()>,
    live: LivePublisher,
    live_task: tokio::task::JoinHandle<()>,
    _token: zenoh::liveliness::LivelinessToken,
    /// Kept open for as long as the run: the last handle's drop closes the session.
    _session: zenoh::Session,
}

/// A fresh identity for a run (its key from the OS's randomness: it names and certifies the run,
/// it does not steer it).
pub fn new_run_identity() -> Identity {
    let mut rng: rand_chacha::ChaCha20Rng = rand::make_rng();
    let mut seed = [0u8; 32];
    rand::Rng::fill_bytes(&mut rng, &mut seed);
    Identity::from_seed(&seed)
}

/// What a run on the bus is: who runs it, on what problem, dispatched how.
pub struct BusRun {
    /// The coordinator's key for this run; `run` is derived from it.
    pub identity: Arc<Identity>,
    pub run: String,
    pub problem: ProblemSpec,
    pub shape: ProblemShape,
    pub settings: DispatchSettings,
}

impl ZenohEvaluator {
    /// Announces a run on `session` and starts serving its pulls.
    pub fn start(
        runtime: Arc<tokio::runtime::Runtime>,
        session: zenoh::Session,
        bus_run: BusRun,
        tap: Option<Tap>,
    ) -> Result<Self> {
        let BusRun { identity, run, problem, shape, settings } = bus_run;
        let shared = Arc::new(Mutex::new(Shared::default()));
        let (commands, command_rx) = mpsc::unbounded_channel();
        let (results_tx, results) = mpsc::unbounded_channel();
        let digest = protocol::problem_digest(&problem);
        let meta = protocol::encode(&protocol::meta_message(
            &identity,
            &RunMeta { run: run.clone(), problem_digest: digest, problem },
        ));
        let client_of_router = settings.client_of_router;
        let machine = Dispatcher::new(run.clone(), digest, shape, settings, rand::make_rng());
        let (token, meta_task, dispatcher, live, live_task) = runtime.block_on(async {
            let zerr = |e: zenoh::Error| anyhow::anyhow!("{e}");
            // Bounded: a query holds its payload (at most the protocol's message limit).
            let pulls = session
                .declare_queryable(keys::pull(&run))
                .complete(true)
                .with(zenoh::handlers::FifoChannel::new(256))
                .await
                .map_err(zerr)?;
            let meta_queryable = session.declare_queryable(keys::meta(&run)).complete(true).await.map_err(zerr)?;
            let workers = session
                .liveliness()
                .declare_subscriber(keys::all_workers(&run))
                .history(true)
                .with(zenoh::handlers::FifoChannel::new(4096))
                .await
                .map_err(zerr)?;
            let (live, live_task) =
                LivePublisher::start(session.clone(), identity.clone(), run.clone(), meta.clone(), tap).await?;
            let meta_task = tokio::spawn(async move {
                while let Ok(query) = meta_queryable.recv_async().await {
                    let _ = query.reply(query.key_expr().clone(), meta.clone()).await;
                }
            });
            let adapter = Adapter {
                session: session.clone(),
                identity: identity.clone(),
                shared: shared.clone(),
                client_of_router,
                run: run.clone(),
                live: live.clone(),
            };
            let dispatcher = tokio::spawn(adapter.serve(machine, pulls, workers, command_rx, results_tx));
            // Announce the run last, once every queryable is in place.
            let token = session.liveliness().declare_token(keys::coordinator(&run)).await.map_err(zerr)?;
            anyhow::Ok((token, meta_task, dispatcher, live, live_task))
        })?;
        info!(run = %run, "run announced on the bus");
        Ok(Self {
            runtime,
            run,
            commands,
            results,
            shared,
            dispatcher: Some(dispatcher),
            meta: meta_task,
            live,
            live_task,
            _token: token,
            _session: session,
        })
    }

    pub fn counters(&self) -> BusCounters {
        self.shared.lock().expect("bus state lock").counters.clone()
    }

    fn status(&self) -> BusStatus {
        self.shared.lock().expect("bus state lock").status
    }
}

impl Evaluator for ZenohEvaluator {
    fn submit(&mut self, generation: u32, candidates: &[Candidate], oldest: u32) -> Result<()> {
        let items: Vec<WorkItem> =
            candidates.iter().map(|c| WorkItem { generation, index: c.id.index, x: c.x.clone() }).collect();
        self.commands
            .send(Command::Generation { generation, items, oldest })
            .map_err(|_| anyhow::anyhow!("the bus dispatcher has stopped"))
    }

    fn next_result(&mut self) -> Result<(CandidateId, Evaluation)> {
        let Some((generation, index, evaluation)) = self.runtime.block_on(self.results.recv()) else {
            anyhow::bail!("the bus dispatcher stopped while results were awaited");
        };
        Ok((CandidateId { generation, index }, evaluation))
    }

    fn describe(&self) -> String {
        format!("zenoh bus, run {}", self.run)
    }

    fn workers(&self) -> Option<usize> {
        Some(self.status().workers)
    }

    fn publish_status(&self, status: &serde_json::Value) {
        let mut status = status.clone();
        status["stalled"] = serde_json::Value::Bool(self.status().stalled);
        let bus = self.shared.lock().expect("bus state lock").bus_section();
        self.live.status(status, bus);
    }

    fn publish_front(&self, front: &serde_json::Value) {
        self.live.front(front);
    }

    fn report(&self) -> Option<serde_json::Value> {
        let mut value = serde_json::to_value(self.counters()).ok()?;
        value["run"] = serde_json::Value::String(self.run.clone());
        Some(value)
    }

    fn finish(&mut self) {
        let _ = self.commands.send(Command::Finish);
        if let Some(d) = self.dispatcher.take() {
            // Let the workers' next pulls see `Done`.
            let _ = self.runtime.block_on(async { tokio::time::timeout(Duration::from_secs(5), d).await });
        }
    }
}

impl Drop for ZenohEvaluator {
    fn drop(&mut self) {
        if let Some(d) = self.dispatcher.take() {
            d.abort();
        }
        self.meta.abort();
        self.live_task.abort();
        self.live.vanish();
    }
}

/// Turns Zenoh traffic into dispatcher events and carries out the dispatcher's actions.
struct Adapter {
    session: zenoh::Session,
    /// The run's key: every answer is signed with it.
    identity: Arc<Identity>,
    shared: Arc<Mutex<Shared>>,
    client_of_router: bool,
    run: String,
    live: LivePublisher,
}

impl Adapter {
    async fn serve(
        self,
        mut machine: Dispatcher,
        pulls: zenoh::query::Queryable<zenoh::handlers::FifoChannelHandler<Query>>,
        workers: zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>,
        mut commands: mpsc::UnboundedReceiver<Command>,
        results: mpsc::UnboundedSender<Recorded>,
    ) {
        let start = Instant::now();
        // Every pull handed to the dispatcher is answered by it, now or later: held until then.
        let mut queries: HashMap<PullId, Query> = HashMap::new();
        let mut next_pull = 0u64;
        let mut finished = false;
        // Viewers' worker rows are refreshed at most once a second; the dispatcher is woken when
        // it next has something to do.
        let mut refresh = tokio::time::interval(Duration::from_secs(1));
        let mut actions = Vec::new();
        let mut ledger = Ledger::default();
        let mut republish = (Duration::ZERO, false);
        // Answers of token checks come back here as worker names.
        let (found_tx, mut found) = mpsc::unbounded_channel::<String>();
        loop {
            let now = start.elapsed();
            let wake = machine.next_deadline(now).map_or(Duration::from_secs(3600), |t| t.saturating_sub(now));
            tokio::select! {
                Some(name) = found.recv() => {
                    machine.handle(start.elapsed(), Event::WorkerAppeared { name }, &mut actions);
                }
                query = pulls.recv_async() => {
                    let Ok(query) = query else { break };
                    let pull = PullId(next_pull);
                    next_pull += 1;
                    let bytes = query.payload().map(|p| payload_bytes(p).into_owned()).unwrap_or_default();
                    let size = bytes.len();
                    let message = protocol::decode(&bytes);
                    drop(bytes);
                    queries.insert(pull, query);
                    machine.handle(start.elapsed(), Event::Pull { pull, message, bytes: size }, &mut actions);
                }
                sample = workers.recv_async() => {
                    let Ok(sample) = sample else { break };
                    let Some(name) = keys::worker_of(sample.key_expr().as_str()).map(str::to_string) else { continue };
                    let event = match sample.kind() {
                        SampleKind::Put => Event::WorkerAppeared { name },
                        SampleKind::Delete => Event::WorkerVanished { name, router_lost: self.router_lost().await },
                    };
                    match &event {
                        Event::WorkerAppeared { name } => ledger.appeared(start.elapsed(), name),
                        Event::WorkerVanished { name, router_lost } => ledger.vanished(name, *router_lost),
                        _ => {}
                    }
                    machine.handle(start.elapsed(), event, &mut actions);
                }
                command = commands.recv(), if !finished => {
                    let event = match command {
                        Some(Command::Generation { generation, items, oldest }) => {
                            Event::Generation { generation, items, oldest }
                        }
                        Some(Command::Finish) | None => {
                            finished = true;
                            ledger.finish();
                            Event::Finish
                        }
                    };
                    machine.handle(start.elapsed(), event, &mut actions);
                }
                _ = tokio::time::sleep(wake.max(Duration::from_millis(1))) => {
                    machine.handle(start.elapsed(), Event::Tick, &mut actions);
                }
                _ = refresh.tick() => {
                    machine.handle(start.elapsed(), Event::Tick, &mut actions);
                    self.refresh_workers(&mut ledger, start.elapsed(), &mut republish, false);
                }
            }
            actions.iter().for_each(|a| ledger.action(start.elapsed(), a));
            if machine.is_done(start.elapsed()) {
                // The last time, whatever the period: viewers keep the final counts.
                self.refresh_workers(&mut ledger, start.elapsed(), &mut republish, true);
                self.carry_out(&mut actions, &mut queries, &results, &found_tx).await;
                break;
            }
            self.carry_out(&mut actions, &mut queries, &results, &found_tx).await;
            let mut shared = self.shared.lock().expect("bus state lock");
            shared.counters.clone_from(machine.counters());
            shared.status = machine.status();
        }
    }

    async fn carry_out(
        &self,
        actions: &mut Vec<Action>,
        queries: &mut HashMap<PullId, Query>,
        results: &mpsc::UnboundedSender<Recorded>,
        found: &mpsc::UnboundedSender<String>,
    ) {
        for action in actions.drain(..) {
            match action {
                Action::Reply { pull, answer } => {
                    if let Some(q) = queries.remove(&pull) {
                        let bytes = protocol::encode(&protocol::answer_message(&self.identity, &answer));
                        let _ = q.reply(q.key_expr().clone(), bytes).await;
                    }
                }
                Action::RefuseUnreadable { pull, reason } => {
                    if let Some(q) = queries.remove(&pull) {
                        let _ = q.reply_err(reason).await;
                    }
                }
                Action::Drop { pull } => {
                    // Dropped unanswered: its sender's query ends empty.
                    queries.remove(&pull);
                }
                Action::Record { generation, index, evaluation, .. } => {
                    let _ = results.send((generation, index, evaluation));
                }
                Action::Log(line) => match line.level {
                    Level::Debug => tracing::debug!("{}", line.text),
                    Level::Info => info!("{}", line.text),
                    Level::Warn => warn!("{}", line.text),
                },
                Action::CheckToken { name } => {
                    // Off the loop: a liveliness query takes a round trip.
                    let (session, key, found) = (self.session.clone(), keys::worker(&self.run, &name), found.clone());
                    tokio::spawn(async move {
                        let Ok(replies) = session.liveliness().get(key).timeout(Duration::from_secs(2)).await else {
                            return;
                        };
                        while let Ok(reply) = replies.recv_async().await {
                            if reply.result().is_ok() {
                                let _ = found.send(name);
                                return;
                            }
                        }
                    });
                }
                Action::Stalled => {
                    let bus = self.shared.lock().expect("bus state lock").bus_section();
                    self.live.republish(bus, true);
                }
            }
        }
    }

    /// Refreshes the workers shown in statuses when they changed, and then republishes the last
    /// status with them, at most once a second: viewers see workers come and go between
    /// generations. `republish` holds when that was last done and whether it is owed.
    fn refresh_workers(&self, ledger: &mut Ledger, now: Duration, republish: &mut (Duration, bool), last: bool) {
        if ledger.take_changed() {
            self.shared.lock().expect("bus state lock").workers = Some(ledger.view(now));
            republish.1 = true;
        }
        if !republish.1 || (now.saturating_sub(republish.0) < Duration::from_secs(1) && !last) {
            return;
        }
        *republish = (now, false);
        let bus = self.shared.lock().expect("bus state lock").bus_section();
        self.live.republish(bus, false);
    }

    /// True when this coordinator is a client that has lost its router: then workers vanish from
    /// its view without having died.
    async fn router_lost(&self) -> bool {
        self.client_of_router && self.session.info().routers_zid().await.next().is_none()
    }
}
