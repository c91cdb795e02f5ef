//! Issue 9 at the command line: every class of hostile input, built inside the test, ends in
//! one clear line and exit code 2 — or, where the input is legitimate, in the right answer.

mod common;

use common::{assert_fails, json, temp_path, vigil};
use std::fmt::Write as _;
use std::process::{Command, Stdio};
use std::time::Instant;
use vigil_nn::{Activation, Init, Network};

const MODEL: &str = "examples/nav-policy.safetensors";
const ONNX: &str = "examples/nav-policy.onnx";
const NAV: &str = "examples/properties/nav.toml";

fn write(name: &str, text: &str) -> String {
    let path = temp_path("hardening", name);
    std::fs::write(&path, text).unwrap();
    path.to_str().unwrap().to_string()
}

fn run_fails(args: &[&str], needles: &[&str]) -> String {
    let out = vigil(args);
    assert_fails(args, &out, needles);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
    assert!(!stderr.contains("invalid property: the sample") && !stderr.contains("\u{1b}"));
    stderr
}

/// A 13-input, 6-output VNN-LIB header (the navigation policy's shape).
fn nav_vnnlib_header() -> String {
    let mut s = String::new();
    for i in 0..13 {
        let _ = writeln!(s, "(declare-const X_{i} Real)");
    }
    for j in 0..6 {
        let _ = writeln!(s, "(declare-const Y_{j} Real)");
    }
    s
}

fn unit_box(from: usize) -> String {
    let mut s = String::new();
    for i in from..13 {
        let _ = writeln!(s, "(assert (>= X_{i} 0))\n(assert (<= X_{i} 1))");
    }
    s
}

#[test]
fn a_model_with_a_nan_bias_is_refused_not_reported_safe() {
    let mut net = Network::random(
        &[13, 8, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 1.0 },
        1,
    );
    net.layers_mut().last().unwrap().1[0] = f32::NAN;
    let path = temp_path("hardening", "nan.safetensors");
    std::fs::write(&path, vigil_nn::safetensors_io::to_bytes(&net)).unwrap();
    let model = path.to_str().unwrap();
    for cmd in [
        vec!["check", "--model", model, "--property", NAV, "--timeout", "1"],
        vec!["estimate", "--model", model, "--property", NAV],
        vec!["verify", "--model", model, "--property", NAV, "--timeout", "1"],
        vec!["inspect", "--model", model],
    ] {
        run_fails(&cmd, &["nan.safetensors", "layer 1 bias [0] is NaN"]);
    }
}

#[test]
fn a_box_too_wide_for_f32_is_refused_by_estimate_and_verify() {
    let prop = write(
        "wide.toml",
        "[[property]]\nname = \"wide\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\n\
         input.bounds = { 11 = [-3e38, 3e38] }\nunsafe.argmax = 4\n",
    );
    for cmd in ["estimate", "verify"] {
        run_fails(&[cmd, "--model", MODEL, "--property", &prop], &["property `wide`", "input 11"]);
    }
}

#[test]
fn a_state_typed_on_an_edge_is_inside() {
    // x5 = 0.05 is p_forward's upper edge (0.05 as f32 is above 0.05).
    let state = "1,1,1,1,1,0.05,1,1,1,1,1,0.5,0.0";
    let estimate_at = |state: &str, extra: &[&str]| {
        let mut args = vec!["estimate", "--model", MODEL, "--property", NAV, "--state", state];
        args.extend_from_slice(extra);
        args.push("--json");
        json(&vigil(&args))
    };
    let v = estimate_at(state, &["--samples", "100"]);
    assert_eq!(v["active_properties"], 1, "{v}");
    assert_eq!(v["properties"][0]["property"], "p_forward");
    assert_eq!(v["properties"][0]["active"], true, "{v}");
    assert_eq!(v["state"][5], 0.05);
    // Just above the edge: outside.
    let above = "1,1,1,1,1,0.0500001,1,1,1,1,1,0.5,0.0";
    let v = estimate_at(above, &[]);
    assert_eq!(v["active_properties"], 0, "{v}");
}

#[test]
fn a_disjunct_without_output_constraints_is_sat_with_a_counterexample() {
    // Mixed: the box X_0 ≤ 0.5 has no output constraint (trivially unsafe).
    let mixed = format!(
        "{}{}(assert (>= X_0 0))\n(assert (<= X_0 1))\n(assert (or (<= X_0 0.5) (>= Y_0 Y_1)))\n",
        nav_vnnlib_header(),
        unit_box(1)
    );
    // No `Y` assertion at all.
    let none = format!("{}{}", nav_vnnlib_header(), unit_box(0));
    for (name, text) in [("mixed.vnnlib", mixed), ("none.vnnlib", none)] {
        let prop = write(name, &text);
        let result = temp_path("hardening", &format!("{name}.result"));
        let out = vigil(&[
            "verify",
            "--model",
            ONNX,
            "--property",
            &prop,
            "--timeout",
            "10",
            "--json",
            "--vnncomp-result",
            result.to_str().unwrap(),
        ]);
        let v = json(&out);
        assert_eq!(v["verdict"], "sat", "{v}");
        let x = v["counterexample"]["inputs"].as_array().unwrap();
        assert_eq!(x.len(), 13);
        let text = std::fs::read_to_string(&result).unwrap();
        assert!(text.starts_with("sat\n((X_0 "), "{text}");
        if name == "none.vnnlib" {
            let e = json(&vigil(&["estimate", "--model", ONNX, "--property", &prop, "--json"]));
            assert_eq!(e["violation"], 1.0, "{e}");
        }
    }
}

