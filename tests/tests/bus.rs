//! The bus for real: a router process, a coordinator process, worker processes, on loopback.
//! Each test compares the front with a direct in-process run of the same seed: bit for bit.

use std::time::Duration;

use end_to_end::*;

const LONG: Duration = Duration::from_secs(120);

/// A diagnostic run whose evaluations take `busy_us` each, so that kills land mid-lease.
fn diagnostic_args(seed: &str, busy_us: &str) -> Vec<String> {
    [
        "--problem",
        "diagnostic",
        "--diagnostic-vars",
        "4",
        "--diagnostic-busy-us",
        busy_us,
        "--pop",
        "24",
        "--generations",
        "6",
        "--seed",
        seed,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn coordinator(
    port: u16,
    args: &[String],
    out: &std::path::Path,
    dir: &std::path::Path,
    name: &str,
    extra: &[&str],
) -> Proc {
    let ep = endpoint(port);
    let mut all = vec!["run", "--connect", &ep, "--out", out.to_str().unwrap()];
    all.extend(strs(args));
    all.extend(extra);
    Proc::spawn("coordinator", &all, dir, name)
}

fn worker(port: u16, dir: &std::path::Path, name: &str, extra: &[&str]) -> Proc {
    let ep = endpoint(port);
    let mut all = vec!["--connect", ep.as_str(), "--threads", "1", "--name", name];
    all.extend(extra);
    Proc::spawn("worker", &all, dir, name)
}

#[test]
fn three_workers_one_killed_mid_generation_give_the_identical_front() {
    let dir = scratch("kill");
    let port = free_port();
    let _router = router(port, &dir, "router");
    // Workers started before the coordinator wait, then serve.
    let workers: Vec<Proc> = (0..3).map(|i| worker(port, &dir, &format!("w{i}"), &["--once"])).collect();
    for w in &workers {
        w.wait_for_log("waiting for a run", LONG);
    }
    let args = diagnostic_args("11", "40000");
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    workers[1].wait_for_log("first lease", LONG);
    workers[1].signal("KILL");
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    let direct = direct_front(&strs(&args), &dir.join("direct"));
    assert_eq!(front_csv(&dir.join("bus")), direct);
    let transport = &front_json(&dir.join("bus"))["transport"];
    // Its candidates went to the others: re-queued when its death was confirmed or its lease's
    // deadline passed (whichever came first), or, held by a worker still new to the run, copied
    // to a proven one before that.
    let count = |k: &str| transport[k].as_u64().unwrap();
    let moved = count("requeued_lost_worker") + count("requeued_deadline") + count("copied_from_unproven");
    assert!(moved > 0, "{transport}");
    assert_eq!(transport["results"].as_u64().unwrap(), 24 * 6, "every candidate recorded once: {transport}");
    for (i, mut w) in workers.into_iter().enumerate() {
        if i != 1 {
            assert_eq!(w.wait(LONG), Some(0), "--once workers exit when the run ends");
            assert!(w.log_text().contains("serving run"));
        }
    }
}

#[test]
fn a_stopped_worker_loses_its_lease_and_its_late_result_is_dropped() {
    let dir = scratch("stop");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let stalled = worker(port, &dir, "stalled", &[]);
    let args = diagnostic_args("12", "30000");
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &["--lease-floor-ms", "1000"]);
    // Stop it holding its second lease: by then its speed is measured and the lease has a deadline.
    stalled.wait_for_log_n("lease received", 2, LONG);
    stalled.signal("STOP");
    // Another worker takes over: a copy of the late lease, or the lease itself once its deadline passes.
    let helper = worker(port, &dir, "helper", &[]);
    helper.wait_for_log("first lease", LONG);
    std::thread::sleep(Duration::from_millis(1500));
    stalled.signal("CONT");
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    let direct = direct_front(&strs(&args), &dir.join("direct"));
    assert_eq!(front_csv(&dir.join("bus")), direct);
    let transport = &front_json(&dir.join("bus"))["transport"];
    let count = |k: &str| transport[k].as_u64().unwrap();
    assert!(count("requeued_deadline") + count("speculated") > 0, "{transport}");
    assert!(count("late") + count("duplicates") > 0, "the stalled worker's result came too late: {transport}");
    assert_eq!(count("results"), 24 * 6);
}

#[test]
fn a_worker_joining_mid_run_receives_work() {
    let dir = scratch("join");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let first = worker(port, &dir, "first", &["--once"]);
    let args = diagnostic_args("13", "20000");
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    first.wait_for_log("first lease", LONG);
    let mut late = worker(port, &dir, "late", &["--once"]);
    late.wait_for_log("first lease", LONG);
    assert_eq!(coord.wait(LONG), Some(0));
    assert_eq!(late.wait(LONG), Some(0));
    assert_eq!(front_csv(&dir.join("bus")), direct_front(&strs(&args), &dir.join("direct")));
}

#[test]
fn two_runs_on_one_router_do_not_mix() {
    let dir = scratch("two");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let _workers: Vec<Proc> = (0..2).map(|i| worker(port, &dir, &format!("w{i}"), &[])).collect();
    let a = diagnostic_args("21", "2000");
    let b: Vec<String> = ["--problem", "bnh", "--pop", "20", "--generations", "15", "--seed", "22"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut ca = coordinator(port, &a, &dir.join("a"), &dir, "coordinator-a", &[]);
    let mut cb = coordinator(port, &b, &dir.join("b"), &dir, "coordinator-b", &[]);
    assert_eq!(ca.wait(LONG), Some(0), "{}", ca.log_text());
    assert_eq!(cb.wait(LONG), Some(0), "{}", cb.log_text());
    assert_eq!(front_csv(&dir.join("a")), direct_front(&strs(&a), &dir.join("a-direct")));
    assert_eq!(front_csv(&dir.join("b")), direct_front(&strs(&b), &dir.join("b-direct")));
    let (ja, jb) = (front_json(&dir.join("a")), front_json(&dir.join("b")));
    assert_ne!(ja["transport"]["run"], jb["transport"]["run"]);
    assert_eq!(ja["transport"]["refused"], serde_json::json!({}), "no message of run b reached run a");
}

#[test]
fn the_router_restarted_mid_run_and_the_run_completes() {
    let dir = scratch("router");
    let port = free_port();
    let mut router1 = router(port, &dir, "router-1");
    let _workers: Vec<Proc> = (0..2).map(|i| worker(port, &dir, &format!("w{i}"), &[])).collect();
    let args = diagnostic_args("31", "20000");
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    _workers[0].wait_for_log("first lease", LONG);
    router1.signal("KILL");
    router1.wait(LONG);
    std::thread::sleep(Duration::from_millis(1500));
    let _router2 = router(port, &dir, "router-2");
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    assert_eq!(front_csv(&dir.join("bus")), direct_front(&strs(&args), &dir.join("direct")));
}

/// A client of the router that speaks the protocol badly on purpose.
async fn rogue_requests(port: u16, run: &str) -> Vec<String> {
    use protocol::{self, keys};
    let mut config = zenoh::Config::default();
    config.insert_json5("mode", "\"client\"").unwrap();
    config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(port))).unwrap();
    config.insert_json5("scouting/multicast/enabled", "false").unwrap();
    let session = zenoh::open(config).await.unwrap();
    // A well-signed pull of a worker that evaluates another problem.
    let key = protocol::identity::Identity::from_seed(&[3; 32]);
    let pull = protocol::encode(&protocol::pull_message(
        &key,
        &protocol::Pull {
            run: run.to_string(),
            worker: protocol::identity::worker_name("rogue", &key.public()),
            counter: 1,
            threads: 1,
            problem_digest: 0,
            seconds_per_candidate: 0.0,
            wants_work: true,
            results: None,
        },
    ));
    // The same request as another protocol version would write it: the next version.
    let mut other_version = pull.clone();
    assert_eq!(other_version[5], protocol::PROTOCOL_VERSION as u8);
    other_version[5] = protocol::PROTOCOL_VERSION as u8 + 1;
    let payloads: Vec<Vec<u8>> = vec![
        b"random bytes that are not a message".to_vec(),
        pull[..pull.len() / 2].to_vec(),
        vec![0x5a; protocol::MAX_MESSAGE_BYTES + 10],
        other_version,
        pull,
    ];
    let mut answers = Vec::new();
    for payload in payloads {
        for key in [keys::pull(run), keys::meta(run)] {
            let replies = session
                .get(&key)
                .payload(payload.clone())
                .consolidation(zenoh::query::ConsolidationMode::None)
                .timeout(Duration::from_secs(5))
                .await
                .unwrap();
            while let Ok(reply) =
                tokio::time::timeout(Duration::from_secs(10), replies.recv_async()).await.expect("reply in time")
            {
                match reply.result() {
                    // A signed answer: what it says.
                    Ok(sample) => match protocol::decode(&sample.payload().to_bytes()) {
                        Ok(protocol::Message::Answer(signed)) => {
                            let answer: protocol::Answer = signed.peek().unwrap();
                            answers.push(format!("{key}: {:?}", answer.reply));
                        }
                        other => answers.push(format!("{key}: ok {:?}", other.map(|m| m.kind()))),
                    },
                    Err(e) => answers.push(format!("{key}: {}", String::from_utf8_lossy(&e.payload().to_bytes()))),
                }
            }
        }
    }
    session.close().await.unwrap();
    answers
}

