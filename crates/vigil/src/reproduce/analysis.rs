//! What the report needs from one finished run, computed once in its shard and saved as the
//! run's `analysis.json`: the final model's formal violation (Table 3), the run's best model and
//! its evaluation in the unseen arena (Table 2), and for the PPO_violation runs of the ablation
//! task the verifier against ProVe's method and sampling on snapshots (Table 1).
//!
//! Sound bounds use a box budget, not a time budget, so they are the same on every machine and
//! in every shard; times are measured and reported beside them.

use super::curve::CurveSummary;
use super::grid::{Preset, RunSpec, Variant, ABLATION_TASK, EVALUATION_TASK};
use anyhow::{Context, Result};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_nn::Network;
use vigil_spec::{Property, ViolationEstimator};
use vigil_verify::{Method, Options, Split};

pub const FILE: &str = "analysis.json";

/// Success, cost and violation per episode (means over an evaluation's episodes).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Outcome {
    pub success: f64,
    pub cost: f64,
    pub violation: f64,
}

impl Outcome {
    fn of(report: &vigil_rl::EvalReport) -> Outcome {
        Outcome {
            success: report.success.mean,
            cost: report.cost.mean,
            violation: report.violation.mean,
        }
    }
}

/// Sound bounds of one property's violation and what they cost.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Bounds {
    pub lower: f64,
    pub upper: f64,
    pub seconds: f64,
    pub boxes: u64,
    /// Why the verifier stopped ("box budget", "queue empty", …).
    pub stop: String,
}

/// One property of a model under the verifier, its hybrid interval and a sampled estimate.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Formal {
    pub property: String,
    pub sound: Bounds,
    /// The hybrid 95% interval (sound where decided, sampled in the rest).
    pub hybrid: Option<(f64, f64)>,
    /// The sampled whole-box estimate and its time.
    pub sampled: f64,
    pub sampled_seconds: f64,
}

/// Repeated sampled estimates with one sample count: mean ± std, their mean time, and their
/// mean absolute error against Table 1's reference.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Sampled {
    pub samples: usize,
    pub mean: f64,
    pub std: f64,
    pub seconds: f64,
    pub error: f64,
}

/// Table 1's reference violation: a large uniform sample and its 99.9 % Clopper–Pearson
/// interval.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reference {
    pub samples: usize,
    pub violation: f64,
    pub lower: f64,
    pub upper: f64,
    pub seconds: f64,
}

/// The confidence of [`Reference`]'s interval.
pub const REFERENCE_CONFIDENCE: f64 = 0.999;

/// ProVe's answer on one property (`super::prove`), as Table 1 shows it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ProveColumn {
    /// The violation rate ProVe reports (its own accounting of what it left unexplored).
    pub violation: f64,
    /// The volume fractions it proved unsafe and safe.
    pub proven_unsafe: f64,
    pub proven_safe: f64,
    pub seconds: f64,
    pub cycles: usize,
    /// Why it stopped.
    pub stop: String,
}

/// A row of Table 1: one snapshot and property.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Table1Row {
    pub snapshot: String,
    pub property: String,
    pub reference: Reference,
    /// ProVe, interval mode and `semi_formal` mode, each to its own stopping rule within the
    /// preset's time cap.
    pub prove: ProveColumn,
    pub prove_semi: ProveColumn,
    /// vigil's sound bounds and hybrid interval under the preset's box budget
    /// (deterministic), and within the wall time ProVe's interval mode used.
    pub vigil: Bounds,
    pub hybrid: Option<(f64, f64)>,
    pub vigil_timed: Bounds,
    pub hybrid_timed: Option<(f64, f64)>,
    pub sampled: Vec<Sampled>,
}

/// The version of the analysis code: a report refuses analyses of another version, and
/// `vigil reproduce --resume` analyses such runs again (without training them again).
pub const VERSION: u32 = 2;

