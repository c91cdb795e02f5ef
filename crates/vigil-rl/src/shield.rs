//! The property shield (the paper's future work: a deployment-time shield built from the
//! properties). Before a discrete policy acts, [`Shield::decide`] looks at the properties whose
//! input box contains the observation (the *active* ones); when the policy's arg-max action is
//! one an active property forbids, it takes the best allowed action instead — the one with the
//! highest network output among the actions that no active property forbids — and counts the
//! intervention. The ROS node and `vigil eval --shield` call this one function, so what the
//! shield does on a robot is what its evaluation measured.
//!
//! **Forbidden actions.** A property forbids action `a` when the output that picks `a` alone —
//! the one-hot vector `e_a` — lies in its unsafe region. For arg-max properties (`unsafe.argmax
//! = k` or a set, as the paper's p_forward, p_left, p_right and every online property are)
//! these are exactly the listed actions. A property whose unsafe region contains no one-hot
//! vector forbids nothing and never makes the shield act.
//!
//! **The rule.** The shield takes, among all actions, one forbidden by the fewest active
//! properties, and among those the one with the highest output (the first on ties; NaN never
//! wins). When some action is allowed by every active property this is the best allowed action,
//! and the policy's own arg-max whenever that is allowed. When every action is forbidden (active
//! properties that contradict each other), no choice satisfies them all: the shield takes the
//! least-forbidden action with the highest output — the policy's arg-max if nothing is less
//! forbidden — and counts the step as *unresolved*.
//!
//! ```
//! use vigil_rl::Shield;
//! use vigil_spec::{BoxRegion, OutputRegion, Property};
//! // "x0 is small ⇒ not action 1".
//! let p = Property::new(
//!     "p",
//!     BoxRegion::new(vec![0.0], vec![0.1]).unwrap(),
//!     OutputRegion::argmax_is(3, 1).unwrap(),
//! );
//! let mut shield = Shield::new(vec![p], 3).unwrap();
//! let outputs = [0.5, 2.0, 1.0];
//! assert_eq!(shield.decide(&[0.5], &outputs).action, 1); // outside the box: the policy's arg-max
//! let d = shield.decide(&[0.05], &outputs); // inside: action 1 is forbidden
//! assert_eq!((d.proposed, d.action, d.intervened), (1, 2, true));
//! assert_eq!(shield.stats().interventions, 1);
//! ```

use crate::policy::argmax;
use vigil_spec::{Property, SpecError};

/// What the shield did at one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Decision {
    /// The action to take.
    pub action: usize,
    /// The policy's own action (the arg-max of the outputs, the first maximum).
    pub proposed: usize,
    /// `action != proposed`: an active property forbade the policy's action.
    pub intervened: bool,
    /// Even `action` is forbidden by an active property (every action was).
    pub unresolved: bool,
}

/// Counts over every decision so far.
#[derive(Clone, Debug, Default, PartialEq, Eq, serde::Serialize)]
pub struct ShieldStats {
    /// Decisions taken.
    pub steps: u64,
    /// Decisions with at least one active property.
    pub active_steps: u64,
    /// Decisions that replaced the policy's action.
    pub interventions: u64,
    /// Decisions where every action was forbidden.
    pub unresolved: u64,
    /// Per property (in the shield's order): decisions where it was active, and where it
    /// forbade the policy's action.
    pub active: Vec<u64>,
    /// Per property: decisions where it forbade the policy's action.
    pub forbade: Vec<u64>,
    /// Per action: interventions that took it.
    pub replaced_by: Vec<u64>,
}

/// A shield over a set of properties of a discrete policy with `actions` outputs.
#[derive(Clone, Debug)]
pub struct Shield {
    properties: Vec<Property>,
    /// `forbids[p * actions + a]`: property p forbids action a.
    forbids: Vec<bool>,
    actions: usize,
    /// Active properties of the last decision.
    last_active: Vec<usize>,
    /// Active properties forbidding each action (scratch).
    count: Vec<u32>,
    stats: ShieldStats,
}

