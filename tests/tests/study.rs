//! The study as an engineer uses it: one command for the paper's three suspensions, the effective
//! configuration, checkpoints that survive SIGKILL, and Ctrl-C that still leaves results.

use std::process::Command;
use std::time::Duration;

use end_to_end::*;

const LONG: Duration = Duration::from_secs(180);

fn coordinator_ok(args: &[&str]) -> std::process::Output {
    let out = Command::new(binary("coordinator")).args(args).output().expect("coordinator runs");
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
    out
}

#[test]
fn the_paper_study_writes_fronts_chosen_designs_plots_and_report() {
    let dir = scratch("study");
    let out = dir.join("out");
    coordinator_ok(&[
        "run",
        "--pop",
        "20",
        "--generations",
        "8",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    for kind in ["passive", "active", "semi-active"] {
        for file in ["front.csv", "front.json", "history.csv", "chosen.json", "response.csv"] {
            assert!(out.join(kind).join(file).exists(), "{kind}/{file}");
        }
        let chosen: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join(kind).join("chosen.json")).unwrap()).unwrap();
        assert!(chosen["objectives"]["max_seat_acc"].as_f64().unwrap() > 0.0);
        let header = std::fs::read_to_string(out.join(kind).join("response.csv")).unwrap();
        assert!(header.starts_with("t_s,seat_acc_mps2"));
    }
    for plot in ["fronts", "front-passive", "front-active", "front-semi-active", "responses", "hypervolume"] {
        for ext in ["svg", "png"] {
            let path = out.join(format!("{plot}.{ext}"));
            assert!(std::fs::metadata(&path).map(|m| m.len() > 1000).unwrap_or(false), "{}", path.display());
        }
    }
    let svg = std::fs::read_to_string(out.join("responses.svg")).unwrap();
    assert!(
        svg.contains("Seat acceleration") && svg.contains("time (s)") && svg.contains("semi-active"),
        "axes and legend"
    );
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        report.contains("| passive |") && report.contains("3.06") && report.contains("Our road is not the paper's")
    );
    // the saved configuration repeats the run exactly
    let again = dir.join("again");
    coordinator_ok(&[
        "run",
        "--config",
        out.join("config.toml").to_str().unwrap(),
        "--out",
        again.to_str().unwrap(),
        "--quiet",
    ]);
    for kind in ["passive", "active", "semi-active"] {
        assert_eq!(read(&out.join(kind), "front.csv"), read(&again.join(kind), "front.csv"));
    }
}

fn read(dir: &std::path::Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap()
}

#[test]
fn print_config_shows_the_effective_configuration() {
    let out =
        coordinator_ok(&["run", "--problem", "bnh", "--pop", "12", "--seed", "9", "--road", "R3", "--print-config"]);
    let text = String::from_utf8(out.stdout).unwrap();
    let value: toml::Value = toml::from_str(&text).expect("valid TOML");
    assert_eq!(value["problem"]["name"].as_str(), Some("bnh"));
    assert_eq!(value["optimizer"]["pop_size"].as_integer(), Some(12));
    assert_eq!(value["optimizer"]["seed"].as_integer(), Some(9));
    assert_eq!(value["road"]["name"].as_str(), Some("R3"));
    for table in ["vehicle", "simulation", "design_space", "objectives", "transport", "output"] {
        assert!(value.get(table).is_some(), "{table} missing");
    }
    let err = Command::new(binary("coordinator")).args(["run", "--config", "/nonexistent.toml"]).output().unwrap();
    assert!(String::from_utf8_lossy(&err.stderr).contains("cannot read config file /nonexistent.toml"));
}

fn slow_args(out: &std::path::Path) -> Vec<String> {
    let mut v: Vec<String> =
        ["run", "--problem", "diagnostic", "--diagnostic-vars", "3", "--diagnostic-busy-us", "3000"]
            .iter()
            .map(|s| s.to_string())
            .collect();
    v.extend(["--pop", "16", "--generations", "40", "--seed", "17", "--quiet", "--out"].iter().map(|s| s.to_string()));
    v.push(out.to_str().unwrap().to_string());
    v
}

#[test]
fn a_run_killed_with_sigkill_resumes_to_the_identical_front() {
    killed_and_resumed("resume", &[]);
}

