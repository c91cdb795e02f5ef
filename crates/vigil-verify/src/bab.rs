//! Branch and bound over input boxes: the anytime driver behind [`crate::verify`].
//!
//! Boxes wait in a priority queue ordered by their *undecided volume* (box volume times the
//! fraction not yet certified), so the violation bounds tighten fastest. Each round pops a fixed
//! number of boxes, bisects each along a chosen dimension, bounds the children in parallel
//! (rayon) and pushes back the undecided ones. The round size does not depend on the number of
//! threads and ties are broken by creation order, so a run with a box budget is deterministic.

use crate::attack::{uniform, Counterexample};
use crate::bounds::{Method, RowBounds, Scratch};
use crate::cover::refutes;
use crate::polytope::{Kind, Mass, Place};
use crate::problem::Problem;
use crate::volume::{frac_negative, max_upper, min_lower};
use crate::{Options, Split, Stop, Verdict};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use std::borrow::Cow;
use std::cmp::Ordering;
use std::collections::BinaryHeap;
use std::time::Instant;

/// A box of the partition (free dimensions only).
#[derive(Clone, Debug)]
pub(crate) struct Node {
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Fraction of the root volume.
    pub vol: f64,
    /// Certified-safe and certified-unsafe fractions of this box.
    pub safe: f64,
    pub unsafe_: f64,
    /// Dimensions to bisect along, best first (the first is used unless several are tried,
    /// [`crate::Options::split_candidates`]).
    pub split: Splits,
    pub seq: u64,
    /// Queue key: undecided volume, or (VNN-COMP mode) minus the lowest unsafety seen at the
    /// box's probe points, so that the search heads for counterexamples.
    pub key: f64,
    /// Slope rounds the box was bounded with (to bound it again exactly the same way).
    pub alpha: u8,
    /// With [`crate::Options::confidence`]: bounds on the volume fractions of the box's two
    /// hybrid halfspaces ([`Problem::halfspaces`]): `[safe lo, safe hi, unsafe lo, unsafe hi]`.
    pub hybrid: [f64; 4],
    /// Upper bound on the fraction of the box inside the input polytope (1 for a plain box).
    pub p_hi: f64,
}

impl Node {
    /// The volume-phase queue key: the undecided volume, times `(c + w) / (1 + w)` for the
    /// certified fraction `c` when a weight `w` is given (favouring boxes partly certified).
    fn priority(&self, w: Option<f64>) -> f64 {
        let u = (1.0 - self.safe - self.unsafe_).max(0.0);
        match w {
            None => self.vol * u,
            Some(w) => self.vol * u * ((1.0 - u) + w) / (1.0 + w),
        }
    }
}

struct Queued(Node);

impl PartialEq for Queued {
    fn eq(&self, other: &Self) -> bool {
        self.cmp(other) == Ordering::Equal
    }
}
impl Eq for Queued {}
impl PartialOrd for Queued {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
impl Ord for Queued {
    fn cmp(&self, other: &Self) -> Ordering {
        self.0
            .key
            .total_cmp(&other.0.key)
            // Older boxes first among equals.
            .then_with(|| other.0.seq.cmp(&self.0.seq))
    }
}

/// What bounding one box found.
pub(crate) enum Outcome {
    /// No point of the input polytope lies in the box (`crate::polytope`): nothing to prove.
    Empty,
    Safe,
    Unsafe,
    Undecided {
        safe: f64,
        unsafe_: f64,
        split: Splits,
        hybrid: [f64; 4],
    },
}

/// The certificate of an open box that the hybrid interval samples around: one halfspace of
/// its t-cube proven safe, `{G > 0}` (`G` below the minimum over disjuncts of their best rows'
/// lower functions), and one proven unsafe, `{H < 0}` (`H` above the maximum of one disjunct's
/// upper functions), with two-sided bounds on their volume fractions. A point in neither is in
/// the box's undecided part.
pub(crate) struct Halfspaces {
    pub g: Option<Vec<f64>>,
    pub h: Option<Vec<f64>>,
    /// `[safe lo, safe hi, unsafe lo, unsafe hi]`.
    pub vols: [f64; 4],
}

/// Up to four split dimensions, best first.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Splits {
    dims: [u32; 4],
    n: u8,
}

impl Splits {
    fn one(d: usize) -> Splits {
        Splits { dims: [d as u32, 0, 0, 0], n: 1 }
    }

    pub(crate) fn first(&self) -> usize {
        self.dims[0] as usize
    }

    fn get(&self, k: usize) -> &[u32] {
        &self.dims[..(self.n as usize).min(k.max(1))]
    }
}

pub(crate) struct Evaluated {
    pub outcome: Outcome,
    /// The box as bounded: the child, tightened to the input polytope.
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Whether it lies wholly inside the polytope, and bounds on the fraction that does.
    pub inside: bool,
    pub frac: (f64, f64),
    /// A confirmed counterexample found while looking at this box.
    pub cex: Option<Counterexample>,
    /// Lowest unsafety seen at the probe points.
    pub hint: f64,
    /// How close the box is to being proven safe: the sum over disjuncts of the best row's
    /// lower bound, each capped at 0 (for choosing among split candidates).
    pub margin: f64,
}

/// The state a run ends in.
pub(crate) struct RunResult {
    pub cex: Option<Counterexample>,
    /// Sound bounds on the violating fraction.
    pub lower: f64,
    pub upper: f64,
    /// Every leaf proven safe (the queue emptied with nothing unsafe).
    pub proven_safe: bool,
    pub boxes: u64,
    pub seconds: f64,
    /// Seconds to the verdict (`None` while unknown).
    pub verdict_seconds: Option<f64>,
    pub stop: Stop,
    /// Leaves still undecided, with their volumes; for the probabilistic estimate.
    pub open: Vec<Node>,
    /// Volume of the leaves proven entirely unsafe.
    pub unsafe_full: f64,
    pub safe_boxes: u64,
    pub unsafe_boxes: u64,
    pub checkpoints: Vec<Checkpoint>,
}

