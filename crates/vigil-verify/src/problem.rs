//! The verification problem: a network and a property turned into one chain of f64 affine
//! layers whose last layer computes the property's constraint rows `g_r(x) = c_r·N(x) − rhs_r`
//! (the paper's augmented network N′). A row *holds* when `g_r ≤ 0`; an input is unsafe when
//! every row of some disjunct holds.
//!
//! The chain acts on the **free** inputs only (dimensions whose interval has non-zero width);
//! fixed inputs are folded into the first layer's bias, so they are never split and never cost
//! anything.

use crate::polytope::Constraints;
use crate::VerifyError;
use std::ops::Range;
use vigil_nn::{Activation, Network};
use vigil_spec::Property;

/// One affine layer `z = W h + b` followed by its activation (ReLU, Tanh, Sigmoid or the
/// identity; `bounds/relax.rs` relaxes each).
#[derive(Clone, Debug)]
pub(crate) struct Layer {
    pub rows: usize,
    pub cols: usize,
    /// Row-major `rows × cols`.
    pub w: Vec<f64>,
    /// `|W|`, kept for the centre/radius forms and the rounding-error bounds.
    pub abs_w: Vec<f64>,
    pub b: Vec<f64>,
    pub activation: Activation,
    /// Magnitudes the rounding-error bounds scale with: `|W|` unless this layer is itself a
    /// rounded product (the merged constraint layer stores `|C|·|W|` here).
    pub err_w: Option<Vec<f64>>,
    /// Likewise for the bias: `|b|` plus the magnitudes of whatever was folded into it.
    pub err_b: Vec<f64>,
}

impl Layer {
    fn new(rows: usize, cols: usize, w: Vec<f64>, b: Vec<f64>, activation: Activation) -> Layer {
        debug_assert_eq!(w.len(), rows * cols);
        let abs_w = w.iter().map(|v| v.abs()).collect();
        let err_b = b.iter().map(|v| v.abs()).collect();
        Layer { rows, cols, w, abs_w, b, activation, err_w: None, err_b }
    }

    #[inline]
    pub fn err_row(&self, i: usize) -> &[f64] {
        match &self.err_w {
            Some(e) => &e[i * self.cols..(i + 1) * self.cols],
            None => self.abs_row(i),
        }
    }

    #[inline]
    pub fn row(&self, i: usize) -> &[f64] {
        &self.w[i * self.cols..(i + 1) * self.cols]
    }

    #[inline]
    pub fn abs_row(&self, i: usize) -> &[f64] {
        &self.abs_w[i * self.cols..(i + 1) * self.cols]
    }
}

/// A network and a property compiled for bounding.
#[derive(Clone, Debug)]
pub struct Problem {
    pub(crate) layers: Vec<Layer>,
    /// Indices (into the network's inputs) of the free dimensions, in order.
    pub(crate) free: Vec<usize>,
    /// The full input vector with fixed dimensions at their value (free ones at the box centre).
    pub(crate) template: Vec<f64>,
    /// Root box over the free dimensions.
    pub(crate) root_lo: Vec<f64>,
    pub(crate) root_hi: Vec<f64>,
    /// Row ranges of each disjunct of the unsafe region.
    pub(crate) disjuncts: Vec<Range<usize>>,
    /// The property's linear input constraints over the free dimensions (none for a box).
    pub(crate) constraints: Constraints,
    /// The original network and property: counterexamples are re-checked on them.
    pub(crate) network: Network,
    pub(crate) property: Property,
}

impl Problem {
    /// The checks of [`Problem::new`] without compiling anything: dimensions, a non-empty
    /// unsafe region, finite non-empty intervals. Cheap, so that a list of properties can be
    /// checked before time is spent on any of them. Every activation of `vigil_nn` (ReLU,
    /// Tanh, Sigmoid, identity) has a relaxation, so none is refused.
    pub fn check(network: &Network, property: &Property) -> Result<(), VerifyError> {
        property.check_dims(network.inputs(), network.outputs())?;
        let name = || vigil_nn::text::excerpt(&property.name);
        let region = &property.unsafe_region;
        if region.disjuncts().is_empty() {
            return Err(VerifyError::Property {
                name: name(),
                message: "the unsafe region has no disjuncts".into(),
            });
        }
        // One meaning everywhere: the estimator refuses to sample an empty polytope, and a
        // violation (a fraction of its volume) is not defined on it; so is the verifier.
        if property.input.is_proven_empty() {
            return Err(VerifyError::Property {
                name: name(),
                message: "no point of the input box satisfies the input constraints (the \
                          polytope is empty): there is no violation to bound"
                    .into(),
            });
        }
        let input = property.input.bounds();
        for i in 0..input.dim() {
            let (l, h) = (input.lo()[i], input.hi()[i]);
            if !(l.is_finite() && h.is_finite()) || l > h {
                return Err(VerifyError::Property {
                    name: name(),
                    message: format!("input {i} has an empty or non-finite interval [{l}, {h}]"),
                });
            }
        }
        Ok(())
    }

