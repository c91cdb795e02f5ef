//! `vigil fold`: the property shield folded into a policy network (`vigil_rl::fold_shield`),
//! written as a model file that `vigil check` can prove and a robot can run without a shield.

use crate::output::{emit, emit_json, name, outln, print_note, refuse_overwriting_inputs};
use anyhow::{Context, Result};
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
    let mut inputs = vec![("--model", args.model.as_path())];
    inputs.extend(args.property.as_deref().map(|p| ("--property", p)));
    refuse_overwriting_inputs(&args.out, "--out", &inputs)?;
    let net = vigil_nn::load(&args.model)?;
    let task = args.env.as_deref().map(vigil_env::make).transpose()?;
    let properties = match (&args.property, &task) {
        (Some(path), _) => vigil_spec::load_properties_for(path, net.inputs(), net.outputs())?,
        (None, Some(task)) => task.properties().to_vec(),
        (None, None) => unreachable!("clap requires --env or --property"),
    };
    let domain = task.as_ref().and_then(|t| t.observation_space().bounds());
    let folding = || format!("folding the shield into {}", args.model.display());
    let mask =
        vigil_rl::ShieldMask::new(&properties, net.inputs(), net.outputs(), domain, args.band)
            .with_context(folding)?;
    let folded = mask.fold(&net).with_context(folding)?;
    vigil_nn::save(&folded, &args.out)?;
    let names: Vec<String> = properties.iter().map(|p| name(&p.name).into_owned()).collect();
    let conflicts: Vec<Vec<&str>> = mask
        .conflicts()
        .iter()
        .map(|group| group.iter().map(|&p| names[p].as_str()).collect())
        .collect();
    for group in &conflicts {
        print_note(&match group.as_slice() {
            [p] => format!(
                "warning: `{p}` forbids every action: the folded network cannot satisfy it \
                 inside its set (vigil check will find it sat)"
            ),
            _ => format!(
                "warning: `{}` forbid every action between them: where their sets overlap the \
                 folded network cannot satisfy both",
                group.join("` and `")
            ),
        });
    }
    if args.json {
        return emit_json(&serde_json::json!({
            "model": args.model, "out": args.out, "properties": names, "band": args.band,
            "shape": net.shape_string(), "folded_shape": folded.shape_string(),
            "conflicts": conflicts,
        }));
    }
    let mut text = String::new();
    outln!(text, "model      {} ({})", args.model.display(), net.shape_string());
    outln!(text, "properties {}", names.join(", "));
    outln!(text, "wrote      {} ({})", args.out.display(), folded.shape_string());
    outln!(
        text,
        "inside each property's set the folded network acts as the shield; outside every set \
         (by more than the band, {}) as the network. Prove it with: vigil check --model {}{}",
        args.band,
        args.out.display(),
        args.property.as_ref().map_or(String::new(), |p| format!(" --property {}", p.display()))
    );
    emit(&text)
}
