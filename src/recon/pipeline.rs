//! The whole reconstruction of a capture: fuse every frame (TSDF), extract the complete cloud,
//! segment table and objects, and measure acc_Match of each single view against the result.

use super::cloud::{Aabb, PointCloud};
use super::matching::{AccMatch, CloudIndex};
use super::ply::Mesh;
use super::segment::{segment, SegmentConfig, Segmentation};
use super::tsdf::{IntegrateStats, TsdfConfig, TsdfVolume};
use crate::camera::deproject::world_points;
use crate::camera::DepthFrame;
use crate::error::{Error, Result};
use crate::math::Pt3;
use crate::viz::{palette, paths, pts, Recorder};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of [`reconstruct`] (TOML/JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ReconstructConfig {
    /// The TSDF volume.
    pub tsdf: TsdfConfig,
    /// Table plane and object clustering.
    pub segment: SegmentConfig,
    /// Voxels with less accumulated weight take no part in surface extraction.
    pub min_weight: f32,
    /// acc_Match search radii (m).
    pub radii: Vec<f32>,
    /// A single-view point belongs to the object whose complete cloud is nearest, if within
    /// this distance (m).
    pub assign_radius: f32,
    /// Use every n-th pixel (in both directions) of each frame as the single-view cloud.
    pub single_view_stride: usize,
    /// Also extract a triangle mesh of the surface.
    pub mesh: bool,
}

impl Default for ReconstructConfig {
    fn default() -> Self {
        ReconstructConfig {
            tsdf: TsdfConfig::default(),
            segment: SegmentConfig::default(),
            min_weight: 0.1,
            radii: vec![0.001, 0.002, 0.003, 0.004, 0.005],
            assign_radius: 0.01,
            single_view_stride: 1,
            mesh: false,
        }
    }
}

impl ReconstructConfig {
    /// Checks the values are usable; the message names the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        self.tsdf.validate().map_err(|m| format!("tsdf: {m}"))?;
        if self.radii.is_empty() || self.radii.iter().any(|r| !(r.is_finite() && *r > 0.0)) {
            return Err(format!(
                "radii {:?} must be positive lengths (at least one)",
                self.radii
            ));
        }
        if !(self.min_weight.is_finite() && self.min_weight > 0.0) {
            return Err(format!("min_weight = {} must be positive", self.min_weight));
        }
        if !(self.assign_radius.is_finite() && self.assign_radius > 0.0) {
            return Err(format!(
                "assign_radius = {} must be positive",
                self.assign_radius
            ));
        }
        if self.single_view_stride == 0 {
            return Err("single_view_stride must be at least 1".into());
        }
        let s = &self.segment;
        if !(s.inlier_distance > 0.0 && s.cluster_tolerance > 0.0 && s.table_margin >= 0.0) {
            return Err(
                "segment: inlier_distance and cluster_tolerance must be positive, table_margin ≥ 0"
                    .into(),
            );
        }
        Ok(())
    }
}

/// acc_Match of the single views against the complete cloud.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct AccMatchSummary {
    /// Object points of all views (above the table) against the union of the object clouds.
    pub objects: AccMatch,
    /// Every view point inside the volume against the complete cloud (table included).
    pub scene: AccMatch,
    /// Per object cluster: the view points assigned to it against its own cloud.
    pub per_object: Vec<AccMatch>,
    /// Per frame (index into the frames): object points against the object clouds.
    pub per_frame: Vec<AccMatch>,
}

/// Wall-clock seconds of the stages.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct Timings {
    /// Integrating all frames.
    pub integrate: f64,
    /// Extracting the surface points (and mesh).
    pub extract: f64,
    /// Plane fit and clustering.
    pub segment: f64,
    /// acc_Match of the single views.
    pub acc_match: f64,
}

