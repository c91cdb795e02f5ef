//! What one box proves: bounding it, classifying it (safe, unsafe, empty or undecided with the
//! parts its linear bounds certify), choosing its split, and cheap counterexample probes —
//! everything the branch and bound (`crate::bab`) does to a single box.

use crate::attack::Counterexample;
use crate::bounds::{Method, RowBounds, Scratch};
use crate::cover::refutes;
use crate::polytope::Place;
use crate::problem::Problem;
use crate::volume::{frac_negative, max_upper, min_lower};
use crate::{Options, Split};

/// The fraction of the t-cube where the linear function `fun` (`f` coefficients, constant last)
/// is positive, from below: `{fun > 0} = {−fun < 0}`, measured by `frac_negative`; `neg` is a
/// buffer of `f` numbers.
fn fraction_positive(fun: &[f64], neg: &mut [f64]) -> f64 {
    let f = neg.len();
    for i in 0..f {
        neg[i] = -fun[i];
    }
    frac_negative(neg, -fun[f])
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

    /// The first `k` (at least one).
    pub(crate) fn get(&self, k: usize) -> &[u32] {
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
        let mut frac_pos = |fun: &[f64]| fraction_positive(fun, &mut neg);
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
        let mut frac_pos = |fun: &[f64]| fraction_positive(fun, &mut neg);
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
    pub(crate) fn evaluate_child(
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
    pub(crate) fn rel_volume(&self, lo: &[f64], hi: &[f64]) -> f64 {
        let mut v = 1.0;
        for i in 0..lo.len() {
            v *= (hi[i] - lo[i]) / (self.root_hi[i] - self.root_lo[i]);
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;
    use vigil_nn::rng::uniform01 as uniform;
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
