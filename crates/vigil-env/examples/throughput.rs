//! Steps per second of every built-in task on one core with a seeded random policy:
//! `cargo run --release -p vigil-env --example throughput [steps] [task ...]` (tasks: built-in
//! names or task files; all built-in tasks by default).

use std::time::Instant;
use vigil_env::{builtin_names, Env};
use vigil_env::{Policy, RandomPolicy};

fn main() {
    let steps: u64 = std::env::args().nth(1).and_then(|s| s.parse().ok()).unwrap_or(20_000_000);
    println!("{:<16} {:>14} {:>10} {:>12}", "task", "steps/s", "episodes", "resets/s");
    let mut tasks: Vec<String> = std::env::args().skip(2).collect();
    if tasks.is_empty() {
        tasks = builtin_names();
    }
    for name in tasks {
        let mut env = vigil_env::make(&name).unwrap();
        let mut policy = RandomPolicy::new(env.action_space(), 1);
        env.reset(0);
        let mut episodes = 0u64;
        let mut checksum = 0.0f64;
        let start = Instant::now();
        for _ in 0..steps {
            let action = policy.act(env.observation());
            let s = env.step(action).unwrap();
            checksum += s.reward as f64;
            if s.done() {
                episodes += 1;
                env.reset(episodes);
            }
        }
        let secs = start.elapsed().as_secs_f64();
        // Resets alone.
        let n_resets = 200_000u64;
        let t = Instant::now();
        for s in 0..n_resets {
            checksum += env.reset(s)[0] as f64;
        }
        let reset_rate = n_resets as f64 / t.elapsed().as_secs_f64();
        println!(
            "{:<16} {:>14.0} {:>10} {:>12.0}   (checksum {checksum:.3})",
            name,
            steps as f64 / secs,
            episodes,
            reset_rate
        );
    }
}
