//! Violation bounds against known truth: closed forms on 1-D and 2-D networks, dense grids on
//! random small ReLU networks. `lower ≤ truth ≤ upper` always, and the gap closes below 0.001.

mod common;

use common::*;
use vigil_nn::{Activation, Dense, Network};
use vigil_verify::{verify, Options, Problem, Verdict};

fn opts(gap: f64) -> Options {
    Options {
        timeout: 20.0,
        gap,
        max_boxes: Some(400_000),
        require_decision: false,
        ..Options::default()
    }
}

#[test]
fn one_dimensional_closed_form() {
    // y = relu(2x − 1) − relu(x − 0.2) on [0, 2]; unsafe when y ≤ 0.1.
    // For x ≤ 0.2: y = 0 (unsafe). 0.2..0.5: y = −(x − 0.2) ≤ 0 (unsafe). x ≥ 0.5:
    // y = 2x − 1 − x + 0.2 = x − 0.8 ≤ 0.1 ⇔ x ≤ 0.9. Unsafe on [0, 0.9]: violation 0.45.
    let l1 = Dense::new(1, 2, vec![2.0, 1.0], vec![-1.0, -0.2], Activation::Relu).unwrap();
    let l2 = Dense::new(2, 1, vec![1.0, -1.0], vec![0.0], Activation::Identity).unwrap();
    let net = Network::new(vec![l1, l2]).unwrap();
    let prop = below_property(vec![0.0], vec![2.0], 1, 0.1);
    let r = verify(&net, &prop, &opts(1e-4)).unwrap();
    let truth = 0.45;
    assert!(r.violation.lower <= truth && truth <= r.violation.upper, "{:?}", r.violation);
    assert!(r.violation.gap < 1e-3, "{:?}", r.violation);
    assert_eq!(r.verdict, Verdict::Sat);
}

#[test]
fn two_dimensional_closed_form() {
    // y = relu(x0) + relu(x1) − 0.5 on [−1, 1]²; unsafe when y ≤ 0: area 2.125 of 4.
    let l1 = Dense::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0], Activation::Relu).unwrap();
    let l2 = Dense::new(2, 1, vec![1.0, 1.0], vec![-0.5], Activation::Identity).unwrap();
    let net = Network::new(vec![l1, l2]).unwrap();
    let prop = below_property(vec![-1.0, -1.0], vec![1.0, 1.0], 1, 0.0);
    let r = verify(&net, &prop, &opts(1e-4)).unwrap();
    let truth = 2.125 / 4.0;
    assert!(r.violation.lower <= truth && truth <= r.violation.upper, "{:?}", r.violation);
    assert!(r.violation.gap < 1e-3, "{:?}", r.violation);
}

#[test]
fn disjunctive_region_closed_form() {
    // Identity net y = (x0, x1, 0) on [0, 1]²: arg-max in {0, 1} is unsafe unless both are
    // below output 2 = 0, i.e. everywhere on [0,1]² (ties count): violation 1; arg-max in {2}
    // (both ≤ 0) only on the corner point: violation 0.
    let l1 = Dense::new(
        2,
        3,
        vec![1.0, 0.0, 0.0, 1.0, 0.0, 0.0],
        vec![0.0, 0.0, 0.0],
        Activation::Identity,
    )
    .unwrap();
    let net = Network::new(vec![l1]).unwrap();
    let region = vigil_spec::OutputRegion::argmax_in(3, &[0, 1]).unwrap();
    let bx = vigil_spec::BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let prop = vigil_spec::Property::new("in01", bx.clone(), region);
    let r = verify(&net, &prop, &opts(1e-4)).unwrap();
    assert_eq!(r.verdict, Verdict::Sat);
    assert!(r.violation.upper >= 1.0 - 1e-12 && r.violation.lower > 0.999, "{:?}", r.violation);
    // Shift the box away from the tie: x ∈ [0.1, 1]², arg-max 2 never: unsat.
    let bx = vigil_spec::BoxRegion::new(vec![0.1, 0.1], vec![1.0, 1.0]).unwrap();
    let prop =
        vigil_spec::Property::new("is2", bx, vigil_spec::OutputRegion::argmax_is(3, 2).unwrap());
    let r = verify(&net, &prop, &opts(1e-4)).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat);
    assert_eq!((r.violation.lower, r.violation.upper), (0.0, 0.0));
}

