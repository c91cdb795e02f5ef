//! `vigil verify` end to end: verdicts and JSON on ACAS Xu and the navigation policy, the
//! VNN-COMP result file, the probabilistic interval, and exit code 2 with a clear message for
//! bad input.

mod common;

use common::{assert_fails, data_dir, json, vigil};

fn path(rel: &str) -> String {
    data_dir().join(rel).display().to_string()
}

const NET_1_1: &str = "acasxu/onnx/ACASXU_run2a_1_1_batch_2000.onnx";
const NET_1_9: &str = "acasxu/onnx/ACASXU_run2a_1_9_batch_2000.onnx";

#[test]
fn unsat_instance_as_json() {
    let v = json(&vigil(&[
        "verify",
        "--model",
        &path(NET_1_1),
        "--property",
        &path("acasxu/vnnlib/prop_1.vnnlib"),
        "--json",
    ]));
    assert_eq!(v["verdict"], "unsat");
    assert_eq!(v["violation"]["lower"], 0.0);
    assert_eq!(v["violation"]["upper"], 0.0);
    assert!(v["counterexample"].is_null());
    assert!(v["boxes"].as_u64().unwrap() >= 1);
    assert!(v["seconds"].as_f64().unwrap() >= 0.0);
}

#[test]
fn sat_instance_writes_a_vnncomp_result() {
    let out_file =
        std::env::temp_dir().join(format!("vigil-verify-cli-{}.txt", std::process::id()));
    let v = json(&vigil(&[
        "verify",
        "--model",
        &path(NET_1_9),
        "--property",
        &path("acasxu/vnnlib/prop_4.vnnlib"),
        "--vnncomp-result",
        out_file.to_str().unwrap(),
        "--json",
    ]));
    assert_eq!(v["verdict"], "sat");
    let inputs = v["counterexample"]["inputs"].as_array().unwrap();
    assert_eq!(inputs.len(), 5);
    assert_eq!(inputs[2].as_f64().unwrap(), 0.0, "prop_4 fixes X_2 at 0");
    assert_eq!(v["counterexample"]["outputs"].as_array().unwrap().len(), 5);
    let text = std::fs::read_to_string(&out_file).unwrap();
    assert!(text.starts_with("sat\n((X_0 "), "{text}");
    assert!(text.contains("(Y_4 "), "{text}");
    let _ = std::fs::remove_file(&out_file);
}

#[test]
fn probabilistic_interval_on_the_navigation_slice() {
    let v = json(&vigil(&[
        "verify",
        "--model",
        &path("nav/random-13-64-64-6.onnx"),
        "--property",
        &path("nav/p_forward_slice5.vnnlib"),
        "--timeout",
        "1",
        "--confidence",
        "0.99",
        "--json",
    ]));
    assert_eq!(v["verdict"], "sat");
    let (lo, hi) =
        (v["violation"]["lower"].as_f64().unwrap(), v["violation"]["upper"].as_f64().unwrap());
    // README: true violation 0.23151 (99.9% interval [0.23081, 0.23220]).
    assert!(lo <= 0.2322 && 0.2308 <= hi, "sound bounds [{lo}, {hi}]");
    let p = &v["probabilistic"];
    assert_eq!(p["confidence"], 0.99);
    let (plo, phi) = (p["lower"].as_f64().unwrap(), p["upper"].as_f64().unwrap());
    assert!(lo <= plo && plo <= phi && phi <= hi);
    assert!(v["violation"]["midpoint_estimate"].is_number());
}

#[test]
fn text_output_labels_bounds_and_estimates() {
    let out = vigil(&[
        "verify",
        "--model",
        &path(NET_1_1),
        "--property",
        &path("acasxu/vnnlib/prop_3.vnnlib"),
    ]);
    assert!(out.status.success());
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("prop_3: unsat"), "{text}");
    assert!(text.contains("(sound;") && text.contains("(not a bound)"), "{text}");
}

fn fails_with(args: &[&str], needles: &[&str]) {
    assert_fails(args, &vigil(args), needles);
}

#[test]
fn bad_input_gets_a_clear_error() {
    let slice = path("nav/p_forward_slice5.vnnlib");
    let net = path("nav/random-13-64-64-6.onnx");
    fails_with(
        &["verify", "--model", &net, "--property", &slice, "--confidence", "0.9", "--samples", "0"],
        &["--confidence needs --samples of at least 1"],
    );
    // A 13-input property against a 5-input network.
    fails_with(
        &["verify", "--model", &path(NET_1_1), "--property", &path("nav/p_forward.vnnlib")],
        &["p_forward", "13 inputs but the network has 5"],
    );
    fails_with(
        &[
            "verify",
            "--model",
            "/nonexistent.onnx",
            "--property",
            &path("acasxu/vnnlib/prop_1.vnnlib"),
        ],
        &["/nonexistent.onnx"],
    );
    fails_with(
        &[
            "verify",
            "--model",
            &path(NET_1_1),
            "--property",
            &path("acasxu/vnnlib/prop_1.vnnlib"),
            "--gap",
            "3",
        ],
        &["gap"],
    );
    fails_with(
        &[
            "verify",
            "--model",
            &path(NET_1_1),
            "--property",
            &path("acasxu/vnnlib/prop_1.vnnlib"),
            "--timeout",
            "0",
        ],
        &["--timeout"],
    );
}