impl Problem {
    /// Bounds one box and classifies it, with `alpha` rounds of slope optimisation.
    pub(crate) fn evaluate(
        &self,
        lo: &[f64],
        hi: &[f64],
        opts: &Options,
        alpha: usize,
        s: &mut Scratch,
        rb: &mut RowBounds,
    ) -> Outcome {
        s.centre = opts.alpha_centre && alpha > 0;
        self.bound_box(lo, hi, opts.method, alpha, s, rb);
        let f = lo.len();
        let fc = f + 1;
        // Entirely safe: every disjunct has a row with lower bound > 0, or its rows' lower
        // functions are positive together (`crate::cover`).
        let safe = self.disjuncts.iter().all(|d| {
            d.clone().any(|r| rb.lo[r] > 0.0)
                || (opts.method == Method::Linear && f > 0 && {
                    let fns: Vec<&[f64]> = d
                        .clone()
                        .filter(|&r| rb.hi[r] > 0.0)
                        .map(|r| &rb.lo_fn[r * fc..(r + 1) * fc])
                        .collect();
                    fns.len() >= 2 && refutes(&fns, f, &mut s.cover)
                })
        });
        if safe {
            return Outcome::Safe;
        }
        // Entirely unsafe: some disjunct whose rows all have upper bound ≤ 0.
        let unsafe_all = self.disjuncts.iter().any(|d| d.clone().all(|r| rb.hi[r] <= 0.0));
        if unsafe_all {
            return Outcome::Unsafe;
        }
        // Partial certificates from the linear bounds.
        let (mut safe_frac, mut unsafe_frac) = (0.0, 0.0);
        if opts.method == Method::Linear && f > 0 {
            (safe_frac, unsafe_frac) = self.partial_certificates(f, rb, opts.combine);
            // Keep the two certified parts disjoint even with rounding.
            if safe_frac + unsafe_frac > 1.0 {
                safe_frac = safe_frac.min(1.0);
                unsafe_frac = 1.0 - safe_frac;
            }
            // Small margins for the box being a hair smaller than its t-cube.
            safe_frac = (safe_frac - 1e-12).max(0.0);
            unsafe_frac = (unsafe_frac - 1e-12).max(0.0);
        }
        let split = self.choose_split(lo, hi, opts, rb);
        let hybrid = if opts.confidence.is_some() && opts.method == Method::Linear && f > 0 {
            self.halfspaces(f, rb).vols
        } else {
            [0.0; 4]
        };
        Outcome::Undecided { safe: safe_frac, unsafe_: unsafe_frac, split, hybrid }
    }

    /// Lower bounds on the fractions of a box (its t-cube) that the rows' linear bounds prove
    /// safe and unsafe.
    ///
    /// Safe needs every disjunct refuted, i.e. for each some row's lower function `l_r > 0`:
    /// per disjunct the best single row, combined over disjuncts by Bonferroni (`Σ − (D − 1)`)
    /// and, with `combine`, also by one linear function below the minimum of the disjuncts'
    /// best rows (`volume::min_lower`), whose positive part is measured exactly. Unsafe needs
    /// some disjunct with every row's upper function `u_r ≤ 0`: per disjunct Bonferroni over its
    /// rows and, with `combine`, one linear function above their maximum (`volume::max_upper`);
    /// the best disjunct counts. Every region measured lies inside what [`BoxCertificate::at`]
    /// certifies.
    fn partial_certificates(&self, f: usize, rb: &RowBounds, combine: bool) -> (f64, f64) {
        let fc = f + 1;
        let mut neg = vec![0.0; f];
        let mut frac_pos = |fun: &[f64]| {
            for i in 0..f {
                neg[i] = -fun[i];
            }
            frac_negative(&neg, -fun[f])
        };
        let mut sum_safe = 0.0;
        let mut unsafe_frac: f64 = 0.0;
        // The minimum over disjuncts so far of their best rows' lower functions.
        let mut low: Option<Vec<f64>> = None;
        let mut low_ok = combine;
        let mut tmp = Vec::with_capacity(fc);
        for d in &self.disjuncts {
            // Safe for this disjunct where some row's lower function is > 0.
            let (mut best, mut best_row): (f64, Option<usize>) = (0.0, None);
            for r in d.clone() {
                if rb.hi[r] <= 0.0 {
                    continue; // this row holds everywhere: it can't make the box safe
                }
                let v = frac_pos(&rb.lo_fn[r * fc..(r + 1) * fc]);
                if v > best || best_row.is_none() {
                    (best, best_row) = (v.max(best), Some(r));
                }
            }
            sum_safe += best;
            if low_ok {
                match best_row {
                    None => low_ok = false, // a disjunct nothing can refute: nowhere safe
                    Some(r) => {
                        let fun = &rb.lo_fn[r * fc..(r + 1) * fc];
                        low = Some(match low.take() {
                            None => fun.to_vec(),
                            Some(prev) => {
                                min_lower(&prev, fun, &mut tmp);
                                tmp.clone()
                            }
                        });
                    }
                }
            }
            // Unsafe for this disjunct where every row's upper function is ≤ 0.
            let mut miss = 0.0;
            let mut high: Option<Vec<f64>> = None;
            for r in d.clone() {
                if rb.hi[r] <= 0.0 {
                    continue;
                }
                let hf = &rb.hi_fn[r * fc..(r + 1) * fc];
                if miss < 1.0 {
                    miss += 1.0 - frac_negative(&hf[..f], hf[f]);
                }
                if combine {
                    high = Some(match high.take() {
                        None => hf.to_vec(),
                        Some(prev) => {
                            max_upper(&prev, hf, &mut tmp);
                            tmp.clone()
                        }
                    });
                }
            }
            let mut u = (1.0 - miss).max(0.0);
            if let Some(h) = &high {
                u = u.max(frac_negative(&h[..f], h[f]));
            }
            unsafe_frac = unsafe_frac.max(u);
        }
        let mut safe_frac = (sum_safe - (self.disjuncts.len() as f64 - 1.0)).max(0.0);
        if low_ok && self.disjuncts.len() > 1 {
            if let Some(l) = &low {
                safe_frac = safe_frac.max(frac_pos(l));
            }
        }
        (safe_frac, unsafe_frac)
    }

