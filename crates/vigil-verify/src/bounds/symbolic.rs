//! Layer 2: forward symbolic intervals (ReluVal/Neurify) through the hidden layers.
//!
//! Every hidden unit gets a lower and an upper linear function of the input, carried as a
//! centre function `M` and a radius function `D` (`L = M − D`, `U = M + D`, so an affine layer
//! costs two products: `W·M` and `|W|·D`). Their concretisations, intersected with the interval
//! bounds, are the pre-activation bounds of every hidden unit; units still unstable are
//! tightened by back-substituting them (DeepPoly-style).

use super::{dot, gemm, relax, Scratch};
use crate::problem::Problem;
use crate::rounding::{ABS, REL};
use vigil_nn::Activation;

/// Buffers of the symbolic pass (functions coefficient-major, `(f + 1) × width`).
#[derive(Default)]
pub(crate) struct Symbolic {
    m: Vec<f64>,
    d: Vec<f64>,
    next_m: Vec<f64>,
    next_d: Vec<f64>,
    /// Per input unit of the current layer: `Σ_c |M| + |D|`, for its rounding bound.
    mag: Vec<f64>,
    /// Per unit: the ranges `[l_lo, l_hi, u_lo, u_hi]` of its lower and upper functions.
    ranges: Vec<[f64; 4]>,
    /// The rows back-substituted to tighten unstable units, and their results.
    sel: Vec<(usize, f64)>,
    fns: Vec<f64>,
    lows: Vec<f64>,
}

impl Problem {
    /// Forward symbolic intervals through the hidden layers; fills `pre_lo`/`pre_hi`.
    pub(super) fn symbolic_pass(&self, s: &mut Scratch, tighten: bool) {
        let f = s.ctr.len();
        let fc = f + 1;
        let k_hidden = self.hidden();
        // Layer 0 is exact: z = W0 (ctr + rad∘t) + b0.
        let l0 = &self.layers[0];
        let n0 = l0.rows;
        let sy = &mut s.symbolic;
        sy.m.clear();
        sy.m.resize(fc * n0, 0.0);
        sy.d.clear();
        sy.d.resize(fc * n0, 0.0);
        for i in 0..n0 {
            let w = l0.row(i);
            for c in 0..f {
                sy.m[c * n0 + i] = w[c] * s.rad[c];
            }
            sy.m[f * n0 + i] = s.intervals.c[0][i];
            // The interval pass's centre is the same sum; its error bound is errv.
            sy.d[f * n0 + i] = REL * s.intervals.errv[0][i] + ABS;
        }
        let mut width = n0;
        for k in 0..k_hidden {
            let layer = &self.layers[k];
            if k > 0 {
                self.symbolic_affine(&mut s.symbolic, k, fc, width);
                width = layer.rows;
            }
            // Concretise, intersect with intervals.
            let n = width;
            let sy = &mut s.symbolic;
            sy.ranges.clear();
            {
                let (pl, ph) = (&mut s.pre_lo[k], &mut s.pre_hi[k]);
                pl.clear();
                ph.clear();
                let (ic, ir) = (&s.intervals.c[k], &s.intervals.r[k]);
                let cut = |k: usize, i: usize, l: f64, u: f64| {
                    super::cut_bounds(&s.cut_lo, &s.cut_hi, k, i, l, u)
                };
                for i in 0..n {
                    let (mut la, mut ua) = (0.0, 0.0);
                    for c in 0..f {
                        let mv = sy.m[c * n + i];
                        let dv = sy.d[c * n + i];
                        la += (mv - dv).abs();
                        ua += (mv + dv).abs();
                    }
                    let lc = sy.m[f * n + i] - sy.d[f * n + i];
                    let uc = sy.m[f * n + i] + sy.d[f * n + i];
                    let e = REL * (lc.abs() + la + uc.abs() + ua) + ABS;
                    // L's range [l_lo, l_hi], U's range [u_lo, u_hi].
                    let r = [lc - la - e, lc + la + e, uc - ua - e, uc + ua + e];
                    let l = r[0].max(ic[i] - ir[i]);
                    let u = r[3].min(ic[i] + ir[i]);
                    let (l, u) = cut(k, i, l, u.max(l));
                    pl.push(l);
                    ph.push(u);
                    sy.ranges.push(r);
                }
            }
            let squash = relax::Squash::of(layer.activation);
            if layer.activation != Activation::Relu && squash.is_none() {
                continue;
            }
            if tighten && k > 0 {
                self.tighten_unstable(s, k, n);
            }
            // Relaxation of h = act(z) for the next layer's functions. A Tanh/Sigmoid unit's
            // lines have slopes ≥ 0, so `lower(L(t)) ≤ lower(z) ≤ h ≤ upper(z) ≤ upper(U(t))`.
            let sy = &mut s.symbolic;
            for i in 0..n {
                let (l, u) = (s.pre_lo[k][i], s.pre_hi[k][i]);
                let [l_scale, l_shift, u_scale, u_shift] = match squash {
                    Some(kind) => {
                        let unit = relax::squash_unit(kind, l, u);
                        [unit.lower_slope, unit.lower_shift, unit.upper_slope, unit.upper_shift]
                    }
                    None => {
                        let u_centre = sy.m[f * n + i] + sy.d[f * n + i];
                        relax::relu_symbolic(l, u, sy.ranges[i], u_centre)
                    }
                };
                // The products below scale the coefficients' rounding error by the larger scale
                // (at most 1 for a ReLU, so its bound keeps its bits).
                let scale = l_scale.max(u_scale).max(1.0);
                let mut mg = 0.0;
                for c in 0..fc {
                    let mv = sy.m[c * n + i];
                    let dv = sy.d[c * n + i];
                    let lf = l_scale * (mv - dv);
                    let uf = u_scale * (mv + dv);
                    sy.m[c * n + i] = 0.5 * (lf + uf);
                    sy.d[c * n + i] = 0.5 * (uf - lf);
                    mg += mv.abs() + dv.abs();
                }
                sy.m[f * n + i] += 0.5 * (l_shift + u_shift);
                // `l_shift` is 0 for a ReLU, so its term leaves the ReLU bound's bits as they were.
                sy.d[f * n + i] += 0.5 * (u_shift - l_shift)
                    + REL * (4.0 * mg * scale + u_shift.abs() + l_shift.abs())
                    + ABS;
            }
        }
    }

