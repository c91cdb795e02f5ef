//! Writing files so that a killed or failing job never leaves a torn one: [`write_atomic`]
//! (temporary file, sync, rename) for the files vigil owns, [`write_output`] for paths a user
//! chose (atomic for regular files, direct for devices, FIFOs and links). Every model, checkpoint
//! and report writer of the workspace goes through here.

use crate::NnError;
use std::io::Write;
use std::path::Path;

/// Writes an output file the way every vigil command should: **atomically** (a temporary file
/// beside it, synced, then renamed over it — see [`write_atomic`]) when `path` does not exist
/// or is a regular file, so that a killed or failing job leaves the old file or the new one,
/// never a torn one; **directly** when `path` is anything else — a device, a FIFO, a socket,
/// a symbolic link (`/dev/stdout` is one) — which a rename would replace instead of writing
/// to. A link is written through, so it stays a link. A directory is an error.
pub fn write_output(path: &Path, bytes: &[u8]) -> Result<(), NnError> {
    write_output_with(path, |w| w.write_all(bytes))
}

/// [`write_output`] for output produced piece by piece (an animation streamed frame by frame):
/// `write` gets the temporary file (or the special file itself) and writes everything; when it
/// fails, the temporary file is removed and `path` is left as it was.
pub fn write_output_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), NnError> {
    let io = |source| NnError::Io { path: path.to_path_buf(), source };
    match std::fs::symlink_metadata(path) {
        Err(_) => write_atomic_with(path, write),
        Ok(meta) if meta.is_file() => write_atomic_with(path, write),
        Ok(_) if std::fs::metadata(path).is_ok_and(|m| m.is_dir()) => Err(io(std::io::Error::new(
            std::io::ErrorKind::IsADirectory,
            "is a directory, expected a file",
        ))),
        Ok(meta) => write_direct(path, write, meta.file_type().is_symlink()).map_err(io),
    }
}

/// Opens `path` for writing without replacing it and lets `write` write to it. Through a link
/// (`through_link`) the file it points at is created or truncated as a plain write would.
fn write_direct(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
    through_link: bool,
) -> std::io::Result<()> {
    let regular_target = through_link && std::fs::metadata(path).map_or(true, |m| m.is_file());
    let mut file = std::fs::OpenOptions::new()
        .write(true)
        .create(regular_target)
        .truncate(regular_target)
        .open(path)?;
    write(&mut file)?;
    file.flush()
}

/// Writes `bytes` to a temporary file beside `path`, syncs it and renames it over `path`, so
/// that readers (and a killed writer) only ever see a complete file. Replaces whatever `path`
/// is, special files included: output paths chosen by a user go through [`write_output`].
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), NnError> {
    write_atomic_with(path, |w| w.write_all(bytes))
}

fn write_atomic_with(
    path: &Path,
    write: impl FnOnce(&mut dyn Write) -> std::io::Result<()>,
) -> Result<(), NnError> {
    static COUNTER: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let io = |source| NnError::Io { path: path.to_path_buf(), source };
    let name = path.file_name().ok_or_else(|| NnError::Format {
        path: path.to_path_buf(),
        message: "expected a file path".into(),
    })?;
    let mut tmp_name = std::ffi::OsString::from(".");
    tmp_name.push(name);
    let n = COUNTER.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    tmp_name.push(format!(".tmp{}-{n}", std::process::id()));
    let tmp = path.with_file_name(tmp_name);
    let result = (|| {
        let mut file = std::fs::File::create(&tmp)?;
        write(&mut file)?;
        file.flush()?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io)
}
