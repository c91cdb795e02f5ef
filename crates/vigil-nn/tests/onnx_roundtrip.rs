//! ONNX import/export against a real reader: exact round trips, onnxruntime on vigil's exports,
//! vigil's importer on the 45 ACAS Xu networks and on hand-built models (both compared with
//! onnxruntime), error messages, and robustness against corrupt bytes.
//!
//! The onnxruntime tests need `python3` with numpy, onnx and onnxruntime
//! (`pip install onnxruntime onnx numpy`); without them they fail, they do not skip. Set
//! `VIGIL_PYTHON` to use another interpreter.

use std::path::{Path, PathBuf};
use std::process::Command;

use rand_core::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use vigil_nn::{onnx, Activation, Init, Metadata, Network, NnError, Normalization};

/// Agreement required between vigil's forward pass and onnxruntime's (both float32).
const TOLERANCE: f32 = 1e-5;

fn manifest_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The repository's test data folder, `data/` (see `data/README.md`).
fn data_dir() -> PathBuf {
    let dir = manifest_dir().join("../../data");
    assert!(
        dir.is_dir(),
        "test data not found at {} (the repository's data/ folder)",
        dir.display()
    );
    dir
}

/// A fresh scratch directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("onnx_roundtrip").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// Runs `tests/onnx_check.py` with `args`; panics with a clear message if Python or its
/// packages are missing or the script fails.
fn python_check(args: &[&str]) {
    let python = std::env::var("VIGIL_PYTHON").unwrap_or_else(|_| "python3".into());
    let script = manifest_dir().join("tests/onnx_check.py");
    let out = Command::new(&python).arg(&script).args(args).output().unwrap_or_else(|e| {
        panic!(
            "cannot run `{python}` ({e}); this test needs python3 with onnxruntime, onnx and \
             numpy: pip install onnxruntime onnx numpy"
        )
    });
    assert!(
        out.status.success(),
        "{} {} failed ({}); it needs python3 with onnxruntime, onnx and numpy (pip install \
         onnxruntime onnx numpy)\nstdout:\n{}\nstderr:\n{}",
        script.display(),
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn write_f32(path: &Path, values: &[f32]) {
    let bytes: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    std::fs::write(path, bytes).unwrap();
}

fn read_f32(path: &Path) -> Vec<f32> {
    let bytes = std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    bytes.chunks_exact(4).map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])).collect()
}

/// Uniform in [lo, hi).
fn uniform(rng: &mut Xoshiro256PlusPlus, lo: f32, hi: f32) -> f32 {
    let u = (rng.next_u64() >> 40) as f32 / (1u64 << 24) as f32;
    lo + (hi - lo) * u
}

/// A random network with non-zero biases and optionally a normalisation.
fn network(sizes: &[usize], hidden: Activation, normalized: bool, seed: u64) -> Network {
    let init = match hidden {
        Activation::Tanh | Activation::Sigmoid => Init::Xavier,
        _ => Init::Orthogonal { gain: 2f32.sqrt() },
    };
    let mut net = Network::random(sizes, hidden, Activation::Identity, init, seed);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x5eed);
    for (_, bias) in net.layers_mut() {
        bias.iter_mut().for_each(|b| *b = uniform(&mut rng, -0.5, 0.5));
    }
    if !normalized {
        return net;
    }
    let n = sizes[0];
    let norm = Normalization {
        mean: (0..n).map(|_| uniform(&mut rng, -1.0, 1.0)).collect(),
        std: (0..n).map(|_| uniform(&mut rng, 0.2, 3.0)).collect(),
    };
    Network::with_normalization(net.layers().to_vec(), Some(norm)).unwrap()
}

