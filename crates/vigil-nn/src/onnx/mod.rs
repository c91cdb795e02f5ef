//! ONNX import and export of dense feed-forward networks.
//!
//! **Import** ([`load`], [`from_bytes`]) walks the graph's nodes in order and pattern-matches one
//! chain of dense layers: `MatMul` (value × constant `[in, out]`), `Gemm`, `Add` of a constant
//! bias, `Relu`, `Tanh`, `Sigmoid`, plus the glue exporters put around them (`Flatten`, `Identity`, a no-op
//! `Reshape` to `[batch, features]`, `Constant`). A graph input of rank 1 (`[n]`, as converters
//! from `.nnet` write) is one sample without a batch dimension; on one sample `MatMul(W, x)` with
//! the constant `W` `[out, in]` first is a layer too (`x` a vector `[in]` or a column `[in, 1]`,
//! also a graph input `[in, 1]` read so when such a MatMul is its first layer), and `Reshape`,
//! `Flatten`, `Squeeze` and `Unsqueeze` may give it any shape of the same size. `Sub`/`Div`/`Add` by a constant before the
//! first layer become the network's [`Normalization`](crate::Normalization); after a layer has started they fold into
//! its affine map. Graph inputs that have an initializer of the same name are constants (ACAS Xu
//! lists its weights as inputs). Anything else is an [`NnError::UnsupportedOnnx`] naming the
//! operator and the node; a malformed file, a missing initializer, a wrong shape or a non-float
//! tensor is an [`NnError::Format`]. No input bytes make the importer panic.
//!
//! **Export** ([`save`], [`to_bytes`]) writes opset 13, IR version 7: input `input` of shape
//! `[batch, n_in]`, `Sub(mean)` and `Div(std)` for the normalisation, one `Gemm` (transB = 1,
//! weight `[out, in]`) per layer followed by `Relu`/`Tanh`/`Sigmoid`, output `output` of shape
//! `[batch, n_out]`. The metadata (input and output names, description) goes into
//! `metadata_props` and `doc_string`, so that import restores it.
//!
//! The importer keeps one file per concern, as tract's ONNX front end does: `import` walks the
//! graph and keeps the chain of layers, `ops` has one handler per operator, `tensor` decodes
//! constants and attributes; `export` builds the graph that [`save`] writes.

mod export;
mod import;
mod ops;
mod proto;
mod tensor;

use std::path::Path;

use prost::Message;

use crate::{Network, NnError};
use proto::ModelProto;

/// `metadata_props` key of the JSON array of per-input names.
const INPUT_NAMES_KEY: &str = "vigil.input_names";
/// `metadata_props` key of the JSON array of per-output names.
const OUTPUT_NAMES_KEY: &str = "vigil.output_names";
/// Largest input width accepted: vigil's networks are small dense policies, and a corrupt shape
/// must not make the importer allocate gigabytes.
const MAX_FEATURES: usize = 1 << 20;
/// Largest width of an identity layer synthesised for an activation that follows no affine map
/// (the layer is width × width).
const MAX_IDENTITY_WIDTH: usize = 4096;
/// Most parameters (weights and biases) an imported network may have, whatever the file.
pub const MAX_PARAMETERS: usize = 1 << 26;
/// Parameters an import may build beyond one per byte of the file. A file's own weights take at
/// least 4 bytes each, so a network built from a file of `n` bytes has at most `n / 4`
/// parameters read from it; the rest of the budget, `(1 << 20) + n` parameters in all, is for
/// the layers the importer synthesises (an identity layer for an activation that follows no
/// affine map, e.g. `Tanh` after `Tanh`) and for weights used by several nodes. A 4 KB file
/// cannot make the importer build gigabytes of layers.
pub const PARAMETERS_BEYOND_FILE: usize = 1 << 20;

/// Reads an ONNX model file.
pub fn load(path: &Path) -> Result<Network, NnError> {
    let bytes = crate::read_limited(path, crate::MODEL_LIMIT)
        .map_err(|source| NnError::Io { path: path.to_path_buf(), source })?;
    from_bytes(&bytes, path)
}

/// Reads an ONNX model from memory; `path` only names the model in error messages.
pub fn from_bytes(bytes: &[u8], path: &Path) -> Result<Network, NnError> {
    let model = ModelProto::decode(bytes).map_err(|e| {
        format_error(path, format!("not an ONNX model: protobuf decoding failed ({e})"))
    })?;
    import::import(&model, path, bytes.len())
}

/// Writes `net` as an ONNX model, atomically: a temporary file in the same directory, then a
/// rename, so that a killed job never leaves a torn model behind.
pub fn save(net: &Network, path: &Path) -> Result<(), NnError> {
    crate::output::write_atomic(path, &to_bytes(net))
}

/// Encodes `net` as an ONNX model (see the module documentation for the graph it builds).
pub fn to_bytes(net: &Network) -> Vec<u8> {
    export::export(net).encode_to_vec()
}

fn format_error(path: &Path, message: impl Into<String>) -> NnError {
    NnError::Format { path: path.to_path_buf(), message: message.into() }
}

#[cfg(test)]
mod tests;

#[cfg(test)]
mod hardening_tests;

#[cfg(test)]
mod unbatched_tests;
