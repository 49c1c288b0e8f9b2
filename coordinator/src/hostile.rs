//! Hostile clients that speak protocol v4 over a Zenoh session: the attacks the bus is built to
//! withstand, written once for `coordinator bench --part hostile` (which measures what they cost)
//! and for `tests/tests/hostile.rs` (which checks what they cannot do). They hold no key but
//! their own: a name they certify themselves, runs of their own, pulls and answers they sign.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use common::problems::ProblemSpec;
use protocol::identity::{self, Identity};
use protocol::{Answer, LeaseId, Message, Pull, Reply, ResultBatch, ResultItem, RunMeta, keys};
use zenoh::query::{ConsolidationMode, QueryTarget};

/// A fresh key pair from the OS's randomness (as a new identity is free to make).
pub fn fresh_identity() -> Identity {
    crate::bus::new_run_identity()
}

/// What a pull claims about its worker.
#[derive(Clone, Copy, Debug)]
pub struct Claim {
    pub digest: u64,
    pub threads: u32,
    pub seconds_per_candidate: f64,
}

impl Claim {
    pub fn plain(digest: u64) -> Self {
        Self { digest, threads: 1, seconds_per_candidate: 0.0 }
    }
}

/// A worker identity an attacker made for itself: a name its own key certifies, and a counter.
pub struct Forger {
    identity: Identity,
    pub name: String,
    counter: AtomicU64,
}

impl Forger {
    pub fn new(label: &str) -> Arc<Self> {
        let identity = fresh_identity();
        let name = identity::worker_name(label, &identity.public());
        Arc::new(Self { identity, name, counter: AtomicU64::new(0) })
    }

    /// A signed pull under this forger's own name, or `as_name` (which its key does not certify);
    /// its counter and bytes.
    pub fn pull(&self, run: &str, claim: Claim, results: Option<ResultBatch>, as_name: Option<&str>) -> (u64, Vec<u8>) {
        let counter = self.counter.fetch_add(1, Ordering::SeqCst) + 1;
        let pull = Pull {
            run: run.into(),
            worker: as_name.unwrap_or(&self.name).into(),
            counter,
            threads: claim.threads,
            problem_digest: claim.digest,
            seconds_per_candidate: claim.seconds_per_candidate,
            wants_work: true,
            results,
        };
        (counter, protocol::encode(&protocol::pull_message(&self.identity, &pull)))
    }
}

/// Sends a pull's bytes to a run's pull key: the answers that open for this worker and pull.
pub async fn send(
    session: &zenoh::Session,
    run: &str,
    (worker, counter): (&str, u64),
    bytes: Vec<u8>,
    timeout: Duration,
) -> Vec<Answer> {
    let Ok(replies) = session
        .get(keys::pull(run))
        .payload(bytes)
        .target(QueryTarget::All)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout)
        .await
    else {
        return vec![];
    };
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result()
            && let Ok(a) = protocol::open_answer(run, worker, counter, &s.payload().to_bytes())
        {
            out.push(a);
        }
    }
    out
}

/// The runs announced on the bus (their coordinators' liveliness tokens).
pub async fn runs(session: &zenoh::Session) -> Vec<String> {
    let Ok(replies) = session.liveliness().get(keys::all_coordinators()).await else { return vec![] };
    let mut runs = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result()
            && let Some(run) = keys::run_of_coordinator(s.key_expr().as_str())
        {
            runs.push(run.to_string());
        }
    }
    runs
}

/// The digest a worker would send: the run's meta, opened as a worker opens it.
pub async fn digest_of(session: &zenoh::Session, run: &str) -> Option<u64> {
    let replies = session.get(keys::meta(run)).target(QueryTarget::All).await.ok()?;
    while let Ok(r) = replies.recv_async().await {
        if let Ok(s) = r.result()
            && let Ok(m) = protocol::open_meta(run, &s.payload().to_bytes())
        {
            return Some(m.problem_digest);
        }
    }
    None
}

/// Background tasks that end when this is dropped (and the tokens they hold with them).
#[derive(Default)]
pub struct Attack {
    stop: Arc<AtomicBool>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
    _tokens: Vec<zenoh::liveliness::LivelinessToken>,
}

impl Attack {
    fn spawn(&mut self, task: impl std::future::Future<Output = ()> + Send + 'static) {
        self.tasks.push(tokio::spawn(task));
    }
}

impl Drop for Attack {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in &self.tasks {
            t.abort();
        }
    }
}

/// A liveliness token on a run for `name`, as a worker declares.
async fn token(session: &zenoh::Session, run: &str, name: &str) -> Option<zenoh::liveliness::LivelinessToken> {
    session.liveliness().declare_token(keys::worker(run, name)).await.ok()
}

/// `n` fresh identities with tokens that claim to be fast, take every lease they get and never
/// hand a result back. `leased` counts the leases they got.
pub async fn absorbers(session: &zenoh::Session, run: &str, digest: u64, n: usize, leased: Arc<AtomicU64>) -> Attack {
    let mut attack = Attack::default();
    for i in 0..n {
        let f = Forger::new(&format!("absorber{i}"));
        attack._tokens.extend(token(session, run, &f.name).await);
        let (session, run, stop, leased) = (session.clone(), run.to_string(), attack.stop.clone(), leased.clone());
        attack.spawn(async move {
            while !stop.load(Ordering::SeqCst) {
                let claim = Claim { digest, threads: 64, seconds_per_candidate: 1e-6 };
                let (counter, bytes) = f.pull(&run, claim, None, None);
                for a in send(&session, &run, (&f.name, counter), bytes, Duration::from_secs(2)).await {
                    if matches!(a.reply, Reply::Lease { .. }) {
                        leased.fetch_add(1, Ordering::SeqCst);
                    }
                }
            }
        });
    }
    attack
}

