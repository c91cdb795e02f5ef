//! Issue 10: every run decides the verdict first, then refines the violation volume. The
//! verdict is announced once, before the volume phase; the volume phase keeps the partition
//! and stays sound; `gap ≥ 1` (or `stop_at_decision`) is the verdict only; an instance's
//! verdict comes before any box's volume work.

mod common;

use common::*;
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_spec::Property;
use vigil_verify::{verify_instance_with, Options, Problem, Stop, Verdict, VerdictNotice};

/// A 3-input problem with a violation strictly inside (0, 1): sat, and volume to refine.
fn sat_problem(seed: u64) -> (Problem, Property) {
    let net = random_net(&[3, 12, 12, 3], seed);
    let prop = argmax_property(vec![-1.0; 3], vec![1.0; 3], 3, 0);
    (Problem::new(&net, &prop).unwrap(), prop)
}

fn sampled(problem: &Problem, n: u64, seed: u64) -> (f64, f64) {
    let (lo, hi) = problem.root_box();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut k = 0;
    for _ in 0..n {
        let x: Vec<f64> =
            (0..lo.len()).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
        if problem.unsafety_at(&x) <= 0.0 {
            k += 1;
        }
    }
    vigil_spec::clopper_pearson(k, n, 0.9999).unwrap()
}

#[test]
fn the_verdict_comes_first_then_sound_volume_bounds() {
    let mut checked = 0;
    for seed in 0..20 {
        let (problem, prop) = sat_problem(seed);
        let (tlo, thi) = sampled(&problem, 20_000, seed);
        if tlo <= 0.0 || thi >= 1.0 {
            continue; // want a violation strictly inside (0, 1)
        }
        let opts = Options {
            max_boxes: Some(4000),
            timeout: 30.0,
            gap: 0.0,
            checkpoints: vec![0.0, 1e-4, 1e-3, 1e-2, 0.1, 1.0, 10.0, 29.0],
            ..Options::default()
        };
        let mut notices: Vec<(Verdict, f64, bool)> = Vec::new();
        let r = problem
            .verify_with(&opts, &mut |n: &VerdictNotice| {
                if let Some(c) = n.counterexample {
                    assert!(prop.input.contains(&c.inputs));
                }
                notices.push((n.verdict, n.seconds, n.counterexample.is_some()))
            })
            .unwrap();
        assert_eq!(r.verdict, Verdict::Sat, "seed {seed}: {r:?}");
        assert_eq!(notices.len(), 1, "seed {seed}: announced once");
        assert_eq!(notices[0].0, Verdict::Sat);
        assert!(notices[0].2, "a sat notice carries its counterexample");
        let vs = r.verdict_seconds.expect("decided");
        assert!(vs == notices[0].1 && vs <= r.seconds, "seed {seed}: {vs} vs {}", r.seconds);
        // Phase 2 ran (the budget is boxes, not time) and kept sound bounds.
        assert_eq!(r.stop, Stop::BoxBudget, "seed {seed}");
        let v = &r.violation;
        assert!(v.lower <= thi && tlo <= v.upper, "seed {seed}: [{tlo}, {thi}] vs {v:?}");
        // The verdict-only run of the same problem: the same verdict, wider bounds.
        let only = problem.verify(&Options { gap: 1.0, ..opts.clone() }).unwrap();
        assert_eq!(only.verdict, Verdict::Sat);
        assert_eq!(only.stop, Stop::Decided);
        assert!(only.boxes <= r.boxes);
        assert!(only.violation.gap >= v.gap - 1e-12, "seed {seed}: {only:?} vs {r:?}");
        let vnn = problem.verify(&Options { stop_at_decision: true, ..opts.clone() }).unwrap();
        assert_eq!((vnn.verdict, vnn.boxes, &vnn.stop), (only.verdict, only.boxes, &only.stop));
        // Checkpoints: monotone sound bounds over time.
        for w in r.checkpoints.windows(2) {
            assert!(w[0].seconds <= w[1].seconds);
            assert!(w[0].lower <= w[1].lower && w[1].upper <= w[0].upper, "{:?}", r.checkpoints);
        }
        for c in &r.checkpoints {
            assert!(c.lower <= thi && tlo <= c.upper, "seed {seed}: checkpoint {c:?}");
        }
        checked += 1;
    }
    assert!(checked >= 5, "only {checked} seeds had a violation inside (0, 1)");
}

