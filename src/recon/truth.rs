//! Simulation-only truth check of a reconstruction against `truth.json` (written by `ssgrasp
//! scene`): the table slab and each object's triangle mesh (`meshes/*.obj`) placed at its true
//! pose.
//!
//! - *Accuracy*: distance of each fused point to the nearest true surface (objects or table).
//! - *Completeness*: the share of the true object surfaces that the views saw (sampled points
//!   that face a camera and agree with its depth image) with a fused point within a radius.

use super::cloud::Aabb;
use super::matching::CloudIndex;
use super::truth_file::TruthFile;
use crate::camera::deproject::world_to_pixel;
use crate::camera::DepthFrame;
use crate::error::{Error, Result};
use crate::math::{Pt3, Vec3};
use crate::rng::Rng;
use serde::Serialize;
use std::collections::HashMap;
use std::path::Path;

/// One true object: id, name and its surface triangles in the world frame.
#[derive(Clone, Debug)]
pub struct TruthObject {
    /// Object id from `truth.json` (1, 2, …).
    pub id: u32,
    /// Library name.
    pub name: String,
    /// Surface triangles (world frame, counter-clockwise seen from outside).
    pub triangles: Vec<[Pt3; 3]>,
}

/// Which true surface a point is nearest to.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Owner {
    /// The table slab.
    Table,
    /// Object at this index of [`TruthScene::objects`].
    Object(usize),
}

/// The true scene: table slab and object meshes, with a grid for distance queries.
#[derive(Clone, Debug)]
pub struct TruthScene {
    /// Table slab centre (world).
    pub table_center: Pt3,
    /// Table slab half extents.
    pub table_half: Vec3,
    /// The objects.
    pub objects: Vec<TruthObject>,
    grid: TriangleGrid,
}

/// Grid cell edge for the triangle lookup (m).
const CELL: f32 = 0.004;
/// Object distances beyond this are not searched (m); the table distance is exact.
const MAX_SEARCH: f32 = 0.03;

impl TruthScene {
    /// Loads `dir/truth.json` and the meshes it names; `Ok(None)` when there is no truth file
    /// (real captures).
    pub fn load(dir: &Path) -> Result<Option<TruthScene>> {
        let Some(file) = TruthFile::load(dir)? else {
            return Ok(None);
        };
        let mut objects = Vec::new();
        for o in &file.objects {
            let (verts, faces) = read_obj(&dir.join(&o.mesh))?;
            let triangles = faces.iter().map(|f| f.map(|k| o.pose * verts[k])).collect();
            objects.push(TruthObject {
                id: o.id,
                name: o.name.clone(),
                triangles,
            });
        }
        let t = &file.table;
        Ok(Some(TruthScene::new(
            Pt3::new(t.center[0], t.center[1], t.top_z - t.thickness * 0.5),
            Vec3::new(t.size[0] * 0.5, t.size[1] * 0.5, t.thickness * 0.5),
            objects,
        )))
    }

    /// A truth scene from a table slab (centre, half extents) and objects.
    pub fn new(table_center: Pt3, table_half: Vec3, objects: Vec<TruthObject>) -> TruthScene {
        let grid = TriangleGrid::new(&objects);
        TruthScene {
            table_center,
            table_half,
            objects,
            grid,
        }
    }

    /// Distance from `p` to the table slab's surface.
    pub fn table_distance(&self, p: &Pt3) -> f32 {
        let q = (p - self.table_center).abs() - self.table_half;
        let outside = q.sup(&Vec3::zeros()).norm();
        (outside + q.max().min(0.0)).abs()
    }

    /// Distance from `p` to the nearest true surface and which surface that is.
    pub fn distance(&self, p: &Pt3) -> (f32, Owner) {
        let table = self.table_distance(p);
        match self.grid.nearest(p, table.min(MAX_SEARCH)) {
            Some((d, k)) if d < table => (d, Owner::Object(k)),
            _ => (table, Owner::Table),
        }
    }

