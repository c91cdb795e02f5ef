//! ACAS Xu (VNN-COMP format): the fast instances of `expected_dev.csv` must come out as
//! expected, never wrong, and every `sat` counterexample must satisfy the VNN-LIB property when
//! evaluated with onnxruntime (python3 + onnxruntime are required: the test fails without
//! them); default mode (verdict, then volume) and VNN-COMP mode (verdict only) give the same
//! verdicts on all 36 dev instances. The full tables, with the times, are the `verify_bench
//! acas` example.

mod common;

use common::data_dir;
use std::path::PathBuf;
use std::process::Command;
use vigil_verify::{combined_verdict, verify_all, verify_instance_with, vnncomp, Options, Verdict};

/// Instances that take well under a second each here (the rest are in the benchmark).
const FAST: &[&str] = &[
    "1_1,prop_1",
    "1_2,prop_1",
    "1_5,prop_1",
    "1_7,prop_1",
    "1_9,prop_1",
    "1_2,prop_2",
    "1_4,prop_2",
    "1_6,prop_2",
    "1_9,prop_2",
    "1_2,prop_3",
    "1_4,prop_3",
    "1_6,prop_3",
    "1_7,prop_3",
    "1_8,prop_3",
    "1_9,prop_3",
    "1_1,prop_4",
    "1_3,prop_4",
    "1_5,prop_4",
    "1_7,prop_4",
    "1_8,prop_4",
    "1_9,prop_4",
];

#[test]
fn fast_instances_are_correct_and_counterexamples_pass_onnxruntime() {
    let root = data_dir().join("acasxu");
    let csv = std::fs::read_to_string(root.join("expected_dev.csv")).unwrap();
    let out = std::env::temp_dir().join(format!("vigil-verify-acas-{}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let mut to_check: Vec<String> = Vec::new();
    let mut ran = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let id = f[0].trim_start_matches("ACASXU_run2a_").trim_end_matches("_batch_2000");
        if !FAST.contains(&format!("{id},{}", f[1]).as_str()) {
            continue;
        }
        let onnx = root.join("onnx").join(format!("{}.onnx", f[0]));
        let vnnlib = root.join("vnnlib").join(format!("{}.vnnlib", f[1]));
        let net = vigil_nn::load(&onnx).unwrap();
        let props = vigil_spec::load_properties(&vnnlib).unwrap();
        let opts = Options {
            timeout: f[3].parse().unwrap(),
            stop_at_decision: true,
            ..Options::default()
        };
        let reports = verify_all(&net, &props, &opts).unwrap();
        let got = combined_verdict(&reports).as_str();
        assert_eq!(got, f[2], "{id} {}: expected {}, got {got}", f[1], f[2]);
        ran += 1;
        if got == "sat" {
            let result: PathBuf = out.join(format!("{id}_{}.txt", f[1]));
            std::fs::write(&result, vnncomp::result_text(&reports)).unwrap();
            to_check.extend([
                onnx.display().to_string(),
                vnnlib.display().to_string(),
                result.display().to_string(),
            ]);
        }
    }
    assert_eq!(ran, FAST.len());
    assert!(to_check.len() >= 3 * 8, "expected at least 8 sat instances");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/check_cex.py");
    let status = Command::new("python3")
        .arg(&script)
        .args(&to_check)
        .status()
        .expect("python3 (with numpy and onnxruntime) is required to check counterexamples");
    assert!(status.success(), "onnxruntime rejected a counterexample (see output above)");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn default_and_vnncomp_modes_give_the_same_verdicts_on_the_dev_instances() {
    let root = data_dir().join("acasxu");
    let csv = std::fs::read_to_string(root.join("expected_dev.csv")).unwrap();
    let (mut default_total, mut vnncomp_total) = (0.0, 0.0);
    let mut ran = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let id = f[0].trim_start_matches("ACASXU_run2a_").trim_end_matches("_batch_2000");
        let net = vigil_nn::load(&root.join("onnx").join(format!("{}.onnx", f[0]))).unwrap();
        let props =
            vigil_spec::load_properties(&root.join("vnnlib").join(format!("{}.vnnlib", f[1])))
                .unwrap();
        let timeout: f64 = f[3].parse().unwrap();
        let mut verdicts = Vec::new();
        for stop_at_decision in [false, true] {
            let opts = Options { timeout, stop_at_decision, ..Options::default() };
            let start = std::time::Instant::now();
            let mut at = None;
            let reports = verify_instance_with(&net, &props, &opts, &mut |n| {
                at = Some(start.elapsed().as_secs_f64());
                assert_ne!(n.verdict, Verdict::Unknown);
            })
            .unwrap();
            let seconds = start.elapsed().as_secs_f64();
            let verdict = combined_verdict(&reports);
            let at = at.unwrap_or_else(|| panic!("{id} {}: no verdict announced", f[1]));
            assert!(at <= seconds);
            for r in &reports {
                assert!(r.verdict_seconds.is_some_and(|t| t <= r.seconds), "{r:?}");
            }
            if stop_at_decision {
                vnncomp_total += at;
            } else {
                default_total += at;
            }
            verdicts.push(verdict);
        }
        assert_eq!(verdicts[0], verdicts[1], "{id} {}: default vs VNN-COMP mode", f[1]);
        assert_eq!(verdicts[0].as_str(), f[2], "{id} {}: expected {}", f[1], f[2]);
        ran += 1;
    }
    assert_eq!(ran, 36);
    // A figure, not an assertion (timing never is): BENCHMARKS.md has the table.
    eprintln!(
        "time to the verdict over the 36 dev instances: default mode {default_total:.2} s, \
         VNN-COMP mode {vnncomp_total:.2} s"
    );
}