    /// The hybrid certificate of a box from its rows' linear bounds (deterministic: bounding
    /// the same box the same way gives the same halfspaces).
    pub(crate) fn halfspaces(&self, f: usize, rb: &RowBounds) -> Halfspaces {
        let fc = f + 1;
        let mut neg = vec![0.0; f];
        let mut frac_pos = |fun: &[f64]| {
            for i in 0..f {
                neg[i] = -fun[i];
            }
            frac_negative(&neg, -fun[f])
        };
        let mut tmp = Vec::with_capacity(fc);
        let mut g: Option<Vec<f64>> = None;
        let mut g_ok = true;
        let mut h: Option<(Vec<f64>, f64)> = None;
        for d in &self.disjuncts {
            let mut best: Option<(usize, f64)> = None;
            let mut high: Option<Vec<f64>> = None;
            for r in d.clone() {
                if rb.hi[r] <= 0.0 {
                    continue; // holds everywhere: no use for safety, no constraint for unsafety
                }
                let v = frac_pos(&rb.lo_fn[r * fc..(r + 1) * fc]);
                if best.is_none_or(|(_, b)| v > b) {
                    best = Some((r, v));
                }
                let hf = &rb.hi_fn[r * fc..(r + 1) * fc];
                high = Some(match high.take() {
                    None => hf.to_vec(),
                    Some(prev) => {
                        max_upper(&prev, hf, &mut tmp);
                        tmp.clone()
                    }
                });
            }
            match best {
                None => g_ok = false,
                Some((r, _)) if g_ok => {
                    let fun = &rb.lo_fn[r * fc..(r + 1) * fc];
                    g = Some(match g.take() {
                        None => fun.to_vec(),
                        Some(prev) => {
                            min_lower(&prev, fun, &mut tmp);
                            tmp.clone()
                        }
                    });
                }
                Some(_) => {}
            }
            if let Some(hd) = high {
                let v = frac_negative(&hd[..f], hd[f]);
                if h.as_ref().is_none_or(|(_, b)| v > *b) {
                    h = Some((hd, v));
                }
            }
        }
        let g = if g_ok { g } else { None };
        // P(G > 0) ≥ frac_pos(G) and ≤ 1 − P(G < 0); likewise for H < 0. Widened by 1e-12 for
        // the box being a hair smaller than its t-cube.
        let m = 1e-12;
        let (s_lo, s_hi) = match &g {
            Some(g) => {
                ((frac_pos(g) - m).max(0.0), (1.0 - frac_negative(&g[..f], g[f]) + m).min(1.0))
            }
            None => (0.0, 0.0),
        };
        let (h, u_lo, u_hi) = match h {
            Some((hd, v)) => {
                let hi = (1.0 - frac_pos(&hd) + m).min(1.0);
                (Some(hd), (v - m).max(0.0), hi)
            }
            None => (None, 0.0, 0.0),
        };
        Halfspaces { g, h, vols: [s_lo, s_hi, u_lo, u_hi] }
    }

    /// The dimensions to bisect along next, best first.
    fn choose_split(&self, lo: &[f64], hi: &[f64], opts: &Options, rb: &RowBounds) -> Splits {
        let f = lo.len();
        let fc = f + 1;
        let widest = || {
            let mut best = (0, f64::NEG_INFINITY);
            for i in 0..f {
                let w = (hi[i] - lo[i]) / (self.root_hi[i] - self.root_lo[i]);
                if w > best.1 {
                    best = (i, w);
                }
            }
            Splits::one(best.0)
        };
        if opts.split == Split::Widest || opts.method == Method::Interval {
            return widest();
        }
        // Influence: how much each dimension moves the undecided rows' bounds (|coefficient| of
        // the linear bounds over t, i.e. gradient × half-width).
        let mut score = vec![0.0; f];
        let mut any = false;
        for r in 0..self.rows() {
            if rb.lo[r] > 0.0 || rb.hi[r] <= 0.0 {
                continue;
            }
            any = true;
            let lf = &rb.lo_fn[r * fc..(r + 1) * fc];
            let hf = &rb.hi_fn[r * fc..(r + 1) * fc];
            for i in 0..f {
                score[i] += lf[i].abs() + hf[i].abs();
            }
        }
        if !any {
            return widest();
        }
        // The four best by score (ties to the lower index), among splittable dimensions.
        let mut out = Splits { dims: [0; 4], n: 0 };
        let mut taken = [usize::MAX; 4];
        for k in 0..4 {
            let mut best = (usize::MAX, f64::NEG_INFINITY);
            for (i, &sc) in score.iter().enumerate() {
                if hi[i] > lo[i] && sc > best.1 && !taken[..k].contains(&i) {
                    best = (i, sc);
                }
            }
            if best.0 == usize::MAX {
                break;
            }
            taken[k] = best.0;
            out.dims[k] = best.0 as u32;
            out.n += 1;
        }
        if out.n == 0 {
            return Splits::one(0);
        }
        out
    }

    /// Bounds a child box and looks for a counterexample at a few cheap points.
    #[allow(clippy::too_many_arguments)]
    fn evaluate_child(
        &self,
        lo: &[f64],
        hi: &[f64],
        opts: &Options,
        alpha: usize,
        look: bool,
        s: &mut Scratch,
        rb: &mut RowBounds,
    ) -> Evaluated {
        let (mut lo, mut hi) = (lo.to_vec(), hi.to_vec());
        let place = self.constraints.tighten(&mut lo, &mut hi);
        let inside = place == Place::Inside;
        let frac = self.constraints.fraction(&lo, &hi, place);
        if place == Place::Empty {
            let (outcome, cex, hint, margin) = (Outcome::Empty, None, f64::INFINITY, 0.0);
            return Evaluated { outcome, lo, hi, inside, frac, cex, hint, margin };
        }
        let (lo, hi) = (lo, hi);
        let mut outcome = self.evaluate(&lo, &hi, opts, alpha, s, rb);
        if let Outcome::Undecided { safe, unsafe_, hybrid, .. } = &mut outcome {
            if !inside {
                // Partial certificates measure parts of the box, not of the polytope.
                (*safe, *unsafe_, *hybrid) = (0.0, 0.0, [0.0; 4]);
            }
        }
        let margin = match outcome {
            Outcome::Safe | Outcome::Empty => 0.0,
            _ => self
                .disjuncts
                .iter()
                .map(|d| d.clone().map(|r| rb.lo[r]).fold(f64::NEG_INFINITY, f64::max).min(0.0))
                .sum(),
        };
        let mut cex = None;
        let mut hint = f64::INFINITY;
        if look {
            match outcome {
                Outcome::Safe | Outcome::Empty => {}
                Outcome::Unsafe => {
                    let c: Vec<f64> = (0..lo.len()).map(|i| 0.5 * (lo[i] + hi[i])).collect();
                    cex = self.constraints.inside(&c, &lo, &hi).and_then(|c| self.confirm(&c));
                }
                Outcome::Undecided { .. } => {
                    (cex, hint) = self.probe(&lo, &hi, rb);
                }
            }
        }
        Evaluated { outcome, lo, hi, inside, frac, cex, hint, margin }
    }

