//! Point clouds with optional per-point normals (world frame unless said otherwise).

use crate::math::{Iso3, Pt3, Vec3};

/// A point cloud; `normals` is either empty or has one unit normal per point.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PointCloud {
    /// Point positions in metres.
    pub points: Vec<Pt3>,
    /// Outward unit normals, one per point, or empty when the cloud has none.
    pub normals: Vec<Vec3>,
}

impl PointCloud {
    /// A cloud of points without normals.
    pub fn from_points(points: Vec<Pt3>) -> Self {
        PointCloud {
            points,
            normals: Vec::new(),
        }
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True when there are no points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Whether every point has a normal.
    pub fn has_normals(&self) -> bool {
        !self.points.is_empty() && self.normals.len() == self.points.len()
    }

    /// Checks that `normals` is empty or as long as `points`.
    pub fn validate(&self) -> Result<(), String> {
        if !self.normals.is_empty() && self.normals.len() != self.points.len() {
            return Err(format!(
                "{} normals for {} points",
                self.normals.len(),
                self.points.len()
            ));
        }
        Ok(())
    }

    /// The points at `indices`, with their normals.
    pub fn select(&self, indices: &[usize]) -> PointCloud {
        PointCloud {
            points: indices.iter().map(|&i| self.points[i]).collect(),
            normals: if self.has_normals() {
                indices.iter().map(|&i| self.normals[i]).collect()
            } else {
                Vec::new()
            },
        }
    }

    /// The cloud with every point and normal mapped by `t`.
    pub fn transformed(&self, t: &Iso3) -> PointCloud {
        PointCloud {
            points: self.points.iter().map(|p| t * p).collect(),
            normals: self.normals.iter().map(|n| t.rotation * n).collect(),
        }
    }

    /// Appends another cloud (normals are kept only if both clouds have them).
    pub fn extend(&mut self, other: &PointCloud) {
        let keep = (self.is_empty() || self.has_normals()) && other.has_normals();
        self.points.extend_from_slice(&other.points);
        if keep {
            self.normals.extend_from_slice(&other.normals);
        } else {
            self.normals.clear();
        }
    }

    /// Axis-aligned bounds (min, max corners), `None` for an empty cloud.
    pub fn bounds(&self) -> Option<(Pt3, Pt3)> {
        let first = *self.points.first()?;
        Some(
            self.points
                .iter()
                .fold((first, first), |(lo, hi), p| (lo.inf(p), hi.sup(p))),
        )
    }

    /// The points as plain arrays (for k-d trees and logging).
    pub fn coords(&self) -> Vec<[f32; 3]> {
        self.points.iter().map(|p| [p.x, p.y, p.z]).collect()
    }
}

/// An axis-aligned box (world frame), e.g. the workspace a cloud is cropped to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Aabb {
    /// Minimum corner.
    pub min: Pt3,
    /// Maximum corner.
    pub max: Pt3,
}

impl Aabb {
    /// Whether `p` lies inside (bounds included).
    pub fn contains(&self, p: &Pt3) -> bool {
        p.x >= self.min.x
            && p.y >= self.min.y
            && p.z >= self.min.z
            && p.x <= self.max.x
            && p.y <= self.max.y
            && p.z <= self.max.z
    }

    /// The box grown by `margin` on every side.
    pub fn grown(&self, margin: f32) -> Aabb {
        let m = Vec3::repeat(margin);
        Aabb {
            min: self.min - m,
            max: self.max + m,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn select_extend_bounds() {
        let mut c = PointCloud {
            points: vec![Pt3::new(0.0, 1.0, 2.0), Pt3::new(-1.0, 3.0, 0.5)],
            normals: vec![Vec3::z(), Vec3::x()],
        };
        assert!(c.validate().is_ok());
        let s = c.select(&[1]);
        assert_eq!(s.points, vec![Pt3::new(-1.0, 3.0, 0.5)]);
        assert_eq!(s.normals, vec![Vec3::x()]);
        let (lo, hi) = c.bounds().unwrap();
        assert_eq!(
            (lo, hi),
            (Pt3::new(-1.0, 1.0, 0.5), Pt3::new(0.0, 3.0, 2.0))
        );
        c.extend(&PointCloud::from_points(vec![Pt3::origin()]));
        assert_eq!(c.len(), 3);
        assert!(c.normals.is_empty(), "mixed clouds drop normals");
        assert!(PointCloud::default().bounds().is_none());
    }
}
