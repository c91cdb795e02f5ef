//! The relaxations of the activations: the one place that knows what a ReLU (or, later, a Tanh)
//! looks like between its pre-activation bounds `[l, u]`.
//!
//! A ReLU is exact when the unit is stable (`u ≤ 0`: zero; `l ≥ 0`: identity). An unstable unit
//! is bounded above by the chord through `(l, 0)` and `(u, u)` and below by `α·z` for any
//! `α ∈ [0, 1]`; CROWN's adaptive choice is `α = 1` when `u > −l`, else `0`.

use crate::rounding::{ABS, REL};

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
