//! Linear input constraints (a polytope pre-condition) in the branch and bound.
//!
//! The property's input set is its box cut by constraints `a·x <= b`. The search still
//! partitions the box, and treats each box `B` of the partition soundly with respect to the
//! polytope `P`:
//!
//! - **tightening**: before `B` is bounded it is shrunk by interval constraint propagation —
//!   for each constraint and each input, `a_i x_i <= b − Σ_{j≠i} min(a_j x_j)` over `B` — to a
//!   smaller box that still contains `B ∩ P` (every bound rounded outward). Bounds on the
//!   smaller box are sound for `B ∩ P`, and the part cut away holds no point of `P`.
//! - **cut of the first layer**: on a box that straddles `P`, every first-layer
//!   pre-activation `w·x + c` is bounded over `B ∩ P`, not `B`, by a Lagrangian of each
//!   constraint row ([`Constraints::max_linear`], exact for `w` parallel to a row), and every
//!   later bound of the box builds on those (`crate::bounds`). So a unit that is inactive on
//!   `P` — a folded shield's mask unit `relu((a·x − b)/w)` — is stable on every box, and a box
//!   whose rows are then decided is decided on `B ∩ P`, which is all that its verdict and its
//!   volume (below) count.
//! - **classification**: a box where some constraint's minimum exceeds its right-hand side is
//!   **empty** (dropped: volume 0, nothing to prove); one where every constraint's maximum is
//!   at most its right-hand side is **inside** `P`; the rest **straddle** its border. Margins
//!   for rounding make both calls conservative.
//! - **volume**: the violation is `U / (U + S)`, with `U`, `S` the unsafe and safe volumes of
//!   the polytope. Each box `B` of volume `v` comes with sound bounds `[p_lo, p_hi]` on the
//!   fraction of it inside `P` ([`Constraints::fraction`]: 1 for a box inside; for a
//!   straddling box the closed form of `crate::volume` per constraint, combined by
//!   Bonferroni below and by the minimum above). A box proven wholly unsafe adds at least
//!   `p_lo·v` to `U` and nothing to `S`; one proven safe the reverse; an undecided box inside
//!   `P` adds its certified fractions (a straddling undecided box certifies nothing: its
//!   certified parts may lie outside `P`); and every box adds at most `p_hi·v` to `U + S`. So
//!   `U ≥ U_lo`, `S ≥ S_lo` and `U ≤ U_hi`, `S ≤ S_hi` (the most the rest can hold), and, as
//!   `x / (x + y)` grows with `x` and falls with `y`, `U_lo / (U_lo + S_hi) ≤ U / (U + S) ≤
//!   U_hi / (U_hi + S_lo)` ([`Mass`]). Undecided boxes are split, so the straddling volume
//!   shrinks towards the border's measure, zero. Without constraints every box is inside and
//!   these are the bounds of a plain box, which the search then computes exactly as before.
//! - **verdict**: `sat` needs a point of `P`: every candidate is first moved into the polytope
//!   ([`Constraints::inside`], cyclic projections onto the violated constraints with a margin
//!   that survives rounding to f32) and the reported counterexample is re-checked on the
//!   property itself, constraints included. `unsat` holds when every non-empty box is proven
//!   safe.

use crate::volume::frac_negative;
use vigil_spec::Halfspace;
pub(crate) use vigil_spec::Place;

/// The constraints over the free inputs: rows `a·x <= b` with the fixed inputs folded into
/// `b` (rounded up, so that the folded constraint is never stricter than the original).
#[derive(Clone, Debug, Default)]
pub(crate) struct Constraints {
    rows: Vec<Halfspace>,
}

/// Sums of volume bounds over the boxes of a partition (`crate::polytope` module docs): with
/// `U_lo`, `S_lo` the certified unsafe / safe volumes (the search's own sums), `p_hi` bounds
/// the polytope's volume, `uh` the volume at most unsafe that `S_hi` excludes (boxes proven
/// unsafe, at `p_hi`, and certified unsafe parts), `sh` likewise for `U_hi`.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Mass {
    p_hi: f64,
    uh: f64,
    sh: f64,
}

/// What a box of the partition is, for [`Mass`].
#[derive(Clone, Copy, Debug)]
pub(crate) enum Kind {
    Safe,
    Unsafe,
    /// Undecided, with the certified fractions it counts.
    Open {
        safe: f64,
        unsafe_: f64,
    },
}

