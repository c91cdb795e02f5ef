//! The relaxations of the activations: the one place that knows what a ReLU, a Tanh or a
//! Sigmoid looks like between its pre-activation bounds `[l, u]`.
//!
//! A ReLU is exact when the unit is stable (`u ≤ 0`: zero; `l ≥ 0`: identity). An unstable unit
//! is bounded above by the chord through `(l, 0)` and `(u, u)` and below by `α·z` for any
//! `α ∈ [0, 1]`; CROWN's adaptive choice is `α = 1` when `u > −l`, else `0`.
//!
//! Tanh and Sigmoid ([`Squash`]) are S-shaped: increasing, convex on `z ≤ 0`, concave on
//! `z ≥ 0`, with `f'` largest at 0, and point-symmetric about `(0, f(0))`. Each unit gets a fixed
//! lower and upper line (CROWN's choices, [`squash_unit`]); see [`squash_upper`] for the upper
//! line and why it is sound, and the lower line is the upper line of the reflected unit.

use crate::rounding::{ABS, REL};
use vigil_nn::Activation;

/// A ReLU unit as back-substitution uses it: `α·z ≤ relu(z) ≤ upper_slope·z + upper_shift`.
#[derive(Clone, Copy, Debug)]
pub(crate) struct ReluUnit {
    pub upper_slope: f64,
    /// Includes the margin that keeps the rounded chord above the ReLU.
    pub upper_shift: f64,
    /// CROWN's adaptive lower slope (the default when slopes are not optimised).
    pub lower_slope: f64,
    /// 1 for an unstable unit (whose lower slope is free), 0 for a stable one.
    pub unstable: f64,
}

/// CROWN's adaptive lower slope of an unstable unit: the one whose line is closer to the ReLU.
#[inline]
pub(crate) fn adaptive_slope(l: f64, u: f64) -> f64 {
    if u > -l {
        1.0
    } else {
        0.0
    }
}

/// The chord of the ReLU over `[l, u]` (`l < 0 < u`): `(slope, shift)`, the shift raised by
/// `REL·u + ABS` so that rounding in the slope cannot push the line below the ReLU.
#[inline]
pub(crate) fn chord(l: f64, u: f64) -> (f64, f64) {
    let slope = u / (u - l);
    (slope, -slope * l + REL * u + ABS)
}

/// The relaxation of a ReLU with pre-activation bounds `[l, u]` for back-substitution.
#[inline]
pub(crate) fn relu_unit(l: f64, u: f64) -> ReluUnit {
    if u <= 0.0 {
        ReluUnit { upper_slope: 0.0, upper_shift: 0.0, lower_slope: 0.0, unstable: 0.0 }
    } else if l >= 0.0 {
        ReluUnit { upper_slope: 1.0, upper_shift: 0.0, lower_slope: 1.0, unstable: 0.0 }
    } else {
        let (upper_slope, upper_shift) = chord(l, u);
        ReluUnit { upper_slope, upper_shift, lower_slope: adaptive_slope(l, u), unstable: 1.0 }
    }
}

/// The relaxation of `h = relu(z)` in the forward symbolic pass, where `z` lies between a lower
/// function `L(t)` with range `[l_lo, l_hi]` and an upper function `U(t)` with range
/// `[u_lo, u_hi]` (`ranges`), and `[l, u]` are the unit's concrete bounds. Returns
/// `(l_scale, l_shift, u_scale, u_shift)` with `l_scale·L + l_shift ≤ h ≤ u_scale·U + u_shift`;
/// `u_centre` is `U` at the box centre, where the tighter of two upper lines is picked.
#[inline]
pub(crate) fn relu_symbolic(l: f64, u: f64, ranges: [f64; 4], u_centre: f64) -> [f64; 4] {
    if u <= 0.0 {
        return [0.0; 4];
    }
    if l >= 0.0 {
        return [1.0, 0.0, 1.0, 0.0];
    }
    let [l_lo, l_hi, u_lo, u_hi] = ranges;
    // Upper: relu(z) <= relu(U(t)) <= chord of relu over U's range, or relu(z) <= chord over
    // [l, u] applied to z <= U(t); the one lower at the box centre.
    let s_z = u / (u - l);
    let at_z = s_z * (u_centre - l);
    let (u_scale, u_shift) = if u_lo >= 0.0 {
        (1.0, 0.0)
    } else {
        let sl = u_hi / (u_hi - u_lo);
        if sl * (u_centre - u_lo) <= at_z {
            (sl, -sl * u_lo + REL * u_hi + ABS)
        } else {
            (s_z, -s_z * l + REL * u + ABS)
        }
    };
    // Lower: relu(z) >= relu(L(t)) >= a·L(t), slope parallel to the chord.
    let (l_scale, l_shift) = if l_hi <= 0.0 {
        (0.0, 0.0)
    } else if l_lo >= 0.0 {
        (1.0, 0.0)
    } else {
        (l_hi / (l_hi - l_lo), 0.0)
    };
    [l_scale, l_shift, u_scale, u_shift]
}

