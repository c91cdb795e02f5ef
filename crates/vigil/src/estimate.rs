//! `vigil estimate`: the sampled violation of properties (the paper's Algorithm 1).

use crate::output::{emit, emit_json, outln};
use anyhow::{Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use vigil_spec::ViolationEstimator;

#[derive(clap::Args)]
pub struct Args {
    /// Policy network: .safetensors or .onnx.
    #[arg(long)]
    model: PathBuf,
    /// Properties: .vnnlib or .toml (a TOML file may hold several).
    #[arg(long)]
    property: PathBuf,
    /// Uniform samples per property (m).
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Seed of the sample stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Current state as comma-separated numbers: only properties whose box contains it are
    /// sampled (Algorithm 1). Without it, every property's whole box is sampled.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    state: Option<Vec<f32>>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let net = vigil_nn::load(&args.model)?;
    let properties = vigil_spec::load_properties(&args.property)?;
    let mut estimator = ViolationEstimator::new(args.samples, args.seed).context("--samples")?;
    let start = Instant::now();
    let estimate =
        estimator.estimate(&net, args.state.as_deref(), &properties).with_context(|| {
            format!("estimating {} on {}", args.property.display(), args.model.display())
        })?;
    let seconds = start.elapsed().as_secs_f64();

    if args.json {
        let names: Vec<&str> = properties.iter().map(|p| p.name.as_str()).collect();
        let per_property: Vec<_> = properties
            .iter()
            .enumerate()
            .map(|(i, p)| match estimate.active.iter().find(|a| a.index == i) {
                Some(a) => serde_json::json!({
                    "property": a.name, "active": true, "samples": a.samples,
                    "violations": a.violations, "violation": a.violation,
                    "ci95": a.interval(0.95),
                }),
                None => serde_json::json!({
                    "property": p.name, "active": false, "samples": 0,
                    "violations": 0, "violation": 0.0, "ci95": [0.0, 1.0],
                }),
            })
            .collect();
        let out = serde_json::json!({
            "property": names.join(","),
            "model": args.model,
            "property_file": args.property,
            "state": args.state,
            "seed": args.seed,
            "samples": estimate.samples,
            "violations": estimate.violations,
            "violation": estimate.violation,
            "ci95": estimate.interval(0.95),
            "active_properties": estimate.active.len(),
            "seconds": seconds,
            "properties": per_property,
        });
        return emit_json(&out);
    }

    let mut text = String::new();
    outln!(text, "model     {} ({})", args.model.display(), net.shape_string());
    outln!(
        text,
        "property  {} ({} properties, m = {} samples each, seed {})",
        args.property.display(),
        properties.len(),
        args.samples,
        args.seed
    );
    outln!(text);
    outln!(
        text,
        "{:<24} {:>10} {:>10} {:>10}   95% Clopper–Pearson",
        "property",
        "samples",
        "unsafe",
        "violation"
    );
    for (i, p) in properties.iter().enumerate() {
        match estimate.active.iter().find(|a| a.index == i) {
            Some(a) => {
                let (lo, hi) = a.interval(0.95);
                outln!(
                    text,
                    "{:<24} {:>10} {:>10} {:>10.5}   [{lo:.5}, {hi:.5}]",
                    a.name,
                    a.samples,
                    a.violations,
                    a.violation
                )
            }
            None => outln!(text, "{:<24} {:>10}   (state outside its box)", p.name, "-"),
        }
    }
    outln!(text);
    let (lo, hi) = estimate.interval(0.95);
    outln!(
        text,
        "violation {:.5}  95% [{lo:.5}, {hi:.5}] over {} active properties, {:.3} ms",
        estimate.violation,
        estimate.active.len(),
        seconds * 1e3
    );
    emit(&text)
}