impl Mass {
    /// Adds (`sign = 1.0`) or removes (`-1.0`) a box of volume `vol` whose fraction inside
    /// the polytope is at most `p_hi`.
    pub(crate) fn add(&mut self, sign: f64, vol: f64, p_hi: f64, kind: Kind) {
        let top = vol * p_hi;
        self.p_hi += sign * top;
        match kind {
            Kind::Safe => self.sh += sign * top,
            Kind::Unsafe => self.uh += sign * top,
            Kind::Open { safe, unsafe_ } => {
                self.sh += sign * vol * safe;
                self.uh += sign * vol * unsafe_;
            }
        }
    }

    /// The magnitude the rounding of these sums scales with.
    pub(crate) fn magnitude(&self) -> f64 {
        self.p_hi.abs() + self.uh.abs() + self.sh.abs()
    }

    /// Sound bounds on `U / (U + S)` from the certified sums `u_lo`, `s_lo` and a bound `e` on
    /// the rounding of every sum.
    pub(crate) fn bounds(&self, u_lo: f64, s_lo: f64, e: f64) -> (f64, f64) {
        let ratio = |x: f64, y: f64| if x + y > 0.0 { x / (x + y) } else { f64::NAN };
        let (u_lo, s_lo) = ((u_lo - e).max(0.0), (s_lo - e).max(0.0));
        let s_hi = (self.p_hi - self.uh + 2.0 * e).max(0.0);
        let u_hi = (self.p_hi - self.sh + 2.0 * e).max(0.0);
        let lower = ratio(u_lo, s_hi);
        let upper = ratio(u_hi, s_lo);
        // 0/0: nothing is known about a polytope of no volume.
        (if lower.is_nan() { 0.0 } else { lower }, if upper.is_nan() { 1.0 } else { upper })
    }
}

/// A bound on the rounding of `Σ` over `n` products of magnitude at most `mag` in total.
#[inline]
fn sum_err(n: usize, mag: f64) -> f64 {
    4.0 * f64::EPSILON * (n as f64 + 2.0) * mag + f64::MIN_POSITIVE
}

impl Constraints {
    /// The constraints of `property` over the free dimensions `free` of its box.
    pub(crate) fn new(property: &vigil_spec::Property, free: &[usize]) -> Constraints {
        let b = property.input.bounds();
        let rows = property
            .input
            .constraints()
            .iter()
            .map(|c| {
                let a: Vec<f64> = free.iter().map(|&i| c.coeffs[i]).collect();
                let (mut rhs, mut mag) = (c.rhs, c.rhs.abs());
                for (i, &ai) in c.coeffs.iter().enumerate() {
                    if b.lo()[i] == b.hi()[i] && ai != 0.0 {
                        rhs -= ai * b.lo()[i];
                        mag += (ai * b.lo()[i]).abs();
                    }
                }
                Halfspace { coeffs: a, rhs: rhs + sum_err(c.coeffs.len(), mag) }
            })
            .collect();
        Constraints { rows }
    }

    /// Whether there are no constraints (the input set is the box).
    pub(crate) fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// Shrinks `[lo, hi]` to a box that still contains its intersection with the polytope
    /// (a few rounds of interval constraint propagation) and says where it lies. An empty
    /// result leaves `lo`, `hi` unspecified.
    pub(crate) fn tighten(&self, lo: &mut [f64], hi: &mut [f64]) -> Place {
        if self.rows.is_empty() {
            return Place::Inside;
        }
        for _round in 0..4 {
            let mut moved = false;
            for row in &self.rows {
                let (a, b) = (&row.coeffs, row.rhs);
                let (min, _, err) = row.range_over(lo, hi);
                if min - err > b {
                    return Place::Empty;
                }
                for i in 0..a.len() {
                    if a[i] == 0.0 || lo[i] == hi[i] {
                        continue;
                    }
                    // a_i x_i <= b − (min − min_i): the slack, rounded up.
                    let own = (a[i] * lo[i]).min(a[i] * hi[i]);
                    let slack = b - (min - own) + 2.0 * err;
                    let v = slack / a[i];
                    let pad = 4.0 * f64::EPSILON * v.abs() + f64::MIN_POSITIVE;
                    let width = hi[i] - lo[i];
                    if a[i] > 0.0 {
                        let up = v + pad;
                        if up < hi[i] {
                            moved |= hi[i] - up > 1e-6 * width;
                            hi[i] = up.max(lo[i]);
                            if up < lo[i] {
                                return Place::Empty;
                            }
                        }
                    } else {
                        let down = v - pad;
                        if down > lo[i] {
                            moved |= down - lo[i] > 1e-6 * width;
                            lo[i] = down.min(hi[i]);
                            if down > hi[i] {
                                return Place::Empty;
                            }
                        }
                    }
                }
            }
            if !moved {
                break;
            }
        }
        self.place(lo, hi)
    }

