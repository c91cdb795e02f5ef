//! The reward penalty Z of the paper's Equation 4 and the properties it is computed over.
//!
//! [`Penalty`] holds the task's hard-coded properties and a bounded store of online properties
//! (the oldest is evicted first), and computes for a whole batch of environment states the
//! sampled violation vₜ of the policy as it is when the step is taken (Algorithm 1: the mean
//! over the properties whose box contains sₜ) through one batched estimator call.

use crate::config::{PenaltyConfig, PenaltyKind, Precondition};
use crate::RlError;
use vigil_env::{Action, Env};
use vigil_nn::Network;
use vigil_spec::{BatchEstimator, BoxRegion, InputRegion, Property};

/// States tested at once against one property's box in [`Penalty::candidates`].
const STATE_LANES: usize = 16;

/// What [`Penalty::evaluate`] finds at each state.
pub struct Violations<'a> {
    /// vₜ over the penalty's properties, hard-coded and online (what Z is made of).
    pub own: &'a [f32],
    /// vₜ over the task's hard-coded properties only.
    pub hard_coded: &'a [f32],
    /// |P′|: how many of the penalty's properties are active.
    pub active: &'a [u32],
}

/// The reward penalty Z of a run: none, `weight × cost`, or `weight ×` the sampled violation
/// of the properties (hard-coded and online) active in the current state.
pub struct Penalty {
    config: PenaltyConfig,
    /// Hard-coded properties first, then the online ones, oldest first.
    properties: Vec<Property>,
    hard_coded: usize,
    /// Online properties created so far (names them `online_<k>`).
    created: u64,
    estimator: BatchEstimator,
    violation: Vec<f32>,
    hard_coded_violation: Vec<f32>,
    active: Vec<u32>,
    /// The properties' boxes as the f32 bounds `InputRegion::contains` compares with,
    /// property-major (`lo[p · d + j]` for property `p`, input `j`), for
    /// [`Penalty::candidates`].
    box_lo: Vec<f32>,
    box_hi: Vec<f32>,
    /// Scratch of [`Penalty::candidates`]: the states by groups of [`STATE_LANES`], input by
    /// input; the indices of the properties that pass.
    inside: Vec<f32>,
    candidates: Vec<usize>,
}

impl Penalty {
    /// The penalty over `hard_coded` properties for a policy with `inputs` inputs and
    /// `outputs` outputs, sampling from a stream seeded by `seed`.
    pub fn new(
        config: &PenaltyConfig,
        hard_coded: Vec<Property>,
        inputs: usize,
        outputs: usize,
        seed: u64,
    ) -> Result<Self, RlError> {
        let estimator = BatchEstimator::new(inputs, outputs, config.samples, seed)?;
        for p in &hard_coded {
            estimator.check(p)?;
        }
        Ok(Penalty {
            config: config.clone(),
            hard_coded: hard_coded.len(),
            properties: hard_coded,
            created: 0,
            estimator,
            violation: Vec::new(),
            hard_coded_violation: Vec::new(),
            active: Vec::new(),
            box_lo: Vec::new(),
            box_hi: Vec::new(),
            inside: Vec::new(),
            candidates: Vec::new(),
        }
        .with_boxes())
    }

    /// Rebuilds the box table after the properties changed.
    fn with_boxes(mut self) -> Self {
        self.rebuild_boxes();
        self
    }

    fn rebuild_boxes(&mut self) {
        let count = self.properties.len();
        let d = self.estimator.inputs();
        self.box_lo.clear();
        self.box_hi.clear();
        self.box_lo.resize(d * count, f32::NEG_INFINITY);
        self.box_hi.resize(d * count, f32::INFINITY);
        for (p, property) in self.properties.iter().enumerate() {
            let b = property.input.bounds();
            for (j, (l, h)) in b.lo().iter().zip(b.hi()).enumerate().take(d) {
                self.box_lo[p * d + j] = *l as f32;
                self.box_hi[p * d + j] = *h as f32;
            }
        }
    }

