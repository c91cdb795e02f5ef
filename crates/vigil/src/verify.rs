//! `vigil verify` (under construction).

#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`vigil verify` is not built yet")
}
