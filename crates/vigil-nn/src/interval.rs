//! Bounds of linear functions `C·y` of a network's outputs over input boxes, with gradients
//! with respect to the parameters — what certified training minimises. Two methods
//! ([`SpecBound`]):
//!
//! - **Interval bound propagation** (IBP, Gowal et al. 2018). A box is carried as a centre `c`
//!   and a radius `r ≥ 0`. A dense layer maps them to `W·c + b` and `|W|·r`; a monotone
//!   activation `f` to the centre and radius of `[f(c − r), f(c + r)]`.
//! - **CROWN-IBP** (Zhang et al. 2020): IBP's pre-activation bounds for the hidden layers, then
//!   one linear (CROWN) back-substitution of `C·y` to the input: each ReLU is bounded by the
//!   lines through its range (the chord above, slope 0 or 1 below), each Tanh or Sigmoid by a
//!   chord and a tangent on one side of 0, by two lines of its smaller end slope across it.
//!   The bound is the larger of this and IBP's, both sound, so it is never looser than IBP;
//!   its gradient flows through the one that is larger, the linear one also through the
//!   relaxation's dependence on the IBP ranges.
//!
//! The specification `C` (m × outputs) is folded into an identity last layer (`C·W`, `C·b`), so
//! the bound of `C·y` is computed from the last hidden layer's box and is tighter than `C`
//! applied to the output box (the "elision" of the last layer). Everything is in f32: these are
//! training signals, not proofs — `vigil-verify` proves, with outward rounding, what the
//! trained network does.

use crate::backward::{multiply_by_derivative, Gradients};
use crate::linalg::{matmul, View};
use crate::network::{Activation, Network};
use crate::NnError;
use std::borrow::Cow;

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
    /// The layer's input box and, for an activation, the ends of its pre-activation range
    /// and of its output's.
    centre_in: Vec<f32>,
    radius_in: Vec<f32>,
    lower_pre: Vec<f32>,
    upper_pre: Vec<f32>,
    lower_out: Vec<f32>,
    upper_out: Vec<f32>,
}

/// How [`Network::spec_lower_bounds`] bounds the specification (`"ibp"`, `"crown-ibp"` in
/// configuration files).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub enum SpecBound {
    /// Interval bound propagation.
    #[default]
    #[serde(rename = "ibp")]
    Interval,
    /// The larger of CROWN-IBP's linear bound and IBP's.
    #[serde(rename = "crown-ibp")]
    CrownInterval,
}

/// CROWN-IBP's coefficients at one hidden step, boxes·m × the step's outputs: on its output
/// (before the activation's relaxation) and on its pre-activation (after); and the
/// relaxation's lower and upper line of each unit in each box (boxes × outputs).
#[derive(Clone, Debug, Default)]
struct CrownStep {
    on_output: Vec<f32>,
    on_pre: Vec<f32>,
    lines: Vec<[Line; 2]>,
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
    method: SpecBound,
    /// CROWN-IBP: the hidden steps' coefficients, those on the (normalised) input, and the
    /// two bounds whose larger one is `lower`.
    crown: Vec<CrownStep>,
    crown_input: Vec<f32>,
    crown_lower: Vec<f32>,
    interval_lower: Vec<f32>,
    lower: Vec<f32>,
    centre: Vec<f32>,
    radius: Vec<f32>,
    scratch: Vec<f32>,
}

