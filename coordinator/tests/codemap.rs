//! ARCHITECTURE.md's codemap names every Rust source file of the workspace: a file added without
//! a line there fails this test. A file is named when its name appears in backticks (`ledger.rs`);
//! `mod.rs`, `lib.rs` and `main.rs` are named by their folder (`dashboard/`, `serving/`) or by
//! their path (`dashboard/mod.rs`).

use std::path::{Path, PathBuf};

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name().to_string_lossy().to_string();
        if path.is_dir() {
            if !matches!(name.as_str(), "target" | "golden" | "assets") && !name.starts_with('.') {
                sources(&path, out);
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
}

#[test]
fn the_codemap_names_every_source_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let map = std::fs::read_to_string(root.join("ARCHITECTURE.md")).expect("ARCHITECTURE.md");
    let mut files = Vec::new();
    for top in ["common", "coordinator", "worker", "tests"] {
        sources(&root.join(top), &mut files);
    }
    assert!(files.len() > 50, "found only {} files", files.len());
    // Every `quoted` token of the map; a file is named by a token that ends its path.
    let tokens: Vec<&str> = map.split('`').skip(1).step_by(2).collect();
    let names_path = |path: &str| tokens.iter().any(|t| path == *t || path.ends_with(&format!("/{t}")));
    let mut missing = Vec::new();
    for file in &files {
        let relative = file.strip_prefix(&root).unwrap().to_string_lossy().replace('\\', "/");
        let name = file.file_name().unwrap().to_string_lossy().to_string();
        let ok = match name.as_str() {
            // A module or crate root is named by its folder (`dashboard/`, `serving/`): the folder
            // itself, or for a crate's src/ or tests/ root, the crate's folder.
            "mod.rs" | "lib.rs" | "main.rs" => {
                let dir = relative.rsplit_once('/').map_or("", |(d, _)| d);
                let crate_dir = dir.strip_suffix("/src").or_else(|| dir.strip_suffix("/tests")).unwrap_or(dir);
                names_path(&relative) || names_path(&format!("{dir}/")) || names_path(&format!("{crate_dir}/"))
            }
            _ => names_path(&relative),
        };
        if !ok {
            missing.push(relative);
        }
    }
    assert!(missing.is_empty(), "ARCHITECTURE.md's codemap does not name: {missing:#?}");
}
