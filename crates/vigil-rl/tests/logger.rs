//! `RunLog` against the real readers: TensorBoard's EventAccumulator and Python's csv module (via
//! `tests/read_events.py`; `python3 -m pip install -r requirements-test.txt` provides them).

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::process::Command;

use vigil_rl::tensorboard;
use vigil_rl::RlError;
use vigil_rl::RunLog;

const COLUMNS: [&str; 5] =
    ["TotalEnvSteps", "Metrics/EpRet", "Metrics/EpCost", "Train/KL", "Time/FPS"];

/// Row `k` of a test run, at step 2048·(k+1): zero (which protobuf must still write), NaN (no
/// episode finished), tiny, negative and non-f32-representable values.
fn row(k: usize) -> (u64, [f64; 5]) {
    let step = 2048 * (k as u64 + 1);
    let ret = if k == 1 { f64::NAN } else { 10.0 * k as f64 - 3.25 };
    (step, [step as f64, ret, 0.0, 1e-7 * (k + 1) as f64, 1234.5678 / (k + 1) as f64])
}

fn fresh_dir(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("vigil-rl-logger").join(name);
    let _ = fs::remove_dir_all(&dir);
    dir
}

/// Runs `read_events.py` with `args`; fails (never skips) without python3 or tensorboard.
fn read_events(args: &[&str]) -> serde_json::Value {
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/read_events.py");
    let out = Command::new("python3").arg(script).args(args).output().expect("python3 runs");
    assert!(
        out.status.success(),
        "read_events.py {args:?} failed (python3 -m pip install -r requirements-test.txt):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("read_events.py prints JSON")
}

/// TensorBoard's scalars: tag → [(step, value)].
fn scalars(dir: &Path) -> BTreeMap<String, Vec<(u64, f64)>> {
    let json = read_events(&[dir.to_str().unwrap()]);
    let parse = |points: &serde_json::Value| -> Vec<(u64, f64)> {
        let points = points.as_array().unwrap().iter().map(|p| p.as_array().unwrap().clone());
        points.map(|p| (p[0].as_u64().unwrap(), p[1].as_f64().unwrap())).collect()
    };
    json.as_object().unwrap().iter().map(|(tag, points)| (tag.clone(), parse(points))).collect()
}

fn csv_rows(dir: &Path) -> Vec<Vec<String>> {
    serde_json::from_value(read_events(&["--csv", dir.to_str().unwrap()])).unwrap()
}

fn write_rows(log: &mut RunLog, rows: impl IntoIterator<Item = usize>) {
    for k in rows {
        let (step, values) = row(k);
        log.write(step, &values).unwrap();
    }
}

#[test]
fn tensorboard_and_csv_read_back_every_value() {
    let dir = fresh_dir("round-trip");
    let mut log = RunLog::create(&dir, &COLUMNS).unwrap();
    write_rows(&mut log, 0..4);

    // TensorBoard's naming: events.out.tfevents.<unix-seconds>.<hostname>.vigil
    let name = log.event_path().file_name().unwrap().to_str().unwrap().to_owned();
    let parts: Vec<&str> = name.split('.').collect();
    assert_eq!(parts[..3], ["events", "out", "tfevents"], "{name}");
    assert!(parts[3].parse::<u64>().unwrap() > 1_600_000_000, "{name}");
    assert!(name.ends_with(".vigil") && parts.len() >= 6, "{name}");
    assert_eq!(log.event_path().parent(), Some(dir.as_path()));

    let (csv_bytes, event_bytes) = log.sizes();
    assert_eq!(fs::metadata(dir.join("progress.csv")).unwrap().len(), csv_bytes);
    assert_eq!(fs::metadata(log.event_path()).unwrap().len(), event_bytes);

    // Every column is a tag; NaN values are absent, everything else is there at f32 precision.
    let got = scalars(&dir);
    let mut tags = COLUMNS.to_vec();
    tags.sort();
    assert_eq!(got.keys().map(String::as_str).collect::<Vec<_>>(), tags);
    for (i, column) in COLUMNS.iter().enumerate() {
        let want: Vec<(u64, f64)> = (0..4)
            .map(row)
            .filter(|(_, values)| !values[i].is_nan())
            .map(|(step, values)| (step, values[i] as f32 as f64))
            .collect();
        assert_eq!(got[*column], want, "{column}");
    }
    assert_eq!(got["Metrics/EpRet"].len(), 3, "the NaN row is skipped");

    // progress.csv: the header, then the values round-tripped exactly; NaN is an empty cell.
    let rows = csv_rows(&dir);
    assert_eq!(rows[0], COLUMNS);
    assert_eq!(rows.len(), 5);
    for (k, cells) in rows[1..].iter().enumerate() {
        let (_, values) = row(k);
        for (cell, v) in cells.iter().zip(values) {
            if v.is_nan() {
                assert_eq!(cell, "");
            } else {
                assert_eq!(cell, &format!("{v}"));
                assert_eq!(cell.parse::<f64>().unwrap(), v);
            }
        }
        assert_eq!(cells.len(), COLUMNS.len());
    }
}

#[test]
fn resume_drops_the_rows_after_the_checkpoint() {
    let straight = fresh_dir("resume-straight");
    write_rows(&mut RunLog::create(&straight, &COLUMNS).unwrap(), 0..5);

    let resumed = fresh_dir("resume-killed");
    let mut log = RunLog::create(&resumed, &COLUMNS).unwrap();
    write_rows(&mut log, 0..3);
    let (csv_bytes, event_bytes) = log.sizes();
    // Two rows after the checkpoint, then the run is killed. They differ from the rows the resumed
    // run logs, so any that survive show up in the comparison.
    log.write(8192, &[1.0, 2.0, 3.0, 4.0, 5.0]).unwrap();
    log.write(10240, &[6.0; 5]).unwrap();
    drop(log);

    let mut log = RunLog::resume(&resumed, &COLUMNS, csv_bytes, event_bytes).unwrap();
    assert_eq!(log.sizes(), (csv_bytes, event_bytes));
    write_rows(&mut log, 3..5);
    let event_path = log.event_path().to_owned();
    drop(log);

    let csv = |dir: &Path| fs::read(dir.join("progress.csv")).unwrap();
    assert_eq!(
        String::from_utf8(csv(&resumed)).unwrap(),
        String::from_utf8(csv(&straight)).unwrap()
    );
    assert_eq!(scalars(&resumed), scalars(&straight));
    // Same records, so the same length (wall times are fixed-width doubles).
    let straight_events = fs::read_dir(&straight).unwrap().map(|e| e.unwrap().path());
    let straight_events =
        straight_events.filter(|p| p.to_str().unwrap().contains("tfevents")).collect::<Vec<_>>();
    assert_eq!(
        fs::metadata(&straight_events[0]).unwrap().len(),
        fs::metadata(&event_path).unwrap().len()
    );
}

/// The `Format` error's message, after checking it names `file`.
fn format_error(result: Result<RunLog, RlError>, file: &str) -> String {
    match result {
        Err(e @ RlError::Format { .. }) => {
            let message = e.to_string();
            assert!(message.contains(file), "{message:?} should name {file}");
            message
        }
        other => panic!("expected a Format error naming {file}, got {other:?}"),
    }
}

#[test]
fn bad_run_directories_are_errors_naming_the_file() {
    let dir = fresh_dir("errors");
    let mut log = RunLog::create(&dir, &COLUMNS).unwrap();
    write_rows(&mut log, 0..2);
    let (csv_bytes, event_bytes) = log.sizes();
    let event_path = log.event_path().to_owned();
    let event_name = event_path.file_name().unwrap().to_str().unwrap().to_owned();
    assert!(
        matches!(log.write(1, &[1.0]), Err(RlError::Config { .. })),
        "values must match columns"
    );
    drop(log);

    // Creating over a run, or over a lone event file, would mix two runs.
    format_error(RunLog::create(&dir, &COLUMNS), "progress.csv");
    let lone = fresh_dir("errors-lone-event-file");
    fs::create_dir_all(&lone).unwrap();
    fs::write(lone.join(&event_name), b"").unwrap();
    format_error(RunLog::create(&lone, &COLUMNS), &event_name);

    // Another header, sizes beyond the files or off a row/record boundary.
    let message =
        format_error(RunLog::resume(&dir, &COLUMNS[..4], csv_bytes, event_bytes), "progress.csv");
    assert!(message.contains("header"), "{message}");
    let message =
        format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes + 1, event_bytes), "progress.csv");
    assert!(message.contains("shorter"), "{message}");
    let message =
        format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, event_bytes + 1), &event_name);
    assert!(message.contains("shorter"), "{message}");
    format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes - 1, event_bytes), "progress.csv");
    format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, event_bytes - 1), &event_name);
    format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, 0), &event_name);

    // A corrupted record is caught before anything is appended after it.
    let mut bytes = fs::read(&event_path).unwrap();
    let last = bytes.len() - 6;
    bytes[last] ^= 1;
    fs::write(&event_path, &bytes).unwrap();
    let message = format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, event_bytes), &event_name);
    assert!(message.contains("CRC"), "{message}");

    // Missing files.
    fs::remove_file(&event_path).unwrap();
    format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, event_bytes), "tfevents");
    fs::remove_file(dir.join("progress.csv")).unwrap();
    format_error(RunLog::resume(&dir, &COLUMNS, csv_bytes, event_bytes), "progress.csv");
}

