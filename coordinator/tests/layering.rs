//! The layering rules of ARCHITECTURE.md. Most are Cargo's: the pure layers are crates whose
//! manifests name no async runtime, no Zenoh and no I/O crate, so their code cannot reach them;
//! the first test holds the manifests to that. The rest is what Cargo cannot express (a clock, the
//! environment, the OS's randomness, leaving the process, writing files), checked on the source
//! with exact paths. A rule broken here is a design change, not a test to loosen.

use std::collections::BTreeSet;
use std::fs;
use std::path::{Path, PathBuf};

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().expect("the workspace holds the coordinator").to_path_buf()
}

/// The crates that do no I/O and read no clock, by directory: what each may depend on is another
/// of them or one of [`PURE_EXTERNAL`].
const PURE_CRATES: &[&str] =
    &["common", "common/protocol", "coordinator/optimizer", "coordinator/dispatcher", "worker/serving"];

/// Crates from crates.io that compute and do nothing else (no threads, files, sockets or clock).
const PURE_EXTERNAL: &[&str] =
    &["bincode", "libm", "nalgebra", "proptest", "rand", "rand_chacha", "ring", "serde", "sha2", "thiserror"];

/// The names under `[dependencies]` and `[dev-dependencies]` of a manifest (each `name = ...` or
/// `name.workspace = true` line of those tables).
fn dependencies(manifest: &str) -> BTreeSet<String> {
    let mut names = BTreeSet::new();
    let mut in_deps = false;
    for line in manifest.lines().map(str::trim) {
        if line.starts_with('[') {
            in_deps = line == "[dependencies]" || line == "[dev-dependencies]";
            continue;
        }
        if in_deps && let Some((key, _)) = line.split_once('=') {
            let name = key.trim().split('.').next().unwrap_or_default().trim();
            if !name.is_empty() && !name.starts_with('#') {
                names.insert(name.to_string());
            }
        }
    }
    names
}

/// The package name of a manifest.
fn package_name(manifest: &str) -> String {
    manifest
        .lines()
        .find_map(|l| l.trim().strip_prefix("name = "))
        .map(|n| n.trim_matches('"').to_string())
        .expect("a [package] name")
}

#[test]
fn the_pure_crates_depend_on_nothing_that_does_io() {
    let root = workspace();
    let pure: BTreeSet<String> = PURE_CRATES
        .iter()
        .map(|dir| package_name(&fs::read_to_string(root.join(dir).join("Cargo.toml")).expect("a manifest")))
        .collect();
    let mut broken = Vec::new();
    for dir in PURE_CRATES {
        let manifest = fs::read_to_string(root.join(dir).join("Cargo.toml")).expect("a manifest");
        for dep in dependencies(&manifest) {
            if !pure.contains(&dep) && !PURE_EXTERNAL.contains(&dep.as_str()) {
                broken.push(format!("{dir}/Cargo.toml depends on {dep}"));
            }
        }
    }
    assert!(broken.is_empty(), "a pure crate may depend only on pure crates:\n{}", broken.join("\n"));
    // The physics and the problems cannot know the wire: the protocol is built on them, not in them.
    let common = fs::read_to_string(root.join("common/Cargo.toml")).expect("a manifest");
    assert!(!dependencies(&common).contains("protocol"), "common must not depend on the protocol");
}

/// Every `.rs` file under `dir` (relative to the workspace), with its path and text.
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

/// Code lines of a source (comments left out), each with its `use` groups written out: `use
/// std::{fs, time::Instant};` also reads as `std::fs` and `std::time::Instant`, so a grouped
/// import cannot hide a path.
fn code_lines(text: &str) -> Vec<String> {
    fn expand(prefix: &str, group: &str, out: &mut Vec<String>) {
        let mut depth = 0;
        let mut start = 0;
        let bytes: Vec<char> = group.chars().collect();
        let mut parts = Vec::new();
        for (i, c) in bytes.iter().enumerate() {
            match c {
                '{' => depth += 1,
                '}' => depth -= 1,
                ',' if depth == 0 => {
                    parts.push(bytes[start..i].iter().collect::<String>());
                    start = i + 1;
                }
                _ => {}
            }
        }
        parts.push(bytes[start..].iter().collect::<String>());
        for part in parts.iter().map(|p| p.trim()).filter(|p| !p.is_empty()) {
            match part.split_once("::{") {
                Some((head, rest)) => expand(&format!("{prefix}{head}::"), rest.trim_end_matches('}'), out),
                None => out.push(format!("{prefix}{part}")),
            }
        }
    }
    let mut lines = Vec::new();
    for line in text.lines().map(str::trim).filter(|l| !l.starts_with("//")) {
        lines.push(line.to_string());
        if let Some(rest) = line.strip_prefix("use ").or_else(|| line.strip_prefix("pub use "))
            && let Some((head, group)) = rest.split_once("::{")
        {
            let group = group.trim_end_matches(';').trim_end_matches('}');
            let mut paths = Vec::new();
            expand(&format!("{head}::"), group, &mut paths);
            lines.extend(paths);
        }
    }
    lines
}

