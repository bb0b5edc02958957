//! `deltaloop margins`.

use clap::Args;

/// Flags of `deltaloop margins`.
#[derive(Debug, Args)]
pub struct MarginsArgs {}

/// Runs `deltaloop margins`.
pub fn run(_args: &MarginsArgs) -> anyhow::Result<()> {
    anyhow::bail!("deltaloop margins is not built yet")
}
