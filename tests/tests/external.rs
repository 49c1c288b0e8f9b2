//! Your own model on the bus, for real: an external program (a small deterministic Python script)
//! evaluated `--direct`, and by worker processes behind zenohd 1.10.2 (per candidate and
//! `--batch` in one run, one of them SIGKILLed mid-run, one without the model skipping the run),
//! each front compared bit for bit with the direct one; a program that fails, hangs, writes NaN,
//! a 2 MB results file or wrong names fails only those candidates, each with its reason.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

use end_to_end::*;

const LONG: Duration = Duration::from_secs(240);

/// A deterministic two-objective model (BNH-like, one constraint) that can misbehave on chosen
/// bands of `a` when its first argument is `faulty`; with `--batch` it scores every candidate
/// of params.json in one run.
const MODEL: &str = r#"
import json, sys, time
faulty = sys.argv[1:] == ["faulty"]
def score(v):
    a, b = v["a"], v["b"]
    if faulty and 0.10 <= a < 0.16:
        sys.exit(3)
    if faulty and 0.30 <= a < 0.36:
        time.sleep(120)
    if faulty and 0.50 <= a < 0.56:
        return {"objectives": {"f1": float("nan"), "f2": 1.0}, "constraints": {"g1": 0.0}}
    if faulty and 0.70 <= a < 0.76:
        return {"objectives": {"f1": a, "F2": b}, "constraints": {"g1": 0.0}}
    if faulty and 0.90 <= a < 0.96:
        return {"objectives": {"f1": a, "f2": b}, "constraints": {"g1": 0.0}, "padding": "x" * 2000000}
    return {"objectives": {"f1": 4 * a * a + 4 * b * b, "f2": (a - 5) ** 2 + (b - 5) ** 2},
            "constraints": {"g1": (a - 5) ** 2 + b * b - 25.0}}
p = json.load(open("params.json"))
if "candidates" in p:
    out = {"results": [score(c["variables"]) for c in p["candidates"]]}
else:
    out = score(p["variables"])
json.dump(out, open("results.json", "w"))
"#;

fn write_model(dir: &Path) -> String {
    let path = dir.join("model.py");
    std::fs::write(&path, MODEL).expect("model.py");
    path.display().to_string()
}

/// The problem's flags: `external:bnh` over a in 0:1, b in -2:2.
fn problem(seed: &str, pop: &str, generations: &str) -> Vec<String> {
    [
        "--problem",
        "external:bnh",
        "--variables",
        "a=0:1,b=-2:2",
        "--objectives",
        "f1,f2",
        "--constraints",
        "g1",
        "--pop",
        pop,
        "--generations",
        generations,
        "--seed",
        seed,
    ]
    .iter()
    .map(|s| s.to_string())
    .collect()
}

fn worker(endpoint: &str, dir: &Path, name: &str, extra: &[&str]) -> Proc {
    let mut all = vec!["--connect", endpoint, "--threads", "1", "--name", name];
    all.extend(extra);
    Proc::spawn("worker", &all, dir, name)
}

fn coordinator(endpoint: &str, args: &[String], out: &Path, dir: &Path) -> Proc {
    let mut all =
        vec!["run", "--connect", endpoint, "--quiet", "--out", out.to_str().unwrap(), "--lease-floor-ms", "60000"];
    all.extend(strs(args));
    Proc::spawn("coordinator", &all, dir, "coordinator")
}

#[test]
fn program_workers_per_candidate_and_batch_give_the_direct_front_with_one_killed_and_one_without_the_model() {
    let dir = scratch("external-bus");
    let model = write_model(&dir);
    let spec = format!("bnh=python3 {model}");
    let args = problem("3", "16", "10");
    let mut direct_args = strs(&args);
    direct_args.extend(["--model", &spec, "--threads", "2"]);
    let direct = direct_front(&direct_args, &dir.join("direct"));
    // The generic report names the problem's variables, objectives and constraints.
    let report = std::fs::read_to_string(dir.join("direct/report.md")).expect("report.md");
    assert!(report.contains("# bnh: results") && report.contains("| # | a | b | f1 | f2 | g1 |"), "{report}");
    assert!(direct.starts_with("a,b,f1,f2,g1\n"), "{direct}");

    let port = free_port();
    let ep = endpoint(port);
    let _router = zenohd(&ep, None, &dir, "zenohd");
    let stranger = worker(&ep, &dir, "stranger", &["--model", "other=python3 -c pass"]);
    let single = worker(&ep, &dir, "single", &["--model", &spec]);
    let batch = worker(&ep, &dir, "batch", &["--model", &spec, "--batch"]);
    let mut coord = coordinator(&ep, &args, &dir.join("bus"), &dir);
    single.wait_for_log("first lease", LONG);
    batch.wait_for_log("first lease", LONG);
    single.signal("KILL");
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    assert_eq!(front_csv(&dir.join("bus")), direct, "the bus front differs from the direct one");
    let transport = &front_json(&dir.join("bus"))["transport"];
    assert_eq!(transport["results"].as_u64().unwrap(), 16 * 10, "every candidate recorded once: {transport}");
    // The worker without the model saw the run and skipped it, saying why; it took nothing.
    stranger.wait_for_log("which this worker does not have", LONG);
    assert!(!stranger.log_text().contains("first lease"), "{}", stranger.log_text());
}

