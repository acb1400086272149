//! TSDF fusion (the paper's "improved TSDF" step after eq. 2): a dense voxel volume over the
//! workspace holding a truncated signed distance and a weight per voxel, updated frame by frame
//! with the projective distance `depth(u, v) − z_cam` and a weighted running average.
//!
//! Storage is dense but block-major: the volume is cut into 8³-voxel blocks, each a contiguous
//! run of 512 voxels. A frame first marks the blocks within the truncation distance of one of
//! its depth points (so only voxels inside the camera frustum and near an observed surface are
//! touched), then the marked blocks are updated in parallel, each thread owning whole blocks.
//! Free space farther than the truncation distance in front of a surface is left alone, as in
//! Open3D's VoxelBlockGrid.
//!
//! The surface is the zero level set: [`TsdfVolume::extract_points`] interpolates the zero
//! crossings along voxel edges (normals from the TSDF gradient); [`TsdfVolume::extract_mesh`]
//! triangulates it (surface nets).

use super::cloud::{Aabb, PointCloud};
use crate::camera::DepthFrame;
use crate::error::{Error, Result};
use crate::math::{Pt3, Vec3};
use serde::{Deserialize, Serialize};

/// Voxels per block edge.
pub const BLOCK: usize = 8;
/// Voxels per block.
const BLOCK_VOXELS: usize = BLOCK * BLOCK * BLOCK;
/// The 12 edges of a cell as pairs of corner numbers (corner n = x bit 0, y bit 1, z bit 2).
const CELL_EDGES: [(usize, usize); 12] = [
    (0, 1),
    (2, 3),
    (4, 5),
    (6, 7),
    (0, 2),
    (1, 3),
    (4, 6),
    (5, 7),
    (0, 4),
    (1, 5),
    (2, 6),
    (3, 7),
];
/// The most voxels a volume may have (8 bytes each: 4 GiB).
const MAX_VOXELS: usize = 1 << 29;

/// Settings of a TSDF volume (TOML/JSON).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TsdfConfig {
    /// Minimum corner of the volume in the world frame (m).
    pub origin: [f32; 3],
    /// Extent along x, y, z (m); rounded up to whole 8-voxel blocks.
    pub size: [f32; 3],
    /// Voxel edge length (m).
    pub voxel: f32,
    /// Truncation distance in voxels (the paper's setting: 4–5).
    pub trunc_voxels: f32,
    /// Depth returns nearer than this (m) are ignored.
    pub depth_min: f32,
    /// Depth returns farther than this (m) are ignored.
    pub depth_max: f32,
    /// Voxels at most this many voxels behind an observed surface are updated (at most
    /// `trunc_voxels`); smaller values keep occluded space beside edges from growing the
    /// object.
    pub behind_voxels: f32,
    /// Weight each observation by the cosine between the pixel's ray and the surface normal
    /// estimated from the depth image (grazing, unreliable returns count less).
    pub angle_weighting: bool,
    /// Cap of the per-voxel weight.
    pub max_weight: f32,
    /// Threads for integration and extraction.
    pub threads: usize,
}

impl Default for TsdfConfig {
    /// The simulated cell's workspace: 0.4 × 0.4 × 0.2 m around (0.5, 0) on the table top
    /// (z = 0), 2 mm voxels, truncation 4 voxels in front and 2 behind a surface, angle
    /// weighting, depth 5 cm to 1 m, 2 threads.
    fn default() -> Self {
        TsdfConfig {
            origin: [0.3, -0.2, -0.03],
            size: [0.4, 0.4, 0.2],
            voxel: 0.002,
            trunc_voxels: 4.0,
            depth_min: 0.05,
            depth_max: 1.0,
            behind_voxels: 2.0,
            angle_weighting: true,
            max_weight: 1000.0,
            threads: 2,
        }
    }
}

impl TsdfConfig {
    /// Truncation distance in metres.
    pub fn trunc(&self) -> f32 {
        self.voxel * self.trunc_voxels
    }

    /// Voxels along x, y, z (whole blocks).
    pub fn dims(&self) -> [usize; 3] {
        self.size
            .map(|s| ((s / self.voxel).ceil().max(1.0) as usize).div_ceil(BLOCK) * BLOCK)
    }

    /// Checks the values are usable; the message names the field.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let finite = self.origin.iter().chain(&self.size).all(|v| v.is_finite());
        if !finite {
            return Err("origin and size must be finite".into());
        }
        if !(self.voxel.is_finite() && self.voxel > 0.0) {
            return Err(format!("voxel = {} must be a positive length", self.voxel));
        }
        if let Some(s) = self.size.iter().find(|s| **s <= 0.0) {
            return Err(format!(
                "size {:?} has a non-positive extent {s}",
                self.size
            ));
        }
        if !(self.trunc_voxels.is_finite() && self.trunc_voxels >= 1.0) {
            return Err(format!(
                "trunc_voxels = {} must be at least 1",
                self.trunc_voxels
            ));
        }
        if !(self.depth_min >= 0.0 && self.depth_max > self.depth_min) {
            return Err(format!(
                "depth range [{}, {}] is empty",
                self.depth_min, self.depth_max
            ));
        }
        if !(self.behind_voxels > 0.0 && self.behind_voxels <= self.trunc_voxels) {
            return Err(format!(
                "behind_voxels = {} must be in (0, trunc_voxels = {}]",
                self.behind_voxels, self.trunc_voxels
            ));
        }
        if self.max_weight.is_nan() || self.max_weight < 1.0 {
            return Err(format!(
                "max_weight = {} must be at least 1",
                self.max_weight
            ));
        }
        if self.threads == 0 {
            return Err("threads must be at least 1".into());
        }
        let sizes = self.size.map(|s| (s / self.voxel).ceil());
        let n = sizes.iter().product::<f32>();
        if n > MAX_VOXELS as f32 {
            return Err(format!(
                "{:.0}×{:.0}×{:.0} voxels ({:.1} GiB) is too large; use a coarser voxel or a smaller size",
                sizes[0],
                sizes[1],
                sizes[2],
                n * 8.0 / (1u64 << 30) as f32
            ));
        }
        Ok(())
    }
}

