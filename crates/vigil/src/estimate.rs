//! `vigil estimate` (under construction).

#[derive(clap::Args)]
pub struct Args {}

pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("`vigil estimate` is not built yet")
}
