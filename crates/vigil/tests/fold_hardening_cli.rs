//! Hostile input to `vigil fold` and the outputs that could overwrite an input: each ends in
//! exit code 2 and one line on stderr, writes nothing and leaves the input files as they were
//! — or, where the input is legitimate, does what it says (a warning where the fold cannot
//! make a property hold).

mod common;

use common::{assert_fails, json, temp_path, vigil};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const MODEL: &str = "examples/nav-policy.safetensors";

/// A fresh directory of this test's own, holding a copy of the shipped policy.
fn dir_with_model(tag: &str) -> (PathBuf, PathBuf) {
    let dir = temp_path("fold-hardening", tag);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("m.safetensors");
    std::fs::copy(common::repo().join(MODEL), &model).unwrap();
    (dir, model)
}

/// The names in `dir`, sorted: what a refused command must not have added to.
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    names
}

/// Exit 2 with one line naming every needle.
fn fails_on_one_line(args: &[&str], out: &Output, needles: &[&str]) {
    assert_fails(args, out, needles);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(stderr.trim_end().lines().count(), 1, "one line: {stderr}");
}

/// `vigil args…` under an address-space limit of 4 GB (`ulimit -v 4000000`), from the
/// repository root.
fn vigil_limited(args: &[&str]) -> Output {
    Command::new("sh")
        .arg("-c")
        .arg("ulimit -v 4000000 && exec \"$0\" \"$@\"")
        .arg(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .current_dir(common::repo())
        .output()
        .unwrap()
}

/// `n` box properties over the navigation policy's 13 inputs, each forbidding `forward` in a
/// different small box.
fn many_properties(n: usize) -> String {
    let mut s = String::new();
    for k in 0..n {
        let lo = (k % 1000) as f64 / 1000.0;
        let _ = writeln!(
            s,
            "[[property]]\nname = \"p{k}\"\ninputs = 13\noutputs = 6\ninput.default = [0.0, 1.0]\n\
             input.bounds = {{ 5 = [{lo}, {}], 11 = [-1.0, 1.0], 12 = [-1.0, 1.0] }}\n\
             unsafe.argmax = 4\n",
            lo + 0.001
        );
    }
    s
}

#[test]
fn fold_refuses_an_output_that_is_the_model_under_another_name() {
    let (dir, model) = dir_with_model("same-file");
    let before = std::fs::read(&model).unwrap();
    let sub = dir.join("sub");
    std::fs::create_dir_all(&sub).unwrap();
    let respelt = sub.join("..").join("m.safetensors");
    let link = dir.join("link.safetensors");
    std::os::unix::fs::symlink(&model, &link).unwrap();
    let hard = dir.join("hard.safetensors");
    std::fs::hard_link(&model, &hard).unwrap();
    let names = listing(&dir);
    let m = model.to_str().unwrap();
    for out in [&respelt, &link, &hard] {
        let o = out.to_str().unwrap();
        let args = ["fold", "--model", m, "--env", "fixed-obs-nt", "--out", o];
        fails_on_one_line(&args, &vigil(&args), &["--out", "is the file of --model", o]);
        assert_eq!(std::fs::read(&model).unwrap(), before, "the model is unchanged");
        assert_eq!(listing(&dir), names, "nothing written");
        assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    }
    // Through the property file too: the folded network never replaces it.
    let props = dir.join("nav.toml");
    std::fs::copy(common::repo().join("examples/properties/nav.toml"), &props).unwrap();
    let text = std::fs::read(&props).unwrap();
    let (p, o) = (props.to_str().unwrap(), sub.join("../nav.toml"));
    let args = ["fold", "--model", m, "--property", p, "--out", o.to_str().unwrap()];
    fails_on_one_line(&args, &vigil(&args), &["is the file of --property"]);
    assert_eq!(std::fs::read(&props).unwrap(), text);
}

#[test]
fn verify_refuses_a_result_file_that_is_one_of_its_inputs() {
    let (dir, model) = dir_with_model("vnncomp-result");
    let before = std::fs::read(&model).unwrap();
    let link = dir.join("result.txt");
    std::os::unix::fs::symlink(&model, &link).unwrap();
    let m = model.to_str().unwrap();
    let args = [
        "verify",
        "--model",
        m,
        "--property",
        "examples/properties/p_forward.vnnlib",
        "--timeout",
        "1",
        "--vnncomp-result",
        link.to_str().unwrap(),
    ];
    fails_on_one_line(&args, &vigil(&args), &["--vnncomp-result", "is the file of --model"]);
    assert_eq!(std::fs::read(&model).unwrap(), before);
}

/// 50,000 properties would fold into a network of billions of parameters: refused before
/// anything is allocated, under a 4 GB address space; 2,000 over the task's observation space
/// fold and are written.
#[test]
fn fold_refuses_a_network_too_large_to_hold_and_folds_a_large_one() {
    let (dir, model) = dir_with_model("size");
    let m = model.to_str().unwrap();
    let huge = dir.join("huge.toml");
    std::fs::write(&huge, many_properties(50_000)).unwrap();
    let out = dir.join("folded.safetensors");
    let args = [
        "fold",
        "--model",
        m,
        "--property",
        huge.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    let result = vigil_limited(&args);
    fails_on_one_line(
        &args,
        &result,
        &["50000 properties", "parameters", "more than a model file may hold (67108864)"],
    );
    assert!(!out.exists());
    let large = dir.join("large.toml");
    std::fs::write(&large, many_properties(2_000)).unwrap();
    // With the task's observation space, a property's unconstrained bounds need no mask.
    let o = out.to_str().unwrap();
    let args =
        [&args[..4], &[large.to_str().unwrap(), "--env", "fixed-obs-nt", "--out", o]].concat();
    let report = vigil_limited(&[&args[..], &["--json"]].concat());
    assert!(report.status.success(), "{}", String::from_utf8_lossy(&report.stderr));
    assert!(out.exists());
    let folded = vigil_nn::load(&out).unwrap();
    assert_eq!(folded.inputs(), 13);
    assert_eq!(folded.outputs(), 6);
}

#[test]
fn a_band_too_narrow_for_f32_is_blamed_not_the_model() {
    let out = temp_path("fold-hardening", "narrow.safetensors");
    for band in ["1e-300", "1e-40"] {
        let o = out.to_str().unwrap();
        let args = ["fold", "--model", MODEL, "--env", "fixed-obs-nt", "--band", band, "--out", o];
        let result = vigil(&args);
        fails_on_one_line(&args, &result, &[&format!("the band {band} is too narrow"), "f32"]);
        assert!(!String::from_utf8_lossy(&result.stderr).contains("is inf"));
        assert!(!out.exists());
    }
}

/// A property that forbids every action cannot hold under any shield: the fold says so, as
/// it does for two overlapping properties that forbid every action between them.
#[test]
fn fold_warns_of_properties_it_cannot_make_hold() {
    let dir = temp_path("fold-hardening", "conflicts");
    std::fs::create_dir_all(&dir).unwrap();
    let props = dir.join("conflicts.toml");
    let property = |name: &str, ray: usize, forbid: &str| {
        format!(
            "[[property]]\nname = \"{name}\"\ninputs = 13\noutputs = 6\n\
             input.default = [0.0, 1.0]\ninput.bounds = {{ {ray} = [0.0, 0.05], 11 = [-1.0, 1.0], \
             12 = [-1.0, 1.0] }}\nunsafe.argmax_in = {forbid}\n"
        )
    };
    let text = [
        property("all", 5, "[0, 1, 2, 3, 4, 5]"),
        property("turns", 3, "[0, 1, 2, 3]"),
        property("straight", 7, "[4, 5]"),
        property("left", 9, "[0, 1]"),
    ]
    .join("\n");
    std::fs::write(&props, text).unwrap();
    let out = dir.join("folded.safetensors");
    let args = [
        "fold",
        "--model",
        MODEL,
        "--property",
        props.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--json",
    ];
    let result = vigil(&args);
    let report = json(&result);
    assert_eq!(report["conflicts"], serde_json::json!([["all"], ["turns", "straight"]]));
    let stderr = String::from_utf8_lossy(&result.stderr);
    assert!(stderr.contains("warning: `all` forbids every action"), "{stderr}");
    assert!(stderr.contains("`turns` and `straight` forbid every action between them"));
    assert_eq!(stderr.lines().count(), 2, "{stderr}");
    // Where the fold said it could, the verifier proves it: `left` alone holds.
    let check = ["check", "--model", out.to_str().unwrap(), "--property"];
    let verdicts = json(&vigil(
        &[&check[..], &[props.to_str().unwrap(), "--timeout", "20", "--gap", "1", "--json"]]
            .concat(),
    ));
    let rows = verdicts["properties"].as_array().unwrap();
    let verdict =
        |n: &str| rows.iter().find(|r| r["property"] == n).unwrap()["verified"]["verdict"].clone();
    assert_eq!(verdict("all"), "sat");
    assert_eq!(verdict("left"), "unsat");
}

#[test]
fn inspect_prints_a_negated_zero_bound_as_zero() {
    let dir = temp_path("fold-hardening", "negzero");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("negzero.vnnlib");
    let mut s = String::new();
    for i in 0..13 {
        let _ = writeln!(s, "(declare-const X_{i} Real)");
    }
    for j in 0..6 {
        let _ = writeln!(s, "(declare-const Y_{j} Real)");
    }
    s.push_str("(assert (>= X_0 -0))\n(assert (<= X_0 1))\n");
    for i in 1..13 {
        let _ = writeln!(s, "(assert (>= X_{i} 0))\n(assert (<= X_{i} 1))");
    }
    s.push_str("(assert (<= Y_0 Y_4))\n");
    std::fs::write(&path, s).unwrap();
    let p = path.to_str().unwrap();
    let text = vigil(&["inspect", "--model", MODEL, "--property", p]);
    assert!(text.status.success(), "{}", String::from_utf8_lossy(&text.stderr));
    let stdout = String::from_utf8_lossy(&text.stdout);
    assert!(stdout.contains("x0 in [0, 1]") && !stdout.contains("-0"), "{stdout}");
    let v = json(&vigil(&["inspect", "--model", MODEL, "--property", p, "--json"]));
    let lo = v["properties"][0]["lo"][0].as_f64().unwrap();
    assert!(lo == 0.0 && lo.is_sign_positive(), "{v}");
}

#[test]
fn a_dqn_config_with_a_ppo_section_names_its_own_algorithm() {
    let base = std::fs::read_to_string(
        common::repo().join("configs/fixed-obs-t/duel-ddqn-violation.toml"),
    )
    .unwrap();
    let path = temp_path("fold-hardening", "dqn-shielded.toml");
    std::fs::write(&path, format!("{base}\n[ppo]\nshielded = true\n")).unwrap();
    let out = temp_path("fold-hardening", "dqn-shielded-run");
    let args = [
        "train",
        "--config",
        path.to_str().unwrap(),
        "--seed",
        "0",
        "--out",
        out.to_str().unwrap(),
    ];
    let result = vigil(&args);
    fails_on_one_line(
        &args,
        &result,
        &["section [ppo] is not used by algorithm `DuelDDQN_violation`"],
    );
    assert!(!String::from_utf8_lossy(&result.stderr).contains("_shielded"));
    assert!(!out.exists());
}
