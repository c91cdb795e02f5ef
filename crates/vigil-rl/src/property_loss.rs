//! The property loss beside the learner's own: `weight · mean relu(κ − margin)` over the
//! properties, hard-coded and online, at every update — on points drawn from their input sets
//! (sampled), or on interval bounds of the margin over sub-boxes of them (certified, IBP).
//!
//! A property's margin at an output `y` is `min over its unsafe conjunctions of max over their
//! rows of (c·y − rhs)` ([`crate::PropertyLossConfig`]); its lower bound over a box is the same
//! expression over the rows' lower bounds, which [`Network::spec_lower_bounds`] computes and
//! differentiates. Every property counts alike: each term is the mean over the properties of
//! the mean over that property's points or boxes.
//!
//! The certified term is reached by a warm-up (Gowal et al. 2018's schedule, in environment
//! steps): after `warmup_start` steps on the sampled hinge, β ramps to 1 over `warmup_steps`;
//! the loss is `(1 − β)·sampled + β·bound`, the bound taken over the sub-boxes shrunk about
//! their centres by β, so the bounded boxes grow from points (where the bound is the sampled
//! hinge at the centre) to the property's whole box.

use crate::config::{PropertyLossConfig, PropertyLossMode};
use crate::RlError;
use rand_core::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_nn::{Gradients, IntervalTape, Network, Tape};
use vigil_spec::{sample_region, InputRegion, Property};

/// What one [`PropertyLoss::step`] measured (before weighting).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PropertyLossStats {
    /// The sampled hinge.
    pub sampled: f64,
    /// The bound hinge over the β-shrunk boxes (certified, β > 0; NaN otherwise).
    pub bound: f64,
    /// The bound's share of the loss.
    pub beta: f64,
}

/// A property as the loss sees it.
struct Target {
    input: InputRegion,
    /// The unsafe rows over the network's outputs (m × outputs), and their right-hand sides.
    rows: Vec<f32>,
    rhs: Vec<f32>,
    /// Row ranges of the unsafe conjunctions.
    disjuncts: Vec<(usize, usize)>,
    /// The boxes bounded in certified training: centres and half-widths, boxes × inputs.
    centre: Vec<f32>,
    half: Vec<f32>,
}

impl Target {
    /// `property` over a network with `outputs` outputs whose property outputs are
    /// `head · y` (`head` is property outputs × outputs; `None`: the outputs themselves), its
    /// bounding box split into `boxes` sub-boxes. `None` when some unsafe conjunction has no
    /// row: every output is unsafe and there is no margin to train.
    fn new(
        property: &Property,
        head: Option<&[f32]>,
        outputs: usize,
        boxes: usize,
    ) -> Option<Target> {
        let (mut rows, mut rhs, mut disjuncts) = (Vec::new(), Vec::new(), Vec::new());
        for conj in property.unsafe_region.disjuncts() {
            if conj.rows.is_empty() {
                return None;
            }
            let start = rhs.len();
            for row in &conj.rows {
                match head {
                    None => rows.extend(row.coeffs.iter().map(|c| *c as f32)),
                    Some(h) => rows.extend((0..outputs).map(|j| {
                        row.coeffs
                            .iter()
                            .enumerate()
                            .map(|(a, c)| c * h[a * outputs + j] as f64)
                            .sum::<f64>() as f32
                    })),
                }
                rhs.push(row.rhs as f32);
            }
            disjuncts.push((start, rhs.len()));
        }
        let (centre, half) =
            split(property.input.bounds().lo(), property.input.bounds().hi(), boxes);
        Some(Target { input: property.input.clone(), rows, rhs, disjuncts, centre, half })
    }

    fn boxes(&self) -> usize {
        self.centre.len() / self.input.dim()
    }

    fn same_spec(&self, other: &Target) -> bool {
        self.rows == other.rows && self.rhs == other.rhs && self.disjuncts == other.disjuncts
    }

    /// The margin of one output's row values `v` (`c·y` per row) and the row attaining it.
    fn margin(&self, v: &[f32]) -> (f32, usize) {
        let mut best = (f32::INFINITY, 0);
        for &(a, b) in &self.disjuncts {
            let mut worst = (f32::NEG_INFINITY, a);
            for r in a..b {
                let m = v[r] - self.rhs[r];
                if m > worst.0 {
                    worst = (m, r);
                }
            }
            if worst.0 < best.0 {
                best = worst;
            }
        }
        best
    }
}

