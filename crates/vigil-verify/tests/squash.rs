//! Tanh and Sigmoid networks, tested like the ReLU path (`soundness.rs`): on random networks
//! and boxes the sound bounds of every output, the certificates and whole runs' violation
//! bounds contain the sampled truth; analytic properties are answered unsat and sat; and
//! ONNX files with Tanh and Sigmoid layers, written by vigil and checked against onnxruntime,
//! are read and verified.

mod common;

use common::*;
use rand_core::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use std::path::PathBuf;
use std::process::Command;
use vigil_nn::{Activation, Dense, Network};
use vigil_spec::{BoxRegion, Conjunction, Halfspace, OutputRegion, Property};
use vigil_verify::{verify, Decision, Method, Options, Problem, Verdict};

const SQUASHES: [Activation; 2] = [Activation::Tanh, Activation::Sigmoid];

/// One disjunct `y_o ≤ 0` per output: the constraint rows are the outputs themselves, so
/// their bounds are the verifier's bounds of each output.
fn outputs_region(outputs: usize) -> OutputRegion {
    let disjuncts = (0..outputs)
        .map(|o| {
            let mut coeffs = vec![0.0; outputs];
            coeffs[o] = 1.0;
            Conjunction { rows: vec![Halfspace { coeffs, rhs: 0.0 }] }
        })
        .collect();
    OutputRegion::new(outputs, disjuncts).unwrap()
}

/// A random network with `act` hidden layers; with `squashed_output` the output layer uses it
/// too (so the property rows become a layer of their own).
fn squash_net(sizes: &[usize], seed: u64, act: Activation, squashed_output: bool) -> Network {
    let net = random_net_with(sizes, seed, act);
    if !squashed_output {
        return net;
    }
    let mut layers = net.layers().to_vec();
    layers.last_mut().unwrap().activation = act;
    Network::new(layers).unwrap()
}

/// A random box of `inputs` dimensions, half-width up to `scale` (one dimension sometimes
/// fixed).
fn random_box(inputs: usize, scale: f64, rng: &mut Xoshiro256PlusPlus) -> (Vec<f64>, Vec<f64>) {
    let (mut lo, mut hi) = (Vec::new(), Vec::new());
    for i in 0..inputs {
        let c = 2.0 * uniform(rng) - 1.0;
        let w = if i == 0 && uniform(rng) < 0.2 { 0.0 } else { scale * (0.01 + uniform(rng)) };
        lo.push(c - w);
        hi.push(c + w);
    }
    (lo, hi)
}

/// Per box: the bounds of every output and of every random row contain the sampled values,
/// and no sampled point contradicts a certificate; certified fractions do not exceed the
/// sampled ones (up to sampling noise).
fn check_box(seed: u64, act: Activation, method: Method, decision: bool) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let inputs = 1 + (uniform(&mut rng) * 4.0) as usize;
    let hidden = 2 + (uniform(&mut rng) * 8.0) as usize;
    let depth = 1 + (uniform(&mut rng) * 3.0) as usize;
    let outputs = 1 + (uniform(&mut rng) * 3.0) as usize;
    let mut sizes = vec![inputs];
    sizes.extend(std::iter::repeat_n(hidden, depth));
    sizes.push(outputs);
    let squashed_output = uniform(&mut rng) < 0.3;
    let net = squash_net(&sizes, seed ^ 0xABCD, act, squashed_output);
    // Boxes from narrow to very wide (saturating most units).
    let scale = [0.05, 0.5, 3.0, 50.0][(seed % 4) as usize];
    let (lo, hi) = random_box(inputs, scale, &mut rng);
    let opts = Options { method, stop_at_decision: decision, ..Options::default() };
    for which in 0..2 {
        let region =
            if which == 0 { outputs_region(outputs) } else { random_region(outputs, &mut rng) };
        let prop = Property::new("random", BoxRegion::new(lo.clone(), hi.clone()).unwrap(), region);
        let problem = Problem::new(&net, &prop).unwrap();
        let (rlo, rhi) = problem.root_box();
        let cert = problem.certify(&rlo, &rhi, &opts);
        let n = 300;
        let (mut safe_hits, mut unsafe_hits) = (0usize, 0usize);
        for q in 0..n + n / 4 {
            let boundary = q >= n;
            let x: Vec<f64> = (0..rlo.len())
                .map(|i| {
                    let u = uniform(&mut rng);
                    let u = if boundary && uniform(&mut rng) < 0.5 { u.round() } else { u };
                    rlo[i] + (rhi[i] - rlo[i]) * u
                })
                .collect();
            let unsafe_here = problem.unsafety_at(&x) <= 0.0;
            match cert.at(&x) {
                Decision::Unsafe => {
                    assert!(unsafe_here, "{act:?} seed {seed}: {x:?} certified unsafe but safe");
                    unsafe_hits += usize::from(!boundary);
                }
                Decision::Safe => {
                    assert!(!unsafe_here, "{act:?} seed {seed}: {x:?} certified safe but unsafe");
                    safe_hits += usize::from(!boundary);
                }
                Decision::Undecided => {}
            }
            let g = problem.rows_at_point(&x);
            for (r, &gr) in g.iter().enumerate() {
                assert!(
                    cert.row_lower[r] <= gr && gr <= cert.row_upper[r],
                    "{act:?} seed {seed} ({method:?}): row {r} = {gr} outside [{}, {}]",
                    cert.row_lower[r],
                    cert.row_upper[r]
                );
            }
        }
        // The f64 truth the bounds are checked against is the network: at the box centre the
        // rows of the outputs' region are the float32 forward pass's outputs.
        if which == 0 {
            let centre: Vec<f64> = (0..lo.len()).map(|i| 0.5 * (lo[i] + hi[i])).collect();
            let free: Vec<f64> =
                (0..lo.len()).filter(|&i| lo[i] < hi[i]).map(|i| centre[i]).collect();
            let g = problem.rows_at_point(&free);
            let x32: Vec<f32> = centre.iter().map(|&v| v as f32).collect();
            let y = net.forward(&x32).unwrap();
            for o in 0..outputs {
                let tol = 1e-4 * (1.0 + g[o].abs());
                assert!((g[o] - y[o] as f64).abs() < tol, "{act:?} seed {seed}: {g:?} vs {y:?}");
            }
        }
        let (fs, fu) = (safe_hits as f64 / n as f64, unsafe_hits as f64 / n as f64);
        assert!(
            cert.safe_fraction <= fs + 0.12,
            "{act:?} seed {seed}: safe {} vs {fs}",
            cert.safe_fraction
        );
        assert!(
            cert.unsafe_fraction <= fu + 0.12,
            "{act:?} seed {seed}: unsafe {} vs {fu}",
            cert.unsafe_fraction
        );
    }
}

