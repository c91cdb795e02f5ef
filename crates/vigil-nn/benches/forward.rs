//! Forward and backward passes of the paper's policy shape (13 → 64 → 64 → 6), and vigil's
//! fixed-order kernels compared with the BLAS-style crates `gemm` (what vigil used before its
//! results had to be the same on every CPU) and `matrixmultiply`, and with plain loops.
//!
//! `cargo bench -p vigil-nn --bench forward`

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use std::hint::black_box;
use vigil_nn::{Activation, Gradients, Init, IntervalTape, Network, SpecBound, Tape, Workspace};

fn policy() -> Network {
    Network::random(
        &[13, 64, 64, 6],
        Activation::Relu,
        Activation::Identity,
        Init::Orthogonal { gain: 2f32.sqrt() },
        1,
    )
}

fn inputs(rows: usize) -> Vec<f32> {
    (0..rows * 13).map(|i| ((i * 2654435761usize) % 1000) as f32 / 1000.0).collect()
}

/// The same batched forward pass on `gemm::gemm` (AVX2 or AVX-512 kernels picked at run time),
/// for comparison.
fn forward_gemm(net: &Network, x: &[f32], rows: usize, a: &mut Vec<f32>, b: &mut Vec<f32>) {
    a.clear();
    a.extend_from_slice(x);
    for layer in net.layers() {
        b.resize(rows * layer.outputs, 0.0);
        // SAFETY: a is rows × inputs, weight is outputs × inputs (read transposed), b is
        // rows × outputs; all strides stay within them.
        unsafe {
            gemm::gemm(
                rows,
                layer.outputs,
                layer.inputs,
                b.as_mut_ptr(),
                1,
                layer.outputs as isize,
                false,
                a.as_ptr(),
                1,
                layer.inputs as isize,
                layer.weight.as_ptr(),
                layer.inputs as isize,
                1,
                0.0,
                1.0,
                false,
                false,
                false,
                gemm::Parallelism::None,
            );
        }
        for row in b.chunks_exact_mut(layer.outputs) {
            for (v, bias) in row.iter_mut().zip(&layer.bias) {
                *v = layer.activation.apply(*v + bias);
            }
        }
        std::mem::swap(a, b);
    }
}

/// The same batched forward pass on `matrixmultiply::sgemm`, for comparison.
fn forward_matrixmultiply(
    net: &Network,
    x: &[f32],
    rows: usize,
    a: &mut Vec<f32>,
    b: &mut Vec<f32>,
) {
    a.clear();
    a.extend_from_slice(x);
    for layer in net.layers() {
        b.resize(rows * layer.outputs, 0.0);
        for row in b.chunks_exact_mut(layer.outputs) {
            row.copy_from_slice(&layer.bias);
        }
        // SAFETY: a is rows × inputs, weight is outputs × inputs (read transposed), b is
        // rows × outputs; all strides stay within them.
        unsafe {
            matrixmultiply::sgemm(
                rows,
                layer.inputs,
                layer.outputs,
                1.0,
                a.as_ptr(),
                layer.inputs as isize,
                1,
                layer.weight.as_ptr(),
                1,
                layer.inputs as isize,
                1.0,
                b.as_mut_ptr(),
                layer.outputs as isize,
                1,
            );
        }
        if layer.activation == Activation::Relu {
            b.iter_mut().for_each(|v| *v = v.max(0.0));
        }
        std::mem::swap(a, b);
    }
}

/// Plain loops, one row at a time (compiled for baseline x86-64, as the default build is).
fn forward_loops(net: &Network, x: &[f32], rows: usize, out: &mut [f32]) {
    let (mut a, mut b) = ([0.0f32; 64], [0.0f32; 64]);
    for r in 0..rows {
        a[..13].copy_from_slice(&x[r * 13..(r + 1) * 13]);
        for layer in net.layers() {
            let rows = layer.weight.chunks_exact(layer.inputs);
            for ((y, w), bias) in b.iter_mut().zip(rows).zip(&layer.bias) {
                let dot: f32 = w.iter().zip(&a[..layer.inputs]).map(|(w, v)| w * v).sum();
                *y = layer.activation.apply(dot + bias);
            }
            std::mem::swap(&mut a, &mut b);
        }
        out[r * 6..(r + 1) * 6].copy_from_slice(&a[..6]);
    }
}

