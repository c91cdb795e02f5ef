//! Interval bound propagation (IBP, Gowal et al. 2018) with gradients: lower bounds of linear
//! functions `C·y` of a network's outputs over input boxes, and the gradient of a loss of those
//! bounds with respect to the parameters — what certified training minimises.
//!
//! A box is carried as a centre `c` and a radius `r ≥ 0`. A dense layer maps them to
//! `W·c + b` and `|W|·r`; a monotone activation `f` to the centre and radius of
//! `[f(c − r), f(c + r)]`. The specification `C` (m × outputs) is folded into an identity last
//! layer (`C·W`, `C·b`), so the bound of `C·y` is computed from the last hidden layer's box and
//! is tighter than `C` applied to the output box (the "elision" of the last layer). Everything
//! is in f32: these are training signals, not proofs — `vigil-verify` proves, with outward
//! rounding, what the trained network does.

use crate::backward::{multiply_by_derivative, Gradients};
use crate::linalg::{matmul, View};
use crate::network::{Activation, Network};
use crate::NnError;

/// One layer of the propagated network: a real layer, or the last one with the
/// specification folded in.
#[derive(Clone, Debug, Default)]
struct Step {
    inputs: usize,
    outputs: usize,
    weight: Vec<f32>,
    abs_weight: Vec<f32>,
    bias: Vec<f32>,
    activation: Option<Activation>,
    /// The layer's input box and, for an activation, its output's lower and upper ends.
    centre_in: Vec<f32>,
    radius_in: Vec<f32>,
    lower_out: Vec<f32>,
    upper_out: Vec<f32>,
}

/// What [`Network::spec_lower_bounds`] records for [`Network::spec_lower_bounds_backward`];
/// reuse one tape across calls to avoid allocation.
#[derive(Clone, Debug, Default)]
pub struct IntervalTape {
    boxes: usize,
    /// m × outputs, row-major.
    spec: Vec<f32>,
    /// Whether the specification was folded into the last layer (an identity one) or applied
    /// after it as a layer of its own.
    folded: bool,
    steps: Vec<Step>,
    lower: Vec<f32>,
    centre: Vec<f32>,
    radius: Vec<f32>,
    scratch: Vec<f32>,
}

