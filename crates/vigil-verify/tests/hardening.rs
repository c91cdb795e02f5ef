//! Issue 9, vigil-verify: trivially unsafe disjuncts are `sat` with a re-checked
//! counterexample, and one instance's budget is shared over all its boxes.

mod common;

use common::{argmax_property, random_net};
use std::path::Path;
use std::time::Instant;
use vigil_spec::{BoxRegion, Conjunction, OutputRegion, Property};
use vigil_verify::{combined_verdict, verify, verify_all, verify_instance, Options, Stop, Verdict};

fn quick() -> Options {
    Options { timeout: 10.0, ..Options::default() }
}

#[test]
fn a_disjunct_with_no_rows_is_sat_with_a_rechecked_counterexample() {
    let net = random_net(&[3, 8, 8, 2], 7);
    let input = BoxRegion::new(vec![-1.0, 0.0, 0.5], vec![1.0, 0.0, 2.0]).unwrap();
    for disjuncts in [
        vec![Conjunction { rows: vec![] }],
        // Mixed with an ordinary disjunct: still the whole box.
        vec![
            OutputRegion::argmax_is(2, 0).unwrap().disjuncts()[0].clone(),
            Conjunction { rows: vec![] },
        ],
    ] {
        let region = OutputRegion::new(2, disjuncts).unwrap();
        let p = Property::new("trivial", input.clone(), region);
        let r = verify(&net, &p, &quick()).unwrap();
        assert_eq!(r.verdict, Verdict::Sat, "{r:?}");
        let cex = r.counterexample.as_ref().unwrap();
        assert!(p.input.contains(&cex.inputs), "{cex:?}");
        assert_eq!(net.forward(&cex.inputs).unwrap(), cex.outputs);
        assert!(p.unsafe_region.contains(&cex.outputs));
        assert_eq!((r.violation.lower, r.violation.upper), (1.0, 1.0), "{r:?}");
    }
}

#[test]
fn a_vnnlib_file_without_output_assertions_verifies_as_sat() {
    let text = "(declare-const X_0 Real)\n(declare-const X_1 Real)\n(declare-const Y_0 Real)\n\
                (declare-const Y_1 Real)\n(assert (>= X_0 0))\n(assert (<= X_0 1))\n\
                (assert (>= X_1 0))\n(assert (<= X_1 1))\n(assert (or (<= X_0 0.5) (>= Y_0 Y_1)))\n";
    let props = vigil_spec::vnnlib::parse(text, Path::new("mixed.vnnlib")).unwrap();
    let net = random_net(&[2, 6, 2], 3);
    let opts = Options { stop_at_decision: true, ..quick() };
    let reports = verify_instance(&net, &props, &opts).unwrap();
    assert_eq!(combined_verdict(&reports), Verdict::Sat);
    let text = vigil_verify::vnncomp::result_text(&reports);
    assert!(text.starts_with("sat\n((X_0 "), "{text}");
}

#[test]
fn one_instance_shares_its_budget_over_all_boxes() {
    // 10^4 boxes and a budget of 0.2 s: the boxes after the deadline are not started.
    let net = random_net(&[4, 16, 16, 3], 11);
    let props: Vec<Property> = (0..10_000)
        .map(|i| {
            let a = (i % 100) as f64 / 100.0;
            let mut p =
                argmax_property(vec![a, 0.0, -1.0, 0.0], vec![a + 0.01, 1.0, 1.0, 1.0], 3, 1);
            p.name = format!("box{i}");
            p
        })
        .collect();
    let opts = Options { timeout: 0.2, ..Options::default() };
    let start = Instant::now();
    let reports = verify_instance(&net, &props, &opts).unwrap();
    let seconds = start.elapsed().as_secs_f64();
    assert!(seconds < 2.0, "took {seconds} s for a 0.2 s budget");
    assert_eq!(reports.len(), props.len());
    let skipped: Vec<_> = reports.iter().filter(|r| r.boxes == 0).collect();
    assert!(!skipped.is_empty(), "every one of 10^4 boxes ran within 0.2 s?");
    for r in &skipped {
        assert_eq!(r.verdict, Verdict::Unknown);
        assert_eq!(r.stop, Stop::Timeout);
        assert_eq!((r.violation.lower, r.violation.upper), (0.0, 1.0));
    }
    if combined_verdict(&reports) != Verdict::Sat {
        assert_eq!(vigil_verify::vnncomp::result_text(&reports), "timeout\n");
    }
    // verify_all still gives every property the full budget.
    let few = &props[..3];
    let all = verify_all(&net, few, &Options { timeout: 5.0, ..Options::default() }).unwrap();
    assert!(all.iter().all(|r| r.boxes > 0));
}

#[test]
fn a_bad_property_is_reported_before_any_work() {
    let net = random_net(&[2, 4, 2], 1);
    let mut props: Vec<Property> =
        (0..5).map(|_| argmax_property(vec![0.0; 2], vec![1.0; 2], 2, 0)).collect();
    props.push(argmax_property(vec![0.0; 3], vec![1.0; 3], 2, 0));
    let start = Instant::now();
    let err = verify_instance(&net, &props, &Options { timeout: 30.0, ..Options::default() })
        .unwrap_err()
        .to_string();
    assert!(err.contains("has 3 inputs but the network has 2"), "{err}");
    assert!(start.elapsed().as_secs_f64() < 1.0);
}
