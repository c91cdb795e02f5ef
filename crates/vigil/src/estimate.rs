//! `vigil estimate`: the sampled violation of properties (the paper's Algorithm 1).

use crate::output::{check_samples, emit, emit_json, name, outln};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use std::time::Instant;
use vigil_spec::estimate_at;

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
    let start = Instant::now();
    let estimate = estimate_at(&net, &properties, args.state.as_deref(), args.samples, args.seed)
        .with_context(|| {
        format!("estimating {} on {}", args.property.display(), args.model.display())
    })?;
    let seconds = start.elapsed().as_secs_f64();

    if args.json {
        let names: Vec<&str> = properties.iter().map(|p| p.name.as_str()).collect();
        let mut out = serde_json::to_value(estimate.report(&properties)?)?;
        out["property"] = serde_json::json!(names.join(","));
        out["model"] = serde_json::json!(args.model);
        out["property_file"] = serde_json::json!(args.property);
        out["state"] = serde_json::json!(args.state);
        out["seed"] = serde_json::json!(args.seed);
        out["seconds"] = serde_json::json!(seconds);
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
