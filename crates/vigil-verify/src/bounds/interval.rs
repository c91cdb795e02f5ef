//! Layer 1: interval arithmetic in centre/radius form through every layer.

use super::relax::{squash_interval, Squash};
use super::Scratch;
use crate::problem::Problem;
use crate::rounding::{ABS, REL};
use vigil_nn::Activation;

/// What the interval pass leaves for the later passes, and its own buffers.
#[derive(Default)]
pub(crate) struct Intervals {
    /// Per layer: centre and radius of the pre-activations.
    pub c: Vec<Vec<f64>>,
    pub r: Vec<Vec<f64>>,
    /// Per layer, the error-bound vector `v_k = err_w_k · max|h_{k−1}| + err_b_k`.
    pub errv: Vec<Vec<f64>>,
    /// Post-activation centre and radius of the layer being processed.
    hc: Vec<f64>,
    hr: Vec<f64>,
}

impl Problem {
    /// Interval bounds of every layer's pre-activations, plus the error vectors `errv`.
    pub(super) fn interval_pass(&self, s: &mut Scratch) {
        let nl = self.layers.len();
        let iv = &mut s.intervals;
        iv.c.resize(nl, Vec::new());
        iv.r.resize(nl, Vec::new());
        iv.errv.resize(nl, Vec::new());
        s.pre_lo.resize(nl - 1, Vec::new());
        s.pre_hi.resize(nl - 1, Vec::new());
        iv.hc.clone_from(&s.ctr);
        iv.hr.clone_from(&s.rad);
        for (k, layer) in self.layers.iter().enumerate() {
            let (zc, zr, ev) = (&mut iv.c[k], &mut iv.r[k], &mut iv.errv[k]);
            zc.clear();
            zr.clear();
            ev.clear();
            let (hc, hr) = (&iv.hc, &iv.hr);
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
                iv.hc.clear();
                iv.hr.clear();
                for i in 0..layer.rows {
                    let (l, u) = (zc[i] - zr[i], zc[i] + zr[i]);
                    // Only the post-activation takes the polytope's cut: `c`, `r` stay the
                    // box's (the symbolic pass reads layer 0's centre as its constant).
                    let (l, u) = super::cut_bounds(&s.cut_lo, &s.cut_hi, k, i, l, u);
                    let (l, u) = match layer.activation {
                        Activation::Relu => (l.max(0.0), u.max(0.0)),
                        Activation::Identity => (l, u),
                        // Increasing: [f(l), f(u)], rounded outward.
                        Activation::Tanh | Activation::Sigmoid => {
                            let kind = Squash::of(layer.activation).expect("an S-shaped unit");
                            squash_interval(kind, l, u)
                        }
                    };
                    iv.hc.push(0.5 * (l + u));
                    iv.hr.push(0.5 * (u - l) * (1.0 + 4.0 * f64::EPSILON) + ABS);
                }
            }
        }
    }
}
