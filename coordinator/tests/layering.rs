//! The layering rules of ARCHITECTURE.md, checked on the source: which module may use what.
//! A rule broken here is a design change, not a test to loosen.

use std::fs;
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace holds the coordinator").to_path_buf()
}

/// Every `.rs` file under `dir` (relative to the workspace), with its text.
fn sources(dir: &str) -> Vec<(String, String)> {
    fn walk(path: &Path, out: &mut Vec<PathBuf>) {
        if path.is_dir() {
            let mut entries: Vec<_> = fs::read_dir(path).expect("a readable source dir").flatten().collect();
            entries.sort_by_key(|e| e.path());
            for entry in entries {
                walk(&entry.path(), out);
            }
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path.to_path_buf());
        }
    }
    let root = workspace();
    let mut files = Vec::new();
    walk(&root.join(dir), &mut files);
    assert!(!files.is_empty(), "no sources under {dir}");
    files
        .into_iter()
        .map(|p| {
            let text = fs::read_to_string(&p).expect("a readable source file");
            (p.strip_prefix(&root).expect("under the workspace").display().to_string(), text)
        })
        .collect()
}

/// The lines of `text` outside comments that contain any of `needles`.
fn code_lines_with<'a>(text: &'a str, needles: &[&str]) -> Vec<&'a str> {
    text.lines()
        .filter(|l| !l.trim_start().starts_with("//"))
        .filter(|l| needles.iter().any(|n| l.contains(n)))
        .collect()
}

fn assert_none(dir: &str, except: &[&str], needles: &[&str], rule: &str) {
    let mut broken = Vec::new();
    for (path, text) in sources(dir) {
        if except.iter().any(|e| path.ends_with(&format!("/{e}")) || path.contains(&format!("/{e}/"))) {
            continue;
        }
        for line in code_lines_with(&text, needles) {
            broken.push(format!("{path}: {}", line.trim()));
        }
    }
    assert!(broken.is_empty(), "{rule}:\n{}", broken.join("\n"));
}

#[test]
fn nothing_below_the_command_line_imports_it() {
    assert_none(
        "coordinator/src",
        &["cli", "main.rs"],
        &["crate::cli", "coordinator::cli"],
        "only main and cli use cli",
    );
}

#[test]
fn the_dispatcher_and_the_optimizer_do_no_io_and_read_no_clock() {
    let io = ["zenoh", "tokio", "Instant", "SystemTime", "std::thread", "std::fs", "std::net", "println!", "eprintln!"];
    assert_none("coordinator/src/bus/dispatcher", &[], &io, "the dispatcher is pure: time is an argument");
    assert_none("coordinator/src/optimizer", &[], &io, "the optimizer is a pure ask/tell state machine");
    for file in ["coordinator/src/dashboard/state.rs", "coordinator/src/bus/ledger.rs", "coordinator/src/live.rs"] {
        assert_none(file, &[], &io, "what live viewers are shown is decided without I/O: time is an argument");
    }
}

#[test]
fn the_physics_does_not_know_the_wire_and_does_no_io() {
    for dir in ["common/src/simulate", "common/src/problems"] {
        assert_none(dir, &[], &["protocol", "std::fs", "std::net", "zenoh", "tokio"], "physics and problems are pure");
    }
    let physics = ["comfort.rs", "design.rs", "metrics.rs", "model.rs", "road.rs", "vehicle.rs"];
    for (path, text) in sources("common/src") {
        if physics.iter().any(|f| path.ends_with(&format!("common/src/{f}"))) {
            let bad = code_lines_with(&text, &["protocol", "std::fs", "std::net"]);
            assert!(bad.is_empty(), "{path} is physics and must not know the wire or do I/O: {bad:?}");
        }
    }
}

#[test]
fn only_binaries_exit_the_process_and_files_are_written_in_one_place() {
    for dir in ["coordinator/src", "worker/src", "common/src"] {
        assert_none(dir, &["main.rs"], &["process::exit"], "library code returns errors; main decides exit codes");
    }
    let writes = ["fs::write", "File::create", "OpenOptions"];
    assert_none("coordinator/src", &["files.rs"], &writes, "every coordinator file is written by files.rs");
    assert_none("common/src", &[], &writes, "common does no file I/O");
}
