//! Ray-cast depth rendering of a set of world-posed parry shapes.
//!
//! Each shape is projected into the image (the 8 corners of its local AABB) to get a pixel
//! rectangle, and only those pixels are cast against it, nearest shapes first, keeping the
//! closest hit per pixel (a z-buffer). Compounds are flattened into their parts; cuboids,
//! balls and cylinders have analytic kernels, triangle meshes in front of the camera are cast
//! triangle by triangle (ray_mesh.rs), other shapes use parry's ray cast (a mesh's BVH).

use super::ray_mesh::MeshRaster;
use super::ray_shapes::Kernel;
use super::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::{Iso3, Vec3};
use rapier3d::geometry::{Collider, ColliderHandle, ColliderSet};
use rapier3d::parry::shape::{SharedShape, TypedShape};

/// The id of pixels without a return.
pub const NO_HIT: u32 = u32::MAX;

/// Rows per work unit when rendering on several threads (interleaved over the threads).
const BAND_ROWS: usize = 8;

/// A rendered frame: depth plus, per pixel, the shape id and the incidence cosine.
#[derive(Clone, Debug)]
pub struct DepthImage {
    /// Intrinsics it was rendered with.
    pub intrinsics: Intrinsics,
    /// Depth in metres along the optical z axis, row-major; 0 = no return or beyond range.
    pub depth: Vec<f32>,
    /// Id of the shape hit per pixel, [`NO_HIT`] where nothing was hit.
    pub id: Vec<u32>,
    /// |cos| of the angle between the surface normal and the ray, 0 where nothing was hit.
    pub cos: Vec<f32>,
}

impl DepthImage {
    /// Index of pixel (u, v) in the row-major buffers.
    pub fn index(&self, u: u32, v: u32) -> usize {
        v as usize * self.intrinsics.width as usize + u as usize
    }

    /// Depth at pixel (u, v) in metres (0 = no return).
    pub fn depth_at(&self, u: u32, v: u32) -> f32 {
        self.depth[self.index(u, v)]
    }

    /// Turns the image into a [`DepthFrame`] taken from `t_world_cam`.
    pub fn into_frame(self, t_world_cam: Iso3, timestamp: f64, joints: Vec<f32>) -> DepthFrame {
        DepthFrame {
            intrinsics: self.intrinsics,
            depth: self.depth,
            t_world_cam,
            timestamp,
            joints,
        }
    }
}

/// One primitive of the scene in world coordinates.
#[derive(Clone)]
struct Entry {
    pose: Iso3,
    shape: SharedShape,
    id: u32,
}

/// A set of world-posed shapes to render depth images of.
#[derive(Clone)]
pub struct RenderScene {
    entries: Vec<Entry>,
    threads: usize,
    /// Analytic kernels on (tests turn them off to compare with parry).
    pub(crate) fast_paths: bool,
}

impl Default for RenderScene {
    fn default() -> Self {
        RenderScene {
            entries: Vec::new(),
            threads: 1,
            fast_paths: true,
        }
    }
}

impl std::fmt::Debug for RenderScene {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RenderScene")
            .field("primitives", &self.entries.len())
            .field("threads", &self.threads)
            .finish()
    }
}

impl RenderScene {
    /// An empty scene rendered on one thread.
    pub fn new() -> Self {
        Self::default()
    }

    /// A scene of `(T_world_shape, shape, id)` triples.
    pub fn from_shapes(shapes: impl IntoIterator<Item = (Iso3, SharedShape, u32)>) -> Result<Self> {
        let mut scene = Self::new();
        for (pose, shape, id) in shapes {
            scene.add(pose, shape, id)?;
        }
        Ok(scene)
    }

