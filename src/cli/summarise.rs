//! `ssgrasp summarise`: one trial's figures over its seeds (mean ± std), from the
//! `results.json` of each seed's run.

use crate::trial::results::Results;
use crate::trial::seeds::{over_seeds, summary_markdown};
use clap::Args;
use std::path::PathBuf;

/// Arguments of `ssgrasp summarise`.
#[derive(Debug, Args)]
pub struct SummariseArgs {
    /// The trials' output folders (each holding `results.json`), one per seed.
    #[arg(required = true)]
    pub runs: Vec<PathBuf>,
    /// Print JSON instead of a Markdown table.
    #[arg(long)]
    pub json: bool,
}

/// Runs `ssgrasp summarise`.
pub fn run(a: &SummariseArgs) -> anyhow::Result<()> {
    let runs: Vec<Results> = a
        .runs
        .iter()
        .map(|d| Results::load(d))
        .collect::<crate::Result<_>>()?;
    let s = over_seeds(&runs).map_err(|m| anyhow::anyhow!("summarise: {m}"))?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s)?);
    } else {
        print!("{}", summary_markdown(&s));
    }
    Ok(())
}
