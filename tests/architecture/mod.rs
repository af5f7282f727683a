//! The invariants of ARCHITECTURE.md that a reading of the sources can check.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).expect("read a source directory") {
        let path = entry.expect("a directory entry").path();
        if path.is_dir() {
            out.extend(rust_files(&path));
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
    out.sort();
    out
}

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// Lines of `path` outside `//` comments.
fn code_lines(path: &Path) -> Vec<(usize, String)> {
    std::fs::read_to_string(path)
        .expect("read a source file")
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim_start().starts_with("//"))
        .map(|(i, l)| (i + 1, l.to_string()))
        .collect()
}

#[test]
fn nothing_outside_cli_imports_cli() {
    let mut offenders = Vec::new();
    for dir in ["src", "tests", "benches", "examples"] {
        let dir = root().join(dir);
        if !dir.exists() {
            continue;
        }
        for file in rust_files(&dir) {
            let rel = file.strip_prefix(root()).unwrap().to_path_buf();
            if rel.starts_with("src/cli") || rel == Path::new("src/main.rs") {
                continue;
            }
            if rel.starts_with("tests/architecture") {
                continue;
            }
            for (n, line) in code_lines(&file) {
                if line.contains("crate::cli") || line.contains("reefscout::cli") {
                    offenders.push(format!("{}:{n}: {}", rel.display(), line.trim()));
                }
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "imports of cli:\n{}",
        offenders.join("\n")
    );
}

#[test]
fn survey_never_reads_ground_truth() {
    // What ground truth looks like from the library: the site's areas and coverage, the
    // substrate labels, the label raster, the simulator's click simulation.
    const GROUND_TRUTH: [&str; 8] = [
        ".gt(",
        ".gt_total(",
        ".cover(",
        ".hard_substrate",
        "labels",
        "simulate_clicks",
        "crate::sim",
        "crate::site::Site",
    ];
    let mut offenders = Vec::new();
    let files = rust_files(&root().join("src/survey"));
    assert!(files.len() >= 5, "src/survey has {} files", files.len());
    for file in files {
        for (n, line) in code_lines(&file) {
            if let Some(word) = GROUND_TRUTH.iter().find(|w| line.contains(*w)) {
                offenders.push(format!("{}:{n}: {word}: {}", file.display(), line.trim()));
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "survey reads ground truth:\n{}",
        offenders.join("\n")
    );
}
