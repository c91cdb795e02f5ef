//! The sampled violation estimator: the paper's Algorithm 1.
//!
//! Given a network, the current state `s`, properties and a sample count `m`: take the
//! properties whose input box contains `s` (P′), draw `m` uniform samples from each box,
//! evaluate them in one batched forward pass, and count the samples whose output lies in the
//! unsafe region. The violation is `count / (m · |P′|)`; no property contains `s` → 0.
//!
//! Sampling is split into fixed-size chunks, each with its own generator seeded from the call's
//! seed and the chunk's index, so results depend only on the seed — not on the number of
//! threads. Large sample counts spread chunks over rayon's threads.

use crate::property::Property;
use crate::stats::clopper_pearson;
use crate::SpecError;
use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use rayon::prelude::*;
use vigil_nn::{Network, Workspace};

/// Samples per chunk: one generator and one forward pass each.
const CHUNK: usize = 8192;
/// From this many samples per property on, chunks run in parallel.
const PARALLEL_FROM: usize = 4 * CHUNK;

/// The estimate for one property.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PropertyEstimate {
    /// Position of the property in the list given to the estimator.
    pub index: usize,
    pub name: String,
    pub samples: u64,
    pub violations: u64,
    /// `violations / samples`.
    pub violation: f64,
}

impl PropertyEstimate {
    /// Exact (Clopper–Pearson) interval of the violation at `confidence`, e.g. 0.95.
    pub fn interval(&self, confidence: f64) -> (f64, f64) {
        clopper_pearson(self.violations, self.samples, confidence)
    }
}

/// The estimate over all properties whose box contains the state. Intervals are computed on
/// request, so that the training loop, which needs only the violation, does not pay for them.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Estimate {
    /// `Σ violations / (m · |P′|)`; 0 when no property is active.
    pub violation: f64,
    pub samples: u64,
    pub violations: u64,
    /// One entry per active property (P′), in the order given.
    pub active: Vec<PropertyEstimate>,
}

impl Estimate {
    /// Clopper–Pearson interval of the pooled violation at `confidence`. With equal samples
    /// per property the pooled count is a sum of binomials whose variance is at most that of
    /// one binomial in the mean violation, so the interval is exact for one property and
    /// conservative for several.
    pub fn interval(&self, confidence: f64) -> (f64, f64) {
        clopper_pearson(self.violations, self.samples, confidence)
    }
}

/// Reusable estimator: owns its sample buffers, network workspace and random stream, so that
/// [`ViolationEstimator::penalty`], called at every training step, allocates nothing after the
/// first call.
pub struct ViolationEstimator {
    samples: usize,
    rng: Xoshiro256PlusPlus,
    lo: Vec<f32>,
    width: Vec<f32>,
    inputs: Vec<f32>,
    workspace: Workspace,
}

/// Uniform floats in [lo, hi] for each input, row after row: first 24-bit uniforms, two per
/// 64-bit draw, then the affine map per row (two simple passes instead of one with a modulo
/// in its inner loop).
fn fill_uniform(rng: &mut Xoshiro256PlusPlus, lo: &[f32], width: &[f32], out: &mut [f32]) {
    const SCALE: f32 = 1.0 / (1u32 << 24) as f32;
    let mut pairs = out.chunks_exact_mut(2);
    for pair in &mut pairs {
        let r = rng.next_u64();
        pair[0] = (r >> 40) as f32 * SCALE;
        pair[1] = ((r >> 8) & 0xFF_FFFF) as f32 * SCALE;
    }
    if let [last] = pairs.into_remainder() {
        *last = (rng.next_u64() >> 40) as f32 * SCALE;
    }
    for row in out.chunks_exact_mut(lo.len()) {
        for ((x, l), w) in row.iter_mut().zip(lo).zip(width) {
            *x = l + *x * w;
        }
    }
}

/// The box being sampled, in f32: lower corners and widths.
struct Sampler<'a> {
    lo: &'a [f32],
    width: &'a [f32],
}

impl Sampler<'_> {
    /// Counts the unsafe outputs among `rows` samples drawn from a generator seeded by `seed`.
    fn count(
        &self,
        net: &Network,
        property: &Property,
        seed: u64,
        rows: usize,
        inputs: &mut Vec<f32>,
        workspace: &mut Workspace,
    ) -> u64 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        inputs.resize(rows * self.lo.len(), 0.0);
        fill_uniform(&mut rng, self.lo, self.width, inputs);
        let outputs = net
            .forward_batch(inputs, rows, workspace)
            .expect("the property's dimensions were checked against the network");
        outputs.chunks_exact(net.outputs()).filter(|y| property.unsafe_region.contains(y)).count()
            as u64
    }
}