/// The analysis of one run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunAnalysis {
    /// [`VERSION`] of the code that wrote it (0: before versions were recorded).
    #[serde(default)]
    pub version: u32,
    /// LPPO's cost limit, as its run was configured (from PPO_cost's training cost).
    #[serde(default)]
    pub cost_limit: Option<f64>,
    /// What the tables and claims read from the training curve.
    #[serde(default)]
    pub curve: CurveSummary,
    /// The final model on its training task (`eval.json`).
    pub final_eval: Outcome,
    /// Table 3: the final model's formal violation of each hard-coded property.
    pub formal: Vec<Formal>,
    /// The best of the snapshots and the final model on the training task, by success (then
    /// lower cost), and its evaluation in the unseen arena (NT tasks).
    pub best: String,
    pub best_eval: Outcome,
    pub arena: Option<Outcome>,
    /// Table 1 rows (PPO_violation on the ablation task only).
    pub table1: Vec<Table1Row>,
    /// The best and the final model with the task's shield folded in (`vigil fold`), for the
    /// discrete violation-penalised learners; absent in analyses written before it existed.
    #[serde(default)]
    pub folded: Option<Folded>,
    /// The SHA-256 of each file of the run directory the report reads or this analysis copied
    /// from, by file name (`super::inputs::READ`), as analysed; empty in analyses written before
    /// they were recorded (the report refuses those; `--resume` analyses the run again).
    #[serde(default)]
    pub digests: BTreeMap<String, String>,
}

/// A run's best and final model with the shield folded in: Tables 2 and 3 show them beside
/// the models themselves.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Folded {
    /// The folded best model on the training task, and in the unseen arena (NT tasks).
    pub best_eval: Outcome,
    pub arena: Option<Outcome>,
    /// The folded final model's formal violation of each hard-coded property.
    pub formal: Vec<Formal>,
}

/// Analyses the finished run `spec` in `dir`; `table1_snapshots` of its snapshots go into
/// Table 1 when it is a PPO_violation run of the ablation task.
pub fn analyse(
    spec: &RunSpec,
    dir: &Path,
    preset: &Preset,
    table1_snapshots: usize,
) -> Result<RunAnalysis> {
    // First what the report will read: recorded as it is now, progress.csv validated.
    let (digests, eval) = super::inputs::record(spec, dir)?;
    let final_eval = parse_eval(&dir.join(super::inputs::EVAL), &eval)?;
    let final_path = dir.join("final.safetensors");
    let net = vigil_nn::load(&final_path).with_context(|| final_path.display().to_string())?;
    let mut task = vigil_env::make(&spec.task)?;
    let properties = vigil_env::Env::properties(&task).to_vec();
    let samples = spec.config.penalty.samples;
    let eval_seed = spec.config.eval.seed;

    let formal = properties.iter().map(|p| formal(&net, p, preset)).collect::<Result<Vec<_>>>()?;

    // The best model: every snapshot and the final one, evaluated on the training task.
    let mut candidates = snapshot_files(dir)?;
    candidates.push(final_path.clone());
    let mut best: Option<(PathBuf, Outcome)> = None;
    for path in &candidates {
        let model = vigil_nn::load(path).with_context(|| path.display().to_string())?;
        let eval = Outcome::of(&vigil_rl::evaluate(
            &mut task,
            &model,
            preset.eval_episodes,
            eval_seed,
            samples,
        )?);
        let better = best.as_ref().is_none_or(|(_, b)| {
            eval.success > b.success || (eval.success == b.success && eval.cost <= b.cost)
        });
        if better {
            best = Some((path.clone(), eval));
        }
    }
    let (best_path, best_eval) = best.expect("the final model is a candidate");
    let arena = if spec.task.ends_with("-nt") {
        let model = vigil_nn::load(&best_path)?;
        let mut arena = vigil_env::make(EVALUATION_TASK)?;
        let report =
            vigil_rl::evaluate(&mut arena, &model, preset.arena_episodes, eval_seed, samples)?;
        Some(Outcome::of(&report))
    } else {
        None
    };

    let folded = if matches!(spec.variant, Variant::PpoViolation | Variant::DuelDdqnViolation) {
        let domain = vigil_env::Env::observation_space(&task).bounds();
        let fold = |path: &Path| -> Result<Network> {
            let model = vigil_nn::load(path)?;
            Ok(vigil_rl::fold_shield(&model, &properties, domain, vigil_rl::DEFAULT_BAND)?)
        };
        let (best_net, final_net) = (fold(&best_path)?, fold(&final_path)?);
        let evaluate = |task: &mut vigil_env::NavEnv, episodes| -> Result<Outcome> {
            let report = vigil_rl::evaluate(task, &best_net, episodes, eval_seed, samples)?;
            Ok(Outcome::of(&report))
        };
        let best_eval = evaluate(&mut task, preset.eval_episodes)?;
        let arena = match arena {
            Some(_) => {
                Some(evaluate(&mut vigil_env::make(EVALUATION_TASK)?, preset.arena_episodes)?)
            }
            None => None,
        };
        let formal = properties
            .iter()
            .map(|p| self::formal(&final_net, p, preset))
            .collect::<Result<_>>()?;
        Some(Folded { best_eval, arena, formal })
    } else {
        None
    };

    let mut table1 = Vec::new();
    if has_table1(spec) {
        let snapshots = &candidates[..candidates.len() - 1];
        for path in spread(snapshots, table1_snapshots) {
            let model = vigil_nn::load(path)?;
            for p in &properties {
                table1.push(table1_row(&model, p, preset, &relative(dir, path))?);
            }
        }
    }

    let cost_limit = if spec.variant == Variant::Lppo {
        let path = dir.join("config.toml");
        let text = vigil_nn::read_text_limited(&path, vigil_nn::CONFIG_LIMIT)
            .with_context(|| path.display().to_string())?;
        let config = vigil_rl::Config::from_toml_str(&text, &path.display().to_string())?;
        config.lagrange.map(|l| l.cost_limit)
    } else {
        None
    };

    let rows = super::inputs::curve(spec, dir)?;
    let budgets = [preset.steps_ppo, preset.steps_penalised, preset.steps_dqn, spec.config.steps];
    let curve = CurveSummary::of(&rows, &budgets, cost_limit);

    Ok(RunAnalysis {
        version: VERSION,
        cost_limit,
        curve,
        final_eval,
        formal,
        best: relative(dir, &best_path),
        best_eval,
        arena,
        table1,
        folded,
        digests,
    })
}

