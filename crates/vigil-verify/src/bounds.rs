//! Sound bounds of the constraint rows over one input box.
//!
//! Three layers of bounds, cheapest first:
//! 1. **Interval arithmetic** (centre/radius form) through every layer.
//! 2. **Forward symbolic intervals** (ReluVal/Neurify): every hidden unit gets a lower and an
//!    upper linear function of the input, carried as a centre function `M` and a radius function
//!    `D` (`L = M − D`, `U = M + D`, so an affine layer costs two products: `W·M` and `|W|·D`).
//!    Their concretisations, intersected with (1), are the pre-activation bounds of every
//!    hidden unit.
//! 3. **Back-substitution** (CROWN/DeepPoly) of the constraint rows through the network, using
//!    the pre-activation bounds of (2) for the ReLU relaxations, with per-row lower slopes that
//!    can be optimised by projected gradient (α-CROWN). It yields, per row, a lower and an
//!    upper *linear* function of the input valid on the whole box; their minimum/maximum are the
//!    row's concrete bounds, and the functions themselves certify parts of a box (see
//!    `crate::volume`).
//!
//! Coordinates: a box `[lo, hi]` is written `x = ctr + rad ∘ t` with `t ∈ [−1, 1]^f`, and all
//! linear functions are over `t`.
//!
//! ## Floating-point soundness
//! All arithmetic is f64 on weights converted exactly from f32. Every step that rounds adds a
//! bound on its own rounding error to the result: for a computed sum of products the error is
//! at most `γ_n · Σ|terms|` with `γ_n = n·2⁻⁵³/(1 − n·2⁻⁵³)`; we add `REL · Σ|terms| + ABS`
//! with `REL = 2⁻³⁰ ≈ 9.3e−10`, which exceeds `γ_n` by a factor above 10⁴ for layers up to
//! 50 000 inputs. `Σ|terms|` is bounded from magnitudes the code already has (`|W|·max|h|`,
//! the L1 norms of the symbolic functions). ReLU chords are shifted up by `REL · u` so that
//! rounding in the slope cannot push them below the ReLU. Bounds are therefore sound for the
//! real-arithmetic network with the file's f32 weights (the usual semantics of VNN-COMP);
//! a float32 forward pass differs from that by ~1e−6 relative, which counterexample checking
//! handles separately.

use crate::problem::Problem;

/// Relative safety margin added to every rounded quantity (see the module docs).
pub(crate) const REL: f64 = 1.0 / (1u64 << 30) as f64;
/// Absolute margin per step, for underflow.
pub(crate) const ABS: f64 = 1e-300;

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

/// Reusable buffers for bounding boxes (one per thread).
#[derive(Default)]
pub(crate) struct Scratch {
    ctr: Vec<f64>,
    rad: Vec<f64>,
    /// Interval bounds per layer: centre and radius of pre-activations.
    ibp_c: Vec<Vec<f64>>,
    ibp_r: Vec<Vec<f64>>,
    /// Final pre-activation bounds of each hidden layer.
    pub(crate) pre_lo: Vec<Vec<f64>>,
    pub(crate) pre_hi: Vec<Vec<f64>>,
    /// Error-bound vectors: `v_k = err_w_k · max|h_{k−1}| + err_b_k`.
    errv: Vec<Vec<f64>>,
    /// Symbolic functions, coefficient-major `(f + 1) × width`.
    sym_m: Vec<f64>,
    sym_d: Vec<f64>,
    next_m: Vec<f64>,
    next_d: Vec<f64>,
    mag: Vec<f64>,
    /// Back-substitution rows.
    lam: Vec<f64>,
    lam_next: Vec<f64>,
    /// Per row and hidden unit: lower ReLU slope used in back-substitution.
    pub(crate) alpha: Vec<Vec<f64>>,
    /// Gradient buffers for slope optimisation.
    grad_pt: Vec<f64>,
    grad_h: Vec<f64>,
    sel: Vec<(usize, f64)>,
    cst: Vec<f64>,
    err: Vec<f64>,
    tight_fns: Vec<f64>,
    tight_lows: Vec<f64>,
    ranges: Vec<[f64; 4]>,
    up_s: Vec<f64>,
    up_t: Vec<f64>,
    lo_a: Vec<f64>,
    zmax: Vec<f64>,
    unst: Vec<f64>,
    pub(crate) cover: crate::cover::CoverScratch,
    /// Optimise slopes for each row's value at the box centre (the mean of its linear bound
    /// over the box, a volume objective) instead of its minimum.
    pub(crate) centre: bool,
    best_lo: Vec<f64>,
    best_fn: Vec<f64>,
    cur_fn: Vec<f64>,
    cur_lo: Vec<f64>,
}

