//! Compact results: what a grid's report needs, small enough to commit. Per finished run:
//! `analysis.json` (every table and claim reads it), `eval.json`, `config.toml` (the resolved
//! configuration), `progress.csv` cut to the report's columns and thinned to at most
//! [`MAX_ROWS`] rows for the figures, and
//! the models the analysis read — the final one, the best one and Table 1's snapshots — but
//! no checkpoint or optimizer state. The analysis records the thinned log's digest, so the
//! report checks the compact copy as it checks a full run; `vigil reproduce --merge` on one
//! or more compact directories rebuilds the report without training or verifying anything.

use super::analysis::{self, RunAnalysis};
use super::grid::{Preset, RunSpec, Shard};
use super::inputs::{digest, EVAL, PROGRESS};
use super::runner;
use anyhow::{bail, Context, Result};
use std::path::Path;

/// Most rows of a compact progress.csv (the last row is always kept: the log reaches the
/// budget).
pub const MAX_ROWS: usize = 500;

/// `text` (a progress.csv) cut to `columns` (all of them with `None`) and at most
/// [`MAX_ROWS`] rows: every k-th row, counted back from the last.
pub fn thin(text: &str, columns: Option<&[&str]>) -> String {
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let keep: Vec<usize> = match columns {
        Some(columns) => {
            columns.iter().filter_map(|c| header.iter().position(|h| h == c)).collect()
        }
        None => (0..header.len()).collect(),
    };
    let project = |line: &str| -> String {
        let cells: Vec<&str> = line.split(',').collect();
        keep.iter()
            .map(|&k| cells.get(k).copied().unwrap_or_default())
            .collect::<Vec<_>>()
            .join(",")
    };
    let rows: Vec<&str> = lines.collect();
    let step = rows.len().div_ceil(MAX_ROWS).max(1);
    let mut out = project(&header.join(","));
    out.push('\n');
    let last = rows.len().saturating_sub(1);
    for (i, row) in rows.iter().enumerate() {
        if (last - i).is_multiple_of(step) {
            out.push_str(&project(row));
            out.push('\n');
        }
    }
    out
}

/// Copies the compact results of every finished run of `runs` from the grid directory `from`
/// into the compact directory `to` (whose grid file the caller made). Returns the runs copied.
pub fn copy_runs(from: &Path, to: &Path, runs: &[RunSpec]) -> Result<usize> {
    let mut copied = 0;
    for spec in runs {
        if !runner::is_done(from, spec) {
            continue;
        }
        let (src, dst) = (runner::run_dir(from, spec), runner::run_dir(to, spec));
        // The run's files, checked against its analysis before anything is copied.
        super::runs::RunData::load(spec.clone(), src.clone())?;
        let mut analysis: RunAnalysis = runner::read_analysis(&src)?;
        std::fs::create_dir_all(&dst).with_context(|| dst.display().to_string())?;
        let read = |name: &str| -> Result<Vec<u8>> {
            let path = src.join(name);
            std::fs::read(&path).with_context(|| path.display().to_string())
        };
        let progress = read(PROGRESS)?;
        let text = std::str::from_utf8(&progress).context("progress.csv: not UTF-8")?;
        let progress = thin(text, Some(&super::inputs::COLUMNS));
        analysis.digests.insert(PROGRESS.to_string(), digest(progress.as_bytes()));
        let mut models: Vec<String> = vec!["final.safetensors".into(), analysis.best.clone()];
        models.extend(analysis.table1.iter().map(|r| r.snapshot.clone()));
        models.sort();
        models.dedup();
        for name in models.iter().map(String::as_str).chain([EVAL, "config.toml"]) {
            let path = dst.join(name);
            if let Some(parent) = path.parent() {
                std::fs::create_dir_all(parent).with_context(|| parent.display().to_string())?;
            }
            vigil_nn::write_atomic(&path, &read(name)?)?;
        }
        vigil_nn::write_atomic(&dst.join(PROGRESS), progress.as_bytes())?;
        let json = serde_json::to_string_pretty(&analysis).expect("an analysis serialises");
        vigil_nn::write_atomic(&dst.join(analysis::FILE), json.as_bytes())?;
        copied += 1;
    }
    Ok(copied)
}