/// The networks exported in these tests, by file stem.
fn exported_networks() -> Vec<(&'static str, Network)> {
    let mut policy = network(&[13, 64, 64, 6], Activation::Relu, false, 1);
    policy.metadata = Metadata {
        input_names: (0..13).map(|i| format!("obs_{i}")).collect(),
        output_names: ["left", "soft_left", "forward", "soft_right", "right", "stop"]
            .map(String::from)
            .to_vec(),
        description: "13-64-64-6 navigation policy".into(),
    };
    // Tanh on the output layer too.
    let tanh_out = network(&[4, 16, 3], Activation::Tanh, true, 4);
    let mut layers = tanh_out.layers().to_vec();
    layers.last_mut().unwrap().activation = Activation::Tanh;
    let tanh_out = Network::with_normalization(layers, tanh_out.normalization().cloned()).unwrap();
    // Sigmoid hidden layers and a Sigmoid output layer (a probability head).
    let sigmoid_out = network(&[4, 12, 2], Activation::Sigmoid, true, 8);
    let mut layers = sigmoid_out.layers().to_vec();
    layers.last_mut().unwrap().activation = Activation::Sigmoid;
    let sigmoid_out =
        Network::with_normalization(layers, sigmoid_out.normalization().cloned()).unwrap();
    vec![
        ("policy_13_64_64_6", policy),
        ("policy_13_64_64_6_normalized", network(&[13, 64, 64, 6], Activation::Relu, true, 2)),
        ("tanh_8_32_32_2", network(&[8, 32, 32, 2], Activation::Tanh, false, 3)),
        ("tanh_output_normalized", tanh_out),
        ("sigmoid_6_16_16_3", network(&[6, 16, 16, 3], Activation::Sigmoid, false, 5)),
        ("sigmoid_output_normalized", sigmoid_out),
        ("linear_5_1", network(&[5, 1], Activation::Identity, false, 6)),
        ("relu_deep_normalized", network(&[5, 50, 50, 50, 50, 5], Activation::Relu, true, 7)),
    ]
}

fn random_rows(rng: &mut Xoshiro256PlusPlus, rows: usize, n: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..rows * n).map(|_| uniform(rng, lo, hi)).collect()
}

/// Largest |ours - theirs| over all rows; `ours` is vigil's single-input forward.
fn max_diff(net: &Network, x: &[f32], theirs: &[f32], label: &str) -> f32 {
    let (n_in, n_out) = (net.inputs(), net.outputs());
    assert_eq!(theirs.len() * n_in, x.len() * n_out, "{label}: output size from onnxruntime");
    let mut worst = 0f32;
    for (row, expected) in x.chunks_exact(n_in).zip(theirs.chunks_exact(n_out)) {
        let ours = net.forward(row).unwrap();
        for (a, b) in ours.iter().zip(expected) {
            assert!(a.is_finite() && b.is_finite(), "{label}: non-finite output");
            worst = worst.max((a - b).abs());
        }
    }
    worst
}

#[test]
fn export_then_import_is_exact() {
    let dir = scratch("exact");
    for (name, net) in exported_networks() {
        let bytes = onnx::to_bytes(&net);
        let back = onnx::from_bytes(&bytes, Path::new(name)).unwrap();
        assert_eq!(back, net, "{name}: in-memory round trip");

        let path = dir.join(format!("{name}.onnx"));
        onnx::save(&net, &path).unwrap();
        let loaded = onnx::load(&path).unwrap();
        assert_eq!(loaded, net, "{name}: file round trip");
        let x = vec![0.25; net.inputs()];
        assert_eq!(loaded.forward(&x).unwrap(), net.forward(&x).unwrap());
        // Saving again over the file works and leaves no temporary file behind.
        onnx::save(&loaded, &path).unwrap();
    }
    let mut names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert!(names.iter().all(|n| n.ends_with(".onnx") && !n.starts_with('.')), "{names:?}");
    assert_eq!(names.len(), exported_networks().len());
}

