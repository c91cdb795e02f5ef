//! Model files by extension: `.safetensors` (native) or `.onnx`.

use crate::network::Network;
use crate::output::write_output;
use crate::{onnx, safetensors_io, NnError};
use std::path::Path;

enum Format {
    Safetensors,
    Onnx,
}

fn format_of(path: &Path) -> Result<Format, NnError> {
    match path.extension().and_then(|e| e.to_str()) {
        Some("safetensors") => Ok(Format::Safetensors),
        Some("onnx") => Ok(Format::Onnx),
        _ => Err(NnError::Format {
            path: path.to_path_buf(),
            message: "unknown model format: expected a .safetensors or .onnx file".into(),
        }),
    }
}

/// Loads a network from a `.safetensors` or `.onnx` file.
pub fn load(path: &Path) -> Result<Network, NnError> {
    let format = format_of(path)?;
    let bytes = crate::read_limited(path, crate::MODEL_LIMIT)
        .map_err(|source| NnError::Io { path: path.to_path_buf(), source })?;
    match format {
        Format::Safetensors => safetensors_io::from_bytes(&bytes, path),
        Format::Onnx => onnx::from_bytes(&bytes, path),
    }
}

/// Saves a network as `.safetensors` or `.onnx`, atomically (see [`write_output`]).
pub fn save(net: &Network, path: &Path) -> Result<(), NnError> {
    let bytes = match format_of(path)? {
        Format::Safetensors => safetensors_io::to_bytes(net),
        Format::Onnx => onnx::to_bytes(net),
    };
    write_output(path, &bytes)
}