    /// [`TruthScene::distance`] for many points over `threads`.
    pub fn distances(&self, points: &[Pt3], threads: usize) -> Vec<(f32, Owner)> {
        let threads = threads.clamp(1, points.len().div_ceil(1024).max(1));
        let per = points.len().div_ceil(threads).max(1);
        std::thread::scope(|s| {
            let hs: Vec<_> = points
                .chunks(per)
                .map(|c| s.spawn(move || c.iter().map(|p| self.distance(p)).collect::<Vec<_>>()))
                .collect();
            hs.into_iter()
                .flat_map(|h| h.join().expect("truth distance thread panicked"))
                .collect()
        })
    }

    /// Points spread over the object surfaces at about one per `spacing`² (seeded), with the
    /// face normal and the object index.
    pub fn sample_objects(&self, spacing: f32, seed: u64) -> Vec<(Pt3, Vec3, usize)> {
        let mut rng = Rng::new(seed);
        let mut out = Vec::new();
        for (k, o) in self.objects.iter().enumerate() {
            let areas: Vec<f32> = o
                .triangles
                .iter()
                .map(|t| (t[1] - t[0]).cross(&(t[2] - t[0])).norm() * 0.5)
                .collect();
            let total: f32 = areas.iter().sum();
            let n = (total / (spacing * spacing)).ceil() as usize;
            let mut cdf = Vec::with_capacity(areas.len());
            let mut acc = 0.0;
            for a in &areas {
                acc += a;
                cdf.push(acc);
            }
            for _ in 0..n {
                let x = rng.f32() * total;
                let i = cdf.partition_point(|&c| c < x).min(areas.len() - 1);
                let t = &o.triangles[i];
                let (mut a, mut b) = (rng.f32(), rng.f32());
                if a + b > 1.0 {
                    (a, b) = (1.0 - a, 1.0 - b);
                }
                let p = t[0] + (t[1] - t[0]) * a + (t[2] - t[0]) * b;
                let nrm = (t[1] - t[0])
                    .cross(&(t[2] - t[0]))
                    .try_normalize(1e-20)
                    .unwrap_or(Vec3::z());
                out.push((p, nrm, k));
            }
        }
        out
    }
}

/// Whether a surface point with outward normal `n` was seen by `frame`: in front of the camera,
/// facing it at an incidence cosine above `min_cos`, and within `tol` of the depth image.
pub fn seen_by(frame: &DepthFrame, p: &Pt3, n: &Vec3, tol: f32, min_cos: f32) -> bool {
    let k = &frame.intrinsics;
    let eye = Pt3::from(frame.t_world_cam.translation.vector);
    let to_eye = eye - p;
    let dist = to_eye.norm();
    if dist <= 0.0 || n.dot(&to_eye) < min_cos * dist {
        return false;
    }
    let Some(px) = world_to_pixel(k, &frame.t_world_cam, p) else {
        return false;
    };
    let Some((u, v)) = px.nearest(k) else {
        return false;
    };
    let d = frame.depth[(v * k.width + u) as usize];
    d > 0.0 && (d - px.z).abs() <= tol
}

/// Accuracy statistics of distances (m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct DistanceStats {
    /// Median.
    pub median: f32,
    /// 95th percentile.
    pub p95: f32,
    /// Mean.
    pub mean: f32,
    /// Largest.
    pub max: f32,
    /// Number of distances.
    pub count: usize,
}

impl DistanceStats {
    /// Statistics of `d` (`None` when empty).
    pub fn of(d: &[f32]) -> Option<DistanceStats> {
        if d.is_empty() {
            return None;
        }
        let mut s = d.to_vec();
        s.sort_by(f32::total_cmp);
        let at = |q: f64| s[((s.len() - 1) as f64 * q).round() as usize];
        Some(DistanceStats {
            median: at(0.5),
            p95: at(0.95),
            mean: (s.iter().map(|&x| x as f64).sum::<f64>() / s.len() as f64) as f32,
            max: s[s.len() - 1],
            count: s.len(),
        })
    }
}

/// Truth figures of one object.
#[derive(Clone, Debug, Serialize)]
pub struct ObjectTruth {
    /// Object id in `truth.json`.
    pub id: u32,
    /// Library name.
    pub name: String,
    /// Accuracy of the fused points nearest to this object (m).
    pub accuracy_m: Option<DistanceStats>,
    /// Surface samples inside the volume that some view saw.
    pub seen_samples: usize,
    /// Surface samples inside the volume.
    pub samples: usize,
    /// Share of the seen samples with a fused point within the completeness radius.
    pub completeness: Option<f64>,
}

