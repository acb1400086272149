//! Segmentation of a tabletop cloud: the table plane by RANSAC (refined by least squares on its
//! inliers), then the points above it grouped into objects by Euclidean clustering.

use super::cloud::PointCloud;
use super::matching::CloudIndex;
use crate::error::{Error, Result};
use crate::math::{Pt3, Vec3};
use crate::rng::Rng;
use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

/// A plane `normal · p = offset` with a unit normal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Plane {
    /// Unit normal (pointing up, towards world +z, for a table).
    pub normal: Vec3,
    /// Distance of the plane from the origin along the normal (m).
    pub offset: f32,
}

impl Plane {
    /// The plane through three points; `None` when they are (nearly) collinear.
    pub fn through(a: &Pt3, b: &Pt3, c: &Pt3) -> Option<Plane> {
        let n = (b - a).cross(&(c - a)).try_normalize(1e-12)?;
        Some(Plane {
            normal: n,
            offset: n.dot(&a.coords),
        })
    }

    /// Signed distance of `p` (positive on the normal's side).
    pub fn distance(&self, p: &Pt3) -> f32 {
        self.normal.dot(&p.coords) - self.offset
    }

    /// The same plane with its normal on the side of `up`.
    pub fn facing(self, up: &Vec3) -> Plane {
        if self.normal.dot(up) < 0.0 {
            Plane {
                normal: -self.normal,
                offset: -self.offset,
            }
        } else {
            self
        }
    }

    /// Angle between the two planes' normals (radians, 0 … π/2, orientation ignored).
    pub fn angle_to(&self, other: &Plane) -> f32 {
        self.normal.dot(&other.normal).abs().min(1.0).acos()
    }

    /// The least-squares plane of `points` (smallest principal axis of their covariance).
    pub fn fit(points: impl Iterator<Item = Pt3> + Clone) -> Option<Plane> {
        let mut n = 0usize;
        let mut mean = Vector3::<f64>::zeros();
        for p in points.clone() {
            mean += p.coords.cast::<f64>();
            n += 1;
        }
        if n < 3 {
            return None;
        }
        mean /= n as f64;
        let mut cov = Matrix3::<f64>::zeros();
        for p in points {
            let d = p.coords.cast::<f64>() - mean;
            cov += d * d.transpose();
        }
        let eig = cov.symmetric_eigen();
        let (imin, _) = eig
            .eigenvalues
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))?;
        let normal = eig.eigenvectors.column(imin).into_owned().normalize();
        if !normal.iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(Plane {
            normal: normal.cast::<f32>(),
            offset: normal.dot(&mean) as f32,
        })
    }
}

/// Settings of the table and object segmentation (TOML/JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SegmentConfig {
    /// RANSAC hypotheses.
    pub iterations: usize,
    /// Inlier distance of the plane fit (m).
    pub inlier_distance: f32,
    /// The table's normal must lie within this angle of world +z (degrees; 90 disables).
    pub max_tilt_deg: f32,
    /// Points less than this above the plane (and all below it) belong to the table (m).
    pub table_margin: f32,
    /// Points closer than this join one object (m).
    pub cluster_tolerance: f32,
    /// Smaller clusters are dropped as noise.
    pub min_cluster_points: usize,
    /// RANSAC seed.
    pub seed: u64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        SegmentConfig {
            iterations: 300,
            inlier_distance: 0.002,
            max_tilt_deg: 30.0,
            table_margin: 0.003,
            cluster_tolerance: 0.005,
            min_cluster_points: 100,
            seed: 0,
        }
    }
}

/// Points scored per RANSAC hypothesis (a fixed random subset of the cloud).
const SCORE_SAMPLE: usize = 20_000;

/// RANSAC plane of `points`: the hypothesis (normal within `max_tilt` of `up` if given) with
/// the most points within `inlier_distance`, refined by least squares on its inliers and
/// oriented towards `up` (+z without one). `None` when no plane is found.
pub fn fit_plane_ransac(
    points: &[Pt3],
    iterations: usize,
    inlier_distance: f32,
    up: Option<(Vec3, f32)>,
    rng: &mut Rng,
) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let sample: Vec<usize> = if points.len() > SCORE_SAMPLE {
        (0..SCORE_SAMPLE).map(|_| rng.below(points.len())).collect()
    } else {
        (0..points.len()).collect()
    };
    let score = |pl: &Plane| {
        sample
            .iter()
            .filter(|&&i| pl.distance(&points[i]).abs() <= inlier_distance)
            .count()
    };
    let mut best: Option<(usize, Plane)> = None;
    for _ in 0..iterations.max(1) {
        let (a, b, c) = (
            rng.below(points.len()),
            rng.below(points.len()),
            rng.below(points.len()),
        );
        if a == b || b == c || a == c {
            continue;
        }
        let Some(pl) = Plane::through(&points[a], &points[b], &points[c]) else {
            continue;
        };
        if let Some((u, max_tilt)) = up {
            if pl.normal.dot(&u).abs().min(1.0).acos() > max_tilt {
                continue;
            }
        }
        let s = score(&pl);
        if best.is_none_or(|(bs, _)| s > bs) {
            best = Some((s, pl));
        }
    }
    let (_, mut plane) = best?;
    // Two rounds of least squares on the inliers (the second with the refined plane).
    for _ in 0..2 {
        let inl = points
            .iter()
            .copied()
            .filter(|p| plane.distance(p).abs() <= inlier_distance);
        if let Some(p) = Plane::fit(inl) {
            plane = p;
        }
    }
    let up = up.map_or(Vec3::z(), |u| u.0);
    Some(plane.facing(&up))
}

