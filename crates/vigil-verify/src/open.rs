//! What holds the gap open at the end of a run: along which inputs the undecided boxes were
//! split, and how many hidden units the largest of them leaves unstable. When the sound gap
//! stalls, this says whether more boxes can close it (few unstable units, inputs still wide)
//! or the relaxation cannot (inputs that were never split but each carry a share of every
//! unit's width, so that halving the slack needs them all halved).

use crate::bab::Node;
use crate::bounds::{Method, RowBounds, Scratch};
use crate::problem::Problem;

/// Undecided boxes past which [`OpenBoxes::halvings`] is measured on the largest ones only
/// (weighted by undecided volume, they dominate it; this keeps the summary cheap).
const SAMPLE: usize = 100_000;

/// Where the undecided volume lies when a run ends with open boxes.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct OpenBoxes {
    /// Undecided volume fraction of the root box, summed over the open boxes (the gap, up to
    /// rounding and the input polytope's volume bounds).
    pub undecided: f64,
    /// Per network input: how many times the open boxes were halved along it on average,
    /// weighted by their undecided volume (`log2` of the root's width over the box's); `None`
    /// for an input the property fixes.
    pub halvings: Vec<Option<f64>>,
    /// Per hidden layer, the units whose pre-activation bounds straddle 0 on the open box with
    /// the most undecided volume, bounded again as the search bounds boxes.
    pub unstable_units: Vec<usize>,
    /// Per hidden layer, its width (beside `unstable_units`).
    pub layer_widths: Vec<usize>,
}

impl Problem {
    /// The summary of the open boxes `open`, or `None` when there are none.
    pub(crate) fn open_boxes(&self, open: &[Node], method: Method) -> Option<OpenBoxes> {
        let undecided = |n: &Node| n.vol * n.undecided_fraction();
        let largest = open.iter().max_by(|a, b| undecided(a).total_cmp(&undecided(b)))?;
        let mut picked: Vec<&Node> = open.iter().collect();
        if picked.len() > SAMPLE {
            picked.select_nth_unstable_by(SAMPLE - 1, |a, b| undecided(b).total_cmp(&undecided(a)));
            picked.truncate(SAMPLE);
        }
        let (rlo, rhi) = (&self.root_lo, &self.root_hi);
        let f = rlo.len();
        let (mut sum, mut weight) = (vec![0.0; f], 0.0);
        for n in &picked {
            let u = undecided(n);
            weight += u;
            for i in 0..f {
                sum[i] +=
                    u * ((rhi[i] - rlo[i]) / (n.hi[i] - n.lo[i]).max(f64::MIN_POSITIVE)).log2();
            }
        }
        let mut halvings = vec![None; self.template.len()];
        for (k, &i) in self.free.iter().enumerate() {
            halvings[i] = Some(if weight > 0.0 { sum[k] / weight } else { 0.0 });
        }
        let (mut s, mut rb) = (Scratch::default(), RowBounds::default());
        self.bound_box(&largest.lo, &largest.hi, method, 0, &mut s, &mut rb);
        let unstable_units = (0..self.hidden())
            .map(|k| {
                s.pre_lo[k].iter().zip(&s.pre_hi[k]).filter(|(l, h)| **l < 0.0 && **h > 0.0).count()
            })
            .collect();
        Some(OpenBoxes {
            undecided: open.iter().map(undecided).sum(),
            halvings,
            unstable_units,
            layer_widths: (0..self.hidden()).map(|k| self.layers[k].rows).collect(),
        })
    }
}
