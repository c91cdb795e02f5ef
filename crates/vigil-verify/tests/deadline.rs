//! The time budget holds on an instance whose single steps are slow: a 23-input,
//! 23 → 256 → 256 → 5 ReLU policy (`data/verify/`, made by `examples/make_slow_instance.rs`)
//! bounds a box in tens of milliseconds, so one round of the branch and bound (128 children)
//! lasted seconds and the deadline, checked only between rounds, was overrun: a 2 s budget
//! returned after 3.1 s, 3 s after 4.5 s. Now the clock is read before every child, inside the
//! counterexample search and inside the hybrid interval's sampling.
//!
//! The bound asserted is 1.05 × the budget + 0.25 s: the 5 %, plus slack for a loaded
//! machine (one box in flight per thread when the deadline passes, and the process's own
//! scheduling). Before the fix the three runs took 3.9 s, 3.6 s and 0.75 s (budgets 2, 2 and 0.3 s).

mod common;

use std::time::Instant;
use vigil_verify::{verify, verify_instance, Options, Stop, Verdict};

/// One timed run at a time (the tests of a file share one process and its thread pool).
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn instance() -> (vigil_nn::Network, Vec<vigil_spec::Property>) {
    let dir = common::data_dir().join("verify");
    let net = vigil_nn::load(&dir.join("turtlebot-random-23-256-256-5.safetensors")).unwrap();
    let props = vigil_spec::load_properties_for(
        &dir.join("p_front_23.vnnlib"),
        net.inputs(),
        net.outputs(),
    )
    .unwrap();
    (net, props)
}

fn within(seconds: f64, budget: f64) -> bool {
    seconds <= 1.05 * budget + 0.25
}

#[test]
fn a_slow_instance_returns_within_its_budget_with_sound_bounds() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (net, props) = instance();
    let budget = 2.0;
    let opts = Options { timeout: budget, ..Options::default() };
    let t = Instant::now();
    let reports = verify_instance(&net, &props, &opts).unwrap();
    let took = t.elapsed().as_secs_f64();
    assert!(within(took, budget), "a {budget} s budget took {took:.2} s");
    let r = &reports[0];
    // The forward action is the arg-max somewhere: found at once, then the volume runs out of
    // time (the instance is far from a gap of 0.01 in 2 s).
    assert_eq!(r.verdict, Verdict::Sat, "{r:?}");
    assert_eq!(r.stop, Stop::Timeout, "{r:?}");
    let v = &r.violation;
    assert!(0.0 <= v.lower && v.lower <= v.upper && v.upper <= 1.0, "{v:?}");
    assert!(v.upper < 1.0, "the search certified nothing: {v:?}");
}

#[test]
fn the_hybrid_interval_keeps_to_the_budget_too() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (net, props) = instance();
    let budget = 2.0;
    let opts = Options { timeout: budget, confidence: Some(0.99), ..Options::default() };
    let t = Instant::now();
    let r = verify(&net, &props[0], &opts).unwrap();
    let took = t.elapsed().as_secs_f64();
    assert!(within(took, budget), "a {budget} s budget took {took:.2} s");
    let p = r.probabilistic.as_ref().expect("asked for");
    assert!(p.samples > 0 && p.samples <= p.draws, "{p:?}");
    assert!(r.violation.lower <= p.lower && p.upper <= r.violation.upper, "{r:?}");
}

#[test]
fn a_budget_shorter_than_a_round_stops_inside_it() {
    // 0.3 s: less than one round of 128 children took before (the whole run took ~0.5 s).
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let (net, props) = instance();
    let budget = 0.3;
    let opts = Options { timeout: budget, ..Options::default() };
    let t = Instant::now();
    let r = verify(&net, &props[0], &opts).unwrap();
    let took = t.elapsed().as_secs_f64();
    assert!(within(took, budget), "a {budget} s budget took {took:.2} s");
    assert!(r.violation.lower <= r.violation.upper);
}
