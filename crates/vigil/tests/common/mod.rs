//! What the command-line tests share: running the binary, reading its JSON, and checking that
//! bad input fails cleanly.
#![allow(dead_code)] // each test file uses a different part

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// The repository's test data folder, `data/` (see `data/README.md`).
pub fn data_dir() -> PathBuf {
    let p = repo().join("data");
    assert!(p.is_dir(), "test data not found at {} (the repository's data/ folder)", p.display());
    p
}

/// Runs `vigil` with `args` in `dir`.
pub fn vigil_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vigil")).args(args).current_dir(dir).output().unwrap()
}

/// Runs `vigil` from the repository root (so `examples/...` paths resolve).
pub fn vigil(args: &[&str]) -> Output {
    vigil_in(&repo(), args)
}

pub fn json(out: &Output) -> serde_json::Value {
    assert!(out.status.success(), "vigil failed: {}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).expect("stdout is one JSON document")
}

/// Exit code 2, a message on stderr containing every needle, and no panic.
pub fn assert_fails(args: &[&str], out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "args {args:?}: stderr {stderr}");
    assert!(!stderr.contains("panicked"), "args {args:?} panicked: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "args {args:?}: expected {n:?} in: {stderr}");
    }
}

/// A fresh path in a per-process temporary directory named after `tag`.
pub fn temp_path(tag: &str, name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// A run's progress.csv, one string per line, without its wall-clock columns (`Time/…`).
pub fn progress_without_time(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("progress.csv")).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !header[i].starts_with("Time/")).collect();
    let row = |line: &str| {
        let cells: Vec<&str> = line.split(',').collect();
        keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
    };
    text.lines().map(row).collect()
}

/// A `vigil reproduce` report's `tables.json` with its measured times (each table's
/// `time_columns`) blanked: what must be equal between runs, slices and machines.
pub fn report_tables_without_times(report: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(report.join("tables.json")).unwrap();
    let mut tables: serde_json::Value = serde_json::from_str(&text).unwrap();
    for t in tables.as_array_mut().unwrap() {
        let times: Vec<usize> = t["time_columns"]
            .as_array()
            .unwrap()
            .iter()
            .map(|c| c.as_u64().unwrap() as usize)
            .collect();
        for row in t["rows"].as_array_mut().unwrap() {
            for &c in &times {
                row[c] = serde_json::Value::Null;
            }
        }
    }
    tables
}
