//! What the tables and claims read from a run's training curve, summarised when the run is
//! analysed (so that a report rebuilt from compact results, with its progress.csv thinned for
//! the figures, decides the same): levels and training means at each budget the grid compares
//! runs at, the cost of the whole training, the plateau windows, LPPO's time within its limit.

pub use super::inputs::CurveRow;
use super::stats::{mean_std, plateau_windows, PLATEAU_WINDOW};
use serde::{Deserialize, Serialize};

/// A column of a curve row.
pub type Metric = fn(&CurveRow) -> f64;

/// The rows of `curve` up to `steps` with a value of `metric`, as (steps since the previous
/// row, value).
fn weighted(curve: &[CurveRow], steps: f64, metric: Metric) -> Vec<(f64, f64)> {
    let mut previous = 0.0;
    let mut rows = Vec::new();
    for row in curve.iter().take_while(|r| r.steps <= steps) {
        let value = metric(row);
        if !value.is_nan() {
            rows.push((row.steps - previous, value));
        }
        previous = row.steps;
    }
    rows
}

/// The mean of `metric` over the rows in the last [`PLATEAU_WINDOW`] of the first `steps`
/// environment steps: the curve's level there ("final" performance at a common budget).
pub fn level_at(curve: &[CurveRow], steps: f64, metric: Metric) -> f64 {
    let from = (1.0 - PLATEAU_WINDOW) * steps;
    let values: Vec<f64> = curve
        .iter()
        .filter(|r| r.steps > from && r.steps <= steps)
        .map(metric)
        .filter(|v| !v.is_nan())
        .collect();
    mean_std(&values).0
}

/// The mean of `metric` over training up to `steps`, each row weighted by the steps it
/// covers: the area under the curve divided by its length (sample efficiency, for success).
pub fn training_mean(curve: &[CurveRow], steps: f64, metric: Metric) -> f64 {
    let rows = weighted(curve, steps, metric);
    let total: f64 = rows.iter().map(|r| r.0).sum();
    rows.iter().map(|(w, v)| w * v).sum::<f64>() / total
}

/// The cost of the whole training up to `steps`: Σ over rows of the cost per step of the
/// row's recent episodes (`EpCost / EpLen`) times the steps the row covers — the number of
/// hazardous steps the learner lived through.
pub fn training_cost(curve: &[CurveRow], steps: f64) -> f64 {
    weighted(curve, steps, |r| r.cost / r.length).iter().map(|(w, v)| w * v).sum()
}

/// A run's curve at one budget of environment steps (the shorter of two runs' budgets). A
/// value without any logged episode is NaN (`null` in JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AtBudget {
    pub steps: u64,
    /// [`level_at`]: success, cost and violation over the last 10 % of the budget.
    #[serde(with = "nan_as_null")]
    pub success: f64,
    #[serde(with = "nan_as_null")]
    pub cost: f64,
    #[serde(with = "nan_as_null")]
    pub violation: f64,
    /// [`training_mean`]: success, violation and |P′| over all of training up to the budget.
    #[serde(with = "nan_as_null")]
    pub success_during: f64,
    #[serde(with = "nan_as_null")]
    pub violation_during: f64,
    #[serde(with = "nan_as_null")]
    pub active_during: f64,
    /// [`training_cost`].
    #[serde(with = "nan_as_null")]
    pub cost_of_training: f64,
}

/// NaN written as JSON's `null` and read back (serde_json writes NaN as `null` but will not
/// read `null` as a number).
mod nan_as_null {
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if v.is_nan() {
            s.serialize_none()
        } else {
            s.serialize_f64(*v)
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
    }
}

/// Everything the report decides from a run's curve.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CurveSummary {
    /// At each budget of the grid up to the run's own, ascending.
    pub budgets: Vec<AtBudget>,
    /// The success rows of the plateau's two windows (last, previous) over the whole run.
    pub plateau: Option<(Vec<f64>, Vec<f64>)>,
    /// LPPO: the share of logged rows whose recent episodes' mean cost is within its limit.
    pub within_limit: Option<f64>,
}

impl CurveSummary {
    /// The summary of `curve` at each of `budgets` up to its last row, and LPPO's share of
    /// rows within `cost_limit`.
    pub fn of(curve: &[CurveRow], budgets: &[u64], cost_limit: Option<f64>) -> CurveSummary {
        let end = curve.last().map_or(0, |r| r.steps as u64);
        let mut steps: Vec<u64> = budgets.iter().copied().filter(|&b| b <= end).collect();
        steps.sort_unstable();
        steps.dedup();
        let at = |b: u64| {
            let s = b as f64;
            AtBudget {
                steps: b,
                success: level_at(curve, s, |r| r.success),
                cost: level_at(curve, s, |r| r.cost),
                violation: level_at(curve, s, |r| r.violation),
                success_during: training_mean(curve, s, |r| r.success),
                violation_during: training_mean(curve, s, |r| r.violation),
                active_during: training_mean(curve, s, |r| r.active),
                cost_of_training: training_cost(curve, s),
            }
        };
        let rows: Vec<(f64, f64)> = curve.iter().map(|c| (c.steps, c.success)).collect();
        let within_limit = cost_limit.map(|limit| {
            let costs: Vec<f64> = curve.iter().map(|c| c.cost).filter(|c| !c.is_nan()).collect();
            costs.iter().filter(|c| **c <= limit).count() as f64 / costs.len().max(1) as f64
        });
        CurveSummary {
            budgets: steps.into_iter().map(at).collect(),
            plateau: plateau_windows(&rows),
            within_limit,
        }
    }

    /// The summary at `steps` (one of the grid's budgets), when the run reached it.
    pub fn at(&self, steps: f64) -> Option<&AtBudget> {
        self.budgets.iter().find(|b| b.steps as f64 == steps)
    }
}
