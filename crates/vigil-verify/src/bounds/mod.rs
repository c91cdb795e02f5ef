//! Sound bounds of the constraint rows over one input box.
//!
//! Three layers of bounds, cheapest first, one file each:
//! 1. **Interval arithmetic** (centre/radius form) through every layer (`interval`).
//! 2. **Forward symbolic intervals** (ReluVal/Neurify) for the hidden units, whose
//!    concretisations, intersected with (1), are the pre-activation bounds (`symbolic`).
//! 3. **Back-substitution** (CROWN/DeepPoly) of the constraint rows through the network, with
//!    optimisable lower ReLU slopes (α-CROWN; Tanh/Sigmoid lines are fixed), giving per row a lower and an upper linear
//!    function of the input valid on the whole box (`backsub`).
//!
//! How each activation is relaxed (ReLU, Tanh, Sigmoid) lives in `relax`. Coordinates: a box
//! `[lo, hi]` is written `x = ctr + rad ∘ t` with `t ∈ [−1, 1]^f`, and all linear functions are
//! over `t`. Every rounded step adds a bound on its own error (`crate::rounding`); ReLU chords
//! are shifted up by `REL · u` so that rounding in the slope cannot push them below the ReLU,
//! and the Tanh/Sigmoid lines likewise carry margins for libm's error and their own rounding.

mod backsub;
#[cfg(test)]
mod cut_tests;
mod interval;
mod relax;
mod symbolic;

pub(crate) use relax::Squash;

use crate::problem::Problem;
use crate::rounding::ABS;

/// How to bound a box.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// Interval arithmetic only (ProVe's bounds).
    Interval,
    /// Symbolic intervals for hidden units plus back-substitution of the constraint rows.
    Linear,
}

/// Per-box bounds of the constraint rows.
#[derive(Clone, Debug, Default)]
pub(crate) struct RowBounds {
    /// Concrete bounds of each row over the box.
    pub lo: Vec<f64>,
    pub hi: Vec<f64>,
    /// Per row, `f + 1` numbers: coefficients over `t` then the constant, with
    /// `g_r(ctr + rad∘t) ≥ lo_fn·(t, 1)` on the whole box (rounding error already subtracted).
    pub lo_fn: Vec<f64>,
    /// Likewise `g_r ≤ hi_fn·(t, 1)`.
    pub hi_fn: Vec<f64>,
}

/// Reusable buffers for bounding boxes (one per thread): what the passes share, and each
/// pass's own.
#[derive(Default)]
pub(crate) struct Scratch {
    /// The box as a t-cube.
    ctr: Vec<f64>,
    rad: Vec<f64>,
    /// Final pre-activation bounds of each hidden layer.
    pub(crate) pre_lo: Vec<Vec<f64>>,
    pub(crate) pre_hi: Vec<Vec<f64>>,
    intervals: interval::Intervals,
    symbolic: symbolic::Symbolic,
    backsub: backsub::Backsub,
    pub(crate) cover: crate::cover::CoverScratch,
    /// Optimise slopes for each row's value at the box centre (the mean of its linear bound
    /// over the box, a volume objective) instead of its minimum.
    pub(crate) centre: bool,
    /// For a box straddling the input polytope: bounds on each first-layer pre-activation over
    /// the box cut by the polytope (`first_layer_cut`); empty otherwise.
    cut_lo: Vec<f64>,
    cut_hi: Vec<f64>,
    cut_w: Vec<f64>,
    breaks: Vec<(f64, f64)>,
}

/// Centre and radius of the t-cube of the box `[lo, hi]`, as every bound uses them (the radius
/// rounded outward, so that the cube covers the box).
pub(crate) fn cube(lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (mut ctr, mut rad) = (Vec::new(), Vec::new());
    cube_into(lo, hi, &mut ctr, &mut rad);
    (ctr, rad)
}

