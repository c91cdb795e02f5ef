//! `vigil reproduce`: the paper's experiment grid in one command — training every task ×
//! algorithm × seed, analysing each run, and writing a report with curves, Tables 1–3,
//! ablations and the paper's claims tested across seeds.
//!
//! A grid directory holds `grid.json` (what grid and slice it is), `runs/<task>/<algorithm>/
//! seed<k>/` (ordinary run directories plus each run's `analysis.json`) and, for a whole grid,
//! `report/`. `--shard K/N` runs a deterministic slice; `--merge` builds one report from slices.

mod analysis;
mod claims;
mod compact;
mod curve;
mod drone;
mod grid;
mod inputs;
mod plot;
mod prove;
mod render;
mod report;
mod runner;
mod runs;
mod stats;
mod tables;

use anyhow::{bail, Context, Result};
use grid::{Preset, RunSpec, Shard};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(clap::Args)]
pub struct Args {
    /// Budget: `quick` (every table and figure, ≤ 20 minutes on 2 cores), `paper` (the full
    /// budget; its estimated time is printed first) or `tiny` (a smoke test).
    #[arg(long, default_value = "quick")]
    preset: String,
    /// The grid directory (created; an existing one is continued only with --resume).
    #[arg(long, default_value = "reproduce")]
    out: PathBuf,
    /// Run only slice K of N (1 <= K <= N) of the grid, e.g. from a Slurm array task.
    #[arg(long, conflicts_with = "merge")]
    shard: Option<String>,
    /// Continue the grid in --out if it holds one (finished runs are skipped, killed ones
    /// resumed), else start it: what a requeued Slurm task wants.
    #[arg(long)]
    resume: bool,
    /// Runs at once (default: the machine's cores); each run is single-threaded.
    #[arg(long)]
    jobs: Option<usize>,
    /// Build one report into --out from the grid directories of the shards of one grid (or
    /// from compact directories: see --compact).
    #[arg(long, num_args = 1.., value_name = "DIR", conflicts_with = "compact")]
    merge: Vec<PathBuf>,
    /// Copy the compact results of these grid directories (a grid's or its shards') into
    /// --out: per run its analysis, evaluation, configuration, a thinned progress.csv and the
    /// models the analysis read — small enough to commit; --merge rebuilds the report from
    /// them. Writes --out/report once every run of the grid is there.
    #[arg(long, num_args = 1.., value_name = "DIR", conflicts_with = "shard")]
    compact: Vec<PathBuf>,
    /// With --merge or --compact: write the report from the runs that are in even when some
    /// of the grid's are missing (its header says which); every claim is then tested on the
    /// seeds there are.
    #[arg(long)]
    partial: bool,
}

const GRID_FILE: &str = "grid.json";

/// What a grid directory holds (`grid.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
struct GridFile {
    vigil: String,
    preset: Preset,
    grid: String,
    shard: Shard,
    /// True for a directory made by --merge (a report, no runs of its own).
    #[serde(default)]
    merged: bool,
    /// True for a directory made by --compact (the results of runs, no training state).
    #[serde(default)]
    compact: bool,
}