    /// The unsafety at `x` moved into the input polytope (`x` itself for a plain box), and
    /// the counterexample there when it is unsafe and confirmed.
    fn try_point(&self, x: &[f64], lo: &[f64], hi: &[f64]) -> (f64, Option<Counterexample>) {
        let Some(y) = self.constraints.inside(x, lo, hi) else {
            return (self.phi(x), None);
        };
        let phi = self.phi(&y);
        (phi, if phi <= 0.0 { self.confirm(&y) } else { None })
    }

    /// Cheap counterexample probes in an undecided box: its centre, and per disjunct the corner
    /// that minimises the sum of the disjunct's upper bound functions.
    fn probe(&self, lo: &[f64], hi: &[f64], rb: &RowBounds) -> (Option<Counterexample>, f64) {
        let f = lo.len();
        let fc = f + 1;
        let centre: Vec<f64> = (0..f).map(|i| 0.5 * (lo[i] + hi[i])).collect();
        let (mut best, cex) = self.try_point(&centre, lo, hi);
        if cex.is_some() {
            return (cex, best);
        }
        for d in &self.disjuncts {
            let mut dir = vec![0.0; f];
            for r in d.clone() {
                for i in 0..f {
                    dir[i] += rb.hi_fn[r * fc + i];
                }
            }
            let x: Vec<f64> = (0..f)
                .map(|i| {
                    if dir[i] > 0.0 {
                        lo[i]
                    } else if dir[i] < 0.0 {
                        hi[i]
                    } else {
                        centre[i]
                    }
                })
                .collect();
            let (phi, cex) = self.try_point(&x, lo, hi);
            best = best.min(phi);
            if cex.is_some() {
                return (cex, best);
            }
        }
        (None, best)
    }

    /// The volume phase's queue weight ([`crate::Options::priority_weight`]), for problems of
    /// at least [`crate::PRIORITY_MIN_DIMS`] free inputs.
    pub(crate) fn weight(&self, opts: &Options) -> Option<f64> {
        opts.priority_weight.filter(|_| self.free_dims() >= crate::PRIORITY_MIN_DIMS)
    }

    /// Relative volume of a box over the free dimensions.
    fn rel_volume(&self, lo: &[f64], hi: &[f64]) -> f64 {
        let mut v = 1.0;
        for i in 0..lo.len() {
            v *= (hi[i] - lo[i]) / (self.root_hi[i] - self.root_lo[i]);
        }
        v
    }
}

/// What a call of [`Search::run`] works towards.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Goal {
    /// Stop as soon as the verdict is known.
    Verdict,
    /// The verdict first, then the violation volume until the gap target (or the budget).
    Gap,
}

/// A gap-against-time sample (see [`crate::Options::checkpoints`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Checkpoint {
    /// Seconds of this property's run.
    pub seconds: f64,
    pub lower: f64,
    pub upper: f64,
    pub boxes: u64,
}

/// A branch-and-bound run that can be paused and resumed (one instance's boxes are first all
/// decided, then refined for volume). It works in two phases:
///
/// 1. **verdict**: the fastest way to a verdict known to vigil — boxes in counterexample-seeking
///    order (lowest unsafety seen at their probe points first), bounded with
///    [`crate::Options::decision_alpha_iters`] rounds of slope optimisation, probes and gradient
///    descents for counterexamples;
/// 2. **volume** (once a counterexample is found): the same partition, re-ordered by undecided
///    volume and bounded with [`crate::Options::alpha_iters`] rounds, until the gap target.
///
/// An `unsat` verdict proves the whole box safe, so it ends both phases at once. The certified
/// fractions of every box are sound whichever phase bounded it, so phase 2 keeps them all.
pub(crate) struct Search<'a> {
    p: Cow<'a, Problem>,
    opts: Options,
    rng: Xoshiro256PlusPlus,
    heap: BinaryHeap<Queued>,
    /// Boxes that cannot be split (a point, or at the limit of f64): open for good.
    stuck: Vec<Node>,
    seq: u64,
    /// Sums of certified volume (inside the input polytope); `err` bounds their accumulated
    /// rounding.
    safe_sum: f64,
    unsafe_sum: f64,
    /// With input constraints: the other sums of the polytope's volume bounds
    /// (`crate::polytope`).
    mass: Mass,
    err: f64,
    unsafe_full: f64,
    safe_boxes: u64,
    unsafe_boxes: u64,
    boxes: u64,
    rounds: u64,
    best_lower: f64,
    best_upper: f64,
    cex: Option<Counterexample>,
    /// Phase 1 (true) or 2.
    deciding: bool,
    /// Seconds spent in this search over all calls of `run`, before the current one.
    spent: f64,
    verdict_seconds: Option<f64>,
    announced: bool,
    stop: Stop,
    checkpoints: Vec<Checkpoint>,
    next_checkpoint: usize,
}