/// The truth check of a reconstruction.
#[derive(Clone, Debug, Serialize)]
pub struct TruthReport {
    /// Distances of all fused points to the nearest true surface (m).
    pub accuracy_m: Option<DistanceStats>,
    /// Distances of the fused points whose nearest true surface is an object (m).
    pub accuracy_objects_m: Option<DistanceStats>,
    /// Completeness over all seen object surface samples.
    pub completeness: Option<f64>,
    /// Radius of the completeness test (m).
    pub completeness_radius_m: f32,
    /// Per object.
    pub objects: Vec<ObjectTruth>,
    /// Which true object (id) each cluster mostly holds and that object's share of its points.
    pub clusters: Vec<ClusterTruth>,
}

/// How one object cluster relates to the true objects.
#[derive(Clone, Debug, Serialize)]
pub struct ClusterTruth {
    /// Cluster index (`objects/NN.ply`).
    pub cluster: usize,
    /// Truth ids holding at least 5 % of the cluster's points, most first (0 = table).
    pub truth_ids: Vec<u32>,
    /// Share of the cluster's points nearest to its main truth object.
    pub purity: f64,
}

/// Settings of the truth check.
#[derive(Clone, Debug, PartialEq)]
pub struct TruthCheckConfig {
    /// Completeness radius (m); the 3 mm.
    pub radius: f32,
    /// Surface sample spacing (m).
    pub spacing: f32,
    /// Depth agreement for a sample to count as seen (m).
    pub seen_tolerance: f32,
    /// Smallest incidence cosine for a sample to count as seen.
    pub seen_min_cos: f32,
    /// Sampling seed.
    pub seed: u64,
    /// Threads.
    pub threads: usize,
}

impl Default for TruthCheckConfig {
    fn default() -> Self {
        TruthCheckConfig {
            radius: 0.003,
            spacing: 0.001,
            seen_tolerance: 0.003,
            seen_min_cos: 0.15,
            seed: 0,
            threads: 2,
        }
    }
}

/// Checks the fused `points` (and their object `clusters`, indices into `points`) against the
/// truth, using `frames` to decide which surfaces were seen and `volume` to limit the samples.
pub fn check(
    truth: &TruthScene,
    points: &[Pt3],
    clusters: &[Vec<usize>],
    frames: &[DepthFrame],
    volume: &Aabb,
    cfg: &TruthCheckConfig,
) -> Result<TruthReport> {
    let dist = truth.distances(points, cfg.threads);
    let all: Vec<f32> = dist.iter().map(|d| d.0).collect();
    let obj: Vec<f32> = dist
        .iter()
        .filter(|d| matches!(d.1, Owner::Object(_)))
        .map(|d| d.0)
        .collect();
    let index = CloudIndex::new(points)?;
    let samples = truth.sample_objects(cfg.spacing, cfg.seed);
    let inside: Vec<&(Pt3, Vec3, usize)> =
        samples.iter().filter(|s| volume.contains(&s.0)).collect();
    let seen: Vec<bool> = inside
        .iter()
        .map(|(p, n, _)| {
            frames
                .iter()
                .any(|f| seen_by(f, p, n, cfg.seen_tolerance, cfg.seen_min_cos))
        })
        .collect();
    let seen_pts: Vec<Pt3> = inside
        .iter()
        .zip(&seen)
        .filter(|(_, s)| **s)
        .map(|(x, _)| x.0)
        .collect();
    let near = index.nearest_distances(&seen_pts, cfg.threads);
    let mut covered = vec![0usize; truth.objects.len()];
    let mut seen_n = vec![0usize; truth.objects.len()];
    let mut total_n = vec![0usize; truth.objects.len()];
    let mut it = near.iter();
    for (s, &was) in inside.iter().zip(&seen) {
        total_n[s.2] += 1;
        if was {
            seen_n[s.2] += 1;
            if *it.next().expect("one distance per seen sample") <= cfg.radius {
                covered[s.2] += 1;
            }
        }
    }
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    let objects = truth
        .objects
        .iter()
        .enumerate()
        .map(|(k, o)| {
            let d: Vec<f32> = dist
                .iter()
                .filter(|d| d.1 == Owner::Object(k))
                .map(|d| d.0)
                .collect();
            ObjectTruth {
                id: o.id,
                name: o.name.clone(),
                accuracy_m: DistanceStats::of(&d),
                seen_samples: seen_n[k],
                samples: total_n[k],
                completeness: ratio(covered[k], seen_n[k]),
            }
        })
        .collect();
    let clusters = clusters
        .iter()
        .enumerate()
        .map(|(c, members)| {
            let mut count: HashMap<u32, usize> = HashMap::new();
            for &i in members {
                let id = match dist[i].1 {
                    Owner::Table => 0,
                    Owner::Object(k) => truth.objects[k].id,
                };
                *count.entry(id).or_default() += 1;
            }
            let mut by: Vec<(u32, usize)> = count.into_iter().collect();
            by.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
            let n = members.len().max(1);
            ClusterTruth {
                cluster: c,
                purity: by.first().map_or(0.0, |b| b.1 as f64 / n as f64),
                truth_ids: by.iter().filter(|b| b.1 * 20 >= n).map(|b| b.0).collect(),
            }
        })
        .collect();
    Ok(TruthReport {
        accuracy_m: DistanceStats::of(&all),
        accuracy_objects_m: DistanceStats::of(&obj),
        completeness: ratio(covered.iter().sum(), seen_n.iter().sum()),
        completeness_radius_m: cfg.radius,
        objects,
        clusters,
    })
}