/// The value at `z` of the linear network a row's bound is tight on: the unit's lower line
/// `α·z` when the row used it (`uses_lower`), else its upper chord (without the rounding
/// margin: this drives slope gradients, it bounds nothing).
#[inline]
pub(crate) fn relaxed_value(l: f64, u: f64, z: f64, uses_lower: bool, alpha: f64) -> f64 {
    if u <= 0.0 {
        0.0
    } else if l >= 0.0 {
        z
    } else if uses_lower {
        alpha * z
    } else {
        let sl = u / (u - l);
        sl * (z - l)
    }
}

/// An S-shaped activation the verifier relaxes with lines: Tanh or Sigmoid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Squash {
    Tanh,
    Sigmoid,
}

impl Squash {
    /// The S-shaped activation `a` is, if any.
    #[inline]
    pub(crate) fn of(a: Activation) -> Option<Squash> {
        match a {
            Activation::Tanh => Some(Squash::Tanh),
            Activation::Sigmoid => Some(Squash::Sigmoid),
            Activation::Relu | Activation::Identity => None,
        }
    }

    fn activation(self) -> Activation {
        match self {
            Squash::Tanh => Activation::Tanh,
            Squash::Sigmoid => Activation::Sigmoid,
        }
    }

    /// `f(z)` in f64 (libm: within a few ulp, far inside the `REL` margins).
    #[inline]
    pub(crate) fn f(self, z: f64) -> f64 {
        self.activation().apply_f64(z)
    }

    /// `f'` from the value `h = f(z)`: `1 − h²` or `h(1 − h)`; absolute error a few ulp.
    #[inline]
    pub(crate) fn df_from_value(self, h: f64) -> f64 {
        match self {
            Squash::Tanh => (1.0 - h * h).max(0.0),
            Squash::Sigmoid => (h * (1.0 - h)).max(0.0),
        }
    }

    /// `f(0)`: the centre of symmetry, `f(z) = 2·f(0) − f(−z)`.
    #[inline]
    fn centre(self) -> f64 {
        match self {
            Squash::Tanh => 0.0,
            Squash::Sigmoid => 0.5,
        }
    }

    /// `f'(0) = max f'` (exact in binary).
    #[inline]
    fn max_slope(self) -> f64 {
        match self {
            Squash::Tanh => 1.0,
            Squash::Sigmoid => 0.25,
        }
    }

    /// The range of `f`: `f(ℝ) ⊂ [lo, hi]`.
    #[inline]
    fn range(self) -> (f64, f64) {
        match self {
            Squash::Tanh => (-1.0, 1.0),
            Squash::Sigmoid => (0.0, 1.0),
        }
    }
}

/// Interval bounds of `f(z)` for `z ∈ [l, u]`: `f` is increasing, so `[f(l), f(u)]`, widened by
/// a bound on libm's error and kept inside the range of `f` (which also covers infinite or NaN
/// end points).
#[inline]
pub(crate) fn squash_interval(kind: Squash, l: f64, u: f64) -> (f64, f64) {
    let (lo_r, hi_r) = kind.range();
    let (fl, fu) = (kind.f(l), kind.f(u));
    let lo = fl - (REL * fl.abs() + ABS);
    let hi = fu + (REL * fu.abs() + ABS);
    // `max`/`min` return the other operand for a NaN, i.e. the range.
    (lo.max(lo_r), hi.min(hi_r))
}

