//! Exact 2-D geometry of the simulator: unicycle arcs, analytic ray casts and disk overlaps.
//!
//! Obstacles are kept as flat arrays (structure of arrays) so that the per-ray loops over them
//! are branch-free and vectorise.

use std::f64::consts::PI;

/// Stand-in for 1/0 in slab tests: finite, so `0 · INV_ZERO = 0` instead of NaN, and large
/// enough that any slab not containing the ray origin lies beyond every lidar range.
const INV_ZERO: f64 = 1e300;

/// Rounding slack for tangent rays: a ray that grazes a cylinder (discriminant zero in exact
/// arithmetic) must still see it although rounding may make the discriminant a hair negative.
const TANGENT_SLACK: f64 = 1e-12;

/// Obstacles as flat arrays: boxes `[x0, x1] × [y0, y1]` and cylinders `(cx, cy, r)`.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Obstacles {
    /// Left edge of each box.
    pub bx0: Vec<f64>,
    /// Bottom edge of each box.
    pub by0: Vec<f64>,
    /// Right edge of each box.
    pub bx1: Vec<f64>,
    /// Top edge of each box.
    pub by1: Vec<f64>,
    /// Centre x of each cylinder.
    pub cx: Vec<f64>,
    /// Centre y of each cylinder.
    pub cy: Vec<f64>,
    /// Radius of each cylinder.
    pub cr: Vec<f64>,
}

impl Obstacles {
    /// Adds the box `[x0, x1] × [y0, y1]`.
    pub fn push_box(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) {
        self.bx0.push(x0);
        self.by0.push(y0);
        self.bx1.push(x1);
        self.by1.push(y1);
    }

    /// Adds the cylinder of centre `(cx, cy)` and radius `r`.
    pub fn push_cylinder(&mut self, cx: f64, cy: f64, r: f64) {
        self.cx.push(cx);
        self.cy.push(cy);
        self.cr.push(r);
    }

    /// Number of boxes.
    pub fn boxes(&self) -> usize {
        self.bx0.len()
    }

    /// Number of cylinders.
    pub fn cylinders(&self) -> usize {
        self.cx.len()
    }
}

/// Wraps an angle to (−π, π].
#[inline]
pub fn wrap_angle(a: f64) -> f64 {
    let mut a = a % (2.0 * PI);
    if a > PI {
        a -= 2.0 * PI;
    } else if a <= -PI {
        a += 2.0 * PI;
    }
    a
}

/// Exact unicycle motion over `dt` at constant (v, ω): the robot follows an arc of radius
/// v/ω. Written as a chord of length `v·dt·sinc(ω·dt/2)` along the mean heading, which is exact
/// and stays accurate as ω → 0 (no division by ω).
#[inline]
pub fn arc(x: f64, y: f64, theta: f64, v: f64, w: f64, dt: f64) -> (f64, f64, f64) {
    let half = 0.5 * w * dt;
    let sinc = if half.abs() < 1e-6 {
        // Taylor series: the error is below 1e-25 here.
        1.0 - half * half / 6.0
    } else {
        libm::sin(half) / half
    };
    let chord = v * dt * sinc;
    let (s, c) = libm::sincos(theta + half);
    (x + chord * c, y + chord * s, wrap_angle(theta + w * dt))
}

#[inline(always)]
fn fmin(a: f64, b: f64) -> f64 {
    if a < b {
        a
    } else {
        b
    }
}

#[inline(always)]
fn fmax(a: f64, b: f64) -> f64 {
    if a > b {
        a
    } else {
        b
    }
}

/// Reciprocal of a direction component for slab tests (finite even for 0).
#[inline]
pub fn inv_dir(d: f64) -> f64 {
    if d == 0.0 {
        INV_ZERO
    } else {
        1.0 / d
    }
}

/// Distance along the unit ray `(px, py) + t·(dx, dy)` to the walls of the arena
/// `[−hw, hw] × [−hh, hh]`, for an origin inside the arena.
#[inline]
pub fn ray_walls(px: f64, py: f64, dx: f64, dy: f64, hw: f64, hh: f64) -> f64 {
    let tx = if dx > 0.0 {
        (hw - px) / dx
    } else if dx < 0.0 {
        (-hw - px) / dx
    } else {
        f64::INFINITY
    };
    let ty = if dy > 0.0 {
        (hh - py) / dy
    } else if dy < 0.0 {
        (-hh - py) / dy
    } else {
        f64::INFINITY
    };
    fmax(fmin(tx, ty), 0.0)
}

/// Nearest entry of the ray into any box, `best` if none is nearer. `ix, iy` are
/// [`inv_dir`] of the direction. A box that contains the origin is not seen (the ray starts
/// inside it, as with Unity raycasts).
#[inline]
pub fn ray_boxes(px: f64, py: f64, ix: f64, iy: f64, obs: &Obstacles, mut best: f64) -> f64 {
    let n = obs.bx0.len();
    let (bx0, bx1, by0, by1) = (&obs.bx0[..n], &obs.bx1[..n], &obs.by0[..n], &obs.by1[..n]);
    for j in 0..n {
        let tx1 = (bx0[j] - px) * ix;
        let tx2 = (bx1[j] - px) * ix;
        let ty1 = (by0[j] - py) * iy;
        let ty2 = (by1[j] - py) * iy;
        let enter = fmax(fmin(tx1, tx2), fmin(ty1, ty2));
        let exit = fmin(fmax(tx1, tx2), fmax(ty1, ty2));
        let hit = enter >= 0.0 && enter <= exit && enter < best;
        best = if hit { enter } else { best };
    }
    best
}

