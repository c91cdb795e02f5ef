//! Refuting a disjunct with several rows at once.
//!
//! A disjunct of the unsafe region is refuted on a box when at every point *some* row is
//! positive. Checking one row at a time (`lo_r > 0` for a single `r`) misses boxes that
//! straddle the border between two rows' regions — exactly where ACAS Xu's arg-max properties
//! are hard. With the rows' linear lower functions `l_r(t) ≤ g_r` on the t-cube, the disjunct is
//! refuted if `min_t max_r l_r(t) > 0`, and by the minimax theorem (a bilinear function over two
//! compact convex sets) that equals `max_{λ ∈ simplex} min_t Σ_r λ_r l_r(t)`. Any λ gives a
//! sound certificate, since `max_r g_r ≥ max_r l_r ≥ Σ λ_r l_r`; the search for a good λ only
//! decides how often it succeeds. The minimum over the cube of `a·t + c` is `c − Σ|a_i|`.

use crate::rounding::REL;

/// Work buffers (one per thread).
#[derive(Default)]
pub(crate) struct CoverScratch {
    lam: Vec<f64>,
    best: Vec<f64>,
    s: Vec<f64>,
    grad: Vec<f64>,
    /// The combined function's coefficients over t at the best λ (for the split choice).
    pub combined: Vec<f64>,
}

/// `min_t Σ λ_r l_r(t)` (no rounding margin), with the combined coefficients left in `s`.
fn value(fns: &[&[f64]], lam: &[f64], f: usize, s: &mut Vec<f64>) -> f64 {
    s.clear();
    s.resize(f, 0.0);
    let mut c = 0.0;
    for (l, &w) in fns.iter().zip(lam) {
        if w == 0.0 {
            continue;
        }
        for i in 0..f {
            s[i] += w * l[i];
        }
        c += w * l[f];
    }
    c - s.iter().map(|v| v.abs()).sum::<f64>()
}