/// One voxel: truncated signed distance in units of the truncation distance (−1 … 1, positive
/// in front of the surface) and the weight of the observations averaged into it (0 = unseen).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Voxel {
    /// Normalised truncated signed distance.
    pub tsdf: f32,
    /// Accumulated weight; 0 means never observed.
    pub weight: f32,
}

/// Stored per voxel: the weighted sum of the normalised distances and the total weight (no
/// division while integrating; [`TsdfVolume::voxel`] and extraction divide).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
struct Acc {
    sum: f32,
    weight: f32,
}

impl Acc {
    #[inline]
    fn voxel(self) -> Voxel {
        Voxel {
            tsdf: if self.weight > 0.0 {
                self.sum / self.weight
            } else {
                1.0
            },
            weight: self.weight,
        }
    }
}

/// What one [`TsdfVolume::integrate`] call did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct IntegrateStats {
    /// Pixels whose depth point lies within the volume (grown by the truncation distance).
    pub pixels_in_volume: usize,
    /// Blocks marked and updated.
    pub blocks: usize,
    /// Voxels whose value changed.
    pub voxels_updated: usize,
}

/// A dense TSDF volume over an axis-aligned box of the world frame.
#[derive(Clone)]
pub struct TsdfVolume {
    config: TsdfConfig,
    dims: [usize; 3],
    nblocks: [usize; 3],
    voxels: Vec<Acc>,
    marks: Vec<bool>,
    obs: Vec<[f32; 2]>,
    frames: usize,
}

impl std::fmt::Debug for TsdfVolume {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TsdfVolume")
            .field("dims", &self.dims)
            .field("voxel", &self.config.voxel)
            .field("frames", &self.frames)
            .finish()
    }
}

