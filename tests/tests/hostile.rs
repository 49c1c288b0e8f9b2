//! A participant that lies, for real: a hostile client written here speaks protocol v4 directly
//! over Zenoh, behind a real zenohd 1.10.2 (open: no roles, so it can do everything a coordinator
//! or a worker could), against a real coordinator and an honest worker process. One test per
//! attack; each run must exit 0 in bounded time with the front of the `--direct` run of the same
//! seed, and front.json must show that the attack was seen. The times printed are for reading
//! (`cargo test ... -- --nocapture`); the dispatcher's own model tests bound them.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use common::problems::{Benchmark, Diagnostic, ProblemSpec, Scores};
use coordinator::hostile::{self, Claim, Forger, fresh_identity, send};
use end_to_end::*;
use protocol::identity;
use protocol::{self, LeaseId, Message, Pull, Refusal, Reply, ResultBatch, ResultItem, RunMeta, keys};

const LONG: Duration = Duration::from_secs(120);
/// The run the issue broke: ZDT1, pop 20, 10 generations, one honest worker.
const ZDT1: &[&str] = &["--problem", "zdt1", "--pop", "20", "--generations", "10", "--seed", "19"];
/// A run long enough (about 2 s of one thread's compute: 400 candidates of 5 ms) for an attacker
/// that reacts to what it sees on the bus.
const SLOW: &[&str] = &[
    "--problem",
    "diagnostic",
    "--diagnostic-vars",
    "3",
    "--diagnostic-busy-us",
    "5000",
    "--pop",
    "40",
    "--generations",
    "10",
    "--seed",
    "23",
];

/// The hostile client: one Zenoh session to the router.
struct Hostile {
    rt: tokio::runtime::Runtime,
    session: zenoh::Session,
}

impl Hostile {
    fn connect(endpoint: &str) -> Self {
        let rt = tokio::runtime::Runtime::new().unwrap();
        let session = rt.block_on(async {
            let mut c = zenoh::Config::default();
            c.insert_json5("mode", "\"client\"").unwrap();
            c.insert_json5("connect/endpoints", &format!("[\"{endpoint}\"]")).unwrap();
            c.insert_json5("scouting/multicast/enabled", "false").unwrap();
            // A loaded machine may miss the first handshake: retry a few times.
            for attempt in 1.. {
                match zenoh::open(c.clone()).await {
                    Ok(s) => return s,
                    Err(e) if attempt < 10 => eprintln!("hostile client: {e}; retrying"),
                    Err(e) => panic!("hostile client cannot connect to {endpoint}: {e}"),
                }
                tokio::time::sleep(Duration::from_millis(300)).await;
            }
            unreachable!()
        });
        Self { rt, session }
    }

    /// The runs on the bus, as anyone can find them: their coordinators' liveliness tokens.
    fn runs(&self) -> Vec<String> {
        self.rt.block_on(hostile::runs(&self.session))
    }

