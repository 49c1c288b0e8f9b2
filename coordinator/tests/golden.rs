//! Golden fronts: a few small runs whose `front.csv` must stay bit-identical. They were written
//! once (`GOLDEN_WRITE=1 cargo test --release --test golden`) and pin the results against
//! restructuring: a change of any of them must be deliberate and re-pinned in a commit that says why.

use std::path::{Path, PathBuf};
use std::process::Command;

/// name, then the arguments of `coordinator run --direct`.
const CASES: &[(&str, &[&str])] = &[
    ("zdt1", &["--problem", "zdt1", "--pop", "20", "--generations", "12", "--seed", "1"]),
    ("bnh", &["--problem", "bnh", "--pop", "16", "--generations", "10", "--seed", "8"]),
    ("osy", &["--problem", "osy", "--pop", "20", "--generations", "10", "--seed", "4"]),
    ("passive", &["--suspension", "passive", "--pop", "16", "--generations", "4", "--seed", "3"]),
    ("active", &["--suspension", "active", "--pop", "16", "--generations", "4", "--seed", "3"]),
    ("semi-active", &["--suspension", "semi-active", "--pop", "16", "--generations", "4", "--seed", "3"]),
    (
        "active-per-corner",
        &["--suspension", "active", "--config", "per-corner.toml", "--pop", "12", "--generations", "3", "--seed", "5"],
    ),
    (
        "passive-three-objectives",
        &[
            "--suspension",
            "passive",
            "--objectives",
            "max_seat_acc,max_roll,weighted_rms_seat_acc",
            "--pop",
            "12",
            "--generations",
            "3",
            "--seed",
            "6",
        ],
    ),
    (
        "semi-active-robust-roads",
        &[
            "--suspension",
            "semi-active",
            "--road",
            "R2",
            "--robust",
            "worst",
            "--robust-roads",
            "iso8608:C:1",
            "--pop",
            "12",
            "--generations",
            "3",
            "--seed",
            "2",
        ],
    ),
];

fn golden_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Runs one case into a fresh directory; the path of its front (robust runs write two).
fn run_case(name: &str, args: &[&str]) -> Vec<(String, String)> {
    let out = std::env::temp_dir().join(format!("golden-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let status = Command::new(env!("CARGO_BIN_EXE_coordinator"))
        .current_dir(golden_dir())
        .args(["run", "--direct", "--quiet", "--no-plots", "--out", out.to_str().unwrap()])
        .args(args)
        .status()
        .expect("coordinator runs");
    assert!(status.success(), "{name}: coordinator failed");
    let mut fronts = Vec::new();
    for sub in ["", "semi-active", "semi-active-robust"] {
        let path = out.join(sub).join("front.csv");
        if let Ok(text) = std::fs::read_to_string(&path) {
            let file = if sub.is_empty() { format!("{name}.csv") } else { format!("{name}.{sub}.csv") };
            fronts.push((file, text));
        }
    }
    let _ = std::fs::remove_dir_all(&out);
    assert!(!fronts.is_empty(), "{name}: no front.csv written");
    fronts
}

#[test]
fn fronts_are_bit_identical_to_the_pinned_ones() {
    let write = std::env::var_os("GOLDEN_WRITE").is_some();
    for (name, args) in CASES {
        for (file, text) in run_case(name, args) {
            let path = golden_dir().join(&file);
            if write {
                std::fs::write(&path, &text).unwrap();
                continue;
            }
            let pinned = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            assert!(text == pinned, "{file}: the front differs from the pinned one:\n{text}\n--- pinned:\n{pinned}");
        }
    }
}
