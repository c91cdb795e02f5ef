//! Task-level properties of the navigation tasks, built over a task's own observation layout.
//!
//! - Hard-coded properties (paper, Section 4.2): an input box where one lidar ray reads "very
//!   close" (`[0, threshold]`), every other lidar ray is free in `[0, 1]` and the two goal inputs
//!   lie in `[−1, 1]`; the unsafe outputs are "the arg-max is one of the forbidden actions".
//!   The paper's box gives the goal distance `[−1, 1]` although it is observed in `[0, 1]`; we
//!   keep the paper's box so that violation figures are comparable with the paper.
//! - Online properties: the box `s ± ε` around an unsafe state, clipped to the observation
//!   bounds, forbidding the action just taken (for continuous actions: forbidding outputs within
//!   a radius of it).

use crate::{Action, EnvError, Space};
use vigil_spec::{BoxRegion, OutputRegion, Property};

/// ε of the online property box (specification: 0.05 per input, ours).
pub const DEFAULT_ONLINE_EPS: f64 = 0.05;
/// Half-width of the forbidden output box of a continuous online property (specification).
pub const DEFAULT_ACTION_RADIUS: f64 = 0.05;

/// One hard-coded property of a lidar task: `ray` reads at most `threshold`; forbidden actions.
#[derive(Clone, Debug, PartialEq)]
pub struct RayProperty {
    /// Property name (`p_forward`, …).
    pub name: String,
    /// The lidar ray it reads.
    pub ray: usize,
    /// Normalised reading at or below which the property is active.
    pub threshold: f64,
    /// Discrete actions the arg-max must not be while active.
    pub forbidden: Vec<usize>,
}

/// The paper's three properties for the 11-ray, 6-action layout of `NAVIGATION.md`:
/// (name, ray, forbidden actions). Their threshold belongs to the robot ([`ray_threshold`]).
pub const PAPER_PROPERTIES: [(&str, usize, &[usize]); 3] =
    [("p_forward", 5, &[4]), ("p_left", 3, &[0, 1]), ("p_right", 7, &[2, 3])];

/// [`PAPER_PROPERTIES`] with the lidar threshold `threshold` (0.05 for the Burger, as in the
/// paper; see [`ray_threshold`]).
pub fn paper_properties(threshold: f64) -> Vec<RayProperty> {
    PAPER_PROPERTIES
        .iter()
        .map(|(name, ray, forbidden)| RayProperty {
            name: name.to_string(),
            ray: *ray,
            threshold,
            forbidden: forbidden.to_vec(),
        })
        .collect()
}

/// The normalised lidar threshold of the hard-coded properties for a robot of body `radius`
/// that needs `margin` metres beyond its body to turn away: `(radius + margin) / max_range`
/// (spec: margin 0.07 m, so (0.105 + 0.07) / 3.5 = 0.05 for the Burger and
/// (0.22 + 0.07) / 3.5 ≈ 0.0829 for the Waffle Pi). The quotient is rounded to 12 decimals so
/// that decimal inputs give the decimal result (0.175 / 3.5 is 0.049999999999999996 in
/// binary; the rounding moves the box edge by less than 10⁻¹² · max_range).
pub fn ray_threshold(radius: f64, margin: f64, max_range: f64) -> f64 {
    ((radius + margin) / max_range * 1e12).round() / 1e12
}

/// Builds the properties over an observation of `rays` lidar values followed by the goal
/// distance and heading, for a policy with `actions` outputs.
pub fn hard_coded(
    rays: usize,
    actions: usize,
    specs: &[RayProperty],
) -> Result<Vec<Property>, EnvError> {
    specs
        .iter()
        .map(|spec| {
            if spec.ray >= rays {
                return Err(EnvError::Mismatch(format!(
                    "property `{}` uses ray {} but the lidar has {rays} rays",
                    spec.name, spec.ray
                )));
            }
            let mut lo = vec![0.0; rays + 2];
            let mut hi = vec![1.0; rays + 2];
            hi[spec.ray] = spec.threshold;
            // Paper's box for both goal inputs (see the module documentation).
            lo[rays] = -1.0;
            lo[rays + 1] = -1.0;
            let input = BoxRegion::new(lo, hi)?;
            let unsafe_region = OutputRegion::argmax_in(actions, &spec.forbidden)?;
            Ok(Property::new(spec.name.clone(), input, unsafe_region))
        })
        .collect()
}

/// The online property of an unsafe step (paper): the box `obs ± eps` clipped to the bounds of
/// `obs_space`; unsafe when the arg-max is the discrete `action` taken (ties unsafe), or, for a
/// continuous action, when every output, clipped to the action box, lies within
/// `action_radius` of it.
pub fn online(
    obs: &[f32],
    obs_space: &Space,
    action_space: &Space,
    action: Action<'_>,
    eps: f64,
    action_radius: f64,
) -> Result<Property, EnvError> {
    let Some((olo, ohi)) = obs_space.bounds() else {
        return Err(EnvError::Mismatch("online properties need a box observation space".into()));
    };
    if obs.len() != olo.len() {
        return Err(EnvError::Mismatch(format!(
            "observation has {} values, the observation space {}",
            obs.len(),
            olo.len()
        )));
    }
    if !(eps >= 0.0 && eps.is_finite()) {
        return Err(EnvError::Mismatch(format!("online ε must be finite and >= 0, got {eps}")));
    }
    let mut lo = Vec::with_capacity(obs.len());
    let mut hi = Vec::with_capacity(obs.len());
    for ((&s, &l), &h) in obs.iter().zip(olo).zip(ohi) {
        let (s, l, h) = (s as f64, l as f64, h as f64);
        // Clip to the bounds, and keep the state inside its own box even if it lies slightly
        // outside the declared bounds.
        lo.push((s - eps).max(l).min(s));
        hi.push((s + eps).min(h).max(s));
    }
    let input = BoxRegion::new(lo, hi)?;
    let (name, unsafe_region) = match (action, action_space) {
        (Action::Discrete(a), Space::Discrete { n }) => {
            (format!("online_a{a}"), OutputRegion::argmax_is(*n, a)?)
        }
        (Action::Continuous(a), Space::Box { lo, hi }) if a.len() == lo.len() => {
            // The policy's output is clipped to the action box before it acts, so the
            // property is about the clipped output: a saturated mean repeats the action too.
            let wide = |v: &[f32]| v.iter().map(|x| *x as f64).collect::<Vec<f64>>();
            let region = OutputRegion::near_clamped(&wide(a), action_radius, &wide(lo), &wide(hi))?;
            ("online_continuous".to_string(), region)
        }
        (a, s) => {
            return Err(EnvError::Mismatch(format!(
                "action {a:?} does not belong to the action space {}",
                s.describe()
            )))
        }
    };
    Ok(Property::new(name, input, unsafe_region))
}

