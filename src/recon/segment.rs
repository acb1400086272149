//! Segmentation of a tabletop cloud: the table plane by RANSAC (refined by least squares on its
//! inliers), then the points above it grouped into objects by Euclidean clustering. The RANSAC
//! plane fit ([`fit_plane`]) is the one the planner's table stage uses too.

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

/// How far a RANSAC hypothesis's normal may tilt from the up axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Tilt {
    /// `|normal · up|` must be at least this cosine.
    MinCos(f32),
    /// The angle between the normal and the up axis must be at most this (radians).
    MaxAngle(f32),
}

/// Settings of [`fit_plane`], the one RANSAC plane fit (table segmentation and the planner).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PlaneFit {
    /// Hypotheses drawn.
    pub iterations: usize,
    /// A point within this distance of a plane (inclusive) is an inlier (m).
    pub inlier_distance: f32,
    /// Points scored per hypothesis: a random subset (drawn with replacement, at least 1)
    /// when the cloud has more points than this.
    pub score_sample: usize,
    /// Draw a hypothesis's three points from the scored subset (else from the whole cloud).
    pub draw_from_sample: bool,
    /// Skip a hypothesis whose three draws repeat a point index.
    pub distinct: bool,
    /// The side the normal faces; the axis of `tilt`.
    pub up: Vec3,
    /// The tilt limit of a hypothesis's normal (`None`: any normal).
    pub tilt: Option<Tilt>,
    /// Refine the best hypothesis by two rounds of least squares on its inliers.
    pub refine: bool,
}

/// RANSAC plane of `points`: the hypothesis (within `cfg.tilt`) with the most scored points
/// within `cfg.inlier_distance`, refined if `cfg.refine`, its normal facing `cfg.up`. `None`
/// with fewer than three points or when no hypothesis is accepted.
pub fn fit_plane(points: &[Pt3], cfg: &PlaneFit, rng: &mut Rng) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let n = cfg.score_sample.max(1);
    let sample: Vec<usize> = if points.len() > n {
        (0..n).map(|_| rng.below(points.len())).collect()
    } else {
        (0..points.len()).collect()
    };
    let within = |pl: &Plane, p: &Pt3| pl.distance(p).abs() <= cfg.inlier_distance;
    let mut draw = || {
        if cfg.draw_from_sample {
            sample[rng.below(sample.len())]
        } else {
            rng.below(points.len())
        }
    };
    let mut best: Option<(usize, Plane, usize)> = None;
    for _ in 0..cfg.iterations {
        let (a, b, c) = (draw(), draw(), draw());
        if cfg.distinct && (a == b || b == c || a == c) {
            continue;
        }
        let Some(pl) = Plane::through(&points[a], &points[b], &points[c]) else {
            continue;
        };
        let cos = pl.normal.dot(&cfg.up).abs();
        let tilted = match cfg.tilt {
            None => false,
            Some(Tilt::MinCos(min)) => cos < min,
            Some(Tilt::MaxAngle(max)) => cos.min(1.0).acos() > max,
        };
        if tilted {
            continue;
        }
        let s = sample.iter().filter(|&&i| within(&pl, &points[i])).count();
        if best.is_none_or(|(bs, _, _)| s > bs) {
            best = Some((s, pl, a));
        }
    }
    let (_, mut plane, a) = best?;
    if !cfg.refine {
        // The hypothesis, its offset measured along the normal once it faces `up`.
        let normal = if plane.normal.dot(&cfg.up) < 0.0 {
            -plane.normal
        } else {
            plane.normal
        };
        return Some(Plane {
            normal,
            offset: normal.dot(&points[a].coords),
        });
    }
    // Two rounds of least squares on the inliers (the second with the refined plane).
    for _ in 0..2 {
        let inl = points.iter().copied().filter(|p| within(&plane, p));
        if let Some(p) = Plane::fit(inl) {
            plane = p;
        }
    }
    Some(plane.facing(&cfg.up))
}

/// Points scored per RANSAC hypothesis (a fixed random subset of the cloud).
const SCORE_SAMPLE: usize = 20_000;

impl SegmentConfig {
    /// The table fit these settings ask for: 20 000 scored points, hypotheses from the whole
    /// cloud, least-squares refinement, the normal within `max_tilt_deg` of +z (90: any).
    pub fn plane_fit(&self) -> PlaneFit {
        PlaneFit {
            iterations: self.iterations.max(1),
            inlier_distance: self.inlier_distance,
            score_sample: SCORE_SAMPLE,
            draw_from_sample: false,
            distinct: true,
            up: Vec3::z(),
            tilt: (self.max_tilt_deg < 90.0)
                .then(|| Tilt::MaxAngle(self.max_tilt_deg.to_radians())),
            refine: true,
        }
    }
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
    let plane = fit_plane(&cloud.points, &cfg.plane_fit(), &mut rng).ok_or_else(|| {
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
    fn fit_plane_finds_the_table_and_none_without_one() {
        let mut rng = Rng::new(3);
        let mut pts = Vec::new();
        for _ in 0..30_000 {
            let (x, y) = (rng.range(-0.3, 0.3), rng.range(-0.3, 0.3));
            if rng.f32() < 0.3 {
                pts.push(Pt3::new(x * 0.2, y * 0.2, rng.range(0.01, 0.1)));
            } else {
                pts.push(Pt3::new(x, y, 0.05 + 0.1 * x + 0.0005 * rng.normal()));
            }
        }
        let want = Vec3::new(-0.1, 0.0, 1.0).normalize();
        let segment = SegmentConfig::default().plane_fit();
        let mut planner = segment;
        planner.score_sample = 4000;
        planner.draw_from_sample = true;
        planner.distinct = false;
        planner.tilt = Some(Tilt::MinCos(0.9));
        planner.refine = false;
        planner.inlier_distance = 0.004;
        for (cfg, angle, offset) in [(segment, 0.01, 0.001), (planner, 0.1, 0.004)] {
            let p = fit_plane(&pts, &cfg, &mut rng).unwrap();
            assert!(p.normal.angle(&want) < angle, "{p:?}");
            assert!(
                p.distance(&Pt3::new(0.0, 0.0, 0.05)).abs() < offset,
                "{p:?}"
            );
            // Asked to face down, the normal faces down.
            let down = PlaneFit {
                up: -Vec3::z(),
                ..cfg
            };
            let q = fit_plane(&pts, &down, &mut rng).unwrap();
            assert!(q.normal.angle(&-want) < angle, "{q:?}");
            // A wall is not within the tilt limit.
            let wall: Vec<Pt3> = (0..5000)
                .map(|_| Pt3::new(0.3, rng.range(-0.3, 0.3), rng.range(0.0, 0.3)))
                .collect();
            assert_eq!(fit_plane(&wall, &cfg, &mut rng), None);
        }
        let line: Vec<Pt3> = (0..100)
            .map(|i| Pt3::new(i as f32 * 0.01, 0.0, 0.0))
            .collect();
        assert_eq!(fit_plane(&line, &segment, &mut rng), None);
        assert_eq!(fit_plane(&line[..2], &segment, &mut rng), None);
        assert_eq!(fit_plane(&[], &segment, &mut rng), None);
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