/// Whether the run's snapshots go into Table 1: the PPO_violation runs of the ablation task.
pub fn has_table1(spec: &RunSpec) -> bool {
    spec.variant == Variant::PpoViolation && spec.task == ABLATION_TASK
}

/// The run's snapshots, by step.
fn snapshot_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let folder = dir.join(vigil_rl::SNAPSHOTS);
    let mut files: Vec<(u64, PathBuf)> = match std::fs::read_dir(&folder) {
        Ok(entries) => entries
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter_map(|p| {
                let name = p.file_name()?.to_str()?;
                let step = name.strip_prefix("step-")?.strip_suffix(".safetensors")?;
                Some((step.parse().ok()?, p.clone()))
            })
            .collect(),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(e).with_context(|| folder.display().to_string()),
    };
    files.sort();
    Ok(files.into_iter().map(|(_, p)| p).collect())
}

/// `k` of `items`, evenly spread (all of them when there are at most `k`).
fn spread<T>(items: &[T], k: usize) -> Vec<&T> {
    if items.len() <= k {
        return items.iter().collect();
    }
    (0..k).map(|i| &items[i * items.len() / k]).collect()
}

fn relative(dir: &Path, path: &Path) -> String {
    path.strip_prefix(dir).unwrap_or(path).display().to_string()
}

/// The final evaluation in `text`, read from `path`.
fn parse_eval(path: &Path, text: &str) -> Result<Outcome> {
    let v: serde_json::Value =
        serde_json::from_str(text).with_context(|| path.display().to_string())?;
    let mean = |key: &str| v[key]["mean"].as_f64().unwrap_or(f64::NAN);
    Ok(Outcome { success: mean("success"), cost: mean("cost"), violation: mean("violation") })
}

/// The verifier's options under a box budget (a time cap far above it, so the budget decides).
fn options(preset: &Preset, method: Method, split: Split, confidence: Option<f64>) -> Options {
    Options {
        timeout: 3600.0,
        gap: 0.0,
        max_boxes: Some(preset.verify_boxes),
        method,
        split,
        confidence,
        ..Options::default()
    }
}

fn bounds(net: &Network, p: &Property, opts: &Options) -> Result<(Bounds, Option<(f64, f64)>)> {
    let r = vigil_verify::verify(net, p, opts)?;
    let hybrid = r.probabilistic.as_ref().map(|h| (h.lower, h.upper));
    let sound = Bounds {
        lower: r.violation.lower,
        upper: r.violation.upper,
        seconds: r.seconds,
        boxes: r.boxes,
        stop: r.stop.to_string(),
    };
    Ok((sound, hybrid))
}

/// Table 3's entry for one property.
fn formal(net: &Network, p: &Property, preset: &Preset) -> Result<Formal> {
    let opts = options(preset, Method::Linear, Split::Influence, Some(0.95));
    let (sound, hybrid) = bounds(net, p, &opts)?;
    let (sampled, sampled_seconds) = estimate(net, p, preset.estimate_samples, 0)?;
    Ok(Formal { property: p.name.clone(), sound, hybrid, sampled, sampled_seconds })
}