/// What a compact copy keeps of each Safe-DroneRun run: what the report reads (the curves,
/// the final policy's violation, the run's presence) and what says how it was trained. Its
/// event files, ONNX copy, online properties (≈ 300 KB) and lock stay behind.
const DRONE_FILES: [&str; 5] =
    ["config.toml", PROGRESS, "eval.json", "violation.json", "final.safetensors"];

/// Copies the Safe-DroneRun results of a grid directory, when it has them.
pub fn copy_drone(from: &Path, to: &Path) -> Result<()> {
    let Some(src) = super::drone::find(&[from.to_path_buf()]).pop() else { return Ok(()) };
    let dst = to.join(super::drone::DIR);
    for entry in walk(&src)? {
        let rel = entry.strip_prefix(&src).expect("a file under the directory");
        // Run directories' own files only, not the benchmark's figure or summary.
        if rel.components().count() != 2
            || !rel.file_name().is_some_and(|n| DRONE_FILES.iter().any(|f| n == *f))
        {
            continue;
        }
        let path = dst.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| parent.display().to_string())?;
        }
        let bytes = std::fs::read(&entry).with_context(|| entry.display().to_string())?;
        let bytes = if rel.file_name().is_some_and(|n| n == PROGRESS) {
            thin(std::str::from_utf8(&bytes).context("progress.csv: not UTF-8")?, None).into_bytes()
        } else {
            bytes
        };
        vigil_nn::write_atomic(&path, &bytes)?;
    }
    Ok(())
}

/// The files under `dir` (checkpoints left out: a compact copy holds no training state).
fn walk(dir: &Path) -> Result<Vec<std::path::PathBuf>> {
    let mut files = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(|| dir.display().to_string())? {
        let path = entry?.path();
        if path.is_dir() {
            if path.file_name().is_some_and(|n| n != "checkpoints") {
                files.extend(walk(&path)?);
            }
        } else {
            files.push(path);
        }
    }
    Ok(files)
}

/// Refuses to compact a grid whose runs were analysed by other code, or nothing at all.
pub fn check_copied(copied: usize, from: &Path, preset: &Preset, shard: Shard) -> Result<()> {
    if copied == 0 {
        bail!(
            "{} (preset `{}`, slice {shard}) holds no finished run analysed by this vigil: run \
             (or --resume) its slice first",
            from.display(),
            preset.name
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thinning_keeps_the_last_row_and_the_columns_asked_for() {
        let mut text = String::from("a,b,c\n");
        for i in 0..1234 {
            text.push_str(&format!("{i},{},{}\n", i * 2, i * 3));
        }
        let thin_text = thin(&text, Some(&["c", "a"]));
        let lines: Vec<&str> = thin_text.lines().collect();
        assert_eq!(lines[0], "c,a");
        // Every third row, counted back from the last: 1234 rows, at most 500 kept.
        assert_eq!(lines.len() - 1, 412);
        assert_eq!(*lines.last().unwrap(), "3699,1233");
        assert_eq!((lines[1], lines[2]), ("0,0", "9,3"));
        assert_eq!(thin("a,b\n1,2\n", None), "a,b\n1,2\n");
    }

    #[test]
    fn a_drone_run_is_copied_without_its_event_files_lock_and_online_properties() {
        let root = std::env::temp_dir().join(format!("vigil-copy-drone-{}", std::process::id()));
        let run = root.join("grid").join(super::super::drone::DIR).join("PPO-seed3");
        std::fs::create_dir_all(run.join("checkpoints")).unwrap();
        let kept = DRONE_FILES;
        let left =
            ["events.out.tfevents.1.vm.vigil", ".lock", "final.onnx", "online-properties.toml"];
        for name in kept.iter().chain(&left) {
            std::fs::write(run.join(name), "a,b\n1,2\n").unwrap();
        }
        std::fs::write(run.join("checkpoints/last.safetensors"), "x").unwrap();
        std::fs::write(run.parent().unwrap().join("drone-run.svg"), "<svg/>").unwrap();
        copy_drone(&root.join("grid"), &root.join("out")).unwrap();
        let out = root.join("out").join(super::super::drone::DIR);
        let mut copied: Vec<String> = walk(&out)
            .unwrap()
            .iter()
            .map(|p| p.strip_prefix(&out).unwrap().display().to_string())
            .collect();
        copied.sort();
        let mut want: Vec<String> = kept.iter().map(|n| format!("PPO-seed3/{n}")).collect();
        want.sort();
        assert_eq!(copied, want);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
