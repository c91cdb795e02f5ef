//! Writing command output: build it in a `String`, then write it at once, so that a closed
//! pipe (`vigil envs | head`) ends the command quietly instead of panicking in `println!`.

use anyhow::{Context, Result};
use std::io::Write;

/// Appends a formatted line to a `String`.
macro_rules! outln {
    ($buf:expr) => { $buf.push('\n') };
    ($buf:expr, $($arg:tt)*) => {{ $buf.push_str(&format!($($arg)*)); $buf.push('\n'); }};
}
pub(crate) use outln;

/// Writes `text` to stdout; a closed pipe is not an error.
pub fn emit(text: &str) -> Result<()> {
    let mut stdout = std::io::stdout().lock();
    match stdout.write_all(text.as_bytes()).and_then(|_| stdout.flush()) {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => {
            Err(e).context("cannot write to stdout")
        }
        _ => Ok(()),
    }
}

/// Pretty JSON plus a newline.
pub fn emit_json(value: &serde_json::Value) -> Result<()> {
    emit(&(serde_json::to_string_pretty(value)? + "\n"))
}
