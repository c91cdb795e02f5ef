//! `vigil verify` end to end: verdicts and JSON on ACAS Xu and the navigation policy, the
//! verdict first (its time in the JSON, the VNN-COMP result file written as soon as it is
//! known, `--gap 1` for the verdict only), the probabilistic interval, and exit code 2 with a
//! clear message for bad input.

mod common;

use common::{assert_fails, data_dir, json, repo, temp_path, vigil};
use std::process::{Command, Stdio};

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
fn the_verdict_comes_first_and_its_time_is_reported() {
    // 1_4 prop_2: sat at once, then the volume phase refines the bounds to the 0.01 gap.
    let net = path("acasxu/onnx/ACASXU_run2a_1_4_batch_2000.onnx");
    let prop = path("acasxu/vnnlib/prop_2.vnnlib");
    let v = json(&vigil(&["verify", "--model", &net, "--property", &prop, "--json"]));
    assert_eq!(v["verdict"], "sat");
    let (vs, s) = (v["verdict_seconds"].as_f64().unwrap(), v["seconds"].as_f64().unwrap());
    assert!(0.0 <= vs && vs <= s, "verdict_seconds {vs}, seconds {s}");
    let total = v["verdict_seconds_total"].as_f64().unwrap();
    assert!(vs <= total && total <= v["seconds_total"].as_f64().unwrap());
    assert!(v["violation"]["gap"].as_f64().unwrap() <= 0.01, "{v}");
    assert_eq!(v["stop"], "gap reached");
    // --gap 1: the verdict only.
    let only =
        json(&vigil(&["verify", "--model", &net, "--property", &prop, "--gap", "1", "--json"]));
    assert_eq!(only["verdict"], "sat");
    assert_eq!(only["stop"], "decided");
    assert!(only["boxes"].as_u64().unwrap() <= v["boxes"].as_u64().unwrap());
    // Text: the verdict line first, then the bounds.
    let out = vigil(&["verify", "--model", &net, "--property", &prop]);
    let text = String::from_utf8_lossy(&out.stdout);
    let first = text.lines().next().unwrap();
    assert!(first.starts_with("prop_2: sat after "), "{text}");
    assert!(text.lines().nth(1).unwrap().contains("violation ∈"), "{text}");
    // An instance of two boxes (prop_6) in VNN-COMP mode: the instance's verdict time.
    let v = json(&vigil(&[
        "verify",
        "--model",
        &path("acasxu/onnx/ACASXU_run2a_1_1_batch_2000.onnx"),
        "--property",
        &path("acasxu/vnnlib/prop_6.vnnlib"),
        "--gap",
        "1",
        "--json",
    ]));
    assert_eq!(v["verdict"], "unsat");
    assert!(v["verdict_seconds"].as_f64().unwrap() <= v["seconds"].as_f64().unwrap());
}

#[test]
fn the_vnncomp_result_is_written_as_soon_as_the_verdict_is_known() {
    // The full p_forward box: sat within milliseconds, then a volume phase that cannot reach
    // a gap of 0 in its 60 s. The file must appear while the run is still going.
    let out_file = temp_path("verify-early", "result.txt");
    let mut child = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args([
            "verify",
            "--model",
            &path("nav/random-13-64-64-6.onnx"),
            "--property",
            &path("nav/p_forward.vnnlib"),
            "--timeout",
            "60",
            "--gap",
            "0",
            "--vnncomp-result",
            out_file.to_str().unwrap(),
        ])
        .current_dir(repo())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let early = loop {
        if let Ok(text) = std::fs::read_to_string(&out_file) {
            if !text.is_empty() {
                break Some(text);
            }
        }
        if child.try_wait().unwrap().is_some() {
            break None; // the run ended first
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    };
    let still_running = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let _ = child.wait();
    let text = early.expect("the run ended before writing its result file");
    assert!(still_running, "the file appeared only as the run ended");
    assert!(text.starts_with("sat\n((X_0 "), "{text}");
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