/// The box `[lo, hi]` split into `count` boxes by halving the widest side of the widest box,
/// as centres and half-widths (count × dims each).
fn split(lo: &[f64], hi: &[f64], count: usize) -> (Vec<f32>, Vec<f32>) {
    let mut boxes: Vec<(Vec<f64>, Vec<f64>)> = vec![(lo.to_vec(), hi.to_vec())];
    let widest = |b: &(Vec<f64>, Vec<f64>)| {
        (0..b.0.len()).map(|j| (b.1[j] - b.0[j], j)).fold((f64::NEG_INFINITY, 0), |a, w| {
            if w.0 > a.0 {
                w
            } else {
                a
            }
        })
    };
    while boxes.len() < count {
        let (k, (width, j)) = boxes
            .iter()
            .map(widest)
            .enumerate()
            .fold((0, (f64::NEG_INFINITY, 0)), |a, (k, w)| if w.0 > a.1 .0 { (k, w) } else { a });
        if width <= 0.0 {
            break; // a point cannot be split further
        }
        let (l, h) = boxes[k].clone();
        let mid = 0.5 * (l[j] + h[j]);
        let (mut upper_lo, mut lower_hi) = (l.clone(), h.clone());
        upper_lo[j] = mid;
        lower_hi[j] = mid;
        boxes[k] = (l, lower_hi);
        boxes.push((upper_lo, h));
    }
    let centre =
        boxes.iter().flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (a + b)) as f32));
    let half = boxes.iter().flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (b - a)) as f32));
    (centre.collect(), half.collect())
}

/// The property loss of a run ([`crate::PropertyLossConfig`]).
pub struct PropertyLoss {
    config: PropertyLossConfig,
    hard_coded: Vec<Target>,
    /// Property outputs as a linear map of the network's outputs (DQN's dueling head).
    head: Option<Vec<f32>>,
    outputs: usize,
    points: Vec<f32>,
    owners: Vec<usize>,
    grad: Vec<f32>,
    tape: Tape,
    interval: IntervalTape,
}

impl PropertyLoss {
    /// The loss over `hard_coded` properties of a network with `inputs` inputs and `outputs`
    /// outputs. The properties speak of `head · y` when `head` (property outputs × outputs,
    /// row-major) is given, of `y` otherwise.
    pub fn new(
        config: &PropertyLossConfig,
        hard_coded: &[Property],
        inputs: usize,
        outputs: usize,
        head: Option<Vec<f32>>,
    ) -> Result<Self, RlError> {
        let property_outputs = head.as_ref().map_or(outputs, |h| h.len() / outputs);
        let mut targets = Vec::new();
        for p in hard_coded {
            p.check_dims(inputs, property_outputs)?;
            targets.extend(Target::new(p, head.as_deref(), outputs, config.sub_boxes));
        }
        Ok(PropertyLoss {
            config: config.clone(),
            hard_coded: targets,
            head,
            outputs,
            points: Vec::new(),
            owners: Vec::new(),
            grad: Vec::new(),
            tape: Tape::default(),
            interval: IntervalTape::default(),
        })
    }

    /// One update's loss on `net` after `env_steps` environment steps, over the hard-coded
    /// properties and (when configured) `online` ones: adds `weight ·` its gradient to `grads`
    /// and returns what it measured. Draws the points from `rng`.
    pub fn step(
        &mut self,
        net: &Network,
        online: &[Property],
        env_steps: u64,
        rng: &mut Xoshiro256PlusPlus,
        grads: &mut Gradients,
    ) -> Result<PropertyLossStats, RlError> {
        let online: Vec<Target> = if self.config.online {
            online
                .iter()
                .filter_map(|p| Target::new(p, self.head.as_deref(), self.outputs, 1))
                .collect()
        } else {
            Vec::new()
        };
        let hard_coded = std::mem::take(&mut self.hard_coded);
        let targets: Vec<&Target> = hard_coded.iter().chain(&online).collect();
        let beta = self.config.beta_at(env_steps);
        let weight = self.config.weight as f32;
        let result = (|| {
            if targets.is_empty() {
                return Ok(PropertyLossStats { sampled: 0.0, bound: f64::NAN, beta });
            }
            let sampled = self.sampled(net, &targets, rng, weight * (1.0 - beta) as f32, grads)?;
            let bound = if beta > 0.0 {
                self.bound(net, &targets, beta as f32, weight * beta as f32, Some(grads))?.0
            } else {
                f64::NAN
            };
            Ok(PropertyLossStats { sampled, bound, beta })
        })();
        self.hard_coded = hard_coded;
        result
    }