/// The result of [`reconstruct`].
#[derive(Clone, Debug)]
pub struct Reconstruction {
    /// The box the volume covered.
    pub volume: Aabb,
    /// Per frame: what its integration touched (all zero: no depth inside the volume).
    pub frame_stats: Vec<IntegrateStats>,
    /// Frames that contributed to the volume.
    pub frames_used: usize,
    /// The complete cloud: the fused surface points with normals.
    pub complete: PointCloud,
    /// Table plane, table points and object clusters (indices into `complete`).
    pub segmentation: Segmentation,
    /// Each object's complete cloud, in cluster order.
    pub objects: Vec<PointCloud>,
    /// The surface as a triangle mesh, when asked for.
    pub mesh: Option<Mesh>,
    /// acc_Match of the single views.
    pub acc: AccMatchSummary,
    /// Stage timings.
    pub timings: Timings,
}

/// Entity path of the reconstruction in a rerun recording.
pub const RERUN_ROOT: &str = "world/recon";

/// Fuses `frames`, extracts and segments the complete cloud and computes acc_Match; logs the
/// frames, the surface and the clusters to `rec`.
pub fn reconstruct(
    frames: &[DepthFrame],
    cfg: &ReconstructConfig,
    rec: &Recorder,
) -> Result<Reconstruction> {
    cfg.validate()
        .map_err(|m| Error::invalid("reconstruction settings", m))?;
    if frames.is_empty() {
        return Err(Error::invalid("captures", "there are no frames to fuse"));
    }
    let mut timings = Timings::default();
    let t0 = Instant::now();
    let mut vol = TsdfVolume::new(cfg.tsdf.clone())?;
    let mut frame_stats = Vec::with_capacity(frames.len());
    for (i, f) in frames.iter().enumerate() {
        let s = vol
            .integrate(f)
            .map_err(|e| Error::invalid(format!("frame {i}"), e.to_string()))?;
        frame_stats.push(s);
        if rec.is_enabled() {
            rec.set_step("frame", i as i64);
            rec.pinhole_depth(paths::CAMERA, f)?;
            rec.points(
                paths::CLOUD,
                &pts(&stride_points(f, 4)),
                &[[80, 160, 255, 255]],
                0.0015,
            )?;
        }
    }
    timings.integrate = t0.elapsed().as_secs_f64();
    let volume = vol.bounds();
    if vol.frames() == 0 {
        return Err(Error::invalid(
            "captures",
            format!(
                "none of the {} frames has depth inside the volume {:?}–{:?} m; check the \
                 workspace (origin, size), the depth range [{}, {}] m and the camera poses",
                frames.len(),
                volume.min.coords.as_slice(),
                volume.max.coords.as_slice(),
                cfg.tsdf.depth_min,
                cfg.tsdf.depth_max
            ),
        ));
    }
    let t1 = Instant::now();
    let complete = vol.extract_points(cfg.min_weight);
    let mesh = cfg.mesh.then(|| vol.extract_mesh(cfg.min_weight));
    timings.extract = t1.elapsed().as_secs_f64();
    if complete.is_empty() {
        return Err(Error::invalid(
            "reconstruction",
            format!(
                "the volume holds no surface after {} frames (no zero crossing with weight ≥ {})",
                vol.frames(),
                cfg.min_weight
            ),
        ));
    }
    let t2 = Instant::now();
    let segmentation = segment(&complete, &cfg.segment)?;
    let objects: Vec<PointCloud> = segmentation
        .objects
        .iter()
        .map(|c| complete.select(c))
        .collect();
    timings.segment = t2.elapsed().as_secs_f64();
    let t3 = Instant::now();
    let acc = single_view_acc(frames, &complete, &segmentation, &volume, cfg)?;
    timings.acc_match = t3.elapsed().as_secs_f64();
    if rec.is_enabled() {
        // The results on a step of their own, after the last frame.
        rec.set_step("frame", frames.len() as i64);
        rec.clear(paths::CLOUD)?;
        rec.points(
            &format!("{RERUN_ROOT}/complete"),
            &complete.coords(),
            &[[200, 200, 200, 255]],
            0.001,
        )?;
        let table = complete.select(&segmentation.table);
        rec.points(
            &format!("{RERUN_ROOT}/table"),
            &table.coords(),
            &[[150, 120, 90, 255]],
            0.001,
        )?;
        for (k, o) in objects.iter().enumerate() {
            rec.points(
                &format!("{RERUN_ROOT}/objects/{k:02}"),
                &o.coords(),
                &[palette(k)],
                0.0012,
            )?;
        }
        if let Some(m) = &mesh {
            rec.mesh(
                &format!("{RERUN_ROOT}/mesh"),
                &m.vertices.coords(),
                &m.triangles,
                [190, 190, 200, 255],
            )?;
        }
    }
    Ok(Reconstruction {
        volume,
        frames_used: vol.frames(),
        frame_stats,
        complete,
        segmentation,
        objects,
        mesh,
        acc,
        timings,
    })
}

