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
use crate::problem::Problem;
use crate::volume::frac_negative;
use crate::{Options, Split};
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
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
    pub split: usize,
    pub seq: u64,
    /// Queue key: undecided volume, or (VNN-COMP mode) minus the lowest unsafety seen at the
    /// box's probe points, so that the search heads for counterexamples.
    pub key: f64,
}

impl Node {
    fn priority(&self) -> f64 {
        self.vol * (1.0 - self.safe - self.unsafe_).max(0.0)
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
    Safe,
    Unsafe,
    Undecided { safe: f64, unsafe_: f64, split: usize },
}

pub(crate) struct Evaluated {
    pub outcome: Outcome,
    /// A confirmed counterexample found while looking at this box.
    pub cex: Option<Counterexample>,
    /// Lowest unsafety seen at the probe points.
    pub hint: f64,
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
    pub stop: &'static str,
    /// Leaves still undecided, with their volumes; for the probabilistic estimate.
    pub open: Vec<Node>,
    /// Volume of the leaves proven entirely unsafe.
    pub unsafe_full: f64,
    pub safe_boxes: u64,
    pub unsafe_boxes: u64,
}

impl Problem {
    /// Bounds one box and classifies it.
    pub(crate) fn evaluate(
        &self,
        lo: &[f64],
        hi: &[f64],
        opts: &Options,
        s: &mut Scratch,
        rb: &mut RowBounds,
    ) -> Outcome {
        let alpha =
            if opts.stop_at_decision { opts.decision_alpha_iters } else { opts.alpha_iters };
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
            let mut neg = vec![0.0; f];
            let mut sum_safe = 0.0;
            for d in &self.disjuncts {
                // Safe for this disjunct where some row's lower function is > 0.
                let mut best: f64 = 0.0;
                for r in d.clone() {
                    if rb.hi[r] <= 0.0 {
                        continue; // this row holds everywhere: it can't make the box safe
                    }
                    let lf = &rb.lo_fn[r * fc..(r + 1) * fc];
                    for i in 0..f {
                        neg[i] = -lf[i];
                    }
                    best = best.max(frac_negative(&neg, -lf[f]));
                }
                sum_safe += best;
                // Unsafe for this disjunct where every row's upper function is ≤ 0.
                let mut miss = 0.0;
                for r in d.clone() {
                    if rb.hi[r] <= 0.0 {
                        continue;
                    }
                    let hf = &rb.hi_fn[r * fc..(r + 1) * fc];
                    miss += 1.0 - frac_negative(&hf[..f], hf[f]);
                    if miss >= 1.0 {
                        break;
                    }
                }
                unsafe_frac = f64::max(unsafe_frac, 1.0 - miss);
            }
            // Safe needs every disjunct refuted: Bonferroni.
            safe_frac = (sum_safe - (self.disjuncts.len() as f64 - 1.0)).max(0.0);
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
        Outcome::Undecided { safe: safe_frac, unsafe_: unsafe_frac, split }
    }

    /// The dimension to bisect next.
    fn choose_split(&self, lo: &[f64], hi: &[f64], opts: &Options, rb: &RowBounds) -> usize {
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
            best.0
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
        let mut best = (0, f64::NEG_INFINITY);
        for (i, &sc) in score.iter().enumerate() {
            if hi[i] > lo[i] && sc > best.1 {
                best = (i, sc);
            }
        }
        best.0
    }

    /// Bounds a child box and looks for a counterexample at a few cheap points.
    fn evaluate_child(
        &self,
        lo: &[f64],
        hi: &[f64],
        opts: &Options,
        look: bool,
        s: &mut Scratch,
        rb: &mut RowBounds,
    ) -> Evaluated {
        let outcome = self.evaluate(lo, hi, opts, s, rb);
        let mut cex = None;
        let mut hint = f64::INFINITY;
        if look {
            match outcome {
                Outcome::Safe => {}
                Outcome::Unsafe => {
                    let c: Vec<f64> = (0..lo.len()).map(|i| 0.5 * (lo[i] + hi[i])).collect();
                    cex = self.confirm(&c);
                }
                Outcome::Undecided { .. } => {
                    (cex, hint) = self.probe(lo, hi, rb);
                }
            }
        }
        Evaluated { outcome, cex, hint }
    }

    /// Cheap counterexample probes in an undecided box: its centre, and per disjunct the corner
    /// that minimises the sum of the disjunct's upper bound functions.
    fn probe(&self, lo: &[f64], hi: &[f64], rb: &RowBounds) -> (Option<Counterexample>, f64) {
        let f = lo.len();
        let fc = f + 1;
        let centre: Vec<f64> = (0..f).map(|i| 0.5 * (lo[i] + hi[i])).collect();
        let mut best = self.phi(&centre);
        if best <= 0.0 {
            if let Some(c) = self.confirm(&centre) {
                return (Some(c), best);
            }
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
            let phi = self.phi(&x);
            best = best.min(phi);
            if phi <= 0.0 {
                if let Some(c) = self.confirm(&x) {
                    return (Some(c), best);
                }
            }
        }
        (None, best)
    }