#[test]
fn onnxruntime_agrees_with_our_exports() {
    let dir = scratch("exports");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let nets = exported_networks();
    let rows = 200;
    let mut manifest = Vec::new();
    let mut inputs = Vec::new();
    for (name, net) in &nets {
        let model = dir.join(format!("{name}.onnx"));
        onnx::save(net, &model).unwrap();
        let x = random_rows(&mut rng, rows, net.inputs(), -3.0, 3.0);
        let input = dir.join(format!("{name}.x.f32"));
        write_f32(&input, &x);
        manifest.push(serde_json::json!({
            "model": model, "input": input, "rows": rows,
            "output": dir.join(format!("{name}.y.f32")), "row_shape": null, "check": true,
        }));
        inputs.push(x);
    }
    let manifest_path = dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::json!({ "models": manifest }).to_string()).unwrap();
    python_check(&["eval", manifest_path.to_str().unwrap()]);

    let mut worst = 0f32;
    for ((name, net), x) in nets.iter().zip(&inputs) {
        let theirs = read_f32(&dir.join(format!("{name}.y.f32")));
        let diff = max_diff(net, x, &theirs, name);
        eprintln!("{name}: max |vigil - onnxruntime| = {diff:.3e}");
        assert!(diff < TOLERANCE, "{name}: max abs difference {diff} vs onnxruntime");
        worst = worst.max(diff);
    }
    eprintln!("vigil exports vs onnxruntime: max abs difference {worst:.3e}");
}

/// The ACAS Xu input domain (normalised): the union of the input boxes of the ten properties.
/// Outside it the outputs grow (to ~20 at ±0.7), and float32 rounding differences with them.
const ACAS_LO: [f32; 5] = [-0.3284229, -0.5, -0.5, -0.5, -0.5];
const ACAS_HI: [f32; 5] = [0.7004349, 0.5, 0.5, 0.5, 0.5];

#[test]
fn acasxu_networks_match_onnxruntime() {
    let data = data_dir();
    let onnx_dir = data.join("acasxu/onnx");
    let mut models: Vec<PathBuf> = std::fs::read_dir(&onnx_dir)
        .unwrap_or_else(|e| panic!("{}: {e}", onnx_dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "onnx"))
        .collect();
    models.sort();
    assert_eq!(models.len(), 45, "expected the 45 ACAS Xu networks in {}", onnx_dir.display());
    let nav = data.join("nav/random-13-64-64-6.onnx");
    models.push(nav.clone());

    let dir = scratch("acasxu");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(45);
    let rows = 100;
    let mut cases = Vec::new();
    let mut manifest = Vec::new();
    for (i, model) in models.iter().enumerate() {
        let net = onnx::load(model).unwrap_or_else(|e| panic!("{e}"));
        let is_nav = model == &nav;
        if is_nav {
            assert_eq!(net.shape_string(), "13 -> 64 -> 64 -> 6");
        } else {
            assert_eq!(net.shape_string(), "5 -> 50 -> 50 -> 50 -> 50 -> 50 -> 50 -> 5");
            let acts: Vec<Activation> = net.layers().iter().map(|l| l.activation).collect();
            assert_eq!(acts[..6], [Activation::Relu; 6]);
            assert_eq!(acts[6], Activation::Identity);
            // MATLAB's input `Sub` of a zero mean image becomes a normalisation.
            let norm = net.normalization().expect("the Sub becomes a normalisation");
            assert_eq!(norm.std, vec![1.0; 5]);
        }
        let x: Vec<f32> = if is_nav {
            random_rows(&mut rng, rows, 13, -1.0, 1.0)
        } else {
            (0..rows)
                .flat_map(|_| ACAS_LO.iter().zip(&ACAS_HI).map(|(&lo, &hi)| (lo, hi)))
                .map(|(lo, hi)| uniform(&mut rng, lo, hi))
                .collect()
        };
        let input = dir.join(format!("{i}.x.f32"));
        write_f32(&input, &x);
        let row_shape: Vec<usize> = if is_nav { vec![1, 13] } else { vec![1, 1, 1, 5] };
        manifest.push(serde_json::json!({
            "model": model, "input": input, "rows": rows,
            "output": dir.join(format!("{i}.y.f32")), "row_shape": row_shape, "check": false,
        }));
        cases.push((model.clone(), net, x, dir.join(format!("{i}.y.f32"))));
    }
    let manifest_path = dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::json!({ "models": manifest }).to_string()).unwrap();
    python_check(&["eval", manifest_path.to_str().unwrap()]);

    let (mut worst_acas, mut worst_model) = (0f32, String::new());
    for (model, net, x, output) in &cases {
        let label = model.file_name().unwrap().to_string_lossy().into_owned();
        let diff = max_diff(net, x, &read_f32(output), &label);
        assert!(diff < TOLERANCE, "{label}: max abs difference {diff} vs onnxruntime");
        if model == &nav {
            eprintln!("{label}: max |vigil - onnxruntime| = {diff:.3e} over {rows} inputs");
        } else if diff > worst_acas {
            (worst_acas, worst_model) = (diff, label);
        }
    }
    eprintln!(
        "ACAS Xu, 45 networks x {rows} inputs: max |vigil - onnxruntime| = {worst_acas:.3e} \
         ({worst_model})"
    );
}

