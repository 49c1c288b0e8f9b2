//! The worker's command line (this test also makes `cargo test` build the worker binary).

use std::process::Command;

#[test]
fn help_names_the_bus_options_and_bad_flags_are_refused() {
    let out = Command::new(env!("CARGO_BIN_EXE_worker")).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in ["--connect", "--listen", "--zenoh-config", "--threads", "--once"] {
        assert!(help.contains(flag), "{flag} missing from --help");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_worker")).arg("--threads").arg("many").output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("invalid value 'many'"));
}

#[test]
fn a_bad_zenoh_config_file_is_named() {
    let path = std::env::temp_dir().join(format!("bad-zenoh-{}.json5", std::process::id()));
    std::fs::write(&path, "{ mode: 42 ").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_worker")).arg("--zenoh-config").arg(&path).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains(path.to_str().unwrap()), "{err}");
    std::fs::remove_file(&path).ok();
}

#[test]
fn model_options_are_listed_and_a_bad_model_is_named_before_anything_starts() {
    let out = Command::new(env!("CARGO_BIN_EXE_worker")).arg("--help").output().unwrap();
    let help = String::from_utf8_lossy(&out.stdout);
    for flag in ["--model", "--batch", "--model-timeout-s", "--keep-work-dirs"] {
        assert!(help.contains(flag), "{flag} missing from --help");
    }
    // Refused at start, without a router (nothing is listening on this port).
    for (model, needle) in [
        ("no-equals-sign", "is not NAME=PROGRAM [ARGS]"),
        ("a/b=python3 m.py", "model name `a/b`"),
        ("m=./does/not/exist.sh", "is not a file"),
        ("m='unclosed", "a single quote is not closed"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_worker"))
            .args(["--connect", "tcp/127.0.0.1:9", "--model", model])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{model}: {err}");
        assert!(err.contains(needle), "{model}: {err}");
    }
    let out = Command::new(env!("CARGO_BIN_EXE_worker"))
        .args(["--model", "a=true", "--model", "a=false", "--connect", "tcp/127.0.0.1:9"])
        .output()
        .unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("model a is registered twice"));
    let out = Command::new(env!("CARGO_BIN_EXE_worker")).args(["--model-timeout-s", "0"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("not a number of seconds above 0"));
}
