//! `ssgrasp merge`: join the datasets of `collect --shard I/N` processes into one.

use crate::dataset::merge::merge;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `ssgrasp merge`.
#[derive(Debug, Args)]
pub struct MergeArgs {
    /// Output dataset directory (must not hold a dataset yet).
    #[arg(long)]
    pub out: PathBuf,
    /// The part directories (e.g. the outputs of `collect --shard 0/4` … `3/4`).
    #[arg(required = true)]
    pub parts: Vec<PathBuf>,
}

/// Runs `ssgrasp merge`.
pub fn run(a: &MergeArgs) -> anyhow::Result<()> {
    let s = merge(&a.out, &a.parts)?;
    let n = s.counts.train.total() + s.counts.test.total();
    eprintln!(
        "{n} samples ({} train, {} test) in {} scenes, {} shards from {} parts → {}",
        s.counts.train.total(),
        s.counts.test.total(),
        s.scenes,
        s.shards,
        s.parts,
        a.out.display()
    );
    Ok(())
}
