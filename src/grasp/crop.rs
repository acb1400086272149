//! Closing-region crops (paper §4, Fig. 6): the points of a (single-view) cloud between the
//! open fingers, in the grasp frame, resampled to a fixed count by a seeded sampler.
//!
//! [`crop_region`] is the one definition of the region, used for training data and at
//! inference, so the two crops can never differ.

use crate::error::{Error, Result};
use crate::grasp::cloud::Cloud;
use crate::math::Iso3;
use crate::rng::Rng;
use crate::robot::gripper::{GraspBox, GripperGeometry};
use serde::{Deserialize, Serialize};

/// Settings of the crops.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CropConfig {
    /// Points per crop after resampling (the paper: 1024).
    pub points: usize,
    /// Fewer points than this in the region: the (grasp, view) pair is skipped and counted.
    pub min_points: usize,
}

impl Default for CropConfig {
    /// 1024 points, at least 50 in the region.
    fn default() -> Self {
        CropConfig {
            points: 1024,
            min_points: 50,
        }
    }
}

impl CropConfig {
    /// Checks `points ≥ 1` and `min_points ≥ 1`.
    pub fn validate(&self) -> Result<()> {
        if self.points == 0 || self.min_points == 0 {
            return Err(Error::invalid(
                "crop config",
                format!(
                    "points = {} and min_points = {} must be at least 1",
                    self.points, self.min_points
                ),
            ));
        }
        Ok(())
    }
}

/// The crop region in the grasp frame: the closing region of the gripper at full opening.
pub fn crop_region(gripper: &GripperGeometry) -> GraspBox {
    gripper.closing_region(gripper.max_opening)
}

/// A resampled crop in the grasp frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Crop {
    /// `CropConfig::points` points, grasp frame.
    pub points: Vec<[f32; 3]>,
    /// Their unit normals in the grasp frame, when the cloud has normals.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Points of the cloud inside the region before resampling.
    pub found: usize,
}

/// Picks exactly `n` of `len` indices: a uniformly random subset without repetition when
/// `len ≥ n`, else every index once plus `n − len` drawn with replacement.
pub fn resample_indices(len: usize, n: usize, rng: &mut Rng) -> Vec<usize> {
    if len == 0 {
        return Vec::new();
    }
    let mut idx: Vec<usize> = (0..len).collect();
    if len >= n {
        for i in 0..n {
            let j = i + rng.below(len - i);
            idx.swap(i, j);
        }
        idx.truncate(n);
    } else {
        for _ in len..n {
            idx.push(rng.below(len));
        }
    }
    idx
}

/// The crop of `cloud` for the grasp at `pose`; `None` when the region holds fewer than
/// `min_points` points. The same cloud (in any rigid placement, with the grasp moved along),
/// the same `rng` state and the same settings give the same crop.
pub fn crop(
    cloud: &Cloud,
    pose: &Iso3,
    gripper: &GripperGeometry,
    cfg: &CropConfig,
    rng: &mut Rng,
) -> Option<Crop> {
    let region = crop_region(gripper);
    let mut inside: Vec<(usize, [f32; 3])> = Vec::new();
    cloud.visit_box(pose, &region, |i, q| inside.push((i, [q.x, q.y, q.z])));
    if inside.len() < cfg.min_points.max(1) {
        return None;
    }
    // Input order, not the index's cell order: the sample must not depend on the placement.
    inside.sort_unstable_by_key(|e| e.0);
    let pick = resample_indices(inside.len(), cfg.points, rng);
    let points = pick.iter().map(|&k| inside[k].1).collect();
    let normals = cloud.has_normals().then(|| {
        let inv = pose.rotation.inverse();
        pick.iter()
            .map(|&k| {
                let n = inv * cloud.normals()[inside[k].0];
                [n.x, n.y, n.z]
            })
            .collect()
    });
    Some(Crop {
        points,
        normals,
        found: inside.len(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_counts() {
        let mut r = Rng::new(1);
        let a = resample_indices(5000, 1024, &mut r);
        assert_eq!(a.len(), 1024);
        let mut s = a.clone();
        s.sort_unstable();
        s.dedup();
        assert_eq!(s.len(), 1024, "no repeats when down-sampling");
        let b = resample_indices(300, 1024, &mut r);
        assert_eq!(b.len(), 1024);
        assert_eq!(
            &b[..300],
            &(0..300).collect::<Vec<_>>()[..],
            "every point kept"
        );
        assert!(b.iter().all(|&i| i < 300));
        assert!(resample_indices(0, 1024, &mut r).is_empty());
        assert_eq!(
            resample_indices(900, 1024, &mut Rng::new(3)),
            resample_indices(900, 1024, &mut Rng::new(3))
        );
    }
}