    /// A sound upper bound on `max w·x` over the box `[lo, hi]` cut by the constraints, from
    /// each row alone by weak Lagrangian duality: for a row `a·x <= b` and any `λ >= 0`,
    /// `w·x <= (w − λa)·x + λb` on the polytope, so `max over the box of (w − λa)·x + λb`
    /// bounds it. That is a convex piecewise-linear function of `λ` whose slope, `b − a·x*(λ)`
    /// (`x*` the maximising corner), grows by `|a_j|·(hi_j − lo_j)` as `λ` passes `w_j / a_j`:
    /// the best `λ` is the breakpoint where the slope turns non-negative, found by sorting
    /// them (`λ = 0`, the box's own bound, when it is non-negative already; `λ = |w| / |a|`
    /// when `w` is parallel to `a`, which gives the exact maximum `λb`). The least bound over
    /// the rows is returned, its rounding added (every `λ` gives a valid bound, so how
    /// accurately `λ` is found does not matter). `breaks` is a buffer.
    pub(crate) fn max_linear(
        &self,
        w: &[f64],
        lo: &[f64],
        hi: &[f64],
        breaks: &mut Vec<(f64, f64)>,
    ) -> f64 {
        let mut best = f64::INFINITY;
        for Halfspace { coeffs: a, rhs: b } in &self.rows {
            let b = *b;
            // The slope just above λ = 0, and the breakpoints after it.
            let mut slope = b;
            breaks.clear();
            for j in 0..w.len() {
                let (wj, aj) = (w[j], a[j]);
                let d = if wj != 0.0 { wj } else { -aj }; // the sign of w_j − λa_j above 0
                slope -= aj * if d > 0.0 { hi[j] } else { lo[j] };
                if wj != 0.0 && aj != 0.0 && (wj > 0.0) == (aj > 0.0) {
                    breaks.push((wj / aj, aj.abs() * (hi[j] - lo[j])));
                }
            }
            let mut lam = 0.0;
            if slope < 0.0 {
                breaks.sort_unstable_by(|x, y| x.0.total_cmp(&y.0));
                for &(at, rise) in breaks.iter() {
                    lam = at;
                    slope += rise;
                    if slope >= 0.0 {
                        break;
                    }
                }
            }
            if lam == 0.0 || !lam.is_finite() {
                continue; // the box's own bound, which the caller has
            }
            let (mut v, mut mag) = (lam * b, (lam * b).abs());
            for j in 0..w.len() {
                let d = w[j] - lam * a[j];
                v += (d * lo[j]).max(d * hi[j]);
                mag += (w[j].abs() + (lam * a[j]).abs()) * lo[j].abs().max(hi[j].abs());
            }
            // REL exceeds the relative rounding of these sums many times over.
            let v = v + crate::rounding::REL * mag + crate::rounding::ABS;
            if v.is_finite() {
                best = best.min(v);
            }
        }
        best
    }

    /// Where the box `[lo, hi]` lies (without tightening it).
    pub(crate) fn place(&self, lo: &[f64], hi: &[f64]) -> Place {
        Halfspace::place(&self.rows, lo, hi)
    }

