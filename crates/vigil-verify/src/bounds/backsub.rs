//! Layer 3: back-substitution (CROWN/DeepPoly) of the constraint rows through the network.
//!
//! It uses the pre-activation bounds of the symbolic pass for the ReLU relaxations, with
//! per-row lower slopes that can be optimised by projected gradient (α-CROWN), and the fixed
//! lines of `relax::squash_unit` for Tanh and Sigmoid units (α-CROWN's optimisation is not
//! applied to them: their lines stay CROWN's default), and yields, per
//! row, a lower and an upper *linear* function of the input valid on the whole box: their
//! minimum/maximum are the row's concrete bounds, and the functions themselves certify parts
//! of a box (see `crate::volume`).

use super::{dot, dot_abs, dot_neg, gemm, relax, RowBounds, Scratch};
use crate::problem::Problem;
use crate::rounding::{ABS, REL};
use vigil_nn::Activation;

/// Buffers of back-substitution and slope optimisation.
#[derive(Default)]
pub(crate) struct Backsub {
    /// The rows being substituted (`rr × width`), their constants and rounding errors.
    lam: Vec<f64>,
    lam_next: Vec<f64>,
    cst: Vec<f64>,
    err: Vec<f64>,
    /// The spec rows as `(row, sign)` pairs.
    sel: Vec<(usize, f64)>,
    /// Per unit of the layer being crossed: its ReLU relaxation and `max|z|`.
    up_s: Vec<f64>,
    up_t: Vec<f64>,
    lo_a: Vec<f64>,
    zmax: Vec<f64>,
    unst: Vec<f64>,
    /// Per Tanh/Sigmoid unit: the lower line's shift (its slope is in `lo_a`).
    lo_t: Vec<f64>,
    /// Per hidden layer, per row and unit: the lower ReLU slope.
    alpha: Vec<Vec<f64>>,
    /// Slope gradients (all layers, concatenated) and the corner they are taken at.
    grad_h: Vec<f64>,
    grad_pt: Vec<f64>,
    /// The best bounds over the optimisation rounds, and the current round's.
    best_lo: Vec<f64>,
    best_fn: Vec<f64>,
    cur_fn: Vec<f64>,
    cur_lo: Vec<f64>,
}

impl Backsub {
    #[inline]
    fn grad_h_at(&self, k: usize, idx: usize) -> f64 {
        let offset: usize = self.alpha[..k].iter().map(Vec::len).sum();
        self.grad_h[offset + idx]
    }
}

impl Problem {
    /// Back-substitution of the `2m` rows (lower bounds of `g` and of `−g`), with optional
    /// slope optimisation.
    pub(super) fn backsub(&self, s: &mut Scratch, out: &mut RowBounds, alpha_iters: usize) {
        let m = self.rows();
        let f = s.ctr.len();
        let fc = f + 1;
        let k_hidden = self.hidden();
        let rr = 2 * m;
        // Default slopes: CROWN's adaptive choice.
        s.backsub.alpha.resize(k_hidden, Vec::new());
        for k in 0..k_hidden {
            let n = self.layers[k].rows;
            let a = &mut s.backsub.alpha[k];
            a.clear();
            a.resize(rr * n, 0.0);
            for j in 0..n {
                let v = relax::adaptive_slope(s.pre_lo[k][j], s.pre_hi[k][j]);
                for r in 0..rr {
                    a[r * n + j] = v;
                }
            }
        }
        let mut best_lo = std::mem::take(&mut s.backsub.best_lo);
        let mut best_fn = std::mem::take(&mut s.backsub.best_fn);
        let mut cur = std::mem::take(&mut s.backsub.cur_fn);
        let mut cur_lo = std::mem::take(&mut s.backsub.cur_lo);
        best_lo.clear();
        best_lo.resize(rr, f64::NEG_INFINITY);
        best_fn.clear();
        best_fn.resize(rr * fc, 0.0);
        cur.resize(rr * fc, 0.0);
        cur_lo.resize(rr, 0.0);
        let mut lr = 0.5;
        for it in 0..=alpha_iters {
            let need_grad = it < alpha_iters;
            self.backsub_once(s, &mut cur, &mut cur_lo, need_grad);
            let mut undecided = false;
            for r in 0..rr {
                let better = if s.centre {
                    it == 0 || cur[r * fc + f] > best_fn[r * fc + f]
                } else {
                    cur_lo[r] > best_lo[r]
                };
                if better {
                    best_lo[r] = cur_lo[r];
                    best_fn[r * fc..(r + 1) * fc].copy_from_slice(&cur[r * fc..(r + 1) * fc]);
                }
                if best_lo[r] <= 0.0 {
                    undecided = true;
                }
            }
            if !need_grad || !undecided {
                break;
            }
            // Projected gradient ascent on the slopes of every row.
            let b = &mut s.backsub;
            for k in 0..k_hidden {
                let n = self.layers[k].rows;
                for idx in 0..rr * n {
                    let g = b.grad_h_at(k, idx);
                    if g != 0.0 {
                        let a = &mut b.alpha[k][idx];
                        *a = (*a + lr * g.signum()).clamp(0.0, 1.0);
                    }
                }
            }
            lr *= 0.7;
        }
        out.lo.resize(m, 0.0);
        out.hi.resize(m, 0.0);
        out.lo_fn.resize(m * fc, 0.0);
        out.hi_fn.resize(m * fc, 0.0);
        for r in 0..m {
            out.lo[r] = best_lo[r];
            out.lo_fn[r * fc..(r + 1) * fc].copy_from_slice(&best_fn[r * fc..(r + 1) * fc]);
            // Row m + r bounds −g_r from below.
            out.hi[r] = -best_lo[m + r];
            for c in 0..=f {
                out.hi_fn[r * fc + c] = -best_fn[(m + r) * fc + c];
            }
        }
        s.backsub.best_lo = best_lo;
        s.backsub.best_fn = best_fn;
        s.backsub.cur_fn = cur;
        s.backsub.cur_lo = cur_lo;
    }