/// Whether the rows whose lower functions are `fns` (each `f + 1` numbers over t, constant
/// last) are together positive on the whole t-cube. On failure `cs.combined` holds the
/// coefficients of the best combination found.
pub(crate) fn refutes(fns: &[&[f64]], f: usize, cs: &mut CoverScratch) -> bool {
    let k = fns.len();
    if k == 0 {
        return false;
    }
    cs.lam.clear();
    cs.lam.resize(k, 0.0);
    cs.best.clear();
    cs.best.resize(k, 0.0);
    let mut best_v = f64::NEG_INFINITY;
    // Single rows and the exact optimum over every pair: on a segment λ = (1−μ, μ) the value
    // is concave piecewise linear in μ with kinks where a combined coefficient changes sign,
    // so its maximum is at an end or a kink.
    for a in 0..k {
        for b in a..k {
            let mut cands = [0.0f64; 16];
            let mut nc = 0;
            cands[nc] = 0.0;
            nc += 1;
            if b != a {
                cands[nc] = 1.0;
                nc += 1;
                for i in 0..f {
                    let (x, y) = (fns[a][i], fns[b][i]);
                    // (1−μ)x + μy = 0.
                    if (x > 0.0) != (y > 0.0) && x != y && nc < cands.len() {
                        let mu = x / (x - y);
                        if mu > 0.0 && mu < 1.0 {
                            cands[nc] = mu;
                            nc += 1;
                        }
                    }
                }
            }
            for &mu in &cands[..nc] {
                cs.lam.iter_mut().for_each(|v| *v = 0.0);
                cs.lam[a] += 1.0 - mu;
                cs.lam[b] += mu;
                let v = value(fns, &cs.lam, f, &mut cs.s);
                if v > best_v {
                    best_v = v;
                    cs.best.copy_from_slice(&cs.lam);
                }
            }
        }
    }
    // More rows: exponentiated-gradient ascent from the best pair (mixed with the centre so
    // that every row can enter).
    if k > 2 && best_v <= 0.0 {
        for (l, b) in cs.lam.iter_mut().zip(&cs.best) {
            *l = 0.8 * b + 0.2 / k as f64;
        }
        let scale: f64 =
            fns.iter().map(|l| l.iter().map(|v| v.abs()).sum::<f64>()).fold(0.0, f64::max);
        if scale > 0.0 {
            let mut eta = 2.0 / scale;
            for _ in 0..40 {
                let v = value(fns, &cs.lam, f, &mut cs.s);
                if v > best_v {
                    best_v = v;
                    cs.best.copy_from_slice(&cs.lam);
                    if v > 0.0 {
                        break;
                    }
                }
                // Supergradient: c_r − Σ_i sign(s_i) a_ri.
                cs.grad.clear();
                for l in fns {
                    let mut g = l[f];
                    for i in 0..f {
                        g -= cs.s[i].signum() * l[i];
                    }
                    cs.grad.push(g);
                }
                let gmax = cs.grad.iter().fold(f64::NEG_INFINITY, |m, &g| m.max(g));
                let mut sum = 0.0;
                for (l, &g) in cs.lam.iter_mut().zip(&cs.grad) {
                    *l *= (eta * (g - gmax)).exp();
                    sum += *l;
                }
                // NaN or zero: the weights collapsed, keep the best found.
                if sum.is_nan() || sum <= 0.0 {
                    break;
                }
                cs.lam.iter_mut().for_each(|l| *l /= sum);
                eta *= 0.93;
            }
        }
    }
    // Sound check of the best λ: recompute, and charge the rounding of this evaluation
    // (a few ulps of the magnitudes summed) against it.
    let v = value(fns, &cs.best, f, &mut cs.s);
    let mut mag = 0.0;
    for (l, &w) in fns.iter().zip(&cs.best) {
        mag += w * l.iter().map(|v| v.abs()).sum::<f64>();
    }
    cs.combined.clear();
    cs.combined.extend_from_slice(&cs.s);
    v - REL * mag - 1e-300 > 0.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn two_rows_covering_the_cube_together_refute() {
        // l1 = t + 0.5 (positive for t > −0.5), l2 = −t + 0.5 (positive for t < 0.5): neither
        // alone, both together (λ = ½: value 0.5).
        let (a, b) = ([1.0, 0.5], [-1.0, 0.5]);
        let mut cs = CoverScratch::default();
        assert!(refutes(&[&a, &b], 1, &mut cs));
    }

    #[test]
    fn a_gap_between_the_rows_is_not_refuted() {
        // l1 > 0 for t > 0.2, l2 > 0 for t < −0.2: the strip |t| ≤ 0.2 is uncovered.
        let (a, b) = ([1.0, -0.2], [-1.0, -0.2]);
        let mut cs = CoverScratch::default();
        assert!(!refutes(&[&a, &b], 1, &mut cs));
    }

    #[test]
    fn three_rows_meeting_at_a_point() {
        // In 2-D, three half-planes around the origin whose union is the plane minus nothing
        // near the origin: l_k = u_k·t + 0.1 with u_k at 120° apart. λ = ⅓ each gives 0.1.
        let dirs = [(1.0, 0.0), (-0.5, 0.866_025_403_784_438_6), (-0.5, -0.866_025_403_784_438_6)];
        let rows: Vec<[f64; 3]> = dirs.iter().map(|&(x, y)| [x, y, 0.1]).collect();
        let refs: Vec<&[f64]> = rows.iter().map(|r| &r[..]).collect();
        let mut cs = CoverScratch::default();
        assert!(refutes(&refs, 2, &mut cs));
        // Without the offset the origin is uncovered (every row is 0 there).
        let rows: Vec<[f64; 3]> = dirs.iter().map(|&(x, y)| [x, y, 0.0]).collect();
        let refs: Vec<&[f64]> = rows.iter().map(|r| &r[..]).collect();
        assert!(!refutes(&refs, 2, &mut cs));
    }
}
