//! The native model file: round trips, a real external reader (Python's `safetensors`), and
//! clear errors for bad files.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use vigil_nn::{Activation, Init, Metadata, Network, NnError, Normalization};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil-nn-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sample_network() -> Network {
    let base = Network::random(
        &[5, 16, 8, 3],
        Activation::Tanh,
        Activation::Identity,
        Init::Orthogonal { gain: 1.0 },
        11,
    );
    let norm =
        Normalization { mean: vec![0.1, 0.2, -0.3, 0.0, 1.0], std: vec![1.0, 2.0, 0.5, 3.0, 1.5] };
    let mut net = Network::with_normalization(base.layers().to_vec(), Some(norm)).unwrap();
    net.metadata = Metadata {
        input_names: (0..5).map(|i| format!("x{i}")).collect(),
        output_names: vec!["a".into(), "b".into(), "c".into()],
        description: "test network".into(),
    };
    net
}

#[test]
fn save_then_load_gives_the_same_network() {
    let dir = temp_dir("roundtrip");
    for net in [
        sample_network(),
        Network::random(&[13, 64, 64, 6], Activation::Relu, Activation::Identity, Init::Xavier, 2),
        Network::random(&[3, 5, 2], Activation::Sigmoid, Activation::Sigmoid, Init::Xavier, 3),
    ] {
        let path = dir.join("net.safetensors");
        vigil_nn::save(&net, &path).unwrap();
        assert_eq!(vigil_nn::load(&path).unwrap(), net);
    }
    let leftovers: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "temporary files left behind: {leftovers:?}");
}

/// Python's safetensors reader must see our tensors and header, and a numpy forward pass over
/// them must agree with ours.
#[test]
fn python_safetensors_reads_our_files() {
    let dir = temp_dir("python");
    let net = sample_network();
    let path = dir.join("net.safetensors");
    vigil_nn::save(&net, &path).unwrap();
    let x: Vec<f32> = (0..40).map(|i| (i as f32 * 0.7).sin()).collect();
    let ours: Vec<f32> = x.chunks(5).flat_map(|r| net.forward(r).unwrap()).collect();
    let script = r#"
import json, sys
import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file
path, xs = sys.argv[1], json.loads(sys.argv[2])
t = load_file(path)
with safe_open(path, framework="np") as f:
    header = json.loads(f.metadata()["vigil"])
x = (np.array(xs, dtype=np.float32).reshape(-1, 5) - t["normalization.mean"]) / t["normalization.std"]
for i, layer in enumerate(header["layers"]):
    x = x @ t[f"layers.{i}.weight"].T + t[f"layers.{i}.bias"]
    x = {"relu": lambda v: np.maximum(v, 0), "tanh": np.tanh, "sigmoid": lambda v: 1 / (1 + np.exp(-v)), "identity": lambda v: v}[layer["activation"]](x)
print(json.dumps({"y": x.reshape(-1).tolist(), "description": header["description"], "names": header["input_names"]}))
"#;
    let out = Command::new("python3")
        .args(["-c", script, path.to_str().unwrap(), &serde_json::to_string(&x).unwrap()])
        .output()
        .expect("python3 must be installed (CI: pip install safetensors numpy)");
    assert!(
        out.status.success(),
        "python safetensors reader failed (pip install safetensors numpy):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["description"], "test network");
    assert_eq!(v["names"][4], "x4");
    let theirs: Vec<f32> =
        v["y"].as_array().unwrap().iter().map(|f| f.as_f64().unwrap() as f32).collect();
    assert_eq!(theirs.len(), ours.len());
    let max = ours.iter().zip(&theirs).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
    assert!(max < 1e-5, "max abs difference {max}");
}

fn expect_format_error(bytes: &[u8], needle: &str) {
    let path = Path::new("bad.safetensors");
    match vigil_nn::safetensors_io::from_bytes(bytes, path) {
        Err(e @ NnError::Format { .. }) => {
            let msg = e.to_string();
            assert!(msg.starts_with("bad.safetensors: ") && msg.contains(needle), "{msg}");
        }
        other => panic!("expected a format error containing {needle:?}, got {other:?}"),
    }
}

fn raw_file(tensors: &[(&str, Vec<usize>, Vec<f32>)], header: Option<&str>) -> Vec<u8> {
    let data: Vec<(String, Vec<usize>, Vec<u8>)> = tensors
        .iter()
        .map(|(n, s, v)| {
            (n.to_string(), s.clone(), v.iter().flat_map(|f| f.to_le_bytes()).collect())
        })
        .collect();
    let views = data.iter().map(|(n, s, b)| {
        (
            n.clone(),
            safetensors::tensor::TensorView::new(safetensors::Dtype::F32, s.clone(), b).unwrap(),
        )
    });
    let meta = header.map(|h| HashMap::from([("vigil".to_string(), h.to_string())]));
    safetensors::serialize(views, meta).unwrap()
}

#[test]
fn bad_files_get_clear_errors() {
    expect_format_error(b"not a safetensors file at all", "not a valid safetensors file");
    expect_format_error(
        &raw_file(&[("w", vec![2], vec![1.0, 2.0])], None),
        "no `vigil` metadata entry",
    );
    expect_format_error(&raw_file(&[], Some("{ not json")), "metadata entry `vigil`");
    let header = r#"{"format_version":1,"layers":[{"inputs":2,"outputs":1,"activation":"relu"}],"normalized_inputs":false}"#;
    expect_format_error(
        &raw_file(&[("layers.0.weight", vec![1, 2], vec![1.0, 2.0])], Some(header)),
        "missing tensor `layers.0.bias`",
    );
    expect_format_error(
        &raw_file(
            &[
                ("layers.0.weight", vec![2, 1], vec![1.0, 2.0]),
                ("layers.0.bias", vec![1], vec![0.0]),
            ],
            Some(header),
        ),
        "shape [2, 1], expected [1, 2]",
    );
    let bad_act = header.replace("relu", "softplus");
    expect_format_error(&raw_file(&[], Some(&bad_act)), "unknown variant `softplus`");
    expect_format_error(
        &raw_file(&[], Some(&header.replace(":1,", ":7,"))),
        "format_version 7 is not supported",
    );
    // Truncations of a valid file never panic.
    let good = vigil_nn::safetensors_io::to_bytes(&sample_network());
    for cut in (0..good.len()).step_by(7) {
        assert!(vigil_nn::safetensors_io::from_bytes(&good[..cut], Path::new("cut.safetensors"))
            .is_err());
    }
}

#[test]
fn missing_files_and_unknown_extensions_name_the_path() {
    let err = vigil_nn::load(Path::new("/nonexistent/policy.safetensors")).unwrap_err().to_string();
    assert!(
        err.contains("/nonexistent/policy.safetensors") && err.contains("No such file"),
        "{err}"
    );
    let err = vigil_nn::load(Path::new("policy.pt")).unwrap_err().to_string();
    assert!(
        err.contains("policy.pt") && err.contains("expected a .safetensors or .onnx file"),
        "{err}"
    );
    let err = vigil_nn::save(&sample_network(), Path::new("/nonexistent/dir/x.safetensors"))
        .unwrap_err()
        .to_string();
    assert!(err.contains("/nonexistent/dir/x.safetensors"), "{err}");
}
