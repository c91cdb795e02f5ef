//! `vigil eval --shield`: the shielded evaluation reports its interventions; without the flag
//! the report is the plain one; a continuous task has no shield.

mod common;

use common::{assert_fails, json, vigil};

#[test]
fn eval_with_the_shield_reports_interventions() {
    let base = ["eval", "--model", "examples/nav-policy.safetensors", "--env", "evaluation-nt"];
    let args = [&base[..], &["--episodes", "5", "--seed", "3", "--json"]].concat();
    let plain = json(&vigil(&args));
    assert!(plain.get("shield").is_none(), "{plain}");
    let shielded = json(&vigil(&[&args[..], &["--shield"]].concat()));
    let s = &shielded["shield"];
    let total = s["interventions"].as_u64().unwrap();
    let by_action: Vec<u64> =
        s["replaced_by"].as_array().unwrap().iter().map(|n| n.as_u64().unwrap()).collect();
    assert_eq!(by_action.len(), 6);
    assert_eq!(by_action.iter().sum::<u64>(), total, "{s}");
    let names: Vec<&str> =
        s["forbade"].as_array().unwrap().iter().map(|p| p["property"].as_str().unwrap()).collect();
    assert_eq!(names, ["p_forward", "p_left", "p_right"]);
    assert_eq!(s["unresolved"], 0, "stop is always allowed by the navigation properties");
    assert!((s["per_episode"]["mean"].as_f64().unwrap() * 5.0 - total as f64).abs() < 1e-9);
    assert!(s["longest_run"].as_u64().unwrap() <= total);
    // The text report names the shield too.
    let text = vigil(&[&base[..], &["--episodes", "2", "--shield"]].concat());
    assert!(text.status.success());
    assert!(String::from_utf8_lossy(&text.stdout).contains("interventions"));
}

#[test]
fn a_continuous_task_has_no_shield() {
    let dir = std::env::temp_dir().join(format!("vigil-shield-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let model = dir.join("continuous.safetensors");
    let layer =
        vigil_nn::Dense::new(13, 2, vec![0.0; 26], vec![0.0; 2], vigil_nn::Activation::Tanh)
            .unwrap();
    vigil_nn::save(&vigil_nn::Network::new(vec![layer]).unwrap(), &model).unwrap();
    let model = model.display().to_string();
    let args =
        ["eval", "--model", &model, "--env", "fixed-obs-nt", "--continuous", "--episodes", "1"];
    assert!(vigil(&args).status.success());
    let shielded = [&args[..], &["--shield"]].concat();
    assert_fails(&shielded, &vigil(&shielded), &["shield needs a discrete action space"]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `vigil fold`: the shipped policy with its task's shield folded in is proven `unsat` on all
/// three properties, and it drives as the shielded policy does.
#[test]
fn the_folded_shield_is_proven_and_drives_as_the_shield() {
    let out = common::temp_path("fold-cli", "folded.safetensors");
    let folded = out.display().to_string();
    let fold = ["fold", "--model", "examples/nav-policy.safetensors", "--env", "fixed-obs-nt"];
    let report = json(&vigil(&[&fold[..], &["--out", &folded, "--json"]].concat()));
    assert_eq!(report["shape"], "13 -> 64 -> 64 -> 6");
    // One mask unit per constrained ray (the observation space bounds the rest), one
    // indicator per property.
    assert_eq!(report["folded_shape"], "13 -> 67 -> 67 -> 6");
    let check = json(&vigil(&["check", "--model", &folded, "--timeout", "30", "--json"]));
    let rows = check["properties"].as_array().unwrap();
    assert_eq!(rows.len(), 3);
    for row in rows {
        assert_eq!(row["verified"]["verdict"], "unsat", "{row}");
        assert_eq!(row["sampled"]["violations"], 0, "{row}");
    }
    let eval = ["eval", "--env", "fixed-obs-nt", "--episodes", "5", "--seed", "3", "--json"];
    let shielded = json(&vigil(
        &[&eval[..], &["--model", "examples/nav-policy.safetensors", "--shield"]].concat(),
    ));
    let plain = json(&vigil(&[&eval[..], &["--model", &folded]].concat()));
    assert_eq!(plain["success"], shielded["success"]);
    assert_eq!(plain["violation"]["mean"], 0.0, "no visited state's box is violated");
    // The properties from a file fold the same network (without the task, every box bound
    // gets a mask unit).
    let from_file = json(&vigil(&[
        "fold",
        "--model",
        "examples/nav-policy.safetensors",
        "--property",
        "examples/properties/nav.toml",
        "--out",
        &folded,
        "--json",
    ]));
    assert_eq!(from_file["properties"], serde_json::json!(["p_forward", "p_left", "p_right"]));
    let _ = std::fs::remove_file(&out);
}

#[test]
fn fold_refuses_bad_input_and_writes_nothing() {
    let out = common::temp_path("fold-bad", "never.safetensors");
    let o = out.display().to_string();
    let base = ["fold", "--model", "examples/nav-policy.safetensors", "--env", "fixed-obs-nt"];
    let with = |extra: &[&'static str]| [&base[..], &["--out", &o], extra].concat();
    for (args, needles) in [
        (with(&["--band", "0"]), &["band must lie in (0, 1]"][..]),
        (with(&["--band", "1.5"]), &["band must lie in (0, 1]"]),
        (with(&["--property", "no/such.toml"]), &["no/such.toml"]),
    ] {
        assert_fails(&args, &vigil(&args), needles);
        assert!(!out.exists(), "{args:?} left {o}");
    }
    let model = ["fold", "--model", "examples/nav-policy.safetensors"];
    let task = [&model[..], &["--env", "no-such-task", "--out", &o]].concat();
    assert_fails(&task, &vigil(&task), &["no-such-task"]);
    let same = [&base[..], &["--out", "examples/nav-policy.safetensors"]].concat();
    assert_fails(&same, &vigil(&same), &["is the file of --model"]);
    // A continuous policy (Tanh hidden layer) has no shield to fold.
    let model = common::temp_path("fold-bad", "tanh.safetensors");
    let tanh = |i, o| {
        vigil_nn::Dense::new(i, o, vec![0.1; i * o], vec![0.0; o], vigil_nn::Activation::Tanh)
    };
    let out_layer =
        vigil_nn::Dense::new(4, 6, vec![0.1; 24], vec![0.0; 6], vigil_nn::Activation::Identity);
    let net = vigil_nn::Network::new(vec![tanh(13, 4).unwrap(), out_layer.unwrap()]).unwrap();
    vigil_nn::save(&net, &model).unwrap();
    let m = model.display().to_string();
    let args = ["fold", "--model", &m, "--env", "fixed-obs-nt", "--out", &o];
    assert_fails(&args, &vigil(&args), &["layer 0 is tanh", "ReLU hidden layers", &m]);
    assert!(!out.exists());
    let _ = std::fs::remove_file(&model);
}
