//! Sound lower bounds on the fraction of a box where a linear function is negative.
//!
//! A box that bound propagation cannot decide as a whole still comes with linear functions
//! that bound each constraint row on the whole box. Where the lower function of some row is
//! positive, the input is proven safe; where the upper functions of every row of a disjunct
//! are ≤ 0, it is proven unsafe. The volume of `{t ∈ [−1, 1]^f : a·t + c < 0}` is the CDF of a
//! weighted sum of uniforms, which has the closed form
//! `P(Σ βᵢuᵢ ≤ s) = (k! Πβᵢ)⁻¹ Σ_{S ⊆ [k]} (−1)^{|S|} (s − Σ_{i∈S} βᵢ)₊^k` (uᵢ uniform on
//! [0, 1], βᵢ > 0). It cancels badly when the βᵢ differ a lot, so coefficients much smaller
//! than the largest are dropped *conservatively* (their whole range is charged against `s`),
//! the formula's rounding error is bounded and subtracted, and when that bound is still too
//! large the smallest remaining coefficient is dropped as well, down to one dimension (where
//! the formula is exact). Every step only lowers the result, so it stays a lower bound.

use crate::rounding::{ABS, REL};

/// Coefficients below `DROP · max` are charged at their full range instead of integrated.
const DROP: f64 = 0.02;
/// Accept the closed form only when its rounding-error bound is below this.
const MAX_ERR: f64 = 1e-7;
/// At most this many coefficients are integrated (the closed form sums over up to 2^k
/// subsets); smaller ones beyond are charged at their full range, like those below `DROP`.
/// The navigation policies' 13 inputs and ACAS Xu's 5 are below it; in 23 dimensions the sum
/// took up to seconds a box.
const MAX_DIMS: usize = 14;

/// Lower bound on the fraction of `t ∈ [−1, 1]^f` with `a·t + c < 0`.
pub(crate) fn frac_negative(a: &[f64], c: f64) -> f64 {
    // t = 2u − 1: a·t + c < 0  ⇔  Σ 2aᵢ uᵢ < Σ aᵢ − c.
    let mut beta: Vec<f64> = Vec::with_capacity(a.len());
    let mut s = -c;
    let mut mag = c.abs();
    for &ai in a {
        s += ai;
        mag += ai.abs();
        // A negative coefficient is mirrored: βu = β − β(1 − u).
        if ai < 0.0 {
            s -= 2.0 * ai;
        }
        if ai != 0.0 {
            beta.push(2.0 * ai.abs());
        }
    }
    // Rounding in s, charged against us.
    s -= 4.0 * f64::EPSILON * (mag * (a.len() as f64 + 2.0)) + 1e-300;
    if beta.is_empty() {
        // Constant function: negative everywhere or nowhere (strictly).
        return if s > 0.0 { 1.0 } else { 0.0 };
    }
    beta.sort_by(|x, y| y.total_cmp(x));
    let top = beta[0];
    while let Some(&last) = beta.last() {
        if last < DROP * top || beta.len() > MAX_DIMS {
            s -= last;
            beta.pop();
        } else {
            break;
        }
    }
    loop {
        if s <= 0.0 {
            return 0.0;
        }
        let total: f64 = beta.iter().sum();
        if s >= total * (1.0 + 4.0 * f64::EPSILON * beta.len() as f64) {
            return 1.0;
        }
        let k = beta.len();
        let (lower, err) = if 2.0 * s <= total {
            let (v, e) = cdf(&beta, s);
            (v - e, e)
        } else {
            // Symmetry: P(Σβu ≤ s) = 1 − P(Σβu < total − s).
            let (v, e) = cdf(&beta, total - s);
            (1.0 - (v + e), e)
        };
        if (lower.is_finite() && err <= MAX_ERR) || k == 1 {
            return if lower.is_finite() { lower.clamp(0.0, 1.0) } else { 0.0 };
        }
        // Too ill-conditioned: drop the smallest coefficient at its full range and retry.
        let last = beta.pop().expect("k > 1");
        s -= last;
    }
}

/// `x^k` by squaring, inline (`powi` is a library call here). For the error bound of `cdf` it
/// counts as the same `k` roundings.
#[inline]
fn pow(x: f64, k: i32) -> f64 {
    let (mut base, mut e, mut acc) = (x, k as u32, 1.0);
    while e > 0 {
        if e & 1 == 1 {
            acc *= base;
        }
        base *= base;
        e >>= 1;
    }
    acc
}

