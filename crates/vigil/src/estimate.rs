//! `vigil estimate`: the sampled violation of properties (the paper's Algorithm 1).

use crate::output::{check_samples, emit, emit_json, name, outln};
use anyhow::{bail, Context, Result};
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
    /// Uniform samples per property (m), at most 10^9.
    #[arg(long, default_value_t = 10_000)]
    samples: usize,
    /// Seed of the sample stream.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Current state as comma-separated numbers: only properties whose box contains it are
    /// sampled (Algorithm 1). Without it, every property's whole box is sampled. Read in f64
    /// and compared with the boxes exactly, so a state typed on an edge of a box is inside.
    #[arg(long, value_delimiter = ',', allow_hyphen_values = true)]
    state: Option<Vec<f64>>,
    /// Print one JSON object instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    check_samples(args.samples as u64)?;
    let net = vigil_nn::load(&args.model)?;
    if let Some(state) = &args.state {
        if state.len() != net.inputs() {
            bail!(
                "--state has {} values but the network has {} inputs ({})",
                state.len(),
                net.inputs(),
                args.model.display()
            );
        }
        if let Some(i) = state.iter().position(|v| !v.is_finite()) {
            bail!("--state value {i} is {}, expected a finite number", state[i]);
        }
    }
    let properties = vigil_spec::load_properties_for(&args.property, net.inputs(), net.outputs())?;
    let mut estimator = ViolationEstimator::new(args.samples, args.seed).context("--samples")?;
    // Algorithm 1's P′, decided here in f64 (the state as typed, the bounds as stored); the
    // estimator then samples those properties' whole boxes.
    let active: Vec<usize> = (0..properties.len())
        .filter(|&k| args.state.as_ref().is_none_or(|s| properties[k].input.contains_f64(s)))
        .collect();
    let subset: Vec<vigil_spec::Property> = active.iter().map(|&k| properties[k].clone()).collect();
    let start = Instant::now();
    let mut estimate = estimator.estimate(&net, None, &subset).with_context(|| {
        format!("estimating {} on {}", args.property.display(), args.model.display())
    })?;
    let seconds = start.elapsed().as_secs_f64();
    for a in &mut estimate.active {
        a.index = active[a.index];
    }

    if args.json {
        let names: Vec<&str> = properties.iter().map(|p| p.name.as_str()).collect();
        let per_property: Vec<_> = properties
            .iter()
            .enumerate()
            .map(|(i, p)| {
                Ok(match estimate.active.iter().find(|a| a.index == i) {
                    Some(a) => serde_json::json!({
                        "property": a.name, "active": true, "samples": a.samples,
                        "violations": a.violations, "violation": a.violation,
                        "ci95": a.interval(0.95)?,
                    }),
                    None => serde_json::json!({
                        "property": p.name, "active": false, "samples": 0,
                        "violations": 0, "violation": 0.0, "ci95": [0.0, 1.0],
                    }),
                })
            })
            .collect::<Result<_, vigil_spec::SpecError>>()?;
        let out = serde_json::json!({
            "property": names.join(","),
            "model": args.model,
            "property_file": args.property,
            "state": args.state,
            "seed": args.seed,
            "samples": estimate.samples,
            "violations": estimate.violations,
            "violation": estimate.violation,
            "ci95": estimate.interval(0.95)?,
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
                let (lo, hi) = a.interval(0.95)?;
                outln!(
                    text,
                    "{:<24} {:>10} {:>10} {:>10.5}   [{lo:.5}, {hi:.5}]",
                    name(&a.name),
                    a.samples,
                    a.violations,
                    a.violation
                )
            }
            None => {
                outln!(text, "{:<24} {:>10}   (state outside its input set)", name(&p.name), "-")
            }
        }
    }
    outln!(text);
    let (lo, hi) = estimate.interval(0.95)?;
    outln!(
        text,
        "violation {:.5}  95% [{lo:.5}, {hi:.5}] over {} active properties, {:.3} ms",
        estimate.violation,
        estimate.active.len(),
        seconds * 1e3
    );
    emit(&text)
}
