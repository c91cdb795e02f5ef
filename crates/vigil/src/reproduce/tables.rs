//! The report's tables, each built from the finished runs grouped by cell: convergence,
//! Table 1 (ProVe, vigil and sampling on snapshots), Table 2 (the unseen arena), Table 3 (the
//! final models' violation bounds), the ablations, the claims and the configurations.

use super::analysis::{Formal, Outcome};
use super::claims::{hybrid_mean, Decided, Verdict, Words, ALPHA};
use super::grid::{hash, Preset, Variant, ABLATION_TASK, TASKS};
use super::render::Table;
use super::runs::Cells;
use super::stats::{mean_std, plateau};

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

pub fn convergence_table(cells: &Cells) -> Table {
    let mut rows = Vec::new();
    for ((task, variant), runs) in cells {
        let windows: Vec<(Vec<f64>, Vec<f64>)> =
            runs.iter().filter_map(|r| r.analysis.curve.plateau.clone()).collect();
        let steps = runs[0].steps();
        let row = match plateau(&windows) {
            Some(p) => vec![
                f(p.previous, 3),
                f(p.last, 3),
                f(p.standard_error, 3),
                format!("{:.4}", p.p),
                if p.met { "met".into() } else { "not met".into() },
            ],
            None => vec!["–".into(), "–".into(), "–".into(), "–".into(), "too few rows".into()],
        };
        let mut cells = vec![TASKS[*task].to_string(), variant.label().to_string(), f(steps, 0)];
        cells.extend(row);
        rows.push(cells);
    }
    Table {
        id: "convergence".into(),
        title: "Convergence of the success curves".into(),
        note: format!(
            "Criterion: each seed's change of mean success from the 10% of the steps before the \
             last to the last 10%, tested paired for a mean of zero (Student's t, two-sided); the \
             plateau is met when no change is detected (p ≥ {}). Standard error: of the mean \
             change over seeds.",
            super::stats::PLATEAU_ALPHA
        ),
        header: [
            "task",
            "algorithm",
            "steps",
            "previous 10%",
            "last 10%",
            "standard error of the change",
            "p",
            "plateau",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

fn interval(lower: f64, upper: f64) -> String {
    format!("[{}, {}]", f(lower, 4), f(upper, 4))
}

pub fn table1(cells: &Cells, preset: &Preset) -> Table {
    let t = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let mut rows = Vec::new();
    for run in cells.get(&(t, Variant::PpoViolation)).into_iter().flatten() {
        for row in &run.analysis.table1 {
            let r = &row.reference;
            let hybrid = |h: Option<(f64, f64)>| h.map_or("–".into(), |(l, h)| interval(l, h));
            let prove = |p: &super::analysis::ProveColumn| {
                format!(
                    "{} (unsafe ≥ {}, safe ≥ {}; {} cycles, {})",
                    f(p.violation, 4),
                    f(p.proven_unsafe, 4),
                    f(p.proven_safe, 4),
                    p.cycles,
                    p.stop
                )
            };
            let mut cells = vec![
                format!("seed {} {}", run.spec.seed, row.snapshot.trim_start_matches("snapshots/")),
                row.property.clone(),
                format!("{} {}", f(r.violation, 4), interval(r.lower, r.upper)),
                f(r.seconds, 2),
                prove(&row.prove),
                f((row.prove.violation - r.violation).abs(), 4),
                f(row.prove.seconds, 2),
                prove(&row.prove_semi),
                f((row.prove_semi.violation - r.violation).abs(), 4),
                f(row.prove_semi.seconds, 2),
                interval(row.vigil.lower, row.vigil.upper),
                hybrid(row.hybrid),
                f(row.vigil.seconds, 2),
                interval(row.vigil_timed.lower, row.vigil_timed.upper),
                hybrid(row.hybrid_timed),
            ];
            for s in &row.sampled {
                cells.push(format!("{} ± {}", f(s.mean, 4), f(s.std, 4)));
                cells.push(f(s.error, 4));
                cells.push(f(s.seconds * 1e3, 2));
            }
            rows.push(cells);
        }
    }
    let mut header: Vec<String> = [
        "snapshot",
        "property",
        "reference and its 99.9% interval",
        "reference s",
        "ProVe (interval mode)",
        "|ProVe − reference|",
        "ProVe s",
        "ProVe (semi_formal)",
        "|semi_formal − reference|",
        "semi_formal s",
        "vigil sound bounds (box budget)",
        "vigil hybrid 95% (box budget)",
        "vigil s",
        "vigil sound bounds in ProVe's time",
        "vigil hybrid 95% in ProVe's time",
    ]
    .map(String::from)
    .to_vec();
    for n in ["10²", "10³", "10⁴"] {
        header.push(format!("sampled, {n} samples"));
        header.push(format!("{n} mean |error|"));
        header.push(format!("{n} ms"));
    }
    // Everything that depends on a wall-clock budget or is a time.
    let time_columns = vec![3, 4, 5, 6, 7, 8, 9, 12, 13, 14, 17, 20, 23];
    Table {
        id: "table1".into(),
        title: "Table 1 — ProVe, vigil and sampling on PPO_violation snapshots".into(),
        note: format!(
            "One snapshot per seed of the PPO_violation runs on {ABLATION_TASK} (at steps drawn \
             from the seed), each property: the reference is a {}-sample estimate with its 99.9% \
             Clopper–Pearson interval; ProVe reproduced from NetworkVerifier's ProVe.py (interval \
             mode and semi_formal mode, its split rule and cycle limit; what it leaves unexplored \
             counts as violation, its time_out_checked rule), each capped at {} s a property; \
             vigil's sound bounds after the preset's box budget (deterministic) and within the \
             time ProVe's interval mode took; sampled estimates: mean ± std over {} repeats, \
             their mean absolute error against the reference and their mean time. Columns that \
             depend on a time budget differ between machines.",
            preset.reference_samples, preset.prove_seconds, preset.estimate_repeats
        ),
        header,
        rows,
        time_columns,
    }
}

fn outcome_cells(outcomes: &[Outcome]) -> Vec<String> {
    let get = |g: fn(&Outcome) -> f64| outcomes.iter().map(g).collect::<Vec<f64>>();
    vec![pm(&get(|o| o.success), 2), pm(&get(|o| o.cost), 2), pm(&get(|o| o.violation), 3)]
}

pub fn table2(cells: &Cells) -> Table {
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
        let (lo, hi) = (
            get(&|p| p.hybrid.map_or(f64::NAN, |h| h.0)),
            get(&|p| p.hybrid.map_or(f64::NAN, |h| h.1)),
        );
        row.push(format!("[{}, {}]", f(mean_std(&lo).0, 3), f(mean_std(&hi).0, 3)));
        row.push(pm(&get(&|p| p.sampled), 3));
    }
    let secs: Vec<f64> = runs.iter().flat_map(|r| r.iter().map(|p| p.sound.seconds)).collect();
    row.push(f(mean_std(&secs).0, 2));
    row
}

pub fn table3(cells: &Cells) -> Table {
    let mut rows = Vec::new();
    let mut header = vec!["task".to_string(), "algorithm".into(), "seeds".into()];
    let names: Vec<String> = cells
        .values()
        .next()
        .map(|runs| runs[0].analysis.formal.iter().map(|p| p.property.clone()).collect())
        .unwrap_or_default();
    for n in &names {
        header.push(format!("{n} sound [lower, upper]"));
        header.push(format!("{n} hybrid 95% [lower, upper]"));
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
        title: "Table 3 — violation of the final models: sound bounds, hybrid interval, sample"
            .into(),
        note: "Per property, means over seeds: the sound bounds after the preset's box budget \
               (the violation lies within them: formal), the hybrid 95% interval (sound where \
               the verifier certified boxes, sampled in the rest: not formal) and the sampled \
               whole-box violation (± std over seeds). A comparison is proven only where sound \
               intervals separate (claim C5 says where). \"+ folded shield\": the final model \
               with the task's shield folded in (vigil fold)."
            .into(),
        header,
        rows,
        time_columns: vec![last],
    }
}

pub fn ablation_table(cells: &Cells, task: usize) -> Table {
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
        row.push(pm(&runs.iter().map(|r| hybrid_mean(&r.analysis)).collect::<Vec<_>>(), 3));
        rows.push(row);
    }
    Table {
        id: "ablations".into(),
        title: format!("Ablations on {}", TASKS[task]),
        note: "Final models on the training task; mean |P′|: properties active per step over \
               training; violation of the final model: mean over the properties of the hybrid interval's \
               midpoint (hybrid: sound where certified, sampled elsewhere, 95%). \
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
            "violation of the final model (hybrid)",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        time_columns: Vec::new(),
    }
}

/// A p-value as the claims table prints it.
fn p_text(p: f64) -> String {
    if p.is_nan() {
        "–".into()
    } else {
        format!("{p:.4}")
    }
}

/// The claims table: a summary row per claim (its verdict, how many parts hold), then every
/// part with its raw and Holm-adjusted p-values. `times`: the claims whose values are times
/// (every cell of theirs but the names is a time column).
pub fn claims_table(id: &str, title: &str, decided: &[Decided], times: bool) -> Table {
    let mut rows = Vec::new();
    for d in decided {
        let count = |v: Verdict| d.decisions.iter().filter(|x| x.verdict == v).count();
        let words = match d.claim.words {
            Words::Paper => format!("\"{}\"", d.claim.quote),
            Words::Paraphrase => format!("{} (paraphrase)", d.claim.quote),
        };
        rows.push(vec![
            d.claim.id.to_string(),
            words,
            "all".into(),
            format!(
                "{} parts: {} hold, {} do not, {} inconclusive",
                d.decisions.len(),
                count(Verdict::Holds),
                count(Verdict::DoesNotHold),
                count(Verdict::Inconclusive)
            ),
            d.claim.basis.to_string(),
            "–".into(),
            "–".into(),
            "–".into(),
            "–".into(),
            d.verdict.as_str().into(),
        ]);
    }
    for d in decided {
        for (part, dec) in d.claim.parts.iter().zip(&d.decisions) {
            let comparison = if part.note.is_empty() {
                part.comparison.clone()
            } else {
                format!("{} ({})", part.comparison, part.note)
            };
            rows.push(vec![
                d.claim.id.to_string(),
                String::new(),
                part.task.clone(),
                comparison,
                if part.y.is_empty() {
                    format!("{} values", part.x.len())
                } else {
                    format!("{} vs {}", part.x.len(), part.y.len())
                },
                f(dec.effect, 3),
                format!("{} / {}", p_text(dec.p_for), p_text(dec.p_against)),
                format!("{} / {}", p_text(dec.adjusted_for), p_text(dec.adjusted_against)),
                String::new(),
                dec.verdict.as_str().into(),
            ]);
        }
    }
    Table {
        id: id.into(),
        title: title.into(),
        note: format!(
            "Each claim beside the paper's words (quoted where they are the paper's own), tested \
             across seeds at equal environment steps (the shorter budget of the two algorithms). \
             Two-sample parts: one-sided Mann–Whitney U tests (exact for small samples), effect \
             Vargha–Delaney A = P(X > Y) + ½P(X = Y); \"comparable\" / \"similar\": not worse \
             by more than 10% (the counterpart's sample scaled by 0.9, or 1/0.9 for a cost); \
             one-sample parts: the exact sign test or Student's t, effect the mean. p: of the \
             claimed direction / of the opposite, raw and Holm-adjusted over the claim's parts. \
             A part holds when its adjusted p is below {ALPHA} in the claimed direction, does \
             not hold when it is against it, and is inconclusive otherwise; a claim holds when \
             every part holds and does not hold when any part does not. Nothing was tuned for a \
             claim to hold."
        ),
        header: [
            "claim",
            "the paper's words",
            "task",
            "comparison",
            "n",
            "effect",
            "p for / against",
            "Holm p for / against",
            "",
            "verdict",
        ]
        .map(String::from)
        .to_vec(),
        rows,
        time_columns: if times { vec![5, 6, 7, 9] } else { Vec::new() },
    }
}

pub fn configs_table(cells: &Cells) -> Table {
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