/// The whole-box sampled violation with `samples` samples, and its time.
fn estimate(net: &Network, p: &Property, samples: usize, seed: u64) -> Result<(f64, f64)> {
    let started = Instant::now();
    let mut estimator = ViolationEstimator::new(samples, seed)?;
    let e = estimator.estimate(net, None, std::slice::from_ref(p))?;
    Ok((e.violation, started.elapsed().as_secs_f64()))
}

/// Table 1's reference: `samples` uniform samples of `p`'s input set and the 99.9 %
/// Clopper–Pearson interval of the violation.
fn reference(net: &Network, p: &Property, samples: usize) -> Result<Reference> {
    let started = Instant::now();
    let mut estimator = ViolationEstimator::new(samples, 0x7AB1E1)?;
    let e = estimator.estimate(net, None, std::slice::from_ref(p))?;
    let (lower, upper) = e.interval(REFERENCE_CONFIDENCE)?;
    let seconds = started.elapsed().as_secs_f64();
    Ok(Reference { samples, violation: e.violation, lower, upper, seconds })
}

fn table1_row(net: &Network, p: &Property, preset: &Preset, snapshot: &str) -> Result<Table1Row> {
    let reference = reference(net, p, preset.reference_samples)?;
    let (vigil, hybrid) =
        bounds(net, p, &options(preset, Method::Linear, Split::Influence, Some(0.95)))?;
    let prove = |mode| -> Result<ProveColumn> {
        let config = super::prove::ProveConfig {
            mode,
            time_cap: preset.prove_seconds,
            ..super::prove::ProveConfig::default()
        };
        let r = super::prove::prove(net, p, &config)?;
        Ok(ProveColumn {
            violation: r.violation,
            proven_unsafe: r.proven_unsafe,
            proven_safe: r.proven_safe,
            seconds: r.seconds,
            cycles: r.cycles,
            stop: r.stop.to_string(),
        })
    };
    let prove_semi =
        prove(super::prove::ProveMode::SemiFormal { points: super::prove::SEMI_FORMAL_POINTS })?;
    let prove = prove(super::prove::ProveMode::Formal)?;
    let timed = Options {
        timeout: prove.seconds.max(1e-3),
        gap: 0.0,
        confidence: Some(0.95),
        ..Options::default()
    };
    let (vigil_timed, hybrid_timed) = bounds(net, p, &timed)?;
    let mut sampled = Vec::new();
    for samples in [100, 1_000, 10_000] {
        let mut values = Vec::new();
        let mut seconds = 0.0;
        for repeat in 0..preset.estimate_repeats {
            let (v, s) = estimate(net, p, samples, 1 + repeat as u64)?;
            values.push(v);
            seconds += s;
        }
        let (mean, std) = super::stats::mean_std(&values);
        let error = super::stats::mean_std(
            &values.iter().map(|v| (v - reference.violation).abs()).collect::<Vec<_>>(),
        )
        .0;
        let repeats = preset.estimate_repeats.max(1) as f64;
        sampled.push(Sampled { samples, mean, std, seconds: seconds / repeats, error });
    }
    Ok(Table1Row {
        snapshot: snapshot.to_string(),
        property: p.name.clone(),
        reference,
        prove,
        prove_semi,
        vigil,
        hybrid,
        vigil_timed,
        hybrid_timed,
        sampled,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_nn::{Activation, Dense};
    use vigil_spec::{BoxRegion, OutputRegion};

    /// On y = (x0, 0.3) over [0, 1]², "action 0 is the arg-max" holds exactly where
    /// x0 ≥ 0.3: a violation of 0.7, inside the reference's 99.9 % interval, which narrows
    /// with the samples.
    #[test]
    fn the_reference_interval_holds_the_exact_violation() {
        let weight = vec![1.0, 0.0, 0.0, 0.0];
        let layer = Dense::new(2, 2, weight, vec![0.0, 0.3], Activation::Identity).unwrap();
        let net = Network::new(vec![layer]).unwrap();
        let p = Property::new(
            "first",
            BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap(),
            OutputRegion::argmax_in(2, &[0]).unwrap(),
        );
        let small = reference(&net, &p, 10_000).unwrap();
        let large = reference(&net, &p, 1_000_000).unwrap();
        for r in [&small, &large] {
            assert!(r.lower <= 0.7 && 0.7 <= r.upper, "{r:?}");
            assert!(r.lower <= r.violation && r.violation <= r.upper);
        }
        assert!(large.upper - large.lower < small.upper - small.lower);
        assert!(large.upper - large.lower < 0.004, "{large:?}");
    }
}