#[test]
fn squash_bounds_contain_sampled_outputs() {
    for act in SQUASHES {
        for seed in 0..150u64 {
            check_box(seed, act, Method::Linear, false);
            check_box(seed, act, Method::Linear, true);
            check_box(seed, act, Method::Interval, false);
        }
    }
}

/// Linear bounds are at least as tight as interval bounds here (they are intersected), and on
/// narrow boxes strictly tighter for most networks: the relaxation is not a constant.
#[test]
fn linear_bounds_beat_intervals_on_squash_networks() {
    for act in SQUASHES {
        let mut tighter = 0;
        for seed in 0..40u64 {
            let net = squash_net(&[3, 8, 8, 2], seed, act, false);
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
            let (lo, hi) = random_box(3, 0.2, &mut rng);
            let prop = Property::new("o", BoxRegion::new(lo, hi).unwrap(), outputs_region(2));
            let problem = Problem::new(&net, &prop).unwrap();
            let (rlo, rhi) = problem.root_box();
            let width = |m| {
                let c = problem.certify(&rlo, &rhi, &Options { method: m, ..Options::default() });
                (0..2).map(|r| c.row_upper[r] - c.row_lower[r]).sum::<f64>()
            };
            let (lin, int) = (width(Method::Linear), width(Method::Interval));
            assert!(lin <= int, "{act:?} seed {seed}: linear {lin} vs interval {int}");
            tighter += usize::from(lin < 0.9 * int);
        }
        assert!(tighter >= 30, "{act:?}: linear bounds tighter on only {tighter}/40 boxes");
    }
}

