//! Helpers shared by the integration tests (included with `mod common;`).
#![allow(dead_code)]

use vigil_env::{NavEnv, TaskConfig};

/// A task with the given extra TOML (arena contents, overrides) in a 4 × 4 m arena.
pub fn task(extra: &str, terminal: bool) -> NavEnv {
    let text = format!(
        "name = \"test\"\n[episode]\nterminal = {terminal}\n[arena]\nwidth = 4.0\nheight = 4.0\n{extra}"
    );
    NavEnv::new(TaskConfig::from_toml_str(&text, "test").unwrap()).unwrap()
}

/// Reference ray cast, written independently of the simulator: intersection of the ray with
/// every edge segment of the walls and boxes, and the quadratic formula for cylinders. Ignores
/// obstacles that contain the origin.
pub fn reference_range(env: &NavEnv, px: f64, py: f64, angle: f64) -> f64 {
    let (dx, dy) = (angle.cos(), angle.sin());
    let cfg = env.config();
    let (hw, hh) = (cfg.arena.width / 2.0, cfg.arena.height / 2.0);
    let mut best = f64::INFINITY;
    let mut seg = |ax: f64, ay: f64, bx: f64, by: f64| {
        // Solve p + t d = a + s (b − a), t >= 0, s in [0, 1].
        let (ex, ey) = (bx - ax, by - ay);
        let den = dx * ey - dy * ex;
        if den.abs() < 1e-15 {
            return;
        }
        let (wx, wy) = (ax - px, ay - py);
        let t = (wx * ey - wy * ex) / den;
        let s = (wx * dy - wy * dx) / den;
        if t >= 0.0 && (-1e-12..=1.0 + 1e-12).contains(&s) && t < best {
            best = t;
        }
    };
    seg(-hw, -hh, hw, -hh);
    seg(hw, -hh, hw, hh);
    seg(hw, hh, -hw, hh);
    seg(-hw, hh, -hw, -hh);
    let o = env.obstacles();
    for j in 0..o.boxes() {
        let (x0, y0, x1, y1) = (o.bx0[j], o.by0[j], o.bx1[j], o.by1[j]);
        if px > x0 && px < x1 && py > y0 && py < y1 {
            continue;
        }
        seg(x0, y0, x1, y0);
        seg(x1, y0, x1, y1);
        seg(x1, y1, x0, y1);
        seg(x0, y1, x0, y0);
    }
    for j in 0..o.cylinders() {
        let (fx, fy, r) = (px - o.cx[j], py - o.cy[j], o.cr[j]);
        let c = fx * fx + fy * fy - r * r;
        if c < 0.0 {
            continue;
        }
        let b = fx * dx + fy * dy;
        let disc = b * b - c;
        if disc >= 0.0 {
            let t = -b - disc.sqrt();
            if t >= 0.0 && t < best {
                best = t;
            }
        }
    }
    best
}
