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

use crate::error::Result;
use std::path::Path;

/// Reads every shard of `split` in a dataset directory, in manifest order.
pub fn read_split(dir: &Path, split: Split) -> Result<(Manifest, Vec<Shard>)> {
    let m = Manifest::load(dir)?;
    let shards = m
        .shard_paths(dir, split)
        .iter()
        .map(|p| Shard::read(p))
        .collect::<Result<Vec<_>>>()?;
    Ok((m, shards))
}
