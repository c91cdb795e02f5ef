//! The batched estimator (`BatchEstimator::penalties`) against closed-form violations, the
//! one-state estimator, and its contract: only boxes containing a state count, pooling,
//! determinism whatever the thread count, and errors instead of silent answers.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BatchEstimator, BoxRegion, OutputRegion, Property, ViolationEstimator};

/// Counts the allocations of each thread (tests run on several threads at once).
struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.with(|a| a.set(a.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(|a| a.get())
}

fn linear(inputs: usize, weight: Vec<f32>, bias: Vec<f32>) -> Dense {
    let outputs = bias.len();
    Dense::new(inputs, outputs, weight, bias, Activation::Identity).unwrap()
}

fn property(name: &str, lo: [f64; 2], hi: [f64; 2], unsafe_region: OutputRegion) -> Property {
    Property::new(name, BoxRegion::new(lo.to_vec(), hi.to_vec()).unwrap(), unsafe_region)
}

/// y0 = 2 x0, y1 = x1 + 0.3: arg-max 0 below the line x1 = 2 x0 − 0.3.
fn half_plane_net() -> Network {
    Network::new(vec![linear(2, vec![2.0, 0.0, 0.0, 1.0], vec![0.0, 0.3])]).unwrap()
}

/// Three properties over the half-plane network with closed-form violations:
/// - `left`  = [0, 0.5] × [0, 1], arg-max 0: ∫_{0.15}^{0.5} (2x − 0.3) dx / 0.5 = 0.245;
/// - `right` = [0.5, 1] × [0, 1], arg-max 1: (0.5 − 0.4775) / 0.5 = 0.045;
/// - `all`   = [0, 1]², arg-max 0: 0.6.
fn three_properties() -> (Vec<Property>, [f64; 3]) {
    let props = vec![
        property("left", [0.0, 0.0], [0.5, 1.0], OutputRegion::argmax_is(2, 0).unwrap()),
        property("right", [0.5, 0.0], [1.0, 1.0], OutputRegion::argmax_is(2, 1).unwrap()),
        property("all", [0.0, 0.0], [1.0, 1.0], OutputRegion::argmax_is(2, 0).unwrap()),
    ];
    (props, [0.245, 0.045, 0.6])
}

/// States and the properties (indices into `three_properties`) whose box holds each.
fn states() -> (Vec<f32>, Vec<Vec<usize>>) {
    let states = vec![
        0.25, 0.5, // left, all
        0.75, 0.5, // right, all
        0.5, 0.5, // on the shared edge: left, right, all
        2.0, 2.0, // nowhere
        0.0, 1.0, // a corner: left, all
        1.0, -0.1, // just below the boxes: nowhere
    ];
    let active = vec![vec![0, 2], vec![1, 2], vec![0, 1, 2], vec![], vec![0, 2], vec![]];
    (states, active)
}

fn run(
    est: &mut BatchEstimator,
    net: &Network,
    states: &[f32],
    props: &[Property],
) -> (Vec<f32>, Vec<u32>) {
    let n = states.len() / net.inputs();
    let (mut violation, mut active) = (vec![f32::NAN; n], vec![u32::MAX; n]);
    est.penalties(net, states, props, &mut violation, &mut active).unwrap();
    (violation, active)
}

#[test]
fn penalties_match_the_closed_form_violation_of_every_state() {
    let net = half_plane_net();
    let (props, truth) = three_properties();
    let (states, expected) = states();
    let m = 100_000; // 13 pairs × 10^5 samples: the parallel path
    let mut est = BatchEstimator::new(2, 2, m, 11).unwrap();
    props.iter().for_each(|p| est.check(p).unwrap());
    let (violation, active) = run(&mut est, &net, &states, &props);
    for (i, on) in expected.iter().enumerate() {
        assert_eq!(active[i] as usize, on.len(), "state {i}");
        if on.is_empty() {
            assert_eq!(violation[i], 0.0, "state {i}");
            continue;
        }
        let k = on.len() as f64;
        let mean = on.iter().map(|&j| truth[j]).sum::<f64>() / k;
        let sigma = on.iter().map(|&j| truth[j] * (1.0 - truth[j])).sum::<f64>().sqrt()
            / (k * (m as f64).sqrt());
        let v = violation[i] as f64;
        assert!((v - mean).abs() < 4.0 * sigma, "state {i}: {v} vs {mean} (σ {sigma:.2e})");
    }
}

#[test]
fn penalties_agree_with_the_one_state_estimator() {
    let net = half_plane_net();
    let (props, _) = three_properties();
    let (states, _) = states();
    let m = 500;

    // One state per call: the same engine and stream, so the same counts, bit for bit.
    let mut batch = BatchEstimator::new(2, 2, m, 5).unwrap();
    let mut single = ViolationEstimator::new(m, 5).unwrap();
    for s in states.chunks_exact(2) {
        let (v, _) = run(&mut batch, &net, s, &props);
        assert_eq!(v[0], single.penalty(&net, s, &props).unwrap() as f32, "state {s:?}");
    }

    // A whole batch per call: the same distribution. Over 400 calls the mean penalty of each
    // state is within 4σ of the one-state estimator's mean over 400 calls of its own.
    let calls = 400;
    let n = states.len() / 2;
    let (mut batch_sum, mut single_sum) = (vec![0.0f64; n], vec![0.0f64; n]);
    for _ in 0..calls {
        let (v, _) = run(&mut batch, &net, &states, &props);
        for i in 0..n {
            batch_sum[i] += v[i] as f64;
            single_sum[i] += single.penalty(&net, &states[2 * i..2 * i + 2], &props).unwrap();
        }
    }
    for i in 0..n {
        let (a, b) = (batch_sum[i] / calls as f64, single_sum[i] / calls as f64);
        // Each penalty is a mean of ≥ 2·500 Bernoulli draws: σ ≤ 0.5 / sqrt(2·500·calls).
        let sigma = 0.5 / ((2 * m * calls) as f64).sqrt() * 2f64.sqrt();
        assert!((a - b).abs() < 4.0 * sigma, "state {i}: batch {a} vs one-state {b}");
    }
}

#[test]
fn only_boxes_containing_a_state_count_and_two_boxes_pool() {
    // On [0, 1]²: `always` is unsafe everywhere (arg-max 0 or 1 covers every output), `never`
    // nowhere (outputs are never near (10⁶, 10⁶)). A state in both has violation exactly ½.
    let net = half_plane_net();
    let always =
        property("always", [0.0, 0.0], [1.0, 0.5], OutputRegion::argmax_in(2, &[0, 1]).unwrap());
    let never =
        property("never", [0.0, 0.5], [1.0, 1.0], OutputRegion::near(&[1e6, 1e6], 0.1).unwrap());
    let props = [always, never];
    let mut est = BatchEstimator::new(2, 2, 64, 1).unwrap();
    let states = [0.5, 0.25, 0.5, 0.75, 0.5, 0.5, 3.0, 0.5, 0.5, f32::MAX];
    let (violation, active) = run(&mut est, &net, &states, &props);
    assert_eq!(active, [1, 1, 2, 0, 0]);
    assert_eq!(violation, [1.0, 0.0, 0.5, 0.0, 0.0]);

    // No property at all, or no state: nothing to do, no error.
    let (violation, active) = run(&mut est, &net, &states, &[]);
    assert_eq!((violation, active), (vec![0.0; 5], vec![0; 5]));
    let (violation, active) = run(&mut est, &net, &[], &props);
    assert!(violation.is_empty() && active.is_empty());
}

#[test]
fn the_property_list_may_change_between_calls_and_be_borrowed() {
    let net = half_plane_net();
    let (props, _) = three_properties();
    let mut est = BatchEstimator::new(2, 2, 32, 3).unwrap();
    let state = [0.5f32, 0.5];
    let (mut v, mut a) = ([0.0f32], [0u32]);
    for k in 0..=props.len() {
        // A list of references, as an online store that evicts might hand over.
        let list: Vec<&Property> = props[..k].iter().collect();
        est.penalties(&net, &state, &list, &mut v, &mut a).unwrap();
        assert_eq!(a[0] as usize, k);
    }
}

#[test]
fn same_seed_same_penalties_whatever_the_thread_count() {
    let net = half_plane_net();
    let (props, _) = three_properties();
    let (states, _) = states();
    // 13 pairs × 4,000 = 52,000 samples per call: above the parallel threshold (32,768);
    // 13 × 100 stays on the calling thread.
    for m in [4_000, 100] {
        let go = |threads: usize, seed: u64| {
            let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
            pool.install(|| {
                let mut est = BatchEstimator::new(2, 2, m, seed).unwrap();
                (0..3).map(|_| run(&mut est, &net, &states, &props).0).collect::<Vec<_>>()
            })
        };
        let one = go(1, 8);
        assert_eq!(one, go(2, 8), "m = {m}");
        assert_eq!(one, go(3, 8), "m = {m}");
        assert_ne!(one[0], one[1], "m = {m}: successive calls draw fresh samples");
        assert_ne!(one, go(1, 9), "m = {m}: another seed, other samples");
    }
}

/// The half-plane network with its first output bias set to NaN after construction (as a
/// diverged training step would leave it; loading such a file is refused).
fn nan_net() -> Network {
    let mut net = half_plane_net();
    net.layers_mut().last().unwrap().1[0] = f32::NAN;
    net
}

#[test]
fn a_non_finite_output_is_an_error_never_safe() {
    let net = nan_net();
    let (props, _) = three_properties();
    let (states, _) = states();
    for m in [10, 10_000] {
        let mut est = BatchEstimator::new(2, 2, m, 0).unwrap();
        let (mut v, mut a) = (vec![0.0; 6], vec![0; 6]);
        let err = est.penalties(&net, &states, &props, &mut v, &mut a).unwrap_err().to_string();
        assert!(err.contains("output 0 is NaN") && err.contains("`left`"), "{err}");
        assert!(err.contains("(state 0)"), "{err}");
    }
    // States in no box sample nothing, so there is nothing to be wrong about.
    let mut est = BatchEstimator::new(2, 2, 10, 0).unwrap();
    let (mut v, mut a) = ([1.0f32], [1u32]);
    est.penalties(&net, &[5.0, 5.0], &props, &mut v, &mut a).unwrap();
    assert_eq!((v, a), ([0.0], [0]));

    // The one-state API, both forms, and an infinite output from finite weights (overflow).
    let mut one = ViolationEstimator::new(1000, 0).unwrap();
    let err = one.estimate(&net, None, &props).unwrap_err().to_string();
    assert!(err.contains("is NaN"), "{err}");
    assert!(one.penalty(&net, &[0.25, 0.5], &props).is_err());
    let huge = Network::new(vec![linear(2, vec![3e38, 3e38, 0.0, 0.0], vec![0.0, 0.0])]).unwrap();
    let err = one.estimate(&huge, None, &props[2..]).unwrap_err().to_string();
    assert!(err.contains("is inf"), "{err}");
}

#[test]
fn huge_boxes_are_sampled_without_overflow() {
    // y0 = x0, y1 = 0: arg-max 0 ⟺ x0 ≥ 0. Widths of 3e38 are finite in f32 but only just.
    let net = Network::new(vec![linear(1, vec![1.0, 0.0], vec![0.0, 0.0])]).unwrap();
    let unsafe_region = OutputRegion::argmax_is(2, 0).unwrap();
    let m = 200_000;
    for (lo, hi) in [(-1.5e38, 1.5e38), (-1e38, 2e38), (-3.4e38, -1e38)] {
        let p = Property::new(
            "wide",
            BoxRegion::new(vec![lo], vec![hi]).unwrap(),
            unsafe_region.clone(),
        );
        let truth = (hi.max(0.0) - lo.max(0.0)) / (hi - lo);
        let mut est = BatchEstimator::new(1, 2, m, 2).unwrap();
        est.check(&p).unwrap();
        let centre = [(lo / 2.0 + hi / 2.0) as f32];
        let (v, a) = run(&mut est, &net, &centre, std::slice::from_ref(&p));
        let sigma = (truth * (1.0 - truth) / m as f64).sqrt().max(1e-9);
        assert_eq!(a, [1]);
        assert!(
            (v[0] as f64 - truth).abs() <= 4.0 * sigma,
            "[{lo:e}, {hi:e}]: {} vs {truth}",
            v[0]
        );
        let e = ViolationEstimator::new(m, 2).unwrap().estimate(&net, None, &[p]).unwrap();
        assert!((e.violation - truth).abs() <= 4.0 * sigma, "[{lo:e}, {hi:e}]: {}", e.violation);
    }
}

#[test]
fn bad_arguments_are_errors_not_panics() {
    let net = half_plane_net();
    let (props, _) = three_properties();
    assert!(BatchEstimator::new(2, 2, 0, 0).unwrap_err().to_string().contains("at least 1"));
    assert!(BatchEstimator::new(0, 2, 10, 0).is_err());
    let mut est = BatchEstimator::new(2, 2, 10, 0).unwrap();
    assert_eq!((est.inputs(), est.outputs(), est.samples()), (2, 2, 10));
    let (mut v, mut a) = (vec![0.0f32; 2], vec![0u32; 2]);

    let err = est.penalties(&net, &[0.5; 3], &props, &mut v[..1], &mut a[..1]).unwrap_err();
    assert!(
        err.to_string().contains("3 values, not a multiple of the network's 2 inputs"),
        "{err}"
    );
    let err = est.penalties(&net, &[0.5; 4], &props, &mut v[..1], &mut a).unwrap_err();
    assert!(err.to_string().contains("2 states but room for 1 violations"), "{err}");
    let err = est.penalties(&net, &[0.5, f32::NAN, 0.5, 0.5], &props, &mut v, &mut a).unwrap_err();
    assert!(err.to_string().contains("state 0 value 1 is NaN"), "{err}");
    let three = Network::new(vec![linear(3, vec![0.0; 6], vec![0.0; 2])]).unwrap();
    let err = est.penalties(&three, &[0.5; 6], &props, &mut v, &mut a).unwrap_err();
    assert!(err.to_string().contains("prepared for 2 and 2"), "{err}");

    // A property for another shape: `check` refuses it, and so does `penalties` if it was
    // never checked.
    let wrong = Property::new(
        "wide",
        BoxRegion::new(vec![0.0; 3], vec![1.0; 3]).unwrap(),
        OutputRegion::argmax_is(2, 0).unwrap(),
    );
    assert!(est.check(&wrong).unwrap_err().to_string().contains("3 inputs but the network has 2"));
    assert!(est.penalties(&net, &[0.5; 4], &[wrong], &mut v, &mut a).is_err());
}

/// The estimator's own buffers are reused. (On this one-layer 2 × 2 network `gemm` takes its
/// small-matrix path, which allocates nothing; its blocked path, used by policy-sized layers,
/// allocates and frees two small packing buffers per product inside `gemm` itself.)
#[test]
fn penalties_allocate_nothing_after_the_first_call() {
    let net = half_plane_net();
    let (props, _) = three_properties();
    let (states, _) = states();
    // 13 pairs × 1,000 samples: several chunks, on the calling thread.
    let mut est = BatchEstimator::new(2, 2, 1000, 4).unwrap();
    let (mut v, mut a) = (vec![0.0f32; 6], vec![0u32; 6]);
    est.penalties(&net, &states, &props, &mut v, &mut a).unwrap();
    let before = allocations();
    for _ in 0..10 {
        est.penalties(&net, &states, &props, &mut v, &mut a).unwrap();
        // Fewer states and properties than before: still nothing to allocate.
        est.penalties(&net, &states[..4], &props[1..], &mut v[..2], &mut a[..2]).unwrap();
    }
    assert_eq!(allocations() - before, 0);
}
