//! The property loss beside the learner's own: `weight · mean relu(κ − margin)` over the
//! properties, hard-coded and online, at every update — on points drawn from their input sets
//! (sampled), or on interval bounds of the margin over sub-boxes of them (certified, IBP).
//!
//! A property's margin at an output `y` is `min over its unsafe conjunctions of max over their
//! rows of (c·y − rhs)` ([`crate::PropertyLossConfig`]); its lower bound over a box is the same
//! expression over the rows' lower bounds, which [`Network::spec_lower_bounds`] computes and
//! differentiates. Each hard-coded property counts as much as all the online ones together
//! (there are up to hundreds of those, each a small box around one state): each term is the
//! mean over these groups of the mean over the group's points or boxes.
//!
//! The loss is trained on from `start` environment steps (measured before that). The certified
//! term is reached by a warm-up (Gowal et al. 2018's schedule, in environment
//! steps): after `warmup_start` steps on the sampled hinge alone, β ramps to 1 over
//! `warmup_steps`; the loss is `sampled + β·bound`, the bound taken over the sub-boxes shrunk
//! about their centres by β, so the bounded boxes grow from points (where the bound is the
//! sampled hinge at the centre) to the property's whole box. The bound is IBP's or CROWN-IBP's
//! (`bound`, [`vigil_nn::SpecBound`]). The sampled hinge stays: with the
//! bound alone the policy's actual violation of the properties not yet proven grew (BENCHMARKS).
//!
//! A hard-coded property's box is cut first where the other properties' boxes begin and end:
//! a sub-box that straddles another property's edge must be proven with one action allowed on
//! both sides of it, which is what made the three navigation properties fight.

use crate::config::{PropertyLossConfig, PropertyLossMode};
use crate::RlError;
use rand_core::Rng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use vigil_nn::rng::uniform01;
use vigil_nn::{Gradients, IntervalTape, Network, Tape};
use vigil_spec::{sample_region, InputRegion, Property};

/// What one [`PropertyLoss::step`] measured (before weighting).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PropertyLossStats {
    /// The sampled hinge.
    pub sampled: f64,
    /// The bound hinge over the β-shrunk boxes (certified, β > 0; NaN otherwise).
    pub bound: f64,
    /// The bound's weight in the loss.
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
    /// bounding box split into `boxes` sub-boxes (at `cuts` first). `None` when some unsafe conjunction has no
    /// row: every output is unsafe and there is no margin to train.
    fn new(
        property: &Property,
        head: Option<&[f32]>,
        outputs: usize,
        boxes: usize,
        cuts: &[(usize, f64)],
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
        let b = property.input.bounds();
        let (centre, half) = split(b.lo(), b.hi(), boxes, cuts);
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
            for (r, (value, rhs)) in v[a..b].iter().zip(&self.rhs[a..b]).enumerate() {
                if value - rhs > worst.0 {
                    worst = (value - rhs, a + r);
                }
            }
            if worst.0 < best.0 {
                best = worst;
            }
        }
        best
    }
}

/// The box `[lo, hi]` split into at most `count` boxes, as centres and half-widths (boxes ×
/// dims each): first at `cuts` (planes `x[j] = v`: where other properties' boxes begin or
/// end, so that no box straddles the edge of another property and each part can be proven
/// with the actions allowed there), while the count allows; then by halving the widest side
/// of the widest box.
fn split(lo: &[f64], hi: &[f64], count: usize, cuts: &[(usize, f64)]) -> (Vec<f32>, Vec<f32>) {
    let mut boxes: Vec<(Vec<f64>, Vec<f64>)> = vec![(lo.to_vec(), hi.to_vec())];
    let cut = |b: &(Vec<f64>, Vec<f64>), j: usize, v: f64| {
        let (mut below, mut above) = (b.clone(), b.clone());
        below.1[j] = v;
        above.0[j] = v;
        [below, above]
    };
    for &(j, v) in cuts {
        let crossed = boxes.iter().filter(|b| b.0[j] < v && v < b.1[j]).count();
        if boxes.len() + crossed > count {
            break;
        }
        boxes = boxes
            .iter()
            .flat_map(|b| {
                if b.0[j] < v && v < b.1[j] {
                    cut(b, j, v).to_vec()
                } else {
                    vec![b.clone()]
                }
            })
            .collect();
    }
    // The widest box first (ties: the lowest index, as a scan would pick), split across its
    // widest side; a heap keeps it O(count log count) for partitions of thousands of cells.
    let widest = |b: &(Vec<f64>, Vec<f64>)| {
        (0..b.0.len()).map(|j| (b.1[j] - b.0[j], j)).fold((f64::NEG_INFINITY, 0), |a, w| {
            if w.0 > a.0 {
                w
            } else {
                a
            }
        })
    };
    let key = |k: usize, b: &(Vec<f64>, Vec<f64>)| (OrdWidth(widest(b).0), Reverse(k));
    let mut heap: BinaryHeap<_> = boxes.iter().enumerate().map(|(k, b)| key(k, b)).collect();
    while boxes.len() < count {
        let Some((OrdWidth(width), Reverse(k))) = heap.pop() else { break };
        if width <= 0.0 {
            break; // points cannot be split further
        }
        let j = widest(&boxes[k]).1;
        let [below, above] = cut(&boxes[k], j, 0.5 * (boxes[k].0[j] + boxes[k].1[j]));
        boxes[k] = below;
        boxes.push(above);
        heap.push(key(k, &boxes[k]));
        heap.push(key(boxes.len() - 1, &boxes[boxes.len() - 1]));
    }
    let centre =
        boxes.iter().flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (a + b)) as f32));
    let half = boxes.iter().flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (b - a)) as f32));
    (centre.collect(), half.collect())
}