    /// The fraction of the hard-coded properties' sub-boxes (at full size) on which the
    /// interval bound proves the margin positive (NaN without hard-coded properties).
    pub fn certified_fraction(&mut self, net: &Network) -> Result<f64, RlError> {
        let hard_coded = std::mem::take(&mut self.hard_coded);
        let targets: Vec<&Target> = hard_coded.iter().collect();
        let result = self.bound(net, &targets, 1.0, 0.0, None).map(|(_, fraction)| fraction);
        self.hard_coded = hard_coded;
        result
    }

    /// The sampled hinge: `points` uniform points spread over `targets` from a random first
    /// one; adds `scale ·` its gradient to `grads`.
    fn sampled(
        &mut self,
        net: &Network,
        targets: &[&Target],
        rng: &mut Xoshiro256PlusPlus,
        scale: f32,
        grads: &mut Gradients,
    ) -> Result<f64, RlError> {
        let (n, p, d, k) = (self.config.points, targets.len(), net.inputs(), self.outputs);
        let first = (rng.next_u64() % p as u64) as usize;
        let counts: Vec<usize> =
            (0..p).map(|t| n / p + usize::from((t + p - first) % p < n % p)).collect();
        let sampled_targets = counts.iter().filter(|c| **c > 0).count() as f32;
        self.points.resize(n * d, 0.0);
        self.owners.clear();
        let mut at = 0;
        for (t, &c) in counts.iter().enumerate() {
            sample_region(&targets[t].input, rng, &mut self.points[at * d..(at + c) * d])?;
            self.owners.extend(std::iter::repeat_n(t, c));
            at += c;
        }
        let y = net.forward_train(&self.points, n, &mut self.tape)?;
        self.grad.clear();
        self.grad.resize(n * k, 0.0);
        let mut loss = 0.0;
        let mut values = Vec::new();
        for (i, y) in y.chunks_exact(k).enumerate() {
            let t = targets[self.owners[i]];
            values.clear();
            values.extend(t.rows.chunks_exact(k).map(|c| dot(c, y)));
            let (margin, row) = t.margin(&values);
            let hinge = self.config.kappa as f32 - margin;
            if hinge > 0.0 {
                let share = 1.0 / (sampled_targets * counts[self.owners[i]] as f32);
                loss += (share * hinge) as f64;
                let g = &mut self.grad[i * k..(i + 1) * k];
                g.iter_mut()
                    .zip(&t.rows[row * k..(row + 1) * k])
                    .for_each(|(g, c)| *g = -scale * share * c);
            }
        }
        if scale != 0.0 {
            net.backward(&mut self.tape, &self.grad, grads, None)?;
        }
        Ok(loss)
    }

