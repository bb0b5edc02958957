//! `deltaloop plant`.

use clap::Args;

/// Flags of `deltaloop plant`.
#[derive(Debug, Args)]
pub struct PlantArgs {}

/// Runs `deltaloop plant`.
pub fn run(_args: &PlantArgs) -> anyhow::Result<()> {
    anyhow::bail!("deltaloop plant is not built yet")
}
