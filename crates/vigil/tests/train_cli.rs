//! `vigil train` and `vigil eval`: a short run end to end, and one clear line with exit code 2
//! (nothing written) for every kind of bad input.

mod common;

use common::{assert_fails, json, temp_path, vigil};
use std::path::Path;

fn write(path: &Path, text: &str) -> String {
    std::fs::write(path, text).unwrap();
    path.display().to_string()
}

const SHORT: &str = "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 8192\nenvs = 4\n\
                     [penalty]\nkind = \"violation\"\n[eval]\nepisodes = 2\n";

#[test]
fn train_then_eval_a_run_and_its_model() {
    let config = write(&temp_path("train", "short.toml"), SHORT);
    let out_dir = temp_path("train", "run");
    let _ = std::fs::remove_dir_all(&out_dir);
    let run = out_dir.display().to_string();
    let summary =
        json(&vigil(&["train", "--config", &config, "--out", &run, "--seed", "5", "--json"]));
    assert_eq!(summary["env_steps"], 8192);
    assert!(summary["eval"]["success"]["mean"].is_number());
    let saved = std::fs::read_to_string(out_dir.join("config.toml")).unwrap();
    assert!(saved.contains("seed = 5"), "the override is saved with the run: {saved}");
    let by_run = json(&vigil(&["eval", "--run", &run, "--episodes", "3", "--seed", "9", "--json"]));
    let model = out_dir.join("final.onnx").display().to_string();
    let by_model = json(&vigil(&[
        "eval",
        "--model",
        &model,
        "--env",
        "fixed-obs-nt",
        "--episodes",
        "3",
        "--seed",
        "9",
        "--json",
    ]));
    for key in ["success", "cost", "violation"] {
        assert!(by_run[key]["mean"].is_number() && by_run[key]["std"].is_number(), "{key}");
        assert_eq!(by_run[key], by_model[key], "{key}: the ONNX file is the same policy");
    }
    assert_eq!(by_run["inside"].as_array().unwrap().len(), 3);
    // A run directory is never overwritten.
    let args = ["train", "--config", &config, "--out", &run];
    assert_fails(&args, &vigil(&args), &["already holds a run"]);
    // --out naming a regular file says so (not "File exists"), and leaves it alone.
    let file = format!("{run}/config.toml");
    let before = std::fs::read(&file).unwrap();
    let args = ["train", "--config", &config, "--out", &file];
    assert_fails(&args, &vigil(&args), &["is a file, not a directory"]);
    assert_eq!(std::fs::read(&file).unwrap(), before);
}

#[test]
fn bad_input_is_one_clear_line_and_writes_nothing() {
    let dir = temp_path("train-bad", "x");
    let cases: &[(&str, &[&str])] = &[
        ("algorithm = \"sac\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n", &["sac", "ppo"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\nsteps_per_epoch = 3\n", &["steps_per_epoch"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = \"many\"\n", &["steps", "line 3"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 0\n", &["steps"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = -5\n", &["steps"]),
        ("algorithm = \"ppo\"\nenv = \"no-such-task\"\nsteps = 10\n", &["no-such-task", "fixed-obs-nt"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[ppo]\nclip = -1.0\n", &["ppo.clip"]),
        ("algorithm = \"duel-ddqn\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[ppo]\n", &["[ppo]"]),
        ("algorithm = \"lppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[penalty]\nkind = \"cost\"\n", &["lppo"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[property_loss]\nweight = -1.0\n", &["property_loss.weight", "-1"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[property_loss]\nkappa = -0.5\n", &["property_loss.kappa", "-0.5"]),
        ("algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 10\n[property_loss]\nmode = \"certified\"\nsub_boxes = 0\n", &["property_loss.sub_boxes"]),
    ];
    for (i, (text, needles)) in cases.iter().enumerate() {
        let config = write(&dir.with_file_name(format!("bad{i}.toml")), text);
        let out = dir.with_file_name(format!("out{i}"));
        let _ = std::fs::remove_dir_all(&out);
        let args = ["train", "--config", &config, "--out", out.to_str().unwrap()];
        let result = vigil(&args);
        assert_fails(&args, &result, needles);
        assert_eq!(String::from_utf8_lossy(&result.stderr).trim().lines().count(), 1, "one line");
        assert!(!out.exists() || out.read_dir().unwrap().next().is_none(), "case {i} wrote files");
    }
    let good = write(&dir.with_file_name("good.toml"), SHORT);
    for (args, needles) in [
        (vec!["train", "--config", &good, "--steps", "0"], vec!["--steps"]),
        (vec!["train", "--resume", "/nonexistent/run"], vec!["not a vigil run directory"]),
        (vec!["train", "--config", "/nonexistent.toml"], vec!["/nonexistent.toml"]),
        (
            vec![
                "eval",
                "--model",
                "examples/nav-policy.onnx",
                "--env",
                "fixed-obs-nt",
                "--continuous",
            ],
            vec!["outputs"],
        ),
        (
            vec![
                "eval",
                "--model",
                "examples/nav-policy.onnx",
                "--env",
                "fixed-obs-nt",
                "--episodes",
                "0",
            ],
            vec!["--episodes"],
        ),
        (vec!["eval", "--run", "/nonexistent/run"], vec!["not a vigil run directory"]),
    ] {
        assert_fails(&args, &vigil(&args), &needles);
    }
}

/// The README's main job checks `examples/nav-policy.*`: training is a function of config,
/// seed and vigil version, so the command the README gives regenerates both files bit for bit
/// on any CPU (`kernel_levels.rs` tests the kernels' part of that on one machine).
#[test]
fn the_shipped_policy_is_what_its_training_command_produces() {
    let out_dir = temp_path("example", "run");
    let _ = std::fs::remove_dir_all(&out_dir);
    let run = out_dir.display().to_string();
    let args = ["train", "--config", "configs/fixed-obs-nt/ppo-violation.toml", "--out", &run];
    let out = vigil(&args);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for (trained, shipped) in
        [("final.safetensors", "nav-policy.safetensors"), ("final.onnx", "nav-policy.onnx")]
    {
        let a = std::fs::read(out_dir.join(trained)).unwrap();
        let b = std::fs::read(common::repo().join("examples").join(shipped)).unwrap();
        assert!(
            a == b,
            "examples/{shipped} is not what `vigil {}` trains; regenerate it and copy {trained}",
            args.join(" ")
        );
    }
    std::fs::remove_dir_all(&out_dir).unwrap();
}
