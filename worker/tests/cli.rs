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
