//! `vigil`: the command line of vigil — safe deep reinforcement learning by verifying
//! task-level properties: [`run`], which the binary calls. The Python package's `python -m
//! vigil` and `vigil` script execute that binary; nothing links this crate but the binary.

// The doc comments of the argument structs are clap's --help text, plain text with
// <placeholders>, not rustdoc HTML.
#![allow(rustdoc::invalid_html_tags)]

mod check;
mod driver;
mod envs;
mod estimate;
mod fold;
mod inspect;
mod output;
mod render;
mod reproduce;
mod rollout;
mod train;
mod verify;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "vigil", version, about = "Safe deep RL by verifying task-level properties")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// The main job: sampled violation and formal verification of each property, side by side.
    Check(check::Args),
    /// Estimate the violation of properties by sampling (the paper's Algorithm 1).
    Estimate(estimate::Args),
    /// Bound the violation of properties formally: sat / unsat / unknown.
    Verify(verify::Args),
    /// Print a model's architecture and metadata.
    Inspect(inspect::Args),
    /// List the built-in tasks with their spaces and properties.
    Envs(envs::Args),
    /// Run episodes of a task and print their returns, costs and goals.
    Rollout(rollout::Args),
    /// Draw an episode of a task as PNG, SVG or an animated GIF.
    Render(render::Args),
    /// Train a policy (PPO, LPPO or Dueling Double DQN, with a cost or violation penalty).
    Train(train::TrainArgs),
    /// Evaluate a trained policy: success, cost and violation per episode.
    Eval(train::EvalArgs),
    /// Fold the property shield into a policy network, so that `check` proves what it enforces.
    Fold(fold::Args),
    /// Reproduce the paper: the experiment grid, then a report with figures, tables and claims.
    Reproduce(reproduce::Args),
}

/// Runs the command line on `args` (the program name first, as `std::env::args_os` gives
/// them) and returns its exit status: 0, or 2 after printing the error on stderr.
pub fn run<I, T>(args: I) -> u8
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    let cli = match Cli::try_parse_from(args) {
        Ok(cli) => cli,
        Err(e) => {
            output::print_clap_error(&e);
            return if e.use_stderr() { 2 } else { 0 };
        }
    };
    // An unusable VIGIL_KERNEL stops every command before it starts, rather than being ignored.
    if let Err(e) = vigil_nn::KernelLevel::active() {
        output::print_error(&e.to_string());
        return 2;
    }
    let result = match cli.command {
        Command::Check(args) => check::run(args),
        Command::Estimate(args) => estimate::run(args),
        Command::Verify(args) => verify::run(args),
        Command::Inspect(args) => inspect::run(args),
        Command::Envs(args) => envs::run(args),
        Command::Rollout(args) => rollout::run(args),
        Command::Render(args) => render::run(args),
        Command::Train(args) => train::train(args),
        Command::Eval(args) => train::eval(args),
        Command::Fold(args) => fold::run(args),
        Command::Reproduce(args) => reproduce::run(args),
    };
    match result {
        Ok(()) => 0,
        Err(e) => {
            output::print_error(&vigil_nn::text::describe(e.as_ref()));
            2
        }
    }
}