/// `P(Σ βᵢuᵢ ≤ s)` for βᵢ > 0 sorted descending, 0 < s, with a bound on its rounding error.
fn cdf(beta: &[f64], s: f64) -> (f64, f64) {
    let k = beta.len();
    if k == 1 {
        let v = (s / beta[0]).clamp(0.0, 1.0);
        return (v, 2.0 * f64::EPSILON);
    }
    // Normalise by the largest coefficient for range; fold k! Πβ into the terms.
    let scale = beta[0];
    let b: Vec<f64> = beta.iter().map(|v| v / scale).collect();
    let s = s / scale;
    let mut denom = 1.0;
    for (i, v) in b.iter().enumerate() {
        denom *= v * (i + 1) as f64;
    }
    let kf = k as f64;
    let terms = 2f64.powi(k as i32);
    // The error bound below is at least this one (`abs_sum` starts with the empty subset's
    // `s^k`, and the expression is monotone in it): when it already exceeds what `frac_negative`
    // accepts, the sum over up to 2^k subsets is not worth computing (in 23 dimensions it took
    // seconds, and was then thrown away). The result is the same, bit for bit.
    let floor = error_bound(kf, terms, pow(s, k as i32), denom);
    if floor > MAX_ERR {
        return (f64::NAN, floor);
    }
    let mut sum = 0.0;
    let mut abs_sum = 0.0;
    // Depth-first over subsets; b is sorted descending, so once s − b_S ≤ 0 every superset
    // through later (smaller) elements may still be positive: prune only on the running sum.
    #[allow(clippy::too_many_arguments)]
    fn rec(
        b: &[f64],
        start: usize,
        rem: f64,
        sign: f64,
        k: i32,
        sum: &mut f64,
        abs_sum: &mut f64,
        mag: f64,
    ) {
        // Term for the current subset.
        let t = pow(rem, k);
        *sum += sign * t;
        *abs_sum += pow(mag, k);
        for i in start..b.len() {
            let r = rem - b[i];
            if r > 0.0 {
                rec(b, i + 1, r, -sign, k, sum, abs_sum, mag + b[i]);
            }
        }
    }
    rec(&b, 0, s, 1.0, k as i32, &mut sum, &mut abs_sum, s);
    let v = sum / denom;
    (v, error_bound(kf, terms, abs_sum, denom))
}

/// The rounding-error bound of `cdf`'s sum: each term's argument carries at most (k + 1)
/// roundings relative to s + b_S; the k-th power multiplies that by k; the sum adds one
/// rounding per term; the scaling a few more.
#[inline]
fn error_bound(kf: f64, terms: f64, abs_sum: f64, denom: f64) -> f64 {
    (4.0 * (kf + 2.0) * (kf + 2.0) + 2.0 * terms) * f64::EPSILON * abs_sum / denom
        + 8.0 * f64::EPSILON
}

/// Bounds of the linear function `fun = (a, c)` (`a·t + c`) over the t-cube, rounded outward.
fn range(fun: &[f64]) -> (f64, f64) {
    let f = fun.len() - 1;
    let l1: f64 = fun[..f].iter().map(|v| v.abs()).sum();
    let c = fun[f];
    let e = REL * (l1 + c.abs()) + ABS;
    (c - l1 - e, c + l1 + e)
}

/// `d = a − b` into `out`, and a bound on the rounding of its coefficients (summed).
fn difference(a: &[f64], b: &[f64], out: &mut Vec<f64>) -> f64 {
    out.clear();
    let mut mag = 0.0;
    for (x, y) in a.iter().zip(b) {
        out.push(x - y);
        mag += x.abs() + y.abs();
    }
    REL * mag + ABS
}

/// A linear function below `min(a, b)` on the whole t-cube (`a`, `b`: `f + 1` numbers each,
/// constant last), written into `out`. With `d = a − b ∈ [dl, du]` on the cube,
/// `min(a, b) = b + min(d, 0)` and the concave `min(d, 0)` lies above its chord
/// `k (d − du)`, `k = −dl / (du − dl)`; rounding is charged to the constant (any `k` above the
/// exact one, up to 1, keeps the chord below).
pub(crate) fn min_lower(a: &[f64], b: &[f64], out: &mut Vec<f64>) {
    let (dl, du) = difference_range(a, b);
    out.clear();
    if dl >= 0.0 {
        out.extend_from_slice(b); // a ≥ b everywhere
        return;
    }
    if du <= 0.0 {
        out.extend_from_slice(a);
        return;
    }
    let k = (-dl / (du - dl) * (1.0 + 4.0 * f64::EPSILON)).min(1.0);
    let mag = mix(a, b, k, k * du.abs(), out);
    let n = a.len();
    out[n - 1] -= k * du + REL * mag + ABS;
}

/// A linear function above `max(a, b)` on the whole t-cube, written into `out`: with
/// `d = a − b ∈ [dl, du]`, `max(a, b) = b + max(d, 0)` and the convex `max(d, 0)` lies below
/// its chord `k (d − dl)`, `k = du / (du − dl)` (rounded up, at most 1).
pub(crate) fn max_upper(a: &[f64], b: &[f64], out: &mut Vec<f64>) {
    let (dl, du) = difference_range(a, b);
    out.clear();
    if dl >= 0.0 {
        out.extend_from_slice(a); // a ≥ b everywhere
        return;
    }
    if du <= 0.0 {
        out.extend_from_slice(b);
        return;
    }
    let k = (du / (du - dl) * (1.0 + 4.0 * f64::EPSILON)).min(1.0);
    let mag = mix(a, b, k, k * dl.abs(), out);
    let n = a.len();
    out[n - 1] += -k * dl + REL * mag + ABS;
}