    /// Relative volume of a box over the free dimensions.
    fn rel_volume(&self, lo: &[f64], hi: &[f64]) -> f64 {
        let mut v = 1.0;
        for i in 0..lo.len() {
            v *= (hi[i] - lo[i]) / (self.root_hi[i] - self.root_lo[i]);
        }
        v
    }

    /// The branch-and-bound loop.
    pub(crate) fn run(&self, opts: &Options) -> RunResult {
        let start = Instant::now();
        let f = self.free_dims();
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(opts.seed);
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        let mut boxes = 1u64;
        let (root_lo, root_hi) = (self.root_lo.clone(), self.root_hi.clone());

        // A point box: its one forward pass decides everything the bounds do not.
        let mut cex = None;
        if opts.attack_samples > 0 || f == 0 {
            cex = self.search(
                &root_lo,
                &root_hi,
                if f == 0 { 0 } else { opts.attack_samples },
                opts.attack_starts,
                opts.pgd_steps,
                &mut rng,
            );
        }
        let root = self.evaluate(&root_lo, &root_hi, opts, &mut s, &mut rb);
        let mut heap = BinaryHeap::new();
        // Boxes that cannot be split (a point, or at the limit of f64): open for good.
        let mut stuck: Vec<Node> = Vec::new();
        let mut seq = 0u64;
        // Sums of certified volume; `err` bounds their accumulated rounding.
        let (mut safe_sum, mut unsafe_sum, mut err) = (0.0f64, 0.0f64, 0.0f64);
        let mut unsafe_full = 0.0f64;
        let (mut safe_boxes, mut unsafe_boxes) = (0u64, 0u64);
        let eps = f64::EPSILON;
        match root {
            Outcome::Safe => {
                safe_sum = 1.0;
                safe_boxes = 1;
            }
            Outcome::Unsafe => {
                unsafe_sum = 1.0;
                unsafe_full = 1.0;
                unsafe_boxes = 1;
                if cex.is_none() {
                    let c: Vec<f64> = (0..f).map(|i| 0.5 * (root_lo[i] + root_hi[i])).collect();
                    cex = self.confirm(&c);
                }
            }
            Outcome::Undecided { safe, unsafe_, split } => {
                safe_sum = safe;
                unsafe_sum = unsafe_;
                let mut node = Node {
                    lo: root_lo.clone(),
                    hi: root_hi.clone(),
                    vol: 1.0,
                    safe,
                    unsafe_,
                    split,
                    seq,
                    key: 0.0,
                };
                node.key = if opts.stop_at_decision { 0.0 } else { node.priority() };
                if f > 0 {
                    heap.push(Queued(node));
                } else {
                    stuck.push(node);
                }
            }
        }
        seq += 1;
        let (mut best_lower, mut best_upper) = (0.0f64, 1.0f64);
        let mut stop = "queue empty";
        let mut rounds = 0u64;
        loop {
            let lower = (unsafe_sum - err).clamp(0.0, 1.0);
            let upper = (1.0 - safe_sum + err).clamp(0.0, 1.0);
            best_lower = best_lower.max(lower);
            best_upper = best_upper.min(upper);
            if heap.is_empty() {
                break;
            }
            let decided = cex.is_some();
            if decided && opts.stop_at_decision {
                stop = "decided";
                break;
            }
            if best_upper - best_lower <= opts.gap && (decided || !opts.require_decision) {
                stop = "gap reached";
                break;
            }
            if start.elapsed().as_secs_f64() >= opts.timeout {
                stop = "timeout";
                break;
            }
            if opts.max_boxes.is_some_and(|m| boxes >= m) {
                stop = "box budget";
                break;
            }
            if opts.max_queue > 0 && heap.len() >= opts.max_queue {
                stop = "queue limit";
                break;
            }
            // One round: pop, bisect, bound the children in parallel.
            let mut parents = Vec::with_capacity(opts.batch);
            while parents.len() < opts.batch {
                match heap.pop() {
                    Some(Queued(n)) => parents.push(n),
                    None => break,
                }
            }
            let mut kids: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(2 * parents.len());
            for p in &parents {
                let d = p.split;
                let mid = 0.5 * (p.lo[d] + p.hi[d]);
                let (mut a_hi, mut b_lo) = (p.hi.clone(), p.lo.clone());
                a_hi[d] = mid;
                b_lo[d] = mid;
                kids.push((p.lo.clone(), a_hi));
                kids.push((b_lo, p.hi.clone()));
            }
            let look = cex.is_none();
            let results: Vec<Evaluated> = kids
                .par_iter()
                .map_init(
                    || (Scratch::default(), RowBounds::default()),
                    |(s, rb), (lo, hi)| self.evaluate_child(lo, hi, opts, look, s, rb),
                )
                .collect();
            boxes += results.len() as u64;
            for p in &parents {
                safe_sum -= p.vol * p.safe;
                unsafe_sum -= p.vol * p.unsafe_;
                err += 2.0 * eps * (safe_sum.abs() + unsafe_sum.abs() + 2.0 * p.vol);
            }
            for ((lo, hi), ev) in kids.into_iter().zip(results) {
                if cex.is_none() {
                    cex = ev.cex;
                }
                let vol = self.rel_volume(&lo, &hi);
                // Volume rounding: one relative error per factor.
                err += (2.0 * f as f64 + 4.0) * eps * vol;
                match ev.outcome {
                    Outcome::Safe => {
                        safe_sum += vol;
                        safe_boxes += 1;
                    }
                    Outcome::Unsafe => {
                        unsafe_sum += vol;
                        unsafe_full += vol;
                        unsafe_boxes += 1;
                    }
                    Outcome::Undecided { safe, unsafe_, split } => {
                        safe_sum += vol * safe;
                        unsafe_sum += vol * unsafe_;
                        // A box too small to split further stays open for good.
                        let mid = 0.5 * (lo[split] + hi[split]);
                        let mut node = Node { lo, hi, vol, safe, unsafe_, split, seq, key: 0.0 };
                        node.key = if opts.stop_at_decision { -ev.hint } else { node.priority() };
                        if node.lo[split] < mid && mid < node.hi[split] {
                            heap.push(Queued(node));
                        } else {
                            // At the limit of f64: it stays open (and counted) for good.
                            stuck.push(node);
                        }
                        seq += 1;
                    }
                }
                err += 2.0 * eps * (safe_sum.abs() + unsafe_sum.abs());
            }
            rounds += 1;
            // Every so often, descend from the most promising open boxes.
            if cex.is_none() && opts.pgd_steps > 0 && rounds.is_multiple_of(16) {
                let tops: Vec<&Queued> = heap.iter().take(4).collect();
                for q in tops {
                    let n = &q.0;
                    let startp: Vec<f64> =
                        (0..f).map(|i| n.lo[i] + (n.hi[i] - n.lo[i]) * uniform(&mut rng)).collect();
                    let (p, phi) = self.pgd(&n.lo, &n.hi, &startp, opts.pgd_steps);
                    if phi <= 0.0 {
                        if let Some(c) = self.confirm(&p) {
                            cex = Some(c);
                            break;
                        }
                    }
                }
            }
        }
        let lower = best_lower;
        let upper = best_upper;
        let proven_safe = heap.is_empty() && stuck.is_empty() && unsafe_boxes == 0;
        debug_assert!(!(proven_safe && cex.is_some()), "a counterexample inside a proven-safe box");
        let (lower, upper) = if proven_safe { (0.0, 0.0) } else { (lower, upper) };
        let mut open: Vec<Node> = heap.into_iter().map(|q| q.0).collect();
        open.extend(stuck);
        RunResult {
            cex,
            lower,
            upper,
            proven_safe,
            boxes,
            seconds: start.elapsed().as_secs_f64(),
            stop,
            open,
            unsafe_full,
            safe_boxes,
            unsafe_boxes,
        }
    }
}

/// What the verifier proves about one box (see [`Problem::certify`]).
#[derive(Clone, Debug)]
pub struct BoxCertificate {
    /// `Some(false)`: the whole box is proven safe; `Some(true)`: proven unsafe; `None`: neither.
    pub decided: Option<bool>,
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
    /// What the certificate says about a point of the box (free dimensions): `Some(false)` if
    /// it proves the point safe, `Some(true)` if it proves it unsafe, `None` otherwise.
    pub fn at(&self, x: &[f64]) -> Option<bool> {
        match self.decided {
            Some(v) => return Some(v),
            None if !self.linear => return None,
            None => {}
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
            return Some(false);
        }
        let unsafe_ = self.disjuncts.iter().any(|d| {
            d.clone().all(|r| {
                self.row_upper[r] <= 0.0 || eval(&self.hi_fn[r * fc..(r + 1) * fc]) < -1e-9
            })
        });
        if unsafe_ {
            return Some(true);
        }
        None
    }
}

impl Problem {
    /// Bounds one box (free dimensions) and returns what it proves: the building block of the
    /// branch and bound, exposed for tests and tools.
    pub fn certify(&self, lo: &[f64], hi: &[f64], opts: &Options) -> BoxCertificate {
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        let outcome = self.evaluate(lo, hi, opts, &mut s, &mut rb);
        let (decided, safe_fraction, unsafe_fraction) = match outcome {
            Outcome::Safe => (Some(false), 1.0, 0.0),
            Outcome::Unsafe => (Some(true), 0.0, 1.0),
            Outcome::Undecided { safe, unsafe_, .. } => (None, safe, unsafe_),
        };
        BoxCertificate {
            decided,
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
