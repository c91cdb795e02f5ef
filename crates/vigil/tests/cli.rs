//! `vigil estimate` and `vigil inspect` end to end: results on the shipped example and the
//! benchmark network in `data/nav`, and exit code 2 with a clear message for every kind of bad
//! input.

mod common;

use common::{assert_fails, data_dir, json, temp_path, vigil};
use std::path::PathBuf;

/// Exit code 2, a message on stderr containing every needle, and no panic.
fn fails_with(args: &[&str], needles: &[&str]) {
    assert_fails(args, &vigil(args), needles);
}

fn temp_file(name: &str, contents: &[u8]) -> PathBuf {
    let path = temp_path("cli", name);
    std::fs::write(&path, contents).unwrap();
    path
}

#[test]
fn estimate_on_the_benchmark_network_matches_its_known_violation() {
    let data = data_dir();
    let model = data.join("nav/random-13-64-64-6.onnx");
    let prop = data.join("nav/p_forward.vnnlib");
    let args = [
        "estimate",
        "--model",
        model.to_str().unwrap(),
        "--property",
        prop.to_str().unwrap(),
        "--samples",
        "400000",
        "--seed",
        "5",
        "--json",
    ];
    let v = json(&vigil(&args));
    assert_eq!(v["property"], "p_forward");
    assert_eq!(v["samples"], 400_000);
    let violation = v["violation"].as_f64().unwrap();
    let (lo, hi) = (v["ci95"][0].as_f64().unwrap(), v["ci95"][1].as_f64().unwrap());
    // The data's README: true violation 0.27481 (4·10^6 samples in float64).
    assert!(lo <= 0.27481 && 0.27481 <= hi, "[{lo}, {hi}] misses 0.27481 (estimate {violation})");
    assert_eq!(v["violations"].as_u64().unwrap() as f64 / 400_000.0, violation);
    assert!(v["seconds"].as_f64().unwrap() > 0.0);
    // Same seed, same answer.
    let again = json(&vigil(&args));
    assert_eq!(again["violations"], v["violations"]);
}

#[test]
fn estimate_with_a_state_samples_only_the_properties_that_contain_it() {
    // x5 = 0.01 (obstacle straight ahead), x3 = x7 = 1: only p_forward holds the state.
    let state = "1,1,1,1,1,0.01,1,1,1,1,1,0.5,0.0";
    let estimate_at = |state: &str| {
        json(&vigil(&[
            "estimate",
            "--model",
            "examples/nav-policy.safetensors",
            "--property",
            "examples/properties/nav.toml",
            "--state",
            state,
            "--json",
        ]))
    };
    let v = estimate_at(state);
    assert_eq!(v["active_properties"], 1);
    assert_eq!(v["samples"], 10_000);
    let props = v["properties"].as_array().unwrap();
    assert_eq!(props.len(), 3);
    assert_eq!(props[0]["property"], "p_forward");
    assert_eq!(props[0]["active"], true);
    assert_eq!(props[1]["active"], false);
    // Far from everything: nothing is sampled and the violation is 0.
    let v = estimate_at("1,1,1,1,1,1,1,1,1,1,1,0.5,-0.25");
    assert_eq!((v["active_properties"].as_u64(), v["violation"].as_f64()), (Some(0), Some(0.0)));
}

#[test]
fn onnx_and_safetensors_copies_of_the_example_agree() {
    let run = |model: &str| {
        json(&vigil(&[
            "estimate",
            "--model",
            model,
            "--property",
            "examples/properties/p_forward.vnnlib",
            "--json",
        ]))
    };
    assert_eq!(
        run("examples/nav-policy.safetensors")["violations"],
        run("examples/nav-policy.onnx")["violations"]
    );
}

#[test]
fn inspect_reports_the_architecture() {
    let v = json(&vigil(&["inspect", "--model", "examples/nav-policy.safetensors", "--json"]));
    assert_eq!(v["inputs"], 13);
    assert_eq!(v["outputs"], 6);
    assert_eq!(v["parameters"], 13 * 64 + 64 + 64 * 64 + 64 + 64 * 6 + 6);
    assert_eq!(v["layers"][1]["activation"], "relu");
    assert_eq!(v["output_names"][4], "forward");
    let text = String::from_utf8(vigil(&["inspect", "--model", "examples/nav-policy.onnx"]).stdout)
        .unwrap();
    assert!(text.contains("13 -> 64 -> 64 -> 6"), "{text}");
}

