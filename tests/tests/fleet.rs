//! The fleet for real: the suspension problem through worker processes behind zenohd 1.10.2, a
//! worker cut off behind a latency proxy, and many workers coming and going. Each run's front is
//! compared with the `--direct` run of the same seed, bit for bit.

use std::process::Command;
use std::time::Duration;

use coordinator::latency_proxy::LatencyProxy;
use end_to_end::*;

const LONG: Duration = Duration::from_secs(180);

/// The first of `workers` to get a lease (a small run may end before every worker gets one).
fn first_with_a_lease(workers: &[Proc]) -> usize {
    let deadline = std::time::Instant::now() + LONG;
    loop {
        if let Some(i) = workers.iter().position(|w| w.log_text().contains("first lease")) {
            return i;
        }
        assert!(std::time::Instant::now() < deadline, "no worker got a lease");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// A long-lived worker (a study's jobs are runs one after another); killed when dropped.
fn worker(endpoint: &str, dir: &std::path::Path, name: &str) -> Proc {
    Proc::spawn("worker", &["--connect", endpoint, "--threads", "1", "--name", name], dir, name)
}

fn coordinator(endpoint: &str, args: &[&str], out: &std::path::Path, dir: &std::path::Path) -> Proc {
    let mut all = vec!["run", "--connect", endpoint, "--out", out.to_str().unwrap()];
    all.extend(args);
    Proc::spawn("coordinator", &all, dir, "coordinator")
}

/// The front of every job of a study (one directory per kind, and per robust run), by name.
fn job_fronts(out: &std::path::Path) -> Vec<(String, String)> {
    // A one-job study writes into `out` itself.
    if out.join("front.csv").exists() {
        return vec![(String::new(), front_csv(out))];
    }
    let mut jobs: Vec<(String, String)> = std::fs::read_dir(out)
        .expect("a study's output")
        .flatten()
        .filter(|e| e.path().join("front.csv").exists())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), front_csv(&e.path())))
        .collect();
    jobs.sort();
    assert!(!jobs.is_empty(), "no job directories in {}", out.display());
    jobs
}

/// The same study run with `--direct` into `out`: its job fronts.
fn direct_job_fronts(args: &[&str], out: &std::path::Path) -> Vec<(String, String)> {
    let mut all = vec!["run", "--direct", "--quiet", "--out", out.to_str().unwrap()];
    all.extend(args);
    assert!(Command::new(binary("coordinator")).args(&all).status().expect("runs").success(), "direct run failed");
    job_fronts(out)
}

#[test]
fn suspension_problems_through_worker_processes_behind_zenohd_give_the_direct_fronts() {
    let cases: [(&str, &[&str]); 4] = [
        ("passive", &["--suspension", "passive", "--pop", "32", "--generations", "8", "--seed", "5"]),
        ("semi-active", &["--suspension", "semi-active", "--pop", "32", "--generations", "8", "--seed", "6"]),
        (
            "passive-pipelined",
            &["--suspension", "passive", "--pop", "32", "--generations", "10", "--seed", "7", "--pipeline", "2"],
        ),
        (
            "robust",
            &[
                "--suspension",
                "passive",
                "--robust",
                "worst",
                "--robust-roads",
                "R2",
                "--pop",
                "24",
                "--generations",
                "6",
            ],
        ),
    ];
    for (name, args) in cases {
        let dir = scratch(&format!("fleet-{name}"));
        let ep = endpoint(free_port());
        let _zenohd = zenohd(&ep, None, &dir, "zenohd");
        let workers: Vec<Proc> = (0..3).map(|i| worker(&ep, &dir, &format!("w{i}"))).collect();
        let mut coord = coordinator(&ep, args, &dir.join("bus"), &dir);
        workers[first_with_a_lease(&workers)].signal("KILL");
        assert_eq!(coord.wait(LONG), Some(0), "{name}: {}", coord.log_text());
        assert_eq!(job_fronts(&dir.join("bus")), direct_job_fronts(args, &dir.join("direct")), "{name}");
    }
}

