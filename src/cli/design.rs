//! `deltaloop design`.

use clap::Args;

/// Flags of `deltaloop design`.
#[derive(Debug, Args)]
pub struct DesignArgs {}

/// Runs `deltaloop design`.
pub fn run(_args: &DesignArgs) -> anyhow::Result<()> {
    anyhow::bail!("deltaloop design is not built yet")
}
