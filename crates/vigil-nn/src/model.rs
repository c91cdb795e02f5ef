//! Model files by extension: `.safetensors` (native) or `.onnx`.

use crate::network::Network;
use crate::{onnx, safetensors_io, NnError};
use std::io::Write;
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
    let bytes =
        std::fs::read(path).map_err(|source| NnError::Io { path: path.to_path_buf(), source })?;
    match format {
        Format::Safetensors => safetensors_io::from_bytes(&bytes, path),
        Format::Onnx => onnx::from_bytes(&bytes, path),
    }
}

/// Saves a network as `.safetensors` or `.onnx`, atomically.
pub fn save(net: &Network, path: &Path) -> Result<(), NnError> {
    let bytes = match format_of(path)? {
        Format::Safetensors => safetensors_io::to_bytes(net),
        Format::Onnx => onnx::to_bytes(net),
    };
    write_atomic(path, &bytes)
}

/// Writes `bytes` to a temporary file beside `path`, syncs it and renames it over `path`, so
/// that readers (and a killed writer) only ever see a complete file.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), NnError> {
    let io = |source| NnError::Io { path: path.to_path_buf(), source };
    let name = path.file_name().ok_or_else(|| NnError::Format {
        path: path.to_path_buf(),
        message: "expected a file path".into(),
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    tmp_name.push(format!(".tmp{}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}