    /// One back-substitution pass for the spec rows with the current slopes. Writes each
    /// row's linear lower bound (over t, error subtracted) into `fns` and its minimum into
    /// `lows`. With `grad`, also leaves in `grad_h` the derivative of each row's bound with
    /// respect to its slopes.
    fn backsub_once(&self, s: &mut Scratch, fns: &mut Vec<f64>, lows: &mut Vec<f64>, grad: bool) {
        let m = self.rows();
        let k_hidden = self.hidden();
        let mut sel = std::mem::take(&mut s.backsub.sel);
        sel.clear();
        sel.extend((0..m).map(|r| (r, 1.0)));
        sel.extend((0..m).map(|r| (r, -1.0)));
        let mut relaxed = Vec::new();
        self.backsub_rows(s, k_hidden, &sel, true, fns, lows, grad.then_some(&mut relaxed));
        s.backsub.sel = sel;
        if grad {
            self.slope_gradients(s, fns, &relaxed);
        }
    }

    /// Back-substitutes the rows `sign · z_top[i]` for `(i, sign)` in `sel` through layers
    /// `top − 1, …, 0`, with the ReLU relaxations given by `pre_lo/pre_hi` and lower slopes from
    /// `alpha` (`use_alpha`) or CROWN's adaptive choice. Writes per row the linear lower bound
    /// over t (`f + 1` numbers, rounding error subtracted) into `fns` and its minimum into
    /// `lows`. With `relaxed`, records per hidden layer (last first) the coefficient each unit
    /// with a lower slope was multiplied by, for the slope gradients.
    #[allow(clippy::too_many_arguments)]
    pub(super) fn backsub_rows(
        &self,
        s: &mut Scratch,
        top: usize,
        sel: &[(usize, f64)],
        use_alpha: bool,
        fns: &mut Vec<f64>,
        lows: &mut Vec<f64>,
        mut relaxed: Option<&mut Vec<Vec<f64>>>,
    ) {
        let f = s.ctr.len();
        let rr = sel.len();
        let head = &self.layers[top];
        let mut width = head.cols;
        let errv = &s.intervals.errv;
        let b = &mut s.backsub;
        b.lam.clear();
        b.lam.resize(rr * width, 0.0);
        b.cst.clear();
        b.err.clear();
        for (r, &(i, sign)) in sel.iter().enumerate() {
            for (d, v) in b.lam[r * width..(r + 1) * width].iter_mut().zip(head.row(i)) {
                *d = sign * v;
            }
            b.cst.push(sign * head.b[i]);
            b.err.push(REL * errv[top][i] + ABS);
        }
        for k in (0..top).rev() {
            let layer = &self.layers[k];
            let n = layer.rows;
            debug_assert_eq!(n, width);
            if layer.activation == Activation::Relu {
                // Per unit: upper line (slope, shift), adaptive lower slope, |z| bound, and
                // whether it is unstable; then a branch-free pass over the rows.
                let (pl, ph) = (&s.pre_lo[k], &s.pre_hi[k]);
                b.up_s.clear();
                b.up_t.clear();
                b.lo_a.clear();
                b.zmax.clear();
                b.unst.clear();
                for j in 0..n {
                    let (l, u) = (pl[j], ph[j]);
                    let unit = relax::relu_unit(l, u);
                    b.up_s.push(unit.upper_slope);
                    b.up_t.push(unit.upper_shift);
                    b.lo_a.push(unit.lower_slope);
                    b.zmax.push(l.abs().max(u.abs()));
                    b.unst.push(unit.unstable);
                }
                let mut mu_rec = if relaxed.is_some() { vec![0.0; rr * n] } else { Vec::new() };
                for r in 0..rr {
                    let lam = &mut b.lam[r * n..(r + 1) * n];
                    let lo_a: &[f64] =
                        if use_alpha { &b.alpha[k][r * n..(r + 1) * n] } else { &b.lo_a };
                    if relaxed.is_some() {
                        for j in 0..n {
                            if lam[j] > 0.0 {
                                mu_rec[r * n + j] = lam[j] * b.unst[j];
                            }
                        }
                    }
                    // Reductions with independent accumulators (they vectorise); then the
                    // element-wise update.
                    let e = dot_abs(lam, &b.zmax);
                    let c = dot_neg(lam, &b.up_t);
                    for ((lj, &a), &us) in lam.iter_mut().zip(lo_a).zip(&b.up_s) {
                        let mu = *lj;
                        *lj = mu * if mu > 0.0 { a } else { us };
                    }
                    b.cst[r] += c;
                    b.err[r] += REL * (2.0 * e) + ABS;
                }
                if let Some(rec) = relaxed.as_deref_mut() {
                    rec.push(mu_rec);
                }
            } else if let Some(kind) = relax::Squash::of(layer.activation) {
                // Tanh/Sigmoid: fixed lower and upper lines per unit (no slope to optimise, so
                // nothing is recorded for the gradients). `zmax` holds a bound on the size of
                // each unit's terms, `slope·|z| + |shift|`, for their rounding error.
                let (pl, ph) = (&s.pre_lo[k], &s.pre_hi[k]);
                b.up_s.clear();
                b.up_t.clear();
                b.lo_a.clear();
                b.lo_t.clear();
                b.zmax.clear();
                for j in 0..n {
                    let unit = relax::squash_unit(kind, pl[j], ph[j]);
                    b.lo_a.push(unit.lower_slope);
                    b.lo_t.push(unit.lower_shift);
                    b.up_s.push(unit.upper_slope);
                    b.up_t.push(unit.upper_shift);
                    let z = pl[j].abs().max(ph[j].abs());
                    let slope = unit.lower_slope.max(unit.upper_slope);
                    // A zero slope contributes nothing, even for an unbounded z.
                    let zs = if slope == 0.0 { 0.0 } else { slope * z };
                    b.zmax.push(zs + unit.lower_shift.abs().max(unit.upper_shift.abs()));
                }
                for r in 0..rr {
                    let lam = &mut b.lam[r * n..(r + 1) * n];
                    let e = dot_abs(lam, &b.zmax);
                    // λ·h ≥ λ·(lower line) for λ > 0, λ·(upper line) for λ < 0.
                    let mut c = 0.0;
                    for j in 0..n {
                        let mu = lam[j];
                        if mu > 0.0 {
                            c += mu * b.lo_t[j];
                            lam[j] = mu * b.lo_a[j];
                        } else {
                            c += mu * b.up_t[j];
                            lam[j] = mu * b.up_s[j];
                        }
                    }
                    b.cst[r] += c;
                    b.err[r] += REL * (2.0 * e) + ABS;
                }
                if let Some(rec) = relaxed.as_deref_mut() {
                    rec.push(Vec::new());
                }
            } else if let Some(rec) = relaxed.as_deref_mut() {
                rec.push(Vec::new());
            }
            // Affine: const += Λ·b, Λ ← Λ W.
            let p = layer.cols;
            // gemm overwrites every entry: no zeroing needed.
            b.lam_next.resize(rr * p, 0.0);
            // Λ_next = Λ·W (rr × n times n × p).
            gemm((rr, n, p), &b.lam, (n, 1), &layer.w, (p, 1), &mut b.lam_next);
            for r in 0..rr {
                let lam = &b.lam[r * n..(r + 1) * n];
                let cb = dot(lam, &layer.b);
                let e = dot_abs(lam, &errv[k]);
                b.cst[r] += cb;
                b.err[r] += REL * (e + b.cst[r].abs()) + ABS;
            }
            std::mem::swap(&mut b.lam, &mut b.lam_next);
            width = p;
        }
        // Over t: a = Λ∘rad, c = const + Λ·ctr.
        let fc = f + 1;
        fns.clear();
        fns.resize(rr * fc, 0.0);
        lows.clear();
        for r in 0..rr {
            let lam = &b.lam[r * f..(r + 1) * f];
            let mut c = b.cst[r];
            let mut e = b.err[r];
            let mut l1 = 0.0;
            for i in 0..f {
                let a = lam[i] * s.rad[i];
                fns[r * fc + i] = a;
                l1 += a.abs();
                c += lam[i] * s.ctr[i];
                e += REL * lam[i].abs() * (s.ctr[i].abs() + s.rad[i]);
            }
            e += REL * (c.abs() + l1) + ABS;
            fns[r * fc + f] = c - e;
            lows.push(c - e - l1 - REL * (c.abs() + l1));
        }
    }

