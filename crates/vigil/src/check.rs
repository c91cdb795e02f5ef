//! `vigil check`: the main job — for each property, the sampled violation (Algorithm 1 over
//! the whole box) beside the verifier's answer: verdict, sound bounds and the hybrid
//! probabilistic interval. The verifier decides each verdict first; the table's row shows it
//! (and its time) as soon as it is known, then the bounds when the property's budget is spent.

use crate::output::{check_samples, emit, emit_json, name, outln};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use vigil_spec::ViolationEstimator;
use vigil_verify::Options;

#[derive(clap::Args)]
pub struct Args {
    /// Policy network: .safetensors or .onnx.
    #[arg(long, default_value = "examples/nav-policy.safetensors")]
    model: PathBuf,
    /// Properties: .vnnlib or .toml.
    #[arg(long, default_value = "examples/properties/nav.toml")]
    property: PathBuf,
    /// Uniform samples per property for the estimate.
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Verifier budget per property, seconds.
    #[arg(long, default_value_t = 5.0)]
    timeout: f64,
    /// After the verdict, refine the sound bounds until upper − lower ≤ GAP (1 = the verdict
    /// only).
    #[arg(long, default_value_t = 0.01)]
    gap: f64,
    /// Confidence of the sampled and hybrid intervals.
    #[arg(long, default_value_t = 0.95)]
    confidence: f64,
    /// Seed of the sampling and the counterexample search.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if !(args.confidence > 0.0 && args.confidence < 1.0) {
        bail!("--confidence must lie strictly between 0 and 1, got {}", args.confidence);
    }
    check_samples(args.samples as u64)?;
    if !(0.0..=1.0).contains(&args.gap) {
        bail!("--gap must lie in [0, 1], got {}", args.gap);
    }
    let net = vigil_nn::load(&args.model)?;
    let properties = vigil_spec::load_properties_for(&args.property, net.inputs(), net.outputs())?;
    let mut estimator = ViolationEstimator::new(args.samples, args.seed).context("--samples")?;
    let estimate = estimator
        .estimate(&net, None, &properties)
        .with_context(|| format!("{} against {}", args.property.display(), args.model.display()))?;
    let options = Options {
        timeout: args.timeout,
        gap: args.gap,
        confidence: Some(args.confidence),
        seed: args.seed,
        ..Options::default()
    };
    if args.json {
        let reports = vigil_verify::verify_all(&net, &properties, &options)?;
        let rows: Vec<_> = estimate
            .active
            .iter()
            .zip(&reports)
            .map(|(e, r)| {
                Ok(serde_json::json!({
                    "property": e.name,
                    "sampled": {"samples": e.samples, "violations": e.violations,
                                "violation": e.violation, "interval": e.interval(args.confidence)?},
                    "verified": r,
                }))
            })
            .collect::<Result<_, vigil_spec::SpecError>>()?;
        return emit_json(&serde_json::json!({
            "model": args.model, "property_file": args.property,
            "confidence": args.confidence, "properties": rows,
        }));
    }
    let mut text = String::new();
    let pct = args.confidence * 100.0;
    outln!(text, "model    {} ({})", args.model.display(), net.shape_string());
    outln!(text, "property {}", args.property.display());
    outln!(
        text,
        "{:<14} {:>9} {:>20}  {:<8} {:>9} {:>20} {:>20}",
        "",
        "sampled",
        format!("{pct}% interval"),
        "verdict",
        "after s",
        "sound bounds",
        format!("hybrid {pct}%")
    );
    emit(&text)?;
    // Each row is written in two parts: up to the verdict as soon as the verifier knows it,
    // the bounds when the property's budget is spent.
    for (i, e) in estimate.active.iter().enumerate() {
        let (lo, hi) = e.interval(args.confidence)?;
        let head = format!(
            "{:<14} {:>9.4} {:>20}  ",
            name(&e.name),
            e.violation,
            format!("[{lo:.4}, {hi:.4}]")
        );
        let mut shown = false;
        let problem = vigil_verify::Problem::new(&net, &properties[i])?;
        let r = problem.verify_with(&options, &mut |n| {
            shown = true;
            let _ = emit(&format!("{head}{:<8} {:>9.3} ", n.verdict.as_str(), n.seconds));
        })?;
        let hybrid = r
            .probabilistic
            .as_ref()
            .map_or("-".to_string(), |p| format!("[{:.4}, {:.4}]", p.lower, p.upper));
        let mut row = if shown {
            String::new()
        } else {
            format!("{head}{:<8} {:>9} ", r.verdict.as_str(), "-")
        };
        outln!(
            row,
            "{:>20} {:>20}",
            format!("[{:.4}, {:.4}]", r.violation.lower, r.violation.upper),
            hybrid
        );
        emit(&row)?;
    }
    let mut text = String::new();
    outln!(text);
    outln!(
        text,
        "sampled: {} uniform samples per property (Algorithm 1 over the whole box). verdict: \
         decided first (sat means a counterexample was found and re-checked), after the seconds \
         shown; sound bounds: the verifier within {} s per property (or to a gap of {}). \
         hybrid: sound where decided, sampled in the undecided rest (probabilistic).",
        args.samples,
        args.timeout,
        args.gap
    );
    emit(&text)
}
