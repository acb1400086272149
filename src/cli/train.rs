//! `ssgrasp train` (not implemented yet).

use clap::Args;

/// Arguments of `ssgrasp train`.
#[derive(Debug, Args)]
pub struct TrainArgs {}

/// Runs `ssgrasp train`.
pub fn run(_a: &TrainArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ssgrasp train` is not implemented yet")
}