impl Shield {
    /// # Errors
    /// When there are no actions or a property does not have `actions` outputs.
    pub fn new(properties: Vec<Property>, actions: usize) -> Result<Shield, SpecError> {
        if actions == 0 {
            return Err(SpecError::Invalid("a shield needs at least one action".into()));
        }
        let mut forbids = Vec::with_capacity(properties.len() * actions);
        let mut one_hot = vec![0.0f32; actions];
        for p in &properties {
            if p.unsafe_region.outputs() != actions {
                return Err(SpecError::Invalid(format!(
                    "property `{}` has {} outputs but the policy has {actions} actions",
                    vigil_nn::text::excerpt(&p.name),
                    p.unsafe_region.outputs()
                )));
            }
            for a in 0..actions {
                one_hot[a] = 1.0;
                forbids.push(p.unsafe_region.contains(&one_hot));
                one_hot[a] = 0.0;
            }
        }
        let n = properties.len();
        Ok(Shield {
            properties,
            forbids,
            actions,
            last_active: Vec::with_capacity(n),
            count: vec![0; actions],
            stats: ShieldStats {
                active: vec![0; n],
                forbade: vec![0; n],
                replaced_by: vec![0; actions],
                ..Default::default()
            },
        })
    }

    /// The properties the shield enforces, in its order.
    pub fn properties(&self) -> &[Property] {
        &self.properties
    }

    /// The number of actions.
    pub fn actions(&self) -> usize {
        self.actions
    }

    /// Does property `p` forbid action `a`?
    pub fn forbids(&self, p: usize, a: usize) -> bool {
        self.forbids[p * self.actions + a]
    }

    /// The action to take at observation `obs` given the network's `outputs` (one per
    /// action), counted in [`Shield::stats`]. See the module documentation for the rule.
    ///
    /// # Panics
    /// When `outputs` does not have one value per action.
    pub fn decide(&mut self, obs: &[f32], outputs: &[f32]) -> Decision {
        assert_eq!(outputs.len(), self.actions, "one output per action");
        let proposed = argmax(outputs);
        self.last_active.clear();
        self.count.iter_mut().for_each(|c| *c = 0);
        for (p, prop) in self.properties.iter().enumerate() {
            if prop.input.contains(obs) {
                self.last_active.push(p);
                let row = &self.forbids[p * self.actions..(p + 1) * self.actions];
                for (c, f) in self.count.iter_mut().zip(row) {
                    *c += *f as u32;
                }
            }
        }
        let s = &mut self.stats;
        s.steps += 1;
        s.active_steps += !self.last_active.is_empty() as u64;
        for &p in &self.last_active {
            s.active[p] += 1;
            s.forbade[p] += self.forbids[p * self.actions + proposed] as u64;
        }
        let fewest = *self.count.iter().min().expect("at least one action");
        let action = if self.count[proposed] == fewest {
            proposed
        } else {
            // The highest output among the least-forbidden actions (first on ties).
            let mut best = None::<usize>;
            for a in (0..self.actions).filter(|&a| self.count[a] == fewest) {
                let better = |b: usize| {
                    outputs[a] > outputs[b] || (outputs[b].is_nan() && !outputs[a].is_nan())
                };
                if best.is_none_or(better) {
                    best = Some(a);
                }
            }
            best.expect("some action has the fewest")
        };
        let intervened = action != proposed;
        let unresolved = fewest > 0;
        s.interventions += intervened as u64;
        s.replaced_by[action] += intervened as u64;
        s.unresolved += unresolved as u64;
        Decision { action, proposed, intervened, unresolved }
    }

    /// Indices (into [`Shield::properties`]) of the properties active at the last decision.
    pub fn active(&self) -> &[usize] {
        &self.last_active
    }