#[test]
fn a_pipelined_run_killed_with_sigkill_resumes_to_the_identical_front() {
    // Its checkpoints hold generations in flight, some of their results already in.
    killed_and_resumed("resume-pipelined", &["--pipeline", "2"]);
}

/// A run with `extra` flags, SIGKILLed after its first checkpoint and resumed, gives the front of
/// the same run uninterrupted.
fn killed_and_resumed(name: &str, extra: &[&str]) {
    let dir = scratch(name);
    let reference = dir.join("reference");
    let mut args = slow_args(&reference);
    args.extend(extra.iter().map(|s| s.to_string()));
    coordinator_ok(&args.iter().map(String::as_str).collect::<Vec<_>>());
    let out = dir.join("out");
    let ckpt = dir.join("ckpt");
    let mut args = slow_args(&out);
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(["--checkpoint".to_string(), ckpt.to_str().unwrap().to_string()]);
    let mut run = Proc::spawn("coordinator", &args.iter().map(String::as_str).collect::<Vec<_>>(), &dir, "first");
    let deadline = std::time::Instant::now() + LONG;
    while !ckpt.join("state.bin").exists() {
        assert!(std::time::Instant::now() < deadline && run.is_running(), "no checkpoint written");
        std::thread::sleep(Duration::from_millis(10));
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(run.is_running(), "the run finished before it could be killed");
    run.signal("KILL");
    run.wait(LONG);
    assert!(!out.join("front.csv").exists());
    let mut resumed = Proc::spawn("coordinator", &["resume", ckpt.to_str().unwrap()], &dir, "resumed");
    assert_eq!(resumed.wait(LONG), Some(0), "{}", resumed.log_text());
    assert!(resumed.log_text().contains("resuming from"));
    assert_eq!(read(&out, "front.csv"), read(&reference, "front.csv"));
}

#[test]
fn a_corrupt_or_missing_checkpoint_is_refused_clearly() {
    let dir = scratch("corrupt");
    let ckpt = dir.join("ckpt");
    let out = dir.join("out");
    coordinator_ok(&[
        "run",
        "--problem",
        "zdt1",
        "--pop",
        "8",
        "--generations",
        "3",
        "--checkpoint",
        ckpt.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    let state = ckpt.join("state.bin");
    let good = std::fs::read(&state).unwrap();
    let resume_error = || {
        let o = Command::new(binary("coordinator")).args(["resume", ckpt.to_str().unwrap()]).output().unwrap();
        assert!(!o.status.success());
        String::from_utf8_lossy(&o.stderr).to_string()
    };
    std::fs::write(&state, &good[..good.len() / 2]).unwrap();
    assert!(resume_error().contains("is corrupt"), "truncated");
    let mut flipped = good.clone();
    flipped[0] ^= 0xff;
    std::fs::write(&state, &flipped).unwrap();
    let e = resume_error();
    assert!(e.contains("not a checkpoint") || e.contains("corrupt"), "{e}");
    std::fs::write(&state, b"").unwrap();
    assert!(resume_error().contains("corrupt"));
    // a checkpoint of another format version (another program version) is refused by name
    let mut other_format = good.clone();
    // (after the magic, nine bytes as a bincode varint, the format: one byte)
    let at = 9 + other_format[9..].iter().position(|&b| b == 2).expect("the format field");
    other_format[at] = 3;
    std::fs::write(&state, &other_format).unwrap();
    let e = resume_error();
    assert!(e.contains("has format 3, this program reads format 2"), "{e}");
    std::fs::remove_file(&state).unwrap();
    assert!(resume_error().contains("cannot read checkpoint"));
}

#[test]
fn ctrl_c_writes_the_current_front_and_says_so() {
    let dir = scratch("sigint");
    let out = dir.join("out");
    let mut args = slow_args(&out);
    args.retain(|a| a != "--quiet");
    let mut run = Proc::spawn("coordinator", &args.iter().map(String::as_str).collect::<Vec<_>>(), &dir, "run");
    run.wait_for_log("gen ", LONG);
    run.signal("INT");
    assert_eq!(run.wait(LONG), Some(130), "{}", run.log_text());
    assert!(run.log_text().contains("stopped at generation"), "{}", run.log_text());
    let json: serde_json::Value = serde_json::from_str(&read(&out, "front.json")).unwrap();
    assert_eq!(json["stopped_early"], true);
    assert!(json["generations"].as_u64().unwrap() < 40);
    assert!(!read(&out, "front.csv").is_empty());
}
