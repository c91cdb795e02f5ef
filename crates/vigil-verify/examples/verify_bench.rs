//! Benchmarks of vigil-verify, writing Markdown tables.
//!
//! ```text
//! cargo run --release -p vigil-verify --example verify_bench -- acas [--out FILE] [--results DIR]
//! cargo run --release -p vigil-verify --example verify_bench -- acas --all [--mode default|vnncomp] [--out FILE] [--results DIR]
//! cargo run --release -p vigil-verify --example verify_bench -- nav  [--out FILE] [--long S]
//! cargo run --release -p vigil-verify --example verify_bench -- curves [--cases hard] [--until S] [--out FILE]
//! ```
//!
//! `acas` runs every instance of `data/acasxu/expected_dev.csv` twice, in default mode (the
//! verdict, then the violation bounds to a gap of 0.01 or the timeout: what `vigil verify`
//! does) and in VNN-COMP mode (stop at the verdict: `vigil verify --vnncomp-result`), with the
//! instance's timeout, checks both verdicts against the expected one and compares the times to
//! the verdict. `acas --all` runs all 186 instances of `data/acasxu/instances.csv` (45 networks
//! × props 1–4, props 5–10 on their networks, 116 s each) in one mode (default mode unless
//! `--mode vnncomp`): the expected result is known only for the dev set; every `sat`
//! counterexample is re-checked with onnxruntime (`tests/check_cex.py`) and a rejected one
//! counts as a wrong answer. `nav` reports the sound gap reached on the navigation policy's
//! p_forward boxes at 1.5 s and at `--long` seconds (60 by default), beside interval-only
//! bisection (ProVe's method) under the same budgets. `curves` records the sound gap against
//! time (1, 10, 60 and 300 s, or up to `--until`) in one run per (network, property, method):
//! the random network on the full p_forward box and the shipped trained policy on p_forward,
//! p_left and p_right; with `--cases hard` (marks at 1, 3, 10, 30 and 60 s) the trained
//! 8- and 23-input TurtleBot policies of `data/verify` and the random 23-input network, each
//! on its own box. `VB_TRUTH` sets the sampled truth's sample count (10⁶).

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
        "acas" if args.iter().any(|a| a == "--all") => acas_all(
            flag("--results").map(PathBuf::from),
            flag("--only"),
            flag("--mode").as_deref() == Some("vnncomp"),
        ),
        "acas" => acas(flag("--results").map(PathBuf::from), flag("--only")),
        "nav" => nav(flag("--long").map(|s| s.parse().expect("--long SECONDS")).unwrap_or(60.0)),
        "curves" => curves(
            flag("--until").map(|s| s.parse().expect("--until SECONDS")).unwrap_or(300.0),
            flag("--only"),
            flag("--cases").as_deref() == Some("hard"),
        ),
        _ => {
            eprintln!(
                "usage: verify_bench acas [--all [--mode default|vnncomp]] [--out FILE] [--results DIR] \
                 | nav [--out FILE] [--long S] | curves [--cases hard] [--until S] [--out FILE]"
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

/// One run of an ACAS Xu instance, as `vigil verify` runs it.
struct Run {
    verdict: Verdict,
    /// From the start (loading included) to the verdict; `None` if it stayed unknown.
    verdict_seconds: Option<f64>,
    /// The whole run, loading included.
    seconds: f64,
    boxes: u64,
    /// The largest sound gap over the instance's boxes at the end.
    gap: f64,
    result: String,
}

/// `vnncomp`: stop at the verdict (`vigil verify --vnncomp-result`); else default mode (the
/// verdict, then the violation bounds to a gap of 0.01 or the timeout: `vigil verify`).
fn acas_run(net_name: &str, prop: &str, timeout: f64, vnncomp: bool) -> Run {
    let root = data_dir().join("acasxu");
    let start = Instant::now();
    let net = vigil_nn::load(&root.join("onnx").join(format!("{net_name}.onnx"))).expect("network");
    let props = vigil_spec::load_properties(&root.join("vnnlib").join(format!("{prop}.vnnlib")))
        .expect("property");
    let mut opts = Options { timeout, stop_at_decision: vnncomp, ..Options::default() };
    // Overrides for experiments (not used by the documented commands).
    if let Ok(v) = std::env::var("VB_ALPHA") {
        opts.decision_alpha_iters = v.parse().expect("VB_ALPHA");
    }
    if std::env::var("VB_WIDEST").is_ok() {
        opts.split = Split::Widest;
    }
    if let Ok(v) = std::env::var("VB_PW") {
        opts.priority_weight = if v == "none" { None } else { Some(v.parse().expect("VB_PW")) };
    }
    let left = timeout - start.elapsed().as_secs_f64();
    let opts = Options { timeout: left.max(1e-3), ..opts };
    let mut verdict_seconds = None;
    let reports = vigil_verify::verify_instance_with(&net, &props, &opts, &mut |_| {
        verdict_seconds = Some(start.elapsed().as_secs_f64())
    })
    .expect("verify");
    let seconds = start.elapsed().as_secs_f64();
    Run {
        verdict: combined_verdict(&reports),
        verdict_seconds,
        seconds,
        boxes: reports.iter().map(|r| r.boxes).sum(),
        gap: reports.iter().map(|r| r.violation.gap).fold(0.0, f64::max),
        result: vigil_verify::vnncomp::result_text(&reports),
    }
}

fn short_id(net_name: &str, prop: &str) -> String {
    format!(
        "{}_{}",
        net_name.trim_start_matches("ACASXU_run2a_").trim_end_matches("_batch_2000"),
        prop
    )
}

fn secs(t: Option<f64>) -> String {
    t.map_or("—".into(), |t| format!("{t:.3}"))
}

/// The dev set in both modes.
fn acas(results: Option<PathBuf>, only: Option<String>) -> String {
    let root = data_dir().join("acasxu");
    let csv = std::fs::read_to_string(root.join("expected_dev.csv")).expect("expected_dev.csv");
    let mut table = String::new();
    let _ = writeln!(
        table,
        "| instance | expected | default: result | verdict s | run s | gap | boxes | VNN-COMP: result | verdict s | ratio |"
    );
    let _ = writeln!(table, "|---|---|---|---:|---:|---:|---:|---|---:|---:|");
    let (mut tot_d, mut tot_dv, mut tot_v) = (0.0, 0.0, 0.0);
    let (mut wrong, mut unsolved, mut differ) = (0, 0, 0);
    let mut worst: (f64, String) = (0.0, String::new());
    if let Some(dir) = &results {
        std::fs::create_dir_all(dir).expect("results dir");
    }
    for line in csv.lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let (net_name, prop, expected, timeout) = (f[0], f[1], f[2], f[3].parse::<f64>().unwrap());
        let id = short_id(net_name, prop);
        if only.as_deref().is_some_and(|o| !id.contains(o)) {
            continue;
        }
        let v = acas_run(net_name, prop, timeout, true);
        let d = acas_run(net_name, prop, timeout, false);
        for r in [&d, &v] {
            if r.verdict == Verdict::Unknown {
                unsolved += 1;
            } else if r.verdict.as_str() != expected {
                wrong += 1;
            }
        }
        if d.verdict != v.verdict {
            differ += 1;
        }
        tot_d += d.seconds;
        tot_dv += d.verdict_seconds.unwrap_or(d.seconds);
        tot_v += v.verdict_seconds.unwrap_or(v.seconds);
        let ratio = d.verdict_seconds.unwrap_or(d.seconds) / v.verdict_seconds.unwrap_or(v.seconds);
        if ratio > worst.0 {
            worst = (ratio, id.clone());
        }
        let _ = writeln!(
            table,
            "| {id} | {expected} | {} | {} | {:.3} | {:.4} | {} | {} | {} | {ratio:.2} |",
            d.verdict.as_str(),
            secs(d.verdict_seconds),
            d.seconds,
            d.gap,
            d.boxes,
            v.verdict.as_str(),
            secs(v.verdict_seconds),
        );
        eprintln!(
            "{id}: expected {expected}; default {} after {} s (run {:.3} s, gap {:.4}); VNN-COMP {} after {} s",
            d.verdict.as_str(),
            secs(d.verdict_seconds),
            d.seconds,
            d.gap,
            v.verdict.as_str(),
            secs(v.verdict_seconds)
        );
        if let Some(dir) = &results {
            std::fs::write(dir.join(format!("{id}.txt")), &v.result).expect("result file");
        }
    }
    let _ = writeln!(
        table,
        "\nTime to the verdict (loading included, one process): default mode {tot_dv:.2} s, \
         VNN-COMP mode {tot_v:.2} s (ratio {:.2}; largest per-instance ratio {:.2}, {}); default \
         mode's whole runs {tot_d:.2} s. Wrong answers: {wrong}; unsolved: {unsolved}; verdicts \
         that differ between the modes: {differ}.",
        tot_dv / tot_v,
        worst.0,
        worst.1
    );
    table
}

/// All 186 instances of `instances.csv` in one mode; sat answers re-checked by onnxruntime.
fn acas_all(results: Option<PathBuf>, only: Option<String>, vnncomp: bool) -> String {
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
    let list = std::fs::read_to_string(root.join("instances.csv")).expect("instances.csv");
    let dir = results.unwrap_or_else(|| {
        std::env::temp_dir().join(format!("vigil-acas-all-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir).expect("results dir");
    let mut rows: Vec<(String, String, String, Run)> = Vec::new();
    let mut to_check: Vec<String> = Vec::new();
    for line in list.lines().skip(1).filter(|l| !l.trim().is_empty()) {
        let f: Vec<&str> = line.split(',').collect();
        let (net_name, prop, timeout) = (f[0], f[1], f[2].trim().parse::<f64>().expect("timeout"));
        let id = short_id(net_name, prop);
        if only.as_deref().is_some_and(|o| !id.contains(o)) {
            continue;
        }
        let exp = expected
            .get(&(net_name.to_string(), prop.to_string()))
            .cloned()
            .unwrap_or_else(|| "—".into());
        let run = acas_run(net_name, prop, timeout, vnncomp);
        let file = dir.join(format!("{id}.txt"));
        std::fs::write(&file, &run.result).expect("result file");
        if run.verdict == Verdict::Sat {
            to_check.extend([
                root.join("onnx").join(format!("{net_name}.onnx")).display().to_string(),
                root.join("vnnlib").join(format!("{prop}.vnnlib")).display().to_string(),
                file.display().to_string(),
            ]);
        }
        eprintln!(
            "{id}: expected {exp}, got {} after {} s (run {:.3} s, gap {:.4}, {} boxes)",
            run.verdict.as_str(),
            secs(run.verdict_seconds),
            run.seconds,
            run.gap,
            run.boxes
        );
        rows.push((id, prop.to_string(), exp, run));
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
    let _ = writeln!(table, "| instance | expected | result | verdict s | run s | gap | boxes |");
    let _ = writeln!(table, "|---|---|---|---:|---:|---:|---:|");
    let (mut total_v, mut total, mut wrong, mut unsolved) = (0.0, 0.0, 0, 0);
    let mut count = [0usize; 3];
    // Per property: instances, verdict seconds, run seconds.
    let mut per: std::collections::BTreeMap<usize, (usize, f64, f64)> = Default::default();
    for (id, prop, exp, run) in &rows {
        let got = run.verdict.as_str();
        match run.verdict {
            Verdict::Sat => count[0] += 1,
            Verdict::Unsat => count[1] += 1,
            Verdict::Unknown => count[2] += 1,
        }
        let bad_cex = run.verdict == Verdict::Sat && is_rejected(id);
        if run.verdict == Verdict::Unknown {
            unsolved += 1;
        } else if bad_cex || (exp != "—" && got != exp) {
            wrong += 1;
        }
        let tv = run.verdict_seconds.unwrap_or(run.seconds);
        total_v += tv;
        total += run.seconds;
        let k: usize = prop.trim_start_matches("prop_").parse().expect("prop_N");
        let e = per.entry(k).or_default();
        e.0 += 1;
        e.1 += tv;
        e.2 += run.seconds;
        let mark = if bad_cex { " (cex rejected)" } else { "" };
        let _ = writeln!(
            table,
            "| {id} | {exp} | {got}{mark} | {} | {:.3} | {:.4} | {} |",
            secs(run.verdict_seconds),
            run.seconds,
            run.gap,
            run.boxes
        );
    }
    let mut by_time: Vec<&(String, String, String, Run)> = rows.iter().collect();
    by_time.sort_by(|x, y| {
        y.3.verdict_seconds
            .unwrap_or(y.3.seconds)
            .total_cmp(&x.3.verdict_seconds.unwrap_or(x.3.seconds))
    });
    let slowest: Vec<String> = by_time
        .iter()
        .take(10)
        .map(|r| format!("{} {:.2} s", r.0, r.3.verdict_seconds.unwrap_or(r.3.seconds)))
        .collect();
    let _ = writeln!(
        table,
        "\n{} instances ({} mode), time to the verdict {total_v:.2} s in total, whole runs \
         {total:.2} s (loading included, one process); sat {}, unsat {}, unknown/timeout {}; \
         wrong answers: {wrong} (expected result known for the dev set; {} sat counterexamples \
         checked by onnxruntime, {} rejected); unsolved: {unsolved}.\n\nSlowest to the verdict: \
         {}.\n",
        rows.len(),
        if vnncomp { "VNN-COMP" } else { "default" },
        count[0],
        count[1],
        count[2],
        to_check.len() / 3,
        rejected.len(),
        slowest.join(", ")
    );
    let _ = writeln!(table, "| property | instances | verdict s | run s |");
    let _ = writeln!(table, "|---|---:|---:|---:|");
    for (k, (n, tv, t)) in &per {
        let _ = writeln!(table, "| prop_{k} | {n} | {tv:.2} | {t:.2} |");
    }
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

/// The sound gap against time, one run per (network, property, method).
fn curves(until: f64, only: Option<String>, hard: bool) -> String {
    let data = data_dir();
    let examples = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples");
    let marks: &[f64] =
        if hard { &[1.0, 3.0, 10.0, 30.0, 60.0] } else { &[1.0, 10.0, 60.0, 300.0] };
    let times: Vec<f64> = marks.iter().copied().filter(|&t| t <= until).chain([until]).collect();
    let mut times = times;
    times.dedup();
    let verify = data.join("verify");
    let hard_cases: Vec<(&str, PathBuf, PathBuf)> = vec![
        (
            "trained 8-64-64-6",
            verify.join("turtlebot-ppo-8-64-64-6.safetensors"),
            verify.join("p_forward_8.vnnlib"),
        ),
        (
            "trained 8-256-256-2",
            verify.join("turtlebot-ppo-8-256-256-2.safetensors"),
            verify.join("left_fast_8.vnnlib"),
        ),
        (
            "trained 23-256-256-6",
            verify.join("turtlebot-ppo-23-256-256-6.safetensors"),
            verify.join("front_23_hard_left.vnnlib"),
        ),
        (
            "random 23-256-256-5",
            verify.join("turtlebot-random-23-256-256-5.safetensors"),
            verify.join("p_front_23.vnnlib"),
        ),
    ];
    let nav_cases: Vec<(&str, PathBuf, PathBuf)> = vec![
        (
            "random 13-64-64-6",
            data.join("nav/random-13-64-64-6.onnx"),
            data.join("nav/p_forward.vnnlib"),
        ),
        (
            "trained nav-policy",
            examples.join("nav-policy.safetensors"),
            examples.join("properties/p_forward.vnnlib"),
        ),
        (
            "trained nav-policy",
            examples.join("nav-policy.safetensors"),
            examples.join("properties/p_left.vnnlib"),
        ),
        (
            "trained nav-policy",
            examples.join("nav-policy.safetensors"),
            examples.join("properties/p_right.vnnlib"),
        ),
    ];
    let cases = if hard { hard_cases } else { nav_cases };
    let mut table = String::new();
    let head: Vec<String> = times.iter().map(|t| format!("gap at {t} s")).collect();
    let _ = writeln!(
        table,
        "| network | property | method | {} | final bounds | boxes | stop | sampled violation (99.9%) |",
        head.join(" | ")
    );
    let _ = writeln!(table, "|---|---|---|{}---|---:|---|---|", "---:|".repeat(times.len()));
    for (label, model, property) in &cases {
        let net = vigil_nn::load(model).expect("network");
        let props = vigil_spec::load_properties_for(property, net.inputs(), net.outputs())
            .expect("property");
        let prop = &props[0];
        if only.as_deref().is_some_and(|o| !format!("{label} {}", prop.name).contains(o)) {
            continue;
        }
        // The truth by sampling (f64 forward passes of the same problem).
        let problem = vigil_verify::Problem::new(&net, prop).expect("problem");
        let (lo, hi) = problem.root_box();
        let mut state = 0x2545F4914F6CDD1Du64;
        let n: u64 = std::env::var("VB_TRUTH").map_or(1_000_000, |v| v.parse().expect("VB_TRUTH"));
        let mut k = 0u64;
        let mut x = vec![0.0; lo.len()];
        for _ in 0..n {
            for i in 0..lo.len() {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let u = (state >> 11) as f64 / (1u64 << 53) as f64;
                x[i] = lo[i] + (hi[i] - lo[i]) * u;
            }
            if problem.unsafety_at(&x) <= 0.0 {
                k += 1;
            }
        }
        let (tlo, thi) = vigil_spec::clopper_pearson(k, n, 0.999).expect("a valid confidence");
        for (name, method, split) in [
            ("vigil", Method::Linear, Split::Influence),
            ("interval bisection (ProVe)", Method::Interval, Split::Widest),
        ] {
            let mut opts = Options {
                timeout: until,
                gap: 0.0,
                method,
                split,
                checkpoints: times.clone(),
                ..Options::default()
            };
            // Overrides for experiments (not used by the documented commands).
            if let Ok(v) = std::env::var("VB_VALPHA") {
                opts.alpha_iters = v.parse().expect("VB_VALPHA");
            }
            if let Ok(v) = std::env::var("VB_BOXES") {
                opts.max_boxes = Some(v.parse().expect("VB_BOXES"));
            }
            if let Ok(v) = std::env::var("VB_PW") {
                opts.priority_weight = (v != "none").then(|| v.parse().expect("VB_PW"));
            }
            if std::env::var("VB_CENTRE").is_ok() {
                opts.alpha_centre = true;
            }
            if std::env::var("VB_NO_COMBINE").is_ok() {
                opts.combine = false;
            }
            if let Ok(v) = std::env::var("VB_CANDS") {
                opts.split_candidates = v.parse().expect("VB_CANDS");
            }
            if std::env::var("VB_SPLIT").is_ok_and(|v| v == "widest") {
                opts.split = Split::Widest;
            }
            if (hard || std::env::var("VB_NO_INTERVAL").is_ok()) && method == Method::Interval {
                continue;
            }
            let r = &verify_all(&net, std::slice::from_ref(prop), &opts).expect("verify")[0];
            let v = &r.violation;
            assert!(v.lower <= thi && tlo <= v.upper, "bounds {v:?} miss the sampled truth");
            let cells: Vec<String> = times
                .iter()
                .map(|&t| {
                    r.checkpoints
                        .iter()
                        .find(|c| c.seconds >= t - 1e-9 && c.seconds < t + 0.5 * t.max(1.0))
                        .or_else(|| r.checkpoints.iter().find(|c| (c.seconds - t).abs() < 1e-9))
                        .map_or("—".into(), |c| format!("{:.4}", c.upper - c.lower))
                })
                .collect();
            let _ = writeln!(
                table,
                "| {label} | {} | {name} | {} | [{:.4}, {:.4}] | {} | {} | {:.4} [{tlo:.4}, {thi:.4}] |",
                prop.name,
                cells.join(" | "),
                v.lower,
                v.upper,
                r.boxes,
                r.stop,
                k as f64 / n as f64
            );
            eprintln!(
                "{label} {} {name}: gaps {:?}, final [{:.4}, {:.4}], {} boxes, {}",
                prop.name,
                r.checkpoints.iter().map(|c| (c.seconds, c.upper - c.lower)).collect::<Vec<_>>(),
                v.lower,
                v.upper,
                r.boxes,
                r.stop
            );
        }
    }
    table
}
