//! `vigil verify`: sound verification of properties — sat / unsat / unknown, with sound bounds
//! on the violation and, optionally, a hybrid probabilistic interval or a VNN-COMP result file.
//!
//! Every run decides the verdict first (and prints it, and writes the VNN-COMP result file, as
//! soon as it is known), then spends the rest of its budget on the violation bounds.

use crate::output::{check_samples, emit, emit_json, name, outln, refuse_overwriting_inputs};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use vigil_verify::{combined_verdict, Method, Options, Split};

#[derive(clap::Args)]
pub struct Args {
    /// Network: .safetensors or .onnx.
    #[arg(long)]
    model: PathBuf,
    /// Properties: .vnnlib or .toml. All boxes of the file form one instance (sat if any box
    /// is sat).
    #[arg(long)]
    property: PathBuf,
    /// Wall-clock budget, seconds: for the whole file when it is VNN-LIB (one instance, as
    /// VNN-COMP times it), for each property of a TOML file.
    #[arg(long, default_value_t = 60.0)]
    timeout: f64,
    /// After the verdict, refine the violation bounds until upper − lower ≤ GAP; 1 = the
    /// verdict only. Default 0.01, or 1 with --vnncomp-result.
    #[arg(long)]
    gap: Option<f64>,
    /// Also report a probabilistic interval at this confidence (e.g. 0.99): sound where the
    /// verifier decided, Clopper–Pearson from samples of the undecided boxes elsewhere.
    #[arg(long)]
    confidence: Option<f64>,
    /// Samples of the undecided boxes for --confidence (at most 10^9).
    #[arg(long, default_value_t = 20_000)]
    samples: u64,
    /// Write a VNN-COMP result file (sat + assignment / unsat / timeout / unknown) as soon as
    /// the verdict is known; the run then stops there unless --gap is given. Written
    /// atomically when OUT is a regular file (or new), directly when it is a device or FIFO
    /// such as /dev/stdout.
    #[arg(long, value_name = "OUT")]
    vnncomp_result: Option<PathBuf>,
    /// Box budget per property (with it, results are deterministic unless the timeout hits).
    #[arg(long)]
    max_boxes: Option<u64>,
    /// Bounding method: linear (symbolic intervals + back-substitution) or interval.
    #[arg(long, default_value = "linear", value_parser = ["linear", "interval"])]
    method: String,
    /// Split heuristic: influence or widest.
    #[arg(long, default_value = "influence", value_parser = ["influence", "widest"])]
    split: String,
    /// Seed of the counterexample search and the sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if args.timeout.is_nan() || args.timeout <= 0.0 {
        bail!("--timeout must be positive, got {}", args.timeout);
    }
    if args.confidence.is_some() && args.samples == 0 {
        bail!("--confidence needs --samples of at least 1");
    }
    if args.samples > 0 {
        check_samples(args.samples)?;
    }
    if let Some(out) = &args.vnncomp_result {
        let inputs = [("--model", args.model.as_path()), ("--property", args.property.as_path())];
        refuse_overwriting_inputs(out, "--vnncomp-result", &inputs)?;
    }
    let start = Instant::now();
    let net = vigil_nn::load(&args.model)
        .with_context(|| format!("loading the model {}", args.model.display()))?;
    let properties =
        vigil_spec::load_properties_for(&args.property, net.inputs(), net.outputs())
            .with_context(|| format!("reading the properties {}", args.property.display()))?;
    if properties.is_empty() {
        bail!("{}: the file holds no property", args.property.display());
    }
    // VNN-COMP times the verdict: with a result file and no --gap, the verdict only.
    let gap = args.gap.unwrap_or(if args.vnncomp_result.is_some() { 1.0 } else { 0.01 });
    let base = Options {
        timeout: args.timeout,
        gap,
        max_boxes: args.max_boxes,
        method: if args.method == "interval" { Method::Interval } else { Method::Linear },
        split: if args.split == "widest" { Split::Widest } else { Split::Influence },
        confidence: args.confidence,
        prob_samples: args.samples,
        seed: args.seed,
        ..Options::default()
    };
    // Every property is checked against the network before time is spent on any. A VNN-LIB
    // file is one instance: the budget is shared over its boxes (what loading took counts),
    // and boxes past the deadline are not started. A TOML file's properties get one budget
    // each.
    let one_instance = args.property.extension().is_some_and(|e| e == "vnnlib");
    let against = || format!("{} against {}", args.property.display(), args.model.display());
    // As soon as a verdict is known: the result file, and (text mode) a line saying so. A
    // write error is kept and reported after the run.
    let mut verdict_at: Option<f64> = None;
    let mut written = false;
    let mut write_error: Option<anyhow::Error> = None;
    let mut on_verdict = |n: &vigil_verify::VerdictNotice| {
        if one_instance || properties.len() == 1 {
            verdict_at = Some(start.elapsed().as_secs_f64());
        }
        if let (Some(out), Some(text)) =
            (&args.vnncomp_result, vigil_verify::vnncomp::verdict_text(n.verdict, n.counterexample))
        {
            match vigil_nn::write_output(out, text.as_bytes()) {
                Ok(()) => written = true,
                Err(e) => {
                    write_error =
                        Some(anyhow::Error::new(e).context(format!("writing {}", out.display())))
                }
            }
        }
        if !args.json {
            let who = if one_instance && properties.len() > 1 {
                "instance".to_string()
            } else {
                name(&properties[n.index].name).into_owned()
            };
            let mut line = String::new();
            outln!(line, "{who}: {} after {:.2} s", n.verdict.as_str(), n.seconds);
            let _ = emit(&line);
        }
    };
    let reports = if one_instance {
        let left = args.timeout - start.elapsed().as_secs_f64();
        let opts = Options { timeout: left.max(1e-3), ..base.clone() };
        vigil_verify::verify_instance_with(&net, &properties, &opts, &mut on_verdict)
            .with_context(against)?
    } else {
        vigil_verify::verify_all_with(&net, &properties, &base, &mut on_verdict)
            .with_context(against)?
    };
    if let Some(e) = write_error {
        return Err(e);
    }
    let verdict = combined_verdict(&reports);
    if let Some(out) = &args.vnncomp_result {
        if !written {
            // Unknown (or timeout): the file says so at the end.
            let text = vigil_verify::vnncomp::result_text(&reports);
            vigil_nn::write_output(out, text.as_bytes())
                .with_context(|| format!("writing {}", out.display()))?;
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    if args.json {
        let json = if reports.len() == 1 {
            let mut v = serde_json::to_value(&reports[0])?;
            v["model"] = serde_json::json!(args.model);
            v["seconds_total"] = serde_json::json!(seconds);
            // From the command's start, loading included, like seconds_total.
            v["verdict_seconds_total"] = serde_json::json!(verdict_at);
            v
        } else {
            let cex = reports.iter().find_map(|r| r.counterexample.clone());
            serde_json::json!({
                "model": args.model,
                "property": args.property,
                "verdict": verdict,
                "counterexample": cex,
                "boxes": reports.iter().map(|r| r.boxes).sum::<u64>(),
                "verdict_seconds": verdict_at,
                "seconds": seconds,
                "properties": reports,
            })
        };
        return emit_json(&json);
    }
    let mut text = String::new();
    let not_started =
        reports.iter().filter(|r| r.boxes == 0 && r.stop == vigil_verify::Stop::Timeout).count();
    for r in reports.iter().filter(|r| !(r.boxes == 0 && r.stop == vigil_verify::Stop::Timeout)) {
        outln!(
            text,
            "{}: {}{}  violation ∈ [{:.6}, {:.6}] (sound; gap {:.2e}), midpoint estimate {:.6} \
             (not a bound)  {} boxes, {:.2} s, stopped: {}",
            name(&r.property),
            r.verdict.as_str(),
            r.verdict_seconds.map_or(String::new(), |t| format!(" (after {t:.2} s)")),
            r.violation.lower,
            r.violation.upper,
            r.violation.gap,
            r.violation.midpoint_estimate,
            r.boxes,
            r.seconds,
            r.stop
        );
        if let Some(p) = &r.probabilistic {
            outln!(
                text,
                "  probabilistic (holds with probability ≥ {}): violation ∈ [{:.6}, {:.6}] from \
                 {} samples of the undecided {:.4} of the box (the part of the open {:.4} that \
                 no linear bound certifies)",
                p.confidence,
                p.lower,
                p.upper,
                p.samples,
                p.undecided_volume,
                p.open_volume
            );
        }
        if let Some(o) = r.open.as_ref().filter(|_| r.violation.gap > gap) {
            outln!(text, "  {}", open_line(o, r.open_boxes));
        }
        if let Some(c) = &r.counterexample {
            outln!(text, "  counterexample x = {:?}", c.inputs);
            outln!(text, "                 y = {:?}", c.outputs);
        }
    }
    if not_started > 0 {
        outln!(
            text,
            "{not_started} of {} boxes not started: the instance's {} s budget ran out first \
             (unknown, violation ∈ [0, 1])",
            reports.len(),
            args.timeout
        );
    }
    if reports.len() > 1 {
        outln!(text, "instance: {} ({:.2} s in all)", verdict.as_str(), seconds);
    }
    emit(&text)
}

/// What holds the gap open, on one line: the undecided volume, how often the open boxes were
/// halved along each free input (weighted by undecided volume; inputs halved less than once
/// in twenty boxes are counted, not listed), and the largest open box's unstable units.
fn open_line(o: &vigil_verify::OpenBoxes, boxes: u64) -> String {
    let free: Vec<(usize, f64)> =
        o.halvings.iter().enumerate().filter_map(|(i, h)| h.map(|h| (i, h))).collect();
    let split: Vec<String> =
        free.iter().filter(|(_, h)| *h >= 0.05).map(|(i, h)| format!("x{i} {h:.1}")).collect();
    let unsplit = free.len() - split.len();
    let units: Vec<String> =
        o.unstable_units.iter().zip(&o.layer_widths).map(|(u, w)| format!("{u}/{w}")).collect();
    format!(
        "open: {:.4} of the box undecided in {boxes} boxes; halvings per input: {}{}; unstable \
         units per hidden layer in the largest open box: {}",
        o.undecided,
        if split.is_empty() { "none".to_string() } else { split.join(", ") },
        if unsplit > 0 { format!(" ({unsplit} inputs never split)") } else { String::new() },
        units.join(", ")
    )
}