/// Reads the vertices and triangles of a Wavefront OBJ file (polygons are fanned; texture and
/// normal indices ignored).
pub fn read_obj(path: &Path) -> Result<(Vec<Pt3>, Vec<[usize; 3]>)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    let mut verts = Vec::new();
    let mut faces = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let bad = |m: &str| Error::parse(path, format!("line {}: {m}", n + 1));
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let c: Vec<f32> = w
                    .take(3)
                    .map(|s| s.parse::<f32>())
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| bad("vertex coordinate is not a number"))?;
                if c.len() != 3 || c.iter().any(|v| !v.is_finite()) {
                    return Err(bad("a vertex needs three finite coordinates"));
                }
                verts.push(Pt3::new(c[0], c[1], c[2]));
            }
            Some("f") => {
                let idx: Vec<usize> = w
                    .map(|s| {
                        let i: i64 = s
                            .split('/')
                            .next()
                            .unwrap_or("")
                            .parse()
                            .map_err(|_| bad("face index is not a number"))?;
                        let k = if i < 0 { verts.len() as i64 + i } else { i - 1 };
                        if k < 0 || k as usize >= verts.len() {
                            return Err(bad(&format!("face index {i} has no vertex")));
                        }
                        Ok(k as usize)
                    })
                    .collect::<Result<_>>()?;
                if idx.len() < 3 {
                    return Err(bad("a face needs at least three vertices"));
                }
                for k in 1..idx.len() - 1 {
                    faces.push([idx[0], idx[k], idx[k + 1]]);
                }
            }
            _ => {}
        }
    }
    Ok((verts, faces))
}

/// Object triangles bucketed in a uniform grid for nearest-surface queries.
#[derive(Clone, Debug, Default)]
struct TriangleGrid {
    origin: Pt3,
    dims: [usize; 3],
    /// CSR layout: `start[c]..start[c + 1]` indexes `items` for cell `c`.
    start: Vec<u32>,
    items: Vec<u32>,
    tris: Vec<[Pt3; 3]>,
    owner: Vec<u32>,
}