#[test]
fn one_vnnlib_instance_honours_its_timeout_over_all_boxes() {
    // 10^4 input boxes in one file and a budget of 1 s.
    let mut text = nav_vnnlib_header();
    text.push_str("(assert (or\n");
    for i in 0..10_000 {
        let a = i as f64 / 10_000.0;
        let _ = writeln!(text, "  (and (>= X_0 {a}) (<= X_0 {}))", a + 1e-4);
    }
    text.push_str("))\n");
    text.push_str(&unit_box(1));
    text.push_str("(assert (>= Y_4 Y_0))\n");
    let prop = write("many.vnnlib", &text);
    let result = temp_path("hardening", "many.result");
    let start = Instant::now();
    let out = vigil(&[
        "verify",
        "--model",
        ONNX,
        "--property",
        &prop,
        "--timeout",
        "1",
        "--vnncomp-result",
        result.to_str().unwrap(),
    ]);
    let seconds = start.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // Loading, checking and printing included; it was 9–10 s before the budget was shared.
    assert!(seconds < 6.0, "verify --timeout 1 took {seconds} s");
    let first = std::fs::read_to_string(&result).unwrap();
    assert!(["sat", "unsat", "timeout"].contains(&first.lines().next().unwrap()), "{first}");
}

#[test]
fn an_unwritable_stderr_still_exits_2() {
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["estimate", "--model", "missing.safetensors", "--property", NAV])
        .current_dir(common::repo())
        .stderr(Stdio::from(full))
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert_eq!(status.code(), Some(2));
    let full = std::fs::OpenOptions::new().write(true).open("/dev/full").unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(["estimate", "--no-such-flag"])
        .stderr(Stdio::from(full))
        .status()
        .unwrap();
    assert_eq!(status.code(), Some(2));
}

#[test]
fn what_can_be_asked_is_capped() {
    let start = Instant::now();
    for cmd in ["estimate", "check"] {
        run_fails(
            &[cmd, "--model", MODEL, "--property", NAV, "--samples", "18446744073709551615"],
            &["--samples: the sample count must be at most 1000000000"],
        );
    }
    run_fails(
        &[
            "verify",
            "--model",
            ONNX,
            "--property",
            NAV,
            "--confidence",
            "0.9",
            "--samples",
            "18446744073709551615",
        ],
        &["at most 1000000000"],
    );
    assert!(start.elapsed().as_secs_f64() < 30.0);
    // Not "invalid property": these are arguments.
    let e = run_fails(
        &["estimate", "--model", MODEL, "--property", NAV, "--samples", "0"],
        &["--samples"],
    );
    assert!(!e.contains("invalid property"), "{e}");
    let e = run_fails(
        &["estimate", "--model", MODEL, "--property", NAV, "--state", "1,2"],
        &["--state has 2 values but the network has 13 inputs"],
    );
    assert!(!e.contains("invalid property"), "{e}");
}

#[test]
fn messages_are_one_bounded_line() {
    // One argument may be at most 128 KiB (Linux); a file holds the 1 MB literal.
    let arg = format!("1,{}x", "9".repeat(100_000));
    let out = vigil(&["estimate", "--model", MODEL, "--property", NAV, "--state", &arg]);
    assert_eq!(out.status.code(), Some(2));
    assert!(out.stderr.len() < 4096, "{} bytes of stderr", out.stderr.len());
    let huge = "9".repeat(1 << 20);
    let bad = write("bad.vnnlib", &format!("{}(assert (>= X_0 {huge}x))\n", nav_vnnlib_header()));
    let e = run_fails(
        &["estimate", "--model", MODEL, "--property", &bad],
        &["not a valid finite number"],
    );
    assert!(e.len() < 1000, "{e}");
    // A BOM is fine in both formats.
    let bom = write(
        "bom.toml",
        &format!("\u{feff}{}", std::fs::read_to_string(common::repo().join(NAV)).unwrap()),
    );
    assert!(vigil(&["estimate", "--model", MODEL, "--property", &bom, "--samples", "10"])
        .status
        .success());
}

#[test]
fn names_are_printed_escaped() {
    let prop = write(
        "evil.toml",
        "[[property]]\nname = \"p\\n\\u001b[2Jgotcha\"\ninputs = 13\noutputs = 6\n\
         input.default = [0.0, 1.0]\nunsafe.argmax = 4\n",
    );
    for args in [
        vec!["estimate", "--model", MODEL, "--property", &prop, "--samples", "10"],
        vec!["verify", "--model", ONNX, "--property", &prop, "--timeout", "1"],
        vec!["check", "--model", MODEL, "--property", &prop, "--timeout", "1", "--samples", "10"],
    ] {
        let out = vigil(&args);
        assert!(out.status.success(), "{args:?}: {}", String::from_utf8_lossy(&out.stderr));
        let text = String::from_utf8(out.stdout).unwrap();
        assert!(!text.contains('\u{1b}'), "{args:?}: {text}");
        assert!(text.contains("p\\n\\u{1b}[2Jgotcha"), "{args:?}: {text}");
    }
}

