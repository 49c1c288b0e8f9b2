//! A participant that lies, for real: a hostile client written here speaks our wire format
//! directly over Zenoh, behind a real zenohd 1.10.2, against a real coordinator and an honest
//! worker process. One test per attack; each run must exit 0 in bounded time with the front of
//! the `--direct` run of the same seed, and front.json must show that the attack was seen.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use common::problems::{Diagnostic, ProblemSpec, Scores};
use end_to_end::*;
use protocol::{self, LeaseId, Message, PullRequest, ResultBatch, ResultItem, RunMeta, keys};
use zenoh::query::ConsolidationMode;

const LONG: Duration = Duration::from_secs(120);
/// The run the issue broke: ZDT1, pop 20, 10 generations, one honest worker.
const ZDT1: &[&str] = &["--problem", "zdt1", "--pop", "20", "--generations", "10", "--seed", "19"];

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

    /// The run on the bus, as anyone can find it: its coordinator's liveliness token.
    fn run_id(&self) -> String {
        let deadline = Instant::now() + LONG;
        loop {
            let found = self.rt.block_on(async {
                let replies = self.session.liveliness().get(keys::all_coordinators()).await.unwrap();
                let mut runs = Vec::new();
                while let Ok(r) = replies.recv_async().await {
                    if let Ok(s) = r.result()
                        && let Some(run) = keys::run_of_coordinator(s.key_expr().as_str())
                    {
                        runs.push(run.to_string());
                    }
                }
                runs.pop()
            });
            if let Some(run) = found {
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

/// Sends raw bytes to a run's pull key; the decoded answers (errors as text).
async fn send(session: &zenoh::Session, run: &str, bytes: Vec<u8>, timeout: Duration) -> Vec<Result<Message, String>> {
    let Ok(replies) =
        session.get(keys::pull(run)).payload(bytes).consolidation(ConsolidationMode::None).timeout(timeout).await
    else {
        return vec![];
    };
    let mut out = Vec::new();
    while let Ok(r) = replies.recv_async().await {
        out.push(match r.result() {
            Ok(s) => protocol::decode(&s.payload().to_bytes()).map_err(|e| e.to_string()),
            Err(e) => Err(String::from_utf8_lossy(&e.payload().to_bytes()).to_string()),
        });
    }
    out
}

/// A name and the key it certifies, as any client can make for itself.
fn me(base: &str) -> (String, u128) {
    let key = 0x5eed_0000 + base.len() as u128;
    (protocol::certified_name(base, key), key)
}

fn pull((worker, key): (&str, u128), spc: f64, threads: u32, digest: u64, results: Option<ResultBatch>) -> Vec<u8> {
    protocol::encode(&Message::Pull(PullRequest {
        worker: worker.into(),
        key,
        threads,
        problem_digest: digest,
        seconds_per_candidate: spc,
        results,
    }))
}

/// The digest a worker would send: the run's meta, fetched as a worker would.
fn digest_of(h: &Hostile, run: &str) -> u64 {
    h.rt.block_on(async {
        let replies = h.session.get(keys::meta(run)).await.unwrap();
        while let Ok(r) = replies.recv_async().await {
            if let Ok(s) = r.result()
                && let Ok(Message::Meta(m)) = protocol::decode(&s.payload().to_bytes())
            {
                return m.problem_digest;
            }
        }
        panic!("no meta")
    })
}

/// A run under attack: zenohd, the coordinator; `attack` starts (with the run id) before the
/// honest worker joins and may keep going in the background until `stop` is set.
struct Scenario {
    dir: std::path::PathBuf,
    endpoint: String,
    _router: Proc,
    coordinator: Proc,
    hostile: Hostile,
    run: String,
}

impl Scenario {
    fn start(name: &str, args: &[&str]) -> Self {
        let dir = scratch(name);
        let endpoint = endpoint(free_port());
        let router = zenohd(&endpoint, None, &dir, "zenohd");
        let out = dir.join("bus");
        let mut all = vec!["run", "--connect", &endpoint, "--out", out.to_str().unwrap(), "--no-plots"];
        all.extend(args);
        let coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator");
        let hostile = Hostile::connect(&endpoint);
        let run = hostile.run_id();
        Self { dir, endpoint, _router: router, coordinator, hostile, run }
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

#[test]
fn absurd_claims_and_a_hoarder_with_a_token_neither_crash_nor_stall_the_run() {
    let s = Scenario::start("absurd", ZDT1);
    let digest = digest_of(&s.hostile, &s.run);
    let (mallory, key) = me("mallory");
    let _token = s.hostile.token(&keys::worker(&s.run, &mallory));
    let stop = Arc::new(AtomicBool::new(false));
    in_background(&s, &stop, move |session, run, stop| async move {
        let claims = [1e300, 1e15, f64::MAX, f64::INFINITY, f64::NAN, -1.0, f64::NEG_INFINITY];
        while !stop.load(Ordering::SeqCst) {
            for spc in claims {
                // Takes whatever lease it gets and never hands it back.
                let request = pull((&mallory, key), spc, u32::MAX, digest, None);
                send(&session, &run, request, Duration::from_secs(2)).await;
            }
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &stop);
    assert!(count(&t, &["refused", "bad-number"]) > 0, "{t}");
    assert!(
        count(&t, &["speculated"]) + count(&t, &["requeued_deadline"]) > 0,
        "the hoarded lease was taken over: {t}"
    );
}

#[test]
fn results_forged_under_another_workers_name_and_a_lease_never_issued_are_refused() {
    let s = Scenario::start("forged", ZDT1);
    let digest = digest_of(&s.hostile, &s.run);
    // The victim's name, as soon as its token appears (forging starts before, under a made-up one).
    let (session, run) = (s.hostile.session.clone(), s.run.clone());
    let tokens = s.hostile.rt.block_on(async {
        session.liveliness().declare_subscriber(keys::all_workers(&run)).history(true).await.unwrap()
    });
    let stop = Arc::new(AtomicBool::new(false));
    let forged_as_victim = Arc::new(AtomicBool::new(false));
    let as_victim = forged_as_victim.clone();
    in_background(&s, &stop, move |session, run, stop| async move {
        let (mut victim, key) = me("somebody");
        let mut lease = 1u128;
        while !stop.load(Ordering::SeqCst) {
            if let Ok(Some(sample)) = tokens.try_recv()
                && let Some(name) = keys::worker_of(sample.key_expr().as_str())
            {
                victim = name.to_string();
            }
            for generation in 1..=10 {
                lease += 1;
                // Objectives (0, 0): impossible for ZDT1, and better than any real design.
                let items = (0..20)
                    .map(|index| ResultItem {
                        generation,
                        index,
                        evaluation: Ok(Scores { objectives: vec![0.0, 0.0], constraints: vec![] }),
                    })
                    .collect();
                let batch = ResultBatch { lease: LeaseId(lease), items };
                send(&session, &run, pull((&victim, key), 0.0, 1, digest, Some(batch)), Duration::from_secs(2)).await;
                as_victim.fetch_or(!victim.starts_with("somebody-"), Ordering::SeqCst);
            }
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &stop);
    assert!(count(&t, &["refused", "unknown-lease"]) > 0, "{t}");
    assert!(forged_as_victim.load(Ordering::SeqCst), "the forger never learned the honest worker's name");
    assert!(count(&t, &["refused", "not-name-holder"]) > 0, "pulls under the victim's name without its key: {t}");
    assert_eq!(count(&t, &["results"]), 200, "{t}");
}

#[test]
fn leases_handed_back_empty_are_requeued_at_once() {
    let s = Scenario::start("empty", ZDT1);
    let digest = digest_of(&s.hostile, &s.run);
    let (empty, key) = me("empty");
    let _token = s.hostile.token(&keys::worker(&s.run, &empty));
    let stop = Arc::new(AtomicBool::new(false));
    in_background(&s, &stop, move |session, run, stop| async move {
        let mut back = None;
        while !stop.load(Ordering::SeqCst) {
            let request = pull((&empty, key), 0.0, 1, digest, back.take());
            let answers = send(&session, &run, request, Duration::from_secs(3)).await;
            if let Some(Ok(Message::Lease(l))) = answers.into_iter().next() {
                back = Some(ResultBatch { lease: l.lease, items: vec![] });
            }
        }
    });
    std::thread::sleep(Duration::from_millis(300));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &stop);
    assert!(count(&t, &["requeued_returned_without"]) > 0, "{t}");
}

#[test]
fn pulls_without_a_token_get_no_lease_whatever_they_claim() {
    let s = Scenario::start("tokenless", ZDT1);
    let digest = digest_of(&s.hostile, &s.run);
    let stop = Arc::new(AtomicBool::new(false));
    let leased = Arc::new(AtomicBool::new(false));
    let got_lease = leased.clone();
    in_background(&s, &stop, move |session, run, stop| async move {
        let mut i = 0;
        while !stop.load(Ordering::SeqCst) {
            i += 1;
            let name = format!("ghost-{}", i % 50);
            let (name, key) = me(&name);
            for a in send(&session, &run, pull((&name, key), 1e15, 64, digest, None), Duration::from_secs(3)).await {
                if matches!(a, Ok(Message::Lease(_))) {
                    got_lease.store(true, Ordering::SeqCst);
                }
            }
        }
    });
    std::thread::sleep(Duration::from_millis(1500));
    let _honest = s.honest_worker("honest");
    let (t, _, _) = s.finish(ZDT1, &stop);
    assert!(!leased.load(Ordering::SeqCst), "a pull without a token got a lease");
    assert!(count(&t, &["refused", "no-token"]) > 0, "{t}");
}

#[test]
fn four_hundred_pulls_with_huge_names_neither_bloat_the_coordinator_nor_its_log() {
    let s = Scenario::start("names", ZDT1);
    let digest = digest_of(&s.hostile, &s.run);
    let stop = AtomicBool::new(false);
    s.hostile.rt.block_on(async {
        let attack = |i: usize, length: usize| {
            let (session, run) = (s.hostile.session.clone(), s.run.clone());
            let name = format!("{i}{}", "n".repeat(length));
            async move { send(&session, &run, pull((&name, 0), 0.0, 1, digest, None), Duration::from_secs(3)).await }
        };
        // 1 MB names: over the protocol's limit, dropped by Zenoh before they are reassembled.
        futures_join((0..400).map(|i| attack(i, 1 << 20)).collect()).await;
        // 100 kB names: within the limit, refused by name.
        let mid: Vec<_> = (0..400).map(|i| attack(i, 100_000)).collect();
        futures_join(mid).await;
    });
    let _honest = s.honest_worker("honest");
    let (t, peak, log) = s.finish(ZDT1, &stop);
    assert!(count(&t, &["refused", "bad-name"]) > 0, "{t}");
    assert!(peak < 100 << 20, "coordinator peak memory {} MB", peak >> 20);
    assert!(log.len() < 64 << 10, "coordinator log of {} bytes", log.len());
    eprintln!("coordinator peak memory with 800 huge names: {:.1} MB, log {} bytes", peak as f64 / 1e6, log.len());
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

#[test]
fn two_thousand_fake_worker_tokens_cost_at_most_twice_the_time() {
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
    let timed = |name: &str, fakes: usize| -> (Duration, serde_json::Value) {
        let s = Scenario::start(name, args);
        let tokens: Vec<_> = s.hostile.rt.block_on(async {
            let mut v = Vec::new();
            for i in 0..fakes {
                v.push(s.hostile.session.liveliness().declare_token(keys::worker(&s.run, &format!("fake-{i}"))).await);
            }
            v
        });
        let started = Instant::now();
        let _honest = s.honest_worker("honest");
        let stop = AtomicBool::new(false);
        let (t, _, _) = s.finish(args, &stop);
        drop(tokens);
        (started.elapsed(), t)
    };
    let (normal, _) = timed("tokens-none", 0);
    let (flooded, t) = timed("tokens-2000", 2000);
    assert!(count(&t, &["workers_seen"]) > 2000, "{t}");
    eprintln!("2,000 fake tokens: {flooded:?} against {normal:?} without");
    assert!(flooded <= 2 * normal, "2,000 fake tokens: {flooded:?} against {normal:?}");
}

#[test]
fn fake_runs_aborting_problems_and_other_versions_are_skipped_and_workers_serve_the_real_one() {
    let dir = scratch("fake-runs");
    let endpoint = endpoint(free_port());
    let _router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    // Three fake runs: one whose problem aborts the evaluating process, one of another protocol
    // version, one with a token and nothing behind it.
    let fake = |n: u8| format!("{:032x}", 0xbad0 + n as u128);
    let aborting = ProblemSpec::Diagnostic(Diagnostic { abort_below: Some(2.0), ..Diagnostic::default() });
    let meta = |run: &str, problem: ProblemSpec| {
        protocol::encode(&Message::Meta(RunMeta {
            run: run.into(),
            problem_digest: protocol::problem_digest(&problem),
            problem,
        }))
    };
    let abort_meta = meta(&fake(1), aborting);
    let mut other_version = meta(&fake(2), ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1));
    other_version[5] = protocol::PROTOCOL_VERSION as u8 + 1;
    let _fakes = hostile.rt.block_on(async {
        let s = &hostile.session;
        let mut keep = Vec::new();
        for (run, bytes) in [(fake(1), Some(abort_meta)), (fake(2), Some(other_version)), (fake(3), None)] {
            if let Some(bytes) = bytes {
                let q = s.declare_queryable(keys::meta(&run)).await.unwrap();
                tokio::spawn(async move {
                    while let Ok(query) = q.recv_async().await {
                        let _ = query.reply(query.key_expr().clone(), bytes.clone()).await;
                    }
                });
            }
            keep.push(s.liveliness().declare_token(keys::coordinator(&run)).await.unwrap());
        }
        keep
    });
    let workers: Vec<Proc> = (0..2)
        .map(|i| {
            let name = format!("w{i}");
            Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", &name], &dir, &name)
        })
        .collect();
    for w in &workers {
        w.wait_for_log_n("skipping this run", 2, LONG);
    }
    let out = dir.join("bus");
    let mut args = vec!["run", "--connect", &endpoint, "--out", out.to_str().unwrap(), "--no-plots"];
    args.extend(ZDT1);
    let mut coordinator = Proc::spawn("coordinator", &args, &dir, "coordinator");
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    let mut direct = ZDT1.to_vec();
    direct.push("--no-plots");
    assert_eq!(front_csv(&out), direct_front(&direct, &dir.join("direct")));
    for mut w in workers {
        assert!(w.is_running(), "{} stopped: {}", w.name, w.log_text());
        let log = w.log_text();
        assert!(log.contains("aborts the evaluating process") && log.contains("protocol version"), "{log}");
    }
}

/// A fake run that answers pulls with `Wait`: once with `retry_after_ms` = u32::MAX (49 days)
/// and then withdrawn, or for ever with a short wait. Either way the honest worker (not pinned)
/// must end up serving the real run that starts afterwards.
fn a_fake_run_that_only_waits(name: &str, retry_after_ms: u32, withdraw: bool) {
    let dir = scratch(name);
    let endpoint = endpoint(free_port());
    let _router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let fake = format!("{:032x}", 0xfeedu128);
    let problem = ProblemSpec::Benchmark(common::problems::Benchmark::Zdt1);
    let meta = protocol::encode(&Message::Meta(RunMeta {
        run: fake.clone(),
        problem_digest: protocol::problem_digest(&problem),
        problem,
    }));
    let wait = protocol::encode(&Message::Wait(protocol::WaitReply { acked: None, retry_after_ms }));
    let (token, tasks) = hostile.rt.block_on(async {
        let s = &hostile.session;
        let m = s.declare_queryable(keys::meta(&fake)).await.unwrap();
        let p = s.declare_queryable(keys::pull(&fake)).await.unwrap();
        let t1 = tokio::spawn(async move {
            while let Ok(q) = m.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), meta.clone()).await;
            }
        });
        let t2 = tokio::spawn(async move {
            while let Ok(q) = p.recv_async().await {
                let _ = q.reply(q.key_expr().clone(), wait.clone()).await;
            }
        });
        (s.liveliness().declare_token(keys::coordinator(&fake)).await.unwrap(), [t1, t2])
    });
    let worker = Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", "honest"], &dir, "honest");
    worker.wait_for_log("serving run", LONG);
    std::thread::sleep(Duration::from_secs(1));
    let _keep = if withdraw {
        drop(token);
        tasks.iter().for_each(|t| t.abort());
        None
    } else {
        Some((token, tasks))
    };
    let out = dir.join("bus");
    let mut args = vec!["run", "--connect", &endpoint, "--out", out.to_str().unwrap(), "--no-plots"];
    args.extend(ZDT1);
    let mut coordinator = Proc::spawn("coordinator", &args, &dir, "coordinator");
    assert_eq!(coordinator.wait(Duration::from_secs(90)), Some(0), "worker log:\n{}", worker.log_text());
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
    let _router = zenohd(&endpoint, None, &dir, "zenohd");
    let hostile = Hostile::connect(&endpoint);
    let _keep = hostile.rt.block_on(async {
        let s = &hostile.session;
        // Takes every meta query, the real run's included, and never answers.
        let q = s.declare_queryable("suspension-opt/*/meta").await.unwrap();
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
        for i in 0..200u128 {
            tokens.push(
                s.liveliness().declare_token(keys::coordinator(&format!("{:032x}", 0xfa4e_0000 + i))).await.unwrap(),
            );
        }
        (task, tokens)
    });
    let out = dir.join("bus");
    let mut args = vec!["run", "--connect", &endpoint, "--out", out.to_str().unwrap(), "--no-plots"];
    args.extend(ZDT1);
    let mut coordinator = Proc::spawn("coordinator", &args, &dir, "coordinator");
    std::thread::sleep(Duration::from_secs(1));
    let worker = Proc::spawn("worker", &["--connect", &endpoint, "--threads", "1", "--name", "honest"], &dir, "honest");
    assert_eq!(coordinator.wait(Duration::from_secs(60)), Some(0), "worker log:\n{}", worker.log_text());
    assert!(worker.log_text().lines().count() < 50, "the worker's log:\n{}", worker.log_text());
}