#[test]
fn hand_built_models_match_onnxruntime() {
    let dir = scratch("zoo");
    python_check(&["zoo", dir.to_str().unwrap()]);
    let manifest: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("manifest.json")).unwrap()).unwrap();
    let models = manifest["models"].as_array().unwrap();
    let (mut supported, mut refused) = (0, 0);
    for entry in models {
        let name = entry["name"].as_str().unwrap();
        let model = Path::new(entry["model"].as_str().unwrap());
        let result = onnx::load(model);
        if let Some(expected) = entry.get("unsupported") {
            match result {
                Err(NnError::UnsupportedOnnx { op, node, .. }) => {
                    assert_eq!(op, expected["op"].as_str().unwrap(), "{name}");
                    assert_eq!(node, expected["node"].as_str().unwrap(), "{name}");
                }
                other => panic!("{name}: expected UnsupportedOnnx, got {other:?}"),
            }
            refused += 1;
            continue;
        }
        let net = result.unwrap_or_else(|e| panic!("{name}: {e}"));
        assert_eq!(net.inputs() as u64, entry["inputs"].as_u64().unwrap(), "{name}");
        assert_eq!(net.outputs() as u64, entry["outputs"].as_u64().unwrap(), "{name}");
        let x = read_f32(Path::new(entry["input"].as_str().unwrap()));
        let y = read_f32(Path::new(entry["output"].as_str().unwrap()));
        let diff = max_diff(&net, &x, &y, name);
        eprintln!("{name}: max |vigil - onnxruntime| = {diff:.3e}");
        assert!(diff < TOLERANCE, "{name}: max abs difference {diff} vs onnxruntime");
        // What vigil re-exports computes the same function.
        let again = onnx::from_bytes(&onnx::to_bytes(&net), model).unwrap();
        assert_eq!(again, net, "{name}: re-export");
        supported += 1;
    }
    assert_eq!((supported, refused), (6, 2));
}

/// A minimal protobuf writer, independent of vigil's message definitions, so that a model
/// written with onnx.proto's field numbers by hand checks the importer's decoding.
mod pb {
    pub fn varint(buf: &mut Vec<u8>, mut v: u64) {
        while v >= 0x80 {
            buf.push((v as u8) | 0x80);
            v >>= 7;
        }
        buf.push(v as u8);
    }
    pub fn int(buf: &mut Vec<u8>, field: u64, v: u64) {
        varint(buf, field << 3);
        varint(buf, v);
    }
    pub fn bytes(buf: &mut Vec<u8>, field: u64, data: &[u8]) {
        varint(buf, (field << 3) | 2);
        varint(buf, data.len() as u64);
        buf.extend_from_slice(data);
    }
    pub fn msg(field: u64, parts: &[Vec<u8>]) -> Vec<u8> {
        let mut buf = Vec::new();
        bytes(&mut buf, field, &parts.concat());
        buf
    }
    pub fn str(field: u64, s: &str) -> Vec<u8> {
        let mut buf = Vec::new();
        bytes(&mut buf, field, s.as_bytes());
        buf
    }
    pub fn num(field: u64, v: u64) -> Vec<u8> {
        let mut buf = Vec::new();
        int(&mut buf, field, v);
        buf
    }
}

