//! Point clouds with optional normals and a uniform-grid index for box and radius queries.
//!
//! Every grasp step works on plain `&[Pt3]` + `&[Vec3]` slices (a TSDF cloud, samples of a
//! known shape, a deprojected depth frame); [`Cloud::new`] copies them and builds the index once.

use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::GraspBox;
use nalgebra::{Matrix3, SymmetricEigen};

/// Default grid cell edge in metres.
pub const DEFAULT_CELL: f32 = 0.01;
/// Largest number of grid cells before the cell edge is enlarged.
const MAX_CELLS: usize = 1 << 22;

/// A point cloud (world frame) with optional per-point outward normals and a spatial index.
#[derive(Clone, Debug)]
pub struct Cloud {
    points: Vec<Pt3>,
    normals: Vec<Vec3>,
    grid: Grid,
}

/// Uniform grid over the cloud's bounds; points sorted by cell (x fastest), CSR offsets.
#[derive(Clone, Debug)]
struct Grid {
    lo: Vec3,
    inv_cell: f32,
    dims: [usize; 3],
    starts: Vec<u32>,
    sorted: Vec<Pt3>,
    order: Vec<u32>,
}

impl Grid {
    fn new(points: &[Pt3], cell: f32) -> Grid {
        let (mut lo, mut hi) = (Vec3::repeat(f32::MAX), Vec3::repeat(f32::MIN));
        for p in points {
            lo = lo.inf(&p.coords);
            hi = hi.sup(&p.coords);
        }
        if points.is_empty() {
            lo = Vec3::zeros();
            hi = Vec3::zeros();
        }
        let mut cell = cell;
        let dims = loop {
            let d = (hi - lo).map(|e| (e / cell).floor() as usize + 1);
            if d.x.saturating_mul(d.y).saturating_mul(d.z) <= MAX_CELLS {
                break [d.x, d.y, d.z];
            }
            cell *= 1.5;
        };
        let inv_cell = 1.0 / cell;
        let n = dims[0] * dims[1] * dims[2];
        let key = |p: &Pt3| -> usize {
            let c = (p.coords - lo) * inv_cell;
            let i = (c.x as usize).min(dims[0] - 1);
            let j = (c.y as usize).min(dims[1] - 1);
            let k = (c.z as usize).min(dims[2] - 1);
            (k * dims[1] + j) * dims[0] + i
        };
        let keys: Vec<u32> = points.iter().map(|p| key(p) as u32).collect();
        let mut starts = vec![0u32; n + 1];
        for &k in &keys {
            starts[k as usize + 1] += 1;
        }
        for i in 0..n {
            starts[i + 1] += starts[i];
        }
        let mut fill = starts.clone();
        let mut order = vec![0u32; points.len()];
        for (i, &k) in keys.iter().enumerate() {
            order[fill[k as usize] as usize] = i as u32;
            fill[k as usize] += 1;
        }
        let sorted = order.iter().map(|&i| points[i as usize]).collect();
        Grid {
            lo,
            inv_cell,
            dims,
            starts,
            sorted,
            order,
        }
    }

    /// Calls `f(original index, point)` for every point whose cell meets the box [lo, hi]
    /// (a superset of the points inside it).
    #[inline]
    fn visit_cells(&self, lo: &Vec3, hi: &Vec3, mut f: impl FnMut(u32, &Pt3)) {
        let cell = |v: f32, d: usize| -> Option<usize> {
            if v < 0.0 {
                None
            } else {
                Some((v as usize).min(d - 1))
            }
        };
        let a = (lo - self.lo) * self.inv_cell;
        let b = (hi - self.lo) * self.inv_cell;
        let mut range = [(0usize, 0usize); 3];
        for ax in 0..3 {
            let d = self.dims[ax];
            let crossed = matches!(
                a[ax].partial_cmp(&b[ax]),
                None | Some(std::cmp::Ordering::Greater)
            );
            if b[ax] < 0.0 || a[ax] >= d as f32 || crossed {
                return;
            }
            range[ax] = (cell(a[ax], d).unwrap_or(0), cell(b[ax], d).unwrap_or(0));
        }
        let [dx, dy, _] = self.dims;
        for k in range[2].0..=range[2].1 {
            for j in range[1].0..=range[1].1 {
                let row = (k * dy + j) * dx;
                let s = self.starts[row + range[0].0] as usize;
                let e = self.starts[row + range[0].1 + 1] as usize;
                for (p, &i) in self.sorted[s..e].iter().zip(&self.order[s..e]) {
                    f(i, p);
                }
            }
        }
    }
}