impl Network {
    /// Lower bounds of `spec · y(x)` over each of `boxes` input boxes `[lo, hi]` (boxes ×
    /// inputs each, raw inputs: the network's normalisation is applied), for the `m` rows of
    /// `spec` (m × outputs). Returns boxes × m bounds and records what
    /// [`Network::spec_lower_bounds_backward`] needs.
    pub fn spec_lower_bounds<'t>(
        &self,
        lo: &[f32],
        hi: &[f32],
        boxes: usize,
        spec: &[f32],
        tape: &'t mut IntervalTape,
    ) -> Result<&'t [f32], NnError> {
        let (n_in, k) = (self.inputs(), self.outputs());
        if lo.len() != boxes * n_in || hi.len() != lo.len() {
            return Err(NnError::Shape(format!(
                "expected {boxes} × {n_in} lower and upper ends, got {} and {}",
                lo.len(),
                hi.len()
            )));
        }
        if spec.is_empty() || !spec.len().is_multiple_of(k) {
            return Err(NnError::Shape(format!(
                "a specification has rows of {k} coefficients, got {} values",
                spec.len()
            )));
        }
        if let Some(i) =
            lo.iter().zip(hi).position(|(l, h)| l.partial_cmp(h).is_none_or(|o| o.is_gt()))
        {
            return Err(NnError::Shape(format!(
                "box {} input {}: lower end {} is not at most the upper end {}",
                i / n_in,
                i % n_in,
                lo[i],
                hi[i]
            )));
        }
        let m = spec.len() / k;
        tape.boxes = boxes;
        tape.spec.clear();
        tape.spec.extend_from_slice(spec);
        self.load_steps(m, tape);
        // The input box, normalised.
        tape.centre.clear();
        tape.radius.clear();
        for (l, h) in lo.iter().zip(hi) {
            tape.centre.push(0.5 * (l + h));
            tape.radius.push(0.5 * (h - l));
        }
        if let Some(norm) = self.normalization() {
            for (c, r) in tape.centre.chunks_exact_mut(n_in).zip(tape.radius.chunks_exact_mut(n_in))
            {
                for j in 0..n_in {
                    c[j] = (c[j] - norm.mean[j]) / norm.std[j];
                    r[j] /= norm.std[j].abs();
                }
            }
        }
        let IntervalTape { steps, centre, radius, .. } = tape;
        for step in steps.iter_mut() {
            step.centre_in.clone_from(centre);
            step.radius_in.clone_from(radius);
            let (i, o) = (step.inputs, step.outputs);
            centre.resize(boxes * o, 0.0);
            radius.resize(boxes * o, 0.0);
            let rows = |d| View::rows(d, i);
            matmul(
                boxes,
                o,
                i,
                centre,
                false,
                rows(&step.centre_in),
                View::transposed(&step.weight, i),
            );
            matmul(
                boxes,
                o,
                i,
                radius,
                false,
                rows(&step.radius_in),
                View::transposed(&step.abs_weight, i),
            );
            for row in centre.chunks_exact_mut(o) {
                row.iter_mut().zip(&step.bias).for_each(|(v, b)| *v += b);
            }
            if let Some(act) = step.activation {
                step.lower_out.clear();
                step.upper_out.clear();
                for (c, r) in centre.iter_mut().zip(radius.iter_mut()) {
                    let (l, u) = (act.apply(*c - *r), act.apply(*c + *r));
                    step.lower_out.push(l);
                    step.upper_out.push(u);
                    *c = 0.5 * (u + l);
                    *r = 0.5 * (u - l);
                }
            }
        }
        tape.lower.clear();
        tape.lower.extend(tape.centre.iter().zip(&tape.radius).map(|(c, r)| c - r));
        Ok(&tape.lower)
    }

    /// Adds to `grads` the gradient of a loss whose gradient with respect to the bounds of the
    /// last [`Network::spec_lower_bounds`] call is `grad_lower` (boxes × m).
    pub fn spec_lower_bounds_backward(
        &self,
        tape: &mut IntervalTape,
        grad_lower: &[f32],
        grads: &mut Gradients,
    ) -> Result<(), NnError> {
        if grad_lower.len() != tape.lower.len() || tape.steps.is_empty() {
            return Err(NnError::Shape(format!(
                "expected {} bound gradients after a spec_lower_bounds pass, got {}",
                tape.lower.len(),
                grad_lower.len()
            )));
        }
        if grads.layers.len() != self.layers().len() {
            return Err(NnError::Shape("gradients were made for another network".into()));
        }
        let boxes = tape.boxes;
        let IntervalTape {
            steps, centre: d_centre, radius: d_radius, scratch, spec, folded, ..
        } = tape;
        // lower = c − r.
        d_centre.clear();
        d_centre.extend_from_slice(grad_lower);
        d_radius.clear();
        d_radius.extend(grad_lower.iter().map(|g| -g));
        let last = self.layers().len() - 1;
        for (s, step) in steps.iter().enumerate().rev() {
            let (i, o) = (step.inputs, step.outputs);
            if let Some(act) = step.activation {
                // c = (u + l)/2, r = (u − l)/2 with l = f(c_z − r_z), u = f(c_z + r_z).
                let mut d_low: Vec<f32> =
                    d_centre.iter().zip(d_radius.iter()).map(|(c, r)| 0.5 * (c - r)).collect();
                let mut d_up: Vec<f32> =
                    d_centre.iter().zip(d_radius.iter()).map(|(c, r)| 0.5 * (c + r)).collect();
                multiply_by_derivative(act, &step.lower_out, &mut d_low);
                multiply_by_derivative(act, &step.upper_out, &mut d_up);
                for ((c, r), (l, u)) in
                    d_centre.iter_mut().zip(d_radius.iter_mut()).zip(d_low.iter().zip(&d_up))
                {
                    *c = l + u;
                    *r = u - l;
                }
            }
            // The step's own parameter gradients: from the centre W·c + b and the radius |W|·r.
            let mut gw = vec![0.0f32; o * i];
            matmul(
                o,
                i,
                boxes,
                &mut gw,
                false,
                View::transposed(d_centre, o),
                View::rows(&step.centre_in, i),
            );
            scratch.resize(o * i, 0.0);
            matmul(
                o,
                i,
                boxes,
                scratch,
                false,
                View::transposed(d_radius, o),
                View::rows(&step.radius_in, i),
            );
            for ((g, r), w) in gw.iter_mut().zip(scratch.iter()).zip(&step.weight) {
                *g += r * sign(*w);
            }
            let mut gb = vec![0.0f32; o];
            for row in d_centre.chunks_exact(o) {
                gb.iter_mut().zip(row).for_each(|(g, d)| *g += d);
            }
            if s == last && *folded {
                // The step is C·W and C·b: W's gradient is Cᵀ·(its gradient), b's Cᵀ·(its).
                let (gw_l, gb_l) = &mut grads.layers[last];
                let layer = &self.layers()[last];
                let (k, h) = (layer.outputs, layer.inputs);
                matmul(k, h, o, gw_l, true, View::transposed(spec, k), View::rows(&gw, h));
                matmul(k, 1, o, gb_l, true, View::transposed(spec, k), View::rows(&gb, 1));
            } else if s <= last {
                let (gw_l, gb_l) = &mut grads.layers[s];
                gw_l.iter_mut().zip(&gw).for_each(|(a, b)| *a += b);
                gb_l.iter_mut().zip(&gb).for_each(|(a, b)| *a += b);
            }
            if s > 0 {
                // Into the step's input box: W ᵀ for the centre, |W|ᵀ for the radius.
                scratch.resize(boxes * i, 0.0);
                matmul(
                    boxes,
                    i,
                    o,
                    scratch,
                    false,
                    View::rows(d_centre, o),
                    View::rows(&step.weight, i),
                );
                std::mem::swap(d_centre, scratch);
                scratch.resize(boxes * i, 0.0);
                matmul(
                    boxes,
                    i,
                    o,
                    scratch,
                    false,
                    View::rows(d_radius, o),
                    View::rows(&step.abs_weight, i),
                );
                std::mem::swap(d_radius, scratch);
            }
        }
        Ok(())
    }

    /// The propagated layers for an `m`-row specification held in `tape.spec`.
    fn load_steps(&self, m: usize, tape: &mut IntervalTape) {
        let layers = self.layers();
        let last = layers.len() - 1;
        tape.folded = layers[last].activation == Activation::Identity;
        let count = if tape.folded { layers.len() } else { layers.len() + 1 };
        tape.steps.resize_with(count, Step::default);
        for (s, step) in tape.steps.iter_mut().enumerate() {
            step.weight.clear();
            step.bias.clear();
            if s < last || (s == last && !tape.folded) {
                let l = &layers[s];
                step.weight.extend_from_slice(&l.weight);
                step.bias.extend_from_slice(&l.bias);
                (step.inputs, step.outputs) = (l.inputs, l.outputs);
                step.activation = (l.activation != Activation::Identity).then_some(l.activation);
            } else {
                // C·W and C·b of the last layer, or C itself after a non-identity last layer.
                let k = self.outputs();
                let (h, w, b): (usize, &[f32], Option<&[f32]>) = if tape.folded {
                    let l = &layers[last];
                    (l.inputs, &l.weight, Some(&l.bias))
                } else {
                    (k, &[], None)
                };
                (step.inputs, step.outputs) = (h, m);
                step.activation = None;
                if tape.folded {
                    step.weight.resize(m * h, 0.0);
                    matmul(
                        m,
                        h,
                        k,
                        &mut step.weight,
                        false,
                        View::rows(&tape.spec, k),
                        View::rows(w, h),
                    );
                    let bias = b.expect("folded");
                    step.bias.extend(tape.spec.chunks_exact(k).map(|row| dot_f32(row, bias)));
                } else {
                    step.weight.extend_from_slice(&tape.spec);
                    step.bias.resize(m, 0.0);
                }
            }
            step.abs_weight.clear();
            step.abs_weight.extend(step.weight.iter().map(|w| w.abs()));
        }
    }
}