/// A Tanh or Sigmoid unit: `lower_slope·z + lower_shift ≤ f(z) ≤ upper_slope·z + upper_shift`
/// for every real `z ∈ [l, u]`, in exact arithmetic on these f64 numbers (the rounding margins
/// are in the shifts). Both slopes are ≥ 0, as the symbolic pass needs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct SquashUnit {
    pub lower_slope: f64,
    pub lower_shift: f64,
    pub upper_slope: f64,
    pub upper_shift: f64,
}

/// The relaxation of a Tanh or Sigmoid unit with pre-activation bounds `[l, u]`.
///
/// The lower line is the upper line of the reflected unit: with `c = f(0)`,
/// `f(z) = 2c − f(−z)`, so `f(w) ≤ s·w + t` on `[−u, −l]` gives `f(z) ≥ s·z + (2c − t)` on
/// `[l, u]` (the rounding of `2c − t` is subtracted). These lines are fixed: the α-optimisation
/// of back-substitution moves ReLU lower slopes only, so it does not apply to these units.
///
/// Degenerate ranges (`l == u`, or a width below `1e−9` of the magnitudes, where a chord's
/// slope would be all rounding) and non-finite ones get the constant lines `[f(l), f(u)]`
/// (sound for any range: `f` is increasing), whose loss is at most `f'·(u − l)`.
pub(crate) fn squash_unit(kind: Squash, l: f64, u: f64) -> SquashUnit {
    let constant = |l: f64, u: f64| {
        let (lo, hi) = squash_interval(kind, l, u);
        SquashUnit { lower_slope: 0.0, lower_shift: lo, upper_slope: 0.0, upper_shift: hi }
    };
    if !(l.is_finite() && u.is_finite()) || u - l <= 1e-9 * l.abs().max(u.abs()).max(1.0) {
        return constant(l, u);
    }
    let (upper_slope, upper_shift) = squash_upper(kind, l, u);
    let (s, t) = squash_upper(kind, -u, -l);
    let two_c = 2.0 * kind.centre();
    let lower_shift = (two_c - t) - (REL * (two_c + t.abs()) + ABS);
    let unit = SquashUnit { lower_slope: s, lower_shift, upper_slope, upper_shift };
    let finite = [s, lower_shift, upper_slope, upper_shift].iter().all(|v| v.is_finite());
    if finite {
        unit
    } else {
        constant(l, u)
    }
}

