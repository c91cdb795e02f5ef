//! Library behaviour: clear errors on malformed input, determinism under a box budget, the
//! hybrid probabilistic interval's coverage, VNN-COMP result files.

mod common;

use common::*;
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, OutputRegion, Property};
use vigil_verify::{verify, vnncomp, Options, Problem, Verdict};

fn two_d_net() -> Network {
    // y = relu(x0) + relu(x1) − 0.5; unsafe when y ≤ 0 on [−1, 1]²: violation 2.125 / 4.
    let l1 = Dense::new(2, 2, vec![1.0, 0.0, 0.0, 1.0], vec![0.0, 0.0], Activation::Relu).unwrap();
    let l2 = Dense::new(2, 1, vec![1.0, 1.0], vec![-0.5], Activation::Identity).unwrap();
    Network::new(vec![l1, l2]).unwrap()
}

#[test]
fn tanh_and_sigmoid_networks_are_verified() {
    // y = tanh(x0 + x1) (or the sigmoid) on [0, 1]²: never below f(0) = 0 (or 0.5), so
    // "y ≤ f(0) − 0.01" is unsat and "y ≤ f(0.5)" is sat (x0 + x1 ≤ 0.5 is an eighth of the box).
    for (act, f) in
        [(Activation::Tanh, 0.5f64.tanh()), (Activation::Sigmoid, 1.0 / (1.0 + (-0.5f64).exp()))]
    {
        let l1 = Dense::new(2, 1, vec![1.0; 2], vec![0.0], act).unwrap();
        let l2 = Dense::new(1, 1, vec![1.0], vec![0.0], Activation::Identity).unwrap();
        let net = Network::new(vec![l1, l2]).unwrap();
        let f0 = if act == Activation::Tanh { 0.0 } else { 0.5 };
        let prop = below_property(vec![0.0, 0.0], vec![1.0, 1.0], 1, f0 - 0.01);
        Problem::check(&net, &prop).unwrap();
        let r = verify(&net, &prop, &Options::default()).unwrap();
        assert_eq!(r.verdict, Verdict::Unsat, "{act:?}");
        let prop = below_property(vec![0.0, 0.0], vec![1.0, 1.0], 1, f);
        let opts = Options { gap: 0.01, timeout: 60.0, ..Options::default() };
        let r = verify(&net, &prop, &opts).unwrap();
        assert_eq!(r.verdict, Verdict::Sat, "{act:?}");
        let v = &r.violation;
        assert!(
            v.lower <= 0.125 && 0.125 <= v.upper && v.upper - v.lower <= 0.011,
            "{act:?}: {v:?}"
        );
    }
}

#[test]
fn mismatched_dimensions_are_rejected_clearly() {
    let prop = below_property(vec![0.0; 3], vec![1.0; 3], 1, 0.0);
    let err = verify(&two_d_net(), &prop, &Options::default()).unwrap_err().to_string();
    assert!(err.contains("3 inputs but the network has 2"), "{err}");
    let prop = argmax_property(vec![0.0; 2], vec![1.0; 2], 4, 0);
    let err = verify(&two_d_net(), &prop, &Options::default()).unwrap_err().to_string();
    assert!(err.contains("constrains 4 outputs but the network has 1"), "{err}");
}

#[test]
fn empty_boxes_and_bad_options_are_rejected_clearly() {
    // An empty box cannot reach the verifier: its only constructor rejects it.
    let err = BoxRegion::new(vec![0.0, 0.5], vec![1.0, 0.4]).unwrap_err().to_string();
    assert!(err.contains("input 1 has an empty interval"), "{err}");
    let prop = below_property(vec![0.0; 2], vec![1.0; 2], 1, 0.0);
    let err = verify(&two_d_net(), &prop, &Options { gap: 2.0, ..Options::default() }).unwrap_err();
    assert!(err.to_string().contains("gap"), "{err}");
    let err = verify(&two_d_net(), &prop, &Options { confidence: Some(1.0), ..Options::default() })
        .unwrap_err();
    assert!(err.to_string().contains("confidence"), "{err}");
}

#[test]
fn box_budget_runs_are_deterministic() {
    let net = random_net(&[4, 16, 16, 3], 5);
    let prop = argmax_property(vec![-2.0; 4], vec![2.0; 4], 3, 0);
    let opts = Options { max_boxes: Some(5_000), timeout: 60.0, gap: 0.0, ..Options::default() };
    let a = verify(&net, &prop, &opts).unwrap();
    let b = verify(&net, &prop, &opts).unwrap();
    assert_eq!(a.violation, b.violation);
    assert_eq!(
        (a.boxes, a.safe_boxes, a.unsafe_boxes, a.open_boxes),
        (b.boxes, b.safe_boxes, b.unsafe_boxes, b.open_boxes)
    );
    assert_eq!(a.counterexample, b.counterexample);
    assert!(a.boxes > 1_000, "{} {}", a.boxes, a.stop);
}