impl TriangleGrid {
    fn new(objects: &[TruthObject]) -> TriangleGrid {
        let mut tris = Vec::new();
        let mut owner = Vec::new();
        for (k, o) in objects.iter().enumerate() {
            tris.extend_from_slice(&o.triangles);
            owner.extend(std::iter::repeat_n(k as u32, o.triangles.len()));
        }
        let Some(first) = tris.first().map(|t| t[0]) else {
            return TriangleGrid::default();
        };
        let (mut lo, mut hi) = (first, first);
        for t in &tris {
            for p in t {
                lo = lo.inf(p);
                hi = hi.sup(p);
            }
        }
        let origin = lo - Vec3::repeat(CELL);
        let dims = [0, 1, 2].map(|d| ((hi[d] - origin[d]) / CELL).ceil() as usize + 2);
        let cell_of = |p: &Pt3| [0, 1, 2].map(|d| ((p[d] - origin[d]) / CELL).floor() as usize);
        let lin = |c: [usize; 3]| c[0] + dims[0] * (c[1] + dims[1] * c[2]);
        let mut pairs: Vec<(u32, u32)> = Vec::new();
        for (i, t) in tris.iter().enumerate() {
            let a = t[0].inf(&t[1]).inf(&t[2]);
            let b = t[0].sup(&t[1]).sup(&t[2]);
            let (ca, cb) = (cell_of(&a), cell_of(&b));
            for z in ca[2]..=cb[2] {
                for y in ca[1]..=cb[1] {
                    for x in ca[0]..=cb[0] {
                        pairs.push((lin([x, y, z]) as u32, i as u32));
                    }
                }
            }
        }
        pairs.sort_unstable();
        let ncells = dims.iter().product::<usize>();
        let mut start = vec![0u32; ncells + 1];
        for &(c, _) in &pairs {
            start[c as usize + 1] += 1;
        }
        for c in 0..ncells {
            start[c + 1] += start[c];
        }
        TriangleGrid {
            origin,
            dims,
            start,
            items: pairs.into_iter().map(|p| p.1).collect(),
            tris,
            owner,
        }
    }

    /// The nearest triangle within `max_d` of `p`: distance and object index.
    fn nearest(&self, p: &Pt3, max_d: f32) -> Option<(f32, usize)> {
        if self.tris.is_empty() {
            return None;
        }
        let rel = [0, 1, 2].map(|d| (p[d] - self.origin[d]) / CELL);
        let centre = rel.map(|r| r.floor() as i64);
        let mut best: Option<(f32, usize)> = None;
        let max_ring = (max_d / CELL).ceil() as i64 + 1;
        for ring in 1..=max_ring {
            // Cells within `ring` of the centre cell cover every point within (ring − 1)·CELL
            // plus the distance to the cell's own border; search the cube, then check.
            best = None;
            for z in centre[2] - ring..=centre[2] + ring {
                for y in centre[1] - ring..=centre[1] + ring {
                    for x in centre[0] - ring..=centre[0] + ring {
                        let c = [x, y, z];
                        if (0..3).any(|d| c[d] < 0 || c[d] as usize >= self.dims[d]) {
                            continue;
                        }
                        let lin = c[0] as usize
                            + self.dims[0] * (c[1] as usize + self.dims[1] * c[2] as usize);
                        let (s, e) = (self.start[lin] as usize, self.start[lin + 1] as usize);
                        for &t in &self.items[s..e] {
                            let d = point_triangle_distance(p, &self.tris[t as usize]);
                            if best.is_none_or(|b| d < b.0) {
                                best = Some((d, self.owner[t as usize] as usize));
                            }
                        }
                    }
                }
            }
            let guaranteed = ring as f32 * CELL;
            if let Some(b) = best {
                if b.0 <= guaranteed {
                    return (b.0 <= max_d).then_some(b);
                }
            }
            if guaranteed > max_d {
                break;
            }
        }
        best.filter(|b| b.0 <= max_d)
    }
}

