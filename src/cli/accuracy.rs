//! `ssgrasp accuracy` (not implemented yet).

use clap::Args;

/// Arguments of `ssgrasp accuracy`.
#[derive(Debug, Args)]
pub struct AccuracyArgs {}

/// Runs `ssgrasp accuracy`.
pub fn run(_a: &AccuracyArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ssgrasp accuracy` is not implemented yet")
}
