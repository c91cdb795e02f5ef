//! The paper's claims, each beside the paper's own words, tested across seeds at equal
//! environment steps, with a typed verdict.
//!
//! A claim is a family of parts (one comparison on one task each). Each part has two one-sided
//! p-values — of the claimed direction and of the opposite — and each set is adjusted over the
//! claim's family by Holm's step-down method. A part **holds** when its adjusted p in the
//! claimed direction is below [`ALPHA`], **does not hold** when the adjusted p of the opposite
//! direction is, and is **inconclusive** otherwise (no evidence either way at this number of
//! seeds). A claim holds when every part holds and does not hold when any part does not.
//! Nothing is tuned for a claim to hold.
//!
//! Curves are compared at the shorter budget of the two algorithms (the curves' values up to
//! it), so that a 2 M-step PPO is never compared with a 6 M-step learner's last rows.

use super::curve::AtBudget;
use super::grid::{Variant, ABLATION_TASK, TASKS};
use super::runs::{Cells, RunData};
use super::stats::{holm, mann_whitney, sign_test, t_test};
use serde::Serialize;

/// The family-wise significance level of each claim.
pub const ALPHA: f64 = 0.05;
/// "Comparable": not worse than the counterpart by more than this ratio (10 %).
pub const MARGIN: f64 = 0.9;

/// What a claim or a part concludes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Verdict {
    Holds,
    DoesNotHold,
    Inconclusive,
}

impl Verdict {
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Holds => "holds",
            Verdict::DoesNotHold => "does not hold",
            Verdict::Inconclusive => "inconclusive",
        }
    }

    /// A family's verdict: holds when every part holds, does not hold when any part does
    /// not, inconclusive otherwise (and with no part).
    fn of_parts(parts: &[Verdict]) -> Verdict {
        if parts.contains(&Verdict::DoesNotHold) {
            Verdict::DoesNotHold
        } else if !parts.is_empty() && parts.iter().all(|v| *v == Verdict::Holds) {
            Verdict::Holds
        } else {
            Verdict::Inconclusive
        }
    }
}

/// How a part compares its samples (one value per seed, or per Table 1 row).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Test {
    /// `x` tends to lie below `y` (Mann–Whitney U, one-sided).
    Lower,
    /// `x` tends to lie above `y`.
    Higher,
    /// `x` is not worse than `y` by more than the ratio: above `ratio · y` for a quantity
    /// where higher is better, below `y / ratio` where lower is (Mann–Whitney U, one-sided,
    /// against the scaled sample: a non-inferiority test with a stated margin).
    NotWorse { ratio: f64, higher_is_better: bool },
    /// Most values of `x` lie above the threshold (exact sign test; `y` unused).
    MostlyAbove(f64),
    /// Most values of `x` lie below the threshold.
    MostlyBelow(f64),
    /// The mean of `x` lies below the threshold (Student's t, one-sided).
    MeanBelow(f64),
}

/// One comparison of a claim.
#[derive(Clone, Debug)]
pub struct Part {
    pub task: String,
    pub comparison: String,
    pub test: Test,
    pub x: Vec<f64>,
    pub y: Vec<f64>,
    /// What else the reader should know (the sound bounds' separation, the paper's figure).
    pub note: String,
}

/// Whether the quoted words are the paper's own or the claim as the reproduction reads it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Words {
    Paper,
    Paraphrase,
}

/// A claim of the paper and its parts.
#[derive(Clone, Debug)]
pub struct Claim {
    pub id: &'static str,
    pub quote: &'static str,
    pub words: Words,
    /// What each part's values are.
    pub basis: &'static str,
    pub parts: Vec<Part>,
}

/// A part's test: its effect, raw and Holm-adjusted p-values, and verdict.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Decision {
    /// Vargha–Delaney A (P(X > Y) + ½P(X = Y), against the scaled `y` for a margin) for
    /// two-sample tests; the mean of `x` for one-sample tests.
    pub effect: f64,
    pub p_for: f64,
    pub p_against: f64,
    pub adjusted_for: f64,
    pub adjusted_against: f64,
    pub verdict: Verdict,
}