#[test]
fn bad_input_exits_2_with_a_clear_message() {
    let model = "examples/nav-policy.safetensors";
    let prop = "examples/properties/nav.toml";
    fails_with(
        &["estimate", "--model", "missing.safetensors", "--property", prop],
        &["missing.safetensors", "No such file"],
    );
    fails_with(
        &["estimate", "--model", "Cargo.toml", "--property", prop],
        &["Cargo.toml", "expected a .safetensors or .onnx file"],
    );
    fails_with(
        &["estimate", "--model", model, "--property", "missing.vnnlib"],
        &["missing.vnnlib", "No such file"],
    );
    fails_with(
        &["estimate", "--model", model, "--property", "Cargo.lock"],
        &["expected a .vnnlib or .toml file"],
    );
    fails_with(
        &["estimate", "--model", model, "--property", prop, "--samples", "0"],
        &["sample count must be at least 1"],
    );
    fails_with(
        &["estimate", "--model", model, "--property", prop, "--samples", "many"],
        &["invalid value 'many'"],
    );
    fails_with(
        &["estimate", "--model", model, "--property", prop, "--state", "0.5,0.5"],
        &["state has 2 values but the network has 13 inputs"],
    );
    let nan_state = "1,1,1,1,1,NaN,1,1,1,1,1,0.5,0";
    fails_with(
        &["estimate", "--model", model, "--property", prop, "--state", nan_state],
        &["state value 5 is NaN, expected a finite number"],
    );
    fails_with(&["inspect", "--model", "missing.onnx"], &["missing.onnx"]);

    let garbage = temp_file("garbage.onnx", b"\x08\x07this is not protobuf\xff\xff");
    fails_with(
        &["estimate", "--model", garbage.to_str().unwrap(), "--property", prop],
        &["garbage.onnx"],
    );
    let garbage = temp_file("garbage.safetensors", b"nope");
    fails_with(
        &["inspect", "--model", garbage.to_str().unwrap()],
        &["garbage.safetensors", "not a valid safetensors file"],
    );

    let vnnlib = temp_file(
        "bad.vnnlib",
        b"(declare-const X_0 Real)\n(declare-const Y_0 Real)\n(assert (<= X_0 0.5)\n",
    );
    fails_with(
        &["estimate", "--model", model, "--property", vnnlib.to_str().unwrap()],
        &["bad.vnnlib:3:"],
    );
    let toml = temp_file("bad.toml", b"[[property]]\nname = \"p\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\nunsafe.argmax = 9\n");
    fails_with(
        &["estimate", "--model", model, "--property", toml.to_str().unwrap()],
        &["bad.toml", "9"],
    );

    // A property for ACAS Xu's 5 inputs against the 13-input policy.
    let acas = data_dir().join("acasxu/vnnlib/prop_1.vnnlib");
    fails_with(
        &["estimate", "--model", model, "--property", acas.to_str().unwrap()],
        &["5 inputs but the network has 13"],
    );
}

#[test]
fn check_puts_the_sampled_violation_beside_the_verifier() {
    let v = json(&vigil(&["check", "--timeout", "0.5", "--samples", "20000", "--json"]));
    let rows = v["properties"].as_array().unwrap();
    let names: Vec<&str> = rows.iter().map(|r| r["property"].as_str().unwrap()).collect();
    assert_eq!(names, ["p_forward", "p_left", "p_right"]);
    for r in rows {
        let sampled = r["sampled"]["violation"].as_f64().unwrap();
        let (lo, hi) = (
            r["verified"]["violation"]["lower"].as_f64().unwrap(),
            r["verified"]["violation"]["upper"].as_f64().unwrap(),
        );
        assert!(lo <= sampled && sampled <= hi, "{r}");
        // The untrained policy violates every property on a sizeable part of its box, so
        // the counterexample search must find one.
        assert!(sampled > 0.01, "{r}");
        assert_eq!(r["verified"]["verdict"], "sat", "{r}");
    }
    fails_with(
        &["check", "--confidence", "1.5"],
        &["--confidence must lie strictly between 0 and 1"],
    );
}