/// The camera-from-world transform as a plain 3×3 (row-major) and translation.
#[derive(Clone, Copy)]
struct Projection {
    r: [[f32; 3]; 3],
    t: [f32; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: usize,
    height: usize,
}

impl TsdfVolume {
    /// An empty (unobserved) volume; the error names the bad setting.
    pub fn new(config: TsdfConfig) -> Result<Self> {
        config
            .validate()
            .map_err(|m| Error::invalid("TSDF volume", m))?;
        let dims = config.dims();
        let nblocks = dims.map(|d| d / BLOCK);
        let n = dims.iter().product::<usize>();
        Ok(TsdfVolume {
            config,
            dims,
            nblocks,
            voxels: vec![Acc::default(); n],
            marks: vec![false; n / BLOCK_VOXELS],
            obs: Vec::new(),
            frames: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &TsdfConfig {
        &self.config
    }

    /// Sets the number of threads for integration and extraction (at least 1).
    pub fn set_threads(&mut self, threads: usize) {
        self.config.threads = threads.max(1);
    }

    /// Voxels along x, y, z.
    pub fn dims(&self) -> [usize; 3] {
        self.dims
    }

    /// Voxel edge length (m).
    pub fn voxel_size(&self) -> f32 {
        self.config.voxel
    }

    /// Frames integrated so far (frames with no depth in the volume not counted).
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// The box the volume covers (world frame).
    pub fn bounds(&self) -> Aabb {
        let o = Pt3::from(self.config.origin);
        Aabb {
            min: o,
            max: o + Vec3::new(
                self.dims[0] as f32,
                self.dims[1] as f32,
                self.dims[2] as f32,
            ) * self.config.voxel,
        }
    }

    /// Centre of voxel (i, j, k) in the world frame.
    pub fn voxel_center(&self, i: usize, j: usize, k: usize) -> Pt3 {
        let v = self.config.voxel;
        Pt3::new(
            self.config.origin[0] + (i as f32 + 0.5) * v,
            self.config.origin[1] + (j as f32 + 0.5) * v,
            self.config.origin[2] + (k as f32 + 0.5) * v,
        )
    }

    #[inline]
    fn index(&self, i: usize, j: usize, k: usize) -> usize {
        let b = (i / BLOCK) + self.nblocks[0] * ((j / BLOCK) + self.nblocks[1] * (k / BLOCK));
        b * BLOCK_VOXELS + (i % BLOCK) + BLOCK * ((j % BLOCK) + BLOCK * (k % BLOCK))
    }

    /// The voxel at (i, j, k); panics outside [`TsdfVolume::dims`].
    pub fn voxel(&self, i: usize, j: usize, k: usize) -> Voxel {
        assert!(i < self.dims[0] && j < self.dims[1] && k < self.dims[2]);
        self.voxels[self.index(i, j, k)].voxel()
    }

    /// Number of voxels observed at least once.
    pub fn observed_voxels(&self) -> usize {
        self.voxels.iter().filter(|v| v.weight > 0.0).count()
    }

    /// Fuses one depth frame taken from `frame.t_world_cam` (eq. 1–2).
    pub fn integrate(&mut self, frame: &DepthFrame) -> Result<IntegrateStats> {
        let k = &frame.intrinsics;
        k.validate().map_err(|m| Error::invalid("depth frame", m))?;
        if frame.depth.len() != k.pixels() {
            return Err(Error::invalid(
                "depth frame",
                format!(
                    "{} depth values for a {}×{} image",
                    frame.depth.len(),
                    k.width,
                    k.height
                ),
            ));
        }
        let cam = frame.t_world_cam.inverse();
        let rm = cam.rotation.to_rotation_matrix();
        let m = rm.matrix();
        let proj = Projection {
            r: [0, 1, 2].map(|r| [m[(r, 0)], m[(r, 1)], m[(r, 2)]]),
            t: [cam.translation.x, cam.translation.y, cam.translation.z],
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width: k.width as usize,
            height: k.height as usize,
        };
        if proj
            .r
            .iter()
            .flatten()
            .chain(&proj.t)
            .any(|v| !v.is_finite())
        {
            return Err(Error::invalid("depth frame", "camera pose is not finite"));
        }
        let pixels = self.mark_blocks(frame);
        let mut stats = IntegrateStats {
            pixels_in_volume: pixels,
            ..Default::default()
        };
        if pixels == 0 {
            return Ok(stats);
        }
        let marks = std::mem::take(&mut self.marks);
        let obs = std::mem::take(&mut self.obs);
        let mut work: Vec<(usize, &mut [Acc])> = self
            .voxels
            .chunks_mut(BLOCK_VOXELS)
            .enumerate()
            .filter(|(b, _)| marks[*b])
            .collect();
        stats.blocks = work.len();
        let ctx = BlockCtx {
            cfg: &self.config,
            nblocks: self.nblocks,
            proj,
            obs: &obs,
        };
        let threads = self.config.threads.min(work.len()).max(1);
        stats.voxels_updated = if threads == 1 {
            work.iter_mut().map(|(b, v)| ctx.update(*b, v)).sum()
        } else {
            let per = work.len().div_ceil(threads);
            std::thread::scope(|s| {
                let handles: Vec<_> = work
                    .chunks_mut(per)
                    .map(|chunk| {
                        let ctx = &ctx;
                        s.spawn(move || {
                            chunk
                                .iter_mut()
                                .map(|(b, v)| ctx.update(*b, v))
                                .sum::<usize>()
                        })
                    })
                    .collect();
                handles
                    .into_iter()
                    .map(|h| h.join().expect("TSDF integration thread panicked"))
                    .sum::<usize>()
            })
        };
        drop(work);
        self.obs = obs;
        self.marks = marks;
        self.marks.iter_mut().for_each(|m| *m = false);
        self.frames += 1;
        Ok(stats)
    }

    /// Computes the per-pixel (depth, weight) pairs into `self.obs` and marks the blocks that
    /// the depth points' truncation bands reach (see [`TsdfVolume::observe_rows`]); rows are
    /// split over the threads. Returns the number of depth points whose band meets the volume.
    fn mark_blocks(&mut self, frame: &DepthFrame) -> usize {
        let k = frame.intrinsics;
        let (w, h) = (k.width as usize, k.height as usize);
        self.obs.clear();
        self.obs.resize(w * h, [0.0; 2]);
        let threads = self.config.threads.clamp(1, h);
        // Even bands, so the 2×2 tiles of the marking never straddle two threads.
        let rows = h.div_ceil(threads).next_multiple_of(2);
        let nmarks = self.marks.len();
        let mut obs = std::mem::take(&mut self.obs);
        let this = &*self;
        let results: Vec<(usize, Vec<bool>)> = std::thread::scope(|s| {
            let hs: Vec<_> = obs
                .chunks_mut(rows * w)
                .enumerate()
                .map(|(t, out)| {
                    s.spawn(move || {
                        let mut marks = vec![false; nmarks];
                        let v0 = t * rows;
                        let n = this.observe_rows(frame, v0, out, &mut marks);
                        (n, marks)
                    })
                })
                .collect();
            hs.into_iter()
                .map(|h| h.join().expect("TSDF marking thread panicked"))
                .collect()
        });
        self.obs = obs;
        let mut pixels = 0;
        for (n, m) in results {
            pixels += n;
            for (a, b) in self.marks.iter_mut().zip(m) {
                *a |= b;
            }
        }
        pixels
    }

    /// For rows `v0 ..` (as many as `obs` holds), in 2×2 tiles: writes each pixel's depth and
    /// observation weight to `obs` (weight 0 where the depth is missing or out of range; else 1
    /// or, with `angle_weighting`, the incidence cosine of the tile's plane, at least 0.05, and
    /// 0.05 for tiles with a missing pixel or a depth jump), and marks the blocks that the
    /// tile's truncation band reaches: from its nearest depth minus `trunc` to its farthest plus
    /// `behind` along its central ray, grown by 1.5 pixels and half a voxel. Returns the number
    /// of pixels whose band meets the volume.
    fn observe_rows(
        &self,
        frame: &DepthFrame,
        v0: usize,
        obs: &mut [[f32; 2]],
        marks: &mut [bool],
    ) -> usize {
        // Tiles whose depths differ by more than this (relative) are not one plane.
        const JUMP: f32 = 0.05;
        const FLOOR: f32 = 0.05;
        let k = &frame.intrinsics;
        let cfg = &self.config;
        let (dmin, dmax) = (cfg.depth_min, cfg.depth_max);
        let w = k.width as usize;
        let rows = obs.len() / w;
        let depth = &frame.depth[v0 * w..(v0 + rows) * w];
        let ibs = 1.0 / (cfg.voxel * BLOCK as f32);
        let (near, far) = (cfg.trunc(), cfg.behind_voxels * cfg.voxel);
        let rot = frame.t_world_cam.rotation.to_rotation_matrix();
        let m = rot.matrix();
        // Camera axes and position in block units relative to the volume's origin.
        let (c0, c1, c2): (Vec3, Vec3, Vec3) = (
            m.column(0) * (ibs / k.fx),
            m.column(1) * (ibs / k.fy),
            m.column(2) * ibs,
        );
        let t_b = (frame.t_world_cam.translation.vector - Vec3::from(cfg.origin)) * ibs;
        let nb = self.nblocks.map(|n| n as f32);
        // One pixel at unit depth, in block units.
        let pad_px = ibs / k.fx.min(k.fy);
        let pad_vox = 0.5 * cfg.voxel * ibs;
        let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
        let mut pixels = 0;
        let mut last = (u64::MAX, u64::MAX);
        // Marks the blocks of the band from depth z0 to z1 along `dir` (block units per metre
        // of camera z), grown by `px` pixels at the far end and half a voxel; false when the
        // band misses the volume.
        let nbx = self.nblocks;
        let mark = |dir: Vec3,
                    z0: f32,
                    z1: f32,
                    px: f32,
                    last: &mut (u64, u64),
                    marks: &mut [bool]|
         -> bool {
            let (pn, pf) = (dir * z0 + t_b, dir * z1 + t_b);
            let pad = pad_vox + px * z1;
            let mut lo = [0u16; 3];
            let mut hi = [0u16; 3];
            for d in 0..3 {
                let (x0, x1) = if pn[d] < pf[d] {
                    (pn[d], pf[d])
                } else {
                    (pf[d], pn[d])
                };
                let (x0, x1) = (x0 - pad, x1 + pad);
                if x1 < 0.0 || x0 >= nb[d] {
                    return false;
                }
                lo[d] = x0.max(0.0) as u16;
                hi[d] = (x1 as u16).min(nb[d] as u16 - 1);
            }
            let key = |c: [u16; 3]| (c[0] as u64) | (c[1] as u64) << 16 | (c[2] as u64) << 32;
            let now = (key(lo), key(hi));
            if now != *last {
                *last = now;
                for bz in lo[2] as usize..=hi[2] as usize {
                    for by in lo[1] as usize..=hi[1] as usize {
                        let base = nbx[0] * (by + nbx[1] * bz);
                        marks[base + lo[0] as usize..=base + hi[0] as usize].fill(true);
                    }
                }
            }
            true
        };
        for tv in (0..rows).step_by(2) {
            let r1 = (tv + 1).min(rows - 1);
            let vc = (v0 + tv) as f32 + if r1 > tv { 0.5 } else { 0.0 };
            let row = c2 + c1 * (vc - k.cy);
            let b = (vc - k.cy) * ify;
            for tu in (0..w).step_by(2) {
                let u1 = (tu + 1).min(w - 1);
                let idx = [tv * w + tu, tv * w + u1, r1 * w + tu, r1 * w + u1];
                let z = idx.map(|i| depth[i]);
                let ok = z.map(|z| z >= dmin && z <= dmax);
                let n = ok.iter().filter(|&&o| o).count();
                if n == 0 {
                    continue;
                }
                let (mut zmin, mut zmax) = (f32::INFINITY, 0f32);
                for c in 0..4 {
                    if ok[c] {
                        zmin = zmin.min(z[c]);
                        zmax = zmax.max(z[c]);
                    }
                }
                let uc = tu as f32 + if u1 > tu { 0.5 } else { 0.0 };
                let wt = if !cfg.angle_weighting {
                    1.0
                } else if n == 4 && zmax - zmin < JUMP * zmin && u1 > tu && r1 > tv {
                    // With P = z·(a, b, 1) and gu = fx·∂z/∂u, gv = fy·∂z/∂v, the normal is
                    // ∝ (−gu, −gv, a·gu + b·gv + z) and its dot with (a, b, 1) is z.
                    let gu = 0.5 * (z[1] + z[3] - z[0] - z[2]) * k.fx;
                    let gv = 0.5 * (z[2] + z[3] - z[0] - z[1]) * k.fy;
                    let zc = 0.25 * (z[0] + z[1] + z[2] + z[3]);
                    let a = (uc - k.cx) * ifx;
                    let nz = a * gu + b * gv + zc;
                    let l2 = (gu * gu + gv * gv + nz * nz) * (a * a + b * b + 1.0);
                    (zc * rsqrt(l2)).clamp(FLOOR, 1.0)
                } else {
                    FLOOR
                };
                for c in 0..4 {
                    if ok[c] {
                        obs[idx[c]] = [z[c], wt];
                    }
                }
                // One band for the tile, or one per pixel across a depth jump (a band from
                // the nearest to the farthest surface would mark everything between).
                if zmax - zmin <= near {
                    let dir = row + c0 * (uc - k.cx);
                    if mark(dir, zmin - near, zmax + far, pad_px * 1.5, &mut last, marks) {
                        pixels += n;
                    }
                } else {
                    for c in 0..4 {
                        if ok[c] && (c & 1 == 0 || u1 > tu) && (c < 2 || r1 > tv) {
                            let (u, r) = (tu + (c & 1), tv + (c >> 1));
                            let dir = c2 + c1 * ((v0 + r) as f32 - k.cy) + c0 * (u as f32 - k.cx);
                            if mark(
                                dir,
                                z[c] - near,
                                z[c] + far,
                                pad_px * 0.75,
                                &mut last,
                                marks,
                            ) {
                                pixels += 1;
                            }
                        }
                    }
                }
            }
        }
        pixels
    }

    /// The zero crossings of the TSDF along voxel edges as points, with outward normals from
    /// the TSDF gradient; only voxels with weight ≥ `min_weight` take part. Points are in block
    /// order, so the same volume always gives the same cloud.
    pub fn extract_points(&self, min_weight: f32) -> PointCloud {
        let min_w = min_weight.max(f32::MIN_POSITIVE);
        let vox = &self.voxels[..];
        let nb = self.voxels.len() / BLOCK_VOXELS;
        let threads = self.config.threads.clamp(1, nb.max(1));
        let per = nb.div_ceil(threads);
        let parts: Vec<PointCloud> = std::thread::scope(|s| {
            let handles: Vec<_> = (0..threads)
                .map(|t| {
                    let range = (t * per)..((t + 1) * per).min(nb);
                    s.spawn(move || self.extract_blocks(vox, range, min_w))
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().expect("extraction thread panicked"))
                .collect()
        });
        let mut out = PointCloud::default();
        for p in parts {
            out.points.extend(p.points);
            out.normals.extend(p.normals);
        }
        out
    }

    fn block_origin(&self, b: usize) -> [usize; 3] {
        let bx = b % self.nblocks[0];
        let by = (b / self.nblocks[0]) % self.nblocks[1];
        let bz = b / (self.nblocks[0] * self.nblocks[1]);
        [bx * BLOCK, by * BLOCK, bz * BLOCK]
    }

    fn extract_blocks(
        &self,
        voxels: &[Acc],
        blocks: std::ops::Range<usize>,
        min_w: f32,
    ) -> PointCloud {
        let mut out = PointCloud::default();
        let vs = self.config.voxel;
        for b in blocks {
            let slice = &voxels[b * BLOCK_VOXELS..(b + 1) * BLOCK_VOXELS];
            if slice.iter().all(|v| v.weight < min_w) {
                continue;
            }
            let [i0, j0, k0] = self.block_origin(b);
            for (l, vox) in slice.iter().enumerate() {
                if vox.weight < min_w {
                    continue;
                }
                let c = [
                    i0 + l % BLOCK,
                    j0 + (l / BLOCK) % BLOCK,
                    k0 + l / (BLOCK * BLOCK),
                ];
                for axis in 0..3 {
                    let mut n = c;
                    n[axis] += 1;
                    if n[axis] >= self.dims[axis] {
                        continue;
                    }
                    let other = voxels[self.index(n[0], n[1], n[2])];
                    // The sums carry the signs; divide only at a crossing.
                    if other.weight < min_w || (vox.sum < 0.0) == (other.sum < 0.0) {
                        continue;
                    }
                    let (fa, fb) = (vox.voxel().tsdf, other.voxel().tsdf);
                    let t = fa / (fa - fb);
                    let mut p = self.voxel_center(c[0], c[1], c[2]);
                    p[axis] += t * vs;
                    let ga = self.gradient(voxels, c, min_w);
                    let gb = self.gradient(voxels, n, min_w);
                    let g = ga * (1.0 - t) + gb * t;
                    let normal = g.try_normalize(1e-12).unwrap_or_else(|| {
                        let mut e = Vec3::zeros();
                        e[axis] = if fa >= 0.0 { -1.0 } else { 1.0 };
                        e
                    });
                    out.points.push(p);
                    out.normals.push(normal);
                }
            }
        }
        out
    }

    /// The zero level set as a triangle mesh (surface nets: one vertex per cell of 2×2×2
    /// voxels whose corners change sign, at the mean of its edge crossings; one quad per voxel
    /// edge that changes sign). Only voxels with weight ≥ `min_weight` take part; triangles
    /// are counter-clockwise seen from outside, normals from the TSDF gradient.
    pub fn extract_mesh(&self, min_weight: f32) -> super::ply::Mesh {
        let min_w = min_weight.max(f32::MIN_POSITIVE);
        let voxels = &self.voxels;
        let [nx, ny, nz] = self.dims;
        let lin = |i: usize, j: usize, k: usize| i + nx * (j + ny * k);
        let mut vert_of = vec![u32::MAX; nx * ny * nz];
        let mut mesh = super::ply::Mesh::default();
        let vs = self.config.voxel;
        // Vertices: cells (i, j, k) with corners (i..=i+1, j..=j+1, k..=k+1).
        for k in 0..nz.saturating_sub(1) {
            for j in 0..ny.saturating_sub(1) {
                for i in 0..nx.saturating_sub(1) {
                    let mut c = [0f32; 8];
                    let mut ok = true;
                    let (mut neg, mut pos) = (false, false);
                    for (n, val) in c.iter_mut().enumerate() {
                        let v = voxels[self.index(i + (n & 1), j + ((n >> 1) & 1), k + (n >> 2))];
                        if v.weight < min_w {
                            ok = false;
                            break;
                        }
                        *val = v.sum;
                        if v.sum < 0.0 {
                            neg = true;
                        } else {
                            pos = true;
                        }
                    }
                    if !(ok && neg && pos) {
                        continue;
                    }
                    for (n, val) in c.iter_mut().enumerate() {
                        let v = voxels[self.index(i + (n & 1), j + ((n >> 1) & 1), k + (n >> 2))];
                        *val = v.voxel().tsdf;
                    }
                    let mut sum = Vec3::zeros();
                    let mut count = 0;
                    for (a, b) in CELL_EDGES {
                        let (fa, fb) = (c[a], c[b]);
                        if (fa < 0.0) != (fb < 0.0) {
                            let t = fa / (fa - fb);
                            let pa =
                                Vec3::new((a & 1) as f32, ((a >> 1) & 1) as f32, (a >> 2) as f32);
                            let pb =
                                Vec3::new((b & 1) as f32, ((b >> 1) & 1) as f32, (b >> 2) as f32);
                            sum += pa + (pb - pa) * t;
                            count += 1;
                        }
                    }
                    let local = sum / count as f32;
                    let g = Vec3::new(
                        (c[1] - c[0]) + (c[3] - c[2]) + (c[5] - c[4]) + (c[7] - c[6]),
                        (c[2] - c[0]) + (c[3] - c[1]) + (c[6] - c[4]) + (c[7] - c[5]),
                        (c[4] - c[0]) + (c[5] - c[1]) + (c[6] - c[2]) + (c[7] - c[3]),
                    );
                    let p = self.voxel_center(i, j, k) + local * vs;
                    vert_of[lin(i, j, k)] = mesh.vertices.points.len() as u32;
                    mesh.vertices.points.push(p);
                    mesh.vertices
                        .normals
                        .push(g.try_normalize(1e-12).unwrap_or(Vec3::z()));
                }
            }
        }
        // Faces: every voxel edge with a sign change joins the four cells around it.
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let v0 = voxels[self.index(i, j, k)];
                    if v0.weight < min_w {
                        continue;
                    }
                    let c = [i, j, k];
                    for a in 0..3 {
                        let (b, d) = ((a + 1) % 3, (a + 2) % 3);
                        if c[a] + 1 >= self.dims[a] || c[b] == 0 || c[d] == 0 {
                            continue;
                        }
                        let mut n = c;
                        n[a] += 1;
                        let v1 = voxels[self.index(n[0], n[1], n[2])];
                        if v1.weight < min_w || (v0.sum < 0.0) == (v1.sum < 0.0) {
                            continue;
                        }
                        let mut quad = [0u32; 4];
                        let mut ok = true;
                        for (q, (ob, od)) in [(1, 1), (0, 1), (0, 0), (1, 0)].iter().enumerate() {
                            let mut cell = c;
                            cell[b] -= ob;
                            cell[d] -= od;
                            let vi = vert_of[lin(cell[0], cell[1], cell[2])];
                            if vi == u32::MAX {
                                ok = false;
                                break;
                            }
                            quad[q] = vi;
                        }
                        if !ok {
                            continue;
                        }
                        // Counter-clockwise about +axis; flip when outside is towards −axis.
                        if v0.sum >= 0.0 {
                            quad.reverse();
                        }
                        mesh.triangles.push([quad[0], quad[1], quad[2]]);
                        mesh.triangles.push([quad[0], quad[2], quad[3]]);
                    }
                }
            }
        }
        mesh
    }

    /// TSDF gradient at a voxel by central differences (one-sided where a neighbour is unseen).
    fn gradient(&self, voxels: &[Acc], c: [usize; 3], min_w: f32) -> Vec3 {
        let here = voxels[self.index(c[0], c[1], c[2])].voxel().tsdf;
        let mut g = Vec3::zeros();
        for axis in 0..3 {
            let at = |delta: isize| -> Option<f32> {
                let mut n = c;
                let x = n[axis] as isize + delta;
                if x < 0 || x as usize >= self.dims[axis] {
                    return None;
                }
                n[axis] = x as usize;
                let v = voxels[self.index(n[0], n[1], n[2])];
                (v.weight >= min_w).then(|| v.voxel().tsdf)
            };
            g[axis] = match (at(1), at(-1)) {
                (Some(f), Some(b)) => 0.5 * (f - b),
                (Some(f), None) => f - here,
                (None, Some(b)) => here - b,
                (None, None) => 0.0,
            };
        }
        g
    }

    /// Trilinear interpolation of the TSDF (in metres) at a world point; `None` outside the
    /// volume or where a corner voxel is unseen.
    pub fn sample(&self, p: &Pt3) -> Option<f32> {
        let vs = self.config.voxel;
        let f = [0, 1, 2].map(|d| (p[d] - self.config.origin[d]) / vs - 0.5);
        let mut base = [0usize; 3];
        let mut frac = [0f32; 3];
        for d in 0..3 {
            if !(f[d] >= 0.0 && f[d] < (self.dims[d] - 1) as f32) {
                return None;
            }
            base[d] = f[d].floor() as usize;
            frac[d] = f[d] - base[d] as f32;
        }
        let mut acc = 0.0;
        for corner in 0..8usize {
            let o = [corner & 1, (corner >> 1) & 1, (corner >> 2) & 1];
            let v = self.voxels[self.index(base[0] + o[0], base[1] + o[1], base[2] + o[2])].voxel();
            if v.weight <= 0.0 {
                return None;
            }
            let w = (0..3)
                .map(|d| if o[d] == 1 { frac[d] } else { 1.0 - frac[d] })
                .product::<f32>();
            acc += w * v.tsdf;
        }
        Some(acc * self.config.trunc())
    }
}

/// 1/√x to about 0.2 % (the bit trick and one Newton step): plenty for a weight.
#[inline]
fn rsqrt(x: f32) -> f32 {
    let y = f32::from_bits(0x5f37_5a86 - (x.to_bits() >> 1));
    y * (1.5 - 0.5 * x * y * y)
}

/// What a thread needs to update blocks.
struct BlockCtx<'a> {
    cfg: &'a TsdfConfig,
    nblocks: [usize; 3],
    proj: Projection,
    obs: &'a [[f32; 2]],
}

impl BlockCtx<'_> {
    /// Updates the 512 voxels of block `b`; returns how many changed.
    #[inline(never)]
    fn update(&self, b: usize, vox: &mut [Acc]) -> usize {
        let cfg = self.cfg;
        let p = &self.proj;
        let vs = cfg.voxel;
        let bx = b % self.nblocks[0];
        let by = (b / self.nblocks[0]) % self.nblocks[1];
        let bz = b / (self.nblocks[0] * self.nblocks[1]);
        let base = [
            cfg.origin[0] + ((bx * BLOCK) as f32 + 0.5) * vs,
            cfg.origin[1] + ((by * BLOCK) as f32 + 0.5) * vs,
            cfg.origin[2] + ((bz * BLOCK) as f32 + 0.5) * vs,
        ];
        let r = &p.r;
        let cam = |q: [f32; 3]| -> [f32; 3] {
            [0, 1, 2].map(|row| r[row][0] * q[0] + r[row][1] * q[1] + r[row][2] * q[2] + p.t[row])
        };
        let c0 = cam(base);
        let step = |axis: usize| -> [f32; 3] { [0, 1, 2].map(|row| r[row][axis] * vs) };
        let (dx, dy, dz) = (step(0), step(1), step(2));
        let trunc = cfg.trunc();
        let behind = cfg.behind_voxels * vs;
        let inv_trunc = 1.0 / trunc;
        let max_weight = cfg.max_weight;
        let dmin = cfg.depth_min;
        let (wmax, hmax) = (p.width as f32 - 0.5, p.height as f32 - 0.5);
        let mut updated = 0;
        for lk in 0..BLOCK {
            for lj in 0..BLOCK {
                let (fj, fk) = (lj as f32, lk as f32);
                let mut q = [
                    c0[0] + dy[0] * fj + dz[0] * fk,
                    c0[1] + dy[1] * fj + dz[1] * fk,
                    c0[2] + dy[2] * fj + dz[2] * fk,
                ];
                let row = &mut vox[BLOCK * (lj + BLOCK * lk)..][..BLOCK];
                for v in row.iter_mut() {
                    let z = q[2];
                    if z > dmin {
                        let iz = 1.0 / z;
                        let uf = p.fx * q[0] * iz + p.cx;
                        let vf = p.fy * q[1] * iz + p.cy;
                        if uf >= -0.5 && uf < wmax && vf >= -0.5 && vf < hmax {
                            // In range (checked above), so the i32 casts are exact floors.
                            let pix =
                                (vf + 0.5) as i32 as usize * p.width + (uf + 0.5) as i32 as usize;
                            let [d, wo] = self.obs[pix];
                            let sdf = d - z;
                            if wo > 0.0 && sdf >= -behind {
                                let t = (sdf * inv_trunc).min(1.0);
                                v.sum += t * wo;
                                v.weight += wo;
                                if v.weight > max_weight {
                                    v.sum *= max_weight / v.weight;
                                    v.weight = max_weight;
                                }
                                updated += 1;
                            }
                        }
                    }
                    q[0] += dx[0];
                    q[1] += dx[1];
                    q[2] += dx[2];
                }
            }
        }
        updated
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;

    /// A camera at `eye` looking straight down at a flat floor at z = 0.
    fn floor_frame(eye: Vec3) -> DepthFrame {
        let k = Intrinsics {
            width: 80,
            height: 60,
            fx: 70.0,
            fy: 70.0,
            cx: 39.5,
            cy: 29.5,
        };
        let t = crate::recon::views::look_at(&eye, &Vec3::new(eye.x + 1e-3, eye.y, 0.0));
        let depth = (0..k.pixels())
            .map(|i| {
                let (u, v) = ((i % 80) as f32, (i / 80) as f32);
                let ray = t.rotation * Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
                -eye.z / ray.z // camera z where the ray meets z = 0
            })
            .collect();
        DepthFrame {
            intrinsics: k,
            depth,
            t_world_cam: t,
            timestamp: 0.0,
            joints: vec![],
        }
    }

    fn small() -> TsdfConfig {
        TsdfConfig {
            origin: [-0.05, -0.05, -0.03],
            size: [0.1, 0.1, 0.06],
            voxel: 0.004,
            ..Default::default()
        }
    }

    #[test]
    fn config_rounds_to_blocks_and_validates() {
        let c = TsdfConfig::default();
        assert_eq!(c.dims(), [200, 200, 104]);
        assert!(c.validate().is_ok());
        let bad = TsdfConfig {
            voxel: 0.0,
            ..Default::default()
        };
        assert!(bad.validate().unwrap_err().contains("voxel"));
        let huge = TsdfConfig {
            voxel: 1e-5,
            ..Default::default()
        };
        assert!(huge.validate().unwrap_err().contains("too large"));
        assert!(TsdfVolume::new(huge).is_err());
    }

    #[test]
    fn flat_floor_is_found_at_zero() {
        for threads in [1, 2] {
            let mut vol = TsdfVolume::new(TsdfConfig { threads, ..small() }).unwrap();
            for x in [-0.02f32, 0.0, 0.02] {
                let s = vol
                    .integrate(&floor_frame(Vec3::new(x, 0.01, 0.3)))
                    .unwrap();
                assert!(s.blocks > 0 && s.voxels_updated > 0, "{s:?}");
            }
            assert_eq!(vol.frames(), 3);
            let cloud = vol.extract_points(1.0);
            assert!(cloud.len() > 300, "{} points", cloud.len());
            for (p, n) in cloud.points.iter().zip(&cloud.normals) {
                assert!(p.z.abs() < 2e-4, "point {p} off the floor");
                assert!(n.z > 0.99, "normal {n} should point up");
            }
            let z = vol.sample(&Pt3::new(0.0, 0.0, 0.006)).unwrap();
            assert!((z - 0.006).abs() < 1e-4, "sampled {z}");
        }
    }

    #[test]
    fn threads_give_the_same_volume() {
        let f = floor_frame(Vec3::new(0.01, 0.0, 0.25));
        let run = |threads| {
            let mut v = TsdfVolume::new(TsdfConfig { threads, ..small() }).unwrap();
            v.integrate(&f).unwrap();
            v.extract_points(1.0)
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn frame_outside_the_volume_touches_nothing() {
        let mut vol = TsdfVolume::new(TsdfConfig {
            origin: [1.0, 1.0, 1.0],
            ..small()
        })
        .unwrap();
        let s = vol
            .integrate(&floor_frame(Vec3::new(0.0, 0.0, 0.3)))
            .unwrap();
        assert_eq!(s, IntegrateStats::default());
        assert_eq!(vol.frames(), 0);
        assert_eq!(vol.observed_voxels(), 0);
        assert!(vol.extract_points(1.0).is_empty());
        let mut bad = floor_frame(Vec3::new(0.0, 0.0, 0.3));
        bad.depth.pop();
        assert!(vol.integrate(&bad).is_err());
    }
}
#[cfg(test)]
mod speed_tmp {
    use super::*;
    use crate::camera::Intrinsics;
    #[test]
    #[ignore]
    fn phases() {
        let k = Intrinsics::default();
        let eye = Vec3::new(0.3, 0.1, 0.45);
        let t = crate::recon::views::look_at(&eye, &Vec3::new(0.0, 0.0, 0.0));
        let depth: Vec<f32> = (0..k.pixels())
            .map(|i| {
                let (u, v) = ((i % 640) as f32, (i / 640) as f32);
                let ray = t.rotation * Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
                -eye.z / ray.z
            })
            .collect();
        let frame = DepthFrame {
            intrinsics: k,
            depth,
            t_world_cam: t,
            timestamp: 0.0,
            joints: vec![],
        };
        let mut vol = TsdfVolume::new(TsdfConfig {
            origin: [-0.2, -0.2, -0.05],
            size: [0.4; 3],
            voxel: 0.002,
            threads: 1,
            ..Default::default()
        })
        .unwrap();
        let t0 = std::time::Instant::now();
        for _ in 0..200 {
            vol.integrate(&frame).unwrap();
        }
        eprintln!("{:?} per frame", t0.elapsed() / 200);
    }
}