#[test]
fn a_worker_cut_off_longer_than_its_lease_deadline_loses_nothing() {
    let dir = scratch("fleet-cut");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let proxy = LatencyProxy::start(([127, 0, 0, 1], port).into(), Duration::from_millis(2)).expect("proxy");
    let behind = worker(&proxy.endpoint(), &dir, "behind-proxy");
    let _direct_worker = worker(&endpoint(port), &dir, "direct");
    let args = [
        "--problem",
        "diagnostic",
        "--diagnostic-busy-us",
        "20000",
        "--pop",
        "24",
        "--generations",
        "6",
        "--seed",
        "9",
    ];
    let mut coord = coordinator(&endpoint(port), &args, &dir.join("bus"), &dir);
    behind.wait_for_log("first lease", LONG);
    // Longer than the shortest lease deadline (2 s): its lease is lost and re-queued.
    proxy.cut();
    std::thread::sleep(Duration::from_secs(5));
    proxy.restore();
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    assert_eq!(front_csv(&dir.join("bus")), direct_front(&args, &dir.join("direct")));
    let transport = &front_json(&dir.join("bus"))["transport"];
    assert_eq!(transport["results"].as_u64(), Some(24 * 6), "every candidate recorded once: {transport}");
    let retaken =
        ["requeued_deadline", "requeued_lost_worker"].iter().map(|k| transport[k].as_u64().unwrap_or(0)).sum::<u64>();
    assert!(retaken > 0, "the cut-off worker's lease was retaken: {transport}");
}

#[test]
fn thirty_two_workers_with_churn_give_the_direct_front_in_bounded_memory_and_a_quiet_log() {
    let dir = scratch("fleet-churn");
    let ep = endpoint(free_port());
    let _zenohd = zenohd(&ep, None, &dir, "zenohd");
    let mut workers: Vec<Proc> = (0..32).map(|i| worker(&ep, &dir, &format!("w{i}"))).collect();
    let args = ["--suspension", "passive", "--pop", "200", "--generations", "40", "--seed", "4"];
    let out = dir.join("bus");
    let log = dir.join("coordinator.log");
    // Spawned without RUST_LOG: what a user sees with --quiet.
    let mut coord = Command::new(binary("coordinator"))
        .args(["run", "--quiet", "--connect", &ep, "--out", out.to_str().unwrap()])
        .args(args)
        .env_remove("RUST_LOG")
        .stdout(std::fs::File::create(dir.join("coordinator.stdout")).expect("stdout file"))
        .stderr(std::fs::File::create(&log).expect("log"))
        .spawn()
        .expect("coordinator starts");
    let pid = coord.id();
    // Eight killed at once, among them one known to hold work.
    let first = first_with_a_lease(&workers);
    for k in 0..8 {
        workers[(first + k) % 32].signal("KILL");
    }
    workers.extend((32..40).map(|i| worker(&ep, &dir, &format!("w{i}"))));
    // Peak memory, sampled until the run ends.
    let mut peak_kb = 0u64;
    let deadline = std::time::Instant::now() + LONG;
    let status = loop {
        if let Ok(text) = std::fs::read_to_string(format!("/proc/{pid}/status"))
            && let Some(kb) = text
                .lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1).and_then(|v| v.parse::<u64>().ok()))
        {
            peak_kb = peak_kb.max(kb);
        }
        if let Some(status) = coord.try_wait().expect("wait") {
            break status;
        }
        assert!(std::time::Instant::now() < deadline, "the run did not end");
        std::thread::sleep(Duration::from_millis(50));
    };
    let stderr = std::fs::read_to_string(&log).expect("log");
    assert!(status.success(), "{stderr}");
    let stdout = std::fs::read_to_string(dir.join("coordinator.stdout")).expect("stdout");
    assert!(peak_kb > 0, "the coordinator's memory was sampled");
    assert!(peak_kb < 64 * 1024, "coordinator peak RSS {} MB", peak_kb / 1024);
    assert_eq!(stdout, "", "--quiet prints nothing on stdout");
    // Warnings aside (deaths are worth one), nothing; and never a line per worker.
    let lines: Vec<&str> = stderr.lines().collect();
    assert!(lines.iter().all(|l| l.contains("WARN") || l.contains("ERROR")), "--quiet printed:\n{stderr}");
    assert!(lines.len() < 16, "{} log lines for 40 workers:\n{stderr}", lines.len());
    assert_eq!(job_fronts(&out), direct_job_fronts(&args, &dir.join("direct")));
    let transport = &front_json(&out)["transport"];
    // The killed worker held its first lease: it is re-queued when the departure is confirmed,
    // unless copies to proven workers (of what unproven workers hold) recorded it first.
    let retaken = ["requeued_lost_worker", "copied_from_unproven"]
        .iter()
        .map(|k| transport[k].as_u64().unwrap_or(0))
        .sum::<u64>();
    assert!(retaken > 0, "a kill landed mid-run and its lease was retaken: {transport}");
    assert_eq!(transport["poisoned"].as_u64(), Some(0), "workers killed together fail no candidate: {transport}");
    assert_eq!(transport["results"].as_u64(), Some(200 * 40), "{transport}");
    eprintln!("coordinator peak RSS {} kB, {} log lines, transport {transport}", peak_kb, lines.len());
}

