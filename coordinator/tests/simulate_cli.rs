//! `coordinator simulate` as scripts call it: JSON out, CSV trace, and clear errors on bad input.

use std::process::{Command, Output};

const MID: &str = "k_front=21500,c_front=1250,k_rear=25000,c_rear=1250,k_seat=100000,c_seat=2250,r_x=0.35,r_y=0.45";

fn simulate(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_coordinator")).arg("simulate").args(args).output().expect("coordinator runs")
}

fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "stderr: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON object")
}

fn error_of(args: &[&str]) -> String {
    let out = simulate(args);
    assert!(!out.status.success(), "expected failure for {args:?}");
    assert!(out.stdout.is_empty(), "nothing on stdout on error");
    let err = String::from_utf8_lossy(&out.stderr).to_string();
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn prints_objectives_constraints_and_metrics() {
    let v = json(&simulate(&["--suspension", "passive", "--design", MID]));
    let seat = v["objectives"]["max_seat_acc"].as_f64().unwrap();
    let roll = v["objectives"]["max_roll"].as_f64().unwrap();
    assert!(seat > 0.5 && seat < 50.0 && roll > 1e-3 && roll < 0.5, "{v}");
    assert!(v["constraints"]["tyre_deflection"].as_f64().unwrap() < 0.0);
    assert!(v["constraints"]["suspension_travel"].as_f64().is_some());
    for key in ["max_body_acc", "max_pitch_acc", "max_pitch", "max_susp_defl_11", "max_tyre_defl_22"] {
        assert!(v["metrics"][key].as_f64().unwrap() > 0.0, "{key}");
    }
}

#[test]
fn options_change_the_result_and_the_trace_is_written() {
    let dir = std::env::temp_dir().join(format!("simulate-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let trace = dir.join("trace.csv");
    let design = format!("{MID},g_front=2000,g_rear=2000");
    let base = json(&simulate(&["--suspension", "active", "--design", &design]));
    let other = json(&simulate(&[
        "--suspension",
        "active",
        "--design",
        &design,
        "--road",
        "R7",
        "--speed",
        "15",
        "--t-end",
        "3",
        "--dt",
        "0.0005",
        "--trace",
        trace.to_str().unwrap(),
    ]));
    assert_ne!(base["objectives"], other["objectives"]);
    let text = std::fs::read_to_string(&trace).unwrap();
    let mut lines = text.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("t_s,seat_acc_mps2,body_acc_mps2,pitch_acc_radps2,roll_rad,pitch_rad,susp_defl_11_m"));
    assert_eq!(lines.count(), 6001, "3 s at 0.5 ms plus t = 0");
    // A road file and a config file give the same answer as the matching options.
    std::fs::write(dir.join("road.toml"), "[[left]]\nheight_m = 0.1\nlength_m = 15.0\nstart_m = 10.0\n[[right]]\nheight_m = 0.1\nlength_m = 15.0\nstart_m = 60.0\n").unwrap();
    std::fs::write(
        dir.join("run.toml"),
        "[road]\nname = \"road.toml\"\nspeed_mps = 15.0\n[simulation]\nt_end_s = 3.0\ndt_s = 0.0005\n",
    )
    .unwrap();
    let from_files = json(&simulate(&[
        "--suspension",
        "active",
        "--design",
        &design,
        "--config",
        dir.join("run.toml").to_str().unwrap(),
    ]));
    assert_eq!(from_files, other);
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn bad_input_is_refused_with_a_message_naming_the_problem() {
    let with = |from: &str, to: &str| MID.replace(from, to);
    let cases: Vec<(Vec<String>, &str)> = vec![
        (vec!["--design".into(), format!("{MID},spring=3")], "unknown design variable `spring`"),
        (vec!["--design".into(), "k_front=21500".into()], "missing design variable(s)"),
        (vec!["--design".into(), with("k_front=21500", "k_front=1e6")], "above its upper bound 30000"),
        (vec!["--design".into(), with("r_y=0.45", "r_y=0.1")], "below its lower bound 0.2"),
        (vec!["--design".into(), with("c_seat=2250", "c_seat=NaN")], "must be finite"),
        (vec!["--design".into(), with("c_seat=2250", "c_seat=-inf")], "must be finite"),
        (vec!["--design".into(), MID.into(), "--road".into(), "R8".into()], "unknown road preset `R8`"),
        (vec!["--design".into(), MID.into(), "--dt".into(), "0".into()], "dt must be > 0"),
        (vec!["--design".into(), MID.into(), "--dt".into(), "-1e-3".into()], "dt must be > 0"),
        (vec!["--design".into(), MID.into(), "--t-end".into(), "0.001".into()], "t_end must be greater than dt"),
        (
            vec!["--design".into(), MID.into(), "--road".into(), "/nonexistent/road.toml".into()],
            "cannot read road file /nonexistent/road.toml",
        ),
    ];
    for (args, expected) in cases {
        let mut all = vec!["--suspension".to_string(), "passive".to_string()];
        all.extend(args);
        let refs: Vec<&str> = all.iter().map(String::as_str).collect();
        let err = error_of(&refs);
        assert!(err.contains(expected), "{refs:?}: expected `{expected}` in `{err}`");
    }
    let err = error_of(&["--suspension", "hydraulic", "--design", MID]);
    assert!(err.contains("unknown suspension `hydraulic`"), "{err}");
    let err = error_of(&[
        "--suspension",
        "semi-active",
        "--design",
        &format!("{MID},g_front=1,g_rear=1"),
        "--integrator",
        "exact",
    ]);
    assert!(err.contains("exact integrator needs a linear law"), "{err}");
}

#[test]
fn malformed_files_name_the_file_and_the_key() {
    let dir = std::env::temp_dir().join(format!("simulate-cli-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("bad.toml");
    std::fs::write(&config, "[vehicle]\nm_s = 730.0\nmass_seat = 75.0\n").unwrap();
    let err = error_of(&["--suspension", "passive", "--design", MID, "--config", config.to_str().unwrap()]);
    assert!(err.contains("bad.toml") && err.contains("unknown field `mass_seat`"), "{err}");
    std::fs::write(&config, "[simulation]\ndt_s = \"fast\"\n").unwrap();
    let err = error_of(&["--suspension", "passive", "--design", MID, "--config", config.to_str().unwrap()]);
    assert!(err.contains("bad.toml") && err.contains("dt_s"), "{err}");
    let road = dir.join("road.toml");
    std::fs::write(&road, "[[left]]\nheight_m = 0.1\nlength_m = 0.0\nstart_m = 1.0\n").unwrap();
    let err = error_of(&["--suspension", "passive", "--design", MID, "--road", road.to_str().unwrap()]);
    assert!(err.contains("road.toml") && err.contains("length_m must be > 0"), "{err}");
    std::fs::write(&road, "[[left]]\nheight = 0.1\n").unwrap();
    let err = error_of(&["--suspension", "passive", "--design", MID, "--road", road.to_str().unwrap()]);
    assert!(err.contains("road.toml") && err.contains("height"), "{err}");
    std::fs::remove_dir_all(&dir).ok();
}