impl Network {
    /// Lower bounds of `spec · y(x)` over each of `boxes` input boxes `[lo, hi]` (boxes ×
    /// inputs each, raw inputs: the network's normalisation is applied), for the `m` rows of
    /// `spec` (m × outputs), by `method`. Returns boxes × m bounds and records what
    /// [`Network::spec_lower_bounds_backward`] needs.
    pub fn spec_lower_bounds<'t>(
        &self,
        lo: &[f32],
        hi: &[f32],
        boxes: usize,
        spec: &[f32],
        method: SpecBound,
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
        tape.method = method;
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
                step.lower_pre.clear();
                step.upper_pre.clear();
                step.lower_out.clear();
                step.upper_out.clear();
                for (c, r) in centre.iter_mut().zip(radius.iter_mut()) {
                    step.lower_pre.push(*c - *r);
                    step.upper_pre.push(*c + *r);
                    let (l, u) = (act.apply(*c - *r), act.apply(*c + *r));
                    step.lower_out.push(l);
                    step.upper_out.push(u);
                    *c = 0.5 * (u + l);
                    *r = 0.5 * (u - l);
                }
            }
        }
        tape.interval_lower.clear();
        tape.interval_lower.extend(tape.centre.iter().zip(&tape.radius).map(|(c, r)| c - r));
        tape.lower.clone_from(&tape.interval_lower);
        if tape.has_crown() {
            crown_lower(tape);
            tape.lower.iter_mut().zip(&tape.crown_lower).for_each(|(l, c)| *l = l.max(*c));
        }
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
        // The gradient goes to whichever bound was the larger one (IBP's on a tie).
        let mut grad_interval = Cow::Borrowed(grad_lower);
        let crown = if tape.has_crown() {
            let grad_interval = grad_interval.to_mut();
            let mut grad_crown = vec![0.0; grad_lower.len()];
            for ((gi, gc), (i, c)) in grad_interval
                .iter_mut()
                .zip(grad_crown.iter_mut())
                .zip(tape.interval_lower.iter().zip(&tape.crown_lower))
            {
                if c > i {
                    (*gi, *gc) = (0.0, *gi);
                }
            }
            Some(crown_backward(tape, &grad_crown))
        } else {
            None
        };
        let IntervalTape {
            steps, centre: d_centre, radius: d_radius, scratch, spec, folded, ..
        } = tape;
        // lower = c − r.
        d_centre.clear();
        d_centre.extend_from_slice(&grad_interval);
        d_radius.clear();
        d_radius.extend(grad_interval.iter().map(|g| -g));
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
                // CROWN-IBP's relaxation depends on the pre-activation range c ∓ r.
                if let Some(c) = &crown {
                    let (d_l, d_u) = &c.pre[s];
                    for ((dc, dr), (l, u)) in
                        d_centre.iter_mut().zip(d_radius.iter_mut()).zip(d_l.iter().zip(d_u))
                    {
                        *dc += l + u;
                        *dr += u - l;
                    }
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
            if let Some(c) = &crown {
                let (cw, cb) = &c.params[s];
                gw.iter_mut().zip(cw).for_each(|(g, d)| *g += d);
                gb.iter_mut().zip(cb).for_each(|(g, d)| *g += d);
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

impl IntervalTape {
    /// Whether the last pass bounded by CROWN-IBP too (it needs a hidden layer to relax).
    fn has_crown(&self) -> bool {
        self.method == SpecBound::CrownInterval && self.steps.len() > 1
    }
}

/// A line `slope·z + intercept` bounding an activation over a pre-activation range `[l, u]`
/// from below or above, with the derivatives of slope and intercept with respect to `l` and
/// `u`.
#[derive(Clone, Copy, Debug, Default)]
struct Line {
    slope: f32,
    intercept: f32,
    d_slope: [f32; 2],
    d_intercept: [f32; 2],
}

/// CROWN-IBP's relaxation of `act` over `[l, u]`: the lower line when `lower`, else the upper.
/// ReLU: the identity or 0 where the range is on one side of 0; across it the chord
/// `u(z − l)/(u − l)` above and, below, the identity when `u ≥ −l` and 0 otherwise (the
/// smaller area, as CROWN picks). Tanh and Sigmoid: [`s_shaped`].
fn relax(act: Activation, l: f32, u: f32, lower: bool) -> Line {
    match act {
        Activation::Identity => Line { slope: 1.0, ..Line::default() },
        Activation::Relu if u <= 0.0 => Line::default(),
        Activation::Relu if l >= 0.0 => Line { slope: 1.0, ..Line::default() },
        Activation::Relu if lower => Line { slope: (u >= -l) as u8 as f32, ..Line::default() },
        Activation::Relu => {
            let w = u - l;
            let slope = u / w;
            Line {
                slope,
                intercept: -slope * l,
                d_slope: [u / (w * w), -l / (w * w)],
                d_intercept: [-(u * u) / (w * w), (l * l) / (w * w)],
            }
        }
        Activation::Tanh | Activation::Sigmoid => s_shaped(act, l, u, lower),
    }
}

/// Below this range width a Tanh or Sigmoid takes the parallel lines, not the chord: the
/// chord's derivatives divide by the width twice, which f32 cannot afford on narrow ranges
/// (where the lines differ from the function by O(width²) anyway).
const CHORD_MIN_WIDTH: f32 = 1e-2;

/// A Tanh or Sigmoid `f` over `[l, u]`: convex below 0, concave above. On one side of 0 the
/// chord bounds it on one side and the tangent at the midpoint on the other (the lines
/// CROWN uses there). Across 0, both lines take the smaller end slope `k = min(f'(l), f'(u))`,
/// through `(l, f(l))` below and `(u, f(u))` above: `f'` falls away from 0, so `f' ≥ k` on
/// `[l, u]` and `f(z) − k·z` is non-decreasing — sound, and exact on a point.
fn s_shaped(act: Activation, l: f32, u: f32, lower: bool) -> Line {
    let value_and_slopes = |z: f32| {
        let f = act.apply(z);
        let mut d = [1.0f32];
        multiply_by_derivative(act, &[f], &mut d);
        // f'' from f and f': tanh'' = −2·f·f', σ'' = f'·(1 − 2σ).
        let curvature = match act {
            Activation::Tanh => -2.0 * f * d[0],
            _ => d[0] * (1.0 - 2.0 * f),
        };
        (f, d[0], curvature)
    };
    let ((fl, dl, cl), (fu, du, cu)) = (value_and_slopes(l), value_and_slopes(u));
    let w = u - l;
    let (convex, concave) = (u <= 0.0, l >= 0.0);
    if (convex && lower) || (concave && !lower) {
        // The tangent at the midpoint m: f'(m)·z + f(m) − f'(m)·m.
        let m = 0.5 * (l + u);
        let (fm, dm, cm) = value_and_slopes(m);
        let half = [0.5, 0.5];
        return Line {
            slope: dm,
            intercept: fm - dm * m,
            d_slope: half.map(|h| h * cm),
            d_intercept: half.map(|h| -h * cm * m),
        };
    }
    if (convex || concave) && w >= CHORD_MIN_WIDTH {
        // The chord through (l, f(l)) and (u, f(u)).
        let s = (fu - fl) / w;
        let d_slope = [(s - dl) / w, (du - s) / w];
        return Line {
            slope: s,
            intercept: fl - s * l,
            d_slope,
            d_intercept: [dl - s - l * d_slope[0], -l * d_slope[1]],
        };
    }
    // Parallel lines of slope k = min(f'(l), f'(u)).
    let (k, d_k) = if dl <= du { (dl, [cl, 0.0]) } else { (du, [0.0, cu]) };
    if lower {
        Line {
            slope: k,
            intercept: fl - k * l,
            d_slope: d_k,
            d_intercept: [dl - k - l * d_k[0], -l * d_k[1]],
        }
    } else {
        Line {
            slope: k,
            intercept: fu - k * u,
            d_slope: d_k,
            d_intercept: [-u * d_k[0], du - k - u * d_k[1]],
        }
    }
}

/// CROWN-IBP's bound into `tape.crown_lower` after an IBP pass (which gave the hidden steps'
/// pre-activation ranges): the specification's coefficients, replicated per box, are carried
/// back step by step — through each activation's relaxation (the lower line where a
/// coefficient is ≥ 0, the upper where it is < 0), then through the layer — to the input box,
/// where the linear function's minimum is `Λ·c − |Λ|·r`.
fn crown_lower(tape: &mut IntervalTape) {
    let IntervalTape { boxes, steps, crown, crown_input, crown_lower, .. } = tape;
    let boxes = *boxes;
    let last = steps.len() - 1;
    let m = steps[last].outputs;
    let rows = boxes * m;
    crown.resize_with(last, CrownStep::default);
    // ν: the constant part, boxes × m.
    crown_lower.clear();
    (0..boxes).for_each(|_| crown_lower.extend_from_slice(&steps[last].bias));
    let mut coef: Vec<f32> = Vec::with_capacity(rows * steps[last].inputs);
    (0..boxes).for_each(|_| coef.extend_from_slice(&steps[last].weight));
    for s in (0..last).rev() {
        let (step, c) = (&steps[s], &mut crown[s]);
        let (i, o) = (step.inputs, step.outputs);
        c.on_output = coef;
        c.on_pre.clone_from(&c.on_output);
        if let Some(act) = step.activation {
            // Each unit's two lines once per box; the row's sign picks one.
            c.lines.clear();
            c.lines.extend(
                step.lower_pre
                    .iter()
                    .zip(&step.upper_pre)
                    .map(|(&l, &u)| [relax(act, l, u, true), relax(act, l, u, false)]),
            );
            for (r, (pre, nu)) in
                c.on_pre.chunks_exact_mut(o).zip(crown_lower.iter_mut()).enumerate()
            {
                let lines = &c.lines[(r / m) * o..(r / m + 1) * o];
                // ν's running sum in a register (the same additions in the same order).
                let mut sum = *nu;
                for (lambda, pair) in pre.iter_mut().zip(lines) {
                    let line = &pair[usize::from(*lambda < 0.0)];
                    sum += *lambda * line.intercept;
                    *lambda *= line.slope;
                }
                *nu = sum;
            }
        }
        for (pre, nu) in c.on_pre.chunks_exact(o).zip(crown_lower.iter_mut()) {
            *nu += pre.iter().zip(&step.bias).map(|(a, b)| a * b).sum::<f32>();
        }
        coef = vec![0.0; rows * i];
        matmul(rows, i, o, &mut coef, false, View::rows(&c.on_pre, o), View::rows(&step.weight, i));
    }
    // At the input box c ± r: Λ·c − |Λ|·r.
    let n = steps[0].inputs;
    let (centre, radius) = (&steps[0].centre_in, &steps[0].radius_in);
    for (r, (lambda, nu)) in coef.chunks_exact(n).zip(crown_lower.iter_mut()).enumerate() {
        let b = r / m;
        let (c, rad) = (&centre[b * n..(b + 1) * n], &radius[b * n..(b + 1) * n]);
        *nu += lambda
            .iter()
            .zip(c.iter().zip(rad))
            .map(|(l, (c, r))| l * c - l.abs() * r)
            .sum::<f32>();
    }
    *crown_input = coef;
}

/// The gradients of CROWN-IBP's bound, given the loss's gradient `grad` with respect to it
/// (boxes × m): each step's parameters' (weight, bias) and, per hidden step, the gradient with
/// respect to its pre-activation range's lower and upper ends (which IBP computed).
struct CrownGradients {
    params: Vec<(Vec<f32>, Vec<f32>)>,
    pre: Vec<(Vec<f32>, Vec<f32>)>,
}

fn crown_backward(tape: &IntervalTape, grad: &[f32]) -> CrownGradients {
    let IntervalTape { boxes, steps, crown, crown_input, .. } = tape;
    let last = steps.len() - 1;
    let m = steps[last].outputs;
    let rows = boxes * m;
    let mut params: Vec<(Vec<f32>, Vec<f32>)> = Vec::with_capacity(steps.len());
    let mut pre = Vec::with_capacity(last);
    // Λ·c − |Λ|·r at the input.
    let n = steps[0].inputs;
    let (centre, radius) = (&steps[0].centre_in, &steps[0].radius_in);
    let mut d_coef: Vec<f32> = Vec::with_capacity(rows * n);
    for ((row, lambda), g) in crown_input.chunks_exact(n).enumerate().zip(grad) {
        let b = row / m;
        let (c, rad) = (&centre[b * n..(b + 1) * n], &radius[b * n..(b + 1) * n]);
        d_coef
            .extend(lambda.iter().zip(c.iter().zip(rad)).map(|(l, (c, r))| g * (c - sign(*l) * r)));
    }
    for (s, c) in crown.iter().enumerate() {
        let step = &steps[s];
        let (i, o) = (step.inputs, step.outputs);
        // coef = on_pre · W.
        let mut gw = vec![0.0f32; o * i];
        matmul(o, i, rows, &mut gw, false, View::transposed(&c.on_pre, o), View::rows(&d_coef, i));
        let mut d_pre = vec![0.0f32; rows * o];
        matmul(
            rows,
            o,
            i,
            &mut d_pre,
            false,
            View::rows(&d_coef, i),
            View::transposed(&step.weight, i),
        );
        // ν += on_pre · b.
        let mut gb = vec![0.0f32; o];
        for ((p, dp), g) in c.on_pre.chunks_exact(o).zip(d_pre.chunks_exact_mut(o)).zip(grad) {
            for k in 0..o {
                gb[k] += p[k] * g;
                dp[k] += g * step.bias[k];
            }
        }
        params.push((gw, gb));
        let mut d_l = vec![0.0f32; boxes * o];
        let mut d_u = vec![0.0f32; boxes * o];
        if step.activation.is_some() {
            // on_pre = Λ ⊙ slope, ν += Λ · intercept, the line chosen by the sign of Λ.
            for (r, ((lambda, dp), g)) in
                c.on_output.chunks_exact(o).zip(d_pre.chunks_exact_mut(o)).zip(grad).enumerate()
            {
                let b = r / m;
                let lines = &c.lines[b * o..(b + 1) * o];
                let (d_l, d_u) = (&mut d_l[b * o..(b + 1) * o], &mut d_u[b * o..(b + 1) * o]);
                for k in 0..o {
                    let line = &lines[k][usize::from(lambda[k] < 0.0)];
                    let (d_slope, d_intercept) = (dp[k] * lambda[k], g * lambda[k]);
                    dp[k] = dp[k] * line.slope + g * line.intercept;
                    d_l[k] += d_slope * line.d_slope[0] + d_intercept * line.d_intercept[0];
                    d_u[k] += d_slope * line.d_slope[1] + d_intercept * line.d_intercept[1];
                }
            }
        }
        pre.push((d_l, d_u));
        d_coef = d_pre;
    }
    // The specification step: its weight replicated per box, its bias in ν.
    let (i, o) = (steps[last].inputs, m);
    let mut gw = vec![0.0f32; o * i];
    for box_coef in d_coef.chunks_exact(o * i) {
        gw.iter_mut().zip(box_coef).for_each(|(g, d)| *g += d);
    }
    let mut gb = vec![0.0f32; o];
    for box_grad in grad.chunks_exact(o) {
        gb.iter_mut().zip(box_grad).for_each(|(g, d)| *g += d);
    }
    params.push((gw, gb));
    CrownGradients { params, pre }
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

    const METHODS: [SpecBound; 2] = [SpecBound::Interval, SpecBound::CrownInterval];

    #[test]
    fn bounds_hold_at_sampled_points_and_are_exact_on_a_point() {
        for (net, method) in networks().into_iter().flat_map(|n| METHODS.map(|m| (n.clone(), m))) {
            let (lo, hi) = boxes(4, 6, 0.2);
            let c = spec(5, 3);
            let mut tape = IntervalTape::default();
            let lower = net.spec_lower_bounds(&lo, &hi, 6, &c, method, &mut tape).unwrap().to_vec();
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
                            "{method:?} box {b} row {r}: {} > {v}",
                            lower[b * 5 + r]
                        );
                    }
                }
            }
            // A box of zero width: the bound is the value.
            let x = &lo[..4];
            let point = net.spec_lower_bounds(x, x, 1, &c, method, &mut tape).unwrap().to_vec();
            let y = net.forward_one(x, &mut ws).unwrap().to_vec();
            for r in 0..5 {
                let v = dot_f32(&c[r * 3..(r + 1) * 3], &y);
                assert!((point[r] - v).abs() < 1e-5 * (1.0 + v.abs()), "{} vs {v}", point[r]);
            }
        }
    }

    #[test]
    fn crown_ibp_is_never_looser_than_ibp_and_tighter_on_wide_boxes() {
        for net in networks() {
            let (lo, hi) = boxes(4, 6, 0.3);
            let c = spec(5, 3);
            let mut tape = IntervalTape::default();
            let ibp = net.spec_lower_bounds(&lo, &hi, 6, &c, SpecBound::Interval, &mut tape);
            let ibp = ibp.unwrap().to_vec();
            let crown = net.spec_lower_bounds(&lo, &hi, 6, &c, SpecBound::CrownInterval, &mut tape);
            let mut tighter = 0;
            for (a, b) in ibp.iter().zip(crown.unwrap()) {
                assert!(b >= a, "{b} < {a}");
                tighter += usize::from(*b > a + 1e-3);
            }
            // ReLU by its chord; Tanh and Sigmoid by chords, tangents and parallel lines
            // (with their interval alone, slope 0, CROWN-IBP gained on none of these rows).
            assert!(tighter * 2 > ibp.len(), "tighter in only {tighter} of {}", ibp.len());
        }
    }

    #[test]
    fn s_shaped_lines_bound_the_function_and_have_their_derivatives() {
        let ranges = [(-3.0f32, -1.0), (-0.6, -0.5), (0.2, 2.5), (1.0, 1.001), (-2.0, 0.5)];
        let ranges = ranges.into_iter().chain([(-0.3, 3.0), (-1.0, 1.5), (0.7, 0.7)]);
        for act in [Activation::Tanh, Activation::Sigmoid] {
            for (l, u) in ranges.clone() {
                for lower in [true, false] {
                    let line = s_shaped(act, l, u, lower);
                    for i in 0..=200 {
                        let z = l + (u - l) * i as f32 / 200.0;
                        let (f, y) = (act.apply(z), line.slope * z + line.intercept);
                        let sound = if lower { y <= f + 1e-6 } else { y >= f - 1e-6 };
                        assert!(sound, "{act:?} [{l}, {u}] lower {lower} at {z}: {y} vs {f}");
                    }
                    // Derivatives in l and u against central differences (in f64 of f32 lines).
                    let h = 1e-3f32;
                    for (end, (lp, up, lm, um)) in
                        [(0, (l + h, u, l - h, u)), (1, (l, u + h, l, u - h))]
                    {
                        if lp > up
                            || lm > um
                            || (lm < 0.0) != (lp < 0.0)
                            || (um > 0.0) != (up > 0.0)
                        {
                            continue; // the step would change the case
                        }
                        let (p, m) = (s_shaped(act, lp, up, lower), s_shaped(act, lm, um, lower));
                        let d_slope = (p.slope - m.slope) as f64 / (2.0 * h as f64);
                        let d_int = (p.intercept - m.intercept) as f64 / (2.0 * h as f64);
                        let close = |a: f64, b: f32| (a - b as f64).abs() < 2e-2 * (1.0 + a.abs());
                        assert!(close(d_slope, line.d_slope[end]), "{act:?} [{l}, {u}] slope");
                        assert!(close(d_int, line.d_intercept[end]), "{act:?} [{l}, {u}] int.");
                    }
                }
            }
        }
    }

    #[test]
    fn gradients_match_finite_differences() {
        let cases = networks().into_iter().flat_map(|n| METHODS.map(|m| (n.clone(), m)));
        for ((net, method), width) in cases.flat_map(|c| [0.05, 0.2].map(|w| (c.clone(), w))) {
            let (lo, hi) = boxes(4, 5, width);
            let c = spec(4, 3);
            let weights: Vec<f32> = (0..5 * 4).map(|i| ((i * 7 % 9) as f32 - 4.0) / 4.0).collect();
            let loss = |n: &Network| -> f64 {
                let mut t = IntervalTape::default();
                let l = n.spec_lower_bounds(&lo, &hi, 5, &c, method, &mut t).unwrap();
                l.iter().zip(&weights).map(|(a, b)| *a as f64 * *b as f64).sum()
            };
            let mut tape = IntervalTape::default();
            net.spec_lower_bounds(&lo, &hi, 5, &c, method, &mut tape).unwrap();
            // The linear bound's own gradient is checked, through units whose range crosses 0.
            let won =
                tape.crown_lower.iter().zip(&tape.interval_lower).filter(|(c, i)| c > i).count();
            assert!(method == SpecBound::Interval || won > 0, "IBP's bound won everywhere");
            let crossing =
                |s: &Step| s.lower_pre.iter().zip(&s.upper_pre).any(|(l, u)| *l < 0.0 && *u > 0.0);
            assert!(tape.steps.iter().any(crossing));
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
                        "{method:?} layer {layer} w[{idx}]: {numeric} vs {analytic}"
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
                        "{method:?} layer {layer} b[{idx}]: {numeric} vs {analytic}"
                    );
                }
            }
        }
    }

    #[test]
    fn bad_shapes_are_errors() {
        let net = &networks()[0];
        let mut tape = IntervalTape::default();
        assert!(net
            .spec_lower_bounds(&[0.0; 4], &[0.0; 3], 1, &[1.0; 3], SpecBound::Interval, &mut tape)
            .is_err());
        assert!(net
            .spec_lower_bounds(&[0.0; 4], &[1.0; 4], 1, &[1.0; 2], SpecBound::Interval, &mut tape)
            .is_err());
        let e = net
            .spec_lower_bounds(&[1.0; 4], &[0.0; 4], 1, &[1.0; 3], SpecBound::Interval, &mut tape)
            .unwrap_err();
        assert!(e.to_string().contains("not at most"), "{e}");
    }
}
