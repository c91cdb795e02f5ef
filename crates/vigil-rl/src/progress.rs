//! Reading `progress.csv` back: what [`crate::RunLog`] writes, checked the way every reader
//! needs it (the reproduction's analysis and report, Safe-DroneRun's table and figure, Python's
//! `vigil.read_progress`). A file vigil did not write is refused at its line and column.

use crate::RlError;
use std::path::Path;

/// The steps column every run logs first.
pub const STEPS: &str = "TotalEnvSteps";

/// A run's `progress.csv`: its columns and, per logged row, every column's value (NaN where a
/// row has none: an empty cell).
#[derive(Clone, Debug, PartialEq)]
pub struct ProgressLog {
    /// The header's column names.
    pub columns: Vec<String>,
    /// Per row, a value per column.
    pub rows: Vec<Vec<f64>>,
}

fn refuse(path: &Path, line: usize, message: String) -> RlError {
    RlError::FormatAt { path: path.to_path_buf(), line, message }
}

impl ProgressLog {
    /// Parses `text`, the contents of `path`: a header of distinct, non-empty column names with
    /// a [`STEPS`] column, then rows of as many fields, each empty or a number, the steps whole
    /// and never decreasing. Errors name the line (and column) as `path:line: …`.
    pub fn parse(path: &Path, text: &str) -> Result<ProgressLog, RlError> {
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
        for (k, name) in header.iter().enumerate() {
            if name.is_empty() || header[..k].contains(name) {
                let what =
                    if name.is_empty() { "empty".to_string() } else { format!("`{name}` again") };
                return Err(refuse(
                    path,
                    1,
                    format!(
                        "a damaged header (column {} is {what}); the run's log is not vigil's",
                        k + 1
                    ),
                ));
            }
        }
        let columns: Vec<String> = header.iter().map(|h| h.to_string()).collect();
        let steps_at = ProgressLog::index(&columns, STEPS).ok_or_else(|| {
            refuse(
                path,
                1,
                format!("a damaged header: no column {STEPS} (the header has {})", header.len()),
            )
        })?;
        let mut rows = Vec::new();
        let mut last_steps: Option<u64> = None;
        for (k, line) in lines.enumerate() {
            let number = k + 2;
            let cells: Vec<&str> = line.split(',').collect();
            if cells.len() != header.len() {
                return Err(refuse(
                    path,
                    number,
                    format!(
                        "{} fields, the header has {} (merged or missing fields)",
                        cells.len(),
                        header.len()
                    ),
                ));
            }
            let mut values = Vec::with_capacity(cells.len());
            for (column, cell) in cells.iter().enumerate() {
                // NaN (no value this row) is written as an empty cell.
                let value = if cell.is_empty() {
                    f64::NAN
                } else {
                    cell.parse::<f64>().map_err(|_| {
                        refuse(
                            path,
                            number,
                            format!(
                                "column {} ({}): `{}` is not a number",
                                column + 1,
                                header[column],
                                vigil_nn::text::one_line(cell, 40)
                            ),
                        )
                    })?
                };
                values.push(value);
            }
            let steps = values[steps_at];
            if !(steps >= 0.0 && steps.fract() == 0.0 && steps <= u64::MAX as f64) {
                return Err(refuse(
                    path,
                    number,
                    format!(
                        "column {} ({STEPS}): `{}` is not a whole number of steps",
                        steps_at + 1,
                        vigil_nn::text::one_line(cells[steps_at], 40)
                    ),
                ));
            }
            let whole = steps as u64;
            if let Some(previous) = last_steps {
                if whole < previous {
                    return Err(refuse(
                        path,
                        number,
                        format!(
                            "column {} ({STEPS}): {whole} after {previous}; the steps \
                             never decrease",
                            steps_at + 1
                        ),
                    ));
                }
            }
            last_steps = Some(whole);
            rows.push(values);
        }
        Ok(ProgressLog { columns, rows })
    }

    /// Reads and parses `path` (at most `limit` bytes).
    pub fn read(path: &Path, limit: u64) -> Result<ProgressLog, RlError> {
        let text = vigil_nn::read_text_limited(path, limit)
            .map_err(|e| RlError::Io { path: path.to_path_buf(), source: e })?;
        ProgressLog::parse(path, &text)
    }

    fn index(columns: &[String], name: &str) -> Option<usize> {
        columns.iter().position(|c| c == name)
    }

    /// The position of column `name`, if the file has it.
    pub fn column(&self, name: &str) -> Option<usize> {
        ProgressLog::index(&self.columns, name)
    }

    /// Each row's steps (the [`STEPS`] column, whole and non-decreasing).
    pub fn steps(&self) -> Vec<f64> {
        let at = self.column(STEPS).expect("parse checked the steps column");
        self.rows.iter().map(|r| r[at]).collect()
    }

    /// Column `name` of every row (NaN in each row where the file has no such column).
    pub fn values(&self, name: &str) -> Vec<f64> {
        match self.column(name) {
            Some(at) => self.rows.iter().map(|r| r[at]).collect(),
            None => vec![f64::NAN; self.rows.len()],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<ProgressLog, String> {
        ProgressLog::parse(Path::new("p.csv"), text).map_err(|e| e.to_string())
    }

    #[test]
    fn rows_read_back_with_empty_cells_as_nan() {
        let p = parse("TotalEnvSteps,Metrics/EpRet\n2048,1.5\n4096,\n").unwrap();
        assert_eq!(p.steps(), [2048.0, 4096.0]);
        let ret = p.values("Metrics/EpRet");
        assert_eq!(ret[0], 1.5);
        assert!(ret[1].is_nan());
        assert!(p.values("Metrics/EpCost").iter().all(|v| v.is_nan()));
    }

    #[test]
    fn damaged_files_are_refused_at_their_line() {
        let cases = [
            ("TotalEnvSteps,,x\n", "p.csv:1: a damaged header (column 2 is empty)"),
            ("a,b\n", "p.csv:1: a damaged header: no column TotalEnvSteps"),
            ("TotalEnvSteps,a\n1,2,3\n", "p.csv:2: 3 fields, the header has 2"),
            ("TotalEnvSteps,a\n1,x\n", "p.csv:2: column 2 (a): `x` is not a number"),
            ("TotalEnvSteps,a\n1.5,1\n", "p.csv:2: column 1 (TotalEnvSteps): `1.5` is not a whole"),
            ("TotalEnvSteps\n2\n1\n", "p.csv:3: column 1 (TotalEnvSteps): 1 after 2"),
        ];
        for (text, expected) in cases {
            let e = parse(text).unwrap_err();
            assert!(e.starts_with(expected), "{text:?}: {e}");
        }
    }
}
