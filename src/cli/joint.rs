//! `deltaloop joint`.

use clap::Args;

/// Flags of `deltaloop joint`.
#[derive(Debug, Args)]
pub struct JointArgs {}

/// Runs `deltaloop joint`.
pub fn run(_args: &JointArgs) -> anyhow::Result<()> {
    anyhow::bail!("deltaloop joint is not built yet")
}

/// The main job on built-in defaults (what `cargo run --release` does with no arguments).
pub fn run_default() -> anyhow::Result<()> {
    run(&JointArgs {})
}