/// The world points of every `stride`-th pixel of a frame (rows and columns).
fn stride_points(f: &DepthFrame, stride: usize) -> Vec<Pt3> {
    if stride <= 1 {
        return world_points(f);
    }
    let k = &f.intrinsics;
    let w = k.width as usize;
    let mut out = Vec::new();
    for v in (0..k.height as usize).step_by(stride) {
        for u in (0..w).step_by(stride) {
            let z = f.depth[v * w + u];
            if z > 0.0 && z.is_finite() {
                let pc = crate::camera::deproject::pixel_to_camera(k, u as f32, v as f32, z);
                out.push(f.t_world_cam * pc);
            }
        }
    }
    out
}

fn single_view_acc(
    frames: &[DepthFrame],
    complete: &PointCloud,
    seg: &Segmentation,
    volume: &Aabb,
    cfg: &ReconstructConfig,
) -> Result<AccMatchSummary> {
    let threads = cfg.tsdf.threads;
    let scene_index = CloudIndex::new(&complete.points)?;
    let mut obj_points = Vec::new();
    let mut obj_label = Vec::new();
    for (k, c) in seg.objects.iter().enumerate() {
        for &i in c {
            obj_points.push(complete.points[i]);
            obj_label.push(k);
        }
    }
    let obj_index = CloudIndex::new(&obj_points)?;
    let radii = &cfg.radii;
    let mut out = AccMatchSummary {
        per_object: vec![AccMatch::from_distances(&[], radii); seg.objects.len()],
        ..Default::default()
    };
    out.objects = AccMatch::from_distances(&[], radii);
    out.scene = AccMatch::from_distances(&[], radii);
    for f in frames {
        let view: Vec<Pt3> = stride_points(f, cfg.single_view_stride)
            .into_iter()
            .filter(|p| volume.contains(p))
            .collect();
        let d_scene = scene_index.nearest_distances(&view, threads);
        out.scene.add(&AccMatch::from_distances(&d_scene, radii));
        let above: Vec<Pt3> = view
            .into_iter()
            .filter(|p| seg.plane.distance(p) > cfg.segment.table_margin)
            .collect();
        let near: Vec<Option<(usize, f32)>> = nearest_all(&obj_index, &above, threads);
        let d: Vec<f32> = near
            .iter()
            .map(|n| n.map_or(f32::INFINITY, |n| n.1))
            .collect();
        let frame_acc = AccMatch::from_distances(&d, radii);
        out.objects.add(&frame_acc);
        out.per_frame.push(frame_acc);
        let mut per: Vec<Vec<f32>> = vec![Vec::new(); seg.objects.len()];
        for n in near.iter().flatten() {
            if n.1 <= cfg.assign_radius {
                per[obj_label[n.0]].push(n.1);
            }
        }
        for (acc, d) in out.per_object.iter_mut().zip(&per) {
            acc.add(&AccMatch::from_distances(d, radii));
        }
    }
    Ok(out)
}

/// Nearest neighbours of all queries over `threads`.
fn nearest_all(index: &CloudIndex, q: &[Pt3], threads: usize) -> Vec<Option<(usize, f32)>> {
    let threads = threads.clamp(1, q.len().div_ceil(2048).max(1));
    let per = q.len().div_ceil(threads).max(1);
    std::thread::scope(|s| {
        let hs: Vec<_> = q
            .chunks(per)
            .map(|c| s.spawn(move || c.iter().map(|p| index.nearest(p)).collect::<Vec<_>>()))
            .collect();
        hs.into_iter()
            .flat_map(|h| h.join().expect("nearest-neighbour thread panicked"))
            .collect()
    })
}