#[test]
fn a_program_that_fails_hangs_or_writes_garbage_fails_only_those_candidates_each_with_its_reason() {
    let dir = scratch("external-faults");
    let model = write_model(&dir);
    let spec = format!("bnh=python3 {model} faulty");
    let args = problem("5", "20", "6");
    let mut direct_args = strs(&args);
    direct_args.extend(["--model", &spec, "--threads", "2", "--model-timeout-s", "8"]);
    let direct = direct_front(&direct_args, &dir.join("direct"));
    let failed = front_json(&dir.join("direct"))["failed_evaluations"].clone();
    let expected = [
        "the model exited with status 3",
        "the model ran over 8s and was killed with its process group",
        "results.json holds NaN or Infinity: a value is not finite",
        "results.json: unknown objective \"F2\"",
        "results.json is over 1048576 bytes (not read)",
    ];
    for reason in expected {
        assert!(failed[reason].as_u64().unwrap_or(0) > 0, "no failure `{reason}` in {failed}");
    }

    let port = free_port();
    let ep = endpoint(port);
    let _router = zenohd(&ep, None, &dir, "zenohd");
    let mut w = worker(&ep, &dir, "w", &["--model", &spec, "--model-timeout-s", "8", "--once"]);
    let mut coord = coordinator(&ep, &args, &dir.join("bus"), &dir);
    assert_eq!(coord.wait(LONG), Some(0), "{}", coord.log_text());
    assert_eq!(front_csv(&dir.join("bus")), direct, "the bus front differs from the direct one");
    assert_eq!(front_json(&dir.join("bus"))["failed_evaluations"], failed, "the same failures, counted alike");
    // The worker served the run to its end through every fault, and said what the program did.
    assert_eq!(w.wait(LONG), Some(0), "{}", w.log_text());
    let log = w.log_text();
    assert!(log.contains("the model exited with status 3") && log.contains("stderr:"), "{log}");
    // Every work directory was removed (none of this test's model is left in the temp dir).
    let left: Vec<_> = std::fs::read_dir(std::env::temp_dir())
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with(&format!("so-bnh-{}-", w.pid())))
        .collect();
    assert!(left.is_empty(), "work directories left: {left:?}");
}

#[test]
fn bad_external_problems_and_models_are_refused_naming_what_is_wrong() {
    let dir = scratch("external-cli");
    let model = write_model(&dir);
    let run = |extra: &[&str]| {
        let mut all =
            vec!["run", "--direct", "--quiet", "--out", dir.to_str().unwrap(), "--pop", "8", "--generations", "2"];
        all.extend(extra);
        let out = Command::new(binary("coordinator")).args(&all).output().expect("coordinator runs");
        assert!(!out.status.success(), "{extra:?} was accepted");
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let spec = format!("bnh=python3 {model}");
    let base = ["--problem", "external:bnh", "--objectives", "f1,f2", "--constraints", "none"];
    let with = |vars: &'static str| {
        let mut v: Vec<&str> = base.to_vec();
        v.extend(["--variables", vars, "--model", spec.as_str()]);
        v
    };
    for (vars, needle) in [
        ("a=1:1", "variable \"a\": the range 1:1 is empty"),
        ("a=0:1,a=0:2", "the name \"a\" is given twice"),
        ("a=0:x", "variable `a=0:x` is not name=lower:upper"),
        ("a b=0:1", "variable name \"a b\""),
    ] {
        let err = run(&with(vars));
        assert!(err.contains(needle), "{vars}: {err}");
    }
    let many: String = (0..1025).map(|i| format!("x{i}=0:1")).collect::<Vec<_>>().join(",");
    let mut args: Vec<&str> = base.to_vec();
    args.extend(["--variables", &many, "--model", &spec]);
    assert!(run(&args).contains("1025 variables is over the protocol's 1024"));
    let mut args: Vec<&str> = base.to_vec();
    args.extend(["--variables", "a=0:1"]);
    assert!(run(&args).contains("no model named \"bnh\" here"), "no --model");
    let mut args: Vec<&str> = base.to_vec();
    args.extend(["--variables", "a=0:1", "--model", "other=python3 x.py"]);
    assert!(run(&args).contains("no model named \"bnh\" here"));
    assert!(run(&["--problem", "external:a/b"]).contains("unknown problem `external:a/b`"));
    assert!(
        run(&["--problem", "external:bnh"])
            .contains("an external problem needs at least one variable and one objective")
    );
    assert!(run(&["--problem", "zdt1", "--model", &spec]).contains("--model is for --problem external:NAME"));
}

#[test]
fn a_problem_external_table_runs_like_the_flags() {
    let dir = scratch("external-toml");
    let model = write_model(&dir);
    let spec = format!("bnh=python3 {model}");
    let args = problem("9", "8", "3");
    let mut flags = strs(&args);
    flags.extend(["--model", &spec]);
    let from_flags = direct_front(&flags, &dir.join("flags"));
    let config = dir.join("run.toml");
    let toml = format!(
        "[problem]\nname = \"external:bnh\"\n[problem.external]\nvariables = [{{ name = \"a\", lower = 0.0, upper = 1.0 }}, {{ name = \"b\", lower = -2.0, upper = 2.0 }}]\nobjectives = [\"f1\", \"f2\"]\nconstraints = [\"g1\"]\n[optimizer]\npop_size = 8\ngenerations = 3\nseed = 9\n[transport]\nmodels = [{:?}]\n",
        spec
    );
    std::fs::write(&config, toml).unwrap();
    let from_file = direct_front(&["--config", config.to_str().unwrap()], &dir.join("file"));
    assert_eq!(from_file, from_flags);
    // The effective configuration written beside the results repeats the run.
    let saved = dir.join("flags/config.toml");
    assert_eq!(direct_front(&["--config", saved.to_str().unwrap()], &dir.join("again")), from_flags);
}