    /// d(bound)/d(alpha) for every row and relaxed unit: by the envelope theorem it is
    /// `μ · ẑ(t*)`, where `t*` is the corner minimising the row's linear bound and `ẑ` the
    /// pre-activation of the row's relaxed (linear) network at `t*`.
    fn slope_gradients(&self, s: &mut Scratch, fns: &[f64], relaxed: &[Vec<f64>]) {
        let m = self.rows();
        let f = s.ctr.len();
        let rr = 2 * m;
        let k_hidden = self.hidden();
        let b = &mut s.backsub;
        // relaxed[] was pushed from the last hidden layer backwards.
        let total: usize = (0..k_hidden).map(|k| self.layers[k].rows * rr).sum();
        b.grad_h.clear();
        b.grad_h.resize(total, 0.0);
        for r in 0..rr {
            // t* minimises a·t: t_i = −sign(a_i) (the centre under the volume objective).
            b.grad_pt.clear();
            for i in 0..f {
                let a = fns[r * (f + 1) + i];
                let t = if s.centre {
                    0.0
                } else if a > 0.0 {
                    -1.0
                } else {
                    1.0
                };
                b.grad_pt.push(s.ctr[i] + s.rad[i] * t);
            }
            let mut h = b.grad_pt.clone();
            let mut offset = 0;
            for k in 0..k_hidden {
                let layer = &self.layers[k];
                let n = layer.rows;
                let mut z: Vec<f64> = (0..n).map(|i| dot(layer.row(i), &h) + layer.b[i]).collect();
                if layer.activation == Activation::Relu {
                    let rec = &relaxed[k_hidden - 1 - k];
                    let (pl, ph) = (&s.pre_lo[k], &s.pre_hi[k]);
                    for j in 0..n {
                        let mu = rec[r * n + j];
                        if mu != 0.0 {
                            b.grad_h[offset + r * n + j] = mu * z[j];
                        }
                        // The relaxed network of this row: the function its bound is tight on.
                        z[j] = relax::relaxed_value(
                            pl[j],
                            ph[j],
                            z[j],
                            mu != 0.0,
                            b.alpha[k][r * n + j],
                        );
                    }
                } else if layer.activation != Activation::Identity {
                    // Tanh/Sigmoid units have fixed lines; the activation itself stands in for
                    // them here (this only steers the ReLU slopes, it bounds nothing).
                    z.iter_mut().for_each(|v| *v = layer.activation.apply_f64(*v));
                }
                offset += n * rr;
                h = z;
            }
        }
    }
}
