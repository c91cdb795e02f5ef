//! Writing command output: build it in a `String`, then write it at once, so that a closed
//! pipe (`vigil envs | head`) ends the command quietly instead of panicking in `println!`.

use anyhow::{Context, Result};
use std::io::Write;
use std::path::Path;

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

/// Errors when writing `out` would replace or write into one of `inputs`: the same file under
/// another spelling (`./m/../m.onnx`), a symbolic or hard link to it. Paths that do not exist
/// yet are no input.
pub fn refuse_overwriting_inputs(out: &Path, flag: &str, inputs: &[(&str, &Path)]) -> Result<()> {
    for (input_flag, input) in inputs {
        if same_file(out, input) {
            anyhow::bail!(
                "{flag} {} is the file of {input_flag} {}: write the output elsewhere",
                out.display(),
                input.display()
            );
        }
    }
    Ok(())
}

/// Whether `a` and `b` (links followed) are one file. By `stat` alone: opening a FIFO to compare
/// (what the `same-file` crate does) would block until a writer came.
fn same_file(a: &Path, b: &Path) -> bool {
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        match (std::fs::metadata(a), std::fs::metadata(b)) {
            (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
            _ => false,
        }
    }
    #[cfg(not(unix))]
    {
        matches!((a.canonicalize(), b.canonicalize()), (Ok(x), Ok(y)) if x == y)
    }
}

/// Errors unless `samples` is between 1 and [`vigil_spec::MAX_ESTIMATE_SAMPLES`].
pub fn check_samples(samples: u64) -> Result<()> {
    use vigil_spec::MAX_ESTIMATE_SAMPLES as MAX;
    if samples == 0 {
        anyhow::bail!("--samples: the sample count must be at least 1");
    }
    if samples > MAX {
        anyhow::bail!("--samples: the sample count must be at most {MAX}, got {samples}");
    }
    Ok(())
}

/// A name read from a file (property, input, output), with control characters escaped so it
/// prints on one line and cannot drive the terminal.
pub fn name(s: &str) -> std::borrow::Cow<'_, str> {
    vigil_nn::text::printable(s)
}

/// Longest error message printed, in characters.
pub const MAX_ERROR_CHARS: usize = 2000;

/// Prints `error: <message>` on stderr as one line of at most [`MAX_ERROR_CHARS`] characters
/// (control characters escaped). Never panics: an unwritable stderr (`2>/dev/full`) loses the
/// message but not the exit code.
pub fn print_error(message: &str) {
    let line = vigil_nn::text::one_line(message, MAX_ERROR_CHARS);
    let _ = writeln!(std::io::stderr().lock(), "error: {line}");
}

/// Prints a note (what a command wrote, where) on stderr as one line, like [`print_error`]
/// without its `error:` prefix. Never panics: an unwritable stderr loses only the note.
pub fn print_note(message: &str) {
    let line = vigil_nn::text::one_line(message, MAX_ERROR_CHARS);
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Prints a command-line parsing error: help and version text as clap formats it, errors with
/// every line escaped and cut to 300 characters (clap quotes the offending value, which may be
/// a megabyte long). Never panics.
pub fn print_clap_error(e: &clap::Error) {
    if !e.use_stderr() {
        let _ = e.print();
        return;
    }
    let text = e.render().to_string();
    let mut out = String::with_capacity(text.len().min(4096));
    for line in text.lines() {
        out.push_str(&vigil_nn::text::one_line(line, 300));
        out.push('\n');
    }
    let _ = std::io::stderr().lock().write_all(out.as_bytes());
}