    /// Compiles `property` against `network`. Errors on mismatched dimensions, an empty
    /// unsafe region or a bad input box ([`Problem::check`]).
    ///
    /// A disjunct with no rows (VNN-LIB: a term of the normal form with no output constraint,
    /// or a file with no `Y` assertion) holds for every output: the whole box is unsafe. It
    /// becomes the one row `0·y − 1 ≤ 0`, which holds everywhere, so the ordinary machinery
    /// proves the box unsafe and reports a counterexample re-checked by a forward pass.
    pub fn new(network: &Network, property: &Property) -> Result<Problem, VerifyError> {
        Self::check(network, property)?;
        let region = &property.unsafe_region;
        let input = property.input.bounds();

        // f32 -> f64 is exact; everything after this is f64 with the error bounds of
        // `crate::bounds`.
        let mut layers: Vec<Layer> = network
            .layers()
            .iter()
            .map(|l| {
                Layer::new(
                    l.outputs,
                    l.inputs,
                    l.weight.iter().map(|&v| v as f64).collect(),
                    l.bias.iter().map(|&v| v as f64).collect(),
                    l.activation,
                )
            })
            .collect();

        // Normalisation x' = (x - mean) / std folded into layer 0 in f64.
        if let Some(norm) = network.normalization() {
            let first = &mut layers[0];
            let cols = first.cols;
            let mut err_b = first.err_b.clone();
            for o in 0..first.rows {
                let mut shift = 0.0;
                for i in 0..cols {
                    let w = first.w[o * cols + i] / norm.std[i] as f64;
                    first.w[o * cols + i] = w;
                    shift += w * norm.mean[i] as f64;
                    err_b[o] += (w * norm.mean[i] as f64).abs();
                }
                first.b[o] -= shift;
            }
            let mut folded =
                Layer::new(first.rows, cols, first.w.clone(), first.b.clone(), first.activation);
            folded.err_b = err_b;
            *first = folded;
        }

        // The property rows as the last affine layer, merged into the network's last layer
        // when that one is linear (identity); after a ReLU, Tanh or Sigmoid output layer they
        // are a layer of their own.
        let n_out = network.outputs();
        let mut c = Vec::new();
        let mut rhs = Vec::new();
        let mut disjuncts = Vec::new();
        for conj in region.disjuncts() {
            let start = rhs.len();
            for row in &conj.rows {
                c.extend_from_slice(&row.coeffs);
                rhs.push(row.rhs);
            }
            if conj.rows.is_empty() {
                // Always true: 0·y ≤ 1, i.e. g = −1 ≤ 0 (exact in every rounding mode).
                c.extend(std::iter::repeat_n(0.0, n_out));
                rhs.push(1.0);
            }
            disjuncts.push(start..rhs.len());
        }
        let m = rhs.len();
        let last = layers.last().expect("a network has at least one layer");
        if last.activation != Activation::Identity {
            let b = rhs.iter().map(|r| -r).collect();
            layers.push(Layer::new(m, n_out, c, b, Activation::Identity));
        } else {
            let last = layers.pop().expect("non-empty");
            let mut w = vec![0.0; m * last.cols];
            let mut b = vec![0.0; m];
            let mut ew = vec![0.0; m * last.cols];
            let mut eb = vec![0.0; m];
            for r in 0..m {
                let cr = &c[r * n_out..(r + 1) * n_out];
                for (o, &co) in cr.iter().enumerate() {
                    if co == 0.0 {
                        continue;
                    }
                    let range = r * last.cols..(r + 1) * last.cols;
                    for (acc, &wv) in w[range.clone()].iter_mut().zip(last.row(o)) {
                        *acc += co * wv;
                    }
                    for (acc, &wv) in ew[range].iter_mut().zip(last.err_row(o)) {
                        *acc += co.abs() * wv;
                    }
                    b[r] += co * last.b[o];
                    eb[r] += co.abs() * last.err_b[o];
                }
                b[r] -= rhs[r];
                eb[r] += rhs[r].abs();
            }
            let mut merged = Layer::new(m, last.cols, w, b, Activation::Identity);
            merged.err_w = Some(ew);
            merged.err_b = eb;
            layers.push(merged);
        }

        // Fixed inputs folded into the first layer.
        let free = input.free_dims();
        let template: Vec<f64> =
            (0..input.dim()).map(|i| 0.5 * (input.lo()[i] + input.hi()[i])).collect();
        {
            let first = &layers[0];
            let nf = free.len();
            let mut w = vec![0.0; first.rows * nf];
            let mut ew = vec![0.0; first.rows * nf];
            let mut b = first.b.clone();
            let mut eb = first.err_b.clone();
            for o in 0..first.rows {
                let row = first.row(o);
                let erow = first.err_row(o);
                let mut fi = 0;
                for (i, &wv) in row.iter().enumerate() {
                    if fi < nf && free[fi] == i {
                        w[o * nf + fi] = wv;
                        ew[o * nf + fi] = erow[i];
                        fi += 1;
                    } else {
                        b[o] += wv * input.lo()[i];
                        eb[o] += erow[i] * input.lo()[i].abs();
                    }
                }
            }
            let mut reduced = Layer::new(first.rows, nf, w, b, first.activation);
            reduced.err_w = Some(ew);
            reduced.err_b = eb;
            layers[0] = reduced;
        }

        let root_lo = free.iter().map(|&i| input.lo()[i]).collect();
        let root_hi = free.iter().map(|&i| input.hi()[i]).collect();
        let constraints = Constraints::new(property, &free);
        Ok(Problem {
            layers,
            free,
            template,
            root_lo,
            root_hi,
            constraints,
            disjuncts,
            network: network.clone(),
            property: property.clone(),
        })
    }