/// Nearest entry of the unit ray into any cylinder, `best` if none is nearer. A cylinder that
/// contains the origin is not seen.
#[inline]
pub fn ray_cylinders(px: f64, py: f64, dx: f64, dy: f64, obs: &Obstacles, mut best: f64) -> f64 {
    let n = obs.cx.len();
    let (cx, cy, cr) = (&obs.cx[..n], &obs.cy[..n], &obs.cr[..n]);
    for j in 0..n {
        let fx = px - cx[j];
        let fy = py - cy[j];
        let r2 = cr[j] * cr[j];
        let b = fx * dx + fy * dy;
        let c = fx * fx + fy * fy - r2;
        // Discriminant from the perpendicular offset (robust for tangent rays) rather than
        // b² − c, which cancels catastrophically.
        let qx = fx - b * dx;
        let qy = fy - b * dy;
        let disc = r2 - (qx * qx + qy * qy);
        let root = fmax(disc, 0.0).sqrt();
        // Nearer root c / (−b + √disc): the stable form of −b − √disc.
        let t = c / (root - b);
        let hit = c >= 0.0 && b < 0.0 && disc >= -TANGENT_SLACK * r2 && t < best;
        best = if hit { t } else { best };
    }
    best
}

/// Does the disk of radius `r` at `(px, py)` overlap any obstacle (touching is not overlap)?
#[inline]
pub fn disk_hits_obstacles(px: f64, py: f64, r: f64, obs: &Obstacles) -> bool {
    let r2 = r * r;
    let mut hit = false;
    for j in 0..obs.bx0.len() {
        let qx = px - px.clamp(obs.bx0[j], obs.bx1[j]);
        let qy = py - py.clamp(obs.by0[j], obs.by1[j]);
        hit |= qx * qx + qy * qy < r2;
    }
    for j in 0..obs.cx.len() {
        let fx = px - obs.cx[j];
        let fy = py - obs.cy[j];
        let rr = r + obs.cr[j];
        hit |= fx * fx + fy * fy < rr * rr;
    }
    hit
}

/// Does the disk leave the arena `[−hw, hw] × [−hh, hh]` (touching the wall is allowed)?
#[inline]
pub fn disk_hits_walls(px: f64, py: f64, r: f64, hw: f64, hh: f64) -> bool {
    px - r < -hw || px + r > hw || py - r < -hh || py + r > hh
}

/// Signed distance from a point to the nearest obstacle surface or wall (negative inside an
/// obstacle or outside the arena).
pub fn clearance(px: f64, py: f64, hw: f64, hh: f64, obs: &Obstacles) -> f64 {
    let mut d = fmin(fmin(hw - px, hw + px), fmin(hh - py, hh + py));
    for j in 0..obs.bx0.len() {
        // Signed distance to a box.
        let ex = fmax(obs.bx0[j] - px, px - obs.bx1[j]);
        let ey = fmax(obs.by0[j] - py, py - obs.by1[j]);
        let outside = (fmax(ex, 0.0).powi(2) + fmax(ey, 0.0).powi(2)).sqrt();
        let inside = fmin(fmax(ex, ey), 0.0);
        d = fmin(d, outside + inside);
    }
    for j in 0..obs.cx.len() {
        let dist = ((px - obs.cx[j]).powi(2) + (py - obs.cy[j]).powi(2)).sqrt() - obs.cr[j];
        d = fmin(d, dist);
    }
    d
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn arc_matches_the_closed_form() {
        let (x, y, th) = arc(0.3, -0.2, 0.7, 0.12, 1.0, 0.1);
        let r = 0.12 / 1.0;
        let ex = 0.3 + r * ((0.7f64 + 0.1).sin() - 0.7f64.sin());
        let ey = -0.2 - r * ((0.7f64 + 0.1).cos() - 0.7f64.cos());
        assert!((x - ex).abs() < 1e-15 && (y - ey).abs() < 1e-15);
        assert!((th - 0.8).abs() < 1e-15);
        let (x, y, _) = arc(0.0, 0.0, 0.0, 0.22, 0.0, 0.1);
        assert!((x - 0.022).abs() < 1e-15 && y == 0.0);
    }

    #[test]
    fn wrap_keeps_the_half_open_interval() {
        assert!((wrap_angle(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(-PI) - PI).abs() < 1e-12);
        assert!((wrap_angle(0.5) - 0.5).abs() < 1e-15);
    }

    #[test]
    fn clearance_is_signed() {
        let mut o = Obstacles::default();
        o.push_box(0.0, 0.0, 1.0, 1.0);
        assert!((clearance(0.5, 0.5, 2.0, 2.0, &o) + 0.5).abs() < 1e-12);
        assert!((clearance(1.3, 0.5, 2.0, 2.0, &o) - 0.3).abs() < 1e-12);
        assert!((clearance(1.3, 1.4, 2.0, 2.0, &o) - 0.5).abs() < 1e-12);
        assert!((clearance(-1.9, -1.0, 2.0, 2.0, &o) - 0.1).abs() < 1e-12);
    }
}
