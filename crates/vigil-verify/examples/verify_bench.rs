//! Benchmarks of vigil-verify, writing Markdown tables.
//!
//! ```text
//! cargo run --release -p vigil-verify --example verify_bench -- acas [--out FILE] [--results DIR]
//! cargo run --release -p vigil-verify --example verify_bench -- nav  [--out FILE] [--long S]
//! ```
//!
//! `acas` runs every instance of `shared/data/acasxu/expected_dev.csv` (VNN-COMP mode: stop at
//! the verdict, the instance's timeout), checks the result against the expected one, and
//! optionally writes a VNN-COMP result file per instance into DIR. `nav` reports the sound gap
//! reached on the navigation policy's p_forward boxes at 1.5 s and at `--long` seconds (60 by
//! default), beside interval-only bisection (ProVe's method) under the same budgets.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;
use vigil_verify::{combined_verdict, verify_all, Method, Options, Split, Verdict};

fn data() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data")
}

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let mode = args.first().map(String::as_str).unwrap_or("");
    let flag =
        |name: &str| args.iter().position(|a| a == name).and_then(|i| args.get(i + 1)).cloned();
    let out = flag("--out");
    let text = match mode {
        "acas" => acas(flag("--results").map(PathBuf::from), flag("--only")),
        "nav" => nav(flag("--long").map(|s| s.parse().expect("--long SECONDS")).unwrap_or(60.0)),
        _ => {
            eprintln!("usage: verify_bench acas [--out FILE] [--results DIR] | nav [--out FILE] [--long S]");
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
    let root = data().join("acasxu");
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

fn nav(long: f64) -> String {
    let root = data().join("nav");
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
                let opts =
                    Options { timeout: budget, gap: 0.0, method, split, ..Options::default() };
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