#[test]
fn records_match_tensorboards_own_writer() {
    // CRC-32C's check value is crc32c("123456789") = 0xE3069283; TFRecord masks it.
    let crc: u32 = 0xE306_9283;
    assert_eq!(
        tensorboard::masked_crc32c(b"123456789"),
        crc.rotate_right(15).wrapping_add(0xa282_ead8)
    );
    assert_eq!(tensorboard::masked_crc32c(b"123456789"), 0xc78a_b0e5);

    // The bytes TensorBoard's own RecordWriter writes for the same events (tensorboard 2.22):
    //   from tensorboard.compat.proto import event_pb2, summary_pb2
    //   from tensorboard.summary.writer.record_writer import RecordWriter
    //   RecordWriter(f).write(event_pb2.Event(wall_time=1700000000.5,
    //       file_version='brain.Event:2').SerializeToString())
    //   RecordWriter(f).write(event_pb2.Event(wall_time=1700000001.25, step=4096,
    //       summary=summary_pb2.Summary(value=[
    //           summary_pb2.Summary.Value(tag='Metrics/EpRet', simple_value=-1.25),
    //           summary_pb2.Summary.Value(tag='Train/KL', simple_value=0.0)])).SerializeToString())
    let file_version =
        "1800000000000000a37f4b220900002040fc54d9411a0d627261696e2e4576656e743a322b353110";
    let scalars =
        "3500000000000000d6c55de60900005040fc54d9411080202a270a140a0d4d6574726963732f457052\
                   6574150000a0bf0a0f0a08547261696e2f4b4c1500000000c993100c";
    assert_eq!(hex(&tensorboard::file_version_record(1700000000.5)), file_version);
    let record = tensorboard::scalars_record(
        1700000001.25,
        4096,
        [("Metrics/EpRet", -1.25), ("Train/KL", 0.0)],
    );
    assert_eq!(hex(&record), scalars);
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}