/// What reaches outside a computation: the clock, the environment, the OS's randomness, threads,
/// files, sockets, processes, the terminal.
const IMPURE: &[&str] = &[
    "Instant",
    "SystemTime",
    "RandomState",
    "std::env",
    "env::var",
    "std::fs",
    "std::net",
    "std::thread",
    "std::process",
    "make_rng",
    "thread_rng",
    "OsRng",
    "getrandom",
    "SystemRandom",
    "println!",
    "eprintln!",
];

/// The lines of the files at these exact paths (or under these exact directories) that contain
/// any of `needles`, except the files listed in `except` (exact paths).
fn offending(places: &[&str], except: &[&str], needles: &[&str]) -> Vec<String> {
    let mut broken = Vec::new();
    for place in places {
        for (path, text) in sources(place) {
            if except.contains(&path.as_str()) {
                continue;
            }
            for line in code_lines(&text) {
                if let Some(n) = needles.iter().find(|n| line.contains(*n)) {
                    broken.push(format!("{path}: `{n}` in: {line}"));
                }
            }
        }
    }
    broken
}

#[test]
fn pure_code_reads_no_clock_no_environment_and_no_os_randomness() {
    let sources: Vec<String> = PURE_CRATES.iter().map(|c| format!("{c}/src")).collect();
    let mut places: Vec<&str> = sources.iter().map(String::as_str).collect();
    // What live viewers are shown is decided without I/O: time is an argument.
    places.extend([
        "coordinator/src/dashboard/messages.rs",
        "coordinator/src/dashboard/board.rs",
        "coordinator/src/dashboard/places.rs",
        "coordinator/src/dashboard/views.rs",
        "coordinator/src/bus/ledger.rs",
        "coordinator/src/live",
    ]);
    // The places a pure crate starts threads, scoped and joined before they return, results kept
    // by position: a batch spread over cores, and the accuracy table's roads. The diagnostic
    // problem stands in for a costly simulator when deployments are tested: it spends real time
    // (busy or asleep) and may abort, by design.
    let except = ["common/src/parallel.rs", "common/src/simulate/accuracy.rs", "common/src/problems/diagnostic.rs"];
    let broken = offending(&places, &except, IMPURE);
    assert!(
        broken.is_empty(),
        "pure code must take the time, randomness and settings as arguments:\n{}",
        broken.join("\n")
    );
    let threads = offending(&["common/src/parallel.rs"], &[], &["Instant", "std::env", "std::fs", "std::net"]);
    assert!(threads.is_empty(), "parallel.rs only spreads a batch over threads:\n{}", threads.join("\n"));
}

#[test]
fn only_the_binaries_leave_the_process() {
    let exits = ["process::exit", "process::abort", "libc::abort", "libc::_exit"];
    // The binaries decide exit codes; the diagnostic problem aborts on purpose (it tests how a
    // deployment survives a worker that dies on chosen designs, behind --allow-aborting-problems).
    let except = ["coordinator/src/main.rs", "worker/src/main.rs", "common/src/problems/diagnostic.rs"];
    let broken = offending(&["coordinator/src", "worker/src", "common/src"], &except, &exits);
    assert!(broken.is_empty(), "library code returns errors; main decides exit codes:\n{}", broken.join("\n"));
}

#[test]
fn every_coordinator_file_is_written_in_one_place() {
    let writes = ["fs::write", "File::create", "OpenOptions", "fs::rename", "fs::copy"];
    let broken = offending(&["coordinator/src"], &["coordinator/src/files.rs"], &writes);
    assert!(broken.is_empty(), "every coordinator file is written by files.rs:\n{}", broken.join("\n"));
}

#[test]
fn grouped_imports_are_read_path_by_path() {
    let lines = code_lines("use std::{fs, time::{Duration, Instant}};\n// use std::env;\nlet x = 1;");
    for path in ["std::fs", "std::time::Duration", "std::time::Instant"] {
        assert!(lines.iter().any(|l| l == path), "{path} in {lines:?}");
    }
    assert!(!lines.iter().any(|l| l.contains("std::env")), "comments are not code");
    assert_eq!(offending(&["coordinator/src/files.rs"], &[], &["fs::rename"]).len(), 1, "the rule can fire");
}
