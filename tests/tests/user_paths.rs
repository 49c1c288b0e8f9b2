//! What users rely on, end to end, with the real binaries: the README's main job at its defaults,
//! a study killed in its second suspension and resumed, a robust study resumed, three objectives
//! with constraints through worker processes, the per-corner design layout. The tests wait on exit
//! codes and files, never on log text.

use std::path::Path;
use std::process::Command;
use std::time::{Duration, Instant, SystemTime};

use end_to_end::*;

const LONG: Duration = Duration::from_secs(300);
const KINDS: [&str; 3] = ["passive", "active", "semi-active"];

fn read(path: &Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&read(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn coordinator_ok(args: &[&str]) {
    let out = Command::new(binary("coordinator")).args(args).output().expect("coordinator runs");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

/// A PNG: its signature, an IHDR chunk with a non-zero size, and an IEND chunk at the end.
fn assert_png(path: &Path) {
    let bytes = std::fs::read(path).unwrap();
    assert!(bytes.starts_with(b"\x89PNG\r\n\x1a\n"), "{}: not a PNG", path.display());
    assert_eq!(&bytes[12..16], b"IHDR", "{}", path.display());
    let width = u32::from_be_bytes(bytes[16..20].try_into().unwrap());
    let height = u32::from_be_bytes(bytes[20..24].try_into().unwrap());
    assert!(width >= 100 && height >= 100, "{}: {width} x {height}", path.display());
    assert!(bytes.ends_with(b"IEND\xaeB`\x82"), "{}: truncated", path.display());
}

/// An SVG: one root element with a size, closed, with drawing in it.
fn assert_svg(path: &Path) {
    let text = read(path);
    assert!(text.starts_with("<svg ") && text.trim_end().ends_with("</svg>"), "{}: not a whole SVG", path.display());
    assert!(text.contains("width=\"") && text.contains("height=\""), "{}", path.display());
    assert_eq!(text.matches("<svg").count(), 1, "{}", path.display());
    assert!(text.matches("<text").count() >= 4, "{}: no axes or labels", path.display());
    assert!(
        text.contains("<circle") || text.contains("<polyline") || text.contains("<path"),
        "{}: empty",
        path.display()
    );
}

fn plots_are_valid(out: &Path) -> usize {
    let mut n = 0;
    for entry in std::fs::read_dir(out).unwrap() {
        let path = entry.unwrap().path();
        match path.extension().and_then(|e| e.to_str()) {
            Some("png") => assert_png(&path),
            Some("svg") => assert_svg(&path),
            _ => continue,
        }
        n += 1;
    }
    n
}

fn objectives(chosen: &serde_json::Value) -> (f64, f64) {
    let o = &chosen["objectives"];
    (o["max_seat_acc"].as_f64().unwrap(), o["max_roll"].as_f64().unwrap())
}

#[test]
fn the_readme_main_job_at_its_defaults_gives_three_fronts_a_report_and_valid_plots() {
    let dir = scratch("main-job");
    let out = dir.join("out");
    // The README's command, as it stands: `coordinator run --out out`.
    let mut run = Proc::spawn("coordinator", &["run", "--out", out.to_str().unwrap()], &dir, "study");
    assert_eq!(run.wait(LONG), Some(0), "{}", run.log_text());
    for kind in KINDS {
        let front = read(&out.join(kind).join("front.csv"));
        assert!(front.lines().count() > 10, "{kind}: a front of {} designs", front.lines().count() - 1);
        let doc = json(&out.join(kind).join("front.json"));
        assert_eq!(doc["evaluations"], 25_000, "{kind}: pop 100 x 250 generations");
    }
    let chosen: Vec<serde_json::Value> = KINDS.iter().map(|k| json(&out.join(k).join("chosen.json"))).collect();
    for (kind, c) in KINDS.iter().zip(&chosen) {
        for (name, g) in c["constraints"].as_object().unwrap() {
            assert!(g.as_f64().unwrap() <= 0.0, "{kind}: chosen design violates {name} ({g})");
        }
    }
    let passive = objectives(&chosen[0]);
    for (kind, c) in KINDS.iter().zip(&chosen).skip(1) {
        let (seat, roll) = objectives(c);
        assert!(seat < passive.0 && roll < passive.1, "{kind} ({seat}, {roll}) does not beat passive {passive:?}");
    }
    let report = read(&out.join("report.md"));
    for kind in KINDS {
        assert!(report.contains(&format!("| {kind} |")), "the report has no row for {kind}");
    }
    let plots = plots_are_valid(&out);
    assert!(plots >= 12, "{plots} plots");
    for name in ["fronts", "responses", "hypervolume", "front-passive", "front-active", "front-semi-active"] {
        for ext in ["svg", "png"] {
            assert!(out.join(format!("{name}.{ext}")).exists(), "{name}.{ext}");
        }
    }
}

/// Runs a study with a checkpoint and SIGKILLs it once the first `done` jobs have written their
/// fronts and the next has checkpointed twice; returns once it is dead.
fn kill_during_job(args: &[String], ckpt: &Path, first_done: &Path, not_yet: &Path, dir: &Path) {
    let all: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut run = Proc::spawn("coordinator", &all, dir, "killed");
    let state = ckpt.join("state.bin");
    let modified = || std::fs::metadata(&state).and_then(|m| m.modified()).ok();
    let deadline = Instant::now() + LONG;
    while !first_done.exists() {
        assert!(run.is_running() && Instant::now() < deadline, "the first job never finished: {}", run.log_text());
        std::thread::sleep(Duration::from_millis(5));
    }
    let mut seen: Vec<SystemTime> = modified().into_iter().collect();
    while seen.len() < 3 {
        assert!(run.is_running(), "the study ended before it could be killed");
        if let Some(t) = modified()
            && seen.last() != Some(&t)
        {
            seen.push(t);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    run.signal("KILL");
    run.wait(LONG);
    assert!(!not_yet.exists(), "killed too late: {} exists", not_yet.display());
}

fn strings(v: &[&str]) -> Vec<String> {
    v.iter().map(|s| s.to_string()).collect()
}

/// The files a resumed study must reproduce exactly: every front, chosen design and the report.
fn compare_results(out: &Path, reference: &Path, jobs: &[&str]) {
    for job in jobs {
        for file in ["front.csv", "chosen.json", "response.csv"] {
            assert_eq!(read(&out.join(job).join(file)), read(&reference.join(job).join(file)), "{job}/{file}");
        }
    }
    assert_eq!(read(&out.join("report.md")), read(&reference.join("report.md")), "report.md");
}

#[test]
fn a_study_killed_in_its_second_suspension_resumes_to_the_identical_fronts_and_report() {
    let dir = scratch("resume-all");
    let study = ["run", "--suspension", "all", "--pop", "100", "--generations", "100", "--seed", "5", "--no-plots"];
    let reference = dir.join("reference");
    let mut args = strings(&study);
    args.extend(strings(&["--quiet", "--out", reference.to_str().unwrap()]));
    coordinator_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let (out, ckpt) = (dir.join("out"), dir.join("ckpt"));
    let mut args = strings(&study);
    args.extend(strings(&["--quiet", "--out", out.to_str().unwrap(), "--checkpoint", ckpt.to_str().unwrap()]));
    kill_during_job(&args, &ckpt, &out.join("passive/front.csv"), &out.join("active/front.csv"), &dir);
    let mut resumed = Proc::spawn("coordinator", &["resume", ckpt.to_str().unwrap(), "--quiet"], &dir, "resumed");
    assert_eq!(resumed.wait(LONG), Some(0), "{}", resumed.log_text());
    compare_results(&out, &reference, &KINDS);
}

#[test]
fn a_robust_study_killed_in_its_robust_run_resumes_to_the_identical_fronts_and_report() {
    let dir = scratch("resume-robust");
    let study = [
        "run",
        "--suspension",
        "passive",
        "--robust",
        "worst",
        "--robust-roads",
        "iso8608:C:1",
        "--pop",
        "60",
        "--generations",
        "80",
        "--seed",
        "9",
        "--no-plots",
    ];
    let reference = dir.join("reference");
    let mut args = strings(&study);
    args.extend(strings(&["--quiet", "--out", reference.to_str().unwrap()]));
    coordinator_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let (out, ckpt) = (dir.join("out"), dir.join("ckpt"));
    let mut args = strings(&study);
    args.extend(strings(&["--quiet", "--out", out.to_str().unwrap(), "--checkpoint", ckpt.to_str().unwrap()]));
    kill_during_job(&args, &ckpt, &out.join("passive/front.csv"), &out.join("passive-robust/front.csv"), &dir);
    let mut resumed = Proc::spawn("coordinator", &["resume", ckpt.to_str().unwrap(), "--quiet"], &dir, "resumed");
    assert_eq!(resumed.wait(LONG), Some(0), "{}", resumed.log_text());
    compare_results(&out, &reference, &["passive", "passive-robust"]);
    assert!(read(&out.join("report.md")).contains("Robust designs on roads neither was tuned on"));
}

#[test]
fn three_objectives_with_constraints_through_worker_processes_give_the_direct_front() {
    let dir = scratch("three-objectives");
    let port = free_port();
    let _router = router(port, &dir, "router");
    let ep = endpoint(port);
    let args = [
        "--suspension",
        "passive",
        "--objectives",
        "max_seat_acc,max_roll,weighted_rms_seat_acc",
        "--constraints",
        "max_tyre_deflection<=0.05,max_suspension_deflection<=0.127",
        "--pop",
        "24",
        "--generations",
        "6",
        "--seed",
        "4",
    ];
    let _workers: Vec<Proc> = (0..2)
        .map(|i| {
            let name = format!("w{i}");
            Proc::spawn("worker", &["--connect", &ep, "--threads", "1", "--name", &name], &dir, &name)
        })
        .collect();
    let out = dir.join("bus");
    let mut all = vec!["run", "--connect", &ep, "--out", out.to_str().unwrap()];
    all.extend(args);
    let mut coordinator = Proc::spawn("coordinator", &all, &dir, "coordinator");
    assert_eq!(coordinator.wait(LONG), Some(0), "{}", coordinator.log_text());
    assert_eq!(front_csv(&out), direct_front(&args, &dir.join("direct")));
    assert!(front_json(&out)["transport"]["workers_seen"].as_u64().unwrap() >= 1);
    let header = front_csv(&out).lines().next().unwrap().to_string();
    for column in ["weighted_rms_seat_acc", "tyre_deflection", "suspension_travel"] {
        assert!(header.contains(column), "{column} missing from {header}");
    }
    assert_svg(&out.join("fronts-pairs.svg"));
    assert_eq!(front_json(&out)["transport"]["results"], 24 * 6);
}

#[test]
fn the_per_corner_layout_runs_reports_and_its_chosen_design_simulates_to_the_same_numbers() {
    let dir = scratch("per-corner");
    let config = dir.join("per-corner.toml");
    std::fs::write(&config, "[design_space]\nlayout = \"per-corner\"\n").unwrap();
    let out = dir.join("out");
    let cfg = config.to_str().unwrap();
    coordinator_ok(&[
        "run",
        "--config",
        cfg,
        "--suspension",
        "active",
        "--pop",
        "16",
        "--generations",
        "4",
        "--seed",
        "2",
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let header = front_csv(&out).lines().next().unwrap().to_string();
    let corners: Vec<String> =
        ["k", "c", "g"].iter().flat_map(|p| ["11", "12", "21", "22"].map(|c| format!("{p}_{c}"))).collect();
    for v in &corners {
        assert!(header.split(',').any(|h| h == v), "{v} missing from {header}");
    }
    let chosen = json(&out.join("chosen.json"));
    let variables = chosen["variables"].as_object().unwrap();
    assert_eq!(variables.len(), 16, "{variables:?}");
    let report = read(&out.join("report.md"));
    assert!(report.contains("| k_11 |") && report.contains("| g_22 |"), "per-corner rows in the report");
    // The chosen design, simulated on its own, gives the very numbers the study reported.
    let design: Vec<String> = variables.iter().map(|(k, v)| format!("{k}={}", v.as_f64().unwrap())).collect();
    let sim = Command::new(binary("coordinator"))
        .args(["simulate", "--config", cfg, "--suspension", "active", "--design", &design.join(",")])
        .output()
        .unwrap();
    assert!(sim.status.success(), "{}", String::from_utf8_lossy(&sim.stderr));
    let simulated: serde_json::Value = serde_json::from_slice(&sim.stdout).unwrap();
    assert_eq!(simulated["objectives"], chosen["objectives"]);
    assert_eq!(simulated["constraints"], chosen["constraints"]);
}