/// Centre and radius of the t-cube of the box `[lo, hi]`, as every bound uses them (the radius
/// rounded outward, so that the cube covers the box).
pub(crate) fn cube(lo: &[f64], hi: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let mut ctr = Vec::with_capacity(lo.len());
    let mut rad = Vec::with_capacity(lo.len());
    for i in 0..lo.len() {
        let c = 0.5 * (lo[i] + hi[i]);
        ctr.push(c);
        rad.push((hi[i] - c).max(c - lo[i]) * (1.0 + 4.0 * f64::EPSILON) + ABS);
    }
    (ctr, rad)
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
        s.ctr.clear();
        s.rad.clear();
        for i in 0..f {
            let c = 0.5 * (lo[i] + hi[i]);
            // Outward: ctr ± rad must cover [lo, hi] exactly.
            let r = (hi[i] - c).max(c - lo[i]) * (1.0 + 4.0 * f64::EPSILON) + ABS;
            s.ctr.push(c);
            s.rad.push(r);
        }
        self.interval_pass(s);
        let k_hidden = self.hidden();
        let m = self.rows();
        out.lo.clear();
        out.hi.clear();
        out.lo_fn.clear();
        out.hi_fn.clear();
        if method == Method::Interval {
            for k in 0..k_hidden {
                let (c, r) = (&s.ibp_c[k], &s.ibp_r[k]);
                s.pre_lo[k].clear();
                s.pre_hi[k].clear();
                for j in 0..c.len() {
                    s.pre_lo[k].push(c[j] - r[j]);
                    s.pre_hi[k].push(c[j] + r[j]);
                }
            }
            let (c, r) = (&s.ibp_c[k_hidden], &s.ibp_r[k_hidden]);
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
        let (c, r) = (&s.ibp_c[k_hidden], &s.ibp_r[k_hidden]);
        for j in 0..m {
            out.lo[j] = out.lo[j].max(c[j] - r[j]);
            out.hi[j] = out.hi[j].min(c[j] + r[j]);
        }
    }

    /// Interval bounds of every layer's pre-activations, plus the error vectors `errv`.
    fn interval_pass(&self, s: &mut Scratch) {
        let nl = self.layers.len();
        s.ibp_c.resize(nl, Vec::new());
        s.ibp_r.resize(nl, Vec::new());
        s.errv.resize(nl, Vec::new());
        s.pre_lo.resize(nl - 1, Vec::new());
        s.pre_hi.resize(nl - 1, Vec::new());
        let mut hc = s.ctr.clone();
        let mut hr = s.rad.clone();
        for (k, layer) in self.layers.iter().enumerate() {
            let (zc, zr, ev) = (&mut s.ibp_c[k], &mut s.ibp_r[k], &mut s.errv[k]);
            zc.clear();
            zr.clear();
            ev.clear();
            for i in 0..layer.rows {
                let w = layer.row(i);
                let aw = layer.abs_row(i);
                let ew = layer.err_row(i);
                let mut c = layer.b[i];
                let mut r = 0.0;
                let mut e = layer.err_b[i];
                for j in 0..layer.cols {
                    c += w[j] * hc[j];
                    r += aw[j] * hr[j];
                    e += ew[j] * (hc[j].abs() + hr[j]);
                }
                let err = REL * e + ABS;
                zc.push(c);
                zr.push(r + err);
                ev.push(e);
            }
            if k + 1 < nl {
                // Post-activation centre/radius.
                hc.clear();
                hr.clear();
                for i in 0..layer.rows {
                    let (l, u) = (zc[i] - zr[i], zc[i] + zr[i]);
                    let (l, u) = if layer.relu { (l.max(0.0), u.max(0.0)) } else { (l, u) };
                    hc.push(0.5 * (l + u));
                    hr.push(0.5 * (u - l) * (1.0 + 4.0 * f64::EPSILON) + ABS);
                }
            }
        }
    }

    /// Forward symbolic intervals through the hidden layers; fills `pre_lo`/`pre_hi`.
    fn symbolic_pass(&self, s: &mut Scratch, tighten: bool) {
        let f = s.ctr.len();
        let fc = f + 1;
        let k_hidden = self.hidden();
        // Layer 0 is exact: z = W0 (ctr + rad∘t) + b0.
        let l0 = &self.layers[0];
        let n0 = l0.rows;
        s.sym_m.clear();
        s.sym_m.resize(fc * n0, 0.0);
        s.sym_d.clear();
        s.sym_d.resize(fc * n0, 0.0);
        for i in 0..n0 {
            let w = l0.row(i);
            for c in 0..f {
                s.sym_m[c * n0 + i] = w[c] * s.rad[c];
            }
            s.sym_m[f * n0 + i] = s.ibp_c[0][i];
            // The interval pass's centre is the same sum; its error bound is errv.
            s.sym_d[f * n0 + i] = REL * s.errv[0][i] + ABS;
        }
        let mut width = n0;
        for k in 0..k_hidden {
            let layer = &self.layers[k];
            if k > 0 {
                // Affine: M' = W·M (+ b), D' = |W|·D, widened by their rounding error.
                let n = layer.rows;
                let p = layer.cols;
                debug_assert_eq!(p, width);
                s.mag.clear();
                s.mag.resize(p, 0.0);
                for c in 0..fc {
                    for j in 0..p {
                        s.mag[j] += s.sym_m[c * p + j].abs() + s.sym_d[c * p + j].abs();
                    }
                }
                // Every entry is written below: no zeroing (it showed as 8% memset).
                s.next_m.resize(fc * n, 0.0);
                s.next_d.resize(fc * n, 0.0);
                // next_m = sym_m · Wᵀ and next_d = sym_d · |W|ᵀ as two small GEMMs
                // ((f + 1) × p times p × n). The rounding bound below holds for any order of
                // summation.
                // SAFETY: sym_m/sym_d hold fc·p elements (row-major, stride p), w/abs_w n·p
                // (read transposed: row stride 1, column stride p), next_m/next_d fc·n.
                unsafe {
                    matrixmultiply::dgemm(
                        fc,
                        p,
                        n,
                        1.0,
                        s.sym_m.as_ptr(),
                        p as isize,
                        1,
                        layer.w.as_ptr(),
                        1,
                        p as isize,
                        0.0,
                        s.next_m.as_mut_ptr(),
                        n as isize,
                        1,
                    );
                    matrixmultiply::dgemm(
                        fc,
                        p,
                        n,
                        1.0,
                        s.sym_d.as_ptr(),
                        p as isize,
                        1,
                        layer.abs_w.as_ptr(),
                        1,
                        p as isize,
                        0.0,
                        s.next_d.as_mut_ptr(),
                        n as isize,
                        1,
                    );
                }
                for i in 0..n {
                    s.next_m[f * n + i] += layer.b[i];
                    let e = dot(layer.err_row(i), &s.mag) + layer.err_b[i];
                    s.next_d[f * n + i] += REL * e + ABS;
                }
                std::mem::swap(&mut s.sym_m, &mut s.next_m);
                std::mem::swap(&mut s.sym_d, &mut s.next_d);
                width = n;
            }
            // Concretise, intersect with intervals.
            let n = width;
            s.ranges.clear();
            {
                let (pl, ph) = (&mut s.pre_lo[k], &mut s.pre_hi[k]);
                pl.clear();
                ph.clear();
                let (ic, ir) = (&s.ibp_c[k], &s.ibp_r[k]);
                for i in 0..n {
                    let (mut la, mut ua) = (0.0, 0.0);
                    for c in 0..f {
                        let mv = s.sym_m[c * n + i];
                        let dv = s.sym_d[c * n + i];
                        la += (mv - dv).abs();
                        ua += (mv + dv).abs();
                    }
                    let lc = s.sym_m[f * n + i] - s.sym_d[f * n + i];
                    let uc = s.sym_m[f * n + i] + s.sym_d[f * n + i];
                    let e = REL * (lc.abs() + la + uc.abs() + ua) + ABS;
                    // L's range [l_lo, l_hi], U's range [u_lo, u_hi].
                    let r = [lc - la - e, lc + la + e, uc - ua - e, uc + ua + e];
                    let l = r[0].max(ic[i] - ir[i]);
                    let u = r[3].min(ic[i] + ir[i]);
                    pl.push(l);
                    ph.push(u.max(l));
                    s.ranges.push(r);
                }
            }
            // Back-substitution for the units still unstable (DeepPoly-style tightening).
            if tighten && k > 0 && layer.relu {
                let mut sel = std::mem::take(&mut s.sel);
                sel.clear();
                for i in 0..n {
                    if s.pre_lo[k][i] < 0.0 && s.pre_hi[k][i] > 0.0 {
                        sel.push((i, 1.0));
                        sel.push((i, -1.0));
                    }
                }
                if !sel.is_empty() {
                    let mut fns = std::mem::take(&mut s.tight_fns);
                    let mut lows = std::mem::take(&mut s.tight_lows);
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
                    s.tight_fns = fns;
                    s.tight_lows = lows;
                }
                s.sel = sel;
            }
            if !layer.relu {
                continue;
            }
            // Relaxation of h = relu(z) for the next layer's functions.
            for i in 0..n {
                let (l, u) = (s.pre_lo[k][i], s.pre_hi[k][i]);
                let [l_lo, l_hi, u_lo, u_hi] = s.ranges[i];
                let (l_scale, l_shift, u_scale, u_shift);
                if u <= 0.0 {
                    (l_scale, l_shift, u_scale, u_shift) = (0.0, 0.0, 0.0, 0.0);
                } else if l >= 0.0 {
                    (l_scale, l_shift, u_scale, u_shift) = (1.0, 0.0, 1.0, 0.0);
                } else {
                    // Upper: relu(z) <= relu(U(t)) <= chord of relu over U's range, or
                    // relu(z) <= chord over [l, u] applied to z <= U(t); the one lower at the
                    // box centre.
                    let uc = s.sym_m[f * n + i] + s.sym_d[f * n + i];
                    let s_z = u / (u - l);
                    let at_z = s_z * (uc - l);
                    if u_lo >= 0.0 {
                        (u_scale, u_shift) = (1.0, 0.0);
                    } else {
                        let sl = u_hi / (u_hi - u_lo);
                        if sl * (uc - u_lo) <= at_z {
                            (u_scale, u_shift) = (sl, -sl * u_lo + REL * u_hi + ABS);
                        } else {
                            (u_scale, u_shift) = (s_z, -s_z * l + REL * u + ABS);
                        }
                    }
                    // Lower: relu(z) >= relu(L(t)) >= a·L(t), slope parallel to the chord.
                    if l_hi <= 0.0 {
                        (l_scale, l_shift) = (0.0, 0.0);
                    } else if l_lo >= 0.0 {
                        (l_scale, l_shift) = (1.0, 0.0);
                    } else {
                        (l_scale, l_shift) = (l_hi / (l_hi - l_lo), 0.0);
                    }
                }
                let mut mg = 0.0;
                for c in 0..fc {
                    let mv = s.sym_m[c * n + i];
                    let dv = s.sym_d[c * n + i];
                    let lf = l_scale * (mv - dv);
                    let uf = u_scale * (mv + dv);
                    s.sym_m[c * n + i] = 0.5 * (lf + uf);
                    s.sym_d[c * n + i] = 0.5 * (uf - lf);
                    mg += mv.abs() + dv.abs();
                }
                s.sym_m[f * n + i] += 0.5 * (l_shift + u_shift);
                s.sym_d[f * n + i] +=
                    0.5 * (u_shift - l_shift) + REL * (4.0 * mg + u_shift.abs()) + ABS;
            }
        }
    }

    /// Back-substitution of the `2m` rows (lower bounds of `g` and of `−g`), with optional
    /// slope optimisation.
    fn backsub(&self, s: &mut Scratch, out: &mut RowBounds, alpha_iters: usize) {
        let m = self.rows();
        let f = s.ctr.len();
        let k_hidden = self.hidden();
        let rr = 2 * m;
        // Default slopes (CROWN's adaptive choice): 1 when u > −l, else 0.
        s.alpha.resize(k_hidden, Vec::new());
        for k in 0..k_hidden {
            let n = self.layers[k].rows;
            let a = &mut s.alpha[k];
            a.clear();
            a.resize(rr * n, 0.0);
            for j in 0..n {
                let (l, u) = (s.pre_lo[k][j], s.pre_hi[k][j]);
                let v = if u > -l { 1.0 } else { 0.0 };
                for r in 0..rr {
                    a[r * n + j] = v;
                }
            }
        }
        let mut best_lo = std::mem::take(&mut s.best_lo);
        let mut best_fn = std::mem::take(&mut s.best_fn);
        let mut cur = std::mem::take(&mut s.cur_fn);
        let mut cur_lo = std::mem::take(&mut s.cur_lo);
        best_lo.clear();
        best_lo.resize(rr, f64::NEG_INFINITY);
        best_fn.clear();
        best_fn.resize(rr * (f + 1), 0.0);
        cur.resize(rr * (f + 1), 0.0);
        cur_lo.resize(rr, 0.0);
        let mut lr = 0.5;
        for it in 0..=alpha_iters {
            let need_grad = it < alpha_iters;
            self.backsub_once(s, &mut cur, &mut cur_lo, need_grad);
            let mut undecided = false;
            let fc = f + 1;
            for r in 0..rr {
                let better = if s.centre {
                    it == 0 || cur[r * fc + f] > best_fn[r * fc + f]
                } else {
                    cur_lo[r] > best_lo[r]
                };
                if better {
                    best_lo[r] = cur_lo[r];
                    best_fn[r * (f + 1)..(r + 1) * (f + 1)]
                        .copy_from_slice(&cur[r * (f + 1)..(r + 1) * (f + 1)]);
                }
                if best_lo[r] <= 0.0 {
                    undecided = true;
                }
            }
            if !need_grad || !undecided {
                break;
            }
            // Projected gradient ascent on the slopes of every row.
            for k in 0..k_hidden {
                let n = self.layers[k].rows;
                for r in 0..rr {
                    for j in 0..n {
                        let idx = r * n + j;
                        let g = s.grad_h_at(k, idx);
                        if g != 0.0 {
                            let a = &mut s.alpha[k][idx];
                            *a = (*a + lr * g.signum()).clamp(0.0, 1.0);
                        }
                    }
                }
            }
            lr *= 0.7;
        }
        out.lo.resize(m, 0.0);
        out.hi.resize(m, 0.0);
        out.lo_fn.resize(m * (f + 1), 0.0);
        out.hi_fn.resize(m * (f + 1), 0.0);
        for r in 0..m {
            out.lo[r] = best_lo[r];
            out.lo_fn[r * (f + 1)..(r + 1) * (f + 1)]
                .copy_from_slice(&best_fn[r * (f + 1)..(r + 1) * (f + 1)]);
            // Row m + r bounds −g_r from below.
            out.hi[r] = -best_lo[m + r];
            for c in 0..=f {
                out.hi_fn[r * (f + 1) + c] = -best_fn[(m + r) * (f + 1) + c];
            }
        }
        s.best_lo = best_lo;
        s.best_fn = best_fn;
        s.cur_fn = cur;
        s.cur_lo = cur_lo;
    }

    /// One back-substitution pass for the spec rows with the current slopes. Writes each
    /// row's linear lower bound (over t, error subtracted) into `fns` and its minimum into
    /// `lows`. With `grad`, also leaves in `s.grad_h` the derivative of each row's bound with
    /// respect to its slopes.
    fn backsub_once(&self, s: &mut Scratch, fns: &mut Vec<f64>, lows: &mut Vec<f64>, grad: bool) {
        let m = self.rows();
        let k_hidden = self.hidden();
        let mut sel = std::mem::take(&mut s.sel);
        sel.clear();
        sel.extend((0..m).map(|r| (r, 1.0)));
        sel.extend((0..m).map(|r| (r, -1.0)));
        let mut relaxed = Vec::new();
        self.backsub_rows(s, k_hidden, &sel, true, fns, lows, grad.then_some(&mut relaxed));
        s.sel = sel;
        if grad {
            self.slope_gradients(s, fns, &relaxed);
        }
    }

    /// Back-substitutes the rows `sign · z_top[i]` for `(i, sign)` in `sel` through layers
    /// `top − 1, …, 0`, with the ReLU relaxations given by `pre_lo/pre_hi` and lower slopes from
    /// `s.alpha` (`use_alpha`) or CROWN's adaptive choice. Writes per row the linear lower bound
    /// over t (`f + 1` numbers, rounding error subtracted) into `fns` and its minimum into
    /// `lows`. With `relaxed`, records per hidden layer (last first) the coefficient each unit
    /// with a lower slope was multiplied by, for the slope gradients.
    #[allow(clippy::too_many_arguments)]
    fn backsub_rows(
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
        s.lam.clear();
        s.lam.resize(rr * width, 0.0);
        s.cst.clear();
        s.err.clear();
        for (r, &(i, sign)) in sel.iter().enumerate() {
            for (d, v) in s.lam[r * width..(r + 1) * width].iter_mut().zip(head.row(i)) {
                *d = sign * v;
            }
            s.cst.push(sign * head.b[i]);
            s.err.push(REL * s.errv[top][i] + ABS);
        }
        for k in (0..top).rev() {
            let layer = &self.layers[k];
            let n = layer.rows;
            debug_assert_eq!(n, width);
            if layer.relu {
                // Per unit: upper line (slope, shift), adaptive lower slope, |z| bound, and
                // whether it is unstable; then a branch-free pass over the rows.
                let (pl, ph) = (&s.pre_lo[k], &s.pre_hi[k]);
                s.up_s.clear();
                s.up_t.clear();
                s.lo_a.clear();
                s.zmax.clear();
                s.unst.clear();
                for j in 0..n {
                    let (l, u) = (pl[j], ph[j]);
                    let (us, ut, la, un) = if u <= 0.0 {
                        (0.0, 0.0, 0.0, 0.0)
                    } else if l >= 0.0 {
                        (1.0, 0.0, 1.0, 0.0)
                    } else {
                        let sl = u / (u - l);
                        (sl, -sl * l + REL * u + ABS, if u > -l { 1.0 } else { 0.0 }, 1.0)
                    };
                    s.up_s.push(us);
                    s.up_t.push(ut);
                    s.lo_a.push(la);
                    s.zmax.push(l.abs().max(u.abs()));
                    s.unst.push(un);
                }
                let alpha: &[f64] = if use_alpha { &s.alpha[k] } else { &[] };
                let mut mu_rec = if relaxed.is_some() { vec![0.0; rr * n] } else { Vec::new() };
                for r in 0..rr {
                    let lam = &mut s.lam[r * n..(r + 1) * n];
                    let lo_a: &[f64] = if use_alpha { &alpha[r * n..(r + 1) * n] } else { &s.lo_a };
                    if relaxed.is_some() {
                        for j in 0..n {
                            if lam[j] > 0.0 {
                                mu_rec[r * n + j] = lam[j] * s.unst[j];
                            }
                        }
                    }
                    // Reductions with independent accumulators (they vectorise); then the
                    // element-wise update.
                    let e = dot_abs(lam, &s.zmax);
                    let c = dot_neg(lam, &s.up_t);
                    for ((lj, &a), &us) in lam.iter_mut().zip(lo_a).zip(&s.up_s) {
                        let mu = *lj;
                        *lj = mu * if mu > 0.0 { a } else { us };
                    }
                    s.cst[r] += c;
                    s.err[r] += REL * (2.0 * e) + ABS;
                }
                if let Some(rec) = relaxed.as_deref_mut() {
                    rec.push(mu_rec);
                }
            } else if let Some(rec) = relaxed.as_deref_mut() {
                rec.push(Vec::new());
            }
            // Affine: const += Λ·b, Λ ← Λ W.
            let p = layer.cols;
            // dgemm with beta = 0 overwrites every entry: no zeroing needed.
            s.lam_next.resize(rr * p, 0.0);
            // Λ_next = Λ·W as one small GEMM (rr × n times n × p).
            // SAFETY: the slices hold rr·n, n·p and rr·p elements and the strides are their
            // row-major layouts.
            unsafe {
                matrixmultiply::dgemm(
                    rr,
                    n,
                    p,
                    1.0,
                    s.lam.as_ptr(),
                    n as isize,
                    1,
                    layer.w.as_ptr(),
                    p as isize,
                    1,
                    0.0,
                    s.lam_next.as_mut_ptr(),
                    p as isize,
                    1,
                );
            }
            for r in 0..rr {
                let lam = &s.lam[r * n..(r + 1) * n];
                let cb = dot(lam, &layer.b);
                let e = dot_abs(lam, &s.errv[k]);
                s.cst[r] += cb;
                s.err[r] += REL * (e + s.cst[r].abs()) + ABS;
            }
            std::mem::swap(&mut s.lam, &mut s.lam_next);
            width = p;
        }
        // Over t: a = Λ∘rad, c = const + Λ·ctr.
        let fc = f + 1;
        fns.clear();
        fns.resize(rr * fc, 0.0);
        lows.clear();
        for r in 0..rr {
            let lam = &s.lam[r * f..(r + 1) * f];
            let mut c = s.cst[r];
            let mut e = s.err[r];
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
        // relaxed[] was pushed from the last hidden layer backwards.
        let total: usize = (0..k_hidden).map(|k| self.layers[k].rows * rr).sum();
        s.grad_h.clear();
        s.grad_h.resize(total, 0.0);
        for r in 0..rr {
            // t* minimises a·t: t_i = −sign(a_i).
            s.grad_pt.clear();
            for i in 0..f {
                let a = fns[r * (f + 1) + i];
                let t = if s.centre {
                    0.0
                } else if a > 0.0 {
                    -1.0
                } else {
                    1.0
                };
                s.grad_pt.push(s.ctr[i] + s.rad[i] * t);
            }
            let mut h = s.grad_pt.clone();
            let mut offset = 0;
            for k in 0..k_hidden {
                let layer = &self.layers[k];
                let n = layer.rows;
                let mut z: Vec<f64> = (0..n).map(|i| dot(layer.row(i), &h) + layer.b[i]).collect();
                if layer.relu {
                    let rec = &relaxed[k_hidden - 1 - k];
                    let (pl, ph) = (&s.pre_lo[k], &s.pre_hi[k]);
                    for j in 0..n {
                        let (l, u) = (pl[j], ph[j]);
                        let zj = z[j];
                        let mu = rec[r * n + j];
                        if mu != 0.0 {
                            s.grad_h[offset + r * n + j] = mu * zj;
                        }
                        // The relaxed network of this row: the function its bound is tight on.
                        z[j] = if u <= 0.0 {
                            0.0
                        } else if l >= 0.0 {
                            zj
                        } else if mu != 0.0 {
                            s.alpha[k][r * n + j] * zj
                        } else {
                            let sl = u / (u - l);
                            sl * (zj - l)
                        };
                    }
                }
                offset += n * rr;
                h = z;
            }
        }
    }
}

impl Scratch {
    #[inline]
    fn grad_h_at(&self, k: usize, idx: usize) -> f64 {
        let mut offset = 0;
        for kk in 0..k {
            offset += self.alpha[kk].len();
        }
        self.grad_h[offset + idx]
    }
}

/// `Σ |aᵢ|·bᵢ` with four accumulators.
#[inline]
fn dot_abs(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l].abs() * y[l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        sum += x.abs() * y;
    }
    sum
}

/// `Σ min(aᵢ, 0)·bᵢ` with four accumulators.
#[inline]
fn dot_neg(a: &[f64], b: &[f64]) -> f64 {
    let mut acc = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for l in 0..4 {
            acc[l] += x[l].min(0.0) * y[l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ra.iter().zip(rb) {
        sum += x.min(0.0) * y;
    }
    sum
}

#[inline]
pub(crate) fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let chunks = n / 4;
    for c in 0..chunks {
        for l in 0..4 {
            acc[l] += a[4 * c + l] * b[4 * c + l];
        }
    }
    let mut sum = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for i in 4 * chunks..n {
        sum += a[i] * b[i];
    }
    sum
}
