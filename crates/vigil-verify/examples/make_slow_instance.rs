//! Writes the slow 23-input instance to `data/verify/` (already committed; run
//! again only to re-create it):
//!
//! ```text
//! cargo run --release -p vigil-verify --example make_slow_instance
//! ```
//!
//! - `turtlebot-random-23-256-256-5.safetensors`: a randomly initialised (Xavier, seed 34,
//!   never trained) 23 → 256 → 256 → 5 ReLU policy in the TurtleBot layout: 21 lidar rays
//!   (x0 … x20, the front one x10), the goal distance (x21) and heading (x22); its hidden
//!   biases put every unit's switching point near the box centre (so most units are unstable
//!   over the box, as in trained policies; Xavier's zero biases leave it almost linear there);
//! - `p_front_23.vnnlib`: every ray in [0.95, 1] but the front one in [0, 0.05], the goal
//!   anywhere (x21 in [0, 1], x22 in [−1, 1]); unsafe when output 2 ("forward") is the
//!   arg-max.
//!
//! Bounding one box of it takes tens of milliseconds, so one round of the branch and bound
//! (a batch of 64 boxes, 128 children) took seconds: before the deadline was checked inside
//! rounds, `vigil verify --timeout 3` returned after 4.5 s (`tests/deadline.rs`).

use std::fmt::Write as _;
use std::path::Path;
use vigil_nn::{Activation, Init, Network};

fn main() {
    // `--target K --seed S --width W --out DIR` (defaults: 2, 34, 256, data/verify) try others.
    let args: Vec<String> = std::env::args().skip(1).collect();
    let flag =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let target: usize = flag("--target").map_or(2, |v| v.parse().expect("--target"));
    let seed: u64 = flag("--seed").map_or(34, |v| v.parse().expect("--seed"));
    let width: usize = flag("--width").map_or(256, |v| v.parse().expect("--width"));
    let dir = flag("--out").map_or_else(
        || Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data/verify"),
        std::path::PathBuf::from,
    );
    std::fs::create_dir_all(&dir).expect("the output folder");
    // `--gain G`: orthogonal initialisation with that gain instead of Xavier.
    let init = flag("--gain")
        .map_or(Init::Xavier, |g| Init::Orthogonal { gain: g.parse().expect("--gain") });
    let sizes = [23, width, width, 5];
    let mut net = Network::random(&sizes, Activation::Relu, Activation::Identity, init, seed);
    // Biases that put each hidden unit's switching point near the box centre (as trained,
    // input-normalised policies have): most units are unstable over the box.
    let centre: Vec<f32> = (0..23)
        .map(|i| match i {
            10 => 0.025,
            21 => 0.5,
            22 => 0.0,
            _ => 0.975,
        })
        .collect();
    let mut rng = 0x9E37_79B9_7F4A_7C15u64 ^ seed;
    let mut noise = move || {
        rng ^= rng << 13;
        rng ^= rng >> 7;
        rng ^= rng << 17;
        (rng >> 11) as f32 / (1u64 << 53) as f32 - 0.5
    };
    let mut h = centre.clone();
    let hidden = net.layers().len() - 1;
    for k in 0..hidden {
        let (rows, cols) = (net.layers()[k].outputs, net.layers()[k].inputs);
        let (w, b) = net.layers_mut().nth(k).expect("a layer");
        let mut next = vec![0.0f32; rows];
        for o in 0..rows {
            let z: f32 = (0..cols).map(|i| w[o * cols + i] * h[i]).sum();
            b[o] = -z + 0.2 * noise();
            next[o] = (z + b[o]).max(0.0);
        }
        h = next;
    }
    let name = format!("turtlebot-random-23-{width}-{width}-5.safetensors");
    vigil_nn::save(&net, &dir.join(name)).expect("save");
    let mut v = String::new();
    for i in 0..23 {
        writeln!(v, "(declare-const X_{i} Real)").unwrap();
    }
    for j in 0..5 {
        writeln!(v, "(declare-const Y_{j} Real)").unwrap();
    }
    for i in 0..23 {
        let (lo, hi) = match i {
            10 => ("0.0", "0.05"),
            21 => ("0.0", "1.0"),
            22 => ("-1.0", "1.0"),
            _ => ("0.95", "1.0"),
        };
        writeln!(v, "(assert (>= X_{i} {lo}))").unwrap();
        writeln!(v, "(assert (<= X_{i} {hi}))").unwrap();
    }
    for j in (0..5).filter(|&j| j != target) {
        writeln!(v, "(assert (>= Y_{target} Y_{j}))").unwrap();
    }
    std::fs::write(dir.join("p_front_23.vnnlib"), v).expect("write");
}
