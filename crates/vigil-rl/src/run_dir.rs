//! [`RunDir`]: a run directory this process writes, from its claim to its final artefacts.
//!
//! It holds the directory's [`RunLock`] for as long as it lives (one writer per run), and
//! owns every file of the run but the logs' rows: `config.toml`, `checkpoints/last.safetensors`,
//! `snapshots/`, `online-properties.toml`, `eval.json`, `final.onnx` and `final.safetensors`
//! (written last: its presence marks the run complete). A new run that fails before its first
//! checkpoint removes what it wrote, so the same command can run again once the cause is
//! fixed; a run interrupted on purpose keeps it (`--resume` starts it over).

use crate::checkpoint::Checkpoint;
use crate::config::Config;
use crate::eval::EvalReport;
use crate::lock::RunLock;
use crate::logger::RunLog;
use crate::RlError;
use std::path::{Path, PathBuf};
use vigil_nn::Network;
use vigil_spec::Property;

const CHECKPOINT: &str = "checkpoints/last.safetensors";
/// The directory of a run's policy snapshots (`step-<N>.safetensors`).
pub const SNAPSHOTS: &str = "snapshots";

/// A run directory held by this process (module docs).
pub(crate) struct RunDir {
    path: PathBuf,
    /// A new run: what it wrote is removed when it is dropped before its first checkpoint,
    /// unless it was kept.
    new: bool,
    kept: bool,
    /// The checkpoint a continued run resumes from, until [`RunDir::begin`] hands it over.
    checkpoint: Option<Box<Checkpoint>>,
    // Last: released after `drop` has cleaned up.
    _lock: RunLock,
}

impl RunDir {
    /// Claims `path` for a new run of `config` and writes its `config.toml`. A directory that
    /// holds a run is never overwritten: it is checked before the lock is taken (so a refused
    /// run creates nothing) and again under it (so two new runs racing for one directory
    /// cannot both start).
    pub fn create(path: &Path, config: &Config) -> Result<RunDir, RlError> {
        claim(path)?;
        let lock = RunLock::acquire(path)?;
        claim(path)?;
        let dir = RunDir {
            path: path.to_path_buf(),
            new: true,
            kept: false,
            checkpoint: None,
            _lock: lock,
        };
        vigil_nn::write_atomic(&path.join("config.toml"), config.to_toml().as_bytes())?;
        Ok(dir)
    }

    /// Opens the run in `path` to continue it, from its last checkpoint or (killed before its
    /// first) from the start; returns its configuration. Refuses a directory without a run and
    /// a run that is complete.
    pub fn open(path: &Path) -> Result<(RunDir, Config), RlError> {
        let config_path = path.join("config.toml");
        if !config_path.is_file() {
            return Err(RlError::Format {
                path: path.to_path_buf(),
                message: "not a vigil run directory (no config.toml)".into(),
            });
        }
        let lock = RunLock::acquire(path)?;
        let config = Config::load(&config_path)?;
        if path.join("final.safetensors").exists() {
            return Err(RlError::Format {
                path: path.to_path_buf(),
                message: "this run is already complete (final.safetensors exists)".into(),
            });
        }
        let ck_path = path.join(CHECKPOINT);
        let checkpoint =
            if ck_path.exists() { Some(Box::new(Checkpoint::load(&ck_path)?)) } else { None };
        let dir =
            RunDir { path: path.to_path_buf(), new: false, kept: false, checkpoint, _lock: lock };
        Ok((dir, config))
    }

    /// The directory.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The run's checkpoint file.
    pub fn checkpoint_path(&self) -> PathBuf {
        self.path.join(CHECKPOINT)
    }

    /// Prepares the directory for the run's first row in this process, and returns the
    /// checkpoint it continues from (None: it starts from the beginning). A continued run
    /// first removes what a killed writer left half-written; one that starts over loses its
    /// logs; one resumed from a checkpoint must still have the configuration it was written
    /// with.
    pub fn begin(&mut self, config: &Config) -> Result<Option<Box<Checkpoint>>, RlError> {
        if !self.new {
            remove_stale_temporaries(&self.path)?;
        }
        let Some(ck) = self.checkpoint.take() else {
            if !self.new {
                let io = |path: &Path| {
                    let path = path.to_path_buf();
                    move |source| RlError::Io { path, source }
                };
                for entry in std::fs::read_dir(&self.path).map_err(io(&self.path))? {
                    let path = entry.map_err(io(&self.path))?.path();
                    let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                    if name == "progress.csv" || name.contains("tfevents") {
                        std::fs::remove_file(&path).map_err(io(&path))?;
                    }
                }
            }
            let checkpoints = self.path.join("checkpoints");
            std::fs::create_dir_all(&checkpoints)
                .map_err(|source| RlError::Io { path: checkpoints, source })?;
            return Ok(None);
        };
        if ck.str("run.config")? != config_hash(config) {
            return Err(RlError::Format {
                path: self.path.join("config.toml"),
                message: "was edited after the last checkpoint: it no longer describes this \
                          run; restore it, or start a new run with the new configuration"
                    .into(),
            });
        }
        Ok(Some(ck))
    }