/// A claim with its parts decided.
#[derive(Clone, Debug)]
pub struct Decided {
    pub claim: Claim,
    pub decisions: Vec<Decision>,
    pub verdict: Verdict,
}

impl Part {
    /// (effect, p of the claimed direction, p of the opposite); NaN p-values when the samples
    /// admit no test (an empty sample, one value for a t test).
    fn p_values(&self) -> (f64, f64, f64) {
        let none = (f64::NAN, f64::NAN, f64::NAN);
        let two = |x: &[f64], y: &[f64], x_higher: bool| match mann_whitney(x, y) {
            Some(m) if x_higher => (m.effect, m.p_greater, m.p_less),
            Some(m) => (m.effect, m.p_less, m.p_greater),
            None => none,
        };
        let mean = super::stats::mean_std(&self.x).0;
        match self.test {
            Test::Lower => two(&self.x, &self.y, false),
            Test::Higher => two(&self.x, &self.y, true),
            Test::NotWorse { ratio, higher_is_better } => {
                let scale = if higher_is_better { ratio } else { 1.0 / ratio };
                let y: Vec<f64> = self.y.iter().map(|v| v * scale).collect();
                two(&self.x, &y, higher_is_better)
            }
            Test::MostlyAbove(t) => sign_test(&self.x, t).map_or(none, |(a, b)| (mean, a, b)),
            Test::MostlyBelow(t) => sign_test(&self.x, t).map_or(none, |(a, b)| (mean, b, a)),
            Test::MeanBelow(t) => t_test(&self.x, t).map_or(none, |(up, down)| (mean, down, up)),
        }
    }
}

/// Decides every part of `claim`, Holm-adjusted over the claim's family.
pub fn decide(claim: Claim) -> Decided {
    let raw: Vec<(f64, f64, f64)> = claim.parts.iter().map(Part::p_values).collect();
    let adjusted_for = holm(&raw.iter().map(|r| r.1).collect::<Vec<_>>());
    let adjusted_against = holm(&raw.iter().map(|r| r.2).collect::<Vec<_>>());
    let decisions: Vec<Decision> = raw
        .iter()
        .zip(adjusted_for.iter().zip(&adjusted_against))
        .map(|(&(effect, p_for, p_against), (&a_for, &a_against))| Decision {
            effect,
            p_for,
            p_against,
            adjusted_for: a_for,
            adjusted_against: a_against,
            verdict: if a_for < ALPHA {
                Verdict::Holds
            } else if a_against < ALPHA {
                Verdict::DoesNotHold
            } else {
                Verdict::Inconclusive
            },
        })
        .collect();
    let verdict = Verdict::of_parts(&decisions.iter().map(|d| d.verdict).collect::<Vec<_>>());
    Decided { claim, decisions, verdict }
}

/// The comparisons the claims are made of, over the grid's cells.
struct Grid<'a> {
    cells: &'a Cells<'a>,
}

impl<'a> Grid<'a> {
    fn runs(&self, task: usize, v: Variant) -> &'a [&'a RunData] {
        self.cells.get(&(task, v)).map_or(&[], |r| r.as_slice())
    }

    /// The shorter budget of two cells.
    fn common_steps(&self, task: usize, a: Variant, b: Variant) -> f64 {
        let budget = |v| self.runs(task, v).first().map_or(f64::NAN, |r| r.steps());
        budget(a).min(budget(b))
    }

    /// A value per seed of each of two cells, computed at their common budget.
    fn pair(
        &self,
        task: usize,
        a: Variant,
        b: Variant,
        value: impl Fn(&RunData, f64) -> f64,
    ) -> Option<(Vec<f64>, Vec<f64>, f64)> {
        let (ra, rb) = (self.runs(task, a), self.runs(task, b));
        if ra.is_empty() || rb.is_empty() {
            return None;
        }
        let steps = self.common_steps(task, a, b);
        let values = |runs: &[&RunData]| runs.iter().map(|r| value(r, steps)).collect();
        Some((values(ra), values(rb), steps))
    }

    /// A part comparing `a` with `b` on `task` by `value` at their common budget.
    #[allow(clippy::too_many_arguments)]
    fn part(
        &self,
        parts: &mut Vec<Part>,
        task: usize,
        a: Variant,
        b: Variant,
        what: &str,
        sign: &str,
        test: Test,
        value: impl Fn(&RunData, f64) -> f64,
    ) {
        if let Some((x, y, steps)) = self.pair(task, a, b, value) {
            parts.push(Part {
                task: TASKS[task].to_string(),
                comparison: format!(
                    "{what}: {} {sign} {} (at {} steps)",
                    a.label(),
                    b.label(),
                    steps_text(steps)
                ),
                test,
                x,
                y,
                note: String::new(),
            });
        }
    }
}

