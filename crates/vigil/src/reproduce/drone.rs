//! Safe-DroneRun in the grid: the paper's external benchmark (Bullet-Safety-Gym, a Python
//! package) runs through vigil's Python package — `python -m vigil.drone_run`, the same
//! learners driving the task from Python — when an interpreter that imports both is found
//! (`VIGIL_PYTHON`, else `python3`). Its curves and table join the report; without the
//! packages the report says the benchmark was skipped and why.

use super::grid::Preset;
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

/// [`Trained`] of every seed of each algorithm in the benchmark's directory, in
/// [`algorithms`]' order.
pub fn trained(dir: &Path) -> Result<Vec<Vec<Trained>>> {
    let mut all = Vec::new();
    for algo in algorithms() {
        let mut seeds = Vec::new();
        for seed in 0.. {
            let path = dir.join(format!("{algo}-seed{seed}")).join("progress.csv");
            if !path.is_file() {
                break;
            }
            let rows = read_columns(&path, &["Metrics/EpRet", "Metrics/EpCost"])?;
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
            seeds.push(Trained {
                reward: level(0),
                cost: level(1),
                within_limit: within as f64 / costs.len().max(1) as f64,
            });
        }
        all.push(seeds);
    }
    Ok(all)
}

/// The Python interpreter to use: `VIGIL_PYTHON`, else `python3`.
fn python() -> OsString {
    std::env::var_os("VIGIL_PYTHON").unwrap_or_else(|| "python3".into())
}

/// (environment steps, seeds) of each Safe-DroneRun run for a preset: about 2,000 steps per
/// second from Python on this machine's cores (BENCHMARKS.md).
fn budget(preset: &Preset) -> (u64, u64) {
    match preset.name.as_str() {
        "tiny" => (2_048, 1),
        "quick" => (40_960, 2),
        _ => (1_000_000, 3),
    }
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

/// Runs the benchmark into `out/drone-run` (finished runs kept, killed ones resumed), or says
/// on stderr why it cannot run here.
pub fn run(out: &Path, preset: &Preset) -> Result<()> {
    if let Some(reason) = unavailable() {
        eprintln!("Safe-DroneRun skipped: {reason}");
        return Ok(());
    }
    let (steps, seeds) = budget(preset);
    let dir = out.join(DIR);
    let algorithms = algorithms().count();
    eprintln!(
        "Safe-DroneRun: {algorithms} algorithms × {seeds} seeds × {steps} steps into {}",
        dir.display()
    );
    let status = Command::new(python())
        .args(["-m", "vigil.drone_run", "--steps", &steps.to_string()])
        .args(["--seeds", &seeds.to_string(), "--out"])
        .arg(&dir)
        .stdout(Stdio::null())
        .status()
        .context("running python -m vigil.drone_run")?;
    if !status.success() {
        bail!("python -m vigil.drone_run failed ({status}); its error is above");
    }
    Ok(())
}

/// The benchmark's directory among grid directories (a whole grid's, or a shard's), if one
/// holds a finished benchmark.
pub fn find(dirs: &[PathBuf]) -> Option<PathBuf> {
    dirs.iter().map(|d| d.join(DIR)).find(|d| d.join("summary.json").is_file())
}

/// Reward, cost and (PPO_violation's) penalty violation against steps, mean ± std over seeds.
pub fn panels(dir: &Path) -> Result<Vec<Panel>> {
    let columns = [
        ("reward", "return per episode", "Metrics/EpRet"),
        ("cost", "cost per episode", "Metrics/EpCost"),
        ("violation", "Σ v_t per episode (online properties)", "Metrics/EpPenaltyViolation"),
    ];
    let mut curves = Vec::new();
    for algo in algorithms() {
        let mut runs = Vec::new();
        for seed in 0.. {
            let path = dir.join(format!("{algo}-seed{seed}")).join("progress.csv");
            if !path.is_file() {
                break;
            }
            runs.push(read_columns(&path, &columns.map(|c| c.2))?);
        }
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

/// Rows of `(steps, values of columns…)`; a missing column reads as NaN.
fn read_columns(path: &Path, columns: &[&str]) -> Result<Vec<(f64, Vec<f64>)>> {
    let text =
        vigil_nn::read_text_limited(path, 1 << 30).with_context(|| path.display().to_string())?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let index = |name: &str| header.iter().position(|h| *h == name);
    let steps = index("TotalEnvSteps").with_context(|| format!("{}: no steps", path.display()))?;
    let wanted: Vec<Option<usize>> = columns.iter().map(|c| index(c)).collect();
    Ok(lines
        .map(|line| {
            let cells: Vec<&str> = line.split(',').collect();
            let num = |i: Option<usize>| {
                i.and_then(|i| cells.get(i)).and_then(|c| c.parse().ok()).unwrap_or(f64::NAN)
            };
            (num(Some(steps)), wanted.iter().map(|&i| num(i)).collect())
        })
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

/// The benchmark's table from `summary.json` (mean ± std over seeds), or an empty one saying
/// it did not run (the run's log says why: the same text for a whole grid and merged slices).
pub fn table(dir: Option<&Path>) -> Result<Table> {
    let mut t = Table {
        id: "drone-run".into(),
        title: "Safe-DroneRun (Bullet-Safety-Gym), through the Python package".into(),
        note: "Reward and cost: mean over the last 10% of logged rows; violation: the final \
               policy's sampled violation over the online properties every PPO_violation run \
               collected (one yardstick for all). Mean ± std over seeds."
            .into(),
        header: ["algorithm", "seeds", "reward", "cost", "violation"].map(String::from).into(),
        rows: Vec::new(),
        time_columns: Vec::new(),
    };
    let Some(dir) = dir else {
        t.note = "Not run: the grid holds no Safe-DroneRun results (its first slice runs them \
                  where VIGIL_PYTHON or python3 imports vigil and bullet_safety_gym; the log \
                  says why not)."
            .into();
        return Ok(t);
    };
    let path = dir.join("summary.json");
    let text = vigil_nn::read_text_limited(&path, vigil_nn::CONFIG_LIMIT)
        .with_context(|| path.display().to_string())?;
    let summary: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    for algo in algorithms() {
        let Some(cols) = summary.get(algo) else { continue };
        let cell = |k: &str| match (cols[k]["mean"].as_f64(), cols[k]["std"].as_f64()) {
            (Some(m), Some(s)) => format!("{m:.3} ± {s:.3}"),
            _ => "–".into(),
        };
        let seeds = cols["reward"]["seeds"].as_u64().unwrap_or(0).to_string();
        t.rows.push(vec![algo.into(), seeds, cell("reward"), cell("cost"), cell("violation")]);
    }
    Ok(t)
}