pub fn run(args: Args) -> Result<()> {
    if !args.merge.is_empty() {
        return merge(&args.merge, &args.out, args.partial);
    }
    if !args.compact.is_empty() {
        return compact_into(&args.compact, &args.out, args.partial);
    }
    if args.partial {
        bail!("--partial applies to --merge and --compact (a grid's own report needs every run)");
    }
    let preset = Preset::named(&args.preset)?;
    let shard = match &args.shard {
        Some(s) => Shard::parse(s)?,
        None => Shard::WHOLE,
    };
    let all = grid::plan(&preset)?;
    let grid_hash = grid::grid_hash(&preset, &all);
    let runs = shard.select(&all);
    let jobs =
        args.jobs.unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |n| n.get()));
    if jobs == 0 || jobs > 1024 {
        bail!("--jobs {jobs}: expected 1 to 1024 runs at once");
    }
    let identity = GridFile {
        vigil: env!("CARGO_PKG_VERSION").into(),
        preset: preset.clone(),
        grid: grid_hash,
        shard,
        merged: false,
        compact: false,
    };
    claim(&args.out, &identity, args.resume)?;
    let _lock = vigil_rl::RunLock::acquire(&args.out)?;

    let steps: u64 = runs.iter().map(|r| r.config.steps).sum();
    let (done, left): (Vec<RunSpec>, Vec<RunSpec>) =
        runs.iter().cloned().partition(|r| runner::is_done(&args.out, r));
    // The finished runs' files are checked against their analyses first: one changed since is
    // refused now, before the rest of the slice trains.
    for r in &done {
        runs::RunData::load(r.clone(), runner::run_dir(&args.out, r))?;
    }
    let work = if left.is_empty() {
        "nothing left to run".to_string()
    } else {
        format!(
            "{} to do, estimated {} on {jobs} worker(s)",
            left.len(),
            duration(runner::estimate_seconds(&left, &preset, jobs))
        )
    };
    eprintln!(
        "grid `{}` {}: {} runs in this slice ({} of {} in the grid), {:.1} M environment steps; \
         {work}",
        preset.name,
        shard,
        runs.len(),
        runs.len(),
        all.len(),
        steps as f64 / 1e6,
    );
    runner::execute(&args.out, &preset, &runs, jobs)?;
    // Safe-DroneRun's seeds are shared out among the slices.
    drone::run(&args.out, &preset, shard)?;
    if shard != Shard::WHOLE {
        eprintln!(
            "shard {shard} done: {}; build the report with `vigil reproduce --merge <every shard's \
             directory> --out <dir>`",
            args.out.display()
        );
        return Ok(());
    }
    let data = load(&args.out, &runs)?;
    let drone = drone::find(std::slice::from_ref(&args.out));
    let meta = report::Meta { preset, grid_hash: identity.grid, shards: 1, drone, missing: vec![] };
    let dir = publish(&args.out, &data, &meta)?;
    println!("{}", dir.join("index.html").display());
    Ok(())
}

fn duration(seconds: f64) -> String {
    // An empty sum of f64 is -0.0: never print "-0 s".
    let seconds = if seconds > 0.0 { seconds } else { 0.0 };
    if seconds < 90.0 {
        format!("{seconds:.0} s")
    } else if seconds < 5400.0 {
        format!("{:.0} min", seconds / 60.0)
    } else {
        format!("{:.1} h", seconds / 3600.0)
    }
}

/// Makes `out` this grid's directory, or checks that it already is (continued only with
/// --resume).
fn claim(out: &Path, identity: &GridFile, resume: bool) -> Result<()> {
    let file = out.join(GRID_FILE);
    if file.is_file() {
        let existing = read_grid(out)?;
        if existing != *identity {
            bail!(
                "{} holds another grid (preset `{}`, slice {}, vigil {}); choose another --out",
                out.display(),
                existing.preset.name,
                existing.shard,
                existing.vigil
            );
        }
        if !resume {
            bail!("{} already holds this grid; continue it with --resume", out.display());
        }
        return Ok(());
    }
    if out.exists() {
        let mut entries = std::fs::read_dir(out)
            .with_context(|| format!("{}: not a directory", out.display()))?;
        if entries.next().is_some() {
            bail!("{} holds something else than a vigil grid; choose another --out", out.display());
        }
    }
    std::fs::create_dir_all(out).with_context(|| out.display().to_string())?;
    let json = serde_json::to_string_pretty(identity).expect("a grid file serialises");
    vigil_nn::write_atomic(&file, json.as_bytes())?;
    Ok(())
}

fn read_grid(dir: &Path) -> Result<GridFile> {
    let file = dir.join(GRID_FILE);
    let text = vigil_nn::read_text_limited(&file, vigil_nn::CONFIG_LIMIT)
        .with_context(|| file.display().to_string())?;
    serde_json::from_str(&text)
        .with_context(|| format!("{}: not a vigil grid file", file.display()))
}

