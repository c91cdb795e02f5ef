//! `vigil inspect`: a model's architecture and metadata, and optionally the properties of a
//! file (boxes, linear input constraints, unsafe regions).

use crate::output::{emit, emit_json, name, outln};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Network: .safetensors or .onnx.
    #[arg(long)]
    model: PathBuf,
    /// Also list the properties of this .vnnlib or .toml file (checked against the model):
    /// their boxes, linear input constraints and unsafe regions.
    #[arg(long)]
    property: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// A property as text lines: its box (`x{i} in [lo, hi]`), its linear input constraints and
/// its unsafe region.
fn describe(p: &vigil_spec::Property) -> Vec<String> {
    let b = p.input.bounds();
    let mut lines = vec![format!(
        "box       {}",
        (0..b.dim())
            // `+ 0.0`: a bound of −0 (from `(>= X_0 -0)`) prints as 0.
            .map(|i| format!("x{i} in [{}, {}]", b.lo()[i] + 0.0, b.hi()[i] + 0.0))
            .collect::<Vec<_>>()
            .join(", ")
    )];
    for c in p.input.constraints() {
        lines.push(format!("subject to {}", c.to_text("x")));
    }
    let region = &p.unsafe_region;
    for (d, conj) in region.disjuncts().iter().enumerate() {
        let rows: Vec<String> = conj.rows.iter().map(|r| r.to_text("y")).collect();
        let rows = if rows.is_empty() { "every output".to_string() } else { rows.join(" and ") };
        lines.push(format!("{} {rows}", if d == 0 { "unsafe if " } else { "   or if  " }));
    }
    lines
}

fn property_json(p: &vigil_spec::Property) -> serde_json::Value {
    let b = p.input.bounds();
    let unsigned_zero = |v: &[f64]| v.iter().map(|x| x + 0.0).collect::<Vec<f64>>();
    let constraints: Vec<_> = p
        .input
        .constraints()
        .iter()
        .map(|c| {
            let coeffs: serde_json::Map<String, serde_json::Value> = c
                .coeffs
                .iter()
                .enumerate()
                .filter(|(_, v)| **v != 0.0)
                .map(|(i, v)| (i.to_string(), serde_json::json!(v)))
                .collect();
            serde_json::json!({"coeffs": coeffs, "rhs": c.rhs + 0.0, "text": c.to_text("x")})
        })
        .collect();
    serde_json::json!({
        "name": p.name,
        "lo": unsigned_zero(b.lo()),
        "hi": unsigned_zero(b.hi()),
        "constraints": constraints,
        "unsafe_disjuncts": p.unsafe_region.disjuncts().len(),
    })
}

pub fn run(args: Args) -> Result<()> {
    let net = vigil_nn::load(&args.model)?;
    let properties = match &args.property {
        Some(path) => vigil_spec::load_properties_for(path, net.inputs(), net.outputs())?,
        None => Vec::new(),
    };
    let layers: Vec<_> = net
        .layers()
        .iter()
        .map(|l| serde_json::json!({"inputs": l.inputs, "outputs": l.outputs, "activation": l.activation.name(), "parameters": l.weight.len() + l.bias.len()}))
        .collect();
    if args.json {
        let norm = net.normalization().map(|n| serde_json::json!({"mean": n.mean, "std": n.std}));
        let out = serde_json::json!({
            "model": args.model,
            "inputs": net.inputs(),
            "outputs": net.outputs(),
            "parameters": net.parameter_count(),
            "layers": layers,
            "normalization": norm,
            "input_names": net.metadata.input_names,
            "output_names": net.metadata.output_names,
            "description": net.metadata.description,
            "properties": properties.iter().map(property_json).collect::<Vec<_>>(),
        });
        return emit_json(&out);
    }
    let mut text = String::new();
    outln!(text, "model       {}", args.model.display());
    outln!(text, "shape       {}", net.shape_string());
    outln!(text, "parameters  {}", net.parameter_count());
    for (i, l) in net.layers().iter().enumerate() {
        outln!(
            text,
            "  layer {i}: {:>4} -> {:<4} {:<8} {} parameters",
            l.inputs,
            l.outputs,
            l.activation.name(),
            l.weight.len() + l.bias.len()
        );
    }
    match net.normalization() {
        Some(n) => outln!(text, "inputs normalised: mean {:?}, std {:?}", n.mean, n.std),
        None => outln!(text, "inputs not normalised"),
    }
    if !net.metadata.input_names.is_empty() {
        outln!(text, "inputs      {}", name(&net.metadata.input_names.join(", ")));
    }
    if !net.metadata.output_names.is_empty() {
        outln!(text, "outputs     {}", name(&net.metadata.output_names.join(", ")));
    }
    if !net.metadata.description.is_empty() {
        outln!(text, "description {}", name(&net.metadata.description));
    }
    for p in &properties {
        outln!(text);
        outln!(text, "property  {}", name(&p.name));
        for line in describe(p) {
            outln!(text, "  {line}");
        }
    }
    emit(&text)
}