    /// The same scene rendered on `threads` threads (rows are interleaved; output identical).
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.set_threads(threads);
        self
    }

    /// Sets the number of render threads (at least 1).
    pub fn set_threads(&mut self, threads: usize) {
        self.threads = threads.max(1);
    }

    /// Number of render threads.
    pub fn threads(&self) -> usize {
        self.threads
    }

    /// Number of primitives after flattening compounds.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// True when nothing has been added.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    /// Removes all shapes.
    pub fn clear(&mut self) {
        self.entries.clear();
    }

    /// Adds `shape` at `t_world_shape` with `id` (reported per pixel; [`NO_HIT`] is reserved).
    /// Compounds are flattened (all parts get `id`); shapes without area (segments,
    /// polylines) and custom shapes are an error.
    /// On error nothing is added.
    pub fn add(&mut self, t_world_shape: Iso3, shape: SharedShape, id: u32) -> Result<()> {
        let mut parts = Vec::new();
        flatten(t_world_shape, shape, id, &mut parts)?;
        self.entries.extend(parts);
        Ok(())
    }

    /// Adds the enabled, non-sensor colliders for which `id_of` gives an id (return `None` for
    /// the arm's links and anything else the camera should not see).
    pub fn add_colliders(
        &mut self,
        colliders: &ColliderSet,
        mut id_of: impl FnMut(ColliderHandle, &Collider) -> Option<u32>,
    ) -> Result<()> {
        for (handle, c) in colliders.iter() {
            if !c.is_enabled() || c.is_sensor() {
                continue;
            }
            if let Some(id) = id_of(handle, c) {
                self.add((*c.position()).into(), c.shared_shape().clone(), id)?;
            }
        }
        Ok(())
    }

    /// Renders a depth image from `t_world_cam` (optical frame); returns beyond `max_range`
    /// (metres along the optical axis) are dropped.
    pub fn render(
        &self,
        intrinsics: &Intrinsics,
        t_world_cam: &Iso3,
        max_range: f32,
    ) -> Result<DepthImage> {
        intrinsics
            .validate()
            .map_err(|m| Error::invalid("intrinsics", m))?;
        if !(max_range.is_finite() && max_range > 0.0) {
            return Err(Error::invalid(
                "max_range",
                format!("{max_range} must be a positive number of metres"),
            ));
        }
        if t_world_cam.to_homogeneous().iter().any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "t_world_cam",
                "pose has a NaN or infinite entry",
            ));
        }
        let prepared = self.prepare(intrinsics, t_world_cam, max_range);
        let (w, n) = (intrinsics.width as usize, intrinsics.pixels());
        let mut depth = vec![max_range; n];
        let mut id = vec![NO_HIT; n];
        let mut cos = vec![0.0f32; n];
        let band = BAND_ROWS * w;
        let threads = self.threads.min(n.div_ceil(band));
        if threads <= 1 {
            render_rows(&prepared, intrinsics, 0, &mut depth, &mut id, &mut cos);
        } else {
            let mut work: Vec<Vec<Band>> = (0..threads).map(|_| Vec::new()).collect();
            let chunks = depth
                .chunks_mut(band)
                .zip(id.chunks_mut(band))
                .zip(cos.chunks_mut(band));
            for (i, ((d, s), c)) in chunks.enumerate() {
                work[i % threads].push((i * BAND_ROWS, d, s, c));
            }
            let prepared = &prepared;
            std::thread::scope(|scope| {
                let mut work = work.into_iter();
                let mine = work.next().unwrap_or_default();
                for bands in work {
                    scope.spawn(move || render_bands(prepared, intrinsics, bands));
                }
                render_bands(prepared, intrinsics, mine);
            });
        }
        for ((d, s), c) in depth.iter_mut().zip(id.iter_mut()).zip(cos.iter_mut()) {
            if *s == NO_HIT {
                *d = 0.0;
                *c = 0.0;
            }
        }
        Ok(DepthImage {
            intrinsics: *intrinsics,
            depth,
            id,
            cos,
        })
    }

    /// Per-frame data of every shape that may be visible, nearest first.
    fn prepare(&self, k: &Intrinsics, t_world_cam: &Iso3, max_range: f32) -> Vec<Prepared<'_>> {
        let t_cam_world = t_world_cam.inverse();
        let mut out = Vec::with_capacity(self.entries.len());
        for e in &self.entries {
            let t_cam_shape = t_cam_world * e.pose;
            let Some((rect, z_min)) = pixel_rect(k, &t_cam_shape, &e.shape, max_range) else {
                continue;
            };
            let r = t_cam_shape.rotation.to_rotation_matrix();
            let r_local_cam = r.matrix().transpose();
            let origin = t_cam_shape
                .inverse_transform_point(&crate::math::Pt3::origin())
                .coords;
            let raster = match e.shape.as_trimesh() {
                Some(m) if self.fast_paths => {
                    MeshRaster::prepare(m, &t_cam_shape, k, max_range, BAND_ROWS)
                }
                _ => None,
            };
            out.push(Prepared {
                raster,
                kernel: Kernel::for_shape(&*e.shape, &origin, self.fast_paths),
                cols: [
                    r_local_cam.column(0).clone_owned(),
                    r_local_cam.column(1).clone_owned(),
                    r_local_cam.column(2).clone_owned(),
                ],
                origin,
                rect,
                z_min,
                id: e.id,
            });
        }
        out.sort_by(|a, b| a.z_min.total_cmp(&b.z_min));
        out
    }
}