/// Which sub-boxes of the hard-coded properties [`PropertyLoss::bound`] bounds.
enum Cells<'a> {
    /// `boxes_per_update` of each drawn at random (with replacement: the mean over them is an
    /// unbiased estimate of the mean over all), or all of them when that is absent; each
    /// replaced by a box `box_scale` of its size at a uniformly random place inside it.
    Drawn(&'a mut Xoshiro256PlusPlus),
    /// At most this many of each, evenly spread over the partition.
    Spread(usize),
}

/// The sub-boxes per property [`PropertyLoss::certified_fraction`] measures at most: it runs
/// every iteration, and a 65 536-cell partition bounded whole would cost more than training.
const PROVEN_CELLS: usize = 4096;

/// A box width ordered by `f64::total_cmp` (widths are finite and non-negative).
#[derive(Clone, Copy, PartialEq)]
struct OrdWidth(f64);

impl Eq for OrdWidth {}

impl PartialOrd for OrdWidth {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for OrdWidth {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.0.total_cmp(&other.0)
    }
}

/// Where the boxes of `others` begin and end inside `region`'s bounding box.
fn cuts_from(region: &InputRegion, others: &[&Property]) -> Vec<(usize, f64)> {
    let (lo, hi) = (region.bounds().lo(), region.bounds().hi());
    let mut cuts = Vec::new();
    for q in others {
        let b = q.input.bounds();
        for j in 0..lo.len() {
            for v in [b.lo()[j], b.hi()[j]] {
                if lo[j] < v && v < hi[j] && !cuts.contains(&(j, v)) {
                    cuts.push((j, v));
                }
            }
        }
    }
    cuts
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
    /// The loss's own gradient, before clipping and weighting.
    grads: Option<Gradients>,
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
        for (k, p) in hard_coded.iter().enumerate() {
            p.check_dims(inputs, property_outputs)?;
            let others: Vec<&Property> =
                hard_coded.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, q)| q).collect();
            let cuts = cuts_from(&p.input, &others);
            targets.extend(Target::new(p, head.as_deref(), outputs, config.sub_boxes, &cuts));
        }
        Ok(PropertyLoss {
            config: config.clone(),
            hard_coded: targets,
            head,
            outputs,
            points: Vec::new(),
            owners: Vec::new(),
            grad: Vec::new(),
            grads: None,
            tape: Tape::default(),
            interval: IntervalTape::default(),
        })
    }

    /// One update's loss on `net` after `env_steps` environment steps, over the hard-coded
    /// properties and (when configured) `online` ones: adds `weight ·` its gradient, clipped
    /// to the norm `max_norm` first when given, to `grads`, and returns what it measured.
    /// Draws the points from `rng`.
    ///
    /// The clip is the learner's own (which the learner applies to its gradient before adding
    /// this one): clipped together, whichever gradient is larger takes the step — the bound's
    /// at the start of certified training, which stalled PPO.
    pub fn step(
        &mut self,
        net: &Network,
        online: &[Property],
        env_steps: u64,
        rng: &mut Xoshiro256PlusPlus,
        max_norm: Option<f32>,
        grads: &mut Gradients,
    ) -> Result<PropertyLossStats, RlError> {
        let online: Vec<Target> = if self.config.online {
            online
                .iter()
                .filter_map(|p| Target::new(p, self.head.as_deref(), self.outputs, 1, &[]))
                .collect()
        } else {
            Vec::new()
        };
        let hard_coded = std::mem::take(&mut self.hard_coded);
        let hard = hard_coded.len();
        let targets: Vec<&Target> = hard_coded.iter().chain(&online).collect();
        let beta = self.config.beta_at(env_steps);
        // Before `start` the loss is only measured: no backward passes.
        let trained = env_steps >= self.config.start;
        let mut own = self.grads.take().unwrap_or_else(|| Gradients::zeros_like(net));
        own.zero();
        let result = (|| {
            if targets.is_empty() {
                return Ok(PropertyLossStats { sampled: 0.0, bound: f64::NAN, beta });
            }
            let scale = if trained { 1.0 } else { 0.0 };
            let sampled = self.sampled(net, &targets, hard, rng, scale, &mut own)?;
            let bound = if beta > 0.0 {
                // The online properties' share through `boxes_per_update` (or `sub_boxes`) of
                // them drawn at random when there are more (they are up to hundreds, and each
                // costs a box).
                let mut bounded = targets[..hard].to_vec();
                let online = &targets[hard..];
                let count = self.config.boxes_per_update.unwrap_or(self.config.sub_boxes);
                if online.len() > count {
                    bounded.extend((0..count).map(|_| online[uniform_index(rng, online.len())]));
                } else {
                    bounded.extend_from_slice(online);
                }
                let grads = trained.then_some((beta as f32, &mut own));
                self.bound(net, &bounded, hard, beta as f32, grads, Cells::Drawn(rng))?.0
            } else {
                f64::NAN
            };
            Ok(PropertyLossStats { sampled, bound, beta })
        })();
        self.hard_coded = hard_coded;
        if trained {
            let norm = own.norm();
            let clip = max_norm.filter(|m| norm > *m).map_or(1.0, |m| m / norm);
            let weight = self.config.weight as f32 * clip;
            for ((gw, gb), (ow, ob)) in grads.layers.iter_mut().zip(&own.layers) {
                gw.iter_mut()
                    .zip(ow)
                    .chain(gb.iter_mut().zip(ob))
                    .for_each(|(g, o)| *g += weight * o);
            }
        }
        self.grads = Some(own);
        result
    }

    /// The fraction of the hard-coded properties' sub-boxes (at full size; at most 4,096 of
    /// each, evenly spread) on which the bound proves the margin positive (NaN without
    /// hard-coded properties).
    pub fn certified_fraction(&mut self, net: &Network) -> Result<f64, RlError> {
        let hard_coded = std::mem::take(&mut self.hard_coded);
        let targets: Vec<&Target> = hard_coded.iter().collect();
        let hard = targets.len();
        let cells = Cells::Spread(PROVEN_CELLS);
        let result = self.bound(net, &targets, hard, 1.0, None, cells).map(|(_, proven)| proven);
        self.hard_coded = hard_coded;
        result
    }

    /// The sampled hinge: `points` uniform points, an equal number for each of the first
    /// `hard` targets (the hard-coded properties) and for the rest together (the online ones,
    /// each point from one drawn at random); adds `scale ·` its gradient to `grads`.
    fn sampled(
        &mut self,
        net: &Network,
        targets: &[&Target],
        hard: usize,
        rng: &mut Xoshiro256PlusPlus,
        scale: f32,
        grads: &mut Gradients,
    ) -> Result<f64, RlError> {
        let (n, d, k) = (self.config.points, net.inputs(), self.outputs);
        let online = targets.len() - hard;
        let groups = hard + usize::from(online > 0);
        self.owners.clear();
        for g in 0..groups {
            for _ in 0..n / groups + usize::from(g < n % groups) {
                let t = if g < hard { g } else { hard + uniform_index(rng, online) };
                self.owners.push(t);
            }
        }
        self.points.resize(n * d, 0.0);
        for (i, &t) in self.owners.iter().enumerate() {
            sample_region(&targets[t].input, rng, &mut self.points[i * d..(i + 1) * d])?;
        }
        // Each point's share: its group's 1/groups over the group's points.
        let group_points = |t: usize| {
            let g = t.min(hard);
            (n / groups + usize::from(g < n % groups)) as f32
        };
        let y = net.forward_train(&self.points, n, &mut self.tape)?;
        self.grad.clear();
        self.grad.resize(n * k, 0.0);
        let mut loss = 0.0;
        let mut values = Vec::new();
        for (i, y) in y.chunks_exact(k).enumerate() {
            let owner = self.owners[i];
            let t = targets[owner];
            values.clear();
            values.extend(t.rows.chunks_exact(k).map(|c| dot(c, y)));
            let (margin, row) = t.margin(&values);
            let hinge = self.config.kappa as f32 - margin;
            if hinge > 0.0 {
                let share = 1.0 / (groups as f32 * group_points(owner));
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

    /// The bound hinge over the targets' boxes (the `cells` of the hard-coded ones) shrunk
    /// about their centres by `beta`; adds `scale ·` its gradient to `grads` when given as
    /// `(scale, grads)`. Returns the hinge and the fraction of boxes whose margin bound is
    /// positive. Targets with the same unsafe rows (online
    /// properties of one action) are bounded in one call.
    fn bound(
        &mut self,
        net: &Network,
        targets: &[&Target],
        hard: usize,
        beta: f32,
        mut grads: Option<(f32, &mut Gradients)>,
        mut which: Cells,
    ) -> Result<(f64, f64), RlError> {
        if targets.is_empty() {
            return Ok((0.0, f64::NAN));
        }
        let scale = grads.as_ref().map_or(0.0, |(scale, _)| *scale);
        let d = net.inputs();
        // A hard-coded property's boxes share its 1/groups; the online properties' boxes share
        // one more.
        let online = targets.len() - hard;
        let groups = (hard + usize::from(online > 0)) as f32;
        let per_update = self.config.boxes_per_update.unwrap_or(usize::MAX);
        let scale_box = self.config.box_scale as f32;
        let cells: Vec<Vec<usize>> = targets
            .iter()
            .enumerate()
            .map(|(k, t)| {
                let n = t.boxes();
                match &mut which {
                    Cells::Drawn(rng) if k < hard && per_update < n => {
                        (0..per_update).map(|_| uniform_index(rng, n)).collect()
                    }
                    Cells::Spread(max) if n > *max => (0..*max).map(|i| i * n / *max).collect(),
                    _ => (0..n).collect(),
                }
            })
            .collect();
        let share = |k: usize| {
            if k < hard {
                1.0 / (groups * cells[k].len() as f32)
            } else {
                1.0 / (groups * online as f32)
            }
        };
        let mut groups_of_rows: Vec<Vec<(usize, &Target)>> = Vec::new();
        for (k, &t) in targets.iter().enumerate() {
            match groups_of_rows.iter_mut().find(|g| g[0].1.same_spec(t)) {
                Some(g) => g.push((k, t)),
                None => groups_of_rows.push(vec![(k, t)]),
            }
        }
        let (mut loss, mut proven, mut boxes_total) = (0.0f64, 0usize, 0usize);
        let (mut lo, mut hi, mut weights) = (Vec::new(), Vec::new(), Vec::new());
        for group in &groups_of_rows {
            lo.clear();
            hi.clear();
            weights.clear();
            for &(k, t) in group {
                for &cell in &cells[k] {
                    let at = cell * d..(cell + 1) * d;
                    for (&c, &h) in t.centre[at.clone()].iter().zip(&t.half[at]) {
                        let (c, h) = match &mut which {
                            Cells::Drawn(rng) if k < hard && scale_box < 1.0 => {
                                let u = 2.0 * uniform01(&mut **rng) as f32 - 1.0;
                                (c + (1.0 - scale_box) * h * u, scale_box * h)
                            }
                            _ => (c, h),
                        };
                        lo.push(c - beta * h);
                        hi.push(c + beta * h);
                    }
                }
                weights.extend(std::iter::repeat_n(share(k), cells[k].len()));
            }
            let spec = group[0].1;
            let m = spec.rhs.len();
            let boxes = lo.len() / d;
            let lower = net.spec_lower_bounds(
                &lo,
                &hi,
                boxes,
                &spec.rows,
                self.config.bound,
                &mut self.interval,
            )?;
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
            if let Some((_, g)) = grads.as_mut().filter(|_| scale != 0.0) {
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

/// An index in `0..n`, uniform (Lemire's multiply-shift; the bias is below 2⁻³²).
fn uniform_index(rng: &mut Xoshiro256PlusPlus, n: usize) -> usize {
    ((rng.next_u64() as u128 * n as u128) >> 64) as usize
}

/// `Σ a·b` in f32 (the loss is a training signal; the estimator and verifier judge the result).
fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::seeded_rng;
    use vigil_nn::{Activation, Init, SpecBound};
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
        let t = Target::new(p, None, 4, 1, &[]).unwrap();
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
        let (centre, half) = split(&[0.0, 0.0, 0.0], &[4.0, 1.0, 2.0], 6, &[]);
        assert_eq!(centre.len(), 18);
        let volume: f64 =
            half.chunks_exact(3).map(|h| h.iter().map(|v| 2.0 * *v as f64).product::<f64>()).sum();
        assert!((volume - 8.0).abs() < 1e-9, "{volume}");
        // 4 → 2+2 first, then the 2-wide sides: no box is split along its 1-wide side yet.
        assert!(half.chunks_exact(3).all(|h| h[1] == 0.5), "{half:?}");
        let (_, one) = split(&[0.0], &[0.0], 5, &[]);
        assert_eq!(one.len(), 1, "a point is not split");
        // Cuts first, while the count allows: x1 = 0.25 (2 boxes), then x0 = 1 (4), not x2 = 1
        // (would make 8), then the widest side.
        let (centre, half) =
            split(&[0.0, 0.0, 0.0], &[4.0, 1.0, 2.0], 5, &[(1, 0.25), (0, 1.0), (2, 1.0)]);
        let lo: Vec<[f32; 3]> = centre
            .chunks_exact(3)
            .zip(half.chunks_exact(3))
            .map(|(c, h)| [c[0] - h[0], c[1] - h[1], c[2] - h[2]])
            .collect();
        assert_eq!(lo.len(), 5);
        assert!(lo.iter().any(|l| l[1] == 0.25) && lo.iter().any(|l| l[0] == 1.0), "{lo:?}");
        assert!(lo.iter().all(|l| l[2] == 0.0), "{lo:?}");
    }

    #[test]
    fn a_fine_partition_tiles_the_box_as_a_scan_would() {
        // The reference: split the first widest box across its first widest side, by scan.
        fn by_scan(lo: &[f64], hi: &[f64], count: usize) -> Vec<(Vec<f64>, Vec<f64>)> {
            let mut boxes = vec![(lo.to_vec(), hi.to_vec())];
            while boxes.len() < count {
                let (mut k, mut j, mut width) = (0, 0, f64::NEG_INFINITY);
                for (i, (l, h)) in boxes.iter().enumerate() {
                    for d in 0..l.len() {
                        if h[d] - l[d] > width {
                            (k, j, width) = (i, d, h[d] - l[d]);
                        }
                    }
                }
                let mid = 0.5 * (boxes[k].0[j] + boxes[k].1[j]);
                let mut above = boxes[k].clone();
                above.0[j] = mid;
                boxes[k].1[j] = mid;
                boxes.push(above);
            }
            boxes
        }
        let lo = vec![0.0; 13];
        let mut hi = vec![1.0; 13];
        hi[5] = 0.05;
        hi[11] = 0.3;
        for count in [5, 64, 300, 4096] {
            let (centre, half) = split(&lo, &hi, count, &[]);
            let expected = by_scan(&lo, &hi, count);
            let c: Vec<f32> = expected
                .iter()
                .flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (a + b)) as f32))
                .collect();
            let r: Vec<f32> = expected
                .iter()
                .flat_map(|(l, h)| l.iter().zip(h).map(|(a, b)| (0.5 * (b - a)) as f32))
                .collect();
            assert_eq!((centre, half), (c, r), "{count} cells");
        }
    }

    /// The bound hinge of one update of `config`'s loss on `net`, drawing from `seed`.
    fn bound_hinge(net: &Network, config: &PropertyLossConfig, seed: u64) -> f64 {
        let mut loss = PropertyLoss::new(config, &properties(), 3, 4, None).unwrap();
        let mut grads = Gradients::zeros_like(net);
        loss.step(net, &[], 0, &mut seeded_rng(seed), None, &mut grads).unwrap().bound
    }

    #[test]
    fn drawn_sub_boxes_estimate_the_bound_over_all_of_them() {
        let net = network();
        let all = PropertyLossConfig { sub_boxes: 64, ..config(PropertyLossMode::Certified) };
        let bound = |config: &PropertyLossConfig, seed| bound_hinge(&net, config, seed);
        let exact = bound(&all, 0);
        // As many drawn as there are: the bound over all of them, to the bit.
        let every = PropertyLossConfig { boxes_per_update: Some(64), ..all.clone() };
        assert_eq!(bound(&every, 0), exact);
        // 8 of 64 drawn: each draw differs, their mean is the whole partition's (unbiased).
        let eight = PropertyLossConfig { boxes_per_update: Some(8), ..all };
        let draws: Vec<f64> = (0..400).map(|seed| bound(&eight, seed)).collect();
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        let sd = (draws.iter().map(|d| (d - mean).powi(2)).sum::<f64>() / 399.0).sqrt();
        assert!(sd > 0.0, "the draws differ");
        assert!((mean - exact).abs() < 4.0 * sd / 20.0, "{mean} vs {exact} (sd {sd})");
    }

    #[test]
    fn smaller_boxes_inside_the_sub_boxes_bound_no_worse() {
        // Interval bounds are monotone in the box: a box inside a sub-box has a margin bound at
        // least the sub-box's, so the hinge over boxes at 30% of the size is at most the whole
        // sub-boxes' at every draw, and lower on average; at 100% it is the sub-boxes' bits.
        let net = network();
        let full = PropertyLossConfig { sub_boxes: 16, ..config(PropertyLossMode::Certified) };
        let bound = |config: &PropertyLossConfig, seed| bound_hinge(&net, config, seed);
        let whole = bound(&full, 0);
        assert!(whole > 0.1, "the hinge is active ({whole})");
        assert_eq!(bound(&PropertyLossConfig { box_scale: 1.0, ..full.clone() }, 5), whole);
        let small = PropertyLossConfig { box_scale: 0.3, ..full };
        let draws: Vec<f64> = (0..50).map(|seed| bound(&small, seed)).collect();
        assert!(draws.iter().all(|d| *d <= whole + 1e-6), "{draws:?} vs {whole}");
        let mean = draws.iter().sum::<f64>() / draws.len() as f64;
        assert!(mean < 0.9 * whole, "{mean} vs {whole}");
        assert!(draws.iter().any(|d| *d != draws[0]), "the boxes move between draws");
    }

    /// The loss as a function of the network, with the same points every call.
    fn loss_of(net: &Network, mode: PropertyLossMode, bound: SpecBound) -> (f64, Gradients) {
        let config = PropertyLossConfig { bound, ..config(mode) };
        let mut loss = PropertyLoss::new(&config, &properties(), 3, 4, None).unwrap();
        let mut grads = Gradients::zeros_like(net);
        let s = loss.step(net, &[], 0, &mut seeded_rng(3), None, &mut grads).unwrap();
        // β = 1 at once (no warm-up): the loss is sampled + bound.
        let value =
            if mode == PropertyLossMode::Certified { s.sampled + s.bound } else { s.sampled };
        (value, grads)
    }

    #[test]
    fn hinge_and_bound_gradients_match_finite_differences() {
        let net = network();
        for (mode, bound) in [
            (PropertyLossMode::Sampled, SpecBound::Interval),
            (PropertyLossMode::Certified, SpecBound::Interval),
            (PropertyLossMode::Certified, SpecBound::CrownInterval),
        ] {
            let (value, grads) = loss_of(&net, mode, bound);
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
                    let numeric = (loss_of(&plus, mode, bound).0 - loss_of(&minus, mode, bound).0)
                        / (2.0 * h as f64);
                    let analytic = grads.layers[layer].0[idx] as f64;
                    assert!(
                        (numeric - analytic).abs() < 2e-2 * (1.0 + numeric.abs()),
                        "{mode:?} {bound:?} layer {layer} w[{idx}]: {numeric} vs {analytic}"
                    );
                    checked += (analytic != 0.0) as usize;
                }
            }
            assert!(checked > 20, "{mode:?}: only {checked} non-zero gradients checked");
        }
    }

    #[test]
    fn before_start_the_loss_is_measured_not_trained_on() {
        let net = network();
        let config = PropertyLossConfig { start: 1000, ..config(PropertyLossMode::Certified) };
        let mut loss = PropertyLoss::new(&config, &properties(), 3, 4, None).unwrap();
        for (steps, trained) in [(999, false), (1000, true)] {
            let mut grads = Gradients::zeros_like(&net);
            let s = loss.step(&net, &[], steps, &mut seeded_rng(3), None, &mut grads).unwrap();
            assert!(s.sampled > 0.1 && s.bound > 0.1, "measured at {steps}: {s:?}");
            assert_eq!(grads.norm() > 0.0, trained, "at {steps} steps");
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
        let through_head =
            Target::new(p, Some(&crate::dqn::dueling_head(n)), n + 1, 1, &[]).unwrap();
        let direct = Target::new(p, None, n, 1, &[]).unwrap();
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