/// The finished runs of `runs` in the grid directory `out`.
fn load(out: &Path, runs: &[RunSpec]) -> Result<Vec<runs::RunData>> {
    runs.iter()
        .map(|r| {
            let dir = runner::run_dir(out, r);
            if !runner::is_complete(out, r) {
                bail!("run {} is not finished", dir.display());
            }
            runs::RunData::load(r.clone(), dir)
        })
        .collect()
}

/// Writes the report into `out/report` (built aside, then moved into place).
fn publish(out: &Path, data: &[runs::RunData], meta: &report::Meta) -> Result<PathBuf> {
    let tmp = out.join(format!(".report.tmp{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&tmp);
    if let Err(e) = report::write(&tmp, data, meta) {
        let _ = std::fs::remove_dir_all(&tmp);
        return Err(e);
    }
    let dir = out.join("report");
    if dir.exists() {
        std::fs::remove_dir_all(&dir).with_context(|| dir.display().to_string())?;
    }
    std::fs::rename(&tmp, &dir).with_context(|| dir.display().to_string())?;
    Ok(dir)
}

/// Makes `out` the directory of `identity` (a merged report or compact results), or checks that
/// it already is: an empty or missing directory is claimed, anything else refused.
fn claim_output(out: &Path, identity: &GridFile, this: &str, kind: &str) -> Result<()> {
    if out.join(GRID_FILE).is_file() {
        if read_grid(out)? != *identity {
            bail!("{} holds something else than {this}", out.display());
        }
    } else if out.exists() && std::fs::read_dir(out).map_or(true, |mut e| e.next().is_some()) {
        bail!("{} holds something else than {kind}; choose another --out", out.display());
    } else {
        std::fs::create_dir_all(out).with_context(|| out.display().to_string())?;
        let json = serde_json::to_string_pretty(identity).expect("a grid file serialises");
        vigil_nn::write_atomic(&out.join(GRID_FILE), json.as_bytes())?;
    }
    Ok(())
}

/// The grid files of `dirs`, checked to be slices (or compact copies) of one grid made by this
/// build of vigil, and the grid's plan.
fn one_grid(dirs: &[PathBuf]) -> Result<(Vec<GridFile>, Vec<RunSpec>)> {
    let grids: Vec<GridFile> = dirs.iter().map(|d| read_grid(d)).collect::<Result<_>>()?;
    let first = &grids[0];
    for (dir, g) in dirs.iter().zip(&grids) {
        if g.merged {
            bail!("{} is a merged report, not a shard", dir.display());
        }
        if g.vigil != first.vigil || g.grid != first.grid {
            bail!(
                "{} holds another grid than {} (preset `{}` vs `{}`, vigil {} vs {}); merge the \
                 slices of one grid",
                dir.display(),
                dirs[0].display(),
                g.preset.name,
                first.preset.name,
                g.vigil,
                first.vigil
            );
        }
    }
    let all = grid::plan(&first.preset)?;
    if grid::grid_hash(&first.preset, &all) != first.grid {
        bail!("{}: the grid was made by another build of vigil {}", dirs[0].display(), first.vigil);
    }
    Ok((grids, all))
}

/// Copies the compact results of the grid directories `dirs` into `out` (module `compact`),
/// and writes `out/report` when `out` then holds every run of the grid (or, `partial`, the
/// runs it holds).
fn compact_into(dirs: &[PathBuf], out: &Path, partial: bool) -> Result<()> {
    let (grids, all) = one_grid(dirs)?;
    let identity =
        GridFile { shard: Shard::WHOLE, merged: false, compact: true, ..grids[0].clone() };
    claim_output(out, &identity, "this grid's compact results", "compact results")?;
    let _lock = vigil_rl::RunLock::acquire(out)?;
    for (dir, g) in dirs.iter().zip(&grids) {
        let copied = compact::copy_runs(dir, out, &g.shard.select(&all))?;
        compact::check_copied(copied, dir, &g.preset, g.shard)?;
        compact::copy_drone(dir, out)?;
        eprintln!("{}: {copied} runs copied into {}", dir.display(), out.display());
    }
    let (present, missing): (Vec<RunSpec>, Vec<RunSpec>) =
        all.iter().cloned().partition(|r| runner::is_complete(out, r));
    if !missing.is_empty() && !partial {
        eprintln!(
            "{} holds {} of the grid's {} runs; the report is written once every slice is in \
             (or now, from the runs there are, with --partial)",
            out.display(),
            present.len(),
            all.len()
        );
        return Ok(());
    }
    let meta = report::Meta {
        preset: identity.preset.clone(),
        grid_hash: identity.grid.clone(),
        shards: 1,
        drone: drone::find(&[out.to_path_buf()]),
        missing: missing_units(&missing, all.len()),
    };
    let dir = publish(out, &load(out, &present)?, &meta)?;
    println!("{}", dir.join("index.html").display());
    Ok(())
}

/// What a partial report lacks, one line per task: "fixed-obs-t: seeds 3–10 (72 of its 90
/// runs)". Empty for a whole grid.
fn missing_units(missing: &[RunSpec], grid_runs: usize) -> Vec<String> {
    if missing.is_empty() {
        return vec![];
    }
    let mut lines = vec![format!(
        "partial report: {} of the grid's {grid_runs} runs are missing",
        missing.len()
    )];
    for task in grid::TASKS {
        let runs: Vec<&RunSpec> = missing.iter().filter(|r| r.task == task).collect();
        if runs.is_empty() {
            continue;
        }
        let mut seeds: Vec<u64> = runs.iter().map(|r| r.seed).collect();
        seeds.sort_unstable();
        seeds.dedup();
        lines.push(format!("{task}: seeds {} missing ({} runs)", seed_ranges(&seeds), runs.len()));
    }
    lines
}

/// "1–3, 5, 7–10" for sorted, distinct seeds.
fn seed_ranges(seeds: &[u64]) -> String {
    let mut parts: Vec<String> = Vec::new();
    let mut i = 0;
    while i < seeds.len() {
        let mut j = i;
        while j + 1 < seeds.len() && seeds[j + 1] == seeds[j] + 1 {
            j += 1;
        }
        parts.push(if j == i {
            seeds[i].to_string()
        } else {
            format!("{}–{}", seeds[i], seeds[j])
        });
        i = j + 1;
    }
    parts.join(", ")
}

/// One report from the directories of a grid's shards (or of its compact results); with
/// `partial`, from the finished runs they hold.
fn merge(dirs: &[PathBuf], out: &Path, partial: bool) -> Result<()> {
    let (grids, all) = one_grid(dirs)?;
    let first = &grids[0];
    // Every run is read before anything is written.
    let mut data = Vec::new();
    let mut missing = Vec::new();
    for spec in &all {
        match dirs.iter().find(|d| runner::is_complete(d, spec)) {
            Some(dir) => data.push(runs::RunData::load(spec.clone(), runner::run_dir(dir, spec))?),
            None if partial => missing.push(spec.clone()),
            None => bail!(
                "no shard holds the finished run {}; run its shard first (or report on the runs \
                 there are with --partial)",
                spec.dir()
            ),
        }
    }
    if data.is_empty() {
        bail!("no finished run of the grid in {}: nothing to report", dirs[0].display());
    }
    let identity = GridFile { shard: Shard::WHOLE, merged: true, ..first.clone() };
    claim_output(out, &identity, "this grid's merged report", "a vigil report")?;
    let _lock = vigil_rl::RunLock::acquire(out)?;
    let meta = report::Meta {
        preset: first.preset.clone(),
        grid_hash: first.grid.clone(),
        shards: dirs.len(),
        drone: drone::find(dirs),
        missing: missing_units(&missing, all.len()),
    };
    let dir = publish(out, &data, &meta)?;
    println!("{}", dir.join("index.html").display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn missing_seeds_are_listed_as_ranges() {
        assert_eq!(seed_ranges(&[1, 2, 3, 5, 7, 8, 9, 10]), "1–3, 5, 7–10");
        assert_eq!(seed_ranges(&[4]), "4");
        assert_eq!(seed_ranges(&[]), "");
    }
}