#[test]
fn probabilistic_interval_covers_the_truth_at_its_confidence() {
    let net = two_d_net();
    let prop = below_property(vec![-1.0, -1.0], vec![1.0, 1.0], 1, 0.0);
    let problem = Problem::new(&net, &prop).unwrap();
    let truth = 2.125 / 4.0;
    let confidence = 0.9;
    let runs = 1000;
    let mut covered = 0;
    let mut widths = Vec::new();
    for seed in 0..runs {
        // Interval bounds leave a wide sound gap, so the sampled part matters.
        let opts = Options {
            max_boxes: Some(15),
            gap: 0.0,
            method: vigil_verify::Method::Interval,
            confidence: Some(confidence),
            prob_samples: 400,
            seed: seed * 7919 + 13,
            ..Options::default()
        };
        let r = problem.verify(&opts).unwrap();
        let p = r.probabilistic.expect("asked for it");
        assert!(
            r.violation.lower <= p.lower && p.upper <= r.violation.upper,
            "inside the sound bounds"
        );
        assert!(p.upper - p.lower < 0.5 * r.violation.gap, "the sampled part narrows the interval");
        assert!(p.undecided_volume > 0.0, "the budget must leave something undecided");
        if p.lower <= truth && truth <= p.upper {
            covered += 1;
        }
        widths.push(p.upper - p.lower);
    }
    // The exact coverage of a 90% Clopper–Pearson interval at n = 400, p ≈ 0.41 is ≈ 0.907;
    // over 1000 runs the observed rate has a standard error of 0.009, so allow 0.02.
    assert!(covered as f64 >= (confidence - 0.02) * runs as f64, "covered {covered} of {runs}");
    // More boxes decided → narrower hybrid interval.
    let narrow = |boxes| {
        let opts = Options {
            max_boxes: Some(boxes),
            gap: 0.0,
            method: vigil_verify::Method::Interval,
            confidence: Some(confidence),
            prob_samples: 400,
            ..Options::default()
        };
        let p = problem.verify(&opts).unwrap().probabilistic.unwrap();
        p.upper - p.lower
    };
    assert!(narrow(200) < narrow(15));
}

/// The hybrid interval samples only the undecided parts of open boxes (outside the halfspaces
/// their linear bounds certify). Its coverage test: over many seeded runs, the interval at
/// confidence C must contain the exact violation at least as often as C says (minus sampling
/// noise of the coverage rate itself), on the 2-D network whose violation is known exactly and
/// on random networks whose violation is measured on a fine grid.
#[test]
fn hybrid_interval_from_undecided_parts_covers_the_truth() {
    let confidence = 0.9;
    let mut cases: Vec<(Problem, f64, u64)> = Vec::new();
    let net = two_d_net();
    let prop = below_property(vec![-1.0, -1.0], vec![1.0, 1.0], 1, 0.0);
    cases.push((Problem::new(&net, &prop).unwrap(), 2.125 / 4.0, 600));
    for seed in [3u64, 8] {
        let net = random_net(&[2, 8, 8, 2], seed);
        let prop = argmax_property(vec![-1.0, -1.0], vec![1.0, 1.0], 2, 0);
        let problem = Problem::new(&net, &prop).unwrap();
        // 2000² cell centres: the grid's error on a region with a piecewise-linear border is
        // far below the intervals' widths here.
        let truth = grid_violation(&problem, 2000);
        cases.push((problem, truth, 300));
    }
    let (mut covered, mut total, mut narrowed) = (0u64, 0u64, 0u64);
    for (problem, truth, runs) in &cases {
        let mut hits = 0;
        for seed in 0..*runs {
            let opts = Options {
                max_boxes: Some(9),
                gap: 0.0,
                confidence: Some(confidence),
                prob_samples: 300,
                seed: seed * 7919 + 13,
                ..Options::default()
            };
            let r = problem.verify(&opts).unwrap();
            let p = r.probabilistic.expect("asked for it");
            assert!(r.violation.lower <= p.lower && p.upper <= r.violation.upper);
            assert!(p.undecided_volume <= p.open_volume + 1e-12);
            if p.undecided_volume < 0.9 * p.open_volume {
                narrowed += 1;
            }
            if p.lower <= *truth && *truth <= p.upper {
                hits += 1;
            }
        }
        // Per case: the exact coverage is ≥ C; allow 4 standard errors of the observed rate.
        let se = (confidence * (1.0 - confidence) / *runs as f64).sqrt();
        assert!(
            hits as f64 >= (confidence - 4.0 * se) * *runs as f64,
            "truth {truth}: covered {hits} of {runs}"
        );
        covered += hits;
        total += runs;
    }
    eprintln!("hybrid coverage at {confidence}: {covered} of {total} runs");
    assert!(covered as f64 >= (confidence - 0.02) * total as f64, "covered {covered} of {total}");
    assert!(narrowed > total / 2, "certified halfspaces inside open boxes in only {narrowed} runs");
}