impl Cloud {
    /// A cloud of `points` with `normals` (one per point, or empty for none); the index uses
    /// [`DEFAULT_CELL`]. Non-finite values are an error naming the point.
    pub fn new(points: &[Pt3], normals: &[Vec3]) -> Result<Cloud> {
        Cloud::with_cell(points, normals, DEFAULT_CELL)
    }

    /// As [`Cloud::new`] with a chosen grid cell edge (metres).
    pub fn with_cell(points: &[Pt3], normals: &[Vec3], cell: f32) -> Result<Cloud> {
        if !normals.is_empty() && normals.len() != points.len() {
            return Err(Error::invalid(
                "cloud",
                format!("{} points but {} normals", points.len(), normals.len()),
            ));
        }
        if !(cell.is_finite() && cell > 0.0) {
            return Err(Error::invalid(
                "cloud",
                format!("grid cell {cell} must be positive"),
            ));
        }
        if let Some(i) = points
            .iter()
            .position(|p| !p.coords.iter().all(|v| v.is_finite()))
        {
            return Err(Error::invalid(
                "cloud",
                format!(
                    "point {i} = {:?} is not finite",
                    points[i].coords.as_slice()
                ),
            ));
        }
        let mut ns = normals.to_vec();
        for (i, n) in ns.iter_mut().enumerate() {
            let l = n.norm();
            if !(l.is_finite() && l > 1e-6) {
                return Err(Error::invalid(
                    "cloud",
                    format!("normal {i} = {:?} is zero or not finite", n.as_slice()),
                ));
            }
            *n /= l;
        }
        Ok(Cloud {
            points: points.to_vec(),
            normals: ns,
            grid: Grid::new(points, cell),
        })
    }

    /// The points in input order.
    pub fn points(&self) -> &[Pt3] {
        &self.points
    }

    /// The unit normals in input order (empty if the cloud has none).
    pub fn normals(&self) -> &[Vec3] {
        &self.normals
    }

    /// Whether the cloud carries normals.
    pub fn has_normals(&self) -> bool {
        !self.normals.is_empty()
    }

    /// Number of points.
    pub fn len(&self) -> usize {
        self.points.len()
    }

    /// True for a cloud without points.
    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// Calls `f(index, point)` for the points in the axis-aligned box [lo, hi] (any order).
    pub fn visit_aabb(&self, lo: &Pt3, hi: &Pt3, mut f: impl FnMut(usize, &Pt3)) {
        let (lo, hi) = (lo.coords, hi.coords);
        self.grid.visit_cells(&lo, &hi, |i, p| {
            let c = &p.coords;
            if c.x >= lo.x
                && c.x <= hi.x
                && c.y >= lo.y
                && c.y <= hi.y
                && c.z >= lo.z
                && c.z <= hi.z
            {
                f(i as usize, p);
            }
        });
    }

    /// Calls `f(index, point)` for the points within `radius` of `centre` (any order).
    pub fn visit_radius(&self, centre: &Pt3, radius: f32, mut f: impl FnMut(usize, &Pt3)) {
        let r = Vec3::repeat(radius);
        let r2 = radius * radius;
        self.grid
            .visit_cells(&(centre.coords - r), &(centre.coords + r), |i, p| {
                if (p - centre).norm_squared() <= r2 {
                    f(i as usize, p);
                }
            });
    }

    /// Calls `f(index, local point)` for the points inside `bx`, a box in the frame `pose`
    /// (e.g. a grasp frame); `local` is the point in that frame.
    pub fn visit_box(&self, pose: &Iso3, bx: &GraspBox, mut f: impl FnMut(usize, &Pt3)) {
        let (lo, hi) = world_aabb(pose, bx);
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix().transpose();
        let t = pose.translation.vector;
        self.grid.visit_cells(&lo, &hi, |i, p| {
            let q = Pt3::from(m * (p.coords - t));
            if bx.contains(&q) {
                f(i as usize, &q);
            }
        });
    }