#[test]
fn workers_forced_to_different_kernel_variants_give_the_direct_front_and_a_missing_variant_is_refused() {
    let variants: Vec<&str> = common::simulate::cpu::SimdVariant::available().into_iter().map(|v| v.name()).collect();
    let dir = scratch("fleet-simd");
    let ep = endpoint(free_port());
    let _zenohd = zenohd(&ep, None, &dir, "zenohd");
    let workers: Vec<Proc> = variants
        .iter()
        .map(|v| {
            let args = ["--connect", ep.as_str(), "--threads", "1", "--name", v];
            Proc::spawn_with_env("worker", &args, &[("SUSPENSION_SIMD", v)], &dir, v)
        })
        .collect();
    let args = ["--suspension", "active", "--pop", "48", "--generations", "6", "--seed", "11"];
    let mut coord = coordinator(&ep, &args, &dir.join("bus"), &dir);
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    for w in &workers {
        assert!(w.log_text().contains("first lease"), "worker {} took no part: {}", w.name, w.log_text());
    }
    assert_eq!(job_fronts(&dir.join("bus")), direct_job_fronts(&args, &dir.join("direct")));
    // A variant that does not exist, or that this CPU lacks, stops a worker before it serves.
    let missing = common::simulate::cpu::SimdVariant::ALL.into_iter().find(|v| !v.is_available());
    for (value, expected) in [("sse9", "is not a kernel variant".to_string())]
        .into_iter()
        .chain(missing.map(|v| (v.name(), format!("SUSPENSION_SIMD={} asks for a vector unit", v.name()))))
    {
        let out = Command::new(binary("worker"))
            .args(["--connect", ep.as_str()])
            .env("SUSPENSION_SIMD", value)
            .output()
            .expect("runs");
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{value}: {err}");
        assert!(err.contains(&expected), "{value}: {err}");
    }
}

#[test]
fn a_pipelined_run_over_several_workers_killed_and_resumed_gives_the_direct_front() {
    // Several workers return leases out of order, so a checkpoint may hold generations partly
    // told (how the dispatcher keeps a generation handed out in part is pinned exactly by
    // `coordinator/tests/dispatcher.rs`); the resumed run hands out only what lacks a result.
    let dir = scratch("fleet-pipelined-resume");
    let ep = endpoint(free_port());
    let _zenohd = zenohd(&ep, None, &dir, "zenohd");
    let _workers: Vec<Proc> = (0..3).map(|i| worker(&ep, &dir, &format!("w{i}"))).collect();
    let args = [
        "--problem",
        "diagnostic",
        "--diagnostic-vars",
        "3",
        "--diagnostic-busy-us",
        "1500",
        "--pop",
        "64",
        "--generations",
        "40",
        "--seed",
        "23",
        "--pipeline",
        "2",
    ];
    let ckpt = dir.join("ckpt");
    let mut with_checkpoint = args.to_vec();
    with_checkpoint.extend(["--checkpoint", ckpt.to_str().unwrap()]);
    let mut first = coordinator(&ep, &with_checkpoint, &dir.join("bus"), &dir);
    let deadline = std::time::Instant::now() + LONG;
    while !ckpt.join("state.bin").exists() {
        assert!(std::time::Instant::now() < deadline && first.is_running(), "no checkpoint: {}", first.log_text());
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(700));
    assert!(first.is_running(), "the run finished before it could be killed");
    first.signal("KILL");
    first.wait(LONG);
    let mut resumed = Proc::spawn("coordinator", &["resume", ckpt.to_str().unwrap()], &dir, "resumed");
    assert_eq!(resumed.wait(LONG), Some(0), "{}", resumed.log_text());
    assert!(!resumed.log_text().contains("not-in-lease"), "{}", resumed.log_text());
    assert_eq!(job_fronts(&dir.join("bus")), direct_job_fronts(&args, &dir.join("direct")));
}