fn forward(c: &mut Criterion) {
    let net = policy();
    let mut group = c.benchmark_group("forward 13-64-64-6");
    for rows in [1usize, 100, 1_000, 10_000] {
        let x = inputs(rows);
        group.throughput(Throughput::Elements(rows as u64));
        let mut ws = Workspace::default();
        group.bench_with_input(BenchmarkId::new("vigil", rows), &rows, |b, &rows| {
            b.iter(|| black_box(net.forward_batch(black_box(&x), rows, &mut ws).unwrap()[0]))
        });
        let (mut a, mut bb) = (Vec::new(), Vec::new());
        group.bench_with_input(BenchmarkId::new("gemm", rows), &rows, |b, &rows| {
            b.iter(|| {
                forward_gemm(&net, black_box(&x), rows, &mut a, &mut bb);
                black_box(a[0])
            })
        });
        group.bench_with_input(BenchmarkId::new("matrixmultiply", rows), &rows, |b, &rows| {
            b.iter(|| {
                forward_matrixmultiply(&net, black_box(&x), rows, &mut a, &mut bb);
                black_box(a[0])
            })
        });
        let mut out = vec![0.0; rows * 6];
        group.bench_with_input(BenchmarkId::new("loops", rows), &rows, |b, &rows| {
            b.iter(|| {
                forward_loops(&net, black_box(&x), rows, &mut out);
                black_box(out[0])
            })
        });
    }
    group.finish();
    let x = inputs(1);
    let mut ws = Workspace::default();
    c.bench_function("forward_one 13-64-64-6", |b| {
        b.iter(|| black_box(net.forward_one(black_box(&x), &mut ws).unwrap()[0]))
    });
}

fn training_step(c: &mut Criterion) {
    let net = policy();
    let mut group = c.benchmark_group("forward+backward 13-64-64-6");
    for rows in [64usize, 2048] {
        let x = inputs(rows);
        let grad_out = vec![0.01f32; rows * 6];
        let mut tape = Tape::default();
        let mut grads = Gradients::zeros_like(&net);
        group.bench_with_input(BenchmarkId::from_parameter(rows), &rows, |b, &rows| {
            b.iter(|| {
                net.forward_train(black_box(&x), rows, &mut tape).unwrap();
                grads.zero();
                net.backward(&mut tape, &grad_out, &mut grads, None).unwrap();
                black_box(grads.layers[0].0[0])
            })
        });
    }
    group.finish();
}

/// Certified training's bound of a 10-row specification (p_left's: two forbidden actions ×
/// five comparisons) over 64 sub-boxes of a 13-input box, forward and backward, by IBP and by
/// CROWN-IBP — one property's share of an update.
fn spec_bounds(c: &mut Criterion) {
    let net = policy();
    let boxes = 64;
    let lo: Vec<f32> = (0..boxes * 13).map(|i| (i % 13) as f32 * 0.05).collect();
    let hi: Vec<f32> = lo.iter().map(|l| l + 0.1).collect();
    let mut spec = vec![0.0f32; 10 * 6];
    for (r, row) in spec.chunks_exact_mut(6).enumerate() {
        let (forbidden, other) = (r / 5, [1, 2, 3, 4, 5, 0][r % 5]);
        row[forbidden] -= 1.0;
        row[if other == forbidden { 5 } else { other }] += 1.0;
    }
    let grad = vec![0.01f32; boxes * 10];
    let mut group = c.benchmark_group("spec bounds 64 boxes x 10 rows");
    for method in [SpecBound::Interval, SpecBound::CrownInterval] {
        let mut tape = IntervalTape::default();
        let mut grads = Gradients::zeros_like(&net);
        group.bench_function(format!("{method:?}"), |b| {
            b.iter(|| {
                net.spec_lower_bounds(&lo, &hi, boxes, &spec, method, &mut tape).unwrap();
                net.spec_lower_bounds_backward(&mut tape, &grad, &mut grads).unwrap();
                black_box(grads.layers[0].0[0])
            })
        });
    }
    group.finish();
}

/// The machine's single-core sgemm rate on a large square product: the ceiling our small
/// products are compared against.
fn sgemm_peak(c: &mut Criterion) {
    let n = 512;
    let a = vec![1.0f32; n * n];
    let b = vec![0.5f32; n * n];
    let mut d = vec![0.0f32; n * n];
    let mut group = c.benchmark_group("sgemm");
    group.throughput(Throughput::Elements((2 * n * n * n) as u64)); // FLOPs
    group.bench_function("512^3 one thread", |bench| {
        bench.iter(|| {
            // SAFETY: all three buffers are n × n row-major.
            unsafe {
                gemm::gemm(
                    n,
                    n,
                    n,
                    d.as_mut_ptr(),
                    1,
                    n as isize,
                    false,
                    a.as_ptr(),
                    1,
                    n as isize,
                    b.as_ptr(),
                    1,
                    n as isize,
                    0.0,
                    1.0,
                    false,
                    false,
                    false,
                    gemm::Parallelism::None,
                );
            }
            black_box(d[0])
        })
    });
    group.finish();
}

criterion_group!(benches, forward, training_step, spec_bounds, sgemm_peak);
criterion_main!(benches);