/// Checks `shape` and appends it, or its parts if it is a compound, to `out`.
fn flatten(t_world_shape: Iso3, shape: SharedShape, id: u32, out: &mut Vec<Entry>) -> Result<()> {
    if id == NO_HIT {
        return Err(Error::invalid(
            "render shape id",
            format!("{NO_HIT} is reserved for pixels without a return"),
        ));
    }
    let m = t_world_shape.to_homogeneous();
    if m.iter().any(|v| !v.is_finite()) {
        return Err(Error::invalid(
            format!("render shape {id}"),
            "pose has a NaN or infinite entry",
        ));
    }
    let kind = match shape.as_typed_shape() {
        TypedShape::Compound(c) => {
            for (part_pose, part) in c.shapes() {
                let part_pose: Iso3 = (*part_pose).into();
                flatten(t_world_shape * part_pose, part.clone(), id, out)?;
            }
            return Ok(());
        }
        TypedShape::Segment(_) => "a segment",
        TypedShape::Polyline(_) => "a polyline",
        TypedShape::Custom(_) => "a custom shape",
        TypedShape::Ball(_)
        | TypedShape::Cuboid(_)
        | TypedShape::Capsule(_)
        | TypedShape::Triangle(_)
        | TypedShape::Voxels(_)
        | TypedShape::TriMesh(_)
        | TypedShape::HalfSpace(_)
        | TypedShape::HeightField(_)
        | TypedShape::ConvexPolyhedron(_)
        | TypedShape::Cylinder(_)
        | TypedShape::Cone(_)
        | TypedShape::RoundCuboid(_)
        | TypedShape::RoundTriangle(_)
        | TypedShape::RoundCylinder(_)
        | TypedShape::RoundCone(_)
        | TypedShape::RoundConvexPolyhedron(_) => "",
    };
    if !kind.is_empty() {
        return Err(Error::invalid(
            format!("render shape {id}"),
            format!(
                "{kind} ({:?}) cannot be ray cast into a depth image",
                shape.shape_type()
            ),
        ));
    }
    if shape.as_halfspace().is_none() {
        let aabb = shape.compute_local_aabb();
        if !(aabb.mins.is_finite() && aabb.maxs.is_finite()) {
            return Err(Error::invalid(
                format!("render shape {id}"),
                "bounding box is not finite",
            ));
        }
    }
    out.push(Entry {
        pose: t_world_shape,
        shape,
        id,
    });
    Ok(())
}

/// One shape prepared for a frame.
struct Prepared<'a> {
    /// A triangle mesh wholly in front of the camera, cast triangle by triangle.
    raster: Option<MeshRaster>,
    kernel: Kernel<'a>,
    /// Columns of R_local_cam: a camera ray (x, y, 1) is `cols[0] x + cols[1] y + cols[2]`.
    cols: [Vec3; 3],
    /// Camera centre in the shape frame.
    origin: Vec3,
    /// Pixel rectangle [u0, u1) × [v0, v1) the shape may cover.
    rect: [u32; 4],
    /// Smallest depth the shape can have (0 when it reaches behind the camera).
    z_min: f32,
    id: u32,
}

/// A band of rows starting at row `.0`, with its depth, id and cos buffers.
type Band<'b> = (usize, &'b mut [f32], &'b mut [u32], &'b mut [f32]);