fn cube_into(lo: &[f64], hi: &[f64], ctr: &mut Vec<f64>, rad: &mut Vec<f64>) {
    ctr.clear();
    rad.clear();
    for i in 0..lo.len() {
        let c = 0.5 * (lo[i] + hi[i]);
        ctr.push(c);
        rad.push((hi[i] - c).max(c - lo[i]) * (1.0 + 4.0 * f64::EPSILON) + ABS);
    }
}

impl Problem {
    /// Hidden layers (all but the constraint layer).
    #[inline]
    pub(crate) fn hidden(&self) -> usize {
        self.layers.len() - 1
    }

    /// Bounds the rows over the box `[lo, hi]` (free dimensions). `alpha_iters` rounds of
    /// slope optimisation are run for rows that the first pass leaves undecided.
    pub(crate) fn bound_box(
        &self,
        lo: &[f64],
        hi: &[f64],
        method: Method,
        alpha_iters: usize,
        s: &mut Scratch,
        out: &mut RowBounds,
    ) {
        let f = lo.len();
        cube_into(lo, hi, &mut s.ctr, &mut s.rad);
        self.first_layer_cut(lo, hi, s);
        self.interval_pass(s);
        let k_hidden = self.hidden();
        let m = self.rows();
        out.lo.clear();
        out.hi.clear();
        out.lo_fn.clear();
        out.hi_fn.clear();
        let iv = &s.intervals;
        if method == Method::Interval {
            for k in 0..k_hidden {
                let (c, r) = (&iv.c[k], &iv.r[k]);
                s.pre_lo[k].clear();
                s.pre_hi[k].clear();
                for j in 0..c.len() {
                    let (l, h) = cut_bounds(&s.cut_lo, &s.cut_hi, k, j, c[j] - r[j], c[j] + r[j]);
                    s.pre_lo[k].push(l);
                    s.pre_hi[k].push(h);
                }
            }
            let (c, r) = (&iv.c[k_hidden], &iv.r[k_hidden]);
            for j in 0..m {
                let (l, h) = (c[j] - r[j], c[j] + r[j]);
                out.lo.push(l);
                out.hi.push(h);
                out.lo_fn.extend(std::iter::repeat_n(0.0, f));
                out.lo_fn.push(l);
                out.hi_fn.extend(std::iter::repeat_n(0.0, f));
                out.hi_fn.push(h);
            }
            return;
        }
        self.symbolic_pass(s, true);
        self.backsub(s, out, alpha_iters);
        // Intersect with interval bounds of the rows (cheap, occasionally tighter).
        let (c, r) = (&s.intervals.c[k_hidden], &s.intervals.r[k_hidden]);
        for j in 0..m {
            out.lo[j] = out.lo[j].max(c[j] - r[j]);
            out.hi[j] = out.hi[j].min(c[j] + r[j]);
        }
    }
}

/// The bounds `[l, u]` of unit `j` of hidden layer `k` intersected with the polytope's cut
/// `[cut_lo, cut_hi]` (only the first layer has one; none when they are empty), kept
/// non-empty.
#[inline]
fn cut_bounds(cut_lo: &[f64], cut_hi: &[f64], k: usize, j: usize, l: f64, u: f64) -> (f64, f64) {
    if k > 0 || cut_lo.is_empty() {
        return (l, u);
    }
    let l = l.max(cut_lo[j]);
    (l, u.min(cut_hi[j]).max(l))
}

