//! `vigil envs`, `vigil rollout`, `vigil render` end to end.

use std::io::Cursor;
use std::path::Path;
use std::process::Output;

mod common;

use common::{assert_fails, repo, temp_path, vigil_in};

const TASKS: [&str; 5] =
    ["fixed-obs-t", "fixed-obs-nt", "dynamic-obs-t", "dynamic-obs-nt", "evaluation-nt"];

fn vigil(args: &[&str]) -> Output {
    // Run from a temporary directory so that built-in task names cannot come from files.
    vigil_in(&std::env::temp_dir(), args)
}

fn ok(out: &Output) -> String {
    assert!(out.status.success(), "vigil failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout.clone()).unwrap()
}

fn fails_with(args: &[&str], needles: &[&str]) {
    assert_fails(args, &vigil(args), needles);
}

#[test]
fn envs_lists_all_five_tasks_with_spaces_and_properties() {
    let text = ok(&vigil(&["envs"]));
    for t in TASKS {
        assert!(text.lines().any(|l| l == t), "{t} missing from:\n{text}");
    }
    assert!(text.contains("Box(13)") && text.contains("Discrete(6)"));
    assert!(text.contains("p_forward: x5 (lidar_5) in [0, 0.05]"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&ok(&vigil(&["envs", "--json"]))).unwrap();
    let tasks = v["tasks"].as_array().unwrap();
    let names: Vec<&str> = tasks.iter().map(|t| t["name"].as_str().unwrap()).collect();
    assert_eq!(names, TASKS);
    let eval = &tasks[4];
    assert_eq!(eval["arena"], serde_json::json!([6.0, 6.0]));
    assert_eq!(eval["terminal"], false);
    let p = &tasks[0]["properties"][0];
    assert_eq!(p["name"], "p_forward");
    assert_eq!(p["forbidden_argmax"], serde_json::json!(["forward"]));
    assert_eq!(p["constrained_inputs"], serde_json::json!([5]));
    assert_eq!(
        tasks[0]["properties"][1]["forbidden_argmax"],
        serde_json::json!(["hard_left", "left"])
    );
}

fn rollout_json(args: &[&str]) -> serde_json::Value {
    serde_json::from_str(&ok(&vigil(args))).expect("stdout is one JSON document")
}

#[test]
fn rollout_json_has_the_keys_and_repeats_for_equal_seeds() {
    for task in TASKS {
        let args = ["rollout", "--env", task, "--episodes", "3", "--seed", "9", "--json"];
        let a = rollout_json(&args);
        let b = rollout_json(&args);
        let eps = a["episodes"].as_array().unwrap();
        assert_eq!(eps.len(), 3);
        for e in eps {
            for key in ["return", "cost", "goals", "length"] {
                assert!(e[key].is_number(), "{task}: key {key} in {e}");
            }
            let len = e["length"].as_u64().unwrap();
            assert!((1..=500).contains(&len));
            assert!(e["cost"].as_f64().unwrap() <= len as f64);
        }
        assert!(a["steps_per_second"].as_f64().unwrap() > 0.0);
        assert_eq!(a["episodes"], b["episodes"], "{task}: same seed, same episodes");
        for (k, e) in eps.iter().enumerate() {
            assert_eq!(e["episode"], k as u64);
            assert_eq!(e["seed"], vigil_env::evaluation_seed(9, k as u64), "{task}: reset seed");
            assert_eq!(e["start"].as_array().unwrap().len(), 3);
        }
        let c =
            rollout_json(&["rollout", "--env", task, "--episodes", "3", "--seed", "10", "--json"]);
        assert_ne!(a["episodes"], c["episodes"], "{task}: another seed, other episodes");
    }
}

/// The JSON of every episode of a random-policy rollout of `dynamic-obs-nt`.
fn episodes(seed: u64, n: u64) -> Vec<serde_json::Value> {
    let (s, n) = (seed.to_string(), n.to_string());
    let v = rollout_json(&[
        "rollout",
        "--env",
        "dynamic-obs-nt",
        "--episodes",
        &n,
        "--seed",
        &s,
        "--json",
    ]);
    v["episodes"].as_array().unwrap().clone()
}

#[test]
fn rollout_seeds_share_no_episode_and_episode_k_is_drawn_again_alone() {
    // With seed S + k, seeds 0 and 1 shared 9 of 10 episodes.
    let (zero, one) = (episodes(0, 10), episodes(1, 10));
    for (k, e) in zero.iter().enumerate() {
        for (j, f) in one.iter().enumerate() {
            assert_ne!(
                e["start"], f["start"],
                "episode {k} of seed 0 starts like episode {j} of seed 1"
            );
            assert_ne!(e["seed"], f["seed"]);
        }
    }
    // Episode k does not depend on how many episodes are run.
    assert_eq!(episodes(0, 3)[..], zero[..3]);
    // `vigil render --seed S --episode k` draws episode k of `vigil rollout --seed S` alone:
    // same policy stream, same steps, return, cost and goals.
    let out = temp_path("envs-cli", "episode4.png");
    let r = vigil(&[
        "render",
        "--env",
        "dynamic-obs-nt",
        "--policy",
        "random",
        "--seed",
        "0",
        "--episode",
        "4",
        "--out",
        out.to_str().unwrap(),
    ]);
    ok(&r);
    let stderr = String::from_utf8_lossy(&r.stderr);
    let e = &zero[4];
    let want = format!(
        "episode 4 of seed 0, {} steps, return {:.3}, cost {}, goals {}",
        e["length"],
        e["return"].as_f64().unwrap(),
        e["cost"].as_f64().unwrap(),
        e["goals"]
    );
    assert!(stderr.contains(&want), "expected `{want}` in: {stderr}");
}

#[test]
fn a_waffle_pi_task_lists_its_own_thresholds_and_full_speed() {
    let path = temp_path("envs-cli", "waffle.toml");
    let text = vigil_env_task_text().replace("profile = \"burger\"", "profile = \"waffle-pi\"");
    std::fs::write(&path, text).unwrap();
    let out = ok(&vigil(&["envs", "--env", path.to_str().unwrap()]));
    assert!(out.contains("4 forward (0.26 m/s, 0 rad/s)"), "{out}");
    assert!(out.contains("0 hard_left (0.06 m/s, 1.82 rad/s)"), "{out}");
    assert!(out.contains("p_forward: x5 (lidar_5) in [0, 0.082857142857]"), "{out}");
    let v: serde_json::Value =
        serde_json::from_str(&ok(&vigil(&["envs", "--env", path.to_str().unwrap(), "--json"])))
            .unwrap();
    let hi = v["tasks"][0]["properties"][0]["hi"][5].as_f64().unwrap();
    assert!((hi - 0.29 / 3.5).abs() < 1e-12, "{hi}");
}

#[test]
fn rollout_drives_with_a_model_and_the_scripted_policy() {
    let model = repo().join("examples/nav-policy.onnx");
    let m = model.to_str().unwrap();
    let a = rollout_json(&[
        "rollout",
        "--env",
        "fixed-obs-nt",
        "--model",
        m,
        "--episodes",
        "2",
        "--json",
    ]);
    assert_eq!(a["episodes"].as_array().unwrap().len(), 2);
    assert_eq!(a["policy"], m);
    let g = rollout_json(&[
        "rollout",
        "--env",
        "fixed-obs-nt",
        "--policy",
        "greedy",
        "--episodes",
        "4",
        "--json",
    ]);
    let goals: u64 =
        g["episodes"].as_array().unwrap().iter().map(|e| e["goals"].as_u64().unwrap()).sum();
    assert!(goals > 0, "the scripted policy reaches goals: {g}");
    let c = rollout_json(&[
        "rollout",
        "--env",
        "fixed-obs-nt",
        "--continuous",
        "--episodes",
        "1",
        "--json",
    ]);
    assert_eq!(c["episodes"][0]["length"], 500);
    // A 6-output model cannot drive the 2-output continuous variant.
    fails_with(
        &["rollout", "--env", "fixed-obs-nt", "--continuous", "--model", m],
        &["6 outputs", "Box(2)"],
    );
}

#[test]
fn a_model_whose_action_is_not_finite_stops_the_rollout_with_a_clear_error() {
    // Finite weights so large that the outputs overflow to infinity: before, a NaN linear
    // command drove at half speed; now the step is refused and the command exits 2.
    let layer =
        vigil_nn::Dense::new(13, 2, vec![3.0e38; 26], vec![0.0; 2], vigil_nn::Activation::Identity)
            .unwrap();
    let net = vigil_nn::Network::new(vec![layer]).unwrap();
    let path = temp_path("envs-cli", "overflow.safetensors");
    vigil_nn::save(&net, &path).unwrap();
    for cmd in ["rollout", "render"] {
        let out = temp_path("envs-cli", "overflow.png");
        let args = [
            cmd,
            "--env",
            "fixed-obs-nt",
            "--continuous",
            "--model",
            path.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        let args = if cmd == "rollout" { &args[..6] } else { &args[..] };
        fails_with(args, &["episode 0 of seed 0", "step 1", "invalid action", "inf", "finite"]);
    }
}

fn decode_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let bytes = std::fs::read(path).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let mut reader = png::Decoder::new(Cursor::new(bytes)).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.color_type, png::ColorType::Indexed);
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

#[test]
fn render_writes_png_svg_and_gif() {
    let png_path = temp_path("envs-cli", "ep.png");
    let args = |out: &Path| {
        vec![
            "render".to_string(),
            "--env".into(),
            "dynamic-obs-nt".into(),
            "--seed".into(),
            "3".into(),
            "--max-steps".into(),
            "60".into(),
            "--size".into(),
            "200".into(),
            "--out".into(),
            out.to_str().unwrap().into(),
        ]
    };
    let run = |out: &Path| {
        let a = args(out);
        ok(&vigil(&a.iter().map(String::as_str).collect::<Vec<_>>()));
    };
    run(&png_path);
    let (w, h, pixels) = decode_png(&png_path);
    assert_eq!((w, h), (200, 200));
    // Several colours: floor, walls, robot, goal, rays, cylinders.
    let mut seen = [false; 256];
    pixels.iter().for_each(|&p| seen[p as usize] = true);
    assert!(seen.iter().filter(|s| **s).count() >= 6);

    let svg_path = temp_path("envs-cli", "ep.svg");
    run(&svg_path);
    let svg = std::fs::read_to_string(&svg_path).unwrap();
    assert!(svg.starts_with("<?xml") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("<circle") && svg.contains("<line") && svg.contains("step 60"));

    // The GIF has one frame per step (61 with the start); played to the end it shows the PNG.
    let gif_path = temp_path("envs-cli", "ep.gif");
    run(&gif_path);
    let file = std::fs::File::open(&gif_path).unwrap();
    let mut opts = gif::DecodeOptions::new();
    opts.set_color_output(gif::ColorOutput::Indexed);
    let mut dec = opts.read_info(file).unwrap();
    assert_eq!((dec.width(), dec.height()), (200, 200));
    let mut canvas = vec![0u8; 200 * 200];
    let mut frames = 0;
    while let Some(f) = dec.read_next_frame().unwrap() {
        for y in 0..f.height as usize {
            for x in 0..f.width as usize {
                let p = f.buffer[y * f.width as usize + x];
                if Some(p) != f.transparent {
                    canvas[(f.top as usize + y) * 200 + f.left as usize + x] = p;
                }
            }
        }
        frames += 1;
    }
    assert_eq!(frames, 61);
    assert!(canvas == pixels, "the last GIF frame equals the PNG of the last step");
}

#[test]
fn render_highlights_an_active_property() {
    // A random walk in fixed-obs-nt soon comes close to something; find such a step.
    let svg_path = temp_path("envs-cli", "active.svg");
    let out = svg_path.to_str().unwrap();
    let render = |step: u32| {
        let s = step.to_string();
        ok(&vigil(&[
            "render",
            "--env",
            "fixed-obs-nt",
            "--policy",
            "random",
            "--seed",
            "3",
            "--step",
            &s,
            "--out",
            out,
        ]));
        std::fs::read_to_string(&svg_path).unwrap()
    };
    let svg = (0..=500).step_by(5).map(render).find(|svg| svg.contains("active: p_"));
    let svg = svg.expect("some step of the episode has an active property");
    assert!(svg.contains("stroke=\"#e11e28\""), "active rays are drawn in red");
    // The start (clearance 0.3 m > 0.175 m) has no active property and no red ray.
    let svg = render(0);
    assert!(!svg.contains("active:") && !svg.contains("#e11e28"));
}

#[test]
fn render_with_a_model() {
    let model = repo().join("examples/nav-policy.safetensors");
    let out = temp_path("envs-cli", "model.png");
    ok(&vigil(&[
        "render",
        "--env",
        "evaluation-nt",
        "--model",
        model.to_str().unwrap(),
        "--max-steps",
        "20",
        "--out",
        out.to_str().unwrap(),
    ]));
    let (w, h, _) = decode_png(&out);
    assert_eq!((w, h), (480, 480));
}

#[test]
fn unknown_tasks_and_bad_task_files_exit_2_naming_the_problem() {
    fails_with(
        &["rollout", "--env", "fixed-obs-nt", "--episodes", "0"],
        &["--episodes", "0 is not in 1.."],
    );
    for cmd in [
        &["rollout", "--env", "fixed-obs"][..],
        &["envs", "--env", "fixed-obs"],
        &["render", "--env", "fixed-obs", "--out", "x.png"],
    ] {
        fails_with(
            cmd,
            &[
                "unknown task `fixed-obs`",
                "fixed-obs-t",
                "fixed-obs-nt",
                "dynamic-obs-t",
                "dynamic-obs-nt",
                "evaluation-nt",
            ],
        );
    }
    let text = vigil_env_task_text().replace("size = [0.5, 0.5]", "size = [-0.5, 0.5]");
    let bad = temp_path("envs-cli", "bad-size.toml");
    std::fs::write(&bad, text).unwrap();
    fails_with(
        &["rollout", "--env", bad.to_str().unwrap()],
        &["bad-size.toml", "arena.boxes[2].size[0]", "positive"],
    );
    let typo = temp_path("envs-cli", "typo.toml");
    std::fs::write(&typo, vigil_env_task_text().replace("max_steps = 500", "max_step = 500"))
        .unwrap();
    fails_with(&["envs", "--env", typo.to_str().unwrap()], &["typo.toml", "max_step"]);
    fails_with(&["rollout", "--env", "/no/such/task.toml"], &["/no/such/task.toml"]);
    fails_with(&["render", "--env", "fixed-obs-nt", "--out", "x.jpg"], &[".png, .svg or .gif"]);
    fails_with(
        &["rollout", "--env", "fixed-obs-nt", "--model", "/no/such/model.onnx"],
        &["/no/such/model.onnx"],
    );
}

#[test]
fn a_copied_task_file_runs() {
    let path = temp_path("envs-cli", "copy.toml");
    std::fs::write(&path, vigil_env_task_text().replace("max_steps = 500", "max_steps = 25"))
        .unwrap();
    let v =
        rollout_json(&["rollout", "--env", path.to_str().unwrap(), "--episodes", "2", "--json"]);
    assert_eq!(v["episodes"][0]["length"], 25);
}

fn vigil_env_task_text() -> String {
    std::fs::read_to_string(repo().join("crates/vigil-env/tasks/fixed-obs-nt.toml")).unwrap()
}
