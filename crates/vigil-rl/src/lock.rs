//! One writer per run directory: an exclusive lock on `dir/.lock`, taken before a run writes
//! anything and held until it ends. It is the operating system's file lock (`flock`), so the
//! kernel releases it when the process ends, however it ends: a killed run never leaves a
//! stale lock behind, and the next `--resume` takes it at once. The holder writes its PID into
//! the file so that a refused writer can say who holds the run.

use crate::RlError;
use std::fs::{File, OpenOptions, TryLockError};
use std::io::{Read, Seek, Write};
use std::path::Path;

/// The lock file inside a run directory.
pub const LOCK_FILE: &str = ".lock";

/// The exclusive right to write one run directory, released when dropped.
#[derive(Debug)]
pub struct RunLock {
    _file: File,
}

impl RunLock {
    /// Takes the lock of the existing directory `dir`, or fails at once with
    /// [`RlError::Busy`] naming the process that holds it.
    pub fn acquire(dir: &Path) -> Result<RunLock, RlError> {
        let path = dir.join(LOCK_FILE);
        let io = |source| RlError::Io { path: path.clone(), source };
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(io)?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                return Err(RlError::Busy { dir: dir.to_path_buf(), pid: holder(&file) })
            }
            Err(TryLockError::Error(e)) => return Err(io(e)),
        }
        file.set_len(0).map_err(io)?;
        file.rewind().map_err(io)?;
        writeln!(file, "{}", std::process::id()).map_err(io)?;
        Ok(RunLock { _file: file })
    }
}

/// The PID the lock's holder wrote. A holder that has just taken the lock may not have
/// replaced its predecessor's PID yet (a killed run's), so this waits briefly for a PID of a
/// living process; `None` if none appears.
fn holder(mut file: &File) -> Option<u32> {
    for _ in 0..50 {
        let mut text = String::new();
        let read = file.rewind().and_then(|_| file.take(32).read_to_string(&mut text));
        if let (Ok(_), Ok(pid)) = (read, text.trim().parse::<u32>()) {
            if !cfg!(target_os = "linux") || Path::new(&format!("/proc/{pid}")).exists() {
                return Some(pid);
            }
        }
        std::thread::sleep(std::time::Duration::from_millis(10));
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_second_lock_is_refused_with_the_holders_pid_until_the_first_is_dropped() {
        let dir = std::env::temp_dir().join(format!("vigil-lock-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let first = RunLock::acquire(&dir).unwrap();
        match RunLock::acquire(&dir) {
            Err(RlError::Busy { pid, .. }) => assert_eq!(pid, Some(std::process::id())),
            other => panic!("expected Busy, got {other:?}"),
        }
        drop(first);
        RunLock::acquire(&dir).unwrap();
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
