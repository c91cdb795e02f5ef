//! `vigil envs`, `vigil rollout`, `vigil render` (under construction).

#[derive(clap::Args)]
pub struct EnvsArgs {}
#[derive(clap::Args)]
pub struct RolloutArgs {}
#[derive(clap::Args)]
pub struct RenderArgs {}

pub fn envs(_args: EnvsArgs) -> anyhow::Result<()> {
    anyhow::bail!("`vigil envs` is not built yet")
}
pub fn rollout(_args: RolloutArgs) -> anyhow::Result<()> {
    anyhow::bail!("`vigil rollout` is not built yet")
}
pub fn render(_args: RenderArgs) -> anyhow::Result<()> {
    anyhow::bail!("`vigil render` is not built yet")
}