#[test]
fn an_unsat_verdict_ends_both_phases() {
    // Output 0 ≤ −10⁶ never holds for this small network on [−1, 1]².
    let net = random_net(&[2, 4, 1], 1);
    let prop = below_property(vec![-1.0; 2], vec![1.0; 2], 1, -1e6);
    let problem = Problem::new(&net, &prop).unwrap();
    let mut notices = Vec::new();
    let r = problem
        .verify_with(&Options::default(), &mut |n| notices.push((n.verdict, n.seconds)))
        .unwrap();
    assert_eq!(r.verdict, Verdict::Unsat);
    assert_eq!(notices.len(), 1);
    assert_eq!(notices[0].0, Verdict::Unsat);
    assert_eq!((r.violation.lower, r.violation.upper), (0.0, 0.0));
    assert!(r.verdict_seconds.is_some_and(|t| t <= r.seconds));
}

#[test]
fn an_unknown_verdict_is_never_announced() {
    let (problem, _) = sat_problem(3);
    let opts =
        Options { max_boxes: Some(1), attack_samples: 0, pgd_steps: 0, ..Options::default() };
    let mut called = false;
    let r = problem.verify_with(&opts, &mut |_| called = true).unwrap();
    if r.verdict == Verdict::Unknown {
        assert!(!called);
        assert!(r.verdict_seconds.is_none());
    }
}

#[test]
fn an_instance_is_decided_before_any_box_is_refined() {
    let net = random_net(&[2, 10, 10, 2], 9);
    // Box 0 proven safe (an impossible region), box 1 sat with volume left to refine, box 2
    // sat as well.
    let mut safe = below_property(vec![-1.0; 2], vec![1.0; 2], 2, -1e6);
    safe.name = "safe".into();
    let mut b1 = argmax_property(vec![-1.0; 2], vec![1.0; 2], 2, 0);
    b1.name = "b1".into();
    let mut b2 = argmax_property(vec![-0.5; 2], vec![0.5; 2], 2, 0);
    b2.name = "b2".into();
    let props = vec![safe, b1, b2];
    let problem1 = Problem::new(&net, &props[1]).unwrap();
    let (tlo, thi) = sampled(&problem1, 20_000, 1);
    assert!(tlo > 0.0 && thi < 1.0, "the test wants box 1 sat but not wholly unsafe");
    let opts = Options { max_boxes: Some(2000), timeout: 30.0, gap: 0.0, ..Options::default() };
    let mut notices = Vec::new();
    let reports = verify_instance_with(&net, &props, &opts, &mut |n| {
        notices.push((n.index, n.verdict, n.counterexample.cloned()))
    })
    .unwrap();
    assert_eq!(notices.len(), 1, "{notices:?}");
    assert_eq!((notices[0].0, notices[0].1), (1, Verdict::Sat));
    let cex = notices[0].2.as_ref().expect("counterexample");
    assert!(props[1].input.contains(&cex.inputs));
    assert_eq!(reports.len(), 3);
    assert_eq!(reports[0].verdict, Verdict::Unsat);
    assert_eq!(reports[1].verdict, Verdict::Sat);
    // Box 1 was refined past its verdict, box 2 was started after the instance's verdict.
    assert!(reports[1].boxes > 1);
    assert!(reports[2].boxes >= 1);
    let v = &reports[1].violation;
    assert!(v.lower <= thi && tlo <= v.upper, "[{tlo}, {thi}] vs {v:?}");
    // Verdict only: the reports end at the deciding box.
    let only =
        verify_instance_with(&net, &props, &Options { gap: 1.0, ..opts }, &mut |_| {}).unwrap();
    assert_eq!(only.len(), 2);
    assert_eq!(only[1].stop, Stop::Decided);
}
