//! The report of a finished grid: `report/index.html` and `report.md` with the same tables
//! (built in `tables`, rendered by `render`), figures as PNG and SVG, and `tables.json` (every
//! table's cells, for machines and for the check that shards merge into the unsharded report).
//! It reads only run directories.

use super::claims::{decide, paper_claims, table1_time_claim, Decided};
use super::grid::{Preset, Variant, ABLATION_TASK, TASKS};
use super::plot::{self, Panel, Series};
use super::render::{html, markdown};
use super::runs::{cells, Cells, CurveRow, RunData};
use super::stats::mean_std;
use super::tables::{
    ablation_table, claims_table, configs_table, convergence_table, table1, table2, table3,
};
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// What the report says about itself.
pub struct Meta {
    pub preset: Preset,
    pub grid_hash: String,
    pub shards: usize,
    /// The Safe-DroneRun directories of the grid's slices that ran it (none: it did not run).
    pub drone: Vec<PathBuf>,
    /// What a partial report lacks (empty for a whole grid), for its header.
    pub missing: Vec<String>,
}

/// Writes the report of `runs` into `dir` (which must not exist yet; the caller renames it
/// into place).
pub fn write(dir: &Path, runs: &[RunData], meta: &Meta) -> Result<()> {
    let figures = dir.join("figures");
    std::fs::create_dir_all(&figures).with_context(|| figures.display().to_string())?;
    let cells = cells(runs);
    let mut figure_list = Vec::new();
    for (t, task) in TASKS.iter().enumerate() {
        let stem = format!("curves-{task}");
        plot::figure(&figures, &stem, &curve_panels(&cells, t))?;
        figure_list.push((format!("Training curves on {task}"), stem));
    }
    let t = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let stem = "ablation-online".to_string();
    plot::figure(&figures, &stem, &[active_panel(&cells, t)])?;
    figure_list
        .push(("Mean |P′| per step over training, online properties on and off".into(), stem));

    if !meta.drone.is_empty() {
        plot::figure(&figures, "drone-run", &super::drone::panels(&meta.drone)?)?;
        figure_list.push(("Safe-DroneRun: reward, cost and violation".into(), "drone-run".into()));
    }

    let drone =
        if meta.drone.is_empty() { None } else { Some(super::drone::trained(&meta.drone)?) };
    let decided: Vec<Decided> =
        paper_claims(&cells, drone.as_deref()).into_iter().map(decide).collect();
    let timed = vec![decide(table1_time_claim(&cells))];
    let tables = vec![
        convergence_table(&cells),
        table1(&cells, &meta.preset),
        table2(&cells),
        table3(&cells),
        ablation_table(&cells, t),
        claims_table("claims", "The paper's claims, tested across seeds", &decided, false),
        claims_table("claims-time", "The paper's claim on time (Table 1)", &timed, true),
        super::drone::table(&meta.drone)?,
        configs_table(&cells),
    ];
    let json = serde_json::to_string_pretty(&tables).expect("tables serialise");
    std::fs::write(dir.join("tables.json"), json)?;
    let header = header_lines(meta);
    std::fs::write(dir.join("report.md"), markdown(&header, &figure_list, &tables))?;
    std::fs::write(dir.join("index.html"), html(&header, &figure_list, &tables))?;
    Ok(())
}

fn header_lines(meta: &Meta) -> Vec<String> {
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|t| {
            t.lines()
                .find(|l| l.starts_with("model name"))
                .map(|l| l.split(':').nth(1).unwrap_or("").trim().to_string())
        })
        .unwrap_or_else(|| "unknown CPU".into());
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let kernel = vigil_nn::KernelLevel::active().map_or("?", |k| k.name());
    let mut lines = meta.missing.clone();
    lines.extend([
        format!("vigil {} (commit {})", env!("CARGO_PKG_VERSION"), env!("VIGIL_COMMIT")),
        format!(
            "preset `{}`: seeds 1–{}, {} / {} / {} environment steps (PPO / penalised PPO / DQN), \
             sound bounds after {} boxes per property",
            meta.preset.name,
            meta.preset.seeds,
            meta.preset.steps_ppo,
            meta.preset.steps_penalised,
            meta.preset.steps_dqn,
            meta.preset.verify_boxes
        ),
        format!("grid {} ({} shard(s) merged)", meta.grid_hash, meta.shards),
        format!(
            "report built on: {cpu}, {cores} cores, kernels `{kernel}` (same bits on every level)"
        ),
    ]);
    lines
}

/// Mean ± std over seeds per logged row (rows align across seeds: same configuration).
fn band(runs: &[&RunData], value: fn(&CurveRow) -> f64) -> Vec<(f64, f64, f64)> {
    let rows = runs.iter().map(|r| r.curve.len()).min().unwrap_or(0);
    (0..rows)
        .map(|i| {
            let values: Vec<f64> =
                runs.iter().map(|r| value(&r.curve[i])).filter(|v| !v.is_nan()).collect();
            let (m, s) = mean_std(&values);
            (runs[0].curve[i].steps, m, s)
        })
        .collect()
}

fn curve_panels(cells: &Cells, task: usize) -> Vec<Panel> {
    type Metric = (&'static str, &'static str, fn(&CurveRow) -> f64);
    let metrics: [Metric; 3] = [
        ("success", "goals per episode", |r| r.success),
        ("cost", "cost per episode", |r| r.cost),
        ("violation", "Σ v_t per episode (hard-coded properties)", |r| r.violation),
    ];
    metrics
        .iter()
        .map(|(title, y, value)| Panel {
            title: format!("{} — {title}", TASKS[task]),
            y_label: y.to_string(),
            series: Variant::ALGORITHMS
                .iter()
                .enumerate()
                .filter_map(|(k, v)| {
                    let runs = cells.get(&(task, *v))?;
                    Some(Series {
                        label: v.label().into(),
                        colour: plot::colour(k),
                        points: band(runs, *value),
                    })
                })
                .collect(),
        })
        .collect()
}

fn active_panel(cells: &Cells, task: usize) -> Panel {
    let variants = [Variant::PpoViolation, Variant::PpoViolationNoOnline];
    Panel {
        title: format!("{} — properties active", TASKS[task]),
        y_label: "mean |P′| per step".into(),
        series: variants
            .iter()
            .enumerate()
            .filter_map(|(k, v)| {
                let runs = cells.get(&(task, *v))?;
                Some(Series {
                    label: v.label().into(),
                    colour: plot::colour(2 + 5 * k),
                    points: band(runs, |r| r.active),
                })
            })
            .collect(),
    }
}
