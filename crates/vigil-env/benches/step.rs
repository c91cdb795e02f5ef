//! Environment steps per second with a seeded random policy, one core:
//! `cargo bench -p vigil-env --bench step`.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion, Throughput};
use std::hint::black_box;
use vigil_env::{builtin_names, Env, VecEnv};
use vigil_env::{Policy, RandomPolicy};

const STEPS: u64 = 10_000;

fn steps(c: &mut Criterion) {
    let mut group = c.benchmark_group("env_step");
    group.throughput(Throughput::Elements(STEPS));
    for name in builtin_names() {
        let mut env = vigil_env::make(&name).unwrap();
        let mut policy = RandomPolicy::new(env.action_space(), 1);
        env.reset(1);
        let mut episode = 1;
        group.bench_function(format!("{name}/random"), |b| {
            b.iter(|| {
                let mut acc = 0.0f32;
                for _ in 0..STEPS {
                    let action = policy.act(env.observation());
                    let s = env.step(action).unwrap();
                    acc += s.reward + s.obs[5];
                    if s.done() {
                        episode += 1;
                        env.reset(episode);
                    }
                }
                black_box(acc)
            })
        });
    }
    group.finish();

    let mut group = c.benchmark_group("vec_env_step");
    let n = 64;
    group.throughput(Throughput::Elements(n as u64 * 100));
    let env = vigil_env::make("fixed-obs-nt").unwrap();
    let mut venv = VecEnv::from_template(env, n, 3).unwrap();
    venv.reset();
    let actions: Vec<usize> = (0..n).map(|i| i % 6).collect();
    group.bench_function("fixed-obs-nt/64envs", |b| {
        b.iter(|| {
            for _ in 0..100 {
                let s = venv.step(vigil_env::Actions::Discrete(&actions)).unwrap();
                black_box(s.rewards[0]);
            }
        })
    });
    group.finish();

    let mut group = c.benchmark_group("env_reset");
    for name in ["fixed-obs-nt", "evaluation-nt"] {
        let mut env = vigil_env::make(name).unwrap();
        let mut seed = 0u64;
        group.bench_function(name, |b| {
            b.iter_batched(
                || {
                    seed += 1;
                    seed
                },
                |s| black_box(env.reset(s)[0]),
                BatchSize::SmallInput,
            )
        });
    }
    group.finish();
}

criterion_group!(benches, steps);
criterion_main!(benches);