/// `Σ a·b`, accumulated in f64.
fn dot_f32(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum::<f64>() as f32
}

/// ∂|w|/∂w, 0 at 0.
fn sign(w: f32) -> f32 {
    if w > 0.0 {
        1.0
    } else if w < 0.0 {
        -1.0
    } else {
        0.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{Init, Normalization, Workspace};
    use rand_core::SeedableRng;

    fn boxes(n_in: usize, count: usize, width: f32) -> (Vec<f32>, Vec<f32>) {
        let centre: Vec<f32> =
            (0..n_in * count).map(|i| ((i * 37 % 17) as f32 / 8.0) - 1.0).collect();
        let half: Vec<f32> = (0..n_in * count).map(|i| width * (1 + i % 3) as f32).collect();
        let lo = centre.iter().zip(&half).map(|(c, h)| c - h).collect();
        let hi = centre.iter().zip(&half).map(|(c, h)| c + h).collect();
        (lo, hi)
    }

    fn spec(m: usize, k: usize) -> Vec<f32> {
        (0..m * k).map(|i| ((i * 13 % 5) as f32 - 2.0) / 2.0).collect()
    }

    fn networks() -> Vec<Network> {
        let mut relu =
            Network::random(&[4, 9, 7, 3], Activation::Relu, Activation::Identity, Init::Xavier, 3);
        let norm = Normalization { mean: vec![0.1, -0.2, 0.3, 0.0], std: vec![0.5, 2.0, 1.5, 1.0] };
        relu.set_normalization(Some(norm)).unwrap();
        vec![
            relu,
            Network::random(&[4, 8, 6, 3], Activation::Tanh, Activation::Identity, Init::Xavier, 4),
            Network::random(&[4, 6, 3], Activation::Sigmoid, Activation::Tanh, Init::Xavier, 5),
        ]
    }

    #[test]
    fn bounds_hold_at_sampled_points_and_are_exact_on_a_point() {
        for net in networks() {
            let (lo, hi) = boxes(4, 6, 0.2);
            let c = spec(5, 3);
            let mut tape = IntervalTape::default();
            let lower = net.spec_lower_bounds(&lo, &hi, 6, &c, &mut tape).unwrap().to_vec();
            let mut ws = Workspace::default();
            let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(7);
            for b in 0..6 {
                for _ in 0..500 {
                    let x: Vec<f32> = (0..4)
                        .map(|j| {
                            let u = crate::rng::uniform01(&mut rng) as f32;
                            lo[b * 4 + j] + u * (hi[b * 4 + j] - lo[b * 4 + j])
                        })
                        .collect();
                    let y = net.forward_one(&x, &mut ws).unwrap().to_vec();
                    for r in 0..5 {
                        let v = dot_f32(&c[r * 3..(r + 1) * 3], &y);
                        assert!(
                            lower[b * 5 + r] <= v + 1e-5,
                            "box {b} row {r}: {} > {v}",
                            lower[b * 5 + r]
                        );
                    }
                }
            }
            // A box of zero width: the bound is the value.
            let x = &lo[..4];
            let point = net.spec_lower_bounds(x, x, 1, &c, &mut tape).unwrap().to_vec();
            let y = net.forward_one(x, &mut ws).unwrap().to_vec();
            for r in 0..5 {
                let v = dot_f32(&c[r * 3..(r + 1) * 3], &y);
                assert!((point[r] - v).abs() < 1e-5 * (1.0 + v.abs()), "{} vs {v}", point[r]);
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        for net in networks() {
            let (lo, hi) = boxes(4, 5, 0.05);
            let c = spec(4, 3);
            let weights: Vec<f32> = (0..5 * 4).map(|i| ((i * 7 % 9) as f32 - 4.0) / 4.0).collect();
            let loss = |n: &Network| -> f64 {
                let mut t = IntervalTape::default();
                let l = n.spec_lower_bounds(&lo, &hi, 5, &c, &mut t).unwrap();
                l.iter().zip(&weights).map(|(a, b)| *a as f64 * *b as f64).sum()
            };
            let mut tape = IntervalTape::default();
            net.spec_lower_bounds(&lo, &hi, 5, &c, &mut tape).unwrap();
            let mut grads = Gradients::zeros_like(&net);
            net.spec_lower_bounds_backward(&mut tape, &weights, &mut grads).unwrap();
            // Small steps: ReLU bounds have kinks wherever an end of a unit's range crosses 0.
            let h = 1e-4f32;
            for layer in 0..net.layers().len() {
                let n_w = net.layers()[layer].weight.len();
                for idx in [0, 1, n_w / 2, n_w - 1] {
                    let mut plus = net.clone();
                    let mut minus = net.clone();
                    plus.layers_mut().nth(layer).unwrap().0[idx] += h;
                    minus.layers_mut().nth(layer).unwrap().0[idx] -= h;
                    let numeric = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
                    let analytic = grads.layers[layer].0[idx] as f64;
                    assert!(
                        (numeric - analytic).abs() < 1e-2 * (1.0 + numeric.abs()),
                        "layer {layer} w[{idx}]: {numeric} vs {analytic}"
                    );
                }
                for idx in 0..net.layers()[layer].bias.len() {
                    let mut plus = net.clone();
                    let mut minus = net.clone();
                    plus.layers_mut().nth(layer).unwrap().1[idx] += h;
                    minus.layers_mut().nth(layer).unwrap().1[idx] -= h;
                    let numeric = (loss(&plus) - loss(&minus)) / (2.0 * h as f64);
                    let analytic = grads.layers[layer].1[idx] as f64;
                    assert!(
                        (numeric - analytic).abs() < 1e-2 * (1.0 + numeric.abs()),
                        "layer {layer} b[{idx}]: {numeric} vs {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let net = &networks()[0];
        let mut tape = IntervalTape::default();
        assert!(net.spec_lower_bounds(&[0.0; 4], &[0.0; 3], 1, &[1.0; 3], &mut tape).is_err());
        assert!(net.spec_lower_bounds(&[0.0; 4], &[1.0; 4], 1, &[1.0; 2], &mut tape).is_err());
        let e = net.spec_lower_bounds(&[1.0; 4], &[0.0; 4], 1, &[1.0; 3], &mut tape).unwrap_err();
        assert!(e.to_string().contains("not at most"), "{e}");
    }
}