    /// Sound bounds on the fraction of the box `[lo, hi]` (over its dimensions of non-zero
    /// width) inside the polytope: `(1, 1)` when `place` is inside, else per constraint the
    /// closed form of `crate::volume` on the box's t-cube, combined by Bonferroni below and
    /// the minimum above.
    pub(crate) fn fraction(&self, lo: &[f64], hi: &[f64], place: Place) -> (f64, f64) {
        match place {
            Place::Inside => return (1.0, 1.0),
            Place::Empty => return (0.0, 0.0),
            Place::Straddles => {}
        }
        let (mut miss, mut top) = (0.0f64, 1.0f64);
        let (mut a_t, mut neg) = (Vec::with_capacity(lo.len()), Vec::with_capacity(lo.len()));
        for Halfspace { coeffs: a, rhs: b } in &self.rows {
            // a·x − b = Σ a_i r_i t_i + (a·c − b) over the t-cube, c the centre, r the radii.
            a_t.clear();
            let (mut c, mut mag) = (-b, b.abs());
            for i in 0..a.len() {
                let (ci, ri) = (0.5 * (lo[i] + hi[i]), 0.5 * (hi[i] - lo[i]));
                if ri > 0.0 {
                    a_t.push(a[i] * ri);
                }
                c += a[i] * ci;
                mag += (a[i] * ci).abs() + (a[i] * ri).abs();
            }
            let err = sum_err(2 * a.len(), mag);
            // Inside where a·x − b <= 0: at least where it is < 0 with the error added, at
            // most where it is not > 0 with the error taken away.
            let below = frac_negative(&a_t, c + err);
            neg.clear();
            neg.extend(a_t.iter().map(|v| -v));
            let above = frac_negative(&neg, -(c - err));
            miss += 1.0 - below;
            top = top.min(1.0 - above);
        }
        ((1.0 - miss).max(0.0), top.clamp(0.0, 1.0))
    }

