//! `ssgrasp label` (not implemented yet).

use clap::Args;

/// Arguments of `ssgrasp label`.
#[derive(Debug, Args)]
pub struct LabelArgs {}

/// Runs `ssgrasp label`.
pub fn run(_a: &LabelArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ssgrasp label` is not implemented yet")
}
