//! The sampled violation estimator (Algorithm 1) on the paper's policy shape and the three
//! navigation properties (p_forward, p_left, p_right).
//!
//! `cargo bench -p vigil-spec --bench estimate`

use criterion::{criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use vigil_nn::{Activation, Init, Network, Workspace};
use vigil_spec::{BatchEstimator, BoxRegion, OutputRegion, Property, ViolationEstimator};

/// "An obstacle within 0.175 m at lidar ray `ray` ⇒ the arg-max must not be in `unsafe_set`".
fn nav_property(name: &str, ray: usize, unsafe_set: &[usize]) -> Property {
    let mut lo = vec![0.0; 13];
    let mut hi = vec![1.0; 13];
    hi[ray] = 0.05;
    lo[11] = -1.0;
    lo[12] = -1.0;
    Property::new(
        name,
        BoxRegion::new(lo, hi).unwrap(),
        OutputRegion::argmax_in(6, unsafe_set).unwrap(),
    )
}

fn p_forward() -> Property {
    nav_property("p_forward", 5, &[4])
}

fn nav_properties() -> Vec<Property> {
    vec![p_forward(), nav_property("p_left", 3, &[0, 1]), nav_property("p_right", 7, &[2, 3])]
}

fn policy() -> Network {
    Network::random(
        &[13, 64, 64, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        1,
    )
}

/// A state inside p_forward only (obstacle straight ahead), or inside no property.
fn state(in_p_forward: bool) -> [f32; 13] {
    let mut s = [1.0f32; 13];
    s[11] = 0.5;
    s[12] = 0.0;
    if in_p_forward {
        s[5] = 0.01;
    }
    s
}

fn estimate(c: &mut Criterion) {
    let net = policy();
    let props = [p_forward()];

    // Reference: the forward pass alone, 10,000 rows (the estimate's floor in this session).
    let x: Vec<f32> = (0..10_000 * 13).map(|i| (i % 97) as f32 / 97.0).collect();
    let mut ws = Workspace::default();
    c.bench_function("forward 10000 rows 13-64-64-6", |b| {
        b.iter(|| black_box(net.forward_batch(&x, 10_000, &mut ws).unwrap()[0]))
    });

    let mut group = c.benchmark_group("estimate p_forward 13-64-64-6");
    for m in [100usize, 1_000, 10_000] {
        group.throughput(Throughput::Elements(m as u64));
        let mut est = ViolationEstimator::new(m, 0).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| black_box(est.estimate(&net, None, &props).unwrap().violations))
        });
    }
    group.finish();

    // The first estimate of a fresh estimator (the `vigil estimate` situation, except for the
    // process-wide start-up of `gemm`, which the first estimator of a process pays in `new`).
    let mut group = c.benchmark_group("estimate p_forward, first call of a new estimator");
    group.throughput(Throughput::Elements(10_000));
    group.bench_function("10000", |b| {
        b.iter_batched(
            || ViolationEstimator::new(10_000, 0).unwrap(),
            |mut est| black_box(est.estimate(&net, None, &props).unwrap().violations),
            BatchSize::PerIteration,
        )
    });
    group.finish();

    // The one-state training-loop call: the penalty at one state inside p_forward.
    let inside = state(true);
    let mut group = c.benchmark_group("penalty at a state in p_forward");
    for m in [100usize, 1_000] {
        let mut est = ViolationEstimator::new(m, 0).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| black_box(est.penalty(&net, &inside, &props).unwrap()))
        });
    }
    group.finish();

    // The vectorised-step call: 16 states, k of them inside p_forward (and no other box),
    // the three navigation properties, m = 100.
    let nav = nav_properties();
    let mut group = c.benchmark_group("penalties 16 states m=100, k in p_forward");
    for k in [0usize, 4, 16] {
        let states: Vec<f32> = (0..16).flat_map(|i| state(i < k)).collect();
        let mut est = BatchEstimator::new(13, 6, 100, 0).unwrap();
        nav.iter().for_each(|p| est.check(p).unwrap());
        let (mut violation, mut active) = ([0.0f32; 16], [0u32; 16]);
        group.throughput(Throughput::Elements(100 * k as u64));
        group.bench_with_input(BenchmarkId::from_parameter(k), &k, |b, _| {
            b.iter(|| {
                est.penalties(&net, &states, &nav, &mut violation, &mut active).unwrap();
                black_box(violation[0])
            })
        });
    }
    group.finish();
}

criterion_group!(benches, estimate);
criterion_main!(benches);