/// Groups points into clusters whose members are chained by gaps of at most `tolerance`;
/// clusters under `min_points` are dropped. Clusters are sorted by size (largest first), each
/// with its point indices ascending.
pub fn euclidean_clusters(
    points: &[Pt3],
    tolerance: f32,
    min_points: usize,
) -> Result<Vec<Vec<usize>>> {
    let index = CloudIndex::new(points)?;
    let mut label = vec![usize::MAX; points.len()];
    let mut clusters = Vec::new();
    let mut queue = Vec::new();
    for seed in 0..points.len() {
        if label[seed] != usize::MAX {
            continue;
        }
        let id = clusters.len();
        label[seed] = id;
        queue.clear();
        queue.push(seed);
        let mut members = vec![seed];
        while let Some(i) = queue.pop() {
            for j in index.within(&points[i], tolerance) {
                if label[j] == usize::MAX {
                    label[j] = id;
                    queue.push(j);
                    members.push(j);
                }
            }
        }
        members.sort_unstable();
        clusters.push(members);
    }
    clusters.retain(|c| c.len() >= min_points.max(1));
    clusters.sort_by(|a, b| b.len().cmp(&a.len()).then(a[0].cmp(&b[0])));
    Ok(clusters)
}

/// The result of [`segment`]: indices into the segmented cloud.
#[derive(Clone, Debug, PartialEq)]
pub struct Segmentation {
    /// The table plane (normal up).
    pub plane: Plane,
    /// Points on or below the table plane (within the margin).
    pub table: Vec<usize>,
    /// One index list per object cluster, largest first.
    pub objects: Vec<Vec<usize>>,
    /// Points above the table in clusters too small to keep.
    pub noise: usize,
}

impl Segmentation {
    /// Which object each point of the segmented cloud belongs to (`None`: table or noise).
    pub fn labels(&self, len: usize) -> Vec<Option<usize>> {
        let mut out = vec![None; len];
        for (k, c) in self.objects.iter().enumerate() {
            for &i in c {
                out[i] = Some(k);
            }
        }
        out
    }
}

/// Finds the table plane (RANSAC) and clusters the points above it into objects.
pub fn segment(cloud: &PointCloud, cfg: &SegmentConfig) -> Result<Segmentation> {
    let mut rng = Rng::new(cfg.seed);
    let up = (cfg.max_tilt_deg < 90.0).then(|| (Vec3::z(), cfg.max_tilt_deg.to_radians()));
    let plane = fit_plane_ransac(
        &cloud.points,
        cfg.iterations,
        cfg.inlier_distance,
        up,
        &mut rng,
    )
    .ok_or_else(|| {
        Error::invalid(
            "segmentation",
            format!(
                "no table plane found among {} points (normal within {}° of +z)",
                cloud.len(),
                cfg.max_tilt_deg
            ),
        )
    })?;
    let (mut table, mut above) = (Vec::new(), Vec::new());
    for (i, p) in cloud.points.iter().enumerate() {
        if plane.distance(p) <= cfg.table_margin {
            table.push(i);
        } else {
            above.push(i);
        }
    }
    let pts: Vec<Pt3> = above.iter().map(|&i| cloud.points[i]).collect();
    let clusters = euclidean_clusters(&pts, cfg.cluster_tolerance, cfg.min_cluster_points)?;
    let kept: usize = clusters.iter().map(Vec::len).sum();
    let objects = clusters
        .into_iter()
        .map(|c| c.into_iter().map(|i| above[i]).collect())
        .collect();
    Ok(Segmentation {
        plane,
        table,
        objects,
        noise: above.len() - kept,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn plane_through_and_fit() {
        let p = Plane::through(
            &Pt3::new(0.0, 0.0, 1.0),
            &Pt3::new(1.0, 0.0, 1.0),
            &Pt3::new(0.0, 1.0, 1.0),
        )
        .unwrap();
        assert!((p.normal - Vec3::z()).norm() < 1e-6 && (p.offset - 1.0).abs() < 1e-6);
        assert!((p.distance(&Pt3::new(3.0, 4.0, 1.5)) - 0.5).abs() < 1e-6);
        let flipped = Plane {
            normal: -p.normal,
            offset: -p.offset,
        };
        assert_eq!(flipped.facing(&Vec3::z()), p);
        assert!(Plane::through(&Pt3::origin(), &Pt3::origin(), &Pt3::new(1.0, 0.0, 0.0)).is_none());
        let pts = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
            .map(|(x, y)| Pt3::new(x, y, 2.0 + 0.1 * x));
        let f = Plane::fit(pts.iter().copied()).unwrap().facing(&Vec3::z());
        assert!(pts.iter().all(|q| f.distance(q).abs() < 1e-5));
    }

    #[test]
    fn two_blobs_are_two_clusters() {
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Pt3::new(i as f32 * 0.002, j as f32 * 0.002, 0.0));
                pts.push(Pt3::new(0.1 + i as f32 * 0.002, j as f32 * 0.002, 0.0));
            }
        }
        pts.push(Pt3::new(0.5, 0.5, 0.5));
        let c = euclidean_clusters(&pts, 0.003, 5).unwrap();
        assert_eq!(c.len(), 2);
        assert!(c.iter().all(|c| c.len() == 100));
        assert!(c[0].iter().all(|&i| i % 2 == 0) && c[1].iter().all(|&i| i % 2 == 1));
        assert_eq!(euclidean_clusters(&pts, 0.2, 5).unwrap()[0].len(), 200);
    }
}