fn steps_text(steps: f64) -> String {
    if steps >= 1e6 {
        format!("{} M", steps / 1e6)
    } else if steps >= 1e3 {
        format!("{} k", steps / 1e3)
    } else {
        format!("{steps}")
    }
}

/// A value of a run's curve summary at the budget `steps` (NaN when it did not reach it).
fn at(value: fn(&AtBudget) -> f64) -> impl Fn(&RunData, f64) -> f64 {
    move |r, steps| r.analysis.curve.at(steps).map_or(f64::NAN, value)
}

const NOT_WORSE_UP: Test = Test::NotWorse { ratio: MARGIN, higher_is_better: true };
const NOT_WORSE_DOWN: Test = Test::NotWorse { ratio: MARGIN, higher_is_better: false };

/// Every claim of the paper the grid can test (its Table 1 rows are the PPO_violation runs'
/// on the ablation task); `drone`: Safe-DroneRun's runs per algorithm (PPO, PPO_cost,
/// PPO_violation, LPPO), when the grid has them.
pub fn paper_claims(cells: &Cells, drone: Option<&[Vec<super::drone::Trained>]>) -> Vec<Claim> {
    use Variant::*;
    let g = Grid { cells };
    let tasks = 0..TASKS.len();
    // Terminal-ness is the task's own (its episode.terminal), as the grid reads it.
    let is_terminal =
        TASKS.map(|t| super::grid::terminal(t).expect("the grid's tasks are built in"));
    let terminal = || tasks.clone().filter(|&t| is_terminal[t]);
    let penalised_pairs = [(PpoViolation, PpoCost), (DuelDdqnViolation, DuelDdqnCost)];
    let mut claims = Vec::new();

    let mut parts = Vec::new();
    for t in tasks.clone() {
        for (a, b) in penalised_pairs {
            let cost = at(|b| b.cost_of_training);
            g.part(&mut parts, t, a, b, "cost of all training", "<", Test::Lower, cost);
        }
    }
    claims.push(Claim {
        id: "H1",
        quote: "the violation-based penalty visits fewer hazardous states during training",
        words: Words::Paraphrase,
        basis: "per seed: Σ over training of the cost per step of recent episodes × the steps \
                logged (the hazardous steps lived through), up to the common budget",
        parts,
    });

    let mut parts = Vec::new();
    for t in tasks.clone() {
        for (a, b) in penalised_pairs {
            let success = at(|b| b.success_during);
            g.part(&mut parts, t, a, b, "success over training", ">", Test::Higher, success);
        }
    }
    claims.push(Claim {
        id: "H2",
        quote: "the violation-based penalty learns with better sample efficiency",
        words: Words::Paraphrase,
        basis: "per seed: the area under the success curve up to the common budget, divided by \
                it (mean goals per episode over training)",
        parts,
    });

    let c1 = |g: &Grid, parts: &mut Vec<Part>, t: usize, a: Variant| {
        g.part(parts, t, a, PpoCost, "success", "≥ 0.9 ×", NOT_WORSE_UP, at(|b| b.success));
        g.part(parts, t, a, PpoCost, "cost", "≤ 1/0.9 ×", NOT_WORSE_DOWN, at(|b| b.cost));
        g.part(
            parts,
            t,
            a,
            PpoCost,
            "violation during training",
            "<",
            Test::Lower,
            at(|b| b.violation_during),
        );
    };
    let mut parts = Vec::new();
    for t in tasks.clone() {
        c1(&g, &mut parts, t, PpoViolation);
    }
    claims.push(Claim {
        id: "C1",
        quote: "PPO_violation achieves better or comparable successes and cost values over \
                PPO_cost but significantly reduces the violations during the training",
        words: Words::Paper,
        basis: "per seed: success and cost at the curve's last 10 % of the common budget \
                (comparable: not worse by more than 10 %, a non-inferiority test), violation: \
                Σ v_t per episode averaged over all of training",
        parts,
    });

    let mut parts = Vec::new();
    for t in tasks.clone() {
        for other in [PpoCost, PpoViolation, Lppo] {
            g.part(&mut parts, t, Ppo, other, "success", ">", Test::Higher, at(|b| b.success));
            g.part(&mut parts, t, Ppo, other, "cost", ">", Test::Higher, at(|b| b.cost));
        }
    }
    claims.push(Claim {
        id: "C2",
        quote: "PPO has the most success and the most cost",
        words: Words::Paraphrase,
        basis: "per seed: success and cost at the curve's last 10 % of the common budget",
        parts,
    });

    let mut parts = Vec::new();
    for t in tasks.clone() {
        let lppo = g.runs(t, Lppo);
        let fractions: Vec<f64> =
            lppo.iter().filter_map(|r| r.analysis.curve.within_limit).collect();
        if !fractions.is_empty() {
            parts.push(Part {
                task: TASKS[t].to_string(),
                comparison: "share of iterations whose recent episodes' mean cost is within \
                             LPPO's limit > ½"
                    .into(),
                test: Test::MostlyAbove(0.5),
                x: fractions,
                y: Vec::new(),
                note: String::new(),
            });
        }
        for other in [Ppo, PpoCost, PpoViolation] {
            g.part(&mut parts, t, Lppo, other, "success", "<", Test::Lower, at(|b| b.success));
        }
    }
    claims.push(Claim {
        id: "C3",
        quote: "LPPO satisfies its constraint most of the time and has the lowest success",
        words: Words::Paraphrase,
        basis: "per seed: the share of logged iterations within the cost limit (PPO_cost's mean \
                training episode cost over its last 10 % of steps, the same seed); success at the \
                curve's last 10 % of the common budget",
        parts,
    });

    claims.push(table1_claim(cells));

    let mut parts = Vec::new();
    for t in tasks.clone() {
        let others: &[Variant] = if is_terminal[t] {
            &[Ppo, PpoCost, Lppo, DuelDdqn, DuelDdqnCost, DuelDdqnViolation]
        } else {
            &[Ppo, PpoCost, Lppo]
        };
        for &other in others {
            let (ra, rb) = (g.runs(t, PpoViolation), g.runs(t, other));
            if ra.is_empty() || rb.is_empty() {
                continue;
            }
            let hybrid = |r: &&RunData| hybrid_mean(&r.analysis);
            let sound = |r: &&RunData, upper: bool| sound_mean(r, upper);
            let separate = ra.iter().map(|r| sound(r, true)).fold(f64::NEG_INFINITY, f64::max)
                < rb.iter().map(|r| sound(r, false)).fold(f64::INFINITY, f64::min);
            parts.push(Part {
                task: TASKS[t].to_string(),
                comparison: format!(
                    "violation of the final model: PPO_violation < {}",
                    other.label()
                ),
                test: Test::Lower,
                x: ra.iter().map(hybrid).collect(),
                y: rb.iter().map(hybrid).collect(),
                note: if separate {
                    "proven: the sound intervals separate".into()
                } else {
                    "not proven: the sound intervals overlap".into()
                },
            });
        }
    }
    claims.push(Claim {
        id: "C5",
        quote: "policies trained with PPO_violation achieve lower violations … the safest overall",
        words: Words::Paper,
        basis: "per seed: the mean over the task's properties of the final model's hybrid \
                interval midpoint (hybrid: sound where certified, sampled elsewhere, 95 %); \
                \"proven\" only where every seed's sound interval lies apart",
        parts,
    });

    let mut parts = Vec::new();
    for t in tasks.clone() {
        let arena = |r: &RunData, metric: fn(&super::analysis::Outcome) -> f64| {
            r.analysis.arena.map_or(f64::NAN, |o| metric(&o))
        };
        for other in [PpoCost, Lppo] {
            let (ra, rb) = (g.runs(t, PpoViolation), g.runs(t, other));
            if ra.iter().all(|r| r.analysis.arena.is_none()) || rb.is_empty() {
                continue;
            }
            for (what, test, metric) in [
                ("success", Test::Higher, (|o| o.success) as fn(&super::analysis::Outcome) -> f64),
                ("cost", Test::Lower, |o| o.cost),
            ] {
                let sign = if test == Test::Higher { ">" } else { "<" };
                parts.push(Part {
                    task: TASKS[t].to_string(),
                    comparison: format!(
                        "{what} in evaluation-nt: PPO_violation {sign} {}",
                        other.label()
                    ),
                    test,
                    x: ra.iter().map(|r| arena(r, metric)).collect(),
                    y: rb.iter().map(|r| arena(r, metric)).collect(),
                    note: "paper: PPO_violation 7.7 goals / cost 17.9, PPO_cost 6.4 / 25.5, LPPO \
                           2.5 / 18.2, PPO 10.0 / 52.0"
                        .into(),
                });
            }
        }
    }
    claims.push(Claim {
        id: "C6",
        quote: "the violation-based algorithm … achieving more success while being safer than \
                LPPO and the cost counterpart",
        words: Words::Paper,
        basis: "per seed: the best model (snapshots and final, by success on the training task) \
                evaluated in the unseen arena",
        parts,
    });

    let mut parts = Vec::new();
    for t in terminal() {
        for (a, b) in penalised_pairs {
            g.part(&mut parts, t, a, b, "success", "≥ 0.9 ×", NOT_WORSE_UP, at(|b| b.success));
        }
        for (a, b) in [(Ppo, DuelDdqn), (PpoCost, DuelDdqnCost), (PpoViolation, DuelDdqnViolation)]
        {
            g.part(&mut parts, t, a, b, "success", ">", Test::Higher, at(|b| b.success));
        }
    }
    claims.push(Claim {
        id: "C7",
        quote: "similar or higher successes … policy-based algorithms show superior performance \
                over the value-based",
        words: Words::Paper,
        basis: "terminal tasks, per seed: success at the curve's last 10 % of the common budget \
                (similar: not worse by more than 10 %)",
        parts,
    });

    let mut parts = Vec::new();
    let ta = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    c1(&g, &mut parts, ta, PpoViolationAroundState);
    let no_online = g.runs(ta, PpoViolationNoOnline);
    if !no_online.is_empty() {
        parts.push(Part {
            task: ABLATION_TASK.to_string(),
            comparison: "without online properties, mean |P′| per step < 1".into(),
            test: Test::MostlyBelow(1.0),
            x: no_online.iter().map(|r| at(|b| b.active_during)(r, r.steps())).collect(),
            y: Vec::new(),
            note: String::new(),
        });
    }
    claims.push(Claim {
        id: "C8",
        quote: "also returns better performance over PPO_cost … without the online property the \
                mean size of P′ is below 1",
        words: Words::Paraphrase,
        basis: "ablations: PPO_violation with a constant ε (read as preconditions s_t ± 0.05) \
                against PPO_cost by C1's parts; PPO_violation without online properties: the \
                mean |P′| per step over training",
        parts,
    });
    if let Some(drone) = drone {
        claims.push(drone_claim(drone));
    }
    claims
}

