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