    /// The run's log: new (`columns` as its header) for a run from the beginning, else the
    /// one of `checkpoint` cut back to what it had logged then.
    pub fn log(
        &self,
        columns: &[&str],
        checkpoint: Option<&Checkpoint>,
    ) -> Result<RunLog, RlError> {
        match checkpoint {
            None => RunLog::create(&self.path, columns),
            Some(ck) => {
                let (csv, events) = (ck.u64("log.csv_bytes")?, ck.u64("log.event_bytes")?);
                RunLog::resume(&self.path, columns, csv, events)
            }
        }
    }

    /// Writes `ck` (the learner's and the environments' state) as the run's checkpoint, with
    /// the identity of `config` and how far `log` has got.
    pub fn save_checkpoint(
        &self,
        mut ck: Checkpoint,
        config: &Config,
        log: &RunLog,
    ) -> Result<(), RlError> {
        ck.set("run.config", config_hash(config));
        let (csv, events) = log.sizes();
        ck.set("log.csv_bytes", csv);
        ck.set("log.event_bytes", events);
        ck.save(&self.path.join(CHECKPOINT))
    }

    /// Writes the policy `snapshot` taken after `env_steps` environment steps.
    pub fn save_snapshot(&self, snapshot: &Network, env_steps: u64) -> Result<(), RlError> {
        let folder = self.path.join(SNAPSHOTS);
        std::fs::create_dir_all(&folder)
            .map_err(|source| RlError::Io { path: folder.clone(), source })?;
        let name = format!("step-{env_steps}.safetensors");
        Ok(vigil_nn::save(snapshot, &folder.join(name))?)
    }

    /// Keeps what the run wrote though it stops here (interrupted on purpose, not failed).
    pub fn keep(&mut self) {
        self.kept = true;
    }

    /// Completes the run: its `online` properties, then the final evaluation `evaluate` makes
    /// (`eval.json`, when there is one), `final.onnx` and last `final.safetensors`.
    pub fn finish(
        mut self,
        policy: &Network,
        online: &[Property],
        evaluate: impl FnOnce() -> Result<Option<EvalReport>, RlError>,
    ) -> Result<Option<EvalReport>, RlError> {
        let online = vigil_spec::toml_format::to_string(online);
        vigil_nn::write_atomic(&self.path.join("online-properties.toml"), online.as_bytes())?;
        let eval = evaluate()?;
        if let Some(report) = &eval {
            let json = serde_json::to_string_pretty(report).expect("a report serialises");
            vigil_nn::write_atomic(&self.path.join("eval.json"), json.as_bytes())?;
        }
        vigil_nn::save(policy, &self.path.join("final.onnx"))?;
        // Written last: its presence marks the run as complete.
        vigil_nn::save(policy, &self.path.join("final.safetensors"))?;
        self.kept = true;
        Ok(eval)
    }
}

impl Drop for RunDir {
    /// A new run that fails before its first checkpoint removes the files it wrote.
    fn drop(&mut self) {
        if !self.new || self.kept || self.path.join(CHECKPOINT).exists() {
            return;
        }
        for name in ["config.toml", "progress.csv"] {
            let _ = std::fs::remove_file(self.path.join(name));
        }
        for name in ["checkpoints", SNAPSHOTS] {
            let _ = std::fs::remove_dir_all(self.path.join(name));
        }
        for entry in std::fs::read_dir(&self.path).into_iter().flatten().flatten() {
            if entry.file_name().to_string_lossy().contains("tfevents") {
                let _ = std::fs::remove_file(entry.path());
            }
        }
    }
}

/// The identity of a configuration: CRC-32C of its resolved TOML (whitespace and comments in
/// config.toml do not change it; any value does).
fn config_hash(config: &Config) -> String {
    format!("{:08x}", crc32c::crc32c(config.to_toml().as_bytes()))
}

/// Removes what a killed writer of the run left half-written: `vigil_nn::write_atomic`'s
/// temporaries (`.<name>.tmp<pid>-<n>`) in the run directory, `checkpoints/` and `snapshots/`.
/// Called under the run's lock, so no live writer owns them.
fn remove_stale_temporaries(dir: &Path) -> Result<(), RlError> {
    for folder in [dir.to_path_buf(), dir.join("checkpoints"), dir.join(SNAPSHOTS)] {
        let Ok(entries) = std::fs::read_dir(&folder) else { continue };
        for entry in entries.flatten() {
            let name = entry.file_name();
            let name = name.to_string_lossy();
            if name.starts_with('.') && name.contains(".tmp") && entry.path().is_file() {
                std::fs::remove_file(entry.path())
                    .map_err(|source| RlError::Io { path: entry.path(), source })?;
            }
        }
    }
    Ok(())
}

/// Whether `dir` holds a run (started, finished or killed): a new run is never started there.
pub fn holds_run(dir: &Path) -> bool {
    dir.join("config.toml").exists() || dir.join("progress.csv").exists()
}

/// Creates `dir` for a new run, unless it holds one.
fn claim(dir: &Path) -> Result<(), RlError> {
    if dir.exists() && !dir.is_dir() {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "is a file, not a directory: choose another --out".into(),
        });
    }
    if holds_run(dir) {
        return Err(RlError::Format {
            path: dir.to_path_buf(),
            message: "already holds a run; continue it with --resume or choose another --out"
                .into(),
        });
    }
    std::fs::create_dir_all(dir).map_err(|source| RlError::Io { path: dir.to_path_buf(), source })
}