impl Problem {
    /// For a box `[lo, hi]` that straddles the input polytope's border, bounds on every
    /// first-layer pre-activation `w·x + c` over the box cut by the polytope
    /// ([`crate::polytope::Constraints::max_linear`], for `w` and `−w`), into `s.cut_lo` and
    /// `s.cut_hi`; they are left empty for a plain box or one inside the polytope (where the
    /// box's own bounds are exact). Every bound computed from them holds on the box cut by the
    /// polytope only — what the search needs for a box that straddles it (`crate::polytope`). A
    /// unit parallel to a constraint row, such as a folded shield's mask unit
    /// `relu((a·x − b)/w)`, is then seen to be inactive on the polytope.
    fn first_layer_cut(&self, lo: &[f64], hi: &[f64], s: &mut Scratch) {
        s.cut_lo.clear();
        s.cut_hi.clear();
        if self.hidden() == 0
            || self.constraints.is_empty()
            || self.constraints.place(lo, hi) != crate::polytope::Place::Straddles
        {
            return;
        }
        let l0 = &self.layers[0];
        for i in 0..l0.rows {
            let w = l0.row(i);
            let c = l0.b[i];
            // The f64 layer's own error against the network (as the interval pass charges it).
            let ew: f64 = l0
                .err_row(i)
                .iter()
                .zip(lo.iter().zip(hi))
                .map(|(e, (l, h))| e * l.abs().max(h.abs()))
                .sum();
            let err = crate::rounding::REL * (ew + l0.err_b[i] + 2.0 * c.abs()) + ABS;
            let up = self.constraints.max_linear(w, lo, hi, &mut s.breaks);
            s.cut_w.clear();
            s.cut_w.extend(w.iter().map(|v| -v));
            let down = self.constraints.max_linear(&s.cut_w, lo, hi, &mut s.breaks);
            s.cut_hi.push(c + up + err);
            s.cut_lo.push(c - down - err);
        }
    }
}

/// `c = a·b` for an `m × k` matrix `a` and a `k × n` matrix `b`, each read with its (row,
/// column) strides, into the row-major `m × n` matrix `c`, as one small GEMM (beta = 0: every
/// entry of `c` is overwritten, so it needs no zeroing). The rounding bounds of the callers
/// hold for any order of summation.
fn gemm(
    (m, k, n): (usize, usize, usize),
    a: &[f64],
    (a_row, a_col): (usize, usize),
    b: &[f64],
    (b_row, b_col): (usize, usize),
    c: &mut [f64],
) {
    if m == 0 || k == 0 || n == 0 {
        c[..m * n].fill(0.0);
        return;
    }
    let last = |rows: usize, cols: usize, rs: usize, cs: usize| (rows - 1) * rs + (cols - 1) * cs;
    assert!(last(m, k, a_row, a_col) < a.len(), "gemm: `a` too short");
    assert!(last(k, n, b_row, b_col) < b.len(), "gemm: `b` too short");
    assert!(m * n <= c.len(), "gemm: `c` too short");
    // SAFETY: the asserts above keep every element read from `a` and `b` and written to `c`
    // inside its slice; `c` is exclusively borrowed and does not alias `a` or `b`.
    unsafe {
        matrixmultiply::dgemm(
            m,
            k,
            n,
            1.0,
            a.as_ptr(),
            a_row as isize,
            a_col as isize,
            b.as_ptr(),
            b_row as isize,
            b_col as isize,
            0.0,
            c.as_mut_ptr(),
            n as isize,
            1,
        );
    }
}

/// `Σ g(aᵢ)·bᵢ` with four independent accumulators (so that the reduction vectorises).
#[inline(always)]
fn dot_with(a: &[f64], b: &[f64], g: impl Fn(f64) -> f64) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += g(x[l]) * y[l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        sum += g(*x) * y;
    }
    sum
}

/// `Σ aᵢ·bᵢ` over the shorter length.
#[inline]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    dot_with(&a[..n], &b[..n], |x| x)
}

/// `Σ |aᵢ|·bᵢ`.
#[inline]
fn dot_abs(a: &[f64], b: &[f64]) -> f64 {
    dot_with(a, b, f64::abs)
}

/// `Σ min(aᵢ, 0)·bᵢ`.
#[inline]
fn dot_neg(a: &[f64], b: &[f64]) -> f64 {
    dot_with(a, b, |x| x.min(0.0))
}