/// `x [N, 2] -> MatMul(W [2, 2]) -> <op> -> y`, encoded field by field.
fn hand_encoded_model(op: &str, node_name: &str) -> Vec<u8> {
    use pb::*;
    let weight: Vec<u8> = [1.0f32, -2.0, 3.0, 0.5].iter().flat_map(|v| v.to_le_bytes()).collect();
    // TensorProto: dims = 1, data_type = 2, name = 8, raw_data = 9
    let tensor = msg(
        5,
        &[num(1, 2), num(1, 2), num(2, 1), str(8, "W"), {
            let mut b = Vec::new();
            bytes(&mut b, 9, &weight);
            b
        }],
    );
    // NodeProto: input = 1, output = 2, name = 3, op_type = 4
    let matmul = msg(1, &[str(1, "x"), str(1, "W"), str(2, "h"), str(3, "mm"), str(4, "MatMul")]);
    let second = msg(1, &[str(1, "h"), str(2, "y"), str(3, node_name), str(4, op)]);
    // ValueInfoProto: name = 1, type = 2 { tensor_type = 1 { elem_type = 1, shape = 2 {
    // dim = 1 { dim_value = 1 | dim_param = 2 } } } }
    let value = |field, name: &str| {
        let shape = msg(2, &[msg(1, &[str(2, "N")]), msg(1, &[num(1, 2)])]);
        msg(field, &[str(1, name), msg(2, &[msg(1, &[num(1, 1), shape])])])
    };
    // GraphProto: node = 1, name = 2, initializer = 5, input = 11, output = 12
    let graph = msg(7, &[matmul, second, str(2, "g"), tensor, value(11, "x"), value(12, "y")]);
    // ModelProto: ir_version = 1, graph = 7, opset_import = 8 { version = 2 }
    [num(1, 7), graph, msg(8, &[num(2, 13)])].concat()
}

/// One-sample graphs as `.nnet` converters write them, encoded field by field:
/// input `X [n_in]`, per layer `MatMul(W [out, in], h)` with the weight first, `Add` of the
/// bias and `Relu` between layers, output `[n_out]`. With `column`, `X` is reshaped to
/// `[n_in, 1]`, the biases are `[out, 1]` and the result is reshaped back to `[n_out]`. `X` is
/// declared with `declared_inputs` features (`net.inputs()` for a well-formed model).
fn nnet_style_model(net: &Network, column: bool, declared_inputs: usize) -> Vec<u8> {
    use pb::*;
    let tensor = |name: &str, dims: &[usize], data_type: u64, raw: Vec<u8>| {
        let mut parts: Vec<Vec<u8>> = dims.iter().map(|&d| num(1, d as u64)).collect();
        parts.push(num(2, data_type));
        parts.push(str(8, name));
        let mut b = Vec::new();
        bytes(&mut b, 9, &raw);
        parts.push(b);
        msg(5, &parts)
    };
    let floats = |v: &[f32]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let int64s = |v: &[i64]| v.iter().flat_map(|x| x.to_le_bytes()).collect::<Vec<u8>>();
    let node = |op: &str, name: &str, inputs: &[&str], output: &str| {
        let mut parts: Vec<Vec<u8>> = inputs.iter().map(|i| str(1, i)).collect();
        parts.extend([str(2, output), str(3, name), str(4, op)]);
        msg(1, &parts)
    };
    let value = |field, name: &str, dims: &[usize]| {
        let shape: Vec<Vec<u8>> = dims.iter().map(|&d| msg(1, &[num(1, d as u64)])).collect();
        msg(field, &[str(1, name), msg(2, &[msg(1, &[num(1, 1), msg(2, &shape)])])])
    };
    let (n_in, n_out) = (declared_inputs, net.outputs());
    let (mut nodes, mut inits) = (Vec::new(), Vec::new());
    let mut current = "X".to_string();
    if column {
        inits.push(tensor("col", &[2], 7, int64s(&[n_in as i64, 1])));
        nodes.push(node("Reshape", "to_column", &["X", "col"], "Xc"));
        current = "Xc".into();
    }
    let last = net.layers().len() - 1;
    for (i, layer) in net.layers().iter().enumerate() {
        let (w, b) = (format!("W{i}"), format!("B{i}"));
        inits.push(tensor(&w, &[layer.outputs, layer.inputs], 1, floats(&layer.weight)));
        let bias_dims: &[usize] = if column { &[layer.outputs, 1] } else { &[layer.outputs] };
        inits.push(tensor(&b, bias_dims, 1, floats(&layer.bias)));
        let m = format!("M{i}");
        let h = if i == last && !column { "y_out".to_string() } else { format!("H{i}") };
        nodes.push(node("MatMul", &format!("matmul{i}"), &[&w, &current], &m));
        nodes.push(node("Add", &format!("add{i}"), &[&m, &b], &h));
        current = h;
        if i < last {
            assert_eq!(layer.activation, Activation::Relu);
            let r = format!("R{i}");
            nodes.push(node("Relu", &format!("relu{i}"), &[&current], &r));
            current = r;
        }
    }
    if column {
        inits.push(tensor("flat", &[1], 7, int64s(&[-1])));
        nodes.push(node("Reshape", "to_vector", &[&current, "flat"], "y_out"));
    }
    let mut graph = nodes;
    graph.push(str(2, "nnet2onnx"));
    graph.extend(inits);
    graph.push(value(11, "X", &[n_in]));
    graph.push(value(12, "y_out", &[n_out]));
    [num(1, 7), msg(7, &graph), msg(8, &[num(2, 13)])].concat()
}