    /// The indices, in order, of the properties whose box holds at least one of `states`: a
    /// superset of those the estimator finds active (it tests each pair again, polytope
    /// constraints included), so that it tests 16 states against a few properties rather
    /// than against the whole online store. Compared as `InputRegion::contains` compares,
    /// property by property, each input across [`STATE_LANES`] states at once, stopping at
    /// the first input no state passes (an online box is a small box around one state).
    fn candidates(&mut self, states: &[f32]) {
        let count = self.properties.len();
        let d = self.estimator.inputs();
        let n = states.len() / d;
        let groups = n.div_ceil(STATE_LANES);
        // Input j of state i at inside[(g · d + j) · LANES + l], i = g · LANES + l; lanes past
        // the last state hold NaN, which no box holds.
        self.inside.clear();
        self.inside.resize(groups * d * STATE_LANES, f32::NAN);
        for (i, s) in states.chunks_exact(d).enumerate() {
            let (g, l) = (i / STATE_LANES, i % STATE_LANES);
            for (j, v) in s.iter().enumerate() {
                self.inside[(g * d + j) * STATE_LANES + l] = *v;
            }
        }
        self.candidates.clear();
        for p in 0..count {
            let (lo, hi) = (&self.box_lo[p * d..(p + 1) * d], &self.box_hi[p * d..(p + 1) * d]);
            let holds_one = self.inside.chunks_exact(d * STATE_LANES).any(|group| {
                let mut alive = [1u32; STATE_LANES];
                for ((column, l), h) in group.chunks_exact(STATE_LANES).zip(lo).zip(hi) {
                    // Lanes of one width (u32 beside f32) so that this vectorises.
                    for (a, v) in alive.iter_mut().zip(column) {
                        *a &= ((*l <= *v) & (*v <= *h)) as u32;
                    }
                    if alive.iter().fold(0, |acc, a| acc | a) == 0 {
                        return false;
                    }
                }
                true
            });
            if holds_one {
                self.candidates.push(p);
            }
        }
    }

    /// Restarts the sampling stream (at a checkpoint boundary, so a resumed run draws the same
    /// samples as one that was never stopped).
    pub fn reseed(&mut self, seed: u64) -> Result<(), RlError> {
        let (inputs, outputs) = (self.estimator.inputs(), self.estimator.outputs());
        self.estimator = BatchEstimator::new(inputs, outputs, self.config.samples, seed)?;
        Ok(())
    }

    /// Which penalty this is.
    pub fn kind(&self) -> PenaltyKind {
        self.config.kind
    }

    /// For every state of `states` (row-major) under `policy`: vₜ over the penalty's own
    /// properties (hard-coded and online), vₜ over the task's hard-coded ones only (the same
    /// number for every algorithm, and what `vigil eval` reports), and |P′|.
    pub fn evaluate(
        &mut self,
        policy: &Network,
        states: &[f32],
    ) -> Result<Violations<'_>, RlError> {
        let n = states.len() / policy.inputs();
        self.violation.resize(n, 0.0);
        self.hard_coded_violation.resize(n, 0.0);
        self.active.resize(n, 0);
        if self.config.precondition == Precondition::AroundState {
            return self.evaluate_around_states(policy, states);
        }
        // Only the properties some state can activate: the same (state, property) pairs in
        // the same order, so the same samples and the same means.
        if states.len().is_multiple_of(self.estimator.inputs()) {
            self.candidates(states);
        } else {
            // The estimator reports the shape error.
            self.candidates.clear();
            self.candidates.extend(0..self.properties.len());
        }
        let properties: Vec<&Property> =
            self.candidates.iter().map(|&p| &self.properties[p]).collect();
        self.estimator.penalties(
            policy,
            states,
            &properties,
            &mut self.violation,
            &mut self.active,
        )?;
        if self.online_count() == 0 {
            self.hard_coded_violation.copy_from_slice(&self.violation);
        } else {
            let hard_coded = self.candidates.iter().take_while(|&&p| p < self.hard_coded).count();
            self.estimator.violation_over_first(hard_coded, &mut self.hard_coded_violation);
        }
        Ok(Violations {
            own: &self.violation,
            hard_coded: &self.hard_coded_violation,
            active: &self.active,
        })
    }

    /// [`Penalty::evaluate`] with `precondition = "around-state"`: each state's active
    /// properties cut to the box sₜ ± ε, one estimator call per state; the hard-coded
    /// violation stays over the properties' whole input sets (comparable with other runs).
    fn evaluate_around_states(
        &mut self,
        policy: &Network,
        states: &[f32],
    ) -> Result<Violations<'_>, RlError> {
        let d = policy.inputs();
        let eps = self.config.precondition_eps;
        for (i, s) in states.chunks_exact(d).enumerate() {
            let local: Vec<Property> = self
                .properties
                .iter()
                .filter(|p| p.input.contains(s))
                .map(|p| around(p, s, eps))
                .collect::<Result<_, _>>()?;
            let (v, a) = (&mut self.violation[i..i + 1], &mut self.active[i..i + 1]);
            self.estimator.penalties(policy, s, &local, v, a)?;
        }
        let mut active = vec![0u32; states.len() / d];
        self.estimator.penalties(
            policy,
            states,
            &self.properties[..self.hard_coded],
            &mut self.hard_coded_violation,
            &mut active,
        )?;
        Ok(Violations {
            own: &self.violation,
            hard_coded: &self.hard_coded_violation,
            active: &self.active,
        })
    }

    /// Z for one step after `env_steps` environment steps.
    pub fn z(&self, env_steps: u64, cost: f32, violation: f32) -> f32 {
        let w = self.config.weight_at(env_steps) as f32;
        match self.config.kind {
            PenaltyKind::None => 0.0,
            PenaltyKind::Cost => w * cost,
            PenaltyKind::Violation => w * violation,
        }
    }

    /// Online properties are part of the violation method only.
    pub fn uses_online_properties(&self) -> bool {
        self.config.kind == PenaltyKind::Violation
            && self.config.online
            && self.config.online_max > 0
    }

    /// After an unsafe step from `obs` that no property covered: adds the online property
    /// "box obs ± ε ⇒ not `action`", evicting the oldest when the store is full.
    pub fn add_online<E: Env + ?Sized>(
        &mut self,
        env: &E,
        obs: &[f32],
        action: Action<'_>,
    ) -> Result<(), RlError> {
        let mut property = vigil_env::properties::online(
            obs,
            env.observation_space(),
            env.action_space(),
            action,
            self.config.online_eps,
            self.config.action_radius,
        )?;
        self.estimator.check(&property)?;
        self.created += 1;
        property.name = format!("online_{}", self.created);
        if self.online_count() >= self.config.online_max {
            self.properties.remove(self.hard_coded);
        }
        self.properties.push(property);
        self.rebuild_boxes();
        Ok(())
    }

    /// With `online_in_boxes`: whether an unsafe step from `obs` (inside some property's box)
    /// taking `action` adds an online property, because none of the properties containing
    /// `obs` forbids `action` — judged on the output that stands for it: the one-hot vector of
    /// a discrete action, a continuous action itself. Always false without the setting.
    pub fn adds_online_in_boxes(&self, obs: &[f32], action: Action<'_>) -> bool {
        if !self.config.online_in_boxes {
            return false;
        }
        let output = |k: usize| match action {
            Action::Discrete(a) => (0..k).map(|j| (j == a) as u8 as f32).collect::<Vec<_>>(),
            Action::Continuous(a) => a.to_vec(),
        };
        !self.properties.iter().filter(|p| p.input.contains(obs)).any(|p| {
            let k = p.unsafe_region.outputs();
            let y = output(k);
            y.len() == k && p.unsafe_region.contains(&y)
        })
    }

    /// Online properties created so far and still kept.
    pub fn online_count(&self) -> usize {
        self.properties.len() - self.hard_coded
    }

    /// The online properties, oldest first.
    pub fn online(&self) -> &[Property] {
        &self.properties[self.hard_coded..]
    }

    /// Online properties created over the run (some may have been dropped since).
    pub fn created(&self) -> u64 {
        self.created
    }

    /// Restores the online store of a checkpoint.
    pub fn restore_online(&mut self, online: Vec<Property>, created: u64) -> Result<(), RlError> {
        for p in &online {
            self.estimator.check(p)?;
        }
        self.properties.truncate(self.hard_coded);
        self.properties.extend(online);
        self.created = created;
        self.rebuild_boxes();
        Ok(())
    }
}