/// Errors unless the state and every property fit the network.
fn check_inputs(
    net: &Network,
    state: Option<&[f32]>,
    properties: &[Property],
) -> Result<(), SpecError> {
    if let Some(s) = state {
        if s.len() != net.inputs() {
            return Err(SpecError::Invalid(format!(
                "the state has {} values but the network has {} inputs",
                s.len(),
                net.inputs()
            )));
        }
        if let Some(i) = s.iter().position(|v| !v.is_finite()) {
            return Err(SpecError::Invalid(format!(
                "state value {i} is {}, expected a finite number",
                s[i]
            )));
        }
    }
    properties.iter().try_for_each(|p| p.check_dims(net.inputs(), net.outputs()))
}

/// A well-mixed seed for chunk `chunk` of a call seeded with `base` (SplitMix64 finaliser).
fn chunk_seed(base: u64, chunk: u64) -> u64 {
    let mut z = base ^ chunk.wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl ViolationEstimator {
    /// An estimator drawing `samples` points per active property, its stream seeded by `seed`.
    pub fn new(samples: usize, seed: u64) -> Result<Self, SpecError> {
        if samples == 0 {
            return Err(SpecError::Invalid("the sample count must be at least 1".into()));
        }
        Ok(ViolationEstimator {
            samples,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            lo: Vec::new(),
            width: Vec::new(),
            inputs: Vec::new(),
            workspace: Workspace::default(),
        })
    }

    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Algorithm 1: the properties whose box contains `state` (all of them when `state` is
    /// `None`, the verifier's setting) are sampled over their whole box.
    pub fn estimate(
        &mut self,
        net: &Network,
        state: Option<&[f32]>,
        properties: &[Property],
    ) -> Result<Estimate, SpecError> {
        check_inputs(net, state, properties)?;
        let mut active = Vec::new();
        for (index, property) in properties.iter().enumerate() {
            if state.is_some_and(|s| !property.input.contains(s)) {
                continue;
            }
            let violations = self.count(net, property);
            let samples = self.samples as u64;
            active.push(PropertyEstimate {
                index,
                name: property.name.clone(),
                samples,
                violations,
                violation: violations as f64 / samples as f64,
            });
        }
        let samples: u64 = active.iter().map(|p| p.samples).sum();
        let violations: u64 = active.iter().map(|p| p.violations).sum();
        Ok(Estimate {
            violation: if samples == 0 { 0.0 } else { violations as f64 / samples as f64 },
            samples,
            violations,
            active,
        })
    }

    /// The violation alone — the reward penalty of a training step — without building an
    /// [`Estimate`]: the same number as `estimate(..).violation` for the same stream position.
    pub fn penalty(
        &mut self,
        net: &Network,
        state: &[f32],
        properties: &[Property],
    ) -> Result<f64, SpecError> {
        check_inputs(net, Some(state), properties)?;
        let (mut active, mut violations) = (0u64, 0u64);
        for property in properties.iter().filter(|p| p.input.contains(state)) {
            violations += self.count(net, property);
            active += 1;
        }
        Ok(if active == 0 {
            0.0
        } else {
            violations as f64 / (active * self.samples as u64) as f64
        })
    }

    /// Unsafe samples among `self.samples` uniform draws from the property's box.
    fn count(&mut self, net: &Network, property: &Property) -> u64 {
        let base = self.rng.next_u64();
        let Self { samples: m, lo, width, inputs, workspace, .. } = self;
        let m = *m;
        lo.clear();
        lo.extend(property.input.lo.iter().map(|v| *v as f32));
        width.clear();
        width.extend(property.input.lo.iter().zip(&property.input.hi).map(|(l, h)| (h - l) as f32));
        let sampler = Sampler { lo, width };
        let chunks = m.div_ceil(CHUNK);
        let chunk = |c: usize, inputs: &mut Vec<f32>, ws: &mut Workspace| {
            let rows = CHUNK.min(m - c * CHUNK);
            sampler.count(net, property, chunk_seed(base, c as u64), rows, inputs, ws)
        };
        if m < PARALLEL_FROM {
            (0..chunks).map(|c| chunk(c, inputs, workspace)).sum()
        } else {
            (0..chunks)
                .into_par_iter()
                .map_init(|| (Vec::new(), Workspace::default()), |(i, ws), c| chunk(c, i, ws))
                .sum()
        }
    }
}