/// Distance from `p` to triangle `t` (Ericson, Real-Time Collision Detection, 5.1.5).
pub fn point_triangle_distance(p: &Pt3, t: &[Pt3; 3]) -> f32 {
    let (a, b, c) = (t[0], t[1], t[2]);
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return ap.norm();
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return bp.norm();
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (p - (a + ab * v)).norm();
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return cp.norm();
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (p - (a + ac * w)).norm();
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (p - (b + (c - b) * w)).norm();
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (p - (a + ab * v + ac * w)).norm()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cube(c: Pt3, h: f32) -> TruthObject {
        // 12 triangles of an axis-aligned cube.
        let v = |x: f32, y: f32, z: f32| c + Vec3::new(x, y, z) * h;
        let corners = [
            v(-1., -1., -1.),
            v(1., -1., -1.),
            v(1., 1., -1.),
            v(-1., 1., -1.),
            v(-1., -1., 1.),
            v(1., -1., 1.),
            v(1., 1., 1.),
            v(-1., 1., 1.),
        ];
        let f = [
            [0, 2, 1],
            [0, 3, 2],
            [4, 5, 6],
            [4, 6, 7],
            [0, 1, 5],
            [0, 5, 4],
            [2, 3, 7],
            [2, 7, 6],
            [1, 2, 6],
            [1, 6, 5],
            [3, 0, 4],
            [3, 4, 7],
        ];
        TruthObject {
            id: 1,
            name: "cube".into(),
            triangles: f.iter().map(|t| t.map(|k| corners[k])).collect(),
        }
    }

    #[test]
    fn triangle_distance_regions() {
        let t = [
            Pt3::origin(),
            Pt3::new(1.0, 0.0, 0.0),
            Pt3::new(0.0, 1.0, 0.0),
        ];
        let d = |x, y, z| point_triangle_distance(&Pt3::new(x, y, z), &t);
        assert!((d(0.2, 0.2, 0.5) - 0.5).abs() < 1e-6);
        assert!((d(-1.0, -1.0, 0.0) - 2f32.sqrt()).abs() < 1e-6);
        assert!((d(0.5, -0.3, 0.0) - 0.3).abs() < 1e-6);
        assert!((d(1.0, 1.0, 0.0) - 0.5f32.sqrt()).abs() < 1e-6);
    }

    #[test]
    fn distances_to_cube_and_table() {
        let truth = TruthScene::new(
            Pt3::new(0.0, 0.0, -0.025),
            Vec3::new(0.3, 0.3, 0.025),
            vec![cube(Pt3::new(0.0, 0.0, 0.02), 0.02)],
        );
        let (d, o) = truth.distance(&Pt3::new(0.0, 0.0, 0.045));
        assert!((d - 0.005).abs() < 1e-6 && o == Owner::Object(0));
        let (d, o) = truth.distance(&Pt3::new(0.2, 0.1, 0.002));
        assert!((d - 0.002).abs() < 1e-6 && o == Owner::Table);
        let (d, o) = truth.distance(&Pt3::new(0.031, 0.0, 0.03));
        assert!((d - 0.011).abs() < 1e-6 && o == Owner::Object(0));
        // Brute force agrees away from the table.
        let mut rng = Rng::new(5);
        for _ in 0..300 {
            let p = Pt3::new(
                rng.range(-0.05, 0.05),
                rng.range(-0.05, 0.05),
                rng.range(0.01, 0.06),
            );
            let brute = truth.objects[0]
                .triangles
                .iter()
                .map(|t| point_triangle_distance(&p, t))
                .fold(f32::INFINITY, f32::min);
            let (d, _) = truth.distance(&p);
            let want = brute.min(truth.table_distance(&p));
            if want < MAX_SEARCH {
                assert!((d - want).abs() < 1e-6, "{d} vs {want} at {p}");
            } else {
                // Beyond the search radius the object is not looked for: only "far" is promised.
                assert!(d >= MAX_SEARCH - 1e-6, "{d} vs {want} at {p}");
            }
        }
        let s = truth.sample_objects(0.002, 1);
        assert!((s.len() as f32 - 6.0 * 0.04f32.powi(2) / 4e-6).abs() < 30.0);
        assert!(s.iter().all(|(p, _, _)| truth.distance(p).0 < 1e-6));
    }

    #[test]
    fn obj_reading() {
        let dir = std::env::temp_dir().join(format!("ssgrasp-obj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("q.obj");
        std::fs::write(
            &p,
            "# quad\nv 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1/1 2/2 3/3 -1\n",
        )
        .unwrap();
        let (v, f) = read_obj(&p).unwrap();
        assert_eq!((v.len(), f), (4, vec![[0, 1, 2], [0, 2, 3]]));
        std::fs::write(&p, "v 0 0 0\nf 1 2 3\n").unwrap();
        let e = read_obj(&p).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("no vertex"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