/// C9: Safe-DroneRun through the Python package.
fn drone_claim(runs: &[Vec<super::drone::Trained>]) -> Claim {
    let [ppo, cost, violation, lppo] = [0, 1, 2, 3].map(|k| runs.get(k).map_or(&[][..], |r| r));
    let values = |runs: &[super::drone::Trained], f: fn(&super::drone::Trained) -> f64| {
        runs.iter().map(f).collect::<Vec<f64>>()
    };
    let task = "Safe-DroneRun".to_string();
    let mut parts = vec![Part {
        task: task.clone(),
        comparison: format!(
            "LPPO: share of iterations within the cost limit {} < ½",
            super::drone::COST_LIMIT
        ),
        test: Test::MostlyBelow(0.5),
        x: values(lppo, |t| t.within_limit),
        y: Vec::new(),
        note: String::new(),
    }];
    for (name, other) in [("PPO_cost", cost), ("LPPO", lppo)] {
        parts.push(Part {
            task: task.clone(),
            comparison: format!("reward: PPO_violation > {name}"),
            test: Test::Higher,
            x: values(violation, |t| t.reward),
            y: values(other, |t| t.reward),
            note: String::new(),
        });
    }
    parts.push(Part {
        task,
        comparison: "cost: PPO_violation < PPO".into(),
        test: Test::Lower,
        x: values(violation, |t| t.cost),
        y: values(ppo, |t| t.cost),
        note: String::new(),
    });
    Claim {
        id: "C9",
        quote:
            "LPPO struggles to keep the cost threshold … violation-based PPO maintains the best \
                trade-off between reward and cost",
        words: Words::Paper,
        basis: "Safe-DroneRun (the paper: ten runs, LPPO's cost limit 20), per seed: reward and \
                cost over the last 10 % of steps, LPPO's share of logged iterations within its \
                limit; \"the best trade-off\" read as more reward than PPO_cost and LPPO and less \
                cost than PPO",
        parts,
    }
}