#[test]
fn random_networks_against_dense_grids() {
    for seed in 0..6u64 {
        let outputs = 3;
        let net = random_net(&[2, 12, 12, outputs], seed);
        let prop = argmax_property(vec![-1.0, -1.0], vec![1.0, 1.0], outputs, (seed % 3) as usize);
        let problem = Problem::new(&net, &prop).unwrap();
        // Grid of 1500² cell centres: its error is about the boundary length × cell width.
        let truth = grid_violation(&problem, 1500);
        let tol = 3e-3;
        let r = problem.verify(&opts(5e-4)).unwrap();
        let v = &r.violation;
        assert!(
            v.lower <= truth + tol && truth - tol <= v.upper,
            "seed {seed}: truth {truth}, {v:?}"
        );
        assert!(v.gap < 1e-3, "seed {seed}: gap {} after {} boxes ({})", v.gap, r.boxes, r.stop);
    }
}

#[test]
fn zero_width_dimensions_are_fixed_and_volumes_are_over_free_ones() {
    // The 2-D closed-form network with x1 fixed at −0.5 (relu(x1) = 0): unsafe when
    // relu(x0) ≤ 0.5, i.e. x0 ≤ 0.5 on [−1, 1]: violation 0.75 of the free dimension.
    let l1 = Dense::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0], Activation::Relu).unwrap();
    let l2 = Dense::new(2, 1, vec![1.0, 1.0], vec![-0.5], Activation::Identity).unwrap();
    let net = Network::new(vec![l1, l2]).unwrap();
    let prop = below_property(vec![-1.0, -0.5], vec![1.0, -0.5], 1, 0.0);
    let problem = Problem::new(&net, &prop).unwrap();
    assert_eq!(problem.free_dims(), 1);
    let r = problem.verify(&opts(1e-4)).unwrap();
    assert!(r.violation.lower <= 0.75 && 0.75 <= r.violation.upper, "{:?}", r.violation);
    assert!(r.violation.gap < 1e-3);
    let cex = r.counterexample.expect("sat");
    assert_eq!(cex.inputs[1], -0.5, "the fixed input keeps its value");
}

/// The trained benchmark policies of `data/verify` (PPO_violation on TurtleBot tasks with 6 and
/// 21 lidar rays, data/README.md) on their own boxes, at a box budget (so deterministic): the
/// bounds hold the sampled violation's 99.99% interval, and are as tight as measured when they
/// were added (BENCHMARKS.md, "hard classes"; a loosening fails here).
#[test]
fn trained_benchmark_policies_hold_their_sampled_truth() {
    // (network, property, boxes, the gap measured at that budget, rounded up).
    let cases = [
        ("turtlebot-ppo-8-64-64-6.safetensors", "p_forward_8.vnnlib", 4000, 0.75),
        ("turtlebot-ppo-8-256-256-2.safetensors", "left_fast_8.vnnlib", 600, 0.665),
        ("turtlebot-ppo-23-256-256-6.safetensors", "front_23_hard_left.vnnlib", 600, 0.0615),
    ];
    let dir = data_dir().join("verify");
    for (model, property, boxes, gap) in cases {
        let net = vigil_nn::load(&dir.join(model)).unwrap();
        let props =
            vigil_spec::load_properties_for(&dir.join(property), net.inputs(), net.outputs())
                .unwrap();
        let problem = Problem::new(&net, &props[0]).unwrap();
        let (lo, hi) = problem.root_box();
        let mut rng =
            <rand_xoshiro::Xoshiro256PlusPlus as rand_core::SeedableRng>::seed_from_u64(7);
        let n = 40_000u64;
        let mut x = vec![0.0; lo.len()];
        let mut unsafe_ = 0u64;
        for _ in 0..n {
            for i in 0..lo.len() {
                x[i] = lo[i] + (hi[i] - lo[i]) * vigil_nn::rng::uniform01(&mut rng);
            }
            unsafe_ += (problem.unsafety_at(&x) <= 0.0) as u64;
        }
        let (t_lo, t_hi) = vigil_spec::clopper_pearson(unsafe_, n, 0.9999).unwrap();
        let opts = Options {
            timeout: 600.0,
            gap: 0.0,
            max_boxes: Some(boxes),
            require_decision: false,
            ..Options::default()
        };
        let r = problem.verify(&opts).unwrap();
        let v = &r.violation;
        assert!(v.lower <= t_hi && t_lo <= v.upper, "{model}: truth in [{t_lo}, {t_hi}], {v:?}");
        assert!(v.gap <= gap, "{model}: gap {} after {} boxes, measured ≤ {gap}", v.gap, r.boxes);
    }
}
