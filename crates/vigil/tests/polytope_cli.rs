//! Properties with linear input constraints through the command line: the example
//! "obstacle closer on the left than on the right ⇒ do not turn left" in both formats.

mod common;

use common::{assert_fails, json, temp_path, vigil};

const MODEL: &str = "examples/nav-policy.safetensors";
const TOML: &str = "examples/properties/closer_left.toml";
const VNNLIB: &str = "examples/properties/closer_left.vnnlib";

#[test]
fn inspect_lists_the_constraints() {
    let out = vigil(&["inspect", "--model", MODEL, "--property", TOML]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("subject to x3 - x7 <= -0.1"), "{text}");
    let j = json(&vigil(&["inspect", "--model", MODEL, "--property", VNNLIB, "--json"]));
    let c = &j["properties"][0]["constraints"][0];
    assert_eq!(c["coeffs"]["3"], 1.0);
    assert_eq!(c["coeffs"]["7"], -1.0);
    assert_eq!(c["rhs"], -0.1);
}

#[test]
fn both_formats_give_the_same_estimate_and_the_state_must_satisfy_the_constraint() {
    let est = |file: &str, state: Option<&str>| {
        let mut args = vec!["estimate", "--model", MODEL, "--property", file, "--samples", "5000"];
        args.extend(["--seed", "3", "--json"]);
        if let Some(s) = state {
            args.extend(["--state", s]);
        }
        json(&vigil(&args))
    };
    let (a, b) = (est(TOML, None), est(VNNLIB, None));
    assert_eq!(a["violations"], b["violations"]);
    assert!(a["violations"].as_u64().unwrap() > 0);
    // x3 = 0.1, x7 = 0.5: inside; x7 = 0.15: in the box but x3 − x7 > −0.1.
    let inside = est(TOML, Some("1,1,1,0.1,1,1,1,0.5,1,1,1,0.5,0"));
    assert_eq!(inside["samples"], 5000);
    let outside = est(TOML, Some("1,1,1,0.1,1,1,1,0.15,1,1,1,0.5,0"));
    assert_eq!(outside["samples"], 0);
}

#[test]
fn check_and_verify_report_a_counterexample_inside_the_polytope() {
    let j = json(&vigil(&[
        "verify",
        "--model",
        MODEL,
        "--property",
        TOML,
        "--timeout",
        "2",
        "--gap",
        "1",
        "--json",
    ]));
    let r = if j["reports"].is_array() { j["reports"][0].clone() } else { j.clone() };
    assert_eq!(r["verdict"], "sat", "{r}");
    let x: Vec<f64> = r["counterexample"]["inputs"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert!(x[3] <= 0.3 && x[3] - x[7] <= -0.1, "{x:?}");
    let out = vigil(&["check", "--model", MODEL, "--property", VNNLIB, "--timeout", "1"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8(out.stdout).unwrap().contains("closer_left"));
}

#[test]
fn out_of_scope_vnnlib_fails_naming_line_and_column() {
    let path = temp_path("polytope", "nonlinear.vnnlib");
    let mut text = String::new();
    for i in 0..13 {
        text.push_str(&format!("(declare-fun X_{i} () Real)\n"));
    }
    text.push_str("(declare-fun Y_0 () Real)\n(assert (<= (* X_0 X_1) 0.5))\n");
    std::fs::write(&path, text).unwrap();
    let p = path.to_str().unwrap();
    let args = ["estimate", "--model", MODEL, "--property", p];
    assert_fails(&args, &vigil(&args), &["nonlinear.vnnlib:15:14", "constant factors"]);
}

/// An empty polytope has one meaning everywhere: a property over nothing, refused by every
/// whole-box command (verify used to call it unsat with bounds [0, 0]).
#[test]
fn an_empty_polytope_is_refused_by_estimate_verify_and_check() {
    let text = std::fs::read_to_string(common::repo().join(TOML)).unwrap().replace(
        "input.constraints = [{ coeffs = { 3 = 1.0, 7 = -1.0 }, rhs = -0.1 }]",
        "input.constraints = [{ coeffs = { 3 = 1.0, 7 = -1.0 }, rhs = -1.5 }]",
    );
    assert!(text.contains("rhs = -1.5"));
    let path = temp_path("polytope", "empty.toml");
    std::fs::write(&path, text).unwrap();
    let p = path.to_str().unwrap();
    for command in ["estimate", "verify", "check"] {
        let args = [command, "--model", MODEL, "--property", p];
        assert_fails(&args, &vigil(&args), &["polytope is empty"]);
    }
}

/// A polytope too thin to sample exactly — a slab 10⁻⁴ wide across the 11 ray inputs, cut by
/// 5,000 constraints — is refused by its pilot, after at most 2¹⁶ draws, with the whole box and
/// with a state inside it (each used to sample for a minute or more before giving up).
#[test]
fn a_thin_polytope_is_refused_after_a_bounded_number_of_draws() {
    let rays =
        |sign: f64| (0..11).map(|i| format!("{i} = {sign:.1}")).collect::<Vec<_>>().join(", ");
    let mut rows = vec![
        format!("{{ coeffs = {{ {} }}, rhs = 5.5001 }}", rays(1.0)),
        format!("{{ coeffs = {{ {} }}, rhs = -5.5 }}", rays(-1.0)),
    ];
    // Loose constraints on three inputs each, true over most of the box: what makes every
    // draw and the cover's classification cost.
    let mut seed = 1u64;
    let mut next = || {
        seed = vigil_nn::rng::split_mix64(seed);
        (seed >> 11) as f64 / (1u64 << 53) as f64
    };
    while rows.len() < 5000 {
        let (i, j) = ((next() * 13.0) as usize % 13, (next() * 13.0) as usize % 13);
        if i == j {
            continue;
        }
        let (a, b) = (2.0 * next() - 1.0, 2.0 * next() - 1.0);
        let rhs = 0.9 * (a.abs() + b.abs());
        rows.push(format!("{{ coeffs = {{ {i} = {a:?}, {j} = {b:?} }}, rhs = {rhs:?} }}"));
    }
    let text = format!(
        "[[property]]\nname = \"slab\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\n\
         input.bounds = {{ 11 = [-1.0, 1.0], 12 = [-1.0, 1.0] }}\ninput.constraints = [\n{}\n]\n\
         unsafe.argmax = 4\n",
        rows.join(",\n")
    );
    let path = temp_path("polytope", "thin.toml");
    std::fs::write(&path, text).unwrap();
    let p = path.to_str().unwrap();
    let state = "0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0.5,0,0";
    let whole = ["estimate", "--model", MODEL, "--property", p];
    let at_state = ["estimate", "--model", MODEL, "--property", p, "--state", state];
    for args in [&whole[..], &at_state[..]] {
        assert_fails(args, &vigil(args), &["property `slab`", "too thin to sample", "of 65536"]);
    }
}
