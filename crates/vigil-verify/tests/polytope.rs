//! Polytope pre-conditions (a box cut by linear input constraints) against closed forms: the
//! sound volume bounds hold the violating fraction of the polytope, counterexamples satisfy
//! the constraints, and an unsafe region the polytope avoids is proven unsat.

use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, Conjunction, Halfspace, InputRegion, OutputRegion, Property};
use vigil_verify::{verify, Options, Verdict};

/// y = x on two inputs.
fn identity() -> Network {
    let layer = Dense::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0], Activation::Identity);
    Network::new(vec![layer.unwrap()]).unwrap()
}

fn row(coeffs: &[f64], rhs: f64) -> Halfspace {
    Halfspace { coeffs: coeffs.to_vec(), rhs }
}

/// The unit square cut by `constraints`, unsafe where every `rows` holds (over y = x).
fn property(constraints: Vec<Halfspace>, rows: Vec<Halfspace>) -> Property {
    let square = BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap();
    let input = InputRegion::new(square, constraints).unwrap();
    Property::new("p", input, OutputRegion::new(2, vec![Conjunction { rows }]).unwrap())
}

fn opts(boxes: u64) -> Options {
    Options { max_boxes: Some(boxes), timeout: 60.0, gap: 0.0, ..Options::default() }
}

#[test]
fn the_triangle_s_violating_fraction_is_bounded_soundly_and_tightly() {
    // Triangle x0 + x1 <= 1; unsafe where x0 >= 0.5: area 1/8 of 1/2, a quarter. (The whole
    // square's fraction would be a half.)
    let p = property(vec![row(&[1.0, 1.0], 1.0)], vec![row(&[-1.0, 0.0], -0.5)]);
    let r = verify(&identity(), &p, &opts(4000)).unwrap();
    let v = &r.violation;
    assert!(v.lower <= 0.25 && 0.25 <= v.upper, "{v:?}");
    assert!(v.upper - v.lower < 0.05, "the straddling boxes along the diagonal shrink: {r:?}");
    assert_eq!(r.verdict, Verdict::Sat);
    let c = r.counterexample.unwrap();
    let (x0, x1) = (c.inputs[0] as f64, c.inputs[1] as f64);
    assert!(x0 + x1 <= 1.0 && x0 >= 0.5, "{c:?}");
}

#[test]
fn the_only_unsafe_corner_is_found_inside_the_constraint() {
    // Unsafe where x0 >= 0.9; inside x0 + x1 <= 1 that is the corner near (1, 0), 1% of the
    // triangle. Most unsafe points of the square (x1 > 0.1) violate the constraint.
    let p = property(vec![row(&[1.0, 1.0], 1.0)], vec![row(&[-1.0, 0.0], -0.9)]);
    let r = verify(&identity(), &p, &opts(3000)).unwrap();
    assert_eq!(r.verdict, Verdict::Sat);
    let c = r.counterexample.as_ref().unwrap();
    let (x0, x1) = (c.inputs[0] as f64, c.inputs[1] as f64);
    assert!(x0 >= 0.9 && x0 + x1 <= 1.0 && x1 >= 0.0, "{c:?}");
    assert!(p.input.contains(&c.inputs));
    let v = &r.violation;
    assert!(v.lower <= 0.01 && 0.01 <= v.upper, "{v:?}");
}

#[test]
fn an_unsafe_region_outside_the_polytope_is_unsat() {
    // x0 >= 0.9 and x1 >= 0.2 needs x0 + x1 >= 1.1: unsafe in the square, not in the triangle.
    let unsafe_rows = vec![row(&[-1.0, 0.0], -0.9), row(&[0.0, -1.0], -0.2)];
    let p = property(vec![row(&[1.0, 1.0], 1.0)], unsafe_rows.clone());
    let r = verify(&identity(), &p, &opts(20_000)).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat, "{r:?}");
    assert_eq!((r.violation.lower, r.violation.upper), (0.0, 0.0));
    // The square alone is sat.
    let square = property(vec![], unsafe_rows);
    assert_eq!(verify(&identity(), &square, &opts(20_000)).unwrap().verdict, Verdict::Sat);
}

#[test]
fn an_empty_polytope_is_refused_as_the_estimator_refuses_it() {
    let p = property(vec![row(&[1.0, 1.0], -0.5)], vec![row(&[-1.0, 0.0], -0.5)]);
    let e = verify(&identity(), &p, &opts(100)).unwrap_err().to_string();
    assert!(e.contains("polytope is empty"), "{e}");
    let mut estimator = vigil_spec::ViolationEstimator::new(100, 0).unwrap();
    let e = estimator.estimate(&identity(), None, &[p]).unwrap_err().to_string();
    assert!(e.contains("polytope"), "{e}");
}

#[test]
fn the_hybrid_interval_is_left_out_for_polytopes() {
    let o = Options { confidence: Some(0.95), ..opts(50) };
    let p = property(vec![row(&[1.0, 1.0], 1.0)], vec![row(&[-1.0, 0.0], -0.5)]);
    assert!(verify(&identity(), &p, &o).unwrap().probabilistic.is_none());
    let square = property(vec![], vec![row(&[-1.0, 0.0], -0.5)]);
    assert!(verify(&identity(), &square, &o).unwrap().probabilistic.is_some());
}

/// Issue 31 item 6: the shipped nav policy with the closer_left shield folded in (`vigil fold
/// --model examples/nav-policy.safetensors --property examples/properties/closer_left.toml`,
/// 13 → 91 → 65 → 6) is proven unsat. Its mask unit for `x3 − x7 ≤ −0.1` is stable only on the
/// polytope, not on the boxes straddling its border: before the first layer's bounds took the
/// constraints in, the run stayed unknown with [0, 0.64] after 5 s (16 629 boxes).
#[test]
fn the_folded_closer_left_shield_is_proven() {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let net = vigil_nn::load(&root.join("data/verify/nav-policy-folded-closer-left.safetensors"))
        .unwrap();
    let props = vigil_spec::load_properties_for(
        &root.join("examples/properties/closer_left.toml"),
        net.inputs(),
        net.outputs(),
    )
    .unwrap();
    let r = verify(&net, &props[0], &opts(1000)).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat, "{r:?}");
    assert_eq!((r.violation.lower, r.violation.upper), (0.0, 0.0));
}

/// A hidden unit parallel to the constraint row, `h = relu(10·(x0 − x1 + 0.1))`, is 0 on the
/// polytope `x0 − x1 ≤ −0.1`; the output `0.5 − 100·h` is then 0.5 there. With the cut the
/// root box is proven (one box); before, boxes straddling the border stayed open until they
/// were thinner than 1/2000 of it.
#[test]
fn a_unit_parallel_to_a_constraint_is_proven_stable() {
    let l0 = Dense::new(2, 1, vec![10.0, -10.0], vec![1.0], Activation::Relu).unwrap();
    let l1 = Dense::new(1, 1, vec![-100.0], vec![0.5], Activation::Identity).unwrap();
    let net = Network::new(vec![l0, l1]).unwrap();
    let square = BoxRegion::new(vec![0.0, 0.0], vec![0.3, 1.0]).unwrap();
    let input = InputRegion::new(square, vec![row(&[1.0, -1.0], -0.1)]).unwrap();
    // Unsafe where y ≤ 0.
    let unsafe_ = OutputRegion::new(1, vec![Conjunction { rows: vec![row(&[1.0], 0.0)] }]);
    let p = Property::new("parallel", input, unsafe_.unwrap());
    let r = verify(&net, &p, &opts(50)).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat, "{r:?}");
    assert_eq!(r.boxes, 1, "{r:?}");
}
