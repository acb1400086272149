//! `ssgrasp reconstruct` (not implemented yet).

use clap::Args;

/// Arguments of `ssgrasp reconstruct`.
#[derive(Debug, Args)]
pub struct ReconstructArgs {}

/// Runs `ssgrasp reconstruct`.
pub fn run(_a: &ReconstructArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ssgrasp reconstruct` is not implemented yet")
}