    /// `x` moved into the polytope within `[lo, hi]`, or `None` when that fails: `x` itself
    /// when it satisfies every constraint with a margin, else the result of cyclic projections
    /// onto the violated constraints (each clamped to the box). The margin is what rounding
    /// every coordinate to f32 can change `a·x` by, so the f32 point that is re-checked stays
    /// inside; a polytope thinner than that gets a second try without it.
    pub(crate) fn inside(&self, x: &[f64], lo: &[f64], hi: &[f64]) -> Option<Vec<f64>> {
        if self.rows.is_empty() {
            return Some(x.to_vec());
        }
        let scale = |a: &[f64]| -> f64 {
            let m: f64 = (0..a.len()).map(|i| a[i].abs() * lo[i].abs().max(hi[i].abs())).sum();
            f32::EPSILON as f64 * m + f64::MIN_POSITIVE
        };
        let margins: Vec<f64> = self.rows.iter().map(|r| scale(&r.coeffs)).collect();
        for margin_on in [true, false] {
            let mut y = x.to_vec();
            for _sweep in 0..200 {
                let mut ok = true;
                for (Halfspace { coeffs: a, rhs: b }, m) in self.rows.iter().zip(&margins) {
                    let target = if margin_on { b - m } else { *b };
                    let v: f64 = a.iter().zip(&y).map(|(p, q)| p * q).sum();
                    if v <= target {
                        continue;
                    }
                    ok = false;
                    // Project onto a·y = target, overshooting slightly so that progress is made
                    // when the box clamps some coordinates.
                    let n2: f64 = a.iter().map(|p| p * p).sum();
                    if n2 == 0.0 {
                        return None;
                    }
                    let step = 1.05 * (v - target) / n2;
                    for i in 0..y.len() {
                        y[i] = (y[i] - step * a[i]).clamp(lo[i], hi[i]);
                    }
                }
                if ok {
                    return Some(y);
                }
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_spec::{BoxRegion, Halfspace, InputRegion, OutputRegion, Property};

    fn triangle() -> Constraints {
        let b = BoxRegion::new(vec![0.0, 0.0, 0.5], vec![1.0, 1.0, 0.5]).unwrap();
        let row = Halfspace { coeffs: vec![1.0, 1.0, 1.0], rhs: 1.5 };
        let p = Property::new(
            "t",
            InputRegion::new(b, vec![row]).unwrap(),
            OutputRegion::argmax_is(2, 0).unwrap(),
        );
        Constraints::new(&p, &[0, 1])
    }

    #[test]
    fn tightening_keeps_the_polytope_and_classifies() {
        let c = triangle();
        let (mut lo, mut hi) = (vec![0.5, 0.5], vec![1.0, 1.0]);
        assert_eq!(c.tighten(&mut lo, &mut hi), Place::Straddles);
        // Only the corner (0.5, 0.5) is left.
        assert!(hi[0] < 0.5 + 1e-9 && hi[1] < 0.5 + 1e-9 && hi[0] >= 0.5, "{hi:?}");
        let (mut lo, mut hi) = (vec![0.6, 0.5], vec![1.0, 1.0]);
        assert_eq!(c.tighten(&mut lo, &mut hi), Place::Empty);
        assert_eq!(c.place(&[0.0, 0.0], &[0.5, 0.5]), Place::Inside);
        // A box cut by the diagonal keeps every point of the triangle.
        let (mut lo, mut hi) = (vec![0.0, 0.25], vec![1.0, 1.0]);
        assert_eq!(c.tighten(&mut lo, &mut hi), Place::Straddles);
        assert!(hi[0] >= 0.75 && lo == vec![0.0, 0.25], "{lo:?} {hi:?}");
    }

    /// `max_linear` bounds `w·x` at every sampled point of box ∩ polytope, is exact (up to
    /// its rounding margin) for `w` parallel to a row, and leaves a row that does not cut the
    /// maximising corner to the box's own bound (infinity).
    #[test]
    fn the_lagrangian_bound_is_sound_and_exact_when_parallel() {
        use rand_core::SeedableRng;
        use vigil_nn::rng::uniform01 as uniform;
        let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(9);
        let mut breaks = Vec::new();
        let mut gained = 0;
        for case in 0..300 {
            let f = 1 + case % 5;
            let lo: Vec<f64> = (0..f).map(|_| 2.0 * uniform(&mut rng) - 1.0).collect();
            let hi: Vec<f64> = lo.iter().map(|l| l + 0.05 + uniform(&mut rng)).collect();
            let point: Vec<f64> =
                (0..f).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
            let rows: Vec<Halfspace> = (0..1 + case % 2)
                .map(|_| {
                    let a: Vec<f64> = (0..f).map(|_| 2.0 * uniform(&mut rng) - 1.0).collect();
                    let b = a.iter().zip(&point).map(|(p, q)| p * q).sum::<f64>();
                    Halfspace { coeffs: a, rhs: b }
                })
                .collect();
            let c = Constraints { rows: rows.clone() };
            let w: Vec<f64> = (0..f).map(|_| 2.0 * uniform(&mut rng) - 1.0).collect();
            let bound = c.max_linear(&w, &lo, &hi, &mut breaks);
            let boxed: f64 = (0..f).map(|i| (w[i] * lo[i]).max(w[i] * hi[i])).sum();
            gained += usize::from(bound < boxed - 1e-9);
            for _ in 0..2000 {
                let x: Vec<f64> =
                    (0..f).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
                let dot = |a: &[f64]| a.iter().zip(&x).map(|(p, q)| p * q).sum::<f64>();
                if rows.iter().all(|r| dot(&r.coeffs) <= r.rhs) {
                    assert!(dot(&w) <= bound, "case {case}: {} > {bound}", dot(&w));
                }
            }
            // Parallel: w = 3a gives at most 3b, exactly up to the rounding margin.
            let a = &rows[0].coeffs;
            let w3: Vec<f64> = a.iter().map(|v| 3.0 * v).collect();
            let par = c.max_linear(&w3, &lo, &hi, &mut breaks);
            assert!(par >= 3.0 * rows[0].rhs, "case {case}");
            assert!(par <= 3.0 * rows[0].rhs + 1e-6, "case {case}: {par} vs {}", 3.0 * rows[0].rhs);
        }
        assert!(gained > 50, "the constraints never tightened a bound: {gained}");
    }

    #[test]
    fn points_are_moved_inside_with_a_margin() {
        let c = triangle();
        let y = c.inside(&[0.9, 0.8], &[0.0, 0.0], &[1.0, 1.0]).unwrap();
        assert!(y[0] + y[1] < 1.0 && y.iter().all(|v| (0.0..=1.0).contains(v)), "{y:?}");
        let (x0, x1) = (y[0] as f32 as f64, y[1] as f32 as f64);
        assert!(x0 + x1 <= 1.0);
        assert!(c.inside(&[0.9, 0.8], &[0.6, 0.6], &[1.0, 1.0]).is_none());
    }
}
