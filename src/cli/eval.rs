//! `ssgrasp eval` (not implemented yet).

use clap::Args;

/// Arguments of `ssgrasp eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {}

/// Runs `ssgrasp eval`.
pub fn run(_a: &EvalArgs) -> anyhow::Result<()> {
    anyhow::bail!("`ssgrasp eval` is not implemented yet")
}