/// `property` with its input set cut to the box `state ± eps` (which holds `state`, so the cut
/// is never empty when the property is active).
fn around(property: &Property, state: &[f32], eps: f64) -> Result<Property, RlError> {
    let b = property.input.bounds();
    let (lo, hi): (Vec<f64>, Vec<f64>) = (0..b.dim())
        .map(|j| {
            let s = state[j] as f64;
            ((s - eps).max(b.lo()[j]).min(s), (s + eps).min(b.hi()[j]).max(s))
        })
        .unzip();
    let input = InputRegion::new(BoxRegion::new(lo, hi)?, property.input.constraints().to_vec())?;
    Ok(Property { input, ..property.clone() })
}

#[cfg(test)]
mod tests {
    use super::*;
    use vigil_spec::OutputRegion;

    /// "x₀ ≤ 0.05 ⇒ the arg-max is not 0 or 1", over 2 inputs and 3 outputs.
    fn penalty(online_in_boxes: bool) -> Penalty {
        let input = BoxRegion::new(vec![0.0, 0.0], vec![0.05, 1.0]).unwrap();
        let p = Property::new("near_left", input, OutputRegion::argmax_in(3, &[0, 1]).unwrap());
        let config = PenaltyConfig {
            kind: PenaltyKind::Violation,
            online_in_boxes,
            ..PenaltyConfig::default()
        };
        Penalty::new(&config, vec![p], 2, 3, 1).unwrap()
    }

    #[test]
    fn online_properties_inside_boxes_only_for_actions_no_property_there_forbids() {
        let inside = [0.01, 0.5];
        assert!(!penalty(false).adds_online_in_boxes(&inside, Action::Discrete(2)));
        let p = penalty(true);
        assert!(p.adds_online_in_boxes(&inside, Action::Discrete(2)), "allowed in the box");
        assert!(!p.adds_online_in_boxes(&inside, Action::Discrete(0)), "the box forbids it");
        assert!(!p.adds_online_in_boxes(&inside, Action::Discrete(1)), "the box forbids it");
    }
}
