//! `coordinator run` end to end: the result files, their round trip, determinism, bad input.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn coordinator(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coordinator")).args(args).output().expect("coordinator runs")
}

fn out_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("run-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn run_ok(args: &[&str]) {
    let out = coordinator(args);
    assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
}

fn read(dir: &Path, file: &str) -> String {
    std::fs::read_to_string(dir.join(file)).unwrap_or_else(|e| panic!("{file}: {e}"))
}

#[test]
fn writes_front_and_history_that_read_back_to_the_same_bits() {
    let dir = out_dir("bnh");
    run_ok(&[
        "run",
        "--problem",
        "bnh",
        "--pop",
        "40",
        "--generations",
        "30",
        "--seed",
        "5",
        "--out",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    let csv = read(&dir, "front.csv");
    let mut lines = csv.lines();
    assert_eq!(lines.next().unwrap(), "x1,x2,f1,f2,g1,g2");
    let rows: Vec<Vec<f64>> = lines.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert!(!rows.is_empty() && rows.len() <= 40);
    let json: serde_json::Value = serde_json::from_str(&read(&dir, "front.json")).unwrap();
    assert_eq!(json["problem"], "bnh");
    assert_eq!(json["seed"], 5);
    let front = json["front"].as_array().unwrap();
    assert_eq!(front.len(), rows.len());
    for (row, design) in rows.iter().zip(front) {
        let from_json = [
            &design["variables"]["x1"],
            &design["variables"]["x2"],
            &design["objectives"]["f1"],
            &design["objectives"]["f2"],
            &design["constraints"]["g1"],
            &design["constraints"]["g2"],
        ];
        for (a, b) in row.iter().zip(from_json) {
            assert_eq!(a.to_bits(), b.as_f64().unwrap().to_bits(), "csv and json differ");
        }
        // the csv text is what re-evaluating the design gives, to the bit
        let (f, g) = common::problems::Benchmark::Bnh.evaluate(&row[..2]);
        assert_eq!([f, g].concat(), row[2..].to_vec());
        assert!(row[4] <= 0.0 && row[5] <= 0.0, "front designs are feasible");
    }
    let history = read(&dir, "history.csv");
    let mut h = history.lines();
    assert_eq!(h.next().unwrap(), "generation,evaluations,hypervolume,n_feasible,elapsed_s");
    let rows: Vec<Vec<f64>> = h.map(|l| l.split(',').map(|v| v.parse().unwrap()).collect()).collect();
    assert_eq!(rows.len(), 30);
    assert_eq!(rows.last().unwrap()[1], 1200.0);
    assert!(rows.last().unwrap()[2] > rows[0][2], "hypervolume grows");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_same_seed_gives_the_same_front_and_another_seed_does_not() {
    let (a, b, c, d) = (out_dir("seed-a"), out_dir("seed-b"), out_dir("seed-c"), out_dir("seed-d"));
    // In-process over Zenoh with 1 and 2 threads, another seed, and the direct evaluator.
    let runs = [(&a, "3", "1", false), (&b, "3", "2", false), (&c, "4", "2", false), (&d, "3", "2", true)];
    for (dir, seed, threads, direct) in runs {
        let mut args = vec!["run", "--problem", "suspension", "--suspension", "active", "--pop", "16"];
        args.extend(["--generations", "4", "--seed", seed, "--threads", threads, "--t-end", "2", "--quiet"]);
        args.extend(["--out", dir.to_str().unwrap()]);
        if direct {
            args.push("--direct");
        }
        run_ok(&args);
    }
    assert_eq!(read(&a, "front.csv"), read(&b, "front.csv"), "thread count changed the front");
    assert_eq!(read(&a, "front.csv"), read(&d, "front.csv"), "the bus changed the front");
    assert_ne!(read(&a, "front.csv"), read(&c, "front.csv"));
    assert!(read(&a, "front.csv").starts_with(
        "k_front,c_front,k_rear,c_rear,k_seat,c_seat,r_x,r_y,g_front,g_rear,max_seat_acc,max_roll,tyre_deflection,suspension_travel\n"
    ));
    for dir in [a, b, c, d] {
        std::fs::remove_dir_all(&dir).ok();
    }
}

#[test]
fn bad_settings_are_refused_with_a_clear_message() {
    let dir = out_dir("bad");
    let d = dir.to_str().unwrap();
    for (args, expected) in [
        (vec!["--pop", "3"], "pop_size must be at least 4"),
        (vec!["--generations", "0"], "generations must be at least 1"),
        (vec!["--p-c", "1.2"], "crossover probability p_c must be within [0, 1]"),
        (vec!["--p-m", "-0.5"], "mutation probability p_m must be within [0, 1]"),
        (vec!["--eta-c", "-1"], "eta_c must be a finite number >= 0"),
        (vec!["--problem", "zdt9"], "unknown problem `zdt9`"),
        (vec!["--suspension", "magnetic"], "unknown suspension `magnetic`"),
        (vec!["--pipeline", "-1"], "invalid value '-1' for '--pipeline <PIPELINE>'"),
        (vec!["--pipeline", "two"], "invalid value 'two' for '--pipeline <PIPELINE>'"),
        (vec!["--pipeline", "9"], "9 is not in 0..=8"),
    ] {
        let mut all = vec!["run", "--out", d, "--quiet"];
        all.extend(args.iter());
        let out = coordinator(&all);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(expected), "{args:?}: {err}");
        assert!(!err.contains("panicked"));
    }
    assert!(!dir.exists(), "nothing is written for a refused run");
}

#[test]
fn transport_flags_override_the_file_and_an_unknown_transport_key_is_refused() {
    let dir = out_dir("transport");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("run.toml");
    std::fs::write(&file, "[transport]\nthreads = 1\nlease_floor_ms = 900\nconnect = [\"tcp/127.0.0.1:9\"]\n").unwrap();
    let out = coordinator(&["run", "--config", file.to_str().unwrap(), "--threads", "2", "--print-config"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let printed: toml::Value = toml::from_str(&String::from_utf8(out.stdout).unwrap()).unwrap();
    let t = &printed["transport"];
    assert_eq!(t["threads"].as_integer(), Some(2), "the flag wins");
    assert_eq!(t["lease_floor_ms"].as_integer(), Some(900), "the file's value stays");
    assert_eq!(t["connect"].as_array().unwrap()[0].as_str(), Some("tcp/127.0.0.1:9"));
    std::fs::write(&file, "[transport]\nconect = [\"tcp/127.0.0.1:9\"]\n").unwrap();
    let out = coordinator(&["run", "--config", file.to_str().unwrap(), "--print-config"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("unknown key `conect` in [transport]"), "{err}");
}
