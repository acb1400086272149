//! Dataset shards (.npz + manifest.json): writer, reader, splits.
//!
//! A dataset directory holds `manifest.json` and `train_NNNNN.npz` / `test_NNNNN.npz` shards
//! (see [`shard`] for the arrays). The `.npy` / `.npz` codec is our own ([`npy`], [`npz`]):
//! stored ZIP members, format 1.0 headers, readable by `numpy.load` as they are.

pub mod build;
pub mod manifest;
pub mod merge;
pub mod npy;
pub mod npz;
pub mod shard;

pub use manifest::{
    split_for_scene, ClassCounts, DatasetWriter, Manifest, SceneEntry, ShardEntry, Split, MANIFEST,
};
pub use shard::{Sample, Shard};

use crate::error::{Error, Result};
use std::path::Path;

/// Reads every shard of `split` in a dataset directory, in manifest order, checking each
/// shard's sample counts against its manifest entry and the entries against the split's counts.
pub fn read_split(dir: &Path, split: Split) -> Result<(Manifest, Vec<Shard>)> {
    let m = Manifest::load(dir)?;
    let mut shards = vec![];
    let mut listed = ClassCounts::default();
    for e in m.shards.iter().filter(|s| s.split == split) {
        let path = dir.join(&e.file);
        let shard = Shard::read(&path)?;
        let (good, bad) = shard.class_counts();
        let held = ClassCounts {
            good: good as u64,
            bad: bad as u64,
        };
        if held != e.samples {
            return Err(Error::parse(
                &path,
                format!(
                    "holds {} samples ({good} good, {bad} bad) but {MANIFEST} lists {} ({} good, \
                     {} bad) for it: the dataset is damaged or was edited",
                    held.total(),
                    e.samples.total(),
                    e.samples.good,
                    e.samples.bad
                ),
            ));
        }
        listed.good = listed.good.saturating_add(held.good);
        listed.bad = listed.bad.saturating_add(held.bad);
        shards.push(shard);
    }
    let stated = match split {
        Split::Train => m.counts.train,
        Split::Test => m.counts.test,
    };
    if stated != listed {
        return Err(Error::parse(
            dir.join(MANIFEST),
            format!(
                "counts.{}: {} samples ({} good, {} bad), but its {} {} shards hold {} ({} good, \
                 {} bad)",
                split.name(),
                stated.total(),
                stated.good,
                stated.bad,
                shards.len(),
                split.name(),
                listed.total(),
                listed.good,
                listed.bad
            ),
        ));
    }
    Ok((m, shards))
}