impl<'a> Search<'a> {
    /// Starts a run: the initial counterexample search and the root box's bounds.
    pub(crate) fn new(problem: Cow<'a, Problem>, opts: &Options) -> Search<'a> {
        let start = Instant::now();
        let p: &Problem = &problem;
        let f = p.free_dims();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(opts.seed);
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        // The root tightened to the input polytope (the root itself for a plain box).
        let alpha = opts.decision_alpha_iters.min(255);
        let ev = p.evaluate_child(&p.root_lo, &p.root_hi, opts, alpha, false, &mut s, &mut rb);
        let (root_lo, root_hi, inside, root) = (ev.lo, ev.hi, ev.inside, ev.outcome);
        let (p_lo, p_hi) = ev.frac;
        let vol = if p.constraints.is_empty() { 1.0 } else { p.rel_volume(&root_lo, &root_hi) };
        // A point box: its one forward pass decides everything the bounds do not.
        let mut cex = None;
        if (opts.attack_samples > 0 || f == 0) && !matches!(root, Outcome::Empty) {
            cex = p.search(
                &root_lo,
                &root_hi,
                if f == 0 { 0 } else { opts.attack_samples },
                opts.attack_starts,
                opts.pgd_steps,
                &mut rng,
            );
        }
        if matches!(root, Outcome::Unsafe) && cex.is_none() {
            let c: Vec<f64> = (0..f).map(|i| 0.5 * (root_lo[i] + root_hi[i])).collect();
            cex = p.constraints.inside(&c, &root_lo, &root_hi).and_then(|c| p.confirm(&c));
        }
        let weight = p.weight(opts);
        let mut search = Search {
            p: problem,
            opts: opts.clone(),
            rng,
            heap: BinaryHeap::new(),
            stuck: Vec::new(),
            seq: 1,
            safe_sum: 0.0,
            unsafe_sum: 0.0,
            mass: Mass::default(),
            err: 0.0,
            unsafe_full: 0.0,
            safe_boxes: 0,
            unsafe_boxes: 0,
            boxes: 1,
            rounds: 0,
            best_lower: 0.0,
            best_upper: 1.0,
            cex: None,
            deciding: true,
            spent: 0.0,
            verdict_seconds: None,
            announced: false,
            stop: Stop::QueueEmpty,
            checkpoints: Vec::new(),
            next_checkpoint: 0,
        };
        match root {
            Outcome::Empty => {}
            Outcome::Safe => {
                search.safe_sum = vol * p_lo;
                search.safe_boxes = 1;
                search.mass.add(1.0, vol, p_hi, Kind::Safe);
            }
            Outcome::Unsafe => {
                search.unsafe_sum = vol * p_lo;
                search.unsafe_full = if inside { vol } else { 0.0 };
                search.unsafe_boxes = 1;
                search.mass.add(1.0, vol, p_hi, Kind::Unsafe);
            }
            Outcome::Undecided { safe, unsafe_, split, hybrid } => {
                search.safe_sum = vol * safe;
                search.unsafe_sum = vol * unsafe_;
                search.mass.add(1.0, vol, p_hi, Kind::Open { safe, unsafe_ });
                let mut node = Node {
                    lo: root_lo,
                    hi: root_hi,
                    vol,
                    safe,
                    unsafe_,
                    split,
                    seq: 0,
                    key: 0.0,
                    alpha: alpha as u8,
                    hybrid,
                    p_hi,
                };
                node.key = if cex.is_some() { node.priority(weight) } else { 0.0 };
                if f > 0 {
                    search.heap.push(Queued(node));
                } else {
                    search.stuck.push(node);
                }
            }
        }
        search.spent = start.elapsed().as_secs_f64();
        if cex.is_some() {
            search.cex = cex;
            search.deciding = false;
            search.verdict_seconds = Some(search.spent);
        }
        search
    }

    /// The verdict so far.
    pub(crate) fn verdict(&self) -> Verdict {
        if self.cex.is_some() {
            Verdict::Sat
        } else if self.proven_safe() {
            Verdict::Unsat
        } else {
            Verdict::Unknown
        }
    }

    fn proven_safe(&self) -> bool {
        self.heap.is_empty() && self.stuck.is_empty() && self.unsafe_boxes == 0
    }

    pub(crate) fn counterexample(&self) -> Option<&Counterexample> {
        self.cex.as_ref()
    }

    /// Sound bounds on the violation so far: for a polytope, the violating fraction of its
    /// volume (`crate::polytope`).
    fn bounds(&mut self) -> (f64, f64) {
        let (lower, upper) = if self.p.constraints.is_empty() {
            (self.unsafe_sum - self.err, 1.0 - self.safe_sum + self.err)
        } else {
            self.mass.bounds(self.unsafe_sum, self.safe_sum, self.err)
        };
        let (lower, upper) = (lower.clamp(0.0, 1.0), upper.clamp(0.0, 1.0));
        self.best_lower = self.best_lower.max(lower);
        self.best_upper = self.best_upper.min(upper);
        if self.proven_safe() {
            (0.0, 0.0)
        } else {
            (self.best_lower, self.best_upper)
        }
    }

    /// Samples the bounds at every checkpoint time passed.
    fn record_checkpoints(&mut self, now: f64) {
        while self.next_checkpoint < self.opts.checkpoints.len()
            && now >= self.opts.checkpoints[self.next_checkpoint]
        {
            let (lower, upper) = self.bounds();
            self.checkpoints.push(Checkpoint { seconds: now, lower, upper, boxes: self.boxes });
            self.next_checkpoint += 1;
        }
    }

    /// Phase 1 → 2: the boxes are re-ordered by undecided volume.
    fn enter_volume_phase(&mut self) {
        self.deciding = false;
        let w = self.p.weight(&self.opts);
        let nodes: Vec<Queued> = std::mem::take(&mut self.heap)
            .into_iter()
            .map(|Queued(mut n)| {
                n.key = n.priority(w);
                Queued(n)
            })
            .collect();
        self.heap = BinaryHeap::from(nodes);
    }

    /// Runs for at most `budget` seconds towards `goal`; `on_verdict` is called once, as soon
    /// as the verdict is known (with the seconds this search has run up to then). Returns why
    /// it stopped.
    pub(crate) fn run(
        &mut self,
        goal: Goal,
        budget: f64,
        on_verdict: &mut dyn FnMut(Verdict, f64, Option<&Counterexample>),
    ) -> Stop {
        let start = Instant::now();
        let f = self.p.free_dims();
        let eps = f64::EPSILON;
        let opts = self.opts.clone();
        let stop;
        loop {
            let now = self.spent + start.elapsed().as_secs_f64();
            let (lower, upper) = self.bounds();
            self.record_checkpoints(now);
            let verdict = self.verdict();
            if verdict != Verdict::Unknown {
                if self.verdict_seconds.is_none() {
                    self.verdict_seconds = Some(now);
                }
                if !self.announced {
                    self.announced = true;
                    on_verdict(verdict, self.verdict_seconds.unwrap_or(now), self.cex.as_ref());
                }
                if self.deciding {
                    self.enter_volume_phase();
                }
            }
            if self.heap.is_empty() {
                stop = Stop::QueueEmpty;
                break;
            }
            let decided = verdict != Verdict::Unknown;
            if decided && (goal == Goal::Verdict || opts.stop_at_decision || opts.gap >= 1.0) {
                stop = Stop::Decided;
                break;
            }
            if upper - lower <= opts.gap && (decided || !opts.require_decision) {
                stop = Stop::GapReached;
                break;
            }
            if start.elapsed().as_secs_f64() >= budget {
                stop = Stop::Timeout;
                break;
            }
            if opts.max_boxes.is_some_and(|m| self.boxes >= m) {
                stop = Stop::BoxBudget;
                break;
            }
            if opts.max_queue > 0 && self.heap.len() >= opts.max_queue {
                stop = Stop::QueueLimit;
                break;
            }
            self.round(f, eps, &opts);
            if self.cex.is_some() && self.verdict_seconds.is_none() {
                self.verdict_seconds = Some(self.spent + start.elapsed().as_secs_f64());
            }
        }
        self.spent += start.elapsed().as_secs_f64();
        self.stop = stop;
        stop
    }

    /// One round: pop a batch, bisect, bound the children in parallel, push the open ones.
    fn round(&mut self, f: usize, eps: f64, opts: &Options) {
        let p: &Problem = &self.p;
        let alpha =
            if self.deciding { opts.decision_alpha_iters } else { opts.alpha_iters }.min(255);
        let mut parents = Vec::with_capacity(opts.batch);
        while parents.len() < opts.batch {
            match self.heap.pop() {
                Some(Queued(n)) => parents.push(n),
                None => break,
            }
        }
        // Candidate splits per parent: one in phase 1, up to `split_candidates` in phase 2
        // (the pair of children that certifies the most volume is kept).
        let tries = if self.deciding { 1 } else { opts.split_candidates.max(1) };
        let mut kids: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(2 * tries * parents.len());
        let mut offsets = Vec::with_capacity(parents.len() + 1);
        for n in &parents {
            offsets.push(kids.len());
            for &d in n.split.get(tries) {
                let d = d as usize;
                let mid = 0.5 * (n.lo[d] + n.hi[d]);
                let (mut a_hi, mut b_lo) = (n.hi.clone(), n.lo.clone());
                a_hi[d] = mid;
                b_lo[d] = mid;
                kids.push((n.lo.clone(), a_hi));
                kids.push((b_lo, n.hi.clone()));
            }
        }
        offsets.push(kids.len());
        let look = self.cex.is_none();
        let mut results: Vec<Evaluated> = kids
            .par_iter()
            .map_init(
                || (Scratch::default(), RowBounds::default()),
                |(s, rb), (lo, hi)| p.evaluate_child(lo, hi, opts, alpha, look, s, rb),
            )
            .collect();
        self.boxes += results.len() as u64;
        if tries > 1 {
            let certified = |e: &Evaluated| match e.outcome {
                Outcome::Safe | Outcome::Unsafe | Outcome::Empty => 1.0,
                Outcome::Undecided { safe, unsafe_, .. } => safe + unsafe_,
            };
            let mut keep_kids = Vec::with_capacity(2 * parents.len());
            let mut keep_results = Vec::with_capacity(2 * parents.len());
            let mut all: Vec<Option<((Vec<f64>, Vec<f64>), Evaluated)>> =
                kids.into_iter().zip(results).map(Some).collect();
            for w in offsets.windows(2) {
                let (a, b) = (w[0], w[1]);
                let mut best = (a, f64::NEG_INFINITY, f64::NEG_INFINITY);
                for j in (a..b).step_by(2) {
                    let (e0, e1) = (&all[j].as_ref().unwrap().1, &all[j + 1].as_ref().unwrap().1);
                    let c = certified(e0) + certified(e1);
                    let m = e0.margin + e1.margin;
                    if c > best.1 + 1e-12 || (c >= best.1 - 1e-12 && m > best.2) {
                        best = (j, c, m);
                    }
                }
                // A counterexample seen in any candidate is kept.
                let mut cex = None;
                for j in a..b {
                    if j != best.0 && j != best.0 + 1 {
                        if let Some(c) = all[j].as_mut().unwrap().1.cex.take() {
                            cex.get_or_insert(c);
                        }
                    }
                }
                for j in [best.0, best.0 + 1] {
                    let (kid, mut ev) = all[j].take().unwrap();
                    if ev.cex.is_none() {
                        ev.cex = cex.take();
                    }
                    keep_kids.push(kid);
                    keep_results.push(ev);
                }
            }
            kids = keep_kids;
            results = keep_results;
        }
        let polytope = !p.constraints.is_empty();
        for n in &parents {
            self.safe_sum -= n.vol * n.safe;
            self.unsafe_sum -= n.vol * n.unsafe_;
            self.err += 2.0 * eps * (self.safe_sum.abs() + self.unsafe_sum.abs() + 2.0 * n.vol);
            if polytope {
                let kind = Kind::Open { safe: n.safe, unsafe_: n.unsafe_ };
                self.mass.add(-1.0, n.vol, n.p_hi, kind);
                self.err += 2.0 * eps * self.mass.magnitude();
            }
        }
        drop(kids);
        for ev in results {
            if self.cex.is_none() {
                self.cex = ev.cex;
            }
            let (lo, hi, inside) = (ev.lo, ev.hi, ev.inside);
            let (p_lo, p_hi) = ev.frac;
            let vol = p.rel_volume(&lo, &hi);
            // Volume rounding: one relative error per factor.
            self.err += (2.0 * f as f64 + 4.0) * eps * vol;
            if polytope {
                let kind = match ev.outcome {
                    Outcome::Empty => None,
                    Outcome::Safe => Some(Kind::Safe),
                    Outcome::Unsafe => Some(Kind::Unsafe),
                    Outcome::Undecided { safe, unsafe_, .. } => Some(Kind::Open { safe, unsafe_ }),
                };
                if let Some(kind) = kind {
                    self.mass.add(1.0, vol, p_hi, kind);
                    self.err += 2.0 * eps * self.mass.magnitude();
                }
            }
            match ev.outcome {
                Outcome::Empty => {}
                Outcome::Safe if !inside => {
                    self.safe_sum += vol * p_lo;
                    self.safe_boxes += 1;
                }
                Outcome::Unsafe if !inside => {
                    self.unsafe_sum += vol * p_lo;
                    self.unsafe_boxes += 1;
                }
                Outcome::Safe => {
                    self.safe_sum += vol;
                    self.safe_boxes += 1;
                }
                Outcome::Unsafe => {
                    self.unsafe_sum += vol;
                    self.unsafe_full += vol;
                    self.unsafe_boxes += 1;
                }
                Outcome::Undecided { safe, unsafe_, split, hybrid } => {
                    self.safe_sum += vol * safe;
                    self.unsafe_sum += vol * unsafe_;
                    let d = split.first();
                    let mid = 0.5 * (lo[d] + hi[d]);
                    let seq = self.seq;
                    let mut node = Node {
                        lo,
                        hi,
                        vol,
                        safe,
                        unsafe_,
                        split,
                        seq,
                        key: 0.0,
                        alpha: alpha as u8,
                        hybrid,
                        p_hi,
                    };
                    node.key = if self.deciding { -ev.hint } else { node.priority(p.weight(opts)) };
                    if node.lo[d] < mid && mid < node.hi[d] {
                        self.heap.push(Queued(node));
                    } else {
                        // At the limit of f64: it stays open (and counted) for good.
                        self.stuck.push(node);
                    }
                    self.seq += 1;
                }
            }
            self.err += 2.0 * eps * (self.safe_sum.abs() + self.unsafe_sum.abs());
        }
        self.rounds += 1;
        // Every so often, descend from the most promising open boxes.
        if self.cex.is_none() && opts.pgd_steps > 0 && self.rounds.is_multiple_of(16) {
            let tops: Vec<(Vec<f64>, Vec<f64>)> =
                self.heap.iter().take(4).map(|q| (q.0.lo.clone(), q.0.hi.clone())).collect();
            for (lo, hi) in tops {
                let startp: Vec<f64> =
                    (0..f).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut self.rng)).collect();
                let (x, phi) = p.pgd(&lo, &hi, &startp, opts.pgd_steps);
                if phi <= 0.0 {
                    if let Some(c) = p.confirm(&x) {
                        self.cex = Some(c);
                        break;
                    }
                }
            }
        }
    }

    /// Ends the run.
    pub(crate) fn finish(mut self) -> (RunResult, Cow<'a, Problem>) {
        let now = self.spent;
        self.record_checkpoints(now);
        let (lower, upper) = self.bounds();
        // A run that ended on its gap target or an empty queue stays where it is: the later
        // checkpoints hold its final bounds. (A run cut short by its budget has no later ones.)
        if matches!(self.stop, Stop::GapReached | Stop::QueueEmpty) {
            while self.next_checkpoint < self.opts.checkpoints.len() {
                let at = self.opts.checkpoints[self.next_checkpoint];
                self.checkpoints.push(Checkpoint { seconds: at, lower, upper, boxes: self.boxes });
                self.next_checkpoint += 1;
            }
        }
        let proven_safe = self.proven_safe();
        debug_assert!(
            !(proven_safe && self.cex.is_some()),
            "a counterexample inside a proven-safe box"
        );
        let mut open: Vec<Node> = self.heap.into_iter().map(|q| q.0).collect();
        open.extend(self.stuck);
        let run = RunResult {
            cex: self.cex,
            lower,
            upper,
            proven_safe,
            boxes: self.boxes,
            seconds: self.spent,
            verdict_seconds: if proven_safe || self.verdict_seconds.is_some() {
                Some(self.verdict_seconds.unwrap_or(self.spent))
            } else {
                None
            },
            stop: self.stop,
            open,
            unsafe_full: self.unsafe_full,
            safe_boxes: self.safe_boxes,
            unsafe_boxes: self.unsafe_boxes,
            checkpoints: self.checkpoints,
        };
        (run, self.p)
    }
}

