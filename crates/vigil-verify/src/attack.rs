//! Counterexample search: uniform sampling and projected sign-gradient descent on the
//! property's unsafety `φ(x) = min_d max_{r∈d} g_r(x)` (an input is unsafe when `φ ≤ 0`), and
//! the float32 re-check every reported counterexample must pass. With input constraints every
//! point is moved into the polytope first (and after every descent step), and the re-check
//! tests the constraints on the f32 point too.

use crate::problem::Problem;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_nn::rng::uniform01;

/// A counterexample: full network input (f32 values, inside the box) and the network's f32
/// outputs there.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Counterexample {
    /// Every input of the network (fixed ones included), f32.
    pub inputs: Vec<f32>,
    /// The network's outputs at `inputs` by a float32 forward pass: in the unsafe region.
    pub outputs: Vec<f32>,
}

/// Rounds a real value inside `[lo, hi]` to an f32 inside it when one exists (else nearest).
#[inline]
fn f32_inside(v: f64, lo: f64, hi: f64) -> f32 {
    let mut x = v.clamp(lo, hi) as f32;
    if (x as f64) < lo {
        let up = x.next_up();
        if (up as f64) <= hi {
            x = up;
        }
    } else if (x as f64) > hi {
        let down = x.next_down();
        if (down as f64) >= lo {
            x = down;
        }
    }
    x
}

impl Problem {
    /// Checks a candidate (free dimensions, f64) with a plain float32 forward pass of the
    /// original network; returns the counterexample when the f32 outputs are unsafe.
    pub(crate) fn confirm(&self, free_x: &[f64]) -> Option<Counterexample> {
        let full = self.full_input(free_x);
        let input = self.property.input.bounds();
        let x: Vec<f32> =
            (0..full.len()).map(|i| f32_inside(full[i], input.lo()[i], input.hi()[i])).collect();
        // A counterexample must satisfy the input constraints as the f32 point it is.
        if !self.constraints.is_empty() {
            let xf: Vec<f64> = x.iter().map(|&v| v as f64).collect();
            if !self.property.input.contains_f64(&xf) {
                return None;
            }
        }
        let y = self.network.forward(&x).ok()?;
        if self.property.unsafe_region.contains(&y) {
            Some(Counterexample { inputs: x, outputs: y })
        } else {
            None
        }
    }

    /// `x` moved into the input polytope within `[lo, hi]` when it has constraints and that
    /// succeeds; `x` unchanged otherwise (and always for a plain box).
    fn moved_inside(&self, x: Vec<f64>, lo: &[f64], hi: &[f64]) -> Vec<f64> {
        if self.constraints.is_empty() {
            return x;
        }
        self.constraints.inside(&x, lo, hi).unwrap_or(x)
    }

    /// f64 unsafety at a point of the free dimensions.
    pub(crate) fn phi(&self, x: &[f64]) -> f64 {
        let g = self.rows_at(x, None);
        self.unsafety(&g).0
    }

    /// Projected sign-gradient descent on φ inside `[lo, hi]` from `start`. Returns the best
    /// point found and its φ.
    pub(crate) fn pgd(
        &self,
        lo: &[f64],
        hi: &[f64],
        start: &[f64],
        steps: usize,
    ) -> (Vec<f64>, f64) {
        let mut x = self.moved_inside(start.to_vec(), lo, hi);
        let mut active = Vec::new();
        let mut best = (x.clone(), f64::INFINITY);
        for step in 0..steps {
            let g = self.rows_at(&x, Some(&mut active));
            let (phi, row) = self.unsafety(&g);
            if phi < best.1 {
                best = (x.clone(), phi);
            }
            if phi <= 0.0 {
                break;
            }
            let grad = self.row_gradient(row, &active);
            // Step sizes shrink from a quarter of the box to a few hundredths.
            let frac = 0.25 * (0.85f64).powi(step as i32);
            for i in 0..x.len() {
                let w = hi[i] - lo[i];
                x[i] = (x[i] - frac * w * grad[i].signum()).clamp(lo[i], hi[i]);
            }
            x = self.moved_inside(x, lo, hi);
        }
        let phi = self.phi(&x);
        if phi < best.1 {
            best = (x, phi);
        }
        best
    }

    /// Samples `n` points of `[lo, hi]`, then descends from the `starts` best. Returns a
    /// confirmed counterexample, if any. Past `deadline` no more points are sampled (the clock
    /// is read every 64) and no descent is started: on a wide network the search takes a
    /// tenth of a second or more.
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn search(
        &self,
        lo: &[f64],
        hi: &[f64],
        n: usize,
        starts: usize,
        steps: usize,
        rng: &mut Xoshiro256PlusPlus,
        deadline: std::time::Instant,
    ) -> Option<Counterexample> {
        let late = || std::time::Instant::now() >= deadline;
        let f = lo.len();
        let mut scored: Vec<(f64, Vec<f64>)> = Vec::with_capacity(n + 1);
        let centre: Vec<f64> = (0..f).map(|i| 0.5 * (lo[i] + hi[i])).collect();
        let centre = self.moved_inside(centre, lo, hi);
        scored.push((self.phi(&centre), centre));
        for k in 0..n {
            if k % 64 == 63 && late() {
                break;
            }
            let x: Vec<f64> = (0..f).map(|i| lo[i] + (hi[i] - lo[i]) * uniform01(rng)).collect();
            let x = self.moved_inside(x, lo, hi);
            scored.push((self.phi(&x), x));
        }
        scored.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (phi, x) in &scored {
            if *phi > 0.0 {
                break;
            }
            if let Some(cex) = self.confirm(x) {
                return Some(cex);
            }
        }
        for (_, x) in scored.iter().take(starts) {
            if late() {
                break;
            }
            let (p, phi) = self.pgd(lo, hi, x, steps);
            if phi <= 0.0 {
                if let Some(cex) = self.confirm(&p) {
                    return Some(cex);
                }
            }
        }
        None
    }
}
