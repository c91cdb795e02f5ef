//! The sampled violation estimator (Algorithm 1) on the paper's policy shape and p_forward box.
//!
//! `cargo bench -p vigil-spec --bench estimate`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use vigil_nn::{Activation, Init, Network};
use vigil_spec::{BoxRegion, OutputRegion, Property, ViolationEstimator};

fn p_forward() -> Property {
    let mut lo = vec![0.0; 13];
    let mut hi = vec![1.0; 13];
    hi[5] = 0.05;
    lo[11] = -1.0;
    lo[12] = -1.0;
    Property::new(
        "p_forward",
        BoxRegion::new(lo, hi).unwrap(),
        OutputRegion::argmax_is(6, 4).unwrap(),
    )
}

fn estimate(c: &mut Criterion) {
    let net = Network::random(
        &[13, 64, 64, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        1,
    );
    let props = [p_forward()];
    let mut group = c.benchmark_group("estimate p_forward 13-64-64-6");
    for m in [100usize, 1_000, 10_000] {
        group.throughput(Throughput::Elements(m as u64));
        let mut est = ViolationEstimator::new(m, 0).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| black_box(est.estimate(&net, None, &props).unwrap().violations))
        });
    }
    group.finish();

    // The training-loop call: the penalty at one state inside p_forward.
    let mut state = [1.0f32; 13];
    state[5] = 0.01;
    state[11] = 0.5;
    let mut group = c.benchmark_group("penalty at a state in p_forward");
    for m in [100usize, 1_000] {
        let mut est = ViolationEstimator::new(m, 0).unwrap();
        group.bench_with_input(BenchmarkId::from_parameter(m), &m, |b, _| {
            b.iter(|| black_box(est.penalty(&net, &state, &props).unwrap()))
        });
    }
    group.finish();
}

criterion_group!(benches, estimate);
criterion_main!(benches);