#[test]
fn bad_messages_and_other_versions_are_refused_and_the_run_is_unaffected() {
    let dir = scratch("rogue");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let args = diagnostic_args("41", "20000");
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    coord.wait_for_log("run announced on the bus", LONG);
    coord.wait_for_log("waiting for workers: none connected", LONG);
    let log = coord.log_text();
    let run = log.split("run=").nth(1).unwrap().split_whitespace().next().unwrap().to_string();
    let answers = tokio::runtime::Runtime::new().unwrap().block_on(async {
        tokio::time::timeout(Duration::from_secs(60), rogue_requests(port, &run)).await.expect("rogue client in time")
    });
    let joined = answers.join("\n");
    let (theirs, ours) = (protocol::PROTOCOL_VERSION + 1, protocol::PROTOCOL_VERSION);
    let refusal = format!("refused: this worker speaks protocol version {theirs}, the coordinator version {ours}");
    assert!(joined.contains(&refusal), "{joined}");
    assert!(joined.contains("Refused(ProblemDiffers)"), "{joined}");
    assert!(joined.contains("bad request"), "{joined}");
    // A real worker then serves the run to its end, unaffected.
    let mut w = worker(port, &dir, "w", &["--once"]);
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    assert_eq!(w.wait(LONG), Some(0));
    assert_eq!(front_csv(&dir.join("bus")), direct_front(&strs(&args), &dir.join("direct")));
    let refused = &front_json(&dir.join("bus"))["transport"]["refused"];
    for kind in ["foreign", "malformed", "oversized", "version", "digest"] {
        assert!(refused[kind].as_u64().unwrap_or(0) > 0, "{kind} not counted: {refused}");
    }
    assert!(!coord.log_text().contains("panicked"));
}

