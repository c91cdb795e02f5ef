//! Benchmarks of vigil-verify, writing Markdown tables.
//!
//! ```text
//! cargo run --release -p vigil-verify --example verify_bench -- acas [--out FILE] [--results DIR]
//! cargo run --release -p vigil-verify --example verify_bench -- acas --all [--out FILE] [--results DIR]
//! cargo run --release -p vigil-verify --example verify_bench -- nav  [--out FILE] [--long S]
//! ```
//!
//! `acas` runs every instance of `data/acasxu/expected_dev.csv` (VNN-COMP mode: stop at
//! the verdict, the instance's timeout), checks the result against the expected one, and
//! optionally writes a VNN-COMP result file per instance into DIR. `acas --all` runs
//! properties 1–4 on all 45 networks (180 instances, 116 s each, as in VNN-COMP 2023): the
//! expected result is known only for the 1_x networks; every `sat` counterexample is re-checked
//! with onnxruntime (`tests/check_cex.py`) and a rejected one counts as a wrong answer. `nav` reports the sound gap
//! reached on the navigation policy's p_forward boxes at 1.5 s and at `--long` seconds (60 by
//! default), beside interval-only bisection (ProVe's method) under the same budgets.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_verify::{combined_verdict, verify_all, Method, Options, Split, Verdict};

/// The repository's test data folder, `data/` (see `data/README.md`).
fn data_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../data")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map(String::as_str).unwrap_or("");
    let flag =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let out = flag("--out");
    let text = match mode {
        "acas" if args.iter().any(|a| a == "--all") => {
            acas_all(flag("--results").map(PathBuf::from), flag("--only"))
        }
        "acas" => acas(flag("--results").map(PathBuf::from), flag("--only")),
        "nav" => nav(flag("--long").map(|s| s.parse().expect("--long SECONDS")).unwrap_or(60.0)),
        _ => {
            eprintln!(
                "usage: verify_bench acas [--all] [--out FILE] [--results DIR] | nav [--out FILE] [--long S]"
            );
            std::process::exit(2);
        }
    };
    print!("{text}");
    if let Some(out) = out {
        std::fs::write(&out, &text).expect("writing the table");
        eprintln!("wrote {out}");
    }
}

fn acas(results: Option<PathBuf>, only: Option<String>) -> String {
    let root = data_dir().join("acasxu");
    let csv = std::fs::read_to_string(root.join("expected_dev.csv")).expect("expected_dev.csv");
    let mut table = String::new();
    let _ = writeln!(table, "| instance | expected | result | seconds | boxes |");
    let _ = writeln!(table, "|---|---|---|---:|---:|");
    let (mut total, mut wrong, mut unsolved) = (0.0, 0, 0);
    if let Some(dir) = &results {
        std::fs::create_dir_all(dir).expect("results dir");
    }
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (net_name, prop, expected, timeout) = (f[0], f[1], f[2], f[3].parse::<f64>().unwrap());
        let id = format!(
            "{}_{}",
            net_name.trim_start_matches("ACASXU_run2a_").trim_end_matches("_batch_2000"),
            prop
        );
        if only.as_deref().is_some_and(|o| !id.contains(o)) {
            continue;
        }
        let start = Instant::now();
        let net =
            vigil_nn::load(&root.join("onnx").join(format!("{net_name}.onnx"))).expect("network");
        let props =
            vigil_spec::load_properties(&root.join("vnnlib").join(format!("{prop}.vnnlib")))
                .expect("property");
        let opts = Options { timeout, stop_at_decision: true, ..Options::default() };
        let reports = verify_all(&net, &props, &opts).expect("verify");
        let secs = start.elapsed().as_secs_f64();
        let verdict = combined_verdict(&reports);
        let got = verdict.as_str();
        if verdict == Verdict::Unknown {
            unsolved += 1;
        } else if got != expected {
            wrong += 1;
        }
        total += secs;
        let boxes: u64 = reports.iter().map(|r| r.boxes).sum();
        let _ = writeln!(table, "| {id} | {expected} | {got} | {secs:.3} | {boxes} |");
        eprintln!("{id}: expected {expected}, got {got} in {secs:.3} s ({boxes} boxes)");
        if let Some(dir) = &results {
            std::fs::write(
                dir.join(format!("{id}.txt")),
                vigil_verify::vnncomp::result_text(&reports),
            )
            .expect("result file");
        }
    }
    let _ = writeln!(
        table,
        "\nTotal {total:.2} s (loading included, one process); wrong answers: {wrong}; unsolved: {unsolved}."
    );
    table
}