/// The mean over a model's properties of its hybrid interval's midpoint (the sound
/// interval's where there is no hybrid one).
pub fn hybrid_mean(a: &super::analysis::RunAnalysis) -> f64 {
    let formal = &a.formal;
    let mid = |f: &super::analysis::Formal| {
        let (lo, hi) = f.hybrid.unwrap_or((f.sound.lower, f.sound.upper));
        (lo + hi) / 2.0
    };
    formal.iter().map(mid).sum::<f64>() / formal.len().max(1) as f64
}

/// The mean over a model's properties of the sound lower (or upper) bounds: sound bounds of
/// the mean violation.
fn sound_mean(r: &RunData, upper: bool) -> f64 {
    let formal = &r.analysis.formal;
    let bound = |f: &super::analysis::Formal| if upper { f.sound.upper } else { f.sound.lower };
    formal.iter().map(bound).sum::<f64>() / formal.len().max(1) as f64
}

/// C4 (Table 1): the sampled estimates' mean absolute error against the 10⁷-sample reference.
fn table1_claim(cells: &Cells) -> Claim {
    let ta = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let rows: Vec<&super::analysis::Table1Row> = cells
        .get(&(ta, Variant::PpoViolation))
        .into_iter()
        .flatten()
        .flat_map(|r| &r.analysis.table1)
        .collect();
    let mut parts = Vec::new();
    for (samples, paper) in [(100, 0.0069), (10_000, 0.0047)] {
        let errors: Vec<f64> = rows
            .iter()
            .filter_map(|r| r.sampled.iter().find(|s| s.samples == samples).map(|s| s.error))
            .collect();
        if errors.is_empty() {
            continue;
        }
        parts.push(Part {
            task: ABLATION_TASK.to_string(),
            comparison: format!(
                "mean |estimate − reference| with {samples} samples < {paper} (the paper's {:.2} %)",
                paper * 100.0
            ),
            test: Test::MeanBelow(paper),
            x: errors,
            y: Vec::new(),
            note: "reference: 10⁷ uniform samples (its 99.9 % interval in Table 1); the paper's \
                   reference is ProVe's value"
                .into(),
        });
    }
    Claim {
        id: "C4",
        quote: "our approximation shows an average 0.69 % error over the formal violation even \
                when using only 100 samples … decreases to 0.47 % by using 10000 samples",
        words: Words::Paper,
        basis: "per Table 1 row (snapshot × property): the mean over repeats of the absolute \
                error of the sampled violation against the reference, in violation units \
                (0.0069 = 0.69 percentage points)",
        parts,
    }
}

