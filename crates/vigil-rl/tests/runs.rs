//! Run directories: determinism by seed, resume after an interruption, the files a run leaves
//! (read back by TensorBoard's own reader), LPPO's λ, online properties, and the penalty
//! against a direct call of the estimator.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::process::Command;
use vigil_rl::{Config, RlError};

/// A fresh (emptied) run directory.
fn run_dir(name: &str) -> PathBuf {
    let dir = run_dir_path(name);
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn config(algorithm: &str, penalty: &str, steps: u64) -> Config {
    let text = format!(
        "algorithm = \"{algorithm}\"\nenv = \"fixed-obs-nt\"\nsteps = {steps}\nenvs = 4\n\
         checkpoint_every = 3\n[eval]\nepisodes = 2\n{penalty}"
    );
    Config::from_toml_str(&text, "test").unwrap()
}

fn go(_: &vigil_rl::Progress) -> ControlFlow<()> {
    ControlFlow::Continue(())
}

/// One column of progress.csv, a cell per row.
fn column(dir: &Path, name: &str) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("progress.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    lines.map(|l| l.split(',').nth(col).unwrap().to_string()).collect()
}

/// progress.csv without the wall-clock columns.
fn progress(dir: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(dir.join("progress.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len()).filter(|&i| !header[i].starts_with("Time/")).collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i].to_string()).collect()
        })
        .collect()
}

fn bytes(path: PathBuf) -> Vec<u8> {
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Trains, stops after `stop_after` rows, resumes, and compares with an uninterrupted run.
fn resume_equals_uninterrupted(cfg: &Config, name: &str, stop_after: u64) {
    let (a, b) = (run_dir(&format!("{name}-a")), run_dir(&format!("{name}-b")));
    vigil_rl::train(cfg, &a, &mut go).unwrap();
    let mut rows = 0;
    let stopped = vigil_rl::train(cfg, &b, &mut |_| {
        rows += 1;
        if rows == stop_after {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert!(matches!(stopped, Err(RlError::Interrupted { .. })), "{stopped:?}");
    assert!(!b.join("final.safetensors").exists());
    // What a kill during a checkpoint write leaves behind goes on resume.
    let stale = b.join("checkpoints/.last.safetensors.tmp99999-3");
    std::fs::write(&stale, b"half a checkpoint").unwrap();
    vigil_rl::resume(&b, &mut go).unwrap();
    assert!(!stale.exists(), "{name}: a stale temporary survived the resume");
    assert_eq!(progress(&a), progress(&b), "{name}: progress.csv differs after resume");
    assert_eq!(bytes(a.join("final.safetensors")), bytes(b.join("final.safetensors")));
    assert_eq!(bytes(a.join("eval.json")), bytes(b.join("eval.json")));
    assert_eq!(snapshots(&a), snapshots(&b), "{name}: snapshots differ after resume");
}

/// The run's snapshots: (file name, bytes), by name.
fn snapshots(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let Ok(entries) = std::fs::read_dir(dir.join(vigil_rl::SNAPSHOTS)) else {
        return Vec::new();
    };
    let mut files: Vec<(String, Vec<u8>)> = entries
        .map(|e| e.unwrap().path())
        .map(|p| (p.file_name().unwrap().to_string_lossy().into_owned(), bytes(p)))
        .collect();
    files.sort();
    files
}

#[test]
fn ppo_violation_resumes_bit_for_bit_and_repeats_by_seed() {
    let cfg = Config { snapshots: 4, ..config("ppo", "[penalty]\nkind = \"violation\"\n", 40_000) };
    resume_equals_uninterrupted(&cfg, "ppo-violation", 7);
    // Four snapshots at steps drawn from the seed, each after the row that reaches it.
    let drawn = vigil_rl::snapshot_steps(cfg.seed, cfg.steps, 4);
    assert_eq!(drawn.len(), 4);
    assert!(drawn.windows(2).all(|w| w[0] < w[1]) && drawn[3] <= cfg.steps, "{drawn:?}");
    let kept = snapshots(&run_dir_path("ppo-violation-a"));
    let row = 4 * 128;
    let expected: std::collections::BTreeSet<String> =
        drawn.iter().map(|s| format!("step-{}.safetensors", s.div_ceil(row) * row)).collect();
    let names: std::collections::BTreeSet<String> = kept.iter().map(|k| k.0.clone()).collect();
    assert_eq!(names, expected);
    assert_ne!(vigil_rl::snapshot_steps(1, cfg.steps, 4), drawn, "another seed, other steps");
    // Same seed twice (the uninterrupted run above is one of them): identical.
    let c = run_dir("ppo-violation-c");
    vigil_rl::train(&cfg, &c, &mut go).unwrap();
    let a = run_dir_path("ppo-violation-a");
    assert_eq!(progress(&a), progress(&c));
    assert_eq!(bytes(a.join("final.safetensors")), bytes(c.join("final.safetensors")));
    // Another seed: another run.
    let other = Config { seed: 1, ..cfg };
    let d = run_dir("ppo-violation-d");
    vigil_rl::train(&other, &d, &mut go).unwrap();
    assert_ne!(bytes(a.join("final.safetensors")), bytes(d.join("final.safetensors")));
}

#[test]
fn lppo_and_dqn_resume_bit_for_bit() {
    resume_equals_uninterrupted(&config("lppo", "", 30_000), "lppo", 5);
    let dqn = config(
        "duel-ddqn",
        "[penalty]\nkind = \"violation\"\n[dqn]\nlearning_starts = 2000\nlog_every = 100\n",
        12_000,
    );
    resume_equals_uninterrupted(&dqn, "dqn", 20);
    // The Gaussian policy on the continuous variant, with online properties.
    let mut continuous = config("ppo", "[penalty]\nkind = \"violation\"\n", 30_000);
    continuous.continuous = true;
    resume_equals_uninterrupted(&continuous, "continuous", 5);
    // Certified training draws its points and online boxes from the update's stream.
    let certified = config(
        "ppo",
        "[penalty]\nkind = \"violation\"\n[property_loss]\nmode = \"certified\"\n\
         warmup_start = 4096\nwarmup_steps = 8192\nsub_boxes = 8\n",
        30_000,
    );
    resume_equals_uninterrupted(&certified, "certified", 5);
    // And DQN's, through the dueling head.
    let dqn_certified = config(
        "duel-ddqn",
        "[penalty]\nkind = \"violation\"\n[property_loss]\nmode = \"certified\"\n\
         sub_boxes = 8\nwarmup_steps = 6000\n[dqn]\nlearning_starts = 2000\nlog_every = 100\n",
        12_000,
    );
    resume_equals_uninterrupted(&dqn_certified, "dqn-certified", 20);
    let proven = column(&run_dir_path("certified-a"), "Metrics/PropertyBoxesProven");
    assert!(proven.iter().all(|p| p.parse::<f64>().is_ok()), "logged every row: {proven:?}");
    let text = std::fs::read_to_string(run_dir_path("continuous-a").join("online-properties.toml"))
        .unwrap();
    assert!(
        text.contains("[[property]]"),
        "unsafe steps of a continuous task add online properties"
    );
}

/// The path of a run directory, left as it is.
fn run_dir_path(name: &str) -> PathBuf {
    Path::new(env!("CARGO_TARGET_TMPDIR")).join("vigil-rl-runs").join(name)
}

#[test]
fn a_run_directory_holds_what_the_report_reads() {
    let cfg = config("lppo", "", 20_000);
    let dir = run_dir("files");
    vigil_rl::train(&cfg, &dir, &mut go).unwrap();
    for f in [
        "config.toml",
        "progress.csv",
        "final.safetensors",
        "final.onnx",
        "eval.json",
        "checkpoints/last.safetensors",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    // The saved configuration is the resolved one.
    assert_eq!(Config::load(&dir.join("config.toml")).unwrap(), cfg);
    // TensorBoard's own reader sees every logged column at every row's step.
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_events.py");
    let out = Command::new("python3").arg(script).arg(&dir).output().expect("python3 runs");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let tags: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = progress(&dir).len();
    for tag in [
        "Metrics/EpRet",
        "Metrics/EpCost",
        "Metrics/LagrangeMultiplier",
        "Train/KL",
        "TotalEnvSteps",
    ] {
        let points = tags[tag].as_array().unwrap_or_else(|| panic!("no tag {tag}"));
        assert!(points.len() > rows / 2, "{tag}: {} points for {rows} rows", points.len());
    }
    // No violation penalty, so one violation column: the task's hard-coded properties.
    assert!(tags.get("Metrics/EpViolation").is_some());
    assert!(tags.get("Metrics/EpPenaltyViolation").is_none());
    // λ rises while the cost exceeds the limit of 0, and stays finite.
    let lambda = tags["Metrics/LagrangeMultiplier"].as_array().unwrap();
    let last = lambda.last().unwrap()[1].as_f64().unwrap();
    assert!(last.is_finite() && last > 0.0, "λ = {last}");
    // A second run into the same directory is refused, and leaves the files as they were.
    let before = bytes(dir.join("progress.csv"));
    let e = vigil_rl::train(&cfg, &dir, &mut go).unwrap_err().to_string();
    assert!(e.contains("already holds a run"), "{e}");
    assert_eq!(before, bytes(dir.join("progress.csv")));
    let e = vigil_rl::resume(&dir, &mut go).unwrap_err().to_string();
    assert!(e.contains("already complete"), "{e}");
    let e = vigil_rl::resume(&run_dir("nothing"), &mut go).unwrap_err().to_string();
    assert!(e.contains("not a vigil run directory"), "{e}");
}

#[test]
fn online_properties_are_created_bounded_and_saved() {
    let cfg = config("ppo", "[penalty]\nkind = \"violation\"\nonline_max = 5\n", 20_000);
    let dir = run_dir("online");
    vigil_rl::train(&cfg, &dir, &mut go).unwrap();
    let text = std::fs::read_to_string(dir.join("online-properties.toml")).unwrap();
    let online =
        vigil_spec::toml_format::parse(&text, &dir.join("online-properties.toml")).unwrap();
    assert_eq!(online.len(), 5, "the store is full and bounded");
    // Oldest evicted first: the names count up and are the last five created.
    let ids: Vec<u64> = online.iter().map(|p| p.name["online_".len()..].parse().unwrap()).collect();
    assert!(ids.windows(2).all(|w| w[1] == w[0] + 1) && ids[0] > 1, "{ids:?}");
    for p in &online {
        let (w, lo) =
            (p.input.bounds().hi()[0] - p.input.bounds().lo()[0], p.input.bounds().lo()[0]);
        assert!(w <= 0.1 + 1e-9 && lo >= 0.0, "box s ± 0.05 clipped to the observation bounds");
    }
    let online = column(&dir, "Metrics/OnlineProperties");
    assert_eq!(online.last().unwrap().parse::<f64>().unwrap(), 5.0);
    // Two violation columns: the task's hard-coded properties (comparable across algorithms)
    // and the penalty's own, which also counts the online properties and so differs.
    // An empty cell: no episode has finished yet.
    let numbers = |name: &str| -> Vec<f64> {
        column(&dir, name).iter().map(|c| c.parse().unwrap_or(-1.0)).collect()
    };
    let (comparable, own) = (numbers("Metrics/EpViolation"), numbers("Metrics/EpPenaltyViolation"));
    assert!(comparable.iter().zip(&own).any(|(c, o)| c != o), "{comparable:?} {own:?}");
    assert!(comparable.iter().any(|&c| c > 0.0), "{comparable:?}");
}

#[test]
fn the_penalty_is_the_estimators_violation_times_the_weight() {
    use vigil_rl::Penalty;
    use vigil_rl::PenaltyConfig;
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    // The benchmark's random network: violations well inside (0, 1) (p_forward ≈ 0.275).
    let data = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/nav/random-13-64-64-6.onnx");
    let net = vigil_nn::load(Path::new(data)).unwrap();
    let props = vigil_env::Env::properties(&env).to_vec();
    let samples = 200_000;
    let pc = PenaltyConfig {
        kind: vigil_rl::PenaltyKind::Violation,
        weight: 0.5,
        samples,
        ..PenaltyConfig::default()
    };
    let mut penalty = Penalty::new(&pc, props.clone(), 13, 6, 3).unwrap();
    // Inside p_forward only; inside p_forward and p_left; inside none.
    let mut states = vec![1.0f32; 3 * 13];
    states[5] = 0.01;
    states[13 + 5] = 0.01;
    states[13 + 3] = 0.02;
    for s in states.chunks_exact_mut(13) {
        s[11] = 0.5;
        s[12] = 0.0;
    }
    let found = penalty.evaluate(&net, &states).unwrap();
    let (v, active) = (found.own.to_vec(), found.active.to_vec());
    assert_eq!(found.hard_coded, &v[..], "no online properties: one set, one violation");
    assert_eq!(active, vec![1, 2, 0]);
    let mut direct = vigil_spec::ViolationEstimator::new(samples, 11).unwrap();
    for (i, s) in states.chunks_exact(13).enumerate() {
        let e = direct.estimate(&net, Some(s), &props).unwrap();
        let (lo, hi) = e.interval(0.999).unwrap();
        // Two independent estimates of the same number: within both intervals' reach.
        assert!(
            (v[i] as f64) >= lo - (hi - lo) && (v[i] as f64) <= hi + (hi - lo),
            "state {i}: penalty's {} vs estimator's {} [{lo}, {hi}]",
            v[i],
            e.violation
        );
        assert!((penalty.z(0, 0.0, v[i]) - 0.5 * v[i]).abs() < 1e-7);
    }
    assert_eq!(v[2], 0.0);
    assert!(v[0] > 0.05 && v[0] < 0.95, "a non-trivial violation: {}", v[0]);

    // An online property around the third state only: the penalty's own violation there is
    // its estimate, the hard-coded one stays 0, and the first two states are unchanged (the
    // same samples, drawn in pair order, from the same seed).
    let space = |e: &vigil_env::NavEnv| {
        (vigil_env::Env::observation_space(e).clone(), vigil_env::Env::action_space(e).clone())
    };
    let (obs_space, action_space) = space(&env);
    let third = &states[26..39];
    let mut around = vigil_env::properties::online(
        third,
        &obs_space,
        &action_space,
        vigil_env::Action::Discrete(0),
        0.05,
        0.0,
    )
    .unwrap();
    around.name = "online_1".into();
    let mut direct = vigil_spec::ViolationEstimator::new(samples, 11).unwrap();
    let expected = direct.estimate(&net, Some(third), std::slice::from_ref(&around)).unwrap();
    penalty.restore_online(vec![around], 1).unwrap();
    penalty.reseed(3).unwrap();
    let found = penalty.evaluate(&net, &states).unwrap();
    assert_eq!(found.active, &[1, 2, 1]);
    assert_eq!(found.hard_coded, &v[..], "the hard-coded violation ignores online properties");
    assert_eq!(&found.own[..2], &v[..2]);
    let (lo, hi) = expected.interval(0.999).unwrap();
    let own = found.own[2] as f64;
    assert!(own >= lo - (hi - lo) && own <= hi + (hi - lo), "{own} vs [{lo}, {hi}]");

    // Preconditions around the state: v_t of the first state is p_forward's violation over
    // its box cut to s ± 0.05; the hard-coded (comparable) violation is still the whole box's.
    let around = PenaltyConfig {
        precondition: vigil_rl::Precondition::AroundState,
        precondition_eps: 0.05,
        ..pc.clone()
    };
    let mut local = Penalty::new(&around, props.clone(), 13, 6, 3).unwrap();
    let found = local.evaluate(&net, &states).unwrap();
    assert_eq!(found.active, &[1, 2, 0]);
    // The whole boxes' violation again, from other samples of the same stream: close.
    for (a, b) in found.hard_coded.iter().zip(&v) {
        assert!((a - b).abs() < 0.01, "the comparable violation is the whole boxes': {a} vs {b}");
    }
    let first = &states[..13];
    let b = props[0].input.bounds();
    let (cut_lo, cut_hi): (Vec<f64>, Vec<f64>) = (0..13)
        .map(|j| {
            let s = first[j] as f64;
            ((s - 0.05).max(b.lo()[j]), (s + 0.05).min(b.hi()[j]))
        })
        .unzip();
    let cut = vigil_spec::Property::new(
        "cut",
        vigil_spec::BoxRegion::new(cut_lo, cut_hi).unwrap(),
        props[0].unsafe_region.clone(),
    );
    let expected = direct.estimate(&net, None, &[cut]).unwrap();
    let (lo, hi) = expected.interval(0.999).unwrap();
    let got = found.own[0] as f64;
    assert!(got >= lo - (hi - lo) && got <= hi + (hi - lo), "{got} vs [{lo}, {hi}]");
    assert_ne!(found.own[0], v[0], "a local violation, not the whole box's");
    let cost = Penalty::new(
        &PenaltyConfig { kind: vigil_rl::PenaltyKind::Cost, weight: 2.0, ..pc.clone() },
        props,
        13,
        6,
        3,
    )
    .unwrap();
    assert_eq!(cost.z(0, 1.0, 0.7), 2.0);
}

#[test]
fn every_shipped_configuration_is_valid() {
    let root = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../../configs"));
    let mut count = 0;
    for task in std::fs::read_dir(root).unwrap() {
        for file in std::fs::read_dir(task.unwrap().path()).unwrap() {
            let path = file.unwrap().path();
            let config = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
            let stem = path.file_stem().unwrap().to_str().unwrap().to_string();
            let task_name = path.parent().unwrap().file_name().unwrap().to_str().unwrap();
            assert_eq!(config.env, task_name, "{}", path.display());
            let want = stem
                .replace("duel-ddqn", "DuelDDQN")
                .replace("lppo", "LPPO")
                .replace("ppo", "PPO")
                .replace('-', "_");
            assert_eq!(config.name(), want, "{}", path.display());
            count += 1;
        }
    }
    assert_eq!(count, 4 * 9, "the nine algorithms on the four training tasks");
}

#[test]
fn resume_refuses_an_edited_config_and_a_damaged_checkpoint() {
    let cfg = config("ppo", "[penalty]\nkind = \"violation\"\n", 20_000);
    let dir = run_dir("integrity");
    let mut rows = 0;
    let stopped = vigil_rl::train(&cfg, &dir, &mut |_| {
        rows += 1;
        if rows == 8 {
            ControlFlow::Break(())
        } else {
            ControlFlow::Continue(())
        }
    });
    assert!(matches!(stopped, Err(RlError::Interrupted { .. })), "{stopped:?}");
    let config_path = dir.join("config.toml");
    let checkpoint = dir.join("checkpoints/last.safetensors");
    let (config_text, checkpoint_bytes) = (bytes(config_path.clone()), bytes(checkpoint.clone()));
    // An edited value (the seed) no longer describes the run: refused, nothing changed.
    let edited = String::from_utf8(config_text.clone()).unwrap().replace("seed = 0", "seed = 7");
    std::fs::write(&config_path, edited).unwrap();
    let e = vigil_rl::resume(&dir, &mut go).unwrap_err().to_string();
    assert!(e.contains("config.toml") && e.contains("was edited"), "{e}");
    assert_eq!(bytes(checkpoint.clone()), checkpoint_bytes);
    std::fs::write(&config_path, &config_text).unwrap();
    // A flipped byte in a tensor, and an edited counter in the metadata: refused by checksum.
    let mut flipped = checkpoint_bytes.clone();
    let last = flipped.len() - 5;
    flipped[last] ^= 0x40;
    std::fs::write(&checkpoint, &flipped).unwrap();
    let e = vigil_rl::resume(&dir, &mut go).unwrap_err().to_string();
    assert!(e.contains("last.safetensors") && e.contains("checksum"), "{e}");
    let key = b"\\\"run.row\\\":";
    let row = checkpoint_bytes.windows(key.len()).position(|w| w == key);
    let mut counter = checkpoint_bytes.clone();
    let digit = row.expect("the row counter is in the metadata") + key.len();
    counter[digit] = if counter[digit] == b'9' { b'1' } else { counter[digit] + 1 };
    std::fs::write(&checkpoint, &counter).unwrap();
    let e = vigil_rl::resume(&dir, &mut go).unwrap_err().to_string();
    assert!(e.contains("checksum"), "{e}");
    // Restored, it resumes.
    std::fs::write(&checkpoint, &checkpoint_bytes).unwrap();
    vigil_rl::resume(&dir, &mut go).unwrap();
}
