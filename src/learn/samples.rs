//! The in-memory training input: closing-region crops, labels and scene ids.

use crate::rng::Rng;
use crate::{Error, Result};

/// Points per crop in the paper (closing region resampled to 1024 points).
pub const NUM_POINTS: usize = 1024;

/// Labelled closing-region crops in the grasp frame, `num_points` points each.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Samples {
    /// Points per crop.
    pub num_points: usize,
    /// All crops back to back: crop `i` is `points[i * num_points..(i + 1) * num_points]`.
    pub points: Vec<[f32; 3]>,
    /// Label per crop: 1 = good grasp, 0 = bad grasp.
    pub labels: Vec<u8>,
    /// Scene id per crop (the train/test split never puts one scene on both sides).
    pub scenes: Vec<u32>,
    /// Optional surface normals, laid out like `points` (GPD's image channels use them).
    pub normals: Option<Vec<[f32; 3]>>,
}

impl Samples {
    /// Checks the lengths, the labels (0 or 1) and that all coordinates are finite.
    pub fn new(
        num_points: usize,
        points: Vec<[f32; 3]>,
        labels: Vec<u8>,
        scenes: Vec<u32>,
        normals: Option<Vec<[f32; 3]>>,
    ) -> Result<Self> {
        let s = Samples {
            num_points,
            points,
            labels,
            scenes,
            normals,
        };
        s.validate()?;
        Ok(s)
    }

    /// The checks of [`Samples::new`] on an existing value.
    pub fn validate(&self) -> Result<()> {
        let n = self.labels.len();
        if self.num_points == 0 {
            return Err(Error::invalid("samples", "num_points is 0"));
        }
        if self.points.len() != n * self.num_points {
            return Err(Error::invalid(
                "samples",
                format!(
                    "points has {} entries, expected {} crops × {} points = {}",
                    self.points.len(),
                    n,
                    self.num_points,
                    n * self.num_points
                ),
            ));
        }
        if self.scenes.len() != n {
            return Err(Error::invalid(
                "samples",
                format!("scenes has {} entries, labels {}", self.scenes.len(), n),
            ));
        }
        if let Some(nr) = &self.normals {
            if nr.len() != self.points.len() {
                return Err(Error::invalid(
                    "samples",
                    format!(
                        "normals has {} entries, points {}",
                        nr.len(),
                        self.points.len()
                    ),
                ));
            }
        }
        if let Some(i) = self.labels.iter().position(|&l| l > 1) {
            return Err(Error::invalid(
                "samples",
                format!("label of crop {i} is {}, expected 0 or 1", self.labels[i]),
            ));
        }
        if let Some(i) = self
            .points
            .iter()
            .position(|p| p.iter().any(|v| !v.is_finite()))
        {
            return Err(Error::invalid(
                "samples",
                format!(
                    "crop {} point {} is not finite",
                    i / self.num_points,
                    i % self.num_points
                ),
            ));
        }
        Ok(())
    }

    /// Number of crops.
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    /// Whether there are no crops.
    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    /// The points of crop `i`.
    pub fn crop(&self, i: usize) -> &[[f32; 3]] {
        &self.points[i * self.num_points..(i + 1) * self.num_points]
    }

    /// The normals of crop `i`, if the samples have normals.
    pub fn crop_normals(&self, i: usize) -> Option<&[[f32; 3]]> {
        self.normals
            .as_ref()
            .map(|n| &n[i * self.num_points..(i + 1) * self.num_points])
    }

    /// Crops per class: `[bad, good]`.
    pub fn class_counts(&self) -> [usize; 2] {
        let good = self.labels.iter().filter(|&&l| l == 1).count();
        [self.labels.len() - good, good]
    }

    /// The crops at `idx`, in that order.
    pub fn subset(&self, idx: &[usize]) -> Samples {
        let mut points = Vec::with_capacity(idx.len() * self.num_points);
        let mut normals = self
            .normals
            .as_ref()
            .map(|_| Vec::with_capacity(idx.len() * self.num_points));
        for &i in idx {
            points.extend_from_slice(self.crop(i));
            if let (Some(out), Some(n)) = (normals.as_mut(), self.crop_normals(i)) {
                out.extend_from_slice(n);
            }
        }
        Samples {
            num_points: self.num_points,
            points,
            labels: idx.iter().map(|&i| self.labels[i]).collect(),
            scenes: idx.iter().map(|&i| self.scenes[i]).collect(),
            normals,
        }
    }

    /// Appends `other` (same `num_points`; normals are kept only if both have them).
    pub fn extend(&mut self, other: &Samples) -> Result<()> {
        if self.is_empty() && self.points.is_empty() {
            *self = other.clone();
            return Ok(());
        }
        if other.num_points != self.num_points {
            return Err(Error::invalid(
                "samples",
                format!(
                    "cannot join crops of {} and {} points",
                    self.num_points, other.num_points
                ),
            ));
        }
        self.points.extend_from_slice(&other.points);
        self.labels.extend_from_slice(&other.labels);
        self.scenes.extend_from_slice(&other.scenes);
        self.normals = match (self.normals.take(), &other.normals) {
            (Some(mut a), Some(b)) => {
                a.extend_from_slice(b);
                Some(a)
            }
            _ => None,
        };
        Ok(())
    }

    /// Splits by scene: about `test_fraction` of the scenes (chosen with `seed`) go to the
    /// second set, the rest to the first; no scene is on both sides.
    pub fn split_by_scene(&self, test_fraction: f64, seed: u64) -> (Samples, Samples) {
        let mut scenes: Vec<u32> = self.scenes.clone();
        scenes.sort_unstable();
        scenes.dedup();
        Rng::new(seed).shuffle(&mut scenes);
        let n_test = ((scenes.len() as f64 * test_fraction).round() as usize)
            .min(scenes.len().saturating_sub(1));
        let test: std::collections::HashSet<u32> = scenes[..n_test].iter().copied().collect();
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (i, s) in self.scenes.iter().enumerate() {
            if test.contains(s) {
                b.push(i)
            } else {
                a.push(i)
            }
        }
        (self.subset(&a), self.subset(&b))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::synthetic;

    #[test]
    fn split_by_scene_is_disjoint_and_checks_shapes() {
        let s = synthetic::grasp_crops(60, 16, 12, 3);
        let (a, b) = s.split_by_scene(0.25, 1);
        assert_eq!(a.len() + b.len(), 60);
        assert!(!b.is_empty());
        assert!(a.scenes.iter().all(|x| !b.scenes.contains(x)));
        let bad = Samples::new(16, vec![[0.0; 3]; 15], vec![1], vec![0], None);
        assert!(bad
            .unwrap_err()
            .to_string()
            .contains("expected 1 crops × 16"));
        let bad = Samples::new(1, vec![[0.0; 3]], vec![2], vec![0], None);
        assert!(bad.unwrap_err().to_string().contains("expected 0 or 1"));
    }
}