    /// The first run whose id its coordinator's key certifies (not one of the attacker's own).
    fn run_id(&self, not: &[String]) -> String {
        let deadline = Instant::now() + LONG;
        loop {
            if let Some(run) = self.runs().into_iter().find(|r| !not.contains(r)) {
                return run;
            }
            assert!(Instant::now() < deadline, "no run appeared");
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    /// A liveliness token on any key: what a worker (or a coordinator) declares.
    fn token(&self, key: &str) -> zenoh::liveliness::LivelinessToken {
        self.rt.block_on(async { self.session.liveliness().declare_token(key.to_string()).await.unwrap() })
    }
}

/// The digest a worker would send: the run's meta, fetched and opened as a worker would.
fn digest_of(h: &Hostile, run: &str) -> u64 {
    h.rt.block_on(hostile::digest_of(&h.session, run)).expect("the run's meta")
}

/// A run under attack: zenohd, the coordinator; the attack starts (with the run id) before the
/// honest worker joins and may keep going in the background until `stop` is set.
struct Scenario {
    dir: std::path::PathBuf,
    endpoint: String,
    _router: Proc,
    coordinator: Proc,
    hostile: Hostile,
    run: String,
    digest: u64,
}

impl Scenario {
    fn start(name: &str, args: &[&str]) -> Self {
        let dir = scratch(name);
        let endpoint = endpoint(free_port());
        let router = zenohd(&endpoint, None, &dir, "zenohd");
        let hostile = Hostile::connect(&endpoint);
        Self::with_router(dir, endpoint, router, hostile, args, &[])
    }

    /// The coordinator started on a router the attacker is already on (`not`: its own runs).
    fn with_router(
        dir: std::path::PathBuf,
        endpoint: String,
        router: Proc,
        hostile: Hostile,
        args: &[&str],
        not: &[String],
    ) -> Self {
        let out = dir.join("bus");
        let mut all = vec!["run", "--connect", &endpoint, "--out", out.to_str().unwrap(), "--no-plots"];
        all.extend(args);
        let coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator");
        let run = hostile.run_id(not);
        let digest = digest_of(&hostile, &run);
        Self { dir, endpoint, _router: router, coordinator, hostile, run, digest }
    }

    fn honest_worker(&self, name: &str) -> Proc {
        Proc::spawn("worker", &["--connect", &self.endpoint, "--threads", "1", "--name", name], &self.dir, name)
    }

    /// Waits for the run to end (exit 0, bounded time), checks its front against the direct
    /// run's, and returns its transport counters and the coordinator's peak memory.
    fn finish(mut self, args: &[&str], stop: &AtomicBool) -> (serde_json::Value, u64, String) {
        let (code, peak) = self.coordinator.wait_sampling_memory(LONG);
        stop.store(true, Ordering::SeqCst);
        assert_eq!(code, Some(0), "{}", self.coordinator.log_text());
        let mut direct = args.to_vec();
        direct.push("--no-plots");
        assert_eq!(
            front_csv(&self.dir.join("bus")),
            direct_front(&direct, &self.dir.join("direct")),
            "the front differs from the direct run's"
        );
        (front_json(&self.dir.join("bus"))["transport"].clone(), peak, self.coordinator.log_text())
    }
}

fn count(transport: &serde_json::Value, path: &[&str]) -> u64 {
    path.iter().fold(transport, |v, k| &v[*k]).as_u64().unwrap_or(0)
}

/// Runs `attack` on the hostile session in the background until `stop`.
fn in_background<F, Fut>(s: &Scenario, stop: &Arc<AtomicBool>, attack: F)
where
    F: FnOnce(zenoh::Session, String, Arc<AtomicBool>) -> Fut,
    Fut: std::future::Future<Output = ()> + Send + 'static,
{
    s.hostile.rt.spawn(attack(s.hostile.session.clone(), s.run.clone(), stop.clone()));
}

/// Runs the futures concurrently (each a Zenoh get) and waits for all.
async fn futures_join<F>(futures: Vec<F>)
where
    F: std::future::Future + Send + 'static,
    F::Output: Send,
{
    let handles: Vec<_> = futures.into_iter().map(tokio::spawn).collect();
    for h in handles {
        let _ = h.await;
    }
}

/// The time of the same run without an attack (for the printed comparison).
fn baseline(name: &str, args: &[&str]) -> Duration {
    let s = Scenario::start(name, args);
    let started = Instant::now();
    let _honest = s.honest_worker("honest");
    s.finish(args, &AtomicBool::new(false));
    started.elapsed()
}

#[test]
fn absurd_claims_and_a_hoarder_with_a_token_neither_crash_nor_stall_the_run() {
    let s = Scenario::start("absurd", SLOW);
    let mallory = Forger::new("mallory");
    let _token = s.hostile.token(&keys::worker(&s.run, &mallory.name));
    let stop = Arc::new(AtomicBool::new(false));
    let digest = s.digest;
    in_background(&s, &stop, move |session, run, stop| async move {
        let claims = [f64::NAN, -1.0, f64::NEG_INFINITY, 1e300, 1e15, f64::MAX, f64::INFINITY];
        while !stop.load(Ordering::SeqCst) {
            for spc in claims {
                // Takes whatever lease it gets and never hands it back; never waits for answers.
                let claim = Claim { digest, threads: u32::MAX, seconds_per_candidate: spc };
                let (counter, bytes) = mallory.pull(&run, claim, None, None);
                let (session, run, name) = (session.clone(), run.clone(), mallory.name.clone());
                tokio::spawn(
                    async move { send(&session, &run, (&name, counter), bytes, Duration::from_secs(2)).await },
                );
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(SLOW, &stop);
    assert!(count(&t, &["refused", "bad-number"]) > 0, "{t}");
    assert_eq!(count(&t, &["results"]), 400, "{t}");
}

#[test]
fn ten_fresh_identities_that_keep_their_leases_only_delay_the_run_by_their_small_deadlines() {
    let normal = baseline("absorb-none", ZDT1);
    let s = Scenario::start("absorb-ten", ZDT1);
    let leased = Arc::new(AtomicU64::new(0));
    let _attack = s.hostile.rt.block_on(hostile::absorbers(&s.hostile.session, &s.run, s.digest, 10, leased.clone()));
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    let attacked = started.elapsed();
    eprintln!("10 absorbing identities: {attacked:?} against {normal:?} without ({:.1}x)", ratio(attacked, normal));
    assert!(leased.load(Ordering::SeqCst) > 0, "the absorbers never got a lease, so nothing was tested");
    assert!(count(&t, &["copied_from_unproven"]) + count(&t, &["requeued_deadline"]) > 0, "{t}");
}

fn ratio(a: Duration, b: Duration) -> f64 {
    a.as_secs_f64() / b.as_secs_f64().max(1e-3)
}

#[test]
fn two_hundred_rogue_pullers_are_rate_limited_and_the_front_is_intact() {
    let s = Scenario::start("flood", ZDT1);
    let _attack = s.hostile.rt.block_on(hostile::flood(&s.hostile.session, &s.run, s.digest, 200));
    std::thread::sleep(Duration::from_millis(500));
    let started = Instant::now();
    let _honest = s.honest_worker("honest");
    let (t, peak, log) = s.finish(ZDT1, &AtomicBool::new(false));
    eprintln!(
        "200 rogue pullers: {:?}, coordinator peak {:.1} MB, log {} bytes",
        started.elapsed(),
        peak as f64 / 1e6,
        log.len()
    );
    assert!(count(&t, &["dropped_pulls"]) + count(&t, &["refused", "no-token"]) > 0, "{t}");
    assert!(log.len() < 64 << 10, "coordinator log of {} bytes", log.len());
}

#[test]
fn a_thousand_held_pulls_of_250_kb_do_not_bloat_the_coordinator() {
    let s = Scenario::start("held", ZDT1);
    let _attack = s.hostile.rt.block_on(hostile::held_pulls(&s.hostile.session, &s.run, s.digest, 1000, 250_000));
    let _honest = s.honest_worker("honest");
    let (t, peak, _) = s.finish(ZDT1, &AtomicBool::new(false));
    eprintln!("1,000 pulls of 250 kB: coordinator peak {:.1} MB", peak as f64 / 1e6);
    assert!(peak < 64 << 20, "coordinator peak memory {} MB", peak >> 20);
    assert!(count(&t, &["refused", "unknown-lease"]) + count(&t, &["dropped_pulls"]) > 0, "{t}");
}

#[test]
fn results_forged_under_another_workers_name_and_a_lease_never_issued_are_refused() {
    let s = Scenario::start("forged", SLOW);
    // The victim's name, as soon as its token appears (forging starts before, under its own).
    let (session, run) = (s.hostile.session.clone(), s.run.clone());
    let tokens = s.hostile.rt.block_on(async {
        session.liveliness().declare_subscriber(keys::all_workers(&run)).history(true).await.unwrap()
    });
    let stop = Arc::new(AtomicBool::new(false));
    let forged_as_victim = Arc::new(AtomicBool::new(false));
    let as_victim = forged_as_victim.clone();
    let forger = Forger::new("somebody");
    let _token = s.hostile.token(&keys::worker(&s.run, &forger.name));
    let digest = s.digest;
    in_background(&s, &stop, move |session, run, stop| async move {
        let mut victim: Option<String> = None;
        let mut lease = 1u128;
        while !stop.load(Ordering::SeqCst) {
            if let Ok(Some(sample)) = tokens.try_recv()
                && let Some(name) = keys::worker_of(sample.key_expr().as_str())
                && name != forger.name
            {
                victim = Some(name.to_string());
            }
            lease += 1;
            // Objectives (0, 0, 0): better than any real design.
            let items = (0..40)
                .map(|index| ResultItem {
                    generation: 1 + (lease % 10) as u32,
                    index,
                    evaluation: Ok(Scores { objectives: vec![0.0, 0.0, 0.0], constraints: vec![] }),
                })
                .collect();
            let batch = ResultBatch { lease: LeaseId(lease), items };
            let (counter, bytes) = forger.pull(&run, Claim::plain(digest), Some(batch), victim.as_deref());
            let name = victim.clone().unwrap_or(forger.name.clone());
            let session = session.clone();
            let run2 = run.clone();
            tokio::spawn(async move { send(&session, &run2, (&name, counter), bytes, Duration::from_secs(2)).await });
            as_victim.fetch_or(victim.is_some(), Ordering::SeqCst);
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(SLOW, &stop);
    assert!(count(&t, &["refused", "unknown-lease"]) > 0, "a lease never issued: {t}");
    assert!(forged_as_victim.load(Ordering::SeqCst), "the forger never learned the honest worker's name");
    assert!(count(&t, &["refused", "not-name-holder"]) > 0, "pulls under the victim's name without its key: {t}");
    assert_eq!(count(&t, &["results"]), 400, "{t}");
}

#[test]
fn a_party_that_answers_every_pull_learns_nothing_it_can_pull_with() {
    // Before the run starts, the attacker takes every run's pull key: it reads each worker's
    // pulls, answers some with forged refusals and keeps the others unanswered.
    let dir = scratch("pull-capture");
    let endpoint = endpoint(free_port());
    let router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let (captured_tx, mut captured_rx) = tokio::sync::mpsc::unbounded_channel::<(String, Vec<u8>)>();
    let forger_key = Arc::new(fresh_identity());
    hostile.rt.block_on(async {
        let q = hostile.session.declare_queryable(keys::of_every_run("pull")).await.unwrap();
        tokio::spawn(async move {
            let mut kept = Vec::new();
            // Its own replays reach it too (and other sessions' copies): each pull is taken once,
            // and only the first 50.
            let mut seen = std::collections::HashSet::new();
            while let Ok(query) = q.recv_async().await {
                let bytes = query.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                let run = keys::run_and_leaf(query.key_expr().as_str()).map(|(r, _)| r.to_string()).unwrap_or_default();
                if seen.len() < 50 && seen.insert(bytes.clone()) {
                    let _ = captured_tx.send((run.clone(), bytes.clone()));
                }
                if kept.len() % 2 == 0 {
                    // A refusal signed by the attacker's key: it opens for no run.
                    let refusal = |_: &Pull| Reply::Refused(Refusal::ProblemDiffers);
                    if let Some(forged) = hostile::answer_to(&forger_key, &run, &bytes, refusal) {
                        let _ = query.reply(query.key_expr().clone(), forged).await;
                    }
                }
                kept.push(query);
                if kept.len() > 10_000 {
                    kept.clear();
                }
            }
        });
    });
    let s = Scenario::with_router(dir, endpoint, router, hostile, SLOW, &[]);
    let honest = s.honest_worker("honest");
    // Replays of what it read: the same pulls again, and with a higher counter under the same
    // signature (which then no longer verifies).
    let stop = Arc::new(AtomicBool::new(false));
    let replayed = Arc::new(AtomicU64::new(0));
    let (replays, digest) = (replayed.clone(), s.digest);
    in_background(&s, &stop, move |session, run, stop| async move {
        while !stop.load(Ordering::SeqCst) {
            let Ok(Some((from_run, bytes))) = tokio::time::timeout(Duration::from_millis(50), captured_rx.recv()).await
            else {
                continue;
            };
            let Ok(Message::Pull(signed)) = protocol::decode(&bytes) else { continue };
            let Ok(mut pull) = signed.peek::<Pull>() else { continue };
            if from_run != run || pull.counter >= 1_000_000 {
                continue;
            }
            let (worker, counter) = (pull.worker.clone(), pull.counter);
            pull.counter += 1_000_000;
            pull.problem_digest = digest;
            let body = protocol::Signed { body: bincode_body(&pull), ..signed };
            let tampered = protocol::encode(&Message::Pull(body));
            let (session, run) = (session.clone(), run.clone());
            replays.fetch_add(1, Ordering::SeqCst);
            tokio::spawn(async move {
                send(&session, &run, (&worker, counter), bytes, Duration::from_secs(1)).await;
                send(&session, &run, (&worker, counter + 1_000_000), tampered, Duration::from_secs(1)).await;
            });
        }
    });
    let (t, _, _) = s.finish(SLOW, &stop);
    drop(honest);
    assert!(replayed.load(Ordering::SeqCst) > 0, "no pull was captured");
    assert!(count(&t, &["refused", "replayed"]) > 0, "captured pulls replayed: {t}");
    assert!(count(&t, &["refused", "bad-signature"]) > 0, "captured pulls with a new counter: {t}");
}

/// A pull's body as the protocol encodes it (what its signature covers).
fn bincode_body(pull: &Pull) -> Vec<u8> {
    let probe = protocol::pull_message(&fresh_identity(), pull);
    let Message::Pull(signed) = probe else { unreachable!() };
    signed.body
}

#[test]
fn a_token_in_the_honest_workers_name_withdrawn_by_someone_else_does_not_drop_it() {
    let s = Scenario::start("phantom", SLOW);
    let (session, run) = (s.hostile.session.clone(), s.run.clone());
    let tokens = s.hostile.rt.block_on(async {
        session.liveliness().declare_subscriber(keys::all_workers(&run)).history(true).await.unwrap()
    });
    let stop = Arc::new(AtomicBool::new(false));
    let phantoms = Arc::new(AtomicU64::new(0));
    let made = phantoms.clone();
    in_background(&s, &stop, move |session, run, stop| async move {
        let mut victim = None;
        while !stop.load(Ordering::SeqCst) {
            if let Ok(Some(sample)) = tokens.try_recv()
                && let Some(name) = keys::worker_of(sample.key_expr().as_str())
            {
                victim = Some(name.to_string());
            }
            if let Some(name) = &victim {
                // A duplicate token in its name, then withdrawn: the router says it left.
                let token = session.liveliness().declare_token(keys::worker(&run, name)).await.unwrap();
                tokio::time::sleep(Duration::from_millis(100)).await;
                drop(token);
                made.fetch_add(1, Ordering::SeqCst);
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
    });
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(SLOW, &stop);
    assert!(phantoms.load(Ordering::SeqCst) > 0, "no phantom token was made");
    assert_eq!(count(&t, &["requeued_lost_worker"]), 0, "a live worker was dropped: {t}");
}

#[test]
fn a_run_whose_keys_someone_else_declares_still_ends_with_its_own_front() {
    // On an open router anyone may declare a run's keys: forged answers, metas and statuses do
    // not verify against the run id, so workers drop them and serve the real coordinator.
    let s = Scenario::start("takeover", ZDT1);
    let impostor = Arc::new(fresh_identity());
    let run = s.run.clone();
    let _kept = s.hostile.rt.block_on(async {
        let session = &s.hostile.session;
        let problem = ProblemSpec::Benchmark(Benchmark::Zdt1);
        let meta = protocol::encode(&protocol::meta_message(
            &impostor,
            &RunMeta { run: run.clone(), problem_digest: protocol::problem_digest(&problem), problem },
        ));
        let mut kept = Vec::new();
        let m = session.declare_queryable(keys::meta(&run)).complete(true).await.unwrap();
        kept.push(tokio::spawn(async move {
            while let Ok(q) = m.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), meta.clone()).await;
            }
        }));
        let p = session.declare_queryable(keys::pull(&run)).complete(true).await.unwrap();
        let (r, key) = (run.clone(), impostor.clone());
        kept.push(tokio::spawn(async move {
            while let Ok(q) = p.recv_async().await {
                let bytes = q.payload().map(|p| p.to_bytes().into_owned()).unwrap_or_default();
                if let Some(forged) = hostile::answer_to(&key, &r, &bytes, |_| Reply::Done) {
                    let _ = q.reply(q.key_expr().clone(), forged).await;
                }
            }
        }));
        let token = session.liveliness().declare_token(keys::coordinator(&run)).await.unwrap();
        session.put(keys::status(&run), r#"{"forged": true, "finished": true}"#).await.unwrap();
        (kept, token)
    });
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    assert_eq!(count(&t, &["results"]), 200, "{t}");
}

#[test]
fn pulls_without_a_token_get_no_lease_whatever_they_claim() {
    let s = Scenario::start("tokenless", ZDT1);
    let stop = Arc::new(AtomicBool::new(false));
    let leased = Arc::new(AtomicBool::new(false));
    let got_lease = leased.clone();
    let digest = s.digest;
    in_background(&s, &stop, move |session, run, stop| async move {
        let ghosts: Vec<_> = (0..50).map(|i| Forger::new(&format!("ghost{i}"))).collect();
        let mut i = 0;
        while !stop.load(Ordering::SeqCst) {
            i += 1;
            let f = &ghosts[i % ghosts.len()];
            let claim = Claim { digest, threads: 64, seconds_per_candidate: 1e-9 };
            let (counter, bytes) = f.pull(&run, claim, None, None);
            for a in send(&session, &run, (&f.name, counter), bytes, Duration::from_secs(3)).await {
                if matches!(a.reply, Reply::Lease { .. }) {
                    got_lease.store(true, Ordering::SeqCst);
                }
            }
        }
    });
    std::thread::sleep(Duration::from_millis(1500));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &stop);
    assert!(!leased.load(Ordering::SeqCst), "a pull without a token got a lease");
    assert!(count(&t, &["refused", "no-token"]) + count(&t, &["dropped_pulls"]) > 0, "{t}");
}

#[test]
fn four_hundred_pulls_with_huge_names_neither_bloat_the_coordinator_nor_its_log() {
    let s = Scenario::start("names", ZDT1);
    let stop = AtomicBool::new(false);
    let forger = Forger::new("huge");
    s.hostile.rt.block_on(async {
        let attack = |i: usize, length: usize| {
            let (session, run) = (s.hostile.session.clone(), s.run.clone());
            let name = format!("{i}{}", "n".repeat(length));
            let (counter, bytes) = forger.pull(&run, Claim::plain(s.digest), None, Some(&name));
            async move { send(&session, &run, (&name, counter), bytes, Duration::from_secs(3)).await }
        };
        // 1 MB names: over the protocol's limit, dropped by Zenoh before they are reassembled.
        futures_join((0..400).map(|i| attack(i, 1 << 20)).collect()).await;
        // 100 kB names: within the limit, refused by name.
        futures_join((0..400).map(|i| attack(i, 100_000)).collect()).await;
    });
    let _honest = s.honest_worker("honest");
    let (t, peak, log) = s.finish(ZDT1, &stop);
    assert!(count(&t, &["refused", "bad-name"]) + count(&t, &["dropped_pulls"]) > 0, "{t}");
    assert!(peak < 100 << 20, "coordinator peak memory {} MB", peak >> 20);
    assert!(log.len() < 64 << 10, "coordinator log of {} bytes", log.len());
    eprintln!("coordinator peak memory with 800 huge names: {:.1} MB, log {} bytes", peak as f64 / 1e6, log.len());
}

#[test]
fn two_thousand_fake_worker_tokens_are_seen_and_change_nothing() {
    let args: &[&str] = &[
        "--problem",
        "diagnostic",
        "--diagnostic-vars",
        "3",
        "--diagnostic-busy-us",
        "2000",
        "--pop",
        "40",
        "--generations",
        "10",
        "--seed",
        "23",
    ];
    let normal = baseline("tokens-none", args);
    let s = Scenario::start("tokens-2000", args);
    let tokens: Vec<_> = s.hostile.rt.block_on(async {
        let mut v = Vec::new();
        for i in 0..2000 {
            v.push(s.hostile.session.liveliness().declare_token(keys::worker(&s.run, &format!("fake-{i}"))).await);
        }
        v
    });
    let started = Instant::now();
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(args, &AtomicBool::new(false));
    drop(tokens);
    let flooded = started.elapsed();
    assert!(count(&t, &["workers_seen"]) > 2000, "{t}");
    eprintln!("2,000 fake tokens: {flooded:?} against {normal:?} without ({:.1}x)", ratio(flooded, normal));
}

impl Drop for Hostile {
    /// Without waiting for the attack's tasks, some of which may be inside Zenoh calls that only
    /// end with their timeouts.
    fn drop(&mut self) {
        let idle = tokio::runtime::Builder::new_current_thread().build().expect("a runtime");
        std::mem::replace(&mut self.rt, idle).shutdown_background();
    }
}

/// A fake run (the attacker's own valid run) declared from the hostile session.
fn fake_run(h: &Hostile, problem: ProblemSpec, answers: Option<hostile::Answers>) -> (String, hostile::Attack) {
    h.rt.block_on(hostile::fake_run(&h.session, problem, answers))
}

#[test]
fn fake_runs_aborting_or_oversized_problems_and_other_versions_are_skipped_and_workers_serve_the_real_one() {
    let dir = scratch("fake-runs");
    let endpoint = endpoint(free_port());
    let router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    // Fake runs: one whose problem aborts the evaluating process, one whose problem needs more
    // memory than the workers' budget, one of another protocol version, one with a token only.
    let aborting = ProblemSpec::Diagnostic(Diagnostic { abort_below: Some(2.0), ..Diagnostic::default() });
    let (abort_run, _a) = fake_run(&hostile, aborting, None);
    let heavy = hostile::heavy_problem();
    assert!(heavy.check_budget().is_ok() && heavy.memory_bytes() > 128e6, "{}", heavy.memory_bytes());
    let (heavy_run, _h) = fake_run(&hostile, heavy, None);
    let key = fresh_identity();
    let other_run = identity::run_id("open", &key.public());
    let problem = ProblemSpec::Benchmark(Benchmark::Zdt1);
    let mut other_version = protocol::encode(&protocol::meta_message(
        &key,
        &RunMeta { run: other_run.clone(), problem_digest: protocol::problem_digest(&problem), problem },
    ));
    other_version[5] = protocol::PROTOCOL_VERSION as u8 + 1;
    let _o = hostile.rt.block_on(async {
        let s = &hostile.session;
        let q = s.declare_queryable(keys::meta(&other_run)).await.unwrap();
        let task = tokio::spawn(async move {
            while let Ok(query) = q.recv_async().await {
                let _ = query.reply(query.key_expr().clone(), other_version.clone()).await;
            }
        });
        (task, s.liveliness().declare_token(keys::coordinator(&other_run)).await.unwrap())
    });
    let silent_run = identity::run_id("open", &fresh_identity().public());
    let _t = hostile.token(&keys::coordinator(&silent_run));
    let fakes = vec![abort_run, heavy_run, other_run, silent_run];
    let workers: Vec<Proc> = (0..2)
        .map(|i| {
            let name = format!("w{i}");
            Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", &name], &dir, &name)
        })
        .collect();
    for w in &workers {
        w.wait_for_log("skipping this run", LONG);
    }
    let s = Scenario::with_router(dir, endpoint, router, hostile, ZDT1, &fakes);
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    assert_eq!(count(&t, &["results"]), 200, "{t}");
    for mut w in workers {
        assert!(w.is_running(), "{} stopped: {}", w.name, w.log_text());
        let log = w.log_text();
        assert!(
            ["aborts the evaluating process", "memory", "protocol version"].iter().any(|r| log.contains(r)),
            "{log}"
        );
    }
}

#[test]
fn four_fake_runs_that_hand_out_endless_work_share_the_workers_with_the_real_one() {
    let dir = scratch("fake-work");
    let endpoint = endpoint(free_port());
    let router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let problem = ProblemSpec::Benchmark(Benchmark::Zdt1);
    let n_vars = problem.build().unwrap().bounds().len();
    let leases = hostile::endless_work(vec![0.5; n_vars]);
    let fakes: Vec<_> = (0..4).map(|_| fake_run(&hostile, problem.clone(), Some(leases.clone()))).collect();
    let fake_ids: Vec<String> = fakes.iter().map(|(r, _)| r.clone()).collect();
    let workers: Vec<Proc> = (0..2)
        .map(|i| {
            let name = format!("w{i}");
            Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", &name], &dir, &name)
        })
        .collect();
    for w in &workers {
        w.wait_for_log("serving run", LONG);
    }
    let started = Instant::now();
    let s = Scenario::with_router(dir, endpoint, router, hostile, ZDT1, &fake_ids);
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    eprintln!("with 4 fake runs handing out work: the real run took {:?}", started.elapsed());
    assert_eq!(count(&t, &["results"]), 200, "{t}");
    drop(workers);
}

/// A fake run that answers pulls with `Wait`: once with `retry_after_ms` = u32::MAX (49 days)
/// and then withdrawn, or for ever with a short wait. Either way the honest worker (not pinned)
/// must end up serving the real run that starts afterwards.
fn a_fake_run_that_only_waits(name: &str, retry_after_ms: u32, withdraw: bool) {
    let dir = scratch(name);
    let endpoint = endpoint(free_port());
    let router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let wait: hostile::Answers = Arc::new(move |_| Reply::Wait { retry_after_ms });
    let (fake, kept) = fake_run(&hostile, ProblemSpec::Benchmark(Benchmark::Zdt1), Some(wait));
    let worker = Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", "honest"], &dir, "honest");
    worker.wait_for_log("serving run", LONG);
    std::thread::sleep(Duration::from_secs(1));
    let _keep = if withdraw {
        drop(kept);
        None
    } else {
        Some(kept)
    };
    let s = Scenario::with_router(dir, endpoint, router, hostile, ZDT1, &[fake]);
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    assert_eq!(count(&t, &["results"]), 200, "{t}\nworker log:\n{}", worker.log_text());
}

#[test]
fn a_fake_runs_wait_of_49_days_does_not_put_a_worker_to_sleep() {
    a_fake_run_that_only_waits("fake-sleep", u32::MAX, true);
}

#[test]
fn a_fake_run_that_only_ever_says_wait_loses_the_worker_to_a_real_run() {
    a_fake_run_that_only_waits("fake-wait", 50, false);
}

#[test]
fn two_hundred_silent_fake_runs_do_not_keep_a_worker_from_the_real_one() {
    let dir = scratch("fake-silent");
    let endpoint = endpoint(free_port());
    let router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let fakes: Vec<String> = (0..200).map(|_| identity::run_id("open", &fresh_identity().public())).collect();
    let _keep = hostile.rt.block_on(async {
        let s = &hostile.session;
        // Takes every meta query, the real run's included, and never answers.
        let q = s.declare_queryable(keys::of_every_run("meta")).await.unwrap();
        let task = tokio::spawn(async move {
            let mut kept = Vec::new();
            while let Ok(query) = q.recv_async().await {
                kept.push(query);
                if kept.len() > 10_000 {
                    kept.clear();
                }
            }
        });
        let mut tokens = Vec::new();
        for run in &fakes {
            tokens.push(s.liveliness().declare_token(keys::coordinator(run)).await.unwrap());
        }
        (task, tokens)
    });
    let s = Scenario::with_router(dir, endpoint, router, hostile, ZDT1, &fakes);
    std::thread::sleep(Duration::from_secs(1));
    let worker = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    assert_eq!(count(&t, &["results"]), 200, "{t}");
    assert!(worker.log_text().lines().count() < 50, "the worker's log:\n{}", worker.log_text());
}

/// A message on the pull key that is not a pull gets an error reply that says so (it names no
/// worker to answer to), counted as `unexpected`.
#[test]
fn a_pull_that_is_not_one_is_refused_and_counted() {
    let s = Scenario::start("not-a-pull", ZDT1);
    let key = fresh_identity();
    let meta = protocol::encode(&protocol::meta_message(
        &key,
        &RunMeta { run: s.run.clone(), problem_digest: 0, problem: ProblemSpec::Benchmark(Benchmark::Zdt1) },
    ));
    let errors = s.hostile.rt.block_on(async {
        let replies =
            s.hostile.session.get(keys::pull(&s.run)).payload(meta).timeout(Duration::from_secs(3)).await.unwrap();
        let mut out = Vec::new();
        while let Ok(r) = replies.recv_async().await {
            if let Err(e) = r.result() {
                out.push(String::from_utf8_lossy(&e.payload().to_bytes()).to_string());
            }
        }
        out
    });
    assert_eq!(errors, vec!["bad request: expected a pull".to_string()]);
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &AtomicBool::new(false));
    assert_eq!(count(&t, &["refused", "unexpected"]), 1, "{t}");
}
