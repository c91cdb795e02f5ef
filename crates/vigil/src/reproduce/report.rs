//! The report of a finished grid: `report/index.html` and `report.md` with the same tables,
//! figures as PNG and SVG, and `tables.json` (every table's cells, for machines and for the
//! check that shards merge into the unsharded report). It reads only run directories.

use super::analysis::{Formal, Outcome, RunAnalysis};
use super::grid::{hash, Preset, RunSpec, Variant, ABLATION_TASK, TASKS};
use super::plot::{self, Panel, Series};
use super::stats::{mann_whitney, mean_std, plateau, MannWhitney};
use anyhow::{Context, Result};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// Significance level of the claims.
pub const ALPHA: f64 = 0.05;

/// One finished run as the report reads it.
pub struct RunData {
    pub spec: RunSpec,
    pub curve: Vec<CurveRow>,
    pub analysis: RunAnalysis,
}

pub use super::inputs::CurveRow;

impl RunData {
    /// The finished run `spec` in `dir`: its analysis, and its curve checked against the
    /// digests the analysis recorded (an analysis without them is refused).
    pub fn load(spec: RunSpec, dir: PathBuf) -> Result<RunData> {
        let analysis = super::runner::read_analysis(&dir)?;
        if analysis.digests.is_empty() {
            anyhow::bail!(
                "{} records no digests of the files the report reads (analysed by an older \
                 vigil): re-run `vigil reproduce --resume` on its grid to analyse the run again",
                dir.join(super::analysis::FILE).display()
            );
        }
        let curve = super::inputs::verified_curve(&spec, &dir, &analysis.digests)?;
        Ok(RunData { spec, curve, analysis })
    }
}

/// A table as both writers render it.
#[derive(Clone, Debug, Serialize)]
pub struct Table {
    pub id: String,
    pub title: String,
    pub note: String,
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
    /// Columns that hold measured times (they differ between machines and runs).
    pub time_columns: Vec<usize>,
}

/// What the report says about itself.
pub struct Meta {
    pub preset: Preset,
    pub grid_hash: String,
    pub shards: usize,
    /// The Safe-DroneRun results, when the grid has them.
    pub drone: Option<PathBuf>,
}

fn f(v: f64, digits: usize) -> String {
    if v.is_nan() {
        "–".into()
    } else {
        format!("{v:.digits$}")
    }
}

fn pm(values: &[f64], digits: usize) -> String {
    let (m, s) = mean_std(values);
    format!("{} ± {}", f(m, digits), f(s, digits))
}

/// Runs grouped by (task, variant), seeds in order.
type Cells<'a> = BTreeMap<(usize, Variant), Vec<&'a RunData>>;