/// An upper line `(slope, shift)` of `f` on `[l, u]` (`l < u`, both finite), CROWN's choice:
///
/// - `u ≤ 0` (`f` convex there): the chord through `(l, f(l))` and `(u, f(u))`;
/// - `l ≥ 0` (`f` concave): the tangent at the midpoint, above `f` on the whole concave part;
/// - `l < 0 < u`: the line through `(l, f(l))` with slope `f'(d)` for a `d ∈ [0, u]` with
///   `d ≤ d*`, the point where the line from `(l, f(l))` touches `f` — the chord when `u ≤ d*`.
///
/// Why the straddling line is sound: write `h(z) = (f(z) − f(l))/(z − l)` for the slope of the
/// secant from `l`; a line through `(l, f(l))` with slope `s` is above `f` on `[l, u]` exactly
/// when `s ≥ max h` over `(l, u]`. `h` increases while `f'(z) > h(z)` and then decreases, and
/// it is largest at `d*`, where `f'(d*) = h(d*)` (`d* > 0`). A point `d ≥ 0` passes the test
/// `f'(d)·(d − l) − (f(d) − f(l)) > τ` only if `d < d*` (`τ` exceeds the rounding error of the
/// test), and then `f'(d) ≥ f'(d*) = max h` since `f'` decreases on `z ≥ 0`; `d = 0` is always
/// valid because `f'(0) = max f'`. When the test passes at `u`, `u < d*` and the chord (slope
/// `h(u) = max h`) is used. Bisection keeps its lower end valid and returns it.
///
/// Rounding: each line is a slope `ŝ` (computed with an absolute error of a few ulp of
/// `max(1, |ŝ|)`, or for a chord an error whose product with `u − l` is a few ulp of
/// `|f(l)| + |f(u)|`) through an anchor `(a, f(a))`; the shift `f(a) − ŝ·a` gets
/// `REL·(|f(a)| + |f(l)| + |f(u)| + (1 + ŝ)·(u − l) + |ŝ·a|) + ABS` added, which bounds, with
/// a factor above 10⁵ to spare, the errors of `f(a)`, of `ŝ·a` and of the subtraction, and the
/// slope's error times `|z − a| ≤ u − l`. So the f64 line is above the real `f` on `[l, u]`.
pub(crate) fn squash_upper(kind: Squash, l: f64, u: f64) -> (f64, f64) {
    let (fl, fu) = (kind.f(l), kind.f(u));
    let (slope, anchor, fa) = if u <= 0.0 {
        ((fu - fl) / (u - l), l, fl)
    } else if l >= 0.0 {
        let m = 0.5 * (l + u);
        let fm = kind.f(m);
        (kind.df_from_value(fm), m, fm)
    } else {
        // The test `f'(d)·(d − l) − (f(d) − f(l)) > τ` (see above).
        let tangent_below = |d: f64, fd: f64| {
            let lhs = kind.df_from_value(fd) * (d - l);
            let rhs = fd - fl;
            // f' has an absolute error of a few ulp, times d − l: hence the (d − l) term.
            lhs - rhs > REL * (1.0 + lhs.abs() + fd.abs() + fl.abs() + (d - l))
        };
        if tangent_below(u, fu) {
            ((fu - fl) / (u - l), l, fl)
        } else {
            let (mut lo, mut hi, mut f_lo) = (0.0f64, u, kind.centre());
            // A relative precision of 1e−6 in d: the slope is then within ~1e−6 of the
            // tangent's; at most 60 halvings of any finite range.
            for _ in 0..60 {
                if hi - lo <= 1e-6 * hi {
                    break;
                }
                let mid = 0.5 * (lo + hi);
                let f_mid = kind.f(mid);
                if tangent_below(mid, f_mid) {
                    lo = mid;
                    f_lo = f_mid;
                } else {
                    hi = mid;
                }
            }
            let s = if lo == 0.0 { kind.max_slope() } else { kind.df_from_value(f_lo) };
            (s, l, fl)
        }
    };
    // Clamping a slope that rounding made negative only moves it towards the true one (≥ 0).
    let slope = slope.max(0.0);
    let prod = slope * anchor;
    let margin =
        REL * (fa.abs() + fl.abs() + fu.abs() + (1.0 + slope) * (u - l) + prod.abs()) + ABS;
    (slope, (fa - prod) + margin)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::SeedableRng;
    use rand_xoshiro::Xoshiro256PlusPlus;
    use vigil_nn::rng::uniform01;

    /// Random ranges of every kind: narrow, wide, saturated, all negative, all positive,
    /// straddling 0, touching 0, and points.
    fn ranges(rng: &mut Xoshiro256PlusPlus) -> Vec<(f64, f64)> {
        let mut out = vec![
            (0.0, 0.0),
            (-3.0, -3.0),
            (0.0, 1.0),
            (-1.0, 0.0),
            (-1e6, 1e6),
            (-1e6, -1e5),
            (1e5, 1e6),
            (-40.0, 35.0),
            (-1e-12, 1e-12),
            (-800.0, 800.0),
            (1.0, 1.0 + 1e-12),
        ];
        for _ in 0..4000 {
            let centre = 12.0 * (2.0 * uniform01(rng) - 1.0);
            // Widths from 1e−10 to 1e3, log-uniform.
            let width = 10f64.powf(-10.0 + 13.0 * uniform01(rng));
            let l = centre - width * uniform01(rng);
            out.push((l, l + width));
        }
        out
    }

    #[test]
    fn squash_lines_and_intervals_bound_the_function() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(21);
        for kind in [Squash::Tanh, Squash::Sigmoid] {
            for (l, u) in ranges(&mut rng) {
                let unit = squash_unit(kind, l, u);
                let (lo, hi) = squash_interval(kind, l, u);
                assert!(unit.lower_slope >= 0.0 && unit.upper_slope >= 0.0, "{kind:?} [{l}, {u}]");
                for q in 0..200 {
                    // End points, then random points of [l, u].
                    let z = match q {
                        0 => l,
                        1 => u,
                        _ => (l + (u - l) * uniform01(&mut rng)).clamp(l, u),
                    };
                    let f = kind.f(z);
                    let below = unit.lower_slope * z + unit.lower_shift;
                    let above = unit.upper_slope * z + unit.upper_shift;
                    assert!(
                        below <= f && f <= above,
                        "{kind:?} [{l}, {u}] at {z}: {below} ≤ {f} ≤ {above}"
                    );
                    assert!(lo <= f && f <= hi, "{kind:?} [{l}, {u}] at {z}: {f} ∉ [{lo}, {hi}]");
                }
            }
        }
    }

    /// The lines are tight where the function is nearly linear: on a range of width `w` the
    /// gap between them is O(w²) (`|f''| ≤ 0.77` for tanh, `0.1` for the sigmoid), plus the
    /// rounding margins (~1e−9 each).
    #[test]
    fn squash_lines_are_tight_on_narrow_ranges() {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(22);
        for kind in [Squash::Tanh, Squash::Sigmoid] {
            for _ in 0..2000 {
                let w = 10f64.powf(-6.0 + 5.0 * uniform01(&mut rng));
                let l = 6.0 * (2.0 * uniform01(&mut rng) - 1.0);
                let u = l + w;
                let unit = squash_unit(kind, l, u);
                for z in [l, 0.5 * (l + u), u] {
                    let gap = (unit.upper_slope - unit.lower_slope) * z
                        + (unit.upper_shift - unit.lower_shift);
                    assert!(gap <= 2.0 * w * w + 4e-8, "{kind:?} [{l}, {u}] at {z}: gap {gap}");
                }
            }
        }
    }

    #[test]
    fn squash_cases_pick_the_expected_lines() {
        // Concave part: the lower line is the chord, exact at both ends up to the margins.
        let unit = squash_unit(Squash::Tanh, 0.5, 2.0);
        let chord = (2f64.tanh() - 0.5f64.tanh()) / 1.5;
        assert!((unit.lower_slope - chord).abs() < 1e-12, "{unit:?}");
        // ... and the upper line the tangent at the midpoint 1.25.
        assert!((unit.upper_slope - (1.0 - 1.25f64.tanh().powi(2))).abs() < 1e-12, "{unit:?}");
        // Symmetric straddling range of tanh: the lines are reflections of each other.
        let unit = squash_unit(Squash::Tanh, -3.0, 3.0);
        assert_eq!(unit.lower_slope, unit.upper_slope);
        assert!((unit.lower_shift + unit.upper_shift).abs() < 1e-8, "{unit:?}");
        // The upper line passes through (l, f(l)) and touches tanh at d* > 0 with
        // f'(d*) = (f(d*) − f(l))/(d* − l): its slope is within 1e−5 of that tangent's.
        let s = unit.upper_slope;
        let d = (1.0 - s).sqrt().atanh();
        let secant = (d.tanh() + 3f64.tanh()) / (d + 3.0);
        assert!(s >= secant && s - secant < 1e-5, "slope {s} vs the tangent's {secant}");
        // Straddling range with u well below d* (≈ −l/2 near 0): the chord is valid and used.
        let unit = squash_unit(Squash::Sigmoid, -0.2, 0.05);
        let chord = (Squash::Sigmoid.f(0.05) - Squash::Sigmoid.f(-0.2)) / 0.25;
        assert!((unit.upper_slope - chord).abs() < 1e-12, "{unit:?}");
        // Saturated: the interval is the range, the lines stay sound and nearly flat.
        assert_eq!(squash_interval(Squash::Tanh, -1e6, 1e6), (-1.0, 1.0));
        assert_eq!(squash_interval(Squash::Sigmoid, -1e6, -1e5).0, 0.0);
        let unit = squash_unit(Squash::Sigmoid, 1e5, 1e6);
        assert!(unit.lower_slope < 1e-12 && unit.upper_slope < 1e-12, "{unit:?}");
        // A point: the constant lines [f(l), f(l)] (up to the margins).
        let unit = squash_unit(Squash::Tanh, 0.3, 0.3);
        assert_eq!((unit.lower_slope, unit.upper_slope), (0.0, 0.0));
        assert!((unit.upper_shift - 0.3f64.tanh()).abs() < 1e-9);
        // Non-finite bounds: the range.
        let unit = squash_unit(Squash::Tanh, f64::NEG_INFINITY, 1.0);
        assert_eq!((unit.lower_shift, unit.lower_slope), (-1.0, 0.0));
    }
}
