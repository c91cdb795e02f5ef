//! Soundness by sampling: for random networks, properties and boxes, no sampled point
//! contradicts what the verifier proved about a box (entirely safe, entirely unsafe, or the
//! certified parts of an undecided box), certified fractions never exceed the sampled ones,
//! and whole runs bound the sampled violation.

mod common;

use common::*;
use proptest::prelude::*;
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_spec::{BoxRegion, Halfspace, Property};
use vigil_verify::{Decision, Method, Options, Problem};

fn check_box(
    seed: u64,
    inputs: usize,
    hidden: usize,
    depth: usize,
    method: Method,
    decision: bool,
) -> Result<(), TestCaseError> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let outputs = 1 + (uniform(&mut rng) * 3.0) as usize;
    let mut sizes = vec![inputs];
    sizes.extend(std::iter::repeat_n(hidden, depth));
    sizes.push(outputs);
    let net = random_net(&sizes, seed ^ 0xABCD);
    // A random box; one dimension sometimes fixed.
    let mut lo = Vec::new();
    let mut hi = Vec::new();
    for i in 0..inputs {
        let c = 2.0 * uniform(&mut rng) - 1.0;
        let w = if i == 0 && uniform(&mut rng) < 0.2 { 0.0 } else { 0.02 + uniform(&mut rng) };
        lo.push(c - w);
        hi.push(c + w);
    }
    let prop =
        Property::new("random", BoxRegion::new(lo, hi).unwrap(), random_region(outputs, &mut rng));
    let problem = Problem::new(&net, &prop).unwrap();
    let (rlo, rhi) = problem.root_box();
    // VNN-COMP mode bounds with optimised ReLU slopes (`decision_alpha_iters`).
    let opts = Options { method, stop_at_decision: decision, ..Options::default() };
    let cert = problem.certify(&rlo, &rhi, &opts);
    let n = 400;
    let (mut safe_hits, mut unsafe_hits) = (0usize, 0usize);
    for q in 0..n + n / 4 {
        // A fifth of the points on faces and corners of the box (not counted in fractions).
        let boundary = q >= n;
        let x: Vec<f64> = (0..rlo.len())
            .map(|i| {
                let u = uniform(&mut rng);
                let u = if boundary && uniform(&mut rng) < 0.5 { u.round() } else { u };
                rlo[i] + (rhi[i] - rlo[i]) * u
            })
            .collect();
        let unsafe_here = problem.unsafety_at(&x) <= 0.0;
        match cert.at(&x) {
            Decision::Unsafe => {
                prop_assert!(unsafe_here, "point {x:?} certified unsafe but is safe (seed {seed})");
                unsafe_hits += usize::from(!boundary);
            }
            Decision::Safe => {
                prop_assert!(
                    !unsafe_here,
                    "point {x:?} certified safe but is unsafe (seed {seed})"
                );
                safe_hits += usize::from(!boundary);
            }
            Decision::Undecided => {}
        }
        for r in 0..cert.row_lower.len() {
            let g = problem_row(&problem, &x, r);
            prop_assert!(
                cert.row_lower[r] <= g && g <= cert.row_upper[r],
                "row {r} = {g} outside [{}, {}] (seed {seed})",
                cert.row_lower[r],
                cert.row_upper[r]
            );
        }
    }
    // Certified fractions are lower bounds of the certified regions' volumes: allow sampling
    // noise (4 standard errors of a proportion at n = 400 is 0.1).
    let fs = safe_hits as f64 / n as f64;
    let fu = unsafe_hits as f64 / n as f64;
    prop_assert!(
        cert.safe_fraction <= fs + 0.1,
        "safe fraction {} vs sampled {fs}",
        cert.safe_fraction
    );
    prop_assert!(
        cert.unsafe_fraction <= fu + 0.1,
        "unsafe fraction {} vs sampled {fu}",
        cert.unsafe_fraction
    );
    Ok(())
}

fn problem_row(problem: &Problem, x: &[f64], r: usize) -> f64 {
    problem.rows_at_point(x)[r]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

    #[test]
    fn certificates_never_contradict_samples(seed in any::<u64>(), inputs in 1usize..5, hidden in 2usize..10, depth in 1usize..4) {
        check_box(seed, inputs, hidden, depth, Method::Linear, false)?;
    }

    #[test]
    fn decision_mode_certificates_never_contradict_samples(seed in any::<u64>(), inputs in 1usize..5, hidden in 2usize..10, depth in 1usize..4) {
        check_box(seed, inputs, hidden, depth, Method::Linear, true)?;
    }

    #[test]
    fn interval_certificates_never_contradict_samples(seed in any::<u64>(), inputs in 1usize..5, hidden in 2usize..10, depth in 1usize..3) {
        check_box(seed, inputs, hidden, depth, Method::Interval, false)?;
    }
}

/// The default and the VNN-COMP mode never give opposite verdicts.
fn verdicts_agree(seed: u64, r: &vigil_verify::Report, d: &vigil_verify::Report) {
    use vigil_verify::Verdict::Unknown;
    assert!(
        r.verdict == d.verdict || r.verdict == Unknown || d.verdict == Unknown,
        "seed {seed}: {:?} vs {:?} in VNN-COMP mode",
        r.verdict,
        d.verdict
    );
}

