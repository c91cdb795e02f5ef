//! Training is a function of (config, seed, vigil version) alone: the same short runs trained
//! with the matrix kernels capped at each level this CPU can run (`VIGIL_KERNEL`) give the same
//! bits. On an AVX2 machine this compares the portable and AVX2 kernels, on an AVX-512 machine
//! all three, which stands in for training on two kinds of CPU.

mod common;

use common::{assert_fails, temp_path};
use std::path::Path;
use std::process::{Command, Output};
use vigil_nn::{KernelLevel, KERNEL_ENV};

fn vigil_at(level: &str, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_vigil"))
        .args(args)
        .env(KERNEL_ENV, level)
        .current_dir(common::repo())
        .output()
        .unwrap()
}

/// Named file contents.
type Files = Vec<(String, Vec<u8>)>;

/// What a run leaves that must not depend on the kernels.
fn results(dir: &Path) -> Files {
    let mut files: Files = ["final.safetensors", "final.onnx", "eval.json"]
        .iter()
        .map(|f| (f.to_string(), std::fs::read(dir.join(f)).unwrap()))
        .collect();
    files.push(("progress.csv".into(), common::progress_without_time(dir).join("\n").into_bytes()));
    files
}

const RUNS: &[(&str, &str)] = &[
    // The paper's PPO_violation: acting, the penalty's estimator, GAE, PPO updates, Adam.
    ("ppo-violation", "algorithm = \"ppo\"\n[penalty]\nkind = \"violation\"\n"),
    // LPPO on the continuous variant: the Gaussian head, Tanh layers, the cost critic.
    ("lppo-continuous", "algorithm = \"lppo\"\ncontinuous = true\n"),
    // Dueling Double DQN with the violation penalty: replay, target network, online properties.
    (
        "dqn-violation",
        "algorithm = \"duel-ddqn\"\n[penalty]\nkind = \"violation\"\n\
         [dqn]\nlearning_starts = 1000\nlog_every = 100\n",
    ),
];

#[test]
fn training_gives_the_same_bits_at_every_kernel_level() {
    let levels = KernelLevel::supported();
    assert!(levels.contains(&KernelLevel::Portable));
    for (name, body) in RUNS {
        let config = temp_path("levels", &format!("{name}.toml"));
        let text =
            format!("env = \"fixed-obs-nt\"\nsteps = 6144\nenvs = 4\n{body}[eval]\nepisodes = 2\n");
        std::fs::write(&config, text).unwrap();
        let config = config.display().to_string();
        let mut first: Option<(KernelLevel, Files)> = None;
        for &level in &levels {
            let dir = temp_path("levels", &format!("{name}-{}", level.name()));
            let _ = std::fs::remove_dir_all(&dir);
            let run = dir.display().to_string();
            let out = vigil_at(level.name(), &["train", "--config", &config, "--out", &run]);
            assert!(
                out.status.success(),
                "{name} at {level:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
            let files = results(&dir);
            match &first {
                None => first = Some((level, files)),
                Some((base, want)) => {
                    for ((file, a), (_, b)) in want.iter().zip(&files) {
                        assert!(a == b, "{name}: {file} differs between {base:?} and {level:?}");
                    }
                }
            }
            std::fs::remove_dir_all(&dir).unwrap();
        }
    }
}

#[test]
fn an_unusable_kernel_level_is_one_clear_line() {
    let args = ["envs"];
    assert_fails(&args, &vigil_at("sse9", &args), &[KERNEL_ENV, "sse9", "portable, avx2, avx512"]);
    for level in KernelLevel::ALL.into_iter().filter(|l| !l.is_supported()) {
        let out = vigil_at(level.name(), &args);
        assert_fails(&args, &out, &[KERNEL_ENV, level.name(), "this CPU cannot run"]);
    }
    // A supported level is accepted.
    assert!(vigil_at("portable", &args).status.success());
}