#[test]
fn the_same_input_twice_is_refused() {
    let prop = write(
        "twice.toml",
        "[[property]]\nname = \"p\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\n\
         input.bounds = { 1 = [0.0, 0.5], \"01\" = [0.5, 1.0] }\nunsafe.argmax = 4\n",
    );
    run_fails(&["estimate", "--model", MODEL, "--property", &prop], &["lists input 1 twice"]);
}

#[cfg(unix)]
#[test]
fn vnncomp_results_go_into_special_files_without_replacing_them() {
    use std::os::unix::fs::{symlink, FileTypeExt};
    let prop = write(
        "small.vnnlib",
        &format!("{}{}(assert (>= Y_4 Y_0))\n", nav_vnnlib_header(), unit_box(0)),
    );
    let verify_into = |result: &str| {
        vigil(&[
            "verify",
            "--model",
            ONNX,
            "--property",
            &prop,
            "--timeout",
            "2",
            "--vnncomp-result",
            result,
        ])
    };
    // /dev/stdout: the result is written into the captured stdout; the link stays.
    let out = verify_into("/dev/stdout");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(["sat\n", "unsat\n", "timeout\n"].iter().any(|v| stdout.starts_with(v)), "{stdout}");
    assert!(std::fs::symlink_metadata("/dev/stdout").unwrap().file_type().is_symlink());
    // A symlink to a file: written through.
    let target = temp_path("hardening", "target.txt");
    std::fs::write(&target, "old").unwrap();
    let link = temp_path("hardening", "link.txt");
    let _ = std::fs::remove_file(&link);
    symlink(&target, &link).unwrap();
    assert!(verify_into(link.to_str().unwrap()).status.success());
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_ne!(std::fs::read_to_string(&target).unwrap(), "old");
    // A FIFO with a reader.
    let fifo = temp_path("hardening", "result.fifo");
    let _ = std::fs::remove_file(&fifo);
    if Command::new("mkfifo").arg(&fifo).status().is_ok_and(|s| s.success()) {
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        assert!(verify_into(fifo.to_str().unwrap()).status.success());
        let got = reader.join().unwrap();
        assert!(got.ends_with('\n') && !got.is_empty(), "{got}");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    }
}

/// Every file vigil reads is read with a limit fixed before reading: a path that is a link to
/// an endless device is refused after the limit of its kind (it used to be read until the
/// kernel killed the process), for a configuration, a task, a model and a property.
#[test]
fn a_link_to_an_endless_device_is_refused_at_its_formats_limit() {
    let link = |name: &str| {
        let path = temp_path("endless", name);
        let _ = std::fs::remove_file(&path);
        std::os::unix::fs::symlink("/dev/zero", &path).unwrap();
        path.display().to_string()
    };
    let (config, task, onnx, model, property) = (
        link("config.toml"),
        link("task.toml"),
        link("model.onnx"),
        link("model.safetensors"),
        link("property.vnnlib"),
    );
    let nav = "examples/properties/nav.toml";
    let policy = "examples/nav-policy.onnx";
    for args in [
        vec!["train", "--config", &config],
        vec!["rollout", "--env", &task, "--episodes", "1"],
        vec!["estimate", "--model", &onnx, "--property", nav],
        vec!["estimate", "--model", &model, "--property", nav],
        vec!["estimate", "--model", policy, "--property", &property],
        vec!["verify", "--model", policy, "--property", &property, "--timeout", "1"],
    ] {
        let out = vigil(&args);
        assert_fails(&args, &out, &["larger than", "bytes, the limit for this kind of file"]);
    }
}

/// `--timeout` is the whole run's budget with `--confidence` too: the hybrid interval's
/// sampling comes out of it (it used to run after the budget, 14 s for --timeout 10). The
/// verifier's own clock (`seconds`, sampling included) is checked, with a small allowance for
/// the last batch of samples.
#[test]
fn the_hybrid_sampling_stays_within_the_timeout() {
    let out = vigil(&[
        "verify",
        "--model",
        "examples/nav-policy.safetensors",
        "--property",
        "data/nav/p_forward.vnnlib",
        "--confidence",
        "0.99",
        "--timeout",
        "2",
        "--json",
    ]);
    let report = json(&out);
    let seconds = report["seconds"].as_f64().unwrap();
    assert!(seconds <= 2.0 * 1.1 + 0.25, "verify --timeout 2 --confidence 0.99: {seconds} s");
    let hybrid = &report["probabilistic"];
    assert!(hybrid["lower"].as_f64().unwrap() <= hybrid["upper"].as_f64().unwrap(), "{report}");
}
