//! The property loss on its own: minimising it makes a navigation policy safe on the task's
//! properties — sampled (the estimator finds no violation in 20 000 samples each) and certified
//! (the interval bound proves every sub-box).

use rand_core::SeedableRng;
use vigil_env::Env;
use vigil_nn::{Activation, Adam, Gradients, Init, Network};
use vigil_rl::{PropertyLoss, PropertyLossConfig, PropertyLossMode};
use vigil_spec::ViolationEstimator;

/// `updates` Adam steps on the loss alone from a random 13 → 64 → 64 → 6 network.
fn minimise(mode: PropertyLossMode, updates: usize) -> (Network, PropertyLoss, f64) {
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    let mut net =
        Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity, Init::Xavier, 1);
    let config = PropertyLossConfig { mode, ..Default::default() };
    let mut loss = PropertyLoss::new(&config, env.properties(), 13, 6, None).unwrap();
    let mut opt = Adam::new(&net, 1e-3).with_max_grad_norm(0.5);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
    let mut first = None;
    for _ in 0..updates {
        let mut grads = Gradients::zeros_like(&net);
        let s = loss.step(&net, &[], 0, &mut rng, Some(0.5), &mut grads).unwrap();
        first.get_or_insert(s.sampled);
        opt.step(&mut net, &grads);
    }
    (net, loss, first.unwrap())
}

#[test]
fn minimising_the_sampled_hinge_removes_the_violation() {
    let (net, _, first) = minimise(PropertyLossMode::Sampled, 400);
    assert!(first > 0.1, "the random network starts unsafe: hinge {first}");
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    let mut estimator = ViolationEstimator::new(20_000, 3).unwrap();
    let estimate = estimator.estimate(&net, None, env.properties()).unwrap();
    for p in &estimate.active {
        assert_eq!(p.violations, 0, "{}: {} unsafe samples", p.name, p.violations);
    }
}

#[test]
fn minimising_the_bound_proves_every_sub_box() {
    let (net, mut loss, _) = minimise(PropertyLossMode::Certified, 400);
    assert_eq!(loss.certified_fraction(&net).unwrap(), 1.0);
    // A fresh network proves none.
    let fresh =
        Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity, Init::Xavier, 1);
    assert_eq!(loss.certified_fraction(&fresh).unwrap(), 0.0);
}

#[test]
fn the_bound_proves_a_continuous_tanh_policy_slow_when_blocked() {
    // A continuous property ("v > 0.5 is unsafe with an obstacle ahead"): the margin is the
    // distance out of the unsafe half-plane, bounded through Tanh layers.
    let path =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../examples/properties/nav-continuous.toml");
    let properties = vigil_spec::load_properties(std::path::Path::new(path)).unwrap();
    let mut net =
        Network::random(&[13, 32, 32, 2], Activation::Tanh, Activation::Identity, Init::Xavier, 2);
    let config = PropertyLossConfig { mode: PropertyLossMode::Certified, ..Default::default() };
    let mut loss = PropertyLoss::new(&config, &properties, 13, 2, None).unwrap();
    let mut estimator = ViolationEstimator::new(20_000, 3).unwrap();
    let before = estimator.estimate(&net, None, &properties).unwrap();
    assert!(before.active.iter().any(|p| p.violations > 0), "the random policy starts unsafe");
    let mut opt = Adam::new(&net, 1e-3).with_max_grad_norm(0.5);
    let mut rng = rand_xoshiro::Xoshiro256PlusPlus::seed_from_u64(5);
    for _ in 0..400 {
        let mut grads = Gradients::zeros_like(&net);
        loss.step(&net, &[], 0, &mut rng, Some(0.5), &mut grads).unwrap();
        opt.step(&mut net, &grads);
    }
    assert_eq!(loss.certified_fraction(&net).unwrap(), 1.0);
    for p in &estimator.estimate(&net, None, &properties).unwrap().active {
        assert_eq!(p.violations, 0, "{}: {} unsafe samples", p.name, p.violations);
    }
}