/// What a certificate proves about a box or a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Proven safe: no output there lies in the unsafe region.
    Safe,
    /// Proven unsafe: every output there lies in the unsafe region.
    Unsafe,
    /// Neither is proven.
    Undecided,
}

/// What the verifier proves about one box (see [`Problem::certify`]).
#[derive(Clone, Debug)]
pub struct BoxCertificate {
    /// What is proven about the whole box.
    pub decision: Decision,
    /// Lower bounds on the fractions of the box proven safe and proven unsafe.
    pub safe_fraction: f64,
    pub unsafe_fraction: f64,
    /// Sound bounds of each constraint row over the box.
    pub row_lower: Vec<f64>,
    pub row_upper: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    lo_fn: Vec<f64>,
    hi_fn: Vec<f64>,
    disjuncts: Vec<std::ops::Range<usize>>,
    linear: bool,
}

impl BoxCertificate {
    /// What the certificate proves about a point of the box (free dimensions).
    pub fn at(&self, x: &[f64]) -> Decision {
        match self.decision {
            Decision::Undecided if self.linear => {}
            whole => return whole,
        }
        let f = self.lo.len();
        let fc = f + 1;
        let t: Vec<f64> = (0..f)
            .map(|i| {
                let c = 0.5 * (self.lo[i] + self.hi[i]);
                let r = (self.hi[i] - c).max(c - self.lo[i]) * (1.0 + 4.0 * f64::EPSILON);
                if r > 0.0 {
                    (x[i] - c) / r
                } else {
                    0.0
                }
            })
            .collect();
        let eval = |fun: &[f64]| -> f64 {
            let mut v = fun[f];
            for i in 0..f {
                v += fun[i] * t[i];
            }
            v
        };
        // Only the regions the volume fractions count, with a margin for this evaluation's
        // own rounding.
        let safe = self.disjuncts.iter().all(|d| {
            d.clone()
                .any(|r| self.row_upper[r] > 0.0 && eval(&self.lo_fn[r * fc..(r + 1) * fc]) > 1e-9)
        });
        if safe {
            return Decision::Safe;
        }
        let unsafe_ = self.disjuncts.iter().any(|d| {
            d.clone().all(|r| {
                self.row_upper[r] <= 0.0 || eval(&self.hi_fn[r * fc..(r + 1) * fc]) < -1e-9
            })
        });
        if unsafe_ {
            return Decision::Unsafe;
        }
        Decision::Undecided
    }
}