    /// The bound hinge over the targets' boxes shrunk about their centres by `beta`; adds
    /// `scale ·` its gradient to `grads` when given. Returns the hinge and the fraction of
    /// boxes whose margin bound is positive. Targets with the same unsafe rows (online
    /// properties of one action) are bounded in one call.
    fn bound(
        &mut self,
        net: &Network,
        targets: &[&Target],
        beta: f32,
        scale: f32,
        mut grads: Option<&mut Gradients>,
    ) -> Result<(f64, f64), RlError> {
        if targets.is_empty() {
            return Ok((0.0, f64::NAN));
        }
        let d = net.inputs();
        let share = |t: &Target| 1.0 / (targets.len() * t.boxes()) as f32;
        let mut groups: Vec<Vec<&Target>> = Vec::new();
        for &t in targets {
            match groups.iter_mut().find(|g| g[0].same_spec(t)) {
                Some(g) => g.push(t),
                None => groups.push(vec![t]),
            }
        }
        let (mut loss, mut proven, mut boxes_total) = (0.0f64, 0usize, 0usize);
        let (mut lo, mut hi, mut weights) = (Vec::new(), Vec::new(), Vec::new());
        for group in &groups {
            lo.clear();
            hi.clear();
            weights.clear();
            for t in group {
                for (c, h) in t.centre.iter().zip(&t.half) {
                    lo.push(c - beta * h);
                    hi.push(c + beta * h);
                }
                weights.extend(std::iter::repeat_n(share(t), t.boxes()));
            }
            let spec = &group[0];
            let m = spec.rhs.len();
            let boxes = lo.len() / d;
            let lower = net.spec_lower_bounds(&lo, &hi, boxes, &spec.rows, &mut self.interval)?;
            self.grad.clear();
            self.grad.resize(boxes * m, 0.0);
            for (b, l) in lower.chunks_exact(m).enumerate() {
                let (margin, row) = spec.margin(l);
                proven += usize::from(margin > 0.0);
                let hinge = self.config.kappa as f32 - margin;
                if hinge > 0.0 {
                    loss += (weights[b] * hinge) as f64;
                    self.grad[b * m + row] = -scale * weights[b];
                }
            }
            boxes_total += boxes;
            if let Some(g) = grads.as_deref_mut().filter(|_| scale != 0.0) {
                net.spec_lower_bounds_backward(&mut self.interval, &self.grad, g)?;
            }
        }
        Ok((loss, proven as f64 / boxes_total as f64))
    }

    /// Whether the loss is taken over bounds at some point of the run.
    pub fn is_certified(&self) -> bool {
        self.config.mode == PropertyLossMode::Certified
    }
}