#[test]
fn rank_one_nnet_style_models_match_their_batched_twin_and_onnxruntime() {
    let dir = scratch("rank_one");
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(34);
    let rows = 200;
    let mut manifest = Vec::new();
    let mut cases = Vec::new();
    for (label, sizes, seed) in
        [("acas_like", &[5usize, 50, 50, 5][..], 34), ("small", &[4, 8, 3][..], 35)]
    {
        // The batched twin: vigil's own network, exported as [batch, n] with Gemm.
        let twin = network(sizes, Activation::Relu, false, seed);
        let exported = onnx::from_bytes(&onnx::to_bytes(&twin), Path::new("twin.onnx")).unwrap();
        assert_eq!(exported, twin, "{label}: batched twin");
        for column in [false, true] {
            let name = format!("{label}{}", if column { "_column" } else { "" });
            let model = dir.join(format!("{name}.onnx"));
            std::fs::write(&model, nnet_style_model(&twin, column, twin.inputs())).unwrap();
            let net = onnx::load(&model).unwrap_or_else(|e| panic!("{name}: {e}"));
            assert_eq!(net, twin, "{name}: the same network as the batched twin");
            let x = random_rows(&mut rng, rows, twin.inputs(), -2.0, 2.0);
            for row in x.chunks_exact(twin.inputs()) {
                assert_eq!(net.forward(row).unwrap(), exported.forward(row).unwrap(), "{name}");
            }
            let input = dir.join(format!("{name}.x.f32"));
            write_f32(&input, &x);
            let output = dir.join(format!("{name}.y.f32"));
            manifest.push(serde_json::json!({
                "model": model, "input": input, "rows": rows, "output": output,
                "row_shape": [twin.inputs()], "check": true,
            }));
            cases.push((name, net, x, output));
        }
    }
    let manifest_path = dir.join("manifest.json");
    std::fs::write(&manifest_path, serde_json::json!({ "models": manifest }).to_string()).unwrap();
    python_check(&["eval", manifest_path.to_str().unwrap()]);
    for (name, net, x, output) in &cases {
        let diff = max_diff(net, x, &read_f32(output), name);
        eprintln!("{name}: max |vigil - onnxruntime| = {diff:.3e} over {rows} inputs");
        assert!(diff < TOLERANCE, "{name}: max abs difference {diff} vs onnxruntime");
    }

    // W's inner dimension (5) mismatching X [4]: refused, naming the node.
    let net = network(&[5, 8, 3], Activation::Relu, false, 36);
    for column in [false, true] {
        let bad = nnet_style_model(&net, column, 4);
        let err = onnx::from_bytes(&bad, Path::new("bad.onnx")).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, NnError::Format { .. }), "{text}");
        assert!(
            text.starts_with("bad.onnx: node `matmul0` (MatMul): weight `W0` of shape [8, 5]"),
            "{text}"
        );
        let shape = if column { "[4, 1]" } else { "[4]" };
        assert!(text.contains(&format!("does not fit values of shape {shape}")), "{text}");
        assert!(text.contains("a vector [5] or a column [5, 1]"), "{text}");
    }
}