impl Problem {
    /// Bounds one box (free dimensions) and returns what it proves: the building block of the
    /// branch and bound, exposed for tests and tools. Bounded as phase 1 bounds boxes (with
    /// [`Options::decision_alpha_iters`] slope rounds) when `opts.stop_at_decision` is set, as
    /// phase 2 does (with [`Options::alpha_iters`]) otherwise.
    pub fn certify(&self, lo: &[f64], hi: &[f64], opts: &Options) -> BoxCertificate {
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        let alpha =
            if opts.stop_at_decision { opts.decision_alpha_iters } else { opts.alpha_iters };
        let outcome = self.evaluate(lo, hi, opts, alpha, &mut s, &mut rb);
        let (decision, safe_fraction, unsafe_fraction) = match outcome {
            // `evaluate` does not look at the input constraints, so it never says `Empty`;
            // were it to, no input there is unsafe.
            Outcome::Safe | Outcome::Empty => (Decision::Safe, 1.0, 0.0),
            Outcome::Unsafe => (Decision::Unsafe, 0.0, 1.0),
            Outcome::Undecided { safe, unsafe_, .. } => (Decision::Undecided, safe, unsafe_),
        };
        BoxCertificate {
            decision,
            safe_fraction,
            unsafe_fraction,
            row_lower: rb.lo.clone(),
            row_upper: rb.hi.clone(),
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            lo_fn: rb.lo_fn,
            hi_fn: rb.hi_fn,
            disjuncts: self.disjuncts.clone(),
            linear: opts.method == Method::Linear,
        }
    }