#[test]
fn workers_refuse_nothing_they_cannot_reach_and_stop_cleanly_on_sigterm() {
    let dir = scratch("term");
    let port = free_port();
    // No router yet: the worker retries with a log line.
    let mut w = worker(port, &dir, "w", &[]);
    w.wait_for_log("cannot reach a Zenoh router", LONG);
    let _router = router(port, &dir, "router");
    w.wait_for_log("waiting for a run", LONG);
    w.signal("TERM");
    assert_eq!(w.wait(LONG), Some(0), "{}", w.log_text());
    // The coordinator, unlike a worker, stops at once with an error naming the endpoint.
    let out = std::process::Command::new(binary("coordinator"))
        .args([
            "run",
            "--problem",
            "zdt1",
            "--connect",
            &endpoint(free_port()),
            "--out",
            dir.join("x").to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("cannot reach a Zenoh router at tcp/127.0.0.1:"), "{err}");
}

#[test]
fn a_candidate_that_kills_its_workers_is_marked_failed_and_the_run_goes_on() {
    let dir = scratch("poison");
    let port = free_port();
    let _router = router(port, &dir, "router");
    // Designs with x1 < 0.06 abort the process that evaluates them; a supervisor restarts workers,
    // as a container restart policy would.
    let args: Vec<String> = [
        "--problem",
        "diagnostic",
        "--diagnostic-vars",
        "4",
        "--diagnostic-abort-below",
        "0.06",
        "--pop",
        "24",
        "--generations",
        "2",
        "--seed",
        "51",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    let aborting = ["--allow-aborting-problems"];
    let mut slots: Vec<Proc> = (0..3).map(|i| worker(port, &dir, &format!("w{i}-0"), &aborting)).collect();
    let mut restarts = 0;
    let deadline = std::time::Instant::now() + LONG;
    while coord.is_running() {
        assert!(std::time::Instant::now() < deadline, "run did not finish; {}", coord.log_text());
        for (i, slot) in slots.iter_mut().enumerate() {
            if !slot.is_running() {
                restarts += 1;
                *slot = worker(port, &dir, &format!("w{i}-{restarts}"), &aborting);
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    let deaths = restarts + slots.iter_mut().map(|s| !s.is_running()).filter(|dead| *dead).count();
    let json = front_json(&dir.join("bus"));
    let poisoned = json["transport"]["poisoned"].as_u64().unwrap();
    assert!(poisoned >= 1, "{json}");
    // Each poisoned candidate was in 3 lost leases: the first may be shared, the next two are its own.
    assert!(deaths as u64 > 2 * poisoned, "{poisoned} poisoned candidates but only {deaths} deaths");
    let failed = &json["failed_evaluations"];
    let lost: u64 = failed
        .as_object()
        .unwrap()
        .iter()
        .filter(|(k, _)| k.contains("lost 3 workers"))
        .map(|(_, v)| v.as_u64().unwrap())
        .sum();
    assert_eq!(lost, poisoned, "{failed}");
    assert_eq!(json["transport"]["results"].as_u64().unwrap(), 48, "every candidate recorded once");
    // No design on the front is one that killed its workers.
    for design in json["front"].as_array().unwrap() {
        assert!(design["variables"]["x1"].as_f64().unwrap() >= 0.06);
    }
}

#[test]
fn any_zenoh_client_can_watch_a_run_on_its_status_key() {
    let dir = scratch("status");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let runtime = tokio::runtime::Runtime::new().unwrap();
    let (session, subscriber) = runtime.block_on(async {
        let mut config = zenoh::Config::default();
        config.insert_json5("mode", "\"client\"").unwrap();
        config.insert_json5("connect/endpoints", &format!("[\"{}\"]", endpoint(port))).unwrap();
        config.insert_json5("scouting/multicast/enabled", "false").unwrap();
        let session = zenoh::open(config).await.unwrap();
        let subscriber = session.declare_subscriber("suspension-opt/*/status").await.unwrap();
        (session, subscriber)
    });
    let _w = worker(port, &dir, "w", &["--once"]);
    let args: Vec<String> = ["--problem", "zdt1", "--pop", "20", "--generations", "15", "--seed", "5"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let mut coord = coordinator(port, &args, &dir.join("bus"), &dir, "coordinator", &[]);
    let statuses: Vec<serde_json::Value> = runtime.block_on(async {
        let mut seen = Vec::new();
        while let Ok(Ok(sample)) = tokio::time::timeout(Duration::from_secs(60), subscriber.recv_async()).await {
            let status: serde_json::Value =
                serde_json::from_slice(&sample.payload().to_bytes()).expect("status is JSON");
            let finished = status["finished"] == true;
            seen.push(status);
            if finished {
                break;
            }
        }
        seen
    });
    assert_eq!(coord.wait(LONG), Some(0));
    let last = statuses.last().expect("statuses arrived");
    assert_eq!(last["finished"], true, "{last}");
    assert_eq!(last["generation"], 15);
    assert_eq!(last["evaluations"], 300);
    for field in ["problem", "generations", "evaluations_per_s", "hypervolume", "n_feasible", "workers", "elapsed_s"] {
        assert!(!last[field].is_null(), "{field} missing: {last}");
    }
    runtime.block_on(async { session.close().await }).unwrap();
}