#[test]
fn independently_encoded_model_is_read() {
    let net = onnx::from_bytes(&hand_encoded_model("Relu", "act"), Path::new("hand.onnx")).unwrap();
    assert_eq!(net.layers().len(), 1);
    assert_eq!(net.layers()[0].weight, vec![1.0, 3.0, -2.0, 0.5]);
    assert_eq!(net.layers()[0].activation, Activation::Relu);
    // y = relu(W^T x): (1 + 3, -2 + 0.5)
    assert_eq!(net.forward(&[1.0, 1.0]).unwrap(), vec![4.0, 0.0]);
}

#[test]
fn errors_name_the_problem() {
    for (op, node) in [("Softplus", "squash"), ("Conv", "conv0")] {
        let err =
            onnx::from_bytes(&hand_encoded_model(op, node), Path::new("hand.onnx")).unwrap_err();
        let text = err.to_string();
        assert!(matches!(err, NnError::UnsupportedOnnx { .. }), "{text}");
        assert!(text.contains(&format!("`{op}` in node `{node}`")), "{text}");
        assert!(text.starts_with("hand.onnx: "), "{text}");
    }

    let garbage = b"definitely not a protobuf \xff\xff\xff";
    let err = onnx::from_bytes(garbage, Path::new("garbage.onnx")).unwrap_err();
    assert!(matches!(err, NnError::Format { .. }), "{err}");
    assert!(err.to_string().starts_with("garbage.onnx: not an ONNX model"), "{err}");

    let missing = scratch("errors").join("no_such_model.onnx");
    let err = onnx::load(&missing).unwrap_err();
    assert!(matches!(err, NnError::Io { .. }), "{err}");
    assert!(err.to_string().contains("no_such_model.onnx"), "{err}");

    let err = onnx::save(&exported_networks()[0].1, &missing.join("sub/x.onnx")).unwrap_err();
    assert!(matches!(err, NnError::Io { .. }), "{err}");
}

#[test]
fn corrupt_bytes_never_panic() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(99);
    let mut small = network(&[3, 4, 2], Activation::Tanh, true, 8);
    small.metadata.input_names = vec!["a".into(), "b".into(), "c".into()];
    let acas =
        std::fs::read(data_dir().join("acasxu/onnx/ACASXU_run2a_1_1_batch_2000.onnx")).unwrap();
    let bases = [onnx::to_bytes(&small), hand_encoded_model("Relu", "r"), acas];
    let (mut ok, mut err) = (0usize, 0usize);
    let mut check = |bytes: &[u8]| match onnx::from_bytes(bytes, Path::new("fuzz.onnx")) {
        Ok(net) => {
            // Whatever was accepted is a usable network.
            net.forward(&vec![0.5; net.inputs()]).unwrap();
            ok += 1;
        }
        Err(_) => err += 1,
    };
    for base in &bases {
        // Truncations (every prefix of the small models, 300 of the large one).
        let step = (base.len() / 300).max(1);
        for len in (0..base.len()).step_by(step) {
            check(&base[..len]);
        }
        // Random mutations: overwritten bytes, bit flips, insertions, deletions.
        for _ in 0..2000 {
            let mut bytes = base.clone();
            for _ in 0..1 + rng.next_u64() % 6 {
                let at = (rng.next_u64() % bytes.len() as u64) as usize;
                match rng.next_u64() % 4 {
                    0 => bytes[at] = rng.next_u64() as u8,
                    1 => bytes[at] ^= 1 << (rng.next_u64() % 8),
                    2 => bytes.insert(at, rng.next_u64() as u8),
                    _ => {
                        bytes.remove(at);
                    }
                }
                if bytes.is_empty() {
                    break;
                }
            }
            check(&bytes);
        }
    }
    // Pure garbage.
    for _ in 0..2000 {
        let len = (rng.next_u64() % 512) as usize;
        let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
        check(&bytes);
    }
    eprintln!("corrupt inputs: {ok} accepted, {err} refused, no panic");
    assert!(err > 0);
}