    /// Affine layer `k > 0` on the symbolic functions: `M' = W·M (+ b)`, `D' = |W|·D`, widened
    /// by their rounding error.
    fn symbolic_affine(&self, sy: &mut Symbolic, k: usize, fc: usize, width: usize) {
        let layer = &self.layers[k];
        let f = fc - 1;
        let n = layer.rows;
        let p = layer.cols;
        debug_assert_eq!(p, width);
        sy.mag.clear();
        sy.mag.resize(p, 0.0);
        for c in 0..fc {
            for j in 0..p {
                sy.mag[j] += sy.m[c * p + j].abs() + sy.d[c * p + j].abs();
            }
        }
        // Every entry is written below: no zeroing (it showed as 8% memset).
        sy.next_m.resize(fc * n, 0.0);
        sy.next_d.resize(fc * n, 0.0);
        // next_m = m · Wᵀ and next_d = d · |W|ᵀ ((f + 1) × p times p × n; W is n × p
        // row-major, read transposed).
        gemm((fc, p, n), &sy.m, (p, 1), &layer.w, (1, p), &mut sy.next_m);
        gemm((fc, p, n), &sy.d, (p, 1), &layer.abs_w, (1, p), &mut sy.next_d);
        for i in 0..n {
            sy.next_m[f * n + i] += layer.b[i];
            let e = dot(layer.err_row(i), &sy.mag) + layer.err_b[i];
            sy.next_d[f * n + i] += REL * e + ABS;
        }
        std::mem::swap(&mut sy.m, &mut sy.next_m);
        std::mem::swap(&mut sy.d, &mut sy.next_d);
    }

    /// Back-substitution for the units of layer `k` (width `n`) still unstable: for a ReLU
    /// those whose bounds straddle 0, for a Tanh or Sigmoid every unit whose range is not a
    /// point (the tightness of both of its lines depends on both bounds).
    fn tighten_unstable(&self, s: &mut Scratch, k: usize, n: usize) {
        let mut sel = std::mem::take(&mut s.symbolic.sel);
        sel.clear();
        let relu = self.layers[k].activation == Activation::Relu;
        for i in 0..n {
            let (l, u) = (s.pre_lo[k][i], s.pre_hi[k][i]);
            if (relu && l < 0.0 && u > 0.0) || (!relu && l < u) {
                sel.push((i, 1.0));
                sel.push((i, -1.0));
            }
        }
        if !sel.is_empty() {
            let mut fns = std::mem::take(&mut s.symbolic.fns);
            let mut lows = std::mem::take(&mut s.symbolic.lows);
            self.backsub_rows(s, k, &sel, false, &mut fns, &mut lows, None);
            for (q, &(i, sign)) in sel.iter().enumerate() {
                if sign > 0.0 {
                    s.pre_lo[k][i] = s.pre_lo[k][i].max(lows[q]);
                } else {
                    s.pre_hi[k][i] = s.pre_hi[k][i].min(-lows[q]);
                }
            }
            for i in 0..n {
                if s.pre_hi[k][i] < s.pre_lo[k][i] {
                    s.pre_hi[k][i] = s.pre_lo[k][i];
                }
            }
            s.symbolic.fns = fns;
            s.symbolic.lows = lows;
        }
        s.symbolic.sel = sel;
    }
}
