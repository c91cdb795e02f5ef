//! Reading input files with a limit decided before reading: [`read_limited`]. A path may name
//! anything — a link to `/dev/zero`, a FIFO, a huge file — and vigil reads at most the limit
//! its format allows (plus one byte, to know it was more), never until memory runs out. Every
//! reader of a user-given file in the workspace goes through here.

use std::io::Read;
use std::path::Path;

/// The largest model file: 2²⁶ parameters (the ONNX importer's cap) as f32, with room for
/// metadata and protobuf framing.
pub const MODEL_LIMIT: u64 = 1 << 29;
/// The largest configuration or task file (TOML): far above any real one.
pub const CONFIG_LIMIT: u64 = 16 << 20;

/// The bytes of `path`, at most `limit` of them: a longer input (a device that never ends, a
/// file larger than its format allows) is an `InvalidData` error saying so, after reading at
/// most `limit + 1` bytes.
pub fn read_limited(path: &Path, limit: u64) -> std::io::Result<Vec<u8>> {
    let file = std::fs::File::open(path)?;
    let mut bytes = Vec::new();
    file.take(limit.saturating_add(1)).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > limit {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("larger than {} bytes, the limit for this kind of file", limit),
        ));
    }
    Ok(bytes)
}

/// [`read_limited`] as UTF-8 text.
pub fn read_text_limited(path: &Path, limit: u64) -> std::io::Result<String> {
    String::from_utf8(read_limited(path, limit)?).map_err(|e| {
        std::io::Error::new(
            std::io::ErrorKind::InvalidData,
            format!("not UTF-8 text (byte {})", e.utf8_error().valid_up_to()),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_endless_device_is_read_up_to_the_limit_only() {
        let e = read_limited(Path::new("/dev/zero"), 1 << 20).unwrap_err();
        assert_eq!(e.kind(), std::io::ErrorKind::InvalidData);
        assert!(e.to_string().contains("larger than 1048576 bytes"), "{e}");
        let dir = std::env::temp_dir().join(format!("vigil-input-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("f");
        std::fs::write(&file, b"0123456789").unwrap();
        assert_eq!(read_limited(&file, 10).unwrap(), b"0123456789");
        assert!(read_limited(&file, 9).is_err());
        std::fs::write(&file, [0xff, 0xfe]).unwrap();
        assert!(read_text_limited(&file, 10).unwrap_err().to_string().contains("UTF-8"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