fn render_bands(prepared: &[Prepared<'_>], k: &Intrinsics, bands: Vec<Band<'_>>) {
    for (v0, d, s, c) in bands {
        render_rows(prepared, k, v0, d, s, c);
    }
}

/// Renders the rows `v0..` covered by the buffers (whole rows of width `k.width`).
fn render_rows(
    prepared: &[Prepared<'_>],
    k: &Intrinsics,
    v0: usize,
    depth: &mut [f32],
    id: &mut [u32],
    cos: &mut [f32],
) {
    let w = k.width as usize;
    let v1 = v0 + depth.len() / w;
    let (ifx, ify) = (1.0 / k.fx, 1.0 / k.fy);
    for p in prepared {
        if let Some(r) = &p.raster {
            r.render(k, v0, v1, p.id, depth, id, cos);
            continue;
        }
        let [u_lo, u_hi, r_lo, r_hi] = p.rect;
        let (lo, hi) = ((r_lo as usize).max(v0), (r_hi as usize).min(v1));
        for v in lo..hi {
            let y = (v as f32 - k.cy) * ify;
            let row_dir = p.cols[1] * y + p.cols[2];
            let row = (v - v0) * w;
            for u in u_lo as usize..u_hi as usize {
                let i = row + u;
                let t_max = depth[i];
                if t_max <= p.z_min {
                    continue;
                }
                let x = (u as f32 - k.cx) * ifx;
                let d = p.cols[0] * x + row_dir;
                if let Some(hit) = p.kernel.cast(&p.origin, &d, t_max) {
                    depth[i] = hit.t;
                    id[i] = p.id;
                    cos[i] = hit.cos;
                }
            }
        }
    }
}

/// The pixel rectangle `[u0, u1, v0, v1]` a shape may cover and its smallest possible depth;
/// `None` when it lies wholly behind the camera, beyond `max_range` or outside the image.
fn pixel_rect(
    k: &Intrinsics,
    t_cam_shape: &Iso3,
    shape: &SharedShape,
    max_range: f32,
) -> Option<([u32; 4], f32)> {
    let full = [0, k.width, 0, k.height];
    if shape.as_halfspace().is_some() {
        return Some((full, 0.0));
    }
    let aabb = shape.compute_local_aabb();
    let (lo, hi) = (aabb.mins, aabb.maxs);
    let mut z_min = f32::INFINITY;
    let mut z_max = f32::NEG_INFINITY;
    let (mut u_min, mut u_max, mut v_min, mut v_max) = (
        f32::INFINITY,
        f32::NEG_INFINITY,
        f32::INFINITY,
        f32::NEG_INFINITY,
    );
    const NEAR: f32 = 1e-4;
    for c in 0..8 {
        let corner = crate::math::Pt3::new(
            if c & 1 == 0 { lo.x } else { hi.x },
            if c & 2 == 0 { lo.y } else { hi.y },
            if c & 4 == 0 { lo.z } else { hi.z },
        );
        let p = t_cam_shape * corner;
        z_min = z_min.min(p.z);
        z_max = z_max.max(p.z);
        if p.z > NEAR {
            let (u, v) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            u_min = u_min.min(u);
            u_max = u_max.max(u);
            v_min = v_min.min(v);
            v_max = v_max.max(v);
        }
    }
    if z_max <= 0.0 || z_min >= max_range {
        return None;
    }
    if z_min <= NEAR {
        // Reaches behind the camera: the projection is unbounded.
        return Some((full, 0.0));
    }
    // Pixel centres at integer coordinates; one pixel of slack for rounding.
    let clamp = |x: f32, n: u32| x.clamp(0.0, n as f32) as u32;
    let rect = [
        clamp(u_min.floor(), k.width),
        clamp(u_max.floor() + 2.0, k.width),
        clamp(v_min.floor(), k.height),
        clamp(v_max.floor() + 2.0, k.height),
    ];
    if rect[0] >= rect[1] || rect[2] >= rect[3] {
        return None;
    }
    Some((rect, z_min))
}

#[cfg(test)]
#[path = "raycast_tests.rs"]
mod tests;
