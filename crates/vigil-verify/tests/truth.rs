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
