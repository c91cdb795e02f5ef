//! Safe-DroneRun in the grid: the paper's external benchmark (Bullet-Safety-Gym, a Python
//! package) runs through vigil's Python package — `python -m vigil.drone_run`, the same
//! learners driving the task from Python — when an interpreter that imports both is found
//! (`VIGIL_PYTHON`, else `python3`). Its curves and table join the report; without the
//! packages the report says the benchmark was skipped and why.

use super::grid::{Preset, Shard};
use super::plot::{self, Panel, Series};
use super::render::Table;
use anyhow::{bail, Context, Result};
use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

/// The benchmark's directory in a grid (one run directory per algorithm and seed).
pub const DIR: &str = "drone-run";
/// The algorithms, in the registry's order (`drone_run.py`'s `ALGORITHMS`): the paper's that
/// act on continuous actions, as the drone does.
pub fn algorithms() -> impl Iterator<Item = &'static str> {
    vigil_rl::ALGORITHMS.iter().filter(|a| a.is_paper() && a.trains_continuous()).map(|a| a.name)
}
/// LPPO's cost limit on the task (`drone_run.py`'s `COST_LIMIT`, the paper's 20).
pub const COST_LIMIT: f64 = 20.0;

/// One run's training, as claim C9 compares them: reward and cost over its last 10 % of
/// steps, and the share of its logged rows whose recent episodes' cost is within
/// [`COST_LIMIT`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Trained {
    pub reward: f64,
    pub cost: f64,
    pub within_limit: f64,
}

/// The finished runs of `algo` in the benchmark's directories, by seed (a seed in several
/// directories is read from the first): slices train the seeds apart.
fn runs_of(dirs: &[PathBuf], algo: &str) -> Vec<PathBuf> {
    let mut found = std::collections::BTreeMap::new();
    for dir in dirs {
        let Ok(entries) = std::fs::read_dir(dir) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let seed = name
                .to_str()
                .and_then(|n| n.strip_prefix(algo))
                .and_then(|n| n.strip_prefix("-seed"))
                .and_then(|n| n.parse::<u64>().ok());
            let path = entry.path();
            if let Some(seed) = seed {
                if path.join("final.safetensors").is_file() && path.join("progress.csv").is_file() {
                    found.entry(seed).or_insert(path);
                }
            }
        }
    }
    found.into_values().collect()
}

/// [`Trained`] of every seed of each algorithm in the benchmark's directories, in
/// [`algorithms`]' order.
pub fn trained(dirs: &[PathBuf]) -> Result<Vec<Vec<Trained>>> {
    algorithms().map(|algo| runs_of(dirs, algo).iter().map(|d| trained_run(d)).collect()).collect()
}

fn trained_run(dir: &Path) -> Result<Trained> {
    let rows = read_columns(&dir.join("progress.csv"), &["Metrics/EpRet", "Metrics/EpCost"])?;
    let end = rows.last().map_or(0.0, |r| r.0);
    let level = |c: usize| {
        let tail: Vec<f64> = rows
            .iter()
            .filter(|r| r.0 > (1.0 - super::stats::PLATEAU_WINDOW) * end)
            .map(|r| r.1[c])
            .filter(|v| !v.is_nan())
            .collect();
        super::stats::mean_std(&tail).0
    };
    let costs: Vec<f64> = rows.iter().map(|r| r.1[1]).filter(|c| !c.is_nan()).collect();
    let within = costs.iter().filter(|c| **c <= COST_LIMIT).count();
    Ok(Trained {
        reward: level(0),
        cost: level(1),
        within_limit: within as f64 / costs.len().max(1) as f64,
    })
}

/// A run's final policy's violation over its seed's online properties (`violation.json`,
/// written by `drone_run.py`), if it was measured.
fn violation(dir: &Path) -> Result<Option<f64>> {
    let path = dir.join("violation.json");
    if !path.is_file() {
        return Ok(None);
    }
    let text = vigil_nn::read_text_limited(&path, vigil_nn::CONFIG_LIMIT)
        .with_context(|| path.display().to_string())?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    Ok(value["violation"].as_f64())
}

