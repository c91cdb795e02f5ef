//! The sampled violation estimator against closed-form violations.

use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, OutputRegion, Property, ViolationEstimator};

fn linear(inputs: usize, weight: Vec<f32>, bias: Vec<f32>) -> Dense {
    let outputs = bias.len();
    Dense::new(inputs, outputs, weight, bias, Activation::Identity).unwrap()
}

fn unit_square(unsafe_region: OutputRegion) -> Property {
    Property::new("test", BoxRegion::new(vec![0.0, 0.0], vec![1.0, 1.0]).unwrap(), unsafe_region)
}

/// y0 = 2 x0, y1 = x1 + 0.3; unsafe when y0 >= y1, i.e. below the line x1 = 2 x0 - 0.3:
/// area ∫_{0.15}^{0.65} (2x - 0.3) dx + 0.35 = 0.6.
fn half_plane() -> (Network, Property, f64) {
    let net = Network::new(vec![linear(2, vec![2.0, 0.0, 0.0, 1.0], vec![0.0, 0.3])]).unwrap();
    (net, unit_square(OutputRegion::argmax_is(2, 0).unwrap()), 0.6)
}

/// y0 = x1 - 3 x0, y1 = x0 / 3 - x1, y2 = 0; arg-max 2 is the wedge x0/3 <= x1 <= 3 x0, of
/// area 1 - 1/6 - 1/6 = 2/3.
fn wedge() -> (Network, Property, f64) {
    let layer = linear(2, vec![-3.0, 1.0, 1.0 / 3.0, -1.0, 0.0, 0.0], vec![0.0; 3]);
    let net = Network::new(vec![layer]).unwrap();
    (net, unit_square(OutputRegion::argmax_is(3, 2).unwrap()), 2.0 / 3.0)
}

/// A ReLU network computing y0 = |x0 - 0.5|, y1 = x1; unsafe when y0 >= y1, i.e.
/// x1 <= |x0 - 0.5|: area 2 ∫_0^{0.5} u du = 0.25.
fn relu_v() -> (Network, Property, f64) {
    let hidden = Dense::new(
        2,
        3,
        vec![1.0, 0.0, -1.0, 0.0, 0.0, 1.0],
        vec![-0.5, 0.5, 0.0],
        Activation::Relu,
    )
    .unwrap();
    let out = linear(3, vec![1.0, 1.0, 0.0, 0.0, 0.0, 1.0], vec![0.0, 0.0]);
    let net = Network::new(vec![hidden, out]).unwrap();
    (net, unit_square(OutputRegion::argmax_is(2, 0).unwrap()), 0.25)
}

#[test]
fn million_sample_estimates_cover_the_exact_violation() {
    for (name, (net, property, truth)) in
        [("half-plane", half_plane()), ("wedge", wedge()), ("relu", relu_v())]
    {
        let mut est = ViolationEstimator::new(1_000_000, 42).unwrap();
        let e = est.estimate(&net, None, std::slice::from_ref(&property)).unwrap();
        let p = &e.active[0];
        assert_eq!(p.samples, 1_000_000);
        let ci95 = p.interval(0.95).unwrap();
        assert!(
            ci95.0 <= truth && truth <= ci95.1,
            "{name}: truth {truth} outside {ci95:?} (estimate {})",
            p.violation
        );
        let sigma = (truth * (1.0 - truth) / 1e6).sqrt();
        assert!((p.violation - truth).abs() < 4.0 * sigma, "{name}: {} vs {truth}", p.violation);
    }
}

#[test]
fn interval_width_shrinks_as_one_over_root_m() {
    let (net, property, _) = wedge();
    let width = |m: usize| {
        let mut est = ViolationEstimator::new(m, 7).unwrap();
        let e = est.estimate(&net, None, std::slice::from_ref(&property)).unwrap();
        let (lo, hi) = e.interval(0.95).unwrap();
        hi - lo
    };
    let (w4, w6) = (width(10_000), width(1_000_000));
    let ratio = w4 / w6;
    assert!(
        (ratio - 10.0).abs() < 1.0,
        "width ratio for 100× the samples is {ratio}, expected ≈ 10"
    );
}

#[test]
fn only_properties_containing_the_state_count() {
    let (net, _, _) = half_plane();
    let left = Property::new(
        "left",
        BoxRegion::new(vec![0.0, 0.0], vec![0.5, 1.0]).unwrap(),
        OutputRegion::argmax_is(2, 0).unwrap(),
    );
    let right = Property::new(
        "right",
        BoxRegion::new(vec![0.5, 0.0], vec![1.0, 1.0]).unwrap(),
        OutputRegion::argmax_is(2, 1).unwrap(),
    );
    let props = [left, right];
    let mut est = ViolationEstimator::new(20_000, 1).unwrap();

    let e = est.estimate(&net, Some(&[0.9, 0.5]), &props).unwrap();
    assert_eq!(e.active.len(), 1);
    assert_eq!(e.active[0].name, "right");
    assert_eq!(e.active[0].index, 1);
    assert_eq!(e.samples, 20_000);

    // On the shared edge both boxes contain the state: the violation pools both.
    let e = est.estimate(&net, Some(&[0.5, 0.5]), &props).unwrap();
    assert_eq!(e.active.len(), 2);
    assert_eq!(e.samples, 40_000);
    let mean = (e.active[0].violation + e.active[1].violation) / 2.0;
    assert!((e.violation - mean).abs() < 1e-12);

    // The training-loop form gives the same number from the same stream position.
    let mut a = ViolationEstimator::new(5_000, 9).unwrap();
    let mut b = ViolationEstimator::new(5_000, 9).unwrap();
    for state in [[0.5f32, 0.5], [0.9, 0.1], [2.0, 2.0]] {
        let full = a.estimate(&net, Some(&state), &props).unwrap().violation;
        assert_eq!(b.penalty(&net, &state, &props).unwrap(), full);
    }

    // Outside every box: violation 0 and no active property.
    let e = est.estimate(&net, Some(&[1.5, 0.5]), &props).unwrap();
    assert!(e.active.is_empty());
    assert_eq!((e.violation, e.samples), (0.0, 0));
}

#[test]
fn same_seed_same_counts_whatever_the_thread_count() {
    let (net, property, _) = relu_v();
    let run = |threads: usize, seed: u64| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let mut est = ViolationEstimator::new(100_000, seed).unwrap();
            let a = est.estimate(&net, None, std::slice::from_ref(&property)).unwrap().violations;
            let b = est.estimate(&net, None, std::slice::from_ref(&property)).unwrap().violations;
            (a, b)
        })
    };
    let (one, two) = (run(1, 3), run(2, 3));
    assert_eq!(one, two);
    assert_ne!(one.0, one.1, "successive calls draw fresh samples");
    assert_ne!(run(1, 4), one);
}

#[test]
fn zero_samples_and_mismatched_shapes_are_errors() {
    assert!(ViolationEstimator::new(0, 0).is_err());
    let (net, _, _) = half_plane();
    let three_inputs = Property::new(
        "p",
        BoxRegion::new(vec![0.0; 3], vec![1.0; 3]).unwrap(),
        OutputRegion::argmax_is(2, 0).unwrap(),
    );
    let mut est = ViolationEstimator::new(10, 0).unwrap();
    let err = est.estimate(&net, None, &[three_inputs]).unwrap_err().to_string();
    assert!(err.contains("3 inputs but the network has 2"), "{err}");
    let (_, p, _) = half_plane();
    assert!(est.estimate(&net, Some(&[0.5]), &[p]).is_err());
}
