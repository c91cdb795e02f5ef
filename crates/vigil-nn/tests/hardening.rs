//! Issue 9, vigil-nn: non-finite parameters refused by every loader, output files written
//! atomically unless they are special files.

use std::path::{Path, PathBuf};
use vigil_nn::{onnx, safetensors_io, Activation, Init, Network, Normalization};

fn net() -> Network {
    Network::random(&[3, 4, 2], Activation::Relu, Activation::Identity, Init::Xavier, 1)
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("vigil-nn-hardening-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// The network with parameter `(layer, weight index or bias)` set to `v`, as file bytes.
fn poisoned(layer: usize, weight: Option<usize>, v: f32) -> Network {
    let mut n = net();
    let (w, b) = n.layers_mut().nth(layer).unwrap();
    match weight {
        Some(i) => w[i] = v,
        None => b[0] = v,
    }
    n
}

#[test]
fn safetensors_with_a_non_finite_parameter_is_refused_naming_it() {
    let path = Path::new("nan.safetensors");
    for (layer, weight, v, needle) in [
        (0, Some(5), f32::NAN, "layer 0 weight [1, 2] (output 1, input 2) is NaN"),
        (1, Some(0), f32::INFINITY, "layer 1 weight [0, 0] (output 0, input 0) is inf"),
        (1, None, f32::NAN, "layer 1 bias [0] is NaN"),
    ] {
        let bytes = safetensors_io::to_bytes(&poisoned(layer, weight, v));
        let msg = safetensors_io::from_bytes(&bytes, path).unwrap_err().to_string();
        assert!(msg.starts_with("nan.safetensors: "), "{msg}");
        assert!(msg.contains(needle), "{msg}");
        // ONNX refuses the same network.
        let bytes = onnx::to_bytes(&poisoned(layer, weight, v));
        assert!(onnx::from_bytes(&bytes, Path::new("nan.onnx")).is_err());
    }
}

/// `bytes` (a safetensors file) with tensor `name` replaced by `values` (same shape).
fn with_tensor(bytes: &[u8], name: &str, values: &[f32]) -> Vec<u8> {
    use safetensors::{tensor::TensorView, SafeTensors};
    let file = SafeTensors::deserialize(bytes).unwrap();
    let (_, meta) = SafeTensors::read_metadata(bytes).unwrap();
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = file
        .tensors()
        .into_iter()
        .map(|(n, t)| (n.clone(), t.shape().to_vec(), t.data().to_vec()))
        .collect();
    let t = tensors.iter_mut().find(|t| t.0 == name).unwrap();
    t.2 = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let views = tensors.iter().map(|(n, shape, data)| {
        (n.clone(), TensorView::new(safetensors::Dtype::F32, shape.clone(), data).unwrap())
    });
    safetensors::serialize(views, meta.metadata().clone()).unwrap()
}

#[test]
fn non_finite_normalisation_is_refused_on_load() {
    let layers = net().layers().to_vec();
    for (mean, std, needle) in [
        (f32::NAN, 1.0, "normalisation mean of input 1 is NaN"),
        (0.0, f32::INFINITY, "normalisation std of input 1 is inf"),
        (0.0, 0.0, "normalisation std of input 1 is 0"),
    ] {
        // Built by hand past the constructor's check, as a corrupt file would be.
        let good = Network::with_normalization(
            layers.clone(),
            Some(Normalization { mean: vec![0.0; 3], std: vec![1.0; 3] }),
        )
        .unwrap();
        let bytes = with_tensor(
            &with_tensor(&safetensors_io::to_bytes(&good), "normalization.mean", &[0.0, mean, 0.0]),
            "normalization.std",
            &[1.0, std, 1.0],
        );
        let msg =
            safetensors_io::from_bytes(&bytes, Path::new("n.safetensors")).unwrap_err().to_string();
        assert!(msg.contains(needle), "{msg}");
        let direct = Network::with_normalization(
            layers.clone(),
            Some(Normalization { mean: vec![0.0, mean, 0.0], std: vec![1.0, std, 1.0] }),
        );
        assert!(direct.unwrap_err().to_string().contains(needle));
    }
}

#[test]
fn the_constructor_is_the_gate() {
    let mut layers = net().layers().to_vec();
    layers[0].weight[3] = f32::NEG_INFINITY;
    let err = Network::new(layers).unwrap_err().to_string();
    assert!(err.starts_with("invalid parameter: layer 0 weight [1, 0]"), "{err}");
}

#[cfg(unix)]
#[test]
fn write_output_is_atomic_for_files_and_direct_for_special_files() {
    use std::os::unix::fs::{symlink, FileTypeExt};
    // A new file and a regular file: written (atomically: no temporary left behind).
    let file = scratch("out.txt");
    vigil_nn::write_output(&file, b"one").unwrap();
    vigil_nn::write_output(&file, b"two").unwrap();
    assert_eq!(std::fs::read(&file).unwrap(), b"two");
    let dir = file.parent().unwrap();
    let leftovers: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().contains(".tmp"))
        .collect();
    assert!(leftovers.is_empty(), "{leftovers:?}");

    // A symlink to a regular file: written through, so the link stays a link.
    let link = scratch("link.txt");
    let _ = std::fs::remove_file(&link);
    symlink(&file, &link).unwrap();
    vigil_nn::write_output(&link, b"three").unwrap();
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink());
    assert_eq!(std::fs::read(&file).unwrap(), b"three");

    // A device: written to, not replaced.
    vigil_nn::write_output(Path::new("/dev/null"), b"into the void").unwrap();
    assert!(std::fs::metadata("/dev/null").unwrap().file_type().is_char_device());

    // A FIFO: written to (a reader thread drains it), still a FIFO afterwards.
    let fifo = scratch("fifo");
    let _ = std::fs::remove_file(&fifo);
    let status = std::process::Command::new("mkfifo").arg(&fifo).status();
    if status.is_ok_and(|s| s.success()) {
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read(fifo).unwrap())
        };
        vigil_nn::write_output(&fifo, b"through the pipe").unwrap();
        assert_eq!(reader.join().unwrap(), b"through the pipe");
        assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo());
    }

    // A directory is an error, not replaced.
    let err = vigil_nn::write_output(dir, b"x").unwrap_err().to_string();
    assert!(err.contains("directory"), "{err}");
    assert!(dir.is_dir());
}
