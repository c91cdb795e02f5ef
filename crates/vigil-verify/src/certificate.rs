//! The public box-certificate API: what the verifier proves about one box and about the
//! points in it, for tests and tools (the branch and bound uses the same classification,
//! `crate::classify`).

use crate::bounds::{Method, RowBounds, Scratch};
use crate::classify::Outcome;
use crate::problem::Problem;
use crate::Options;

/// What a certificate proves about a box or a point.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Proven safe: no output there lies in the unsafe region.
    Safe,
    /// Proven unsafe: every output there lies in the unsafe region.
    Unsafe,
    /// Neither is proven.
    Undecided,
}

/// What the verifier proves about one box (see [`Problem::certify`]).
#[derive(Clone, Debug)]
pub struct BoxCertificate {
    /// What is proven about the whole box.
    pub decision: Decision,
    /// A lower bound on the fraction of the box proven safe.
    pub safe_fraction: f64,
    /// A lower bound on the fraction of the box proven unsafe.
    pub unsafe_fraction: f64,
    /// Sound lower bounds of each constraint row `g_r = c·y − rhs` over the box.
    pub row_lower: Vec<f64>,
    /// Sound upper bounds of each constraint row over the box.
    pub row_upper: Vec<f64>,
    lo: Vec<f64>,
    hi: Vec<f64>,
    lo_fn: Vec<f64>,
    hi_fn: Vec<f64>,
    disjuncts: Vec<std::ops::Range<usize>>,
    linear: bool,
}

impl BoxCertificate {
    /// What the certificate proves about a point of the box (free dimensions; inside the
    /// input polytope, for a property with input constraints: [`Problem::certify`]).
    pub fn at(&self, x: &[f64]) -> Decision {
        match self.decision {
            Decision::Undecided if self.linear => {}
            whole => return whole,
        }
        let f = self.lo.len();
        let fc = f + 1;
        let t: Vec<f64> = (0..f)
            .map(|i| {
                let c = 0.5 * (self.lo[i] + self.hi[i]);
                let r = (self.hi[i] - c).max(c - self.lo[i]) * (1.0 + 4.0 * f64::EPSILON);
                if r > 0.0 {
                    (x[i] - c) / r
                } else {
                    0.0
                }
            })
            .collect();
        let eval = |fun: &[f64]| -> f64 {
            let mut v = fun[f];
            for i in 0..f {
                v += fun[i] * t[i];
            }
            v
        };
        // Only the regions the volume fractions count, with a margin for this evaluation's
        // own rounding.
        let safe = self.disjuncts.iter().all(|d| {
            d.clone()
                .any(|r| self.row_upper[r] > 0.0 && eval(&self.lo_fn[r * fc..(r + 1) * fc]) > 1e-9)
        });
        if safe {
            return Decision::Safe;
        }
        let unsafe_ = self.disjuncts.iter().any(|d| {
            d.clone().all(|r| {
                self.row_upper[r] <= 0.0 || eval(&self.hi_fn[r * fc..(r + 1) * fc]) < -1e-9
            })
        });
        if unsafe_ {
            return Decision::Unsafe;
        }
        Decision::Undecided
    }
}

impl Problem {
    /// Bounds one box (free dimensions) and returns what it proves: the building block of the
    /// branch and bound, exposed for tests and tools. For a property with input constraints,
    /// what it proves about a box that straddles the polytope's border holds on the box's
    /// points inside the polytope (the property's input set; `crate::polytope`), not on the
    /// rest of the box. Bounded as phase 1 bounds boxes (with
    /// [`Options::decision_alpha_iters`] slope rounds) when `opts.stop_at_decision` is set, as
    /// phase 2 does (with [`Options::alpha_iters`]) otherwise.
    pub fn certify(&self, lo: &[f64], hi: &[f64], opts: &Options) -> BoxCertificate {
        let mut s = Scratch::default();
        let mut rb = RowBounds::default();
        let alpha =
            if opts.stop_at_decision { opts.decision_alpha_iters } else { opts.alpha_iters };
        let outcome = self.evaluate(lo, hi, opts, alpha, &mut s, &mut rb);
        let (decision, safe_fraction, unsafe_fraction) = match outcome {
            // `evaluate` does not look at the input constraints, so it never says `Empty`;
            // were it to, no input there is unsafe.
            Outcome::Safe | Outcome::Empty => (Decision::Safe, 1.0, 0.0),
            Outcome::Unsafe => (Decision::Unsafe, 0.0, 1.0),
            Outcome::Undecided { safe, unsafe_, .. } => (Decision::Undecided, safe, unsafe_),
        };
        BoxCertificate {
            decision,
            safe_fraction,
            unsafe_fraction,
            row_lower: rb.lo.clone(),
            row_upper: rb.hi.clone(),
            lo: lo.to_vec(),
            hi: hi.to_vec(),
            lo_fn: rb.lo_fn,
            hi_fn: rb.hi_fn,
            disjuncts: self.disjuncts.clone(),
            linear: opts.method == Method::Linear,
        }
    }

    /// The root box over the free dimensions.
    pub fn root_box(&self) -> (Vec<f64>, Vec<f64>) {
        (self.root_lo.clone(), self.root_hi.clone())
    }

    /// The property's unsafety at a point of the free dimensions (f64 forward pass): `≤ 0`
    /// means unsafe.
    pub fn unsafety_at(&self, x: &[f64]) -> f64 {
        self.phi(x)
    }
}

impl Problem {
    /// The constraint rows `g_r(x) = c_r·N(x) − rhs_r` at a point of the free dimensions (f64
    /// forward pass); row `r` holds when `g_r ≤ 0`.
    pub fn rows_at_point(&self, x: &[f64]) -> Vec<f64> {
        self.rows_at(x, None)
    }
}