    /// Number of free input dimensions (the dimension of every box).
    pub fn free_dims(&self) -> usize {
        self.free.len()
    }

    /// Number of constraint rows over all disjuncts.
    pub fn rows(&self) -> usize {
        self.layers.last().map(|l| l.rows).unwrap_or(0)
    }

    /// The full network input for a point of the free dimensions.
    pub fn full_input(&self, free_x: &[f64]) -> Vec<f64> {
        let mut x = self.template.clone();
        for (&i, &v) in self.free.iter().zip(free_x) {
            x[i] = v;
        }
        // Fixed dims take their exact value (lo == hi).
        for i in 0..x.len() {
            if self.property.input.bounds().lo()[i] == self.property.input.bounds().hi()[i] {
                x[i] = self.property.input.bounds().lo()[i];
            }
        }
        x
    }

    /// `min over disjuncts of max over its rows of g_r`: ≤ 0 exactly when `rows` are unsafe.
    pub(crate) fn unsafety(&self, g: &[f64]) -> (f64, usize) {
        let mut best = (f64::INFINITY, 0);
        for range in &self.disjuncts {
            let (mut worst, mut arg) = (f64::NEG_INFINITY, range.start);
            for r in range.clone() {
                if g[r] > worst {
                    worst = g[r];
                    arg = r;
                }
            }
            if worst < best.0 {
                best = (worst, arg);
            }
        }
        best
    }

    /// Forward pass in f64 over the free dimensions, returning the row values `g`. Records
    /// into `slopes` (when given) the derivative of every ReLU, Tanh and Sigmoid unit at this
    /// point, layer by layer (1 or 0 for a ReLU: its pattern).
    pub(crate) fn rows_at(&self, x: &[f64], mut slopes: Option<&mut Vec<f64>>) -> Vec<f64> {
        if let Some(a) = slopes.as_deref_mut() {
            a.clear();
        }
        let mut h = x.to_vec();
        for layer in &self.layers {
            let mut z: Vec<f64> = (0..layer.rows)
                .map(|i| layer.row(i).iter().zip(&h).map(|(w, v)| w * v).sum::<f64>() + layer.b[i])
                .collect();
            if layer.activation == Activation::Relu {
                for v in z.iter_mut() {
                    let on = *v > 0.0;
                    if let Some(a) = slopes.as_deref_mut() {
                        a.push(if on { 1.0 } else { 0.0 });
                    }
                    if !on {
                        *v = 0.0;
                    }
                }
            } else if let Some(kind) = crate::bounds::Squash::of(layer.activation) {
                for v in z.iter_mut() {
                    *v = kind.f(*v);
                    if let Some(a) = slopes.as_deref_mut() {
                        a.push(kind.df_from_value(*v));
                    }
                }
            }
            h = z;
        }
        h
    }

    /// Gradient of row `r` with respect to the free inputs at the unit derivatives `slopes`
    /// recorded by [`Problem::rows_at`].
    pub(crate) fn row_gradient(&self, r: usize, slopes: &[f64]) -> Vec<f64> {
        let last = self.layers.len() - 1;
        let mut g = self.layers[last].row(r).to_vec();
        let mut offset = slopes.len();
        for k in (0..last).rev() {
            let layer = &self.layers[k];
            if layer.activation == Activation::Relu {
                offset -= layer.rows;
                for (j, v) in g.iter_mut().enumerate() {
                    // Zeroed, not multiplied, so that the ReLU path keeps its bits (no −0).
                    if slopes[offset + j] == 0.0 {
                        *v = 0.0;
                    }
                }
            } else if layer.activation != Activation::Identity {
                offset -= layer.rows;
                for (j, v) in g.iter_mut().enumerate() {
                    *v *= slopes[offset + j];
                }
            }
            let mut next = vec![0.0; layer.cols];
            for (j, &gj) in g.iter().enumerate() {
                if gj != 0.0 {
                    for (n, &w) in next.iter_mut().zip(layer.row(j)) {
                        *n += gj * w;
                    }
                }
            }
            g = next;
        }
        g
    }
}