/// Indices of the properties whose input box contains `obs` ("the state is in the property").
pub fn covering<'a>(props: &'a [Property], obs: &'a [f32]) -> impl Iterator<Item = usize> + 'a {
    props.iter().enumerate().filter(move |(_, p)| p.input.contains(obs)).map(|(i, _)| i)
}

/// The inputs a property constrains more tightly than the observation bounds, or mentions in
/// a linear input constraint (for p_forward: the forward ray). Rendering highlights these rays
/// when the property is active.
pub fn constrained_inputs(prop: &Property, obs_space: &Space) -> Vec<usize> {
    let Some((lo, hi)) = obs_space.bounds() else {
        return Vec::new();
    };
    let b = prop.input.bounds();
    let in_constraint = |i: usize| prop.input.constraints().iter().any(|c| c.coeffs[i] != 0.0);
    (0..prop.input.dim().min(lo.len()))
        .filter(|&i| b.lo()[i] > lo[i] as f64 || b.hi()[i] < hi[i] as f64 || in_constraint(i))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs_space() -> Space {
        let mut lo = vec![0.0; 13];
        lo[12] = -1.0;
        Space::Box { lo, hi: vec![1.0; 13] }
    }

    #[test]
    fn paper_boxes_match_the_specification() {
        assert_eq!(ray_threshold(0.105, 0.07, 3.5), 0.05);
        assert!((ray_threshold(0.22, 0.07, 3.5) - 0.29 / 3.5).abs() < 1e-12);
        let props = hard_coded(11, 6, &paper_properties(0.05)).unwrap();
        let f = &props[0];
        assert_eq!(f.name, "p_forward");
        assert_eq!((f.input.bounds().lo()[5], f.input.bounds().hi()[5]), (0.0, 0.05));
        for i in (0..11).filter(|&i| i != 5) {
            assert_eq!((f.input.bounds().lo()[i], f.input.bounds().hi()[i]), (0.0, 1.0));
        }
        assert_eq!((f.input.bounds().lo()[11], f.input.bounds().hi()[11]), (-1.0, 1.0));
        assert_eq!((f.input.bounds().lo()[12], f.input.bounds().hi()[12]), (-1.0, 1.0));
        assert_eq!(f.unsafe_region, OutputRegion::argmax_is(6, 4).unwrap());
        assert_eq!(props[1].unsafe_region, OutputRegion::argmax_in(6, &[0, 1]).unwrap());
        assert_eq!(props[2].unsafe_region, OutputRegion::argmax_in(6, &[2, 3]).unwrap());
        assert_eq!(
            (props[1].input.bounds().hi()[3], props[2].input.bounds().hi()[7]),
            (0.05, 0.05)
        );
        assert_eq!(constrained_inputs(f, &obs_space()), vec![5]);
        assert!(hard_coded(5, 6, &paper_properties(0.05)).is_err());
    }

    #[test]
    fn online_box_is_clipped_and_forbids_the_action() {
        let mut obs = [0.5f32; 13];
        obs[0] = 0.01;
        obs[12] = 0.99;
        let p =
            online(&obs, &obs_space(), &Space::Discrete { n: 6 }, Action::Discrete(4), 0.05, 0.05)
                .unwrap();
        assert_eq!(p.input.bounds().lo()[0], 0.0);
        assert!((p.input.bounds().hi()[0] - 0.06).abs() < 1e-6);
        assert_eq!(p.input.bounds().hi()[12], 1.0);
        assert!(p.input.contains(&obs));
        assert_eq!(p.unsafe_region, OutputRegion::argmax_is(6, 4).unwrap());
        let space = Space::Box { lo: vec![-1.0; 2], hi: vec![1.0; 2] };
        let c = online(&obs, &obs_space(), &space, Action::Continuous(&[0.2, -0.4]), 0.05, 0.05)
            .unwrap();
        assert!(c.unsafe_region.contains(&[0.24, -0.36]));
        assert!(!c.unsafe_region.contains(&[0.3, -0.4]));
        // A clipped action: a saturated mean (1.7, clipped to 1) repeats it, so it is unsafe.
        let c = online(&obs, &obs_space(), &space, Action::Continuous(&[1.0, -0.4]), 0.05, 0.05)
            .unwrap();
        assert!(c.unsafe_region.contains(&[1.7, -0.38]));
        assert!(!c.unsafe_region.contains(&[0.9, -0.38]));
        assert!(online(&obs, &obs_space(), &space, Action::Discrete(1), 0.05, 0.05).is_err());
    }
}