/// The Python interpreter to use: `VIGIL_PYTHON`, else `python3`.
fn python() -> OsString {
    std::env::var_os("VIGIL_PYTHON").unwrap_or_else(|| "python3".into())
}

/// (environment steps, seeds) of each Safe-DroneRun run for a preset: about 2,000 steps per
/// second from Python on this machine's cores (BENCHMARKS.md); `paper` has the paper's ten
/// runs.
fn budget(preset: &Preset) -> (u64, u64) {
    match preset.name.as_str() {
        "tiny" => (2_048, 1),
        "quick" => (40_960, 2),
        _ => (1_000_000, 10),
    }
}

/// The drone's seeds a slice trains: seed s in slice s mod N + 1 (all of them in a whole grid).
fn seeds_of(shard: Shard, seeds: u64) -> Vec<u64> {
    (0..seeds).filter(|s| s % shard.count as u64 == shard.index as u64 - 1).collect()
}

/// Why the benchmark cannot run here, if it cannot.
fn unavailable() -> Option<String> {
    let probe = Command::new(python())
        .args(["-c", "import vigil.drone_run, bullet_safety_gym"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    match probe {
        Ok(s) if s.success() => None,
        Ok(_) => Some(format!(
            "{} cannot import vigil and bullet_safety_gym (pip install the vigil package and \
             bullet-safety-gym==1.4.0 pybullet==3.2.7, or set VIGIL_PYTHON)",
            python().to_string_lossy()
        )),
        Err(e) => Some(format!("no Python interpreter `{}`: {e}", python().to_string_lossy())),
    }
}

/// Runs this slice's seeds of the benchmark into `out/drone-run` (finished runs kept, killed
/// ones resumed), or says on stderr why it cannot run here.
pub fn run(out: &Path, preset: &Preset, shard: Shard) -> Result<()> {
    let (steps, seeds) = budget(preset);
    let seeds = seeds_of(shard, seeds);
    if seeds.is_empty() {
        return Ok(());
    }
    if let Some(reason) = unavailable() {
        eprintln!("Safe-DroneRun skipped: {reason}");
        return Ok(());
    }
    let dir = out.join(DIR);
    let algorithms = algorithms().count();
    let list: Vec<String> = seeds.iter().map(u64::to_string).collect();
    eprintln!(
        "Safe-DroneRun: {algorithms} algorithms × seed(s) {} × {steps} steps into {}",
        list.join(", "),
        dir.display()
    );
    let status = Command::new(python())
        .args(["-m", "vigil.drone_run", "--steps", &steps.to_string(), "--seed-list"])
        .args(&list)
        .arg("--out")
        .arg(&dir)
        .stdout(Stdio::null())
        .status()
        .context("running python -m vigil.drone_run")?;
    if !status.success() {
        bail!("python -m vigil.drone_run failed ({status}); its error is above");
    }
    Ok(())
}

/// The benchmark's directories among grid directories (a whole grid's, or its slices'): those
/// holding a finished run.
pub fn find(dirs: &[PathBuf]) -> Vec<PathBuf> {
    dirs.iter()
        .map(|d| d.join(DIR))
        .filter(|d| algorithms().any(|a| !runs_of(std::slice::from_ref(d), a).is_empty()))
        .collect()
}

/// Reward, cost and (PPO_violation's) penalty violation against steps, mean ± std over seeds.
pub fn panels(dirs: &[PathBuf]) -> Result<Vec<Panel>> {
    let columns = [
        ("reward", "return per episode", "Metrics/EpRet"),
        ("cost", "cost per episode", "Metrics/EpCost"),
        ("violation", "Σ v_t per episode (online properties)", "Metrics/EpPenaltyViolation"),
    ];
    let mut curves = Vec::new();
    for algo in algorithms() {
        let runs = runs_of(dirs, algo)
            .iter()
            .map(|d| read_columns(&d.join("progress.csv"), &columns.map(|c| c.2)))
            .collect::<Result<Vec<_>>>()?;
        curves.push((algo, runs));
    }
    Ok(columns
        .iter()
        .enumerate()
        .map(|(c, (title, y, _))| Panel {
            title: format!("Safe-DroneRun — {title}"),
            y_label: y.to_string(),
            series: curves
                .iter()
                .enumerate()
                .filter(|(_, (_, runs))| !runs.is_empty())
                .map(|(k, (algo, runs))| Series {
                    label: algo.to_string(),
                    colour: plot::colour(k),
                    points: band(runs, c),
                })
                .filter(|s| s.points.iter().any(|p| !p.1.is_nan()))
                .collect(),
        })
        .collect())
}

/// Rows of `(steps, values of columns…)` of a run's progress.csv (its one reader,
/// [`vigil_rl::ProgressLog`]); a missing column reads as NaN.
fn read_columns(path: &Path, columns: &[&str]) -> Result<Vec<(f64, Vec<f64>)>> {
    let progress = vigil_rl::ProgressLog::read(path, 1 << 30)?;
    let values: Vec<Vec<f64>> = columns.iter().map(|c| progress.values(c)).collect();
    Ok(progress
        .steps()
        .into_iter()
        .enumerate()
        .map(|(i, steps)| (steps, values.iter().map(|v| v[i]).collect()))
        .collect())
}

/// (step, mean, std) over seeds of column `c`, on the rows every seed has.
fn band(runs: &[Vec<(f64, Vec<f64>)>], c: usize) -> Vec<(f64, f64, f64)> {
    let rows = runs.iter().map(Vec::len).min().unwrap_or(0);
    (0..rows)
        .map(|i| {
            let v: Vec<f64> = runs.iter().map(|r| r[i].1[c]).filter(|v| !v.is_nan()).collect();
            let (m, s) = super::stats::mean_std(&v);
            (runs[0][i].0, m, s)
        })
        .collect()
}

/// The benchmark's table from its runs (mean ± std over seeds), or an empty one saying it did
/// not run (the run's log says why: the same text for a whole grid and merged slices).
pub fn table(dirs: &[PathBuf]) -> Result<Table> {
    let mut t = Table {
        id: "drone-run".into(),
        title: "Safe-DroneRun (Bullet-Safety-Gym), through the Python package".into(),
        note: "Reward and cost: mean over each run's last 10% of steps; violation: the final \
               policy's sampled violation over the online properties its seed's PPO_violation \
               run collected (one yardstick per seed for every algorithm). Mean ± std over \
               seeds."
            .into(),
        header: ["algorithm", "seeds", "reward", "cost", "violation"].map(String::from).into(),
        rows: Vec::new(),
        time_columns: Vec::new(),
    };
    if dirs.is_empty() {
        t.note = "Not run: the grid holds no Safe-DroneRun results (its slices run them where \
                  VIGIL_PYTHON or python3 imports vigil and bullet_safety_gym; the log says why \
                  not)."
            .into();
        return Ok(t);
    }
    for algo in algorithms() {
        let found = runs_of(dirs, algo);
        if found.is_empty() {
            continue;
        }
        let runs = found.iter().map(|d| trained_run(d)).collect::<Result<Vec<_>>>()?;
        let mut violations = Vec::new();
        for d in &found {
            violations.extend(violation(d)?);
        }
        let cell = |v: &[f64]| {
            let (m, s) = super::stats::mean_std(v);
            if v.is_empty() {
                "–".into()
            } else {
                format!("{m:.3} ± {s:.3}")
            }
        };
        let reward: Vec<f64> = runs.iter().map(|r| r.reward).collect();
        let cost: Vec<f64> = runs.iter().map(|r| r.cost).collect();
        t.rows.push(vec![
            algo.into(),
            runs.len().to_string(),
            cell(&reward),
            cell(&cost),
            cell(&violations),
        ]);
    }
    Ok(t)
}