    /// The root box over the free dimensions.
    pub fn root_box(&self) -> (Vec<f64>, Vec<f64>) {
        (self.root_lo.clone(), self.root_hi.clone())
    }

    /// The property's unsafety at a point of the free dimensions (f64 forward pass): `≤ 0`
    /// means unsafe.
    pub fn unsafety_at(&self, x: &[f64]) -> f64 {
        self.phi(x)
    }
}

impl Problem {
    /// The constraint rows `g_r(x) = c_r·N(x) − rhs_r` at a point of the free dimensions (f64
    /// forward pass); row `r` holds when `g_r ≤ 0`.
    pub fn rows_at_point(&self, x: &[f64]) -> Vec<f64> {
        self.rows_at(x, None)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_nn::{Activation, Init, Network};
    use vigil_spec::{BoxRegion, OutputRegion, Property};

    /// The hybrid halfspaces are certificates (`G > 0` only at safe points, `H < 0` only at
    /// unsafe ones) and their volume bounds bracket the sampled volumes.
    #[test]
    fn hybrid_halfspaces_are_sound() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let (mut seen_g, mut seen_h) = (0, 0);
        for seed in 0..60u64 {
            let inputs = 2 + (seed % 3) as usize;
            let outputs = 3;
            let net = Network::random(
                &[inputs, 10, 10, outputs],
                Activation::Relu,
                Activation::Identity,
                Init::Xavier,
                seed,
            );
            let c: Vec<f64> = (0..inputs).map(|_| 2.0 * uniform(&mut rng) - 1.0).collect();
            let w = 0.05 + 0.5 * uniform(&mut rng);
            let lo: Vec<f64> = c.iter().map(|v| v - w).collect();
            let hi: Vec<f64> = c.iter().map(|v| v + w).collect();
            let region = if seed % 2 == 0 {
                OutputRegion::argmax_is(outputs, (seed % 3) as usize).unwrap()
            } else {
                OutputRegion::argmax_in(outputs, &[0, 1]).unwrap()
            };
            let prop = Property::new("p", BoxRegion::new(lo.clone(), hi.clone()).unwrap(), region);
            let p = Problem::new(&net, &prop).unwrap();
            let (mut s, mut rb) = (Scratch::default(), RowBounds::default());
            p.bound_box(&lo, &hi, Method::Linear, 0, &mut s, &mut rb);
            let hs = p.halfspaces(inputs, &rb);
            let (ctr, rad) = crate::bounds::cube(&lo, &hi);
            let n = 4000;
            let (mut in_g, mut in_h) = (0, 0);
            for _ in 0..n {
                let x: Vec<f64> =
                    (0..inputs).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
                let at = |fun: &[f64]| {
                    fun[inputs]
                        + (0..inputs).map(|i| fun[i] * (x[i] - ctr[i]) / rad[i]).sum::<f64>()
                };
                let unsafe_here = p.phi(&x) <= 0.0;
                if hs.g.as_deref().is_some_and(|g| at(g) > 0.0) {
                    assert!(!unsafe_here, "seed {seed}: G > 0 at an unsafe point");
                    in_g += 1;
                }
                if hs.h.as_deref().is_some_and(|h| at(h) < 0.0) {
                    assert!(unsafe_here, "seed {seed}: H < 0 at a safe point");
                    in_h += 1;
                }
            }
            let [s_lo, s_hi, u_lo, u_hi] = hs.vols;
            let (fg, fh) = (in_g as f64 / n as f64, in_h as f64 / n as f64);
            // 5 standard errors of a proportion at n = 4000 is below 0.04.
            assert!(
                s_lo <= fg + 0.04 && fg <= s_hi + 0.04,
                "seed {seed}: {fg} vs [{s_lo}, {s_hi}]"
            );
            assert!(
                u_lo <= fh + 0.04 && fh <= u_hi + 0.04,
                "seed {seed}: {fh} vs [{u_lo}, {u_hi}]"
            );
            seen_g += usize::from(in_g > 0 && in_g < n);
            seen_h += usize::from(in_h > 0 && in_h < n);
        }
        assert!(seen_g > 5 && seen_h > 5, "too few partial halfspaces: {seen_g}, {seen_h}");
    }
}
