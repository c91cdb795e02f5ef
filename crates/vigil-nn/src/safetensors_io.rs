//! vigil's native model file: safetensors with the architecture in a JSON metadata entry.
//!
//! Tensors are `layers.{i}.weight` (`[outputs, inputs]`, PyTorch's layout), `layers.{i}.bias`
//! (`[outputs]`) and, when the network normalises its inputs, `normalization.mean` and
//! `normalization.std` (`[inputs]`), all F32 little-endian. The metadata key `vigil` holds
//! [`Header`] as JSON: format version, layer sizes and activations, input/output names and a
//! description. Files open in any safetensors reader (e.g. `safetensors.torch.load_file`).

use crate::network::{Activation, Dense, Metadata, Network, Normalization};
use crate::NnError;
use safetensors::{Dtype, SafeTensors};
use std::collections::HashMap;
use std::path::Path;

/// Current version of the metadata header.
pub const FORMAT_VERSION: u32 = 1;
/// The metadata key holding the JSON header.
pub const METADATA_KEY: &str = "vigil";

/// The JSON header stored under [`METADATA_KEY`]: the architecture the tensors need.
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// [`FORMAT_VERSION`] of the writer.
    pub format_version: u32,
    /// Sizes and activation of each layer, input side first.
    pub layers: Vec<LayerHeader>,
    /// Whether `normalization.mean` and `normalization.std` tensors are present.
    pub normalized_inputs: bool,
    /// Input/output names and description (flattened into the header object).
    #[serde(flatten)]
    pub metadata: Metadata,
}

/// One layer of [`Header::layers`].
#[derive(Debug, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LayerHeader {
    /// Input width.
    pub inputs: usize,
    /// Output width.
    pub outputs: usize,
    /// Applied after the layer's affine map.
    pub activation: Activation,
}

fn f32_bytes(values: &[f32]) -> Vec<u8> {
    values.iter().flat_map(|v| v.to_le_bytes()).collect()
}

/// Serialises `net` to safetensors bytes.
pub fn to_bytes(net: &Network) -> Vec<u8> {
    let header = Header {
        format_version: FORMAT_VERSION,
        layers: net
            .layers()
            .iter()
            .map(|l| LayerHeader { inputs: l.inputs, outputs: l.outputs, activation: l.activation })
            .collect(),
        normalized_inputs: net.normalization().is_some(),
        metadata: net.metadata.clone(),
    };
    let mut tensors: Vec<(String, Vec<usize>, Vec<u8>)> = Vec::new();
    for (i, l) in net.layers().iter().enumerate() {
        tensors.push((
            format!("layers.{i}.weight"),
            vec![l.outputs, l.inputs],
            f32_bytes(&l.weight),
        ));
        tensors.push((format!("layers.{i}.bias"), vec![l.outputs], f32_bytes(&l.bias)));
    }
    if let Some(norm) = net.normalization() {
        tensors.push(("normalization.mean".into(), vec![net.inputs()], f32_bytes(&norm.mean)));
        tensors.push(("normalization.std".into(), vec![net.inputs()], f32_bytes(&norm.std)));
    }
    let views = tensors.iter().map(|(name, shape, data)| {
        let view = safetensors::tensor::TensorView::new(Dtype::F32, shape.clone(), data)
            .expect("shape and byte count agree by construction");
        (name.clone(), view)
    });
    let json = serde_json::to_string(&header).expect("header serialises");
    let info = HashMap::from([(METADATA_KEY.to_string(), json)]);
    safetensors::serialize(views, Some(info)).expect("tensors are consistent by construction")
}

/// Reads a network from safetensors bytes; `path` only names the source in errors.
pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Network, NnError> {
    let format = |message: String| NnError::Format { path: path.to_path_buf(), message };
    let file = SafeTensors::deserialize(bytes)
        .map_err(|e| format(format!("not a valid safetensors file: {e}")))?;
    let (_, raw_meta) = SafeTensors::read_metadata(bytes)
        .map_err(|e| format(format!("not a valid safetensors file: {e}")))?;
    let json = raw_meta.metadata().as_ref().and_then(|m| m.get(METADATA_KEY)).ok_or_else(|| {
        format(format!(
            "no `{METADATA_KEY}` metadata entry: not a vigil model (expected a JSON header with the layer sizes and activations)"
        ))
    })?;
    let header: Header = serde_json::from_str(json)
        .map_err(|e| format(format!("metadata entry `{METADATA_KEY}`: {e}")))?;
    if header.format_version != FORMAT_VERSION {
        return Err(format(format!(
            "format_version {} is not supported (this vigil reads version {FORMAT_VERSION})",
            header.format_version
        )));
    }
    let read = |name: &str, shape: &[usize]| -> Result<Vec<f32>, NnError> {
        let t = file.tensor(name).map_err(|_| format(format!("missing tensor `{name}`")))?;
        if t.dtype() != Dtype::F32 {
            return Err(format(format!("tensor `{name}` has dtype {:?}, expected F32", t.dtype())));
        }
        if t.shape() != shape {
            return Err(format(format!(
                "tensor `{name}` has shape {:?}, expected {shape:?} from the header",
                t.shape()
            )));
        }
        Ok(t.data().chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect())
    };
    let mut layers = Vec::with_capacity(header.layers.len());
    for (i, l) in header.layers.iter().enumerate() {
        let weight = read(&format!("layers.{i}.weight"), &[l.outputs, l.inputs])?;
        let bias = read(&format!("layers.{i}.bias"), &[l.outputs])?;
        let dense = Dense::new(l.inputs, l.outputs, weight, bias, l.activation)
            .map_err(|e| format(format!("layer {i}: {e}")))?;
        layers.push(dense);
    }
    let inputs = header.layers.first().map_or(0, |l| l.inputs);
    let normalization = if header.normalized_inputs {
        Some(Normalization {
            mean: read("normalization.mean", &[inputs])?,
            std: read("normalization.std", &[inputs])?,
        })
    } else {
        None
    };
    let mut net =
        Network::with_normalization(layers, normalization).map_err(|e| format(e.to_string()))?;
    net.metadata = header.metadata;
    Ok(net)
}
