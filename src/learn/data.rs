//! The adapter from dataset shards (`crate::dataset`) to [`Samples`].

use std::path::Path;

use super::samples::Samples;
use crate::dataset::{self, Split};
use crate::{Error, Result};

/// Reads one split of a dataset directory (`manifest.json` + `.npz` shards) into [`Samples`].
/// Normals are kept only if every shard has them. An empty split is an error that names it.
pub fn load_split(dir: &Path, split: Split) -> Result<Samples> {
    let (manifest, shards) = dataset::read_split(dir, split)?;
    let mut out = Samples {
        num_points: manifest.points_per_sample,
        normals: Some(Vec::new()),
        ..Samples::default()
    };
    let paths = manifest.shard_paths(dir, split);
    for (shard, path) in shards.iter().zip(&paths) {
        let p = shard.points_per_sample;
        if p != manifest.points_per_sample {
            return Err(Error::parse(
                path,
                format!(
                    "crops of {p} points; the manifest says {}",
                    manifest.points_per_sample
                ),
            ));
        }
        let pts = |v: &[f32]| -> Vec<[f32; 3]> {
            v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
        };
        out.points.extend(pts(&shard.points));
        out.labels.extend_from_slice(&shard.label);
        out.scenes.extend_from_slice(&shard.scene);
        out.normals = match (out.normals.take(), &shard.normals) {
            (Some(mut a), Some(b)) => {
                a.extend(pts(b));
                Some(a)
            }
            _ => None,
        };
    }
    if out.is_empty() {
        return Err(Error::invalid(
            "data",
            format!(
                "{}: the {} split holds no samples ({} shards listed in its manifest)",
                dir.display(),
                split.name(),
                paths.len()
            ),
        ));
    }
    out.validate()
        .map_err(|e| Error::parse(dir, format!("{} split: {e}", split.name())))?;
    Ok(out)
}