/// The range on the t-cube of `a − b`, widened by the rounding of the difference.
fn difference_range(a: &[f64], b: &[f64]) -> (f64, f64) {
    let mut d = Vec::with_capacity(a.len());
    let e = difference(a, b, &mut d);
    let (dl, du) = range(&d);
    (dl - e, du + e)
}

/// Appends `(1 − k)·b + k·a` to `out`; returns `mag` plus the magnitudes its rounding scales
/// with.
fn mix(a: &[f64], b: &[f64], k: f64, mut mag: f64, out: &mut Vec<f64>) -> f64 {
    for (x, y) in a.iter().zip(b) {
        out.push((1.0 - k) * y + k * x);
        mag += x.abs() + y.abs();
    }
    mag
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Monte-Carlo reference with a fixed low-discrepancy-ish sequence.
    fn mc(a: &[f64], c: f64, n: usize) -> f64 {
        let mut state = 0x9E3779B97F4A7C15u64;
        let mut hits = 0usize;
        for _ in 0..n {
            let mut v = c;
            for &ai in a {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                v += ai * (2.0 * u - 1.0);
            }
            if v < 0.0 {
                hits += 1;
            }
        }
        hits as f64 / n as f64
    }

    #[test]
    fn one_dimension_is_exact() {
        // t < 0.5 on [-1, 1]: 75%.
        assert!((frac_negative(&[1.0], -0.5) - 0.75).abs() < 1e-12);
        assert!((frac_negative(&[-2.0], 1.0) - 0.25).abs() < 1e-12);
        assert_eq!(frac_negative(&[0.0], 0.0), 0.0, "0 < 0 nowhere");
        assert_eq!(frac_negative(&[0.0], -1e-9), 1.0);
    }

    #[test]
    fn two_dimensions_match_geometry() {
        // t0 + t1 < 0: half the square.
        assert!((frac_negative(&[1.0, 1.0], 0.0) - 0.5).abs() < 1e-9);
        // t0 + t1 < -1: the triangle of legs 1 in a square of area 4: 1/8.
        assert!((frac_negative(&[1.0, 1.0], 1.0) - 0.125).abs() < 1e-9);
        assert!((frac_negative(&[1.0, 1.0], -1.0) - 0.875).abs() < 1e-9);
    }

    #[test]
    fn is_a_lower_bound_against_sampling() {
        let cases: &[(&[f64], f64)] = &[
            (&[0.3, -1.0, 0.7, 0.2, 0.05], 0.1),
            (&[1.0, 1.0, 1.0, 1.0, 1.0], 1.5),
            (&[1.0, 1e-3, 0.5, -0.5, 2.0], -0.7),
            (&[1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3, 0.2, 0.1, 1.0, 1.0, 1.0], 0.4),
            (&[5.0, -4.0, 3.0], 2.0),
        ];
        for (a, c) in cases {
            let lb = frac_negative(a, *c);
            let truth = mc(a, *c, 400_000);
            // MC error at 4e5 samples is < 0.003 with overwhelming probability.
            assert!(lb <= truth + 0.004, "{a:?} {c}: bound {lb} > sampled {truth}");
            // Usefulness, not soundness: in many dimensions the closed form is ill-conditioned
            // and small coefficients are charged whole, so the bound is looser there.
            let slack = if a.len() > 6 { 0.2 } else { 0.1 };
            assert!(lb >= truth - slack, "{a:?} {c}: bound {lb} far below sampled {truth}");
        }
    }

    #[test]
    fn min_lower_and_max_upper_bound_the_min_and_max() {
        let mut state = 0x1234_5678_9ABC_DEF1u64;
        let mut u = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut lo, mut hi) = (Vec::new(), Vec::new());
        for case in 0..2000 {
            let f = 1 + case % 6;
            let a: Vec<f64> = (0..=f).map(|_| 4.0 * u() - 2.0).collect();
            let b: Vec<f64> = (0..=f).map(|_| 4.0 * u() - 2.0).collect();
            min_lower(&a, &b, &mut lo);
            max_upper(&a, &b, &mut hi);
            for q in 0..40 {
                // Interior points, and corners (where the chords touch).
                let t: Vec<f64> = (0..f)
                    .map(|_| if q % 4 == 0 { u().round() * 2.0 - 1.0 } else { 2.0 * u() - 1.0 })
                    .collect();
                let ev = |fun: &[f64]| fun[f] + (0..f).map(|i| fun[i] * t[i]).sum::<f64>();
                let (va, vb) = (ev(&a), ev(&b));
                assert!(
                    ev(&lo) <= va.min(vb) + 1e-12,
                    "case {case}: {} > min({va}, {vb})",
                    ev(&lo)
                );
                assert!(
                    ev(&hi) >= va.max(vb) - 1e-12,
                    "case {case}: {} < max({va}, {vb})",
                    ev(&hi)
                );
            }
        }
    }
}