/// `n` identities (every other one with a token) that pull as fast as the router lets them.
pub async fn flood(session: &zenoh::Session, run: &str, digest: u64, n: usize) -> Attack {
    let mut attack = Attack::default();
    for i in 0..n {
        let f = Forger::new(&format!("flood{i}"));
        if i % 2 == 0 {
            attack._tokens.extend(token(session, run, &f.name).await);
        }
        let (session, run, stop) = (session.clone(), run.to_string(), attack.stop.clone());
        attack.spawn(async move {
            while !stop.load(Ordering::SeqCst) {
                let (counter, bytes) = f.pull(&run, Claim::plain(digest), None, None);
                send(&session, &run, (&f.name, counter), bytes, Duration::from_millis(500)).await;
            }
        });
    }
    attack
}

/// `n` pulls of about `bytes` each (results of a lease never issued, padded) sent at once from
/// 50 identities with tokens; returns when all are answered or timed out.
pub async fn held_pulls(session: &zenoh::Session, run: &str, digest: u64, n: usize, bytes: usize) -> Attack {
    let mut attack = Attack::default();
    let forgers: Vec<_> = (0..50).map(|i| Forger::new(&format!("held{i}"))).collect();
    for f in &forgers {
        attack._tokens.extend(token(session, run, &f.name).await);
    }
    let mut pending = Vec::new();
    for i in 0..n {
        let f = forgers[i % forgers.len()].clone();
        let padding = ResultBatch {
            lease: LeaseId(7),
            items: vec![ResultItem { generation: 1, index: 0, evaluation: Err("x".repeat(bytes)) }],
        };
        let (counter, payload) = f.pull(run, Claim::plain(digest), Some(padding), None);
        let (session, run) = (session.clone(), run.to_string());
        pending.push(tokio::spawn(async move {
            send(&session, &run, (&f.name, counter), payload, Duration::from_secs(10)).await;
        }));
    }
    for p in pending {
        let _ = p.await;
    }
    attack
}

/// What a fake run answers to a pull.
pub type Answers = Arc<dyn Fn(&Pull) -> Reply + Send + Sync>;

/// A fake run: a valid id its own key certifies, a signed meta of `problem`, and a pull queryable
/// that answers each pull with `answers` (signed, addressed to the pull), or none at all.
pub async fn fake_run(session: &zenoh::Session, problem: ProblemSpec, answers: Option<Answers>) -> (String, Attack) {
    let key = Arc::new(fresh_identity());
    let run = identity::run_id("open", &key.public());
    let meta = protocol::encode(&protocol::meta_message(
        &key,
        &RunMeta { run: run.clone(), problem_digest: protocol::problem_digest(&problem), problem },
    ));
    let mut attack = Attack::default();
    if let Ok(m) = session.declare_queryable(keys::meta(&run)).await {
        attack.spawn(async move {
            while let Ok(q) = m.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), meta.clone()).await;
            }
        });
    }
    if let Some(answers) = answers
        && let Ok(p) = session.declare_queryable(keys::pull(&run)).await
    {
        let run = run.clone();
        attack.spawn(async move {
            while let Ok(q) = p.recv_async().await {
                let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                if let Some(bytes) = answer_to(&key, &run, &bytes, |pull| answers(pull)) {
                    let _ = q.reply(q.key_expr().clone(), bytes).await;
                }
            }
        });
    }
    if let Ok(t) = session.liveliness().declare_token(keys::coordinator(&run)).await {
        attack._tokens.push(t);
    }
    (run, attack)
}

/// The answer that `key` signs, as run `run`'s coordinator would address it, to the pull in
/// `bytes` (acknowledging what it carried), saying what `reply` makes of the pull; None when the
/// bytes are not a pull.
pub fn answer_to(key: &Identity, run: &str, bytes: &[u8], reply: impl FnOnce(&Pull) -> Reply) -> Option<Vec<u8>> {
    let Ok(Message::Pull(signed)) = protocol::decode(bytes) else { return None };
    let pull = signed.peek::<Pull>().ok()?;
    let answer = Answer {
        run: run.into(),
        worker: pull.worker.clone(),
        pull: pull.counter,
        acked: pull.results.as_ref().map(|r| r.lease),
        reply: reply(&pull),
    };
    Some(protocol::encode(&protocol::answer_message(key, &answer)))
}

/// Answers that hand out endless work: leases of 8 candidates at `x` (generation 1).
pub fn endless_work(x: Vec<f64>) -> Answers {
    let lease = AtomicU64::new(1);
    Arc::new(move |_pull: &Pull| Reply::Lease {
        lease: LeaseId(lease.fetch_add(1, Ordering::SeqCst) as u128),
        items: (0..8).map(|index| protocol::WorkItem { generation: 1, index, x: x.clone() }).collect(),
    })
}

/// A problem within the wire budget whose roads need more memory than a worker's default budget
/// (two roads of 1.9 million steps each, about 240 MB).
pub fn heavy_problem() -> ProblemSpec {
    let mut scenario = common::simulate::Scenario::default();
    scenario.sim.t_end_s = 190.0;
    scenario.sim.dt_s = 1e-4;
    ProblemSpec::Suspension(Box::new(common::problems::SuspensionSpec {
        kind: common::design::SuspensionKind::Passive,
        robust: Some(common::problems::Robust { roads: vec![scenario.road.clone()], aggregate: Default::default() }),
        scenario,
        design_space: Default::default(),
        objectives: vec![common::metrics::Metric::MAX_SEAT_ACC, common::metrics::Metric::MAX_ROLL],
        constraints: common::metrics::ConstraintSpec::paper(),
    }))
}