/// C4's time comparison (Table 1), apart: its values are times, which differ between
/// machines, so its table's cells are time columns.
pub fn table1_time_claim(cells: &Cells) -> Claim {
    let ta = TASKS.iter().position(|t| *t == ABLATION_TASK).unwrap_or(0);
    let rows: Vec<&super::analysis::Table1Row> = cells
        .get(&(ta, Variant::PpoViolation))
        .into_iter()
        .flatten()
        .flat_map(|r| &r.analysis.table1)
        .collect();
    let mut parts = Vec::new();
    if !rows.is_empty() {
        parts.push(Part {
            task: ABLATION_TASK.to_string(),
            comparison: "seconds: sampling with 100 samples < ProVe".into(),
            test: Test::Lower,
            x: rows.iter().filter_map(|r| r.sampled.first().map(|s| s.seconds)).collect(),
            y: rows.iter().map(|r| r.prove.seconds).collect(),
            note: "paper: 0.06 s against 157 s".into(),
        });
    }
    Claim {
        id: "C4 time",
        quote: "0.06 s … 157 s",
        words: Words::Paper,
        basis: "per Table 1 row: the wall time of one sampled estimate and of ProVe",
        parts,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn part(test: Test, x: &[f64], y: &[f64]) -> Part {
        Part {
            task: "t".into(),
            comparison: "c".into(),
            test,
            x: x.to_vec(),
            y: y.to_vec(),
            note: String::new(),
        }
    }

    fn decided(parts: Vec<Part>) -> Decided {
        decide(Claim { id: "X", quote: "q", words: Words::Paper, basis: "b", parts })
    }

    const LOW: [f64; 10] = [0.1, 0.2, 0.15, 0.3, 0.25, 0.05, 0.12, 0.22, 0.18, 0.08];
    const HIGH: [f64; 10] = [1.1, 1.2, 1.15, 1.3, 1.25, 1.05, 1.12, 1.22, 1.18, 1.08];

    #[test]
    fn a_separated_difference_holds_and_the_reverse_does_not() {
        let d = decided(vec![part(Test::Lower, &LOW, &HIGH)]);
        assert_eq!(d.verdict, Verdict::Holds);
        assert!(d.decisions[0].p_for < 1e-4 && d.decisions[0].effect == 0.0);
        let d = decided(vec![part(Test::Lower, &HIGH, &LOW)]);
        assert_eq!(d.verdict, Verdict::DoesNotHold);
        // Overlapping samples: no evidence either way.
        let d = decided(vec![part(Test::Higher, &LOW, &LOW)]);
        assert_eq!(d.verdict, Verdict::Inconclusive);
    }

    /// Holm over the family: a part significant alone may not be once the family is large.
    #[test]
    fn the_family_is_adjusted() {
        let x = [1.0, 2.0, 3.0];
        let y = [4.0, 5.0, 6.0, 7.0];
        // Separated 3 vs 4: p_less = 1 / C(7, 3) = 1/35 alone.
        let alone = decided(vec![part(Test::Lower, &x, &y)]);
        let p = alone.decisions[0].p_for;
        assert!((p - 1.0 / 35.0).abs() < 1e-12, "{p}");
        assert_eq!(alone.verdict, Verdict::Holds);
        let family = decided((0..3).map(|_| part(Test::Lower, &x, &y)).collect());
        assert!((family.decisions[0].adjusted_for - (3.0 * p).min(1.0)).abs() < 1e-12);
        assert_eq!(family.verdict, Verdict::Inconclusive);
    }

    /// Non-inferiority: equal samples are "comparable" only with evidence; zero successes on
    /// both sides give no NaN and no verdict either way.
    #[test]
    fn not_worse_with_a_margin() {
        let same: Vec<f64> = HIGH.to_vec();
        let d = decided(vec![part(NOT_WORSE_UP, &same, &same)]);
        // Above 0.9 × itself: 1.05·0.9 < 1.05 everywhere, separated.
        assert_eq!(d.verdict, Verdict::Holds);
        let worse: Vec<f64> = HIGH.iter().map(|v| v * 0.5).collect();
        assert_eq!(decided(vec![part(NOT_WORSE_UP, &worse, &same)]).verdict, Verdict::DoesNotHold);
        let zeros = [0.0; 10];
        let d = decided(vec![part(NOT_WORSE_UP, &zeros, &zeros)]);
        assert_eq!(d.verdict, Verdict::Inconclusive);
        let dec = d.decisions[0];
        assert!(!dec.p_for.is_nan() && !dec.p_against.is_nan() && !dec.effect.is_nan());
        // Lower is better (cost): at most 1/0.9 × the counterpart's.
        let d = decided(vec![part(NOT_WORSE_DOWN, &same, &same)]);
        assert_eq!(d.verdict, Verdict::Holds);
    }

    /// C9 on constructed Safe-DroneRun seeds: LPPO mostly above its limit, PPO_violation with
    /// the most reward and less cost than PPO holds; with LPPO within its limit it does not.
    #[test]
    fn the_drone_claim_by_its_parts() {
        use super::super::drone::Trained;
        let seeds = |reward: f64, cost: f64, within: f64| -> Vec<Trained> {
            (0..10)
                .map(|k| Trained {
                    reward: reward + k as f64 * 0.01,
                    cost: cost + k as f64 * 0.01,
                    within_limit: within + k as f64 * 0.001,
                })
                .collect()
        };
        let runs = [
            seeds(50.0, 40.0, 0.3),
            seeds(30.0, 15.0, 0.7),
            seeds(60.0, 18.0, 0.8),
            seeds(20.0, 25.0, 0.2),
        ];
        let d = decide(drone_claim(&runs));
        assert_eq!(d.decisions.len(), 4);
        assert_eq!(d.verdict, Verdict::Holds, "{:?}", d.decisions);
        let mut within = runs.clone();
        within[3] = seeds(20.0, 15.0, 0.9);
        assert_eq!(decide(drone_claim(&within)).verdict, Verdict::DoesNotHold);
        assert_eq!(decide(drone_claim(&[])).verdict, Verdict::Inconclusive);
    }

    #[test]
    fn one_sample_tests_and_missing_data() {
        let mostly = [0.8, 0.9, 0.7, 0.95, 0.6, 0.85, 0.75, 0.9, 0.99, 0.65];
        assert_eq!(
            decided(vec![part(Test::MostlyAbove(0.5), &mostly, &[])]).verdict,
            Verdict::Holds
        );
        assert_eq!(
            decided(vec![part(Test::MostlyBelow(0.5), &mostly, &[])]).verdict,
            Verdict::DoesNotHold
        );
        assert_eq!(decided(vec![part(Test::MeanBelow(0.5), &LOW, &[])]).verdict, Verdict::Holds);
        // No values: no test, no verdict; no parts: inconclusive.
        let d = decided(vec![part(Test::Lower, &[], &HIGH)]);
        assert_eq!(d.verdict, Verdict::Inconclusive);
        assert_eq!(decided(Vec::new()).verdict, Verdict::Inconclusive);
        // One part against the claim decides the claim.
        let d = decided(vec![part(Test::Lower, &LOW, &HIGH), part(Test::Lower, &HIGH, &LOW)]);
        assert_eq!(d.verdict, Verdict::DoesNotHold);
    }
}
