//! `vigil fold`: the property shield folded into a policy network (`vigil_rl::fold_shield`),
//! written as a model file that `vigil check` can prove and a robot can run without a shield.

use crate::output::{emit, emit_json, outln};
use anyhow::{bail, Context, Result};
use std::path::PathBuf;
use vigil_env::Env;

#[derive(clap::Args)]
pub struct Args {
    /// Policy network: .safetensors or .onnx (ReLU hidden layers, discrete actions).
    #[arg(long)]
    model: PathBuf,
    /// Where to write the folded network: .safetensors or .onnx.
    #[arg(long)]
    out: PathBuf,
    /// The task (built-in name or task TOML): its properties, as `vigil eval --shield` uses
    /// them, and its observation space, whose bounds need no mask.
    #[arg(long, required_unless_present = "property")]
    env: Option<String>,
    /// Fold these properties (.vnnlib or .toml) instead of the task's.
    #[arg(long)]
    property: Option<PathBuf>,
    /// Width over which each mask fades in outside its property's set, as a fraction of the
    /// constrained row's range over the box.
    #[arg(long, default_value_t = vigil_rl::DEFAULT_BAND)]
    band: f64,
    /// Print one JSON object instead of text.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if args.out == args.model {
        bail!(
            "--out {} is the input model: write the folded network elsewhere",
            args.out.display()
        );
    }
    let net = vigil_nn::load(&args.model)?;
    let task = args.env.as_deref().map(vigil_env::make).transpose()?;
    let properties = match (&args.property, &task) {
        (Some(path), _) => vigil_spec::load_properties_for(path, net.inputs(), net.outputs())?,
        (None, Some(task)) => task.properties().to_vec(),
        (None, None) => unreachable!("clap requires --env or --property"),
    };
    let domain = task.as_ref().and_then(|t| t.observation_space().bounds());
    let folded = vigil_rl::fold_shield(&net, &properties, domain, args.band)
        .with_context(|| format!("folding the shield into {}", args.model.display()))?;
    vigil_nn::save(&folded, &args.out)?;
    let names: Vec<&str> = properties.iter().map(|p| p.name.as_str()).collect();
    if args.json {
        return emit_json(&serde_json::json!({
            "model": args.model, "out": args.out, "properties": names, "band": args.band,
            "shape": net.shape_string(), "folded_shape": folded.shape_string(),
        }));
    }
    let mut text = String::new();
    outln!(text, "model      {} ({})", args.model.display(), net.shape_string());
    outln!(text, "properties {}", names.join(", "));
    outln!(text, "wrote      {} ({})", args.out.display(), folded.shape_string());
    outln!(
        text,
        "inside each property's set the folded network acts as the shield; outside every set \
         (by more than the band, {}) as the network. Prove it with: vigil check --model {}",
        args.band,
        args.out.display()
    );
    emit(&text)
}
