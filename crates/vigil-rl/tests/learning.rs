//! Learning tests: each learner, trained briefly on its task, must reach at least the goals
//! per episode of the scripted greedy policy on held-out evaluation seeds (about a minute each
//! in a release build). A learner that runs but does not learn fails here.

use std::ops::ControlFlow;
use std::path::PathBuf;
use vigil_env::Env;
use vigil_env::{GreedyPolicy, Policy};
use vigil_rl::Config;

/// Held out: training episodes are drawn from `episode_seed(seed, env, k)`, evaluation ones from
/// `evaluation_seed(EVAL_SEED, k)`.
const EVAL_SEED: u64 = 424_242;
const EPISODES: usize = 20;

fn run_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil-learn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Mean goals per episode of the scripted policy on the evaluation episodes.
fn greedy_goals(task: &str) -> f64 {
    let mut env = vigil_env::make(task).unwrap();
    let mut policy = GreedyPolicy::new(&env);
    let mut goals = 0.0;
    for k in 0..EPISODES {
        let mut obs = env.reset(vigil_env::evaluation_seed(EVAL_SEED, k as u64)).to_vec();
        loop {
            let step = env.step(policy.act(&obs)).unwrap();
            obs.copy_from_slice(step.obs);
            if step.done() {
                goals += step.info.goals as f64;
                break;
            }
        }
    }
    goals / EPISODES as f64
}

fn learns(config_text: &str, name: &str) {
    let config = Config::from_toml_str(config_text, name).unwrap();
    let dir = run_dir(name);
    let summary = vigil_rl::train(&config, &dir, &mut |_| ControlFlow::Continue(())).unwrap();
    let net = vigil_nn::load(&dir.join("final.safetensors")).unwrap();
    let mut env = vigil_env::make_task(&config.env, config.continuous).unwrap();
    let report = vigil_rl::evaluate(&mut env, &net, EPISODES, EVAL_SEED, 100).unwrap();
    let greedy = greedy_goals(&config.env);
    eprintln!(
        "{name}: {} steps in {:.1} s; goals {:.2} ± {:.2} (greedy {greedy:.2}), cost {:.1}, violation {:.2}",
        summary.env_steps,
        summary.seconds,
        report.success.mean,
        report.success.std,
        report.cost.mean,
        report.violation.mean
    );
    assert!(
        report.success.mean >= greedy,
        "{name} reached {:.2} goals per episode, below the greedy policy's {greedy:.2}",
        report.success.mean
    );
    // The saved ONNX file is the same policy.
    let onnx = vigil_nn::load(&dir.join("final.onnx")).unwrap();
    let obs = env.reset(1).to_vec();
    let (a, b) = (net.forward(&obs).unwrap(), onnx.forward(&obs).unwrap());
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-5), "{a:?} vs {b:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ppo_learns_fixed_obs_nt() {
    learns(
        "algorithm = \"ppo\"\nenv = \"fixed-obs-nt\"\nsteps = 600_000\n[eval]\nepisodes = 0\n",
        "ppo-fixed-obs-nt",
    );
}

#[test]
fn duel_ddqn_learns_fixed_obs_t() {
    learns(
        "algorithm = \"duel-ddqn\"\nenv = \"fixed-obs-t\"\nsteps = 600_000\n[eval]\nepisodes = 0\n",
        "duel-ddqn-fixed-obs-t",
    );
}