#[test]
fn vnncomp_result_files() {
    let net = two_d_net();
    let prop = below_property(vec![-1.0, -1.0], vec![1.0, 1.0], 1, 0.0);
    let r = verify(&net, &prop, &Options { stop_at_decision: true, ..Options::default() }).unwrap();
    assert_eq!(r.verdict, Verdict::Sat);
    let text = vnncomp::result_text(std::slice::from_ref(&r));
    assert!(text.starts_with("sat\n((X_0 "), "{text}");
    assert!(text.contains("(Y_0 ") && text.trim_end().ends_with("))"), "{text}");
    let safe = Property::new(
        "safe",
        BoxRegion::new(vec![0.6, 0.0], vec![1.0, 1.0]).unwrap(),
        OutputRegion::new(1, below_property(vec![0.0], vec![1.0], 1, 0.0).unwrap_region()).unwrap(),
    );
    let r = verify(&net, &safe, &Options::default()).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat);
    assert_eq!(vnncomp::result_text(&[r]), "unsat\n");
}

trait UnwrapRegion {
    fn unwrap_region(self) -> Vec<vigil_spec::Conjunction>;
}
impl UnwrapRegion for Property {
    fn unwrap_region(self) -> Vec<vigil_spec::Conjunction> {
        self.unsafe_region.disjuncts().to_vec()
    }
}

#[test]
fn point_boxes_are_decided_by_their_one_input() {
    // Every input fixed: nothing to split, volumes over no free dimension (a point is all of
    // its box).
    let unsafe_pt = below_property(vec![-0.5, -0.5], vec![-0.5, -0.5], 1, 0.0);
    let r = verify(&two_d_net(), &unsafe_pt, &Options::default()).unwrap();
    assert_eq!(r.verdict, Verdict::Sat);
    assert_eq!((r.violation.lower, r.violation.upper), (1.0, 1.0));
    let safe_pt = below_property(vec![0.5, 0.5], vec![0.5, 0.5], 1, 0.0);
    let r = verify(&two_d_net(), &safe_pt, &Options::default()).unwrap();
    assert_eq!(r.verdict, Verdict::Unsat);
}

#[test]
fn open_boxes_say_where_the_gap_is() {
    // y = relu(x0) + relu(x2) − 0.5 over x0, x2 ∈ [−1, 1] with x1 ∈ [0, 1] unused (its
    // weights are 0) and x3 fixed at 0.3: the border is a curve in (x0, x2), so bisection
    // splits those two, never x1; x3 has no halvings at all. ReLU units straddle 0 on boxes
    // that hold the border.
    let l1 = Dense::new(
        4,
        2,
        vec![1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0],
        vec![0.0, 0.0],
        Activation::Relu,
    )
    .unwrap();
    let l2 = Dense::new(2, 1, vec![1.0, 1.0], vec![-0.5], Activation::Identity).unwrap();
    let net = Network::new(vec![l1, l2]).unwrap();
    let prop = below_property(vec![-1.0, 0.0, -1.0, 0.3], vec![1.0, 1.0, 1.0, 0.3], 1, 0.0);
    let opts = Options {
        gap: 0.0,
        max_boxes: Some(300),
        require_decision: false,
        timeout: 60.0,
        ..Options::default()
    };
    let r = verify(&net, &prop, &opts).unwrap();
    let open = r.open.as_ref().expect("boxes are still open after 300");
    assert!(r.open_boxes > 0);
    // The undecided volume is the gap, up to rounding.
    assert!((open.undecided - r.violation.gap).abs() < 1e-9, "{open:?} {:?}", r.violation);
    let h = &open.halvings;
    assert_eq!(h.len(), 4);
    assert_eq!(h[3], None, "x3 is fixed");
    assert_eq!(h[1], Some(0.0), "x1 moves nothing: never split");
    assert!(h[0].unwrap() >= 2.0 && h[2].unwrap() >= 2.0, "{h:?}");
    assert_eq!(open.layer_widths, vec![2]);
    assert!(open.unstable_units[0] <= 2);
    // Decided to the end: nothing open, no summary.
    let decided = Options { gap: 0.0, max_boxes: None, ..opts };
    let r = verify(&net, &below_property(vec![0.0; 4], vec![1.0; 4], 1, -1.0), &decided).unwrap();
    assert_eq!((r.open_boxes, r.open), (0, None));
}