    /// Indices of the points inside `bx` in the frame `pose`, in input order.
    pub fn indices_in_box(&self, pose: &Iso3, bx: &GraspBox) -> Vec<usize> {
        let mut v = Vec::new();
        self.visit_box(pose, bx, |i, _| v.push(i));
        v.sort_unstable();
        v
    }

    /// Whether any point lies inside `bx` in the frame `pose`.
    pub fn any_in_box(&self, pose: &Iso3, bx: &GraspBox) -> bool {
        let mut hit = false;
        self.visit_box(pose, bx, |_, _| hit = true);
        hit
    }
}

/// World-frame axis-aligned bounds of a box given in the frame `pose`.
pub fn world_aabb(pose: &Iso3, bx: &GraspBox) -> (Vec3, Vec3) {
    let r = pose.rotation.to_rotation_matrix();
    let c = pose * bx.center();
    let ext = r.matrix().abs() * bx.half_extents();
    (c.coords - ext, c.coords + ext)
}

/// Normals by principal component analysis of the neighbours within `radius` (at least
/// `min_neighbours`, else `None` for that point), oriented towards `viewpoint`.
pub fn estimate_normals(
    cloud: &Cloud,
    radius: f32,
    min_neighbours: usize,
    viewpoint: &Pt3,
) -> Vec<Option<Vec3>> {
    cloud
        .points()
        .iter()
        .map(|p| {
            let (mut n, mut sum, mut sq) = (0usize, Vec3::zeros(), Matrix3::zeros());
            cloud.visit_radius(p, radius, |_, q| {
                let c = q.coords;
                n += 1;
                sum += c;
                sq += c * c.transpose();
            });
            if n < min_neighbours.max(3) {
                return None;
            }
            let mean = sum / n as f32;
            let cov = sq / n as f32 - mean * mean.transpose();
            let e = SymmetricEigen::new(cov);
            let i = e.eigenvalues.imin();
            let mut normal: Vec3 = e.eigenvectors.column(i).into();
            if normal.dot(&(viewpoint - p)) < 0.0 {
                normal = -normal;
            }
            normal.try_normalize(1e-9)
        })
        .collect()
}

/// Averages the points (and normals, if any) falling in each cube of edge `voxel`; the output is
/// ordered by voxel, deterministic for the same input.
pub fn voxel_downsample(points: &[Pt3], normals: &[Vec3], voxel: f32) -> (Vec<Pt3>, Vec<Vec3>) {
    use std::collections::BTreeMap;
    let mut acc: BTreeMap<(i32, i32, i32), (Vec3, Vec3, u32)> = BTreeMap::new();
    for (i, p) in points.iter().enumerate() {
        let k = (
            (p.x / voxel).floor() as i32,
            (p.y / voxel).floor() as i32,
            (p.z / voxel).floor() as i32,
        );
        let e = acc.entry(k).or_insert((Vec3::zeros(), Vec3::zeros(), 0));
        e.0 += p.coords;
        if let Some(n) = normals.get(i) {
            e.1 += n;
        }
        e.2 += 1;
    }
    let mut out_p = Vec::with_capacity(acc.len());
    let mut out_n = Vec::new();
    for (_, (s, n, c)) in acc {
        out_p.push(Pt3::from(s / c as f32));
        if !normals.is_empty() {
            out_n.push(n.try_normalize(1e-9).unwrap_or(Vec3::z()));
        }
    }
    (out_p, out_n)
}