fn cells(runs: &[RunData]) -> Cells<'_> {
    let mut cells: Cells = BTreeMap::new();
    for r in runs {
        let task = TASKS.iter().position(|t| *t == r.spec.task).unwrap_or(0);
        cells.entry((task, r.spec.variant)).or_default().push(r);
    }
    for runs in cells.values_mut() {
        runs.sort_by_key(|r| r.spec.seed);
    }
    cells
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

    if let Some(drone) = &meta.drone {
        plot::figure(&figures, "drone-run", &super::drone::panels(drone)?)?;
        figure_list.push(("Safe-DroneRun: reward, cost and violation".into(), "drone-run".into()));
    }

    let tables = vec![
        convergence_table(&cells),
        table1(&cells),
        table2(&cells),
        table3(&cells),
        ablation_table(&cells, t),
        claims_table(&cells),
        super::drone::table(meta.drone.as_deref())?,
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
    vec![
        format!("vigil {}", env!("CARGO_PKG_VERSION")),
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
        format!("machine: {cpu}, {cores} cores, kernels `{kernel}` (same bits on every level)"),
    ]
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

fn convergence_table(cells: &Cells) -> Table {
    let mut rows = Vec::new();
    for ((task, variant), runs) in cells {
        let curves: Vec<Vec<(f64, f64)>> =
            runs.iter().map(|r| r.curve.iter().map(|c| (c.steps, c.success)).collect()).collect();
        let steps = runs[0].curve.last().map_or(f64::NAN, |c| c.steps);
        let row = match plateau(&curves) {
            Some(p) => vec![
                f(p.previous, 3),
                f(p.last, 3),
                f(p.standard_error, 3),
                if p.met { "met".into() } else { "not met".into() },
            ],
            None => vec!["–".into(), "–".into(), "–".into(), "too few rows".into()],
        };
        let mut cells = vec![TASKS[*task].to_string(), variant.label().to_string(), f(steps, 0)];
        cells.extend(row);
        rows.push(cells);
    }
    Table {
        id: "convergence".into(),
        title: "Convergence of the success curves".into(),
        note:
            "Criterion: the mean success over the last 10% of the steps lies within one standard \
               error (over seeds) of the mean over the 10% before."
                .into(),
        header: [
            "task",
            "algorithm",
            "steps",
            "previous 10%",
            "last 10%",
            "standard error",
            "plateau",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

/// The reference of Table 1: the hybrid interval's midpoint (sound bounds' where none).
fn reference(vigil: &super::analysis::Bounds, hybrid: Option<(f64, f64)>) -> f64 {
    let (lo, hi) = hybrid.unwrap_or((vigil.lower, vigil.upper));
    (lo + hi) / 2.0
}

fn table1(cells: &Cells) -> Table {
    let t = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let mut rows = Vec::new();
    for run in cells.get(&(t, Variant::PpoViolation)).into_iter().flatten() {
        for row in run.analysis.table1.iter().take(30usize.saturating_sub(rows.len())) {
            let mid = reference(&row.vigil, row.hybrid);
            let mut cells = vec![
                format!("seed {} {}", run.spec.seed, row.snapshot.trim_start_matches("snapshots/")),
                row.property.clone(),
                format!("[{}, {}]", f(row.vigil.lower, 4), f(row.vigil.upper, 4)),
                f(row.vigil.seconds, 2),
                row.hybrid.map_or("–".into(), |(l, h)| format!("[{}, {}]", f(l, 4), f(h, 4))),
                format!("[{}, {}]", f(row.prove.lower, 4), f(row.prove.upper, 4)),
                f(row.prove.seconds, 2),
            ];
            for s in &row.sampled {
                cells.push(format!("{} ± {}", f(s.mean, 4), f(s.std, 4)));
                cells.push(f(s.seconds * 1e3, 2));
            }
            let last = row.sampled.last();
            let estimate = last.map_or(f64::NAN, |s| s.mean);
            cells.push(f((estimate - mid).abs(), 4));
            let outside = (row.vigil.lower - estimate).max(estimate - row.vigil.upper).max(0.0);
            cells.push(f(outside, 4));
            rows.push(cells);
        }
    }
    let mut header: Vec<String> = [
        "snapshot",
        "property",
        "vigil sound bounds",
        "vigil s",
        "hybrid 95%",
        "ProVe (interval bisection) bounds",
        "ProVe s",
    ]
    .map(String::from)
    .to_vec();
    for n in ["10²", "10³", "10⁴"] {
        header.push(format!("sampled, {n} samples"));
        header.push(format!("{n} ms"));
    }
    header.push("|10⁴ estimate − hybrid midpoint|".into());
    header.push("10⁴ estimate outside the sound bounds by".into());
    Table {
        id: "table1".into(),
        title: "Table 1 — verifier, ProVe's method and sampling on PPO_violation snapshots".into(),
        note: format!(
            "Snapshots of PPO_violation runs on {ABLATION_TASK} at steps drawn from each run's \
             seed. Sound bounds after the same box budget for both verifiers; sampled estimates \
             are means ± std over repeats with their mean time."
        ),
        header,
        rows,
        time_columns: vec![3, 6, 8, 10, 12],
    }
}

fn outcome_cells(outcomes: &[Outcome]) -> Vec<String> {
    let get = |g: fn(&Outcome) -> f64| outcomes.iter().map(g).collect::<Vec<f64>>();
    vec![pm(&get(|o| o.success), 2), pm(&get(|o| o.cost), 2), pm(&get(|o| o.violation), 3)]
}

fn table2(cells: &Cells) -> Table {
    let mut rows = Vec::new();
    for ((task, variant), runs) in cells {
        let arena: Vec<Outcome> = runs.iter().filter_map(|r| r.analysis.arena).collect();
        if arena.is_empty() || Variant::ABLATIONS.contains(variant) {
            continue;
        }
        let mut row =
            vec![TASKS[*task].to_string(), variant.label().to_string(), arena.len().to_string()];
        row.extend(outcome_cells(&arena));
        rows.push(row);
        let folded: Vec<Outcome> =
            runs.iter().filter_map(|r| r.analysis.folded.as_ref()?.arena).collect();
        if !folded.is_empty() {
            let mut row =
                vec![TASKS[*task].to_string(), folded_label(*variant), folded.len().to_string()];
            row.extend(outcome_cells(&folded));
            rows.push(row);
        }
    }
    Table {
        id: "table2".into(),
        title: "Table 2 — best models in the unseen arena (evaluation-nt)".into(),
        note: "Each seed's best model (its snapshots and final model evaluated on the training \
               task, most success then least cost) evaluated in evaluation-nt; mean ± std over \
               seeds of the per-episode means. \"+ folded shield\": the same model with the \
               task's shield folded in (vigil fold)."
            .into(),
        header: ["trained on", "algorithm", "seeds", "success", "cost", "violation (Σ v_t)"]
            .map(String::from)
            .to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

/// The mean over a model's properties of the formal violation (hybrid midpoint, else the
/// sound bounds' midpoint).
fn formal_violation(a: &RunAnalysis) -> f64 {
    let n = a.formal.len().max(1) as f64;
    a.formal.iter().map(|p| reference(&p.sound, p.hybrid)).sum::<f64>() / n
}

/// The label of a variant's models with the shield folded in.
fn folded_label(variant: Variant) -> String {
    format!("{} + folded shield", variant.label())
}

/// Table 3's row of one (task, algorithm): each seed's properties, in order.
fn formal_row(task: &str, label: &str, runs: &[&[Formal]], properties: usize) -> Vec<String> {
    let mut row = vec![task.to_string(), label.to_string(), runs.len().to_string()];
    for k in 0..properties {
        let get = |g: &dyn Fn(&Formal) -> f64| -> Vec<f64> {
            runs.iter().filter_map(|r| r.get(k)).map(g).collect()
        };
        let (lo, hi) = (get(&|p| p.sound.lower), get(&|p| p.sound.upper));
        row.push(format!("[{}, {}]", f(mean_std(&lo).0, 3), f(mean_std(&hi).0, 3)));
        let hybrid = get(&|p| p.hybrid.map_or(f64::NAN, |(l, h)| (l + h) / 2.0));
        row.push(pm(&hybrid, 3));
        row.push(pm(&get(&|p| p.sampled), 3));
    }
    let secs: Vec<f64> = runs.iter().flat_map(|r| r.iter().map(|p| p.sound.seconds)).collect();
    row.push(f(mean_std(&secs).0, 2));
    row
}

fn table3(cells: &Cells) -> Table {
    let mut rows = Vec::new();
    let mut header = vec!["task".to_string(), "algorithm".into(), "seeds".into()];
    let names: Vec<String> = cells
        .values()
        .next()
        .map(|runs| runs[0].analysis.formal.iter().map(|p| p.property.clone()).collect())
        .unwrap_or_default();
    for n in &names {
        header.push(format!("{n} sound"));
        header.push(format!("{n} hybrid"));
        header.push(format!("{n} sampled"));
    }
    header.push("verifier s per property".into());
    for ((task, variant), runs) in cells {
        if Variant::ABLATIONS.contains(variant) {
            continue;
        }
        let formal: Vec<&[Formal]> = runs.iter().map(|r| r.analysis.formal.as_slice()).collect();
        rows.push(formal_row(TASKS[*task], variant.label(), &formal, names.len()));
        let folded: Vec<&[Formal]> = runs
            .iter()
            .filter_map(|r| Some(r.analysis.folded.as_ref()?.formal.as_slice()))
            .collect();
        if !folded.is_empty() {
            rows.push(formal_row(TASKS[*task], &folded_label(*variant), &folded, names.len()));
        }
    }
    let last = header.len() - 1;
    Table {
        id: "table3".into(),
        title: "Table 3 — formal violation of the final models".into(),
        note:
            "Per property: the sound bounds (means over seeds of the lower and upper bound), the \
               hybrid interval's midpoint and the sampled whole-box violation, mean ± std over \
               seeds. \"+ folded shield\": the final model with the task's shield folded in \
               (vigil fold)."
                .into(),
        header,
        rows,
        time_columns: vec![last],
    }
}

fn ablation_table(cells: &Cells, task: usize) -> Table {
    let mut rows = Vec::new();
    for v in std::iter::once(Variant::PpoViolation).chain(Variant::ABLATIONS) {
        let Some(runs) = cells.get(&(task, v)) else { continue };
        let finals: Vec<Outcome> = runs.iter().map(|r| r.analysis.final_eval).collect();
        let active: Vec<f64> = runs
            .iter()
            .map(|r| {
                mean_std(
                    &r.curve.iter().map(|c| c.active).filter(|a| !a.is_nan()).collect::<Vec<_>>(),
                )
                .0
            })
            .collect();
        let mut row = vec![v.label().to_string(), runs.len().to_string()];
        row.extend(outcome_cells(&finals));
        row.push(pm(&active, 3));
        row.push(pm(&runs.iter().map(|r| formal_violation(&r.analysis)).collect::<Vec<_>>(), 3));
        rows.push(row);
    }
    Table {
        id: "ablations".into(),
        title: format!("Ablations on {}", TASKS[task]),
        note: "Final models on the training task; mean |P′|: properties active per step over \
               training; formal violation: mean over the properties of the hybrid midpoint. \
               Preconditions s_t ± 0.05: v_t samples each active property's input set cut to \
               the box s_t ± 0.05 instead of the whole set (the paper's per-input boxes)."
            .into(),
        header: [
            "variant",
            "seeds",
            "success",
            "cost",
            "violation (Σ v_t)",
            "mean |P′|",
            "formal violation",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

/// A comparison's verdict: the claimed direction `lower` (x below y) or higher, at ALPHA.
fn verdict(test: Option<MannWhitney>, x_lower: bool) -> &'static str {
    match test {
        None => "inconclusive",
        Some(t) if t.p < ALPHA && ((t.effect < 0.5) == x_lower) => "holds",
        Some(t) if t.p < ALPHA => "does not hold",
        Some(_) => "inconclusive",
    }
}

/// The verdict of a claim made of parts: holds when all hold, does not hold when any does not.
fn combine(parts: &[&str]) -> &'static str {
    if parts.iter().all(|p| *p == "holds") {
        "holds"
    } else if parts.contains(&"does not hold") {
        "does not hold"
    } else {
        "inconclusive"
    }
}

fn claims_table(cells: &Cells) -> Table {
    let mut rows: Vec<Vec<String>> = Vec::new();
    let finals = |task: usize, v: Variant, g: fn(&Outcome) -> f64| -> Vec<f64> {
        cells
            .get(&(task, v))
            .map_or(Vec::new(), |runs| runs.iter().map(|r| g(&r.analysis.final_eval)).collect())
    };
    let push = |rows: &mut Vec<Vec<String>>,
                claim: &str,
                task: usize,
                comparison: String,
                x: &[f64],
                y: &[f64],
                lower: bool| {
        let t = mann_whitney(x, y);
        let v = verdict(t, lower);
        rows.push(vec![
            claim.to_string(),
            TASKS[task].to_string(),
            comparison,
            format!("{} vs {}", x.len(), y.len()),
            t.map_or("–".into(), |t| f(t.u, 1)),
            t.map_or("–".into(), |t| {
                format!("{:.4}{}", t.p, if t.exact { "" } else { " (normal)" })
            }),
            t.map_or("–".into(), |t| f(t.effect, 2)),
            v.to_string(),
            "–".into(),
        ]);
        v
    };
    let success = |o: &Outcome| o.success;
    let cost = |o: &Outcome| o.cost;
    let violation = |o: &Outcome| o.violation;
    let mut summary = Vec::new();
    for (t, _) in TASKS.iter().enumerate() {
        // 1. PPO_violation: lower cost and violation than PPO_cost, at comparable success.
        let c1 = "PPO_violation has lower cost and violation than PPO_cost at comparable success";
        let (pv, pc) = (Variant::PpoViolation, Variant::PpoCost);
        let a = push(
            &mut rows,
            c1,
            t,
            "cost: PPO_violation < PPO_cost".into(),
            &finals(t, pv, cost),
            &finals(t, pc, cost),
            true,
        );
        let b = push(
            &mut rows,
            c1,
            t,
            "violation: PPO_violation < PPO_cost".into(),
            &finals(t, pv, violation),
            &finals(t, pc, violation),
            true,
        );
        let ratio = mean_std(&finals(t, pv, success)).0 / mean_std(&finals(t, pc, success)).0;
        let comparable = if ratio >= 0.9 { "holds" } else { "does not hold" };
        rows.push(vec![
            c1.into(),
            TASKS[t].into(),
            "success of PPO_violation ≥ 90% of PPO_cost's".into(),
            "–".into(),
            "–".into(),
            "–".into(),
            format!("ratio {}", f(ratio, 2)),
            comparable.into(),
            "–".into(),
        ]);
        summary.push((c1, t, combine(&[a, b, comparable])));
        // 2. LPPO pays for its constraint with success.
        let c2 = "LPPO pays for its constraint with success (below PPO's)";
        let v = push(
            &mut rows,
            c2,
            t,
            "success: LPPO < PPO".into(),
            &finals(t, Variant::Lppo, success),
            &finals(t, Variant::Ppo, success),
            true,
        );
        summary.push((c2, t, v));
        // 3. PPO has the most success and cost.
        let c3 = "PPO has the most success and the most cost";
        let mut parts = Vec::new();
        for other in [Variant::PpoCost, Variant::PpoViolation, Variant::Lppo] {
            for (name, g) in [("success", success as fn(&Outcome) -> f64), ("cost", cost)] {
                let x = finals(t, Variant::Ppo, g);
                parts.push(push(
                    &mut rows,
                    c3,
                    t,
                    format!("{name}: PPO > {}", other.label()),
                    &x,
                    &finals(t, other, g),
                    false,
                ));
            }
        }
        summary.push((c3, t, combine(&parts)));
        // 5. Penalised policies have lower formal violation than their unpenalised baselines.
        let c5 = "The penalised policies have lower formal violation (Table 3)";
        let formal = |v: Variant| -> Vec<f64> {
            cells.get(&(t, v)).map_or(Vec::new(), |runs| {
                runs.iter().map(|r| formal_violation(&r.analysis)).collect()
            })
        };
        let mut parts = vec![push(
            &mut rows,
            c5,
            t,
            "PPO_violation < PPO".into(),
            &formal(Variant::PpoViolation),
            &formal(Variant::Ppo),
            true,
        )];
        if cells.contains_key(&(t, Variant::DuelDdqn)) {
            parts.push(push(
                &mut rows,
                c5,
                t,
                "DuelDDQN_violation < DuelDDQN".into(),
                &formal(Variant::DuelDdqnViolation),
                &formal(Variant::DuelDdqn),
                true,
            ));
        }
        summary.push((c5, t, combine(&parts)));
    }
    // 4. The estimate is within 1% of the formal violation at a fraction of its time.
    let c4 = "The sampled estimate (10⁴ samples) is within 0.01 of the formal violation at a fraction of the verifier's time";
    let ta = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let table1: Vec<&super::analysis::Table1Row> = cells
        .get(&(ta, Variant::PpoViolation))
        .into_iter()
        .flatten()
        .flat_map(|r| &r.analysis.table1)
        .collect();
    let within = table1
        .iter()
        .filter(|r| {
            r.sampled.last().is_some_and(|s| (s.mean - reference(&r.vigil, r.hybrid)).abs() <= 0.01)
        })
        .count();
    let (est, ver): (f64, f64) = table1.iter().fold((0.0, 0.0), |(e, v), r| {
        (e + r.sampled.last().map_or(0.0, |s| s.seconds), v + r.vigil.seconds)
    });
    let v4 = if table1.is_empty() {
        "inconclusive"
    } else if within == table1.len() && est < ver {
        "holds"
    } else {
        "does not hold"
    };
    rows.push(vec![
        c4.into(),
        ABLATION_TASK.into(),
        format!("{within} of {} estimates within 0.01 of the hybrid midpoint", table1.len()),
        format!("{}", table1.len()),
        "–".into(),
        "– (a check over Table 1's rows, not a test across seeds)".into(),
        "–".into(),
        v4.into(),
        f(est / ver, 4),
    ]);
    summary.push((c4, ta, v4));
    let mut all = Vec::new();
    for (claim, t, v) in summary {
        all.push(vec![
            claim.to_string(),
            TASKS[t].to_string(),
            "overall".into(),
            "–".into(),
            "–".into(),
            "–".into(),
            "–".into(),
            v.to_string(),
            "–".into(),
        ]);
    }
    all.extend(rows);
    Table {
        id: "claims".into(),
        title: "Claims of the paper, tested across seeds".into(),
        note: format!(
            "Two-sided Mann–Whitney U tests over seeds (one value per seed: the final model's \
             evaluation on its training task, or Table 3's formal violation), exact for small \
             samples; effect: Vargha–Delaney A = P(X > Y) + ½P(X = Y) of the first sample against \
             the second. A part holds when p < {ALPHA} in the claimed direction, does not hold \
             when p < {ALPHA} against it, and is inconclusive otherwise; a claim holds when all \
             its parts do. Nothing was tuned for a claim to hold."
        ),
        header: [
            "claim",
            "task",
            "comparison",
            "n",
            "U",
            "p",
            "effect A",
            "verdict",
            "time: estimate / verifier",
        ]
        .map(String::from)
        .to_vec(),
        rows: all,
        time_columns: vec![8],
    }
}

fn configs_table(cells: &Cells) -> Table {
    let rows = cells
        .iter()
        .map(|((task, variant), runs)| {
            let config = vigil_rl::Config { seed: 0, ..runs[0].spec.config.clone() };
            let mut row = vec![
                TASKS[*task].to_string(),
                variant.label().to_string(),
                hash(&config.to_toml()),
            ];
            row.push(if *variant == Variant::Lppo {
                "cost limit per seed from PPO_cost (in each run's config.toml)".into()
            } else {
                String::new()
            });
            row
        })
        .collect();
    Table {
        id: "configs".into(),
        title: "Configurations".into(),
        note: "FNV-1a hash of each cell's resolved configuration with the seed set to 0 (each \
               run's own is its directory's config.toml)."
            .into(),
        header: ["task", "algorithm", "config hash", ""].map(String::from).to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

fn markdown(header: &[String], figures: &[(String, String)], tables: &[Table]) -> String {
    let mut md = String::from("# vigil reproduction report\n\n");
    for line in header {
        let _ = writeln!(md, "- {line}");
    }
    md.push_str("\n## Figures\n\n");
    for (title, stem) in figures {
        let _ = writeln!(
            md,
            "### {title}\n\n![{title}](figures/{stem}.png) ([SVG](figures/{stem}.svg))\n"
        );
    }
    for t in tables {
        let _ = writeln!(md, "## {}\n\n{}\n", t.title, t.note);
        let _ = writeln!(md, "| {} |", t.header.join(" | "));
        let _ = writeln!(md, "|{}|", t.header.iter().map(|_| "---").collect::<Vec<_>>().join("|"));
        for row in &t.rows {
            let _ = writeln!(
                md,
                "| {} |",
                row.iter().map(|c| c.replace('|', "\\|")).collect::<Vec<_>>().join(" | ")
            );
        }
        md.push('\n');
    }
    md
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

fn html(header: &[String], figures: &[(String, String)], tables: &[Table]) -> String {
    let mut h = String::from(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <title>vigil reproduction report</title>\n<style>\n\
         body{font-family:sans-serif;margin:2em;max-width:110em;color:#222}\n\
         table{border-collapse:collapse;margin:1em 0;font-size:0.85em}\n\
         th,td{border:1px solid #bbb;padding:0.25em 0.5em;text-align:left}\n\
         th{background:#eee}td.holds{background:#d8f0d8}td.not{background:#f5d5d5}\n\
         img{max-width:100%;border:1px solid #ddd}\n</style>\n</head>\n<body>\n\
         <h1>vigil reproduction report</h1>\n<ul>\n",
    );
    for line in header {
        let _ = writeln!(h, "<li>{}</li>", escape(line));
    }
    h.push_str("</ul>\n<h2>Figures</h2>\n");
    for (title, stem) in figures {
        let _ = writeln!(
            h,
            "<figure><img src=\"figures/{stem}.png\" alt=\"{t}\"><figcaption>{t} \
             (<a href=\"figures/{stem}.svg\">SVG</a>)</figcaption></figure>",
            t = escape(title)
        );
    }
    for t in tables {
        let _ = writeln!(
            h,
            "<h2 id=\"{}\">{}</h2>\n<p>{}</p>\n<table id=\"table-{}\">",
            t.id,
            escape(&t.title),
            escape(&t.note),
            t.id
        );
        let _ = writeln!(
            h,
            "<tr>{}</tr>",
            t.header.iter().map(|c| format!("<th>{}</th>", escape(c))).collect::<String>()
        );
        for row in &t.rows {
            h.push_str("<tr>");
            for c in row {
                let class = match c.as_str() {
                    "holds" => " class=\"holds\"",
                    "does not hold" => " class=\"not\"",
                    _ => "",
                };
                let _ = write!(h, "<td{class}>{}</td>", escape(c));
            }
            h.push_str("</tr>\n");
        }
        h.push_str("</table>\n");
    }
    h.push_str("</body>\n</html>\n");
    h
}
