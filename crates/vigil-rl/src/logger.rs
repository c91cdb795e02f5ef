//! [`RunLog`]: the metrics of a training run, one row per epoch, written twice — to
//! `progress.csv` (OmniSafe's layout, what the report and plotting scripts read) and to one
//! TensorBoard event file (to watch a run live).
//!
//! Both files are append-only and every [`RunLog::write`] reaches the operating system before it
//! returns, so a killed run keeps every row it logged. A checkpoint records [`RunLog::sizes`];
//! [`RunLog::resume`] truncates both files back to those sizes, so the rows logged between the
//! checkpoint and the kill are dropped and then re-logged by the resumed run, never doubled.
//!
//! ```no_run
//! # fn main() -> Result<(), vigil_rl::RlError> {
//! use vigil_rl::RunLog;
//! let columns = ["TotalEnvSteps", "Metrics/EpRet", "Train/KL"];
//! let mut log = RunLog::create("runs/ppo-1".as_ref(), &columns)?;
//! log.write(2048, &[2048.0, 13.5, f64::NAN])?; // NaN: no value this epoch
//! let (csv_bytes, event_bytes) = log.sizes(); // saved with the checkpoint
//! drop(log);
//! let log = RunLog::resume("runs/ppo-1".as_ref(), &columns, csv_bytes, event_bytes)?;
//! # Ok(()) }
//! ```