/// Whole runs (3 → 8 → 8 → 2 networks) bound the sampled violation, an `unsat` has no unsafe
/// sample and a counterexample is unsafe in the float32 network.
#[test]
fn whole_squash_runs_bound_the_sampled_violation() {
    for act in SQUASHES {
        let (mut sat, mut unsat) = (0, 0);
        for seed in 0..30u64 {
            let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7a4);
            let net = squash_net(&[3, 8, 8, 2], seed, act, seed % 5 == 0);
            let lo: Vec<f64> = (0..3).map(|_| -uniform(&mut rng)).collect();
            let hi: Vec<f64> = (0..3).map(|_| uniform(&mut rng)).collect();
            let prop =
                Property::new("r", BoxRegion::new(lo, hi).unwrap(), random_region(2, &mut rng));
            let problem = Problem::new(&net, &prop).unwrap();
            let opts =
                Options { max_boxes: Some(2000), timeout: 30.0, gap: 0.0, ..Options::default() };
            let r = problem.verify(&opts).unwrap();
            let d = problem.verify(&Options { stop_at_decision: true, ..opts.clone() }).unwrap();
            let (rlo, rhi) = problem.root_box();
            let n = 20_000u64;
            let mut k = 0u64;
            for _ in 0..n {
                let x: Vec<f64> = (0..rlo.len())
                    .map(|i| rlo[i] + (rhi[i] - rlo[i]) * uniform(&mut rng))
                    .collect();
                k += u64::from(problem.unsafety_at(&x) <= 0.0);
            }
            let (plo, phi) = vigil_spec::clopper_pearson(k, n, 0.9999).unwrap();
            let v = &r.violation;
            assert!(
                v.lower <= phi && plo <= v.upper,
                "{act:?} seed {seed}: [{plo}, {phi}] vs {v:?}"
            );
            for rep in [&r, &d] {
                if rep.verdict == Verdict::Unsat {
                    assert_eq!(k, 0, "{act:?} seed {seed}: unsat but a sample is unsafe");
                    unsat += 1;
                }
                if let Some(c) = &rep.counterexample {
                    assert!(prop.input.contains(&c.inputs));
                    assert!(prop.unsafe_region.contains(&net.forward(&c.inputs).unwrap()));
                    sat += 1;
                }
            }
            use Verdict::Unknown;
            assert!(r.verdict == d.verdict || r.verdict == Unknown || d.verdict == Unknown);
        }
        assert!(sat > 0 && unsat > 0, "{act:?}: sat {sat}, unsat {unsat}");
    }
}

/// `y = f(2x − 0.5) + 0.5·f(x)` on `x ∈ [−1, 1]` is increasing (a positive combination of
/// increasing functions), so its maximum is `f(1.5) + 0.5·f(1)`: "y ≥ max + 0.01" is unsat,
/// "y ≥ max − 0.01" is sat with counterexamples near `x = 1`, and the violation is `(1 − x*)/2`
/// where `y(x*) = max − 0.01`.
#[test]
fn analytic_squash_properties_are_answered() {
    for act in SQUASHES {
        let f = |z: f64| act.apply_f64(z);
        let l1 = Dense::new(1, 2, vec![2.0, 1.0], vec![-0.5, 0.0], act).unwrap();
        let l2 = Dense::new(2, 1, vec![1.0, 0.5], vec![0.0], Activation::Identity).unwrap();
        let net = Network::new(vec![l1, l2]).unwrap();
        let g = |x: f64| f(2.0 * x - 0.5) + 0.5 * f(x);
        let max = g(1.0);
        // Unsafe when y ≥ c, i.e. −y ≤ −c.
        let at_least = |c: f64| {
            let region = OutputRegion::new(
                1,
                vec![Conjunction { rows: vec![Halfspace { coeffs: vec![-1.0], rhs: -c }] }],
            )
            .unwrap();
            Property::new("max", BoxRegion::new(vec![-1.0], vec![1.0]).unwrap(), region)
        };
        let opts = Options { timeout: 60.0, ..Options::default() };
        let r = verify(&net, &at_least(max + 0.01), &opts).unwrap();
        assert_eq!(r.verdict, Verdict::Unsat, "{act:?}: {r:?}");
        assert_eq!(r.violation.upper, 0.0, "{act:?}");
        let r = verify(&net, &at_least(max - 0.01), &opts).unwrap();
        assert_eq!(r.verdict, Verdict::Sat, "{act:?}: {r:?}");
        let c = r.counterexample.as_ref().unwrap();
        assert!(c.inputs[0] > 0.9, "{act:?}: {c:?}");
        let y = net.forward(&c.inputs).unwrap()[0] as f64;
        assert!(y >= max - 0.01 - 1e-6, "{act:?}: y = {y}");
        // x* by bisection on the increasing function.
        let (mut a, mut b) = (-1.0, 1.0);
        for _ in 0..60 {
            let m = 0.5 * (a + b);
            if g(m) >= max - 0.01 {
                b = m;
            } else {
                a = m;
            }
        }
        let truth = (1.0 - b) / 2.0;
        let r = verify(&net, &at_least(max - 0.01), &Options { gap: 1e-3, ..opts }).unwrap();
        let v = &r.violation;
        assert!(
            v.lower <= truth && truth <= v.upper && v.upper - v.lower <= 1.1e-3,
            "{act:?}: {truth} vs {v:?}"
        );
    }
}

fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("squash").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// onnxruntime's outputs of the model at `path` on the rows of `x` (float32, `n_in` each).
fn onnxruntime(path: &std::path::Path, x: &[f32], n_in: usize) -> Vec<f32> {
    let script = r#"
import json, sys
import numpy as np
import onnx
import onnxruntime as ort
path, n_in, xs = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
onnx.checker.check_model(onnx.load(path), full_check=True)
options = ort.SessionOptions()
options.intra_op_num_threads = 1
options.inter_op_num_threads = 1
sess = ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])
x = np.array(xs, dtype=np.float32).reshape(-1, n_in)
y = sess.run(None, {sess.get_inputs()[0].name: x})[0]
print(json.dumps([float(v) for v in y.reshape(-1)]))
"#;
    let python = std::env::var("VIGIL_PYTHON").unwrap_or_else(|_| "python3".into());
    let xs = format!("[{}]", x.iter().map(|v| format!("{v:e}")).collect::<Vec<_>>().join(","));
    let out = Command::new(&python)
        .args(["-c", script, path.to_str().unwrap(), &n_in.to_string(), &xs])
        .output()
        .unwrap_or_else(|e| {
            panic!("cannot run `{python}` ({e}); this test needs python3 with onnx and onnxruntime")
        });
    assert!(
        out.status.success(),
        "onnxruntime check failed (pip install onnxruntime onnx numpy):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    text.trim()
        .trim_matches(|c| c == '[' || c == ']')
        .split(',')
        .map(|v| v.trim().parse::<f64>().unwrap() as f32)
        .collect()
}

/// No VNN-COMP Tanh or Sigmoid network is in `data/`, so vigil writes a 5 → 16 → 16 → 3 Tanh
/// and a Sigmoid one (Sigmoid output layer too) to ONNX; onnxruntime must agree with vigil's
/// forward pass on what vigil reads back, and properties on it are answered: unsat far from
/// the outputs, sat at the box centre, and violation bounds that contain the sampled truth.
#[test]
fn squash_onnx_networks_are_read_and_verified() {
    let dir = scratch("onnx");
    for (act, name) in [(Activation::Tanh, "tanh"), (Activation::Sigmoid, "sigmoid")] {
        let net = squash_net(&[5, 16, 16, 3], 77, act, act == Activation::Sigmoid);
        let path = dir.join(format!("{name}_5_16_16_3.onnx"));
        vigil_nn::onnx::save(&net, &path).unwrap();
        let read = vigil_nn::onnx::load(&path).unwrap();
        assert_eq!(read, net, "{name}: ONNX round trip");
        assert_eq!(read.layers()[0].activation, act);
        // onnxruntime on random inputs.
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
        let x: Vec<f32> = (0..40 * 5).map(|_| (4.0 * uniform(&mut rng) - 2.0) as f32).collect();
        let theirs = onnxruntime(&path, &x, 5);
        let ours: Vec<f32> = x.chunks(5).flat_map(|row| read.forward(row).unwrap()).collect();
        assert_eq!(ours.len(), theirs.len());
        let diff = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0f32, f32::max);
        assert!(diff < 1e-5, "{name}: max |vigil − onnxruntime| = {diff}");

        // Properties on a box around a point.
        let centre = [0.3f32, -0.2, 0.5, 0.1, -0.4];
        let y0 = read.forward(&centre).unwrap();
        let lo: Vec<f64> = centre.iter().map(|&c| c as f64 - 0.05).collect();
        let hi: Vec<f64> = centre.iter().map(|&c| c as f64 + 0.05).collect();
        let below = |rhs: f64| below_property(lo.clone(), hi.clone(), 3, rhs);
        let opts = Options { timeout: 60.0, max_boxes: Some(20_000), ..Options::default() };
        let r = verify(&read, &below(y0[0] as f64 - 0.5), &opts).unwrap();
        assert_eq!(r.verdict, Verdict::Unsat, "{name}: {r:?}");
        let r = verify(&read, &below(y0[0] as f64 + 1e-3), &opts).unwrap();
        assert_eq!(r.verdict, Verdict::Sat, "{name}: {r:?}");
        // An arg-max property: sound violation bounds contain the sampled fraction.
        let prop = argmax_property(lo.clone(), hi.clone(), 3, 0);
        let problem = Problem::new(&read, &prop).unwrap();
        let r = problem.verify(&Options { gap: 0.0, max_boxes: Some(3000), ..opts }).unwrap();
        let (rlo, rhi) = problem.root_box();
        let n = 20_000u64;
        let mut k = 0u64;
        for _ in 0..n {
            let x: Vec<f64> =
                (0..rlo.len()).map(|i| rlo[i] + (rhi[i] - rlo[i]) * uniform(&mut rng)).collect();
            k += u64::from(problem.unsafety_at(&x) <= 0.0);
        }
        let (plo, phi) = vigil_spec::clopper_pearson(k, n, 0.9999).unwrap();
        let v = &r.violation;
        assert!(v.lower <= phi && plo <= v.upper, "{name}: sampled [{plo}, {phi}] vs {v:?}");
    }
}