/// The height of the dominant horizontal plane: the most populated 1 mm bin of z among the
/// points whose normal is within ~25° of vertical (all points if there are no normals).
pub fn estimate_table_z(points: &[Pt3], normals: &[Vec3]) -> Option<f32> {
    use std::collections::HashMap;
    let mut bins: HashMap<i64, u32> = HashMap::new();
    for (i, p) in points.iter().enumerate() {
        if normals.get(i).is_some_and(|n| n.z.abs() < 0.9) {
            continue;
        }
        *bins.entry((p.z * 1000.0).floor() as i64).or_default() += 1;
    }
    let (&b, _) = bins.iter().max_by_key(|(k, c)| (**c, -**k))?;
    // Refine: mean z of the points within ±1.5 mm of the bin centre.
    let c = (b as f32 + 0.5) / 1000.0;
    let (mut s, mut n) = (0.0f64, 0u32);
    for (i, p) in points.iter().enumerate() {
        if normals.get(i).is_some_and(|n| n.z.abs() < 0.9) {
            continue;
        }
        if (p.z - c).abs() <= 0.0015 {
            s += p.z as f64;
            n += 1;
        }
    }
    Some((s / n.max(1) as f64) as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn random_cloud(n: usize, seed: u64) -> Vec<Pt3> {
        let mut r = Rng::new(seed);
        (0..n)
            .map(|_| Pt3::new(r.range(-0.3, 0.3), r.range(-0.2, 0.4), r.range(0.0, 0.1)))
            .collect()
    }

    #[test]
    fn box_and_radius_queries_match_brute_force() {
        let pts = random_cloud(20000, 3);
        let cloud = Cloud::new(&pts, &[]).unwrap();
        let mut r = Rng::new(9);
        for _ in 0..50 {
            let pose = Iso3::from_parts(
                Vec3::new(r.range(-0.3, 0.3), r.range(-0.2, 0.4), r.range(0.0, 0.1)).into(),
                r.rotation(),
            );
            let bx = GraspBox {
                min: Pt3::new(-0.03, -0.05, -0.01),
                max: Pt3::new(0.02, 0.04, 0.015),
            };
            let got = cloud.indices_in_box(&pose, &bx);
            let want: Vec<usize> = (0..pts.len())
                .filter(|&i| bx.contains(&pose.inverse_transform_point(&pts[i])))
                .collect();
            assert_eq!(got, want);
            let c = Pt3::from(pose.translation.vector);
            let mut got = vec![];
            cloud.visit_radius(&c, 0.04, |i, _| got.push(i));
            got.sort_unstable();
            let want: Vec<usize> = (0..pts.len())
                .filter(|&i| (pts[i] - c).norm() <= 0.04)
                .collect();
            assert_eq!(got, want);
        }
        // Queries outside the bounds and on empty clouds return nothing.
        let far = Iso3::translation(5.0, 5.0, 5.0);
        let bx = GraspBox {
            min: Pt3::new(-0.1, -0.1, -0.1),
            max: Pt3::new(0.1, 0.1, 0.1),
        };
        assert!(!cloud.any_in_box(&far, &bx));
        let empty = Cloud::new(&[], &[]).unwrap();
        assert!(!empty.any_in_box(&Iso3::identity(), &bx));
    }

    #[test]
    fn rejects_bad_input() {
        let p = [Pt3::origin(), Pt3::new(f32::NAN, 0.0, 0.0)];
        assert!(Cloud::new(&p, &[])
            .unwrap_err()
            .to_string()
            .contains("point 1"));
        let e = Cloud::new(&p[..1], &[Vec3::zeros()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("normal 0"), "{e}");
        assert!(Cloud::new(&p[..1], &[Vec3::x(), Vec3::y()]).is_err());
    }

    #[test]
    fn plane_normals_and_table_height() {
        let mut r = Rng::new(1);
        let mut pts: Vec<Pt3> = (0..4000)
            .map(|_| Pt3::new(r.range(-0.2, 0.2), r.range(-0.2, 0.2), 0.0123))
            .collect();
        for _ in 0..500 {
            let (x, y) = (r.range(-0.02, 0.02), r.range(-0.02, 0.02));
            pts.push(Pt3::new(x, y, r.range(0.02, 0.08)));
        }
        let cloud = Cloud::new(&pts, &[]).unwrap();
        let ns = estimate_normals(&cloud, 0.015, 5, &Pt3::new(0.0, 0.0, 1.0));
        let up = ns[..4000].iter().flatten().filter(|n| n.z > 0.999).count();
        assert!(up > 3900, "{up}");
        let z = estimate_table_z(&pts, &[]).unwrap();
        assert!((z - 0.0123).abs() < 2e-4, "{z}");
        let (dp, _) = voxel_downsample(&pts[..4000], &[], 0.01);
        assert!(dp.len() <= 41 * 41 && dp.len() > 1000, "{}", dp.len());
    }
}