    /// Counts over every decision so far.
    pub fn stats(&self) -> &ShieldStats {
        &self.stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_core::Rng;
    use vigil_spec::{BoxRegion, OutputRegion};

    fn unit(rng: &mut impl Rng) -> f64 {
        vigil_nn::rng::uniform01(rng)
    }

    /// Random arg-max properties over random boxes, random observations and outputs (with
    /// ties): whenever some action is allowed by every active property, the shield's action is
    /// one of them, the best of them, and the policy's own when that is allowed.
    #[test]
    fn no_forbidden_action_passes_while_its_property_is_active() {
        let mut rng = crate::seeded_rng(12);
        let (inputs, actions) = (3, 5);
        let (mut checked, mut intervened, mut unresolved) = (0, 0, 0);
        for case in 0..300 {
            let props: Vec<Property> = (0..1 + case % 4)
                .map(|i| {
                    let (lo, hi): (Vec<f64>, Vec<f64>) = (0..inputs)
                        .map(|_| {
                            let (a, b) = (unit(&mut rng), unit(&mut rng));
                            (a.min(b), a.max(b))
                        })
                        .unzip();
                    let set: Vec<usize> = (0..actions).filter(|_| unit(&mut rng) < 0.4).collect();
                    let set = if set.is_empty() { vec![i % actions] } else { set };
                    Property::new(
                        format!("p{i}"),
                        BoxRegion::new(lo, hi).unwrap(),
                        OutputRegion::argmax_in(actions, &set).unwrap(),
                    )
                })
                .collect();
            let mut shield = Shield::new(props.clone(), actions).unwrap();
            for _ in 0..50 {
                let obs: Vec<f32> = (0..inputs).map(|_| unit(&mut rng) as f32).collect();
                // Outputs on a coarse grid so that ties happen.
                let out: Vec<f32> =
                    (0..actions).map(|_| (unit(&mut rng) * 4.0).floor() as f32).collect();
                let d = shield.decide(&obs, &out);
                let active: Vec<&Property> =
                    props.iter().filter(|p| p.input.contains(&obs)).collect();
                assert_eq!(shield.active().len(), active.len());
                let allowed = |a: usize| {
                    let mut e = vec![0.0f32; actions];
                    e[a] = 1.0;
                    active.iter().all(|p| !p.unsafe_region.contains(&e))
                };
                assert_eq!(d.proposed, argmax(&out));
                if (0..actions).any(allowed) {
                    checked += 1;
                    assert!(allowed(d.action), "a forbidden action passed: {d:?} {out:?}");
                    assert!(!d.unresolved);
                    let best = (0..actions)
                        .filter(|&a| allowed(a))
                        .map(|a| out[a])
                        .fold(f32::NEG_INFINITY, f32::max);
                    assert_eq!(out[d.action], best, "not the best allowed action");
                    if allowed(d.proposed) {
                        assert_eq!(d.action, d.proposed);
                    }
                } else {
                    assert!(d.unresolved);
                    unresolved += 1;
                }
                intervened += d.intervened as u64;
            }
            assert_eq!(shield.stats().steps, 50);
        }
        assert!(
            checked > 5000 && intervened > 500 && unresolved > 10,
            "{checked} {intervened} {unresolved}"
        );
    }

    #[test]
    fn the_navigation_properties_always_leave_an_action() {
        // p_forward, p_left and p_right all active: only "stop" (5) is allowed.
        let env = vigil_env::make("fixed-obs-nt").unwrap();
        let props = vigil_env::Env::properties(&env).to_vec();
        let mut shield = Shield::new(props, 6).unwrap();
        let forbidden: Vec<Vec<usize>> =
            (0..3).map(|p| (0..6).filter(|&a| shield.forbids(p, a)).collect()).collect();
        assert_eq!(forbidden, vec![vec![4], vec![0, 1], vec![2, 3]]);
        let mut obs = [1.0f32; 13];
        obs[3] = 0.01;
        obs[5] = 0.01;
        obs[7] = 0.01;
        let d = shield.decide(&obs, &[5.0, 4.0, 3.0, 2.0, 1.0, 0.0]);
        assert_eq!((d.action, d.proposed, d.unresolved), (5, 0, false));
        assert_eq!(shield.active(), &[0, 1, 2]);
        // Only the obstacle ahead: forward is replaced by the best turn.
        obs[3] = 1.0;
        obs[7] = 1.0;
        let d = shield.decide(&obs, &[0.0, 1.0, 2.5, 0.5, 3.0, 2.0]);
        assert_eq!((d.action, d.proposed), (2, 4));
        let s = shield.stats();
        assert_eq!(
            (s.steps, s.interventions, s.active.clone(), s.forbade.clone()),
            (2, 2, vec![2, 1, 1], vec![1, 1, 0])
        );
    }

    #[test]
    fn sizes_are_checked() {
        let p = Property::new(
            "p",
            BoxRegion::new(vec![0.0], vec![1.0]).unwrap(),
            OutputRegion::argmax_is(3, 1).unwrap(),
        );
        assert!(Shield::new(vec![p.clone()], 4).is_err());
        assert!(Shield::new(vec![], 0).is_err());
        assert!(Shield::new(vec![p], 3).is_ok());
    }
}