/// One VNN-COMP ACAS Xu instance: verdict, seconds (loading included), boxes, result text.
fn acas_instance(net_name: &str, prop: &str, timeout: f64) -> (Verdict, f64, u64, String) {
    let root = data_dir().join("acasxu");
    let start = Instant::now();
    let net = vigil_nn::load(&root.join("onnx").join(format!("{net_name}.onnx"))).expect("network");
    let props = vigil_spec::load_properties(&root.join("vnnlib").join(format!("{prop}.vnnlib")))
        .expect("property");
    let mut opts = Options { timeout, stop_at_decision: true, ..Options::default() };
    // Overrides for experiments (not used by the documented commands).
    if let Ok(v) = std::env::var("VB_ALPHA") {
        opts.decision_alpha_iters = v.parse().expect("VB_ALPHA");
    }
    if std::env::var("VB_WIDEST").is_ok() {
        opts.split = Split::Widest;
    }
    let reports = verify_all(&net, &props, &opts).expect("verify");
    let secs = start.elapsed().as_secs_f64();
    let boxes: u64 = reports.iter().map(|r| r.boxes).sum();
    (combined_verdict(&reports), secs, boxes, vigil_verify::vnncomp::result_text(&reports))
}

/// Properties 1–4 on all 45 networks; sat answers re-checked by onnxruntime.
fn acas_all(results: Option<PathBuf>, only: Option<String>) -> String {
    let root = data_dir().join("acasxu");
    let csv = std::fs::read_to_string(root.join("expected_dev.csv")).expect("expected_dev.csv");
    let expected: std::collections::HashMap<(String, String), String> = csv
        .lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            ((f[0].to_string(), f[1].to_string()), f[2].to_string())
        })
        .collect();
    let dir = results.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("vigil-acas-all-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).expect("results dir");
    // (id, expected, verdict, seconds, boxes)
    let mut rows: Vec<(String, String, Verdict, f64, u64)> = Vec::new();
    let mut to_check: Vec<String> = Vec::new();
    for prop in ["prop_1", "prop_2", "prop_3", "prop_4"] {
        for a in 1..=5 {
            for b in 1..=9 {
                let net_name = format!("ACASXU_run2a_{a}_{b}_batch_2000");
                let id = format!("{a}_{b}_{prop}");
                if only.as_deref().is_some_and(|o| !id.contains(o)) {
                    continue;
                }
                let exp = expected
                    .get(&(net_name.clone(), prop.to_string()))
                    .cloned()
                    .unwrap_or_else(|| "—".into());
                let (verdict, secs, boxes, text) = acas_instance(&net_name, prop, 116.0);
                let file = dir.join(format!("{id}.txt"));
                std::fs::write(&file, text).expect("result file");
                if verdict == Verdict::Sat {
                    to_check.extend([
                        root.join("onnx").join(format!("{net_name}.onnx")).display().to_string(),
                        root.join("vnnlib").join(format!("{prop}.vnnlib")).display().to_string(),
                        file.display().to_string(),
                    ]);
                }
                eprintln!(
                    "{id}: expected {exp}, got {} in {secs:.3} s ({boxes} boxes)",
                    verdict.as_str()
                );
                rows.push((id, exp, verdict, secs, boxes));
            }
        }
    }
    // One onnxruntime process for all counterexamples; a rejected one is a wrong answer.
    let mut rejected: Vec<String> = Vec::new();
    if !to_check.is_empty() {
        let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/check_cex.py");
        let out =
            std::process::Command::new("python3").arg(&script).args(&to_check).output().expect(
                "python3 (with numpy and onnxruntime) is required to check counterexamples",
            );
        let stdout = String::from_utf8_lossy(&out.stdout);
        let ok = stdout.lines().filter(|l| l.starts_with("ok ")).count();
        for line in stdout.lines().filter(|l| l.starts_with("FAIL")) {
            eprintln!("{line}");
            rejected.push(line.to_string());
        }
        assert_eq!(
            ok + rejected.len(),
            to_check.len() / 3,
            "check_cex.py did not report on every file:\n{stdout}{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    let is_rejected = |id: &str| rejected.iter().any(|l| l.contains(&format!("/{id}.txt")));
    let mut table = String::new();
    let _ = writeln!(table, "| instance | expected | result | seconds | boxes |");
    let _ = writeln!(table, "|---|---|---|---:|---:|");
    let (mut total, mut wrong, mut unsolved) = (0.0, 0, 0);
    let mut count = [0usize; 3];
    for (id, exp, verdict, secs, boxes) in &rows {
        let got = verdict.as_str();
        match verdict {
            Verdict::Sat => count[0] += 1,
            Verdict::Unsat => count[1] += 1,
            Verdict::Unknown => count[2] += 1,
        }
        let bad_cex = *verdict == Verdict::Sat && is_rejected(id);
        if *verdict == Verdict::Unknown {
            unsolved += 1;
        } else if bad_cex || (exp != "—" && got != exp) {
            wrong += 1;
        }
        total += secs;
        let mark = if bad_cex { " (cex rejected)" } else { "" };
        let _ = writeln!(table, "| {id} | {exp} | {got}{mark} | {secs:.3} | {boxes} |");
    }
    let mut by_time: Vec<&(String, String, Verdict, f64, u64)> = rows.iter().collect();
    by_time.sort_by(|x, y| y.3.total_cmp(&x.3));
    let slowest: Vec<String> =
        by_time.iter().take(10).map(|r| format!("{} {:.2} s", r.0, r.3)).collect();
    let _ = writeln!(
        table,
        "\n{} instances, total {total:.2} s (loading included, one process); sat {}, unsat {}, \
         unknown/timeout {}; wrong answers: {wrong} (expected result known for the 1_x \
         networks; {} sat counterexamples checked by onnxruntime, {} rejected); unsolved: \
         {unsolved}.\n\nSlowest: {}.",
        rows.len(),
        count[0],
        count[1],
        count[2],
        to_check.len() / 3,
        rejected.len(),
        slowest.join(", ")
    );
    table
}

fn nav(long: f64) -> String {
    let root = data_dir().join("nav");
    let net = vigil_nn::load(&root.join("random-13-64-64-6.onnx")).expect("network");
    let mut table = String::new();
    let _ = writeln!(
        table,
        "| box | method | budget s | lower | upper | sound gap | boxes | true violation |"
    );
    let _ = writeln!(table, "|---|---|---:|---:|---:|---:|---:|---:|");
    for (file, truth) in [("p_forward_slice5.vnnlib", 0.23151), ("p_forward.vnnlib", 0.27481)] {
        let props = vigil_spec::load_properties(&root.join(file)).expect("property");
        for (name, method, split) in [
            ("vigil (linear bounds + partial certificates)", Method::Linear, Split::Influence),
            ("interval bisection (ProVe)", Method::Interval, Split::Widest),
        ] {
            for budget in [1.5, long] {
                let mut opts =
                    Options { timeout: budget, gap: 0.0, method, split, ..Options::default() };
                if let Ok(v) = std::env::var("VB_ALPHA") {
                    opts.alpha_iters = v.parse().expect("VB_ALPHA");
                }
                let r = &verify_all(&net, &props, &opts).expect("verify")[0];
                let v = &r.violation;
                assert!(
                    v.lower <= truth + 0.002 && truth - 0.002 <= v.upper,
                    "bounds miss the truth"
                );
                let _ = writeln!(
                    table,
                    "| {file} | {name} | {budget} | {:.4} | {:.4} | {:.4} | {} | {truth} |",
                    v.lower, v.upper, v.gap, r.boxes
                );
                eprintln!(
                    "{file} {name} {budget}s: [{:.4}, {:.4}] gap {:.4}, {} boxes",
                    v.lower, v.upper, v.gap, r.boxes
                );
            }
        }
    }
    table
}