use std::fmt::Write as _;
use std::fs::{self, File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use crate::tensorboard;
use crate::RlError;

const CSV_NAME: &str = "progress.csv";
const EXISTS: &str = "already exists; resume the run or use a new directory";

/// The metrics writer of a run directory: `progress.csv` plus one TensorBoard event file.
#[derive(Debug)]
pub struct RunLog {
    columns: Vec<String>,
    csv_path: PathBuf,
    // Plain `File`s, no `BufWriter`: each row is one `write_all`, so it is in the kernel (and
    // survives the process being killed) as soon as `write` returns.
    csv: File,
    csv_bytes: u64,
    event_path: PathBuf,
    events: File,
    event_bytes: u64,
}

impl RunLog {
    /// Creates `dir` if needed, `dir/progress.csv` (header = `columns`, comma-separated, in the
    /// given order) and a TensorBoard event file `dir/events.out.tfevents.<unix-seconds>.<hostname>.vigil`
    /// (TensorBoard's naming; hostname from /etc/hostname or "localhost"). Fails if
    /// `progress.csv` or any event file already exists in `dir`: a second event file would make
    /// TensorBoard show both runs as one. Column names are OmniSafe-style, e.g. "Metrics/EpRet",
    /// "Train/KL", "TotalEnvSteps", "Time/FPS"; they must be distinct, non-empty, and free of
    /// commas, quotes and line breaks (the CSV is written without quoting).
    pub fn create(dir: &Path, columns: &[&str]) -> Result<RunLog, RlError> {
        let header = header_line(columns)?;
        fs::create_dir_all(dir).map_err(io_error(dir))?;
        let csv_path = dir.join(CSV_NAME);
        if csv_path.exists() {
            return Err(format_error(&csv_path, EXISTS));
        }
        if let Some(existing) = event_files(dir)?.into_iter().next() {
            return Err(format_error(&existing, EXISTS));
        }
        let now = SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default();
        let event_path =
            dir.join(format!("events.out.tfevents.{}.{}.vigil", now.as_secs(), hostname()));

        let create = |path: &Path| {
            OpenOptions::new().append(true).create_new(true).open(path).map_err(io_error(path))
        };
        let mut log = RunLog {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            csv: create(&csv_path)?,
            csv_path,
            csv_bytes: 0,
            events: create(&event_path)?,
            event_path,
            event_bytes: 0,
        };
        log.append_csv(header.as_bytes())?;
        log.append_events(&tensorboard::file_version_record(now.as_secs_f64()))?;
        Ok(log)
    }

    /// Re-opens the files of a run being resumed: checks the CSV header equals `columns`,
    /// truncates progress.csv to `csv_bytes` and the event file to `event_bytes` (the sizes
    /// recorded with the last checkpoint, as returned by [`RunLog::sizes`]), so rows logged after
    /// the checkpoint are dropped and re-logged identically, never doubled. Errors
    /// ([`RlError::Format`] naming the file) when a file is missing, shorter than recorded, or has
    /// another header, or when a recorded size does not end a row (CSV) or a record (events).
    pub fn resume(
        dir: &Path,
        columns: &[&str],
        csv_bytes: u64,
        event_bytes: u64,
    ) -> Result<RunLog, RlError> {
        let header = header_line(columns)?;

        let csv_path = dir.join(CSV_NAME);
        let csv = read_existing(&csv_path, csv_bytes)?;
        let kept = kept_prefix(&csv_path, &csv, csv_bytes)?;
        let found = csv.split_inclusive(|&b| b == b'\n').next().unwrap_or_default();
        if found != header.as_bytes() {
            let found = String::from_utf8_lossy(found);
            let message = format!(
                "has header {:?}, the run expects {:?}",
                found.trim_end(),
                header.trim_end()
            );
            return Err(format_error(&csv_path, &message));
        }
        if kept.len() < header.len() || !kept.ends_with(b"\n") {
            let message = format!("the recorded size {csv_bytes} does not end a row");
            return Err(format_error(&csv_path, &message));
        }

        let event_path = match &event_files(dir)?[..] {
            [one] => one.clone(),
            [] => {
                return Err(format_error(
                    &dir.join("events.out.tfevents.*"),
                    "missing: no event file to resume",
                ))
            }
            [first, ..] => {
                return Err(format_error(
                    first,
                    "is one of several event files; expected exactly one",
                ))
            }
        };
        let events = read_existing(&event_path, event_bytes)?;
        let kept = kept_prefix(&event_path, &events, event_bytes)?;
        match tensorboard::count_records(kept) {
            Ok(n) if n > 0 => {}
            Ok(_) => {
                return Err(format_error(
                    &event_path,
                    "the recorded size 0 drops the file-version record",
                ))
            }
            Err(message) => return Err(format_error(&event_path, &message)),
        }

        let reopen = |path: &Path, len: u64| -> io::Result<File> {
            let file = OpenOptions::new().append(true).open(path)?;
            file.set_len(len)?;
            Ok(file)
        };
        Ok(RunLog {
            columns: columns.iter().map(|c| c.to_string()).collect(),
            csv: reopen(&csv_path, csv_bytes).map_err(io_error(&csv_path))?,
            csv_path,
            csv_bytes,
            events: reopen(&event_path, event_bytes).map_err(io_error(&event_path))?,
            event_path,
            event_bytes,
        })
    }

    /// One row: `values[i]` belongs to `columns[i]`; also one scalar summary per column at `step`
    /// (TensorBoard's x-axis: environment steps). NaN values are written as empty CSV cells and
    /// skipped in TensorBoard (e.g. no finished episode in this epoch). Both files have the row
    /// when this returns. Numbers in CSV use Rust's `{}` for f64 (shortest round-trip digits);
    /// TensorBoard stores them as f32.
    pub fn write(&mut self, step: u64, values: &[f64]) -> Result<(), RlError> {
        if values.len() != self.columns.len() {
            return Err(config_error(format!(
                "{} values for {} columns",
                values.len(),
                self.columns.len()
            )));
        }
        let tb_step =
            i64::try_from(step).map_err(|_| config_error(format!("step {step} exceeds i64")))?;

        let mut row = String::new();
        for (i, v) in values.iter().enumerate() {
            if i > 0 {
                row.push(',');
            }
            if !v.is_nan() {
                write!(row, "{v}").unwrap();
            }
        }
        row.push('\n');
        let wall_time =
            SystemTime::now().duration_since(UNIX_EPOCH).unwrap_or_default().as_secs_f64();
        let scalars = self.columns.iter().zip(values).filter(|(_, v)| !v.is_nan());
        let record = tensorboard::scalars_record(
            wall_time,
            tb_step,
            scalars.map(|(c, &v)| (c.as_str(), v as f32)),
        );

        self.append_csv(row.as_bytes())?;
        self.append_events(&record)
    }

    /// (csv bytes, event bytes) written so far, for the checkpoint.
    pub fn sizes(&self) -> (u64, u64) {
        (self.csv_bytes, self.event_bytes)
    }

    /// The event file's path.
    pub fn event_path(&self) -> &Path {
        &self.event_path
    }

    // The byte counts advance only after a complete write, so they always end a row / a record.
    fn append_csv(&mut self, bytes: &[u8]) -> Result<(), RlError> {
        self.csv.write_all(bytes).map_err(io_error(&self.csv_path))?;
        self.csv_bytes += bytes.len() as u64;
        Ok(())
    }

    fn append_events(&mut self, bytes: &[u8]) -> Result<(), RlError> {
        self.events.write_all(bytes).map_err(io_error(&self.event_path))?;
        self.event_bytes += bytes.len() as u64;
        Ok(())
    }
}

/// The CSV header with its newline, after checking the column names.
fn header_line(columns: &[&str]) -> Result<String, RlError> {
    if columns.is_empty() {
        return Err(config_error("no columns".into()));
    }
    for (i, c) in columns.iter().enumerate() {
        if c.is_empty() || c.contains([',', '"', '\n', '\r']) {
            return Err(config_error(format!(
                "column {c:?}: names must be non-empty, without commas, quotes or line breaks"
            )));
        }
        if columns[..i].contains(c) {
            return Err(config_error(format!("column {c:?} appears twice")));
        }
    }
    Ok(columns.join(",") + "\n")
}

/// Every file TensorBoard would read as an event file in `dir` (its rule: "tfevents" in the name).
fn event_files(dir: &Path) -> Result<Vec<PathBuf>, RlError> {
    let mut found = Vec::new();
    for entry in fs::read_dir(dir).map_err(io_error(dir))? {
        let entry = entry.map_err(io_error(dir))?;
        if entry.file_name().to_string_lossy().contains("tfevents") {
            found.push(entry.path());
        }
    }
    found.sort();
    Ok(found)
}

/// The first `recorded` bytes of a log (what the checkpoint kept; the rest is dropped anyway),
/// never more, whatever the path names.
fn read_existing(path: &Path, recorded: u64) -> Result<Vec<u8>, RlError> {
    let mut bytes = Vec::new();
    let read = fs::File::open(path)
        .and_then(|f| io::Read::read_to_end(&mut io::Read::take(f, recorded), &mut bytes));
    read.map(|_| bytes).map_err(|e| match e.kind() {
        io::ErrorKind::NotFound => format_error(path, "missing: cannot resume the run"),
        _ => RlError::Io { path: path.to_owned(), source: e },
    })
}

/// The first `recorded` bytes of `contents`, or an error if the file is shorter than that.
fn kept_prefix<'a>(path: &Path, contents: &'a [u8], recorded: u64) -> Result<&'a [u8], RlError> {
    match usize::try_from(recorded) {
        Ok(n) if n <= contents.len() => Ok(&contents[..n]),
        _ => {
            let message = format!(
                "is {} bytes, shorter than the {recorded} recorded at the checkpoint",
                contents.len()
            );
            Err(format_error(path, &message))
        }
    }
}

fn hostname() -> String {
    let name = fs::read_to_string("/etc/hostname").unwrap_or_default();
    match name.trim() {
        "" => "localhost".to_owned(),
        name => name.to_owned(),
    }
}

fn io_error(path: &Path) -> impl FnOnce(io::Error) -> RlError + '_ {
    move |source| RlError::Io { path: path.to_owned(), source }
}

fn format_error(path: &Path, message: &str) -> RlError {
    RlError::Format { path: path.to_owned(), message: message.to_owned() }
}

fn config_error(message: String) -> RlError {
    RlError::Config { origin: "RunLog".to_owned(), message }
}