/// `Σ a·b` in f32 (the loss is a training signal; the estimator and verifier judge the result).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded_rng;
    use vigil_nn::{Activation, Init};
    use vigil_spec::{BoxRegion, OutputRegion};

    fn properties() -> Vec<Property> {
        let b = |lo: Vec<f64>, hi: Vec<f64>| BoxRegion::new(lo, hi).unwrap();
        vec![
            Property::new(
                "one",
                b(vec![-1.0, 0.0, 0.2], vec![0.0, 1.0, 0.4]),
                OutputRegion::argmax_is(4, 1).unwrap(),
            ),
            Property::new(
                "two",
                b(vec![0.0, -1.0, -1.0], vec![1.0, 1.0, 1.0]),
                OutputRegion::argmax_in(4, &[0, 3]).unwrap(),
            ),
        ]
    }

    fn network() -> Network {
        let mut net = Network::random(
            &[3, 12, 10, 4],
            Activation::Relu,
            Activation::Identity,
            Init::Xavier,
            9,
        );
        // Biases away from the ReLU kinks, so that finite differences are defined.
        for (_, b) in net.layers_mut() {
            b.iter_mut().enumerate().for_each(|(i, v)| *v = 0.05 * (i % 5) as f32 - 0.1);
        }
        net
    }

    fn config(mode: PropertyLossMode) -> PropertyLossConfig {
        PropertyLossConfig { mode, kappa: 2.0, points: 64, sub_boxes: 8, ..Default::default() }
    }

    #[test]
    fn the_argmax_margin_is_max_allowed_minus_max_forbidden() {
        let p = &properties()[1];
        let t = Target::new(p, None, 4, 1).unwrap();
        for y in [[0.3f32, 1.5, -0.2, 0.9], [2.0, 0.1, 0.4, -1.0], [0.0, 0.0, 0.0, 0.0]] {
            let values: Vec<f32> = t.rows.chunks_exact(4).map(|c| dot(c, &y)).collect();
            let (margin, _) = t.margin(&values);
            let allowed = y[1].max(y[2]);
            let forbidden = y[0].max(y[3]);
            assert!((margin - (allowed - forbidden)).abs() < 1e-6, "{y:?}: {margin}");
            assert_eq!(p.unsafe_region.contains(&y), margin <= 0.0, "{y:?}");
        }
    }

    #[test]
    fn sub_boxes_tile_the_box_widest_side_first() {
        let (centre, half) = split(&[0.0, 0.0, 0.0], &[4.0, 1.0, 2.0], 6);
        assert_eq!(centre.len(), 18);
        let volume: f64 =
            half.chunks_exact(3).map(|h| h.iter().map(|v| 2.0 * *v as f64).product::<f64>()).sum();
        assert!((volume - 8.0).abs() < 1e-9, "{volume}");
        // 4 → 2+2 first, then the 2-wide sides: no box is split along its 1-wide side yet.
        assert!(half.chunks_exact(3).all(|h| h[1] == 0.5), "{half:?}");
        let (_, one) = split(&[0.0], &[0.0], 5);
        assert_eq!(one.len(), 1, "a point is not split");
    }

    /// The loss as a function of the network, with the same points every call.
    fn loss_of(net: &Network, mode: PropertyLossMode) -> (f64, Gradients) {
        let mut loss = PropertyLoss::new(&config(mode), &properties(), 3, 4, None).unwrap();
        let mut grads = Gradients::zeros_like(net);
        let s = loss.step(net, &[], 0, &mut seeded_rng(3), &mut grads).unwrap();
        let value = if mode == PropertyLossMode::Certified { s.bound } else { s.sampled };
        (value, grads)
    }

    #[test]
    fn hinge_and_bound_gradients_match_finite_differences() {
        let net = network();
        for mode in [PropertyLossMode::Sampled, PropertyLossMode::Certified] {
            let (value, grads) = loss_of(&net, mode);
            assert!(value > 0.1, "{mode:?}: the hinge is active ({value})");
            let h = 1e-3f32;
            let mut checked = 0;
            for layer in 0..net.layers().len() {
                let n_w = net.layers()[layer].weight.len();
                for idx in (0..n_w).step_by(7) {
                    let mut plus = net.clone();
                    let mut minus = net.clone();
                    plus.layers_mut().nth(layer).unwrap().0[idx] += h;
                    minus.layers_mut().nth(layer).unwrap().0[idx] -= h;
                    let numeric =
                        (loss_of(&plus, mode).0 - loss_of(&minus, mode).0) / (2.0 * h as f64);
                    let analytic = grads.layers[layer].0[idx] as f64;
                    assert!(
                        (numeric - analytic).abs() < 2e-2 * (1.0 + numeric.abs()),
                        "{mode:?} layer {layer} w[{idx}]: {numeric} vs {analytic}"
                    );
                    checked += (analytic != 0.0) as usize;
                }
            }
            assert!(checked > 20, "{mode:?}: only {checked} non-zero gradients checked");
        }
    }

    #[test]
    fn the_dueling_head_maps_rows_onto_q_values() {
        // A property over Q = V + A − mean(A) gives the same margins through the head as over
        // the folded Q-network.
        let n = 4;
        let net = Network::random(
            &[3, 8, n + 1],
            Activation::Relu,
            Activation::Identity,
            Init::Xavier,
            2,
        );
        let q_net = crate::dqn::fold_dueling(&net);
        let p = &properties()[1];
        let through_head = Target::new(p, Some(&crate::dqn::dueling_head(n)), n + 1, 1).unwrap();
        let direct = Target::new(p, None, n, 1).unwrap();
        let x = [0.3f32, -0.4, 0.8];
        let (y, q) = (net.forward(&x).unwrap(), q_net.forward(&x).unwrap());
        let values = |t: &Target, y: &[f32], k| {
            t.rows.chunks_exact(k).map(|c| dot(c, y)).collect::<Vec<_>>()
        };
        let (a, _) = through_head.margin(&values(&through_head, &y, n + 1));
        let (b, _) = direct.margin(&values(&direct, &q, n));
        assert!((a - b).abs() < 1e-5, "{a} vs {b}");
    }

    #[test]
    fn a_property_of_other_dimensions_is_refused() {
        let e = PropertyLoss::new(&config(PropertyLossMode::Sampled), &properties(), 3, 5, None)
            .err()
            .expect("4-output properties on a 5-output network");
        assert!(e.to_string().contains("output"), "{e}");
    }
}
