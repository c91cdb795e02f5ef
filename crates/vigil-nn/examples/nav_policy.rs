//! Writes the example navigation policy that ships in `examples/`: the paper's shape
//! (13 → 64 → 64 → 6, ReLU), orthogonally initialised as PPO does and NOT trained — until the
//! learners land it stands in for a policy so that the estimator and verifier have something of
//! the right shape to check.
//!
//! `cargo run --release -p vigil-nn --example nav_policy -- examples/nav-policy`
//! writes `examples/nav-policy.safetensors` and `examples/nav-policy.onnx`.

use std::path::PathBuf;
use vigil_nn::{Activation, Init, Metadata, Network};

/// The seed the shipped file was made with.
pub const SEED: u64 = 2023;

pub fn nav_policy() -> Network {
    let mut net = Network::random(
        &[13, 64, 64, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        SEED,
    );
    // CleanRL's policy-head gain: small logits at the start of training.
    net.reinit_layer(2, 0.01, SEED + 1);
    let mut input_names: Vec<String> = (0..11).map(|i| format!("lidar_{i}")).collect();
    input_names.extend(["goal_distance".to_string(), "goal_heading".to_string()]);
    net.metadata = Metadata {
        input_names,
        output_names: ["hard_left", "left", "right", "hard_right", "forward", "stop"].map(String::from).to_vec(),
        description: format!(
            "UNTRAINED navigation policy: 13 -> 64 -> 64 -> 6 ReLU, orthogonal init (gain sqrt 2, head 0.01), seed {SEED}. \
             Observation and actions as in NAVIGATION.md."
        ),
    };
    net
}

fn main() {
    let stem =
        PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "examples/nav-policy".into()));
    let net = nav_policy();
    for ext in ["safetensors", "onnx"] {
        let path = stem.with_extension(ext);
        if let Err(e) = vigil_nn::save(&net, &path) {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
        println!("wrote {}", path.display());
    }
}