#[test]
fn whole_runs_bound_the_sampled_violation() {
    for seed in 0..40u64 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let inputs = 2 + (seed % 3) as usize;
        let outputs = 2 + (seed % 2) as usize;
        let net = random_net(&[inputs, 10, 10, outputs], seed);
        let lo: Vec<f64> = (0..inputs).map(|_| -uniform(&mut rng)).collect();
        let hi: Vec<f64> = (0..inputs).map(|_| uniform(&mut rng)).collect();
        let prop =
            Property::new("r", BoxRegion::new(lo, hi).unwrap(), random_region(outputs, &mut rng));
        let problem = Problem::new(&net, &prop).unwrap();
        let r = problem
            .verify(&Options {
                max_boxes: Some(3000),
                timeout: 30.0,
                gap: 0.0,
                ..Options::default()
            })
            .unwrap();
        // The same problem in VNN-COMP mode (other bounds, other queue order).
        let d = problem
            .verify(&Options {
                max_boxes: Some(3000),
                timeout: 30.0,
                stop_at_decision: true,
                ..Options::default()
            })
            .unwrap();
        let (rlo, rhi) = problem.root_box();
        let n = 20_000u64;
        let mut k = 0u64;
        for _ in 0..n {
            let x: Vec<f64> =
                (0..inputs).map(|i| rlo[i] + (rhi[i] - rlo[i]) * uniform(&mut rng)).collect();
            if problem.unsafety_at(&x) <= 0.0 {
                k += 1;
            }
        }
        // 99.99% interval of the sampled truth: a sound bound must intersect it.
        let (plo, phi) = vigil_spec::clopper_pearson(k, n, 0.9999).unwrap();
        let v = &r.violation;
        assert!(v.lower <= phi && plo <= v.upper, "seed {seed}: sampled [{plo}, {phi}] vs {v:?}");
        for r in [&r, &d] {
            if r.verdict == vigil_verify::Verdict::Unsat {
                assert_eq!(k, 0, "seed {seed}: proven unsat but a sample is unsafe");
            }
            if let Some(c) = &r.counterexample {
                assert!(prop.unsafe_region.contains(&net.forward(&c.inputs).unwrap()));
            }
        }
        verdicts_agree(seed, &r, &d);
        if let Some(c) = &r.counterexample {
            assert!(prop.input.contains(&c.inputs));
            assert!(prop.unsafe_region.contains(&net.forward(&c.inputs).unwrap()));
        }
    }
}

/// A random polytope pre-condition: the box cut by one or two random constraints through one
/// random point of it, each with some slack (so the polytope has volume).
fn random_polytope(lo: &[f64], hi: &[f64], rng: &mut Xoshiro256PlusPlus) -> Vec<Halfspace> {
    let n = lo.len();
    let point: Vec<f64> = (0..n).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(rng)).collect();
    (0..1 + (uniform(rng) * 2.0) as usize)
        .map(|_| {
            let coeffs: Vec<f64> = (0..n).map(|_| 2.0 * uniform(rng) - 1.0).collect();
            let rhs = coeffs.iter().zip(&point).map(|(a, x)| a * x).sum::<f64>() + 0.05;
            Halfspace { coeffs, rhs }
        })
        .collect()
}

#[test]
fn whole_runs_bound_the_sampled_violation_of_polytopes() {
    let (mut sat, mut unsat) = (0, 0);
    for seed in 0..40u64 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x9017);
        let inputs = 2 + (seed % 3) as usize;
        let outputs = 2 + (seed % 2) as usize;
        let net = random_net(&[inputs, 10, 10, outputs], seed);
        let lo: Vec<f64> = (0..inputs).map(|_| -uniform(&mut rng)).collect();
        let hi: Vec<f64> = (0..inputs).map(|_| uniform(&mut rng)).collect();
        let constraints = random_polytope(&lo, &hi, &mut rng);
        let input = vigil_spec::InputRegion::new(
            BoxRegion::new(lo.clone(), hi.clone()).unwrap(),
            constraints,
        )
        .unwrap();
        let prop = Property::new("r", input, random_region(outputs, &mut rng));
        let problem = Problem::new(&net, &prop).unwrap();
        let run = |stop_at_decision: bool| {
            let o = Options {
                max_boxes: Some(3000),
                timeout: 30.0,
                gap: 0.0,
                stop_at_decision,
                ..Options::default()
            };
            problem.verify(&o).unwrap()
        };
        let (r, d) = (run(false), run(true));
        // The truth by rejection sampling from the box.
        let (mut n, mut k, mut drawn) = (0u64, 0u64, 0u64);
        while n < 20_000 {
            drawn += 1;
            assert!(drawn < 100_000_000, "seed {seed}: the polytope is too thin to sample");
            let x: Vec<f64> =
                (0..inputs).map(|i| lo[i] + (hi[i] - lo[i]) * uniform(&mut rng)).collect();
            if prop.input.contains_f64(&x) {
                n += 1;
                k += u64::from(problem.unsafety_at(&x) <= 0.0);
            }
        }
        let (plo, phi) = vigil_spec::clopper_pearson(k, n, 0.9999).unwrap();
        let v = &r.violation;
        assert!(v.lower <= phi && plo <= v.upper, "seed {seed}: sampled [{plo}, {phi}] vs {v:?}");
        for r in [&r, &d] {
            if r.verdict == vigil_verify::Verdict::Unsat {
                assert_eq!(
                    k, 0,
                    "seed {seed}: proven unsat but a sample of the polytope is unsafe"
                );
                unsat += 1;
            }
            if let Some(c) = &r.counterexample {
                assert!(prop.input.contains(&c.inputs), "seed {seed}: {c:?} outside the polytope");
                let xf: Vec<f64> = c.inputs.iter().map(|&v| v as f64).collect();
                assert!(prop.input.contains_f64(&xf));
                assert!(prop.unsafe_region.contains(&net.forward(&c.inputs).unwrap()));
                sat += 1;
            }
        }
        verdicts_agree(seed, &r, &d);
    }
    // Both verdicts occur, so both paths were exercised.
    assert!(sat > 0 && unsat > 0, "sat {sat}, unsat {unsat}");
}
