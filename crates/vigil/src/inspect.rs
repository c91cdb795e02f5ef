//! `vigil inspect`: a model's architecture and metadata.

use crate::output::{emit, emit_json, name, outln};
use anyhow::Result;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct Args {
    /// Network: .safetensors or .onnx.
    #[arg(long)]
    model: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    let net = vigil_nn::load(&args.model)?;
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
    emit(&text)
}
