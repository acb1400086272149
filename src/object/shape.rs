//! Object shapes: parry shapes, mass properties and triangle-mesh export.
//!
//! Every shape is built from convex *pieces* (balls, cuboids, cylinders, capsules, convex
//! polyhedra), each with a pose in the object frame. One piece at the origin is used as the
//! collision shape directly; otherwise the pieces form a parry compound. The object's true
//! surface is the boundary of the union of the pieces: [`ObjectShape::mesh`] is that surface as
//! a triangle mesh (internal faces between pieces removed) and
//! [`ObjectShape::surface_query`] its signed distance and outward normal.
//!
//! Object frame: z up in the object's stable resting orientation unless the object says
//! otherwise; cylinders, capsules, star prisms and tori have their axis along z and are centred
//! on the origin.

use super::mesh::TriMeshData;
use super::piece::{collider_of, nv, pv, Piece, PieceKind};
use super::spec::ShapeSpec;
use crate::math::{Iso3, Pt3, Vec3};
use parry::math::Vector as PVec;
use parry::query::PointQuery;
use parry::shape::{SharedShape, TriMesh};
use rapier3d::parry;
use std::f32::consts::PI;

/// Distance (m) a surface point is pushed outward to test whether another piece covers it.
const COVER_EPS: f32 = 1e-5;
/// Largest subdivision depth for mesh triangles that are partly covered by another piece.
const MAX_REFINE: u32 = 8;
/// Partly covered mesh triangles are split until their edges are shorter than this (m).
const MIN_EDGE: f32 = 1e-3;

/// The result of a surface query: signed distance, outward normal and closest surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Signed distance to the surface in metres: negative inside, positive outside.
    pub distance: f32,
    /// Outward unit normal of the surface at `closest`.
    pub normal: Vec3,
    /// The closest point on the surface.
    pub closest: Pt3,
}

/// An object's built geometry: collision shape, surface mesh and derived measures.
#[derive(Clone)]
pub struct ObjectShape {
    pub(super) spec: ShapeSpec,
    pub(super) pieces: Vec<Piece>,
    pub(super) shape: SharedShape,
    pub(super) mesh: TriMeshData,
    pub(super) surface: Option<TriMesh>,
    /// Mesh objects: the surface mesh (a parry `TriMesh` with its BVH) is the true surface.
    pub(super) mesh_surface: Option<SharedShape>,
    pub(super) tess_tol: f32,
    pub(super) clampable_width: f32,
    pub(super) narrowest_part: f32,
    pub(super) bounding_radius: f32,
    pub(super) volume: f32,
    pub(super) collider_volume: f32,
}

impl std::fmt::Debug for ObjectShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectShape")
            .field("spec", &self.spec)
            .field("pieces", &self.pieces.len())
            .field("triangles", &self.mesh.triangles.len())
            .field("clampable_width", &self.clampable_width)
            .field("volume", &self.volume)
            .finish()
    }
}

impl ObjectShape {
    /// Builds the geometry of a shape; the error names the offending field (`shape.…`).
    pub fn new(spec: &ShapeSpec) -> std::result::Result<Self, String> {
        let pieces = spec.pieces()?;
        let shape = collider_of(&pieces);
        let local: Vec<_> = pieces.iter().map(Piece::local_mesh).collect();
        let tess_tol = local.iter().map(|m| m.2).fold(0.0f32, f32::max);
        let mut out: (Vec<Vec3>, Vec<[u32; 3]>) = (Vec::new(), Vec::new());
        for (i, (piece, (lv, lt, _))) in pieces.iter().zip(local).enumerate() {
            let pv: Vec<Vec3> = lv
                .iter()
                .map(|v| (piece.pose * Pt3::from(*v)).coords)
                .collect();
            if pieces.len() == 1 {
                out = (pv, lt);
                break;
            }
            for t in lt {
                let tri = [pv[t[0] as usize], pv[t[1] as usize], pv[t[2] as usize]];
                keep_uncovered(&pieces, i, tri, 0, tess_tol, &mut out);
            }
        }
        let mesh = weld(&out.0, &out.1);
        let surface = if pieces.len() > 1 {
            let v: Vec<PVec> = mesh
                .vertices
                .iter()
                .map(|p| PVec::new(p[0], p[1], p[2]))
                .collect();
            Some(
                TriMesh::new(v, mesh.triangles.clone())
                    .map_err(|e| format!("surface mesh: {e:?}"))?,
            )
        } else {
            None
        };
        let all: Vec<Vec3> = mesh
            .vertices
            .iter()
            .map(|p| Vec3::new(p[0], p[1], p[2]))
            .collect();
        let clampable_width = match spec {
            ShapeSpec::Ball { radius } | ShapeSpec::Capsule { radius, .. } => 2.0 * radius,
            ShapeSpec::Cuboid { size } => size.iter().copied().fold(f32::INFINITY, f32::min),
            ShapeSpec::Cylinder { radius, height } => (2.0 * radius).min(*height),
            _ => min_width(&all),
        };
        let bounding_radius = all.iter().map(|v| v.norm()).fold(0.0, f32::max) + tess_tol;
        let volume = mesh.volume();
        let collider_volume = pieces.iter().map(Piece::volume).sum();
        Ok(ObjectShape {
            spec: spec.clone(),
            pieces,
            shape,
            mesh,
            surface,
            mesh_surface: None,
            tess_tol,
            clampable_width,
            narrowest_part: clampable_width,
            bounding_radius,
            volume,
            collider_volume,
        })
    }

    /// The shape as written in the library.
    pub fn spec(&self) -> &ShapeSpec {
        &self.spec
    }

    /// The collision shape in the object frame (a compound for several pieces).
    pub fn shared_shape(&self) -> SharedShape {
        self.shape.clone()
    }

    /// The shape the depth camera sees: the surface mesh of a mesh object (a `TriMesh`, ray
    /// cast through its BVH), else the collision shape.
    pub fn render_shape(&self) -> SharedShape {
        self.mesh_surface
            .clone()
            .unwrap_or_else(|| self.shape.clone())
    }

    /// Whether the true surface is a triangle mesh read from a file.
    pub fn is_mesh(&self) -> bool {
        self.mesh_surface.is_some()
    }

    /// Whether the collision shape is a compound of several convex pieces.
    pub fn is_compound(&self) -> bool {
        self.pieces.len() > 1 || self.pieces[0].pose != Iso3::identity()
    }

    /// Number of convex pieces.
    pub fn piece_count(&self) -> usize {
        self.pieces.len()
    }

    /// The true surface as a triangle mesh in the object frame.
    pub fn mesh(&self) -> &TriMeshData {
        &self.mesh
    }

    /// Largest distance (m) between the mesh and the true surface (tessellation of round pieces).
    pub fn mesh_tolerance(&self) -> f32 {
        self.tess_tol
    }

    /// The smallest width across the object (m): what the gripper must span to clamp it.
    pub fn clampable_width(&self) -> f32 {
        self.clampable_width
    }

    /// The smallest width across any one convex piece (m): the narrowest part a gripper may
    /// clamp (for primitive shapes the same as [`Self::clampable_width`]).
    pub fn narrowest_part_width(&self) -> f32 {
        self.narrowest_part
    }

    /// Radius of a sphere about the object-frame origin that encloses the shape (m).
    pub fn bounding_radius(&self) -> f32 {
        self.bounding_radius
    }

    /// Volume enclosed by the surface mesh (m³).
    pub fn volume(&self) -> f32 {
        self.volume
    }

    /// Volume parry assigns to the collision shape (sum over pieces, m³): a collider of density
    /// `m / collider_volume()` gets mass `m` in rapier.
    pub fn collider_volume(&self) -> f32 {
        self.collider_volume
    }

    /// Axis-aligned bounds (min, max corners) of the shape placed at `pose`, in that frame.
    pub fn aabb(&self, pose: &Iso3) -> (Pt3, Pt3) {
        let a = self.shape.compute_aabb(&(*pose).into());
        (
            Pt3::new(a.mins.x, a.mins.y, a.mins.z),
            Pt3::new(a.maxs.x, a.maxs.y, a.maxs.z),
        )
    }

    /// Signed distance, outward normal and closest point of the true surface for a point in
    /// the object frame.
    pub fn local_surface_query(&self, p: &Pt3) -> SurfacePoint {
        if let Some(m) = &self.mesh_surface {
            return super::mesh_shape::mesh_query(m, &self.pieces, p);
        }
        let p = p.coords;
        let done = |d: f32, n: Vec3| SurfacePoint {
            distance: d,
            normal: n,
            closest: Pt3::from(p - n * d),
        };
        let sds: Vec<(f32, Vec3)> = self.pieces.iter().map(|pc| pc.sdf(&p)).collect();
        let &(m, nk) = sds
            .iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("a shape has pieces");
        if m >= 0.0 || self.pieces.len() == 1 {
            return done(m, nk);
        }
        // Inside the union: the nearest boundary point of a containing piece counts only where
        // no other piece covers it; the surface mesh covers the rest (it is exact for polyhedra).
        let mut best: Option<(f32, Vec3)> = None;
        for (i, &(d, n)) in sds.iter().enumerate() {
            if d < 0.0
                && best.is_none_or(|b| -d < b.0)
                && !covered(&self.pieces, i, &(p - n * d), &n, 0.0)
            {
                best = Some((-d, n));
            }
        }
        let surface = self
            .surface
            .as_ref()
            .expect("compounds have a surface mesh");
        let q = nv(surface.project_local_point(pv(&p), false).point);
        let dm = (q - p).norm();
        match best {
            Some((db, nb)) if db <= dm + self.tess_tol => done(-db, nb),
            _ if dm > 1e-7 => SurfacePoint {
                distance: -dm,
                normal: (q - p) / dm,
                closest: Pt3::from(q),
            },
            _ => done(m, nk),
        }
    }

    /// Signed distance (negative inside), outward normal and closest point of the true surface
    /// for a world-frame point `p`, with the object at `pose`; results in the world frame.
    pub fn surface_query(&self, pose: &Iso3, p: &Pt3) -> SurfacePoint {
        let local = self.local_surface_query(&pose.inverse_transform_point(p));
        SurfacePoint {
            distance: local.distance,
            normal: pose.rotation * local.normal,
            closest: pose * local.closest,
        }
    }

    /// Whether a world-frame point lies inside the object at `pose`.
    pub fn contains(&self, pose: &Iso3, p: &Pt3) -> bool {
        if self.mesh_surface.is_some() {
            return self.surface_query(pose, p).distance < 0.0;
        }
        let l = pose.inverse_transform_point(p).coords;
        self.pieces.iter().any(|pc| pc.sdf(&l).0 < 0.0)
    }
}

/// Whether the surface point `q` of piece `i` (outward normal `n`) is covered by another piece:
/// inside it, or on a coincident surface of an earlier piece (so only one copy is kept).
/// `tol` is the tessellation tolerance: a mesh point may lie that far inside the true surface.
fn covered(pieces: &[Piece], i: usize, q: &Vec3, n: &Vec3, tol: f32) -> bool {
    let push = COVER_EPS + 1.5 * tol;
    let x = q + n * push;
    pieces.iter().enumerate().any(|(j, pc)| {
        if j == i {
            return false;
        }
        let bound = pc.sdf_bound(q);
        if bound > 2.0 * push {
            return false; // far outside: neither inside nor on its surface
        }
        if pc.sdf(&x).0 < 0.0 {
            return true;
        }
        j < i && bound > -push && {
            let (d, nj) = pc.sdf(q);
            d.abs() < push && nj.dot(n) > 0.99
        }
    })
}

/// Appends the parts of triangle `tri` of piece `i` that no other piece covers, splitting
/// triangles whose corners disagree.
fn keep_uncovered(
    pieces: &[Piece],
    i: usize,
    tri: [Vec3; 3],
    depth: u32,
    tol: f32,
    out: &mut (Vec<Vec3>, Vec<[u32; 3]>),
) {
    let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
    let len = n.norm();
    if len < 1e-16 {
        return;
    }
    let n = n / len;
    let c = (tri[0] + tri[1] + tri[2]) / 3.0;
    let cc = covered(pieces, i, &c, &n, tol);
    // Corners pulled slightly inward, so an edge lying on another piece's edge stays unambiguous.
    let corners = tri.map(|v| covered(pieces, i, &(v + (c - v) * 0.1), &n, tol));
    let longest = (0..3)
        .map(|k| (tri[k] - tri[(k + 1) % 3]).norm())
        .fold(0.0, f32::max);
    if corners.iter().all(|&x| x == cc) || depth >= MAX_REFINE || longest < MIN_EDGE {
        if !cc {
            let base = out.0.len() as u32;
            out.0.extend_from_slice(&tri);
            out.1.push([base, base + 1, base + 2]);
        }
        return;
    }
    let m01 = (tri[0] + tri[1]) * 0.5;
    let m12 = (tri[1] + tri[2]) * 0.5;
    let m20 = (tri[2] + tri[0]) * 0.5;
    for sub in [
        [tri[0], m01, m20],
        [m01, tri[1], m12],
        [m20, m12, tri[2]],
        [m01, m12, m20],
    ] {
        keep_uncovered(pieces, i, sub, depth + 1, tol, out);
    }
}

/// Merges vertices closer than about a micrometre and drops degenerate triangles.
pub(super) fn weld(verts: &[Vec3], tris: &[[u32; 3]]) -> TriMeshData {
    let mut map = std::collections::HashMap::new();
    let mut out = TriMeshData::default();
    let mut index = |v: &Vec3| -> u32 {
        let key = [v.x, v.y, v.z].map(|c| (c * 1e6).round() as i64);
        *map.entry(key).or_insert_with(|| {
            out.vertices.push([v.x, v.y, v.z]);
            (out.vertices.len() - 1) as u32
        })
    };
    let mut faces = Vec::with_capacity(tris.len());
    for t in tris {
        let f = t.map(|k| index(&verts[k as usize]));
        if f[0] != f[1] && f[1] != f[2] && f[0] != f[2] {
            faces.push(f);
        }
    }
    out.triangles = faces;
    out
}

/// Evenly spread unit directions on a sphere (Fibonacci lattice).
fn fibonacci_directions(n: usize) -> Vec<Vec3> {
    let golden = PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f32;
            Vec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// The smallest width of a point set's convex hull over hull face normals and spread directions.
pub(super) fn min_width(points: &[Vec3]) -> f32 {
    let mut dirs = fibonacci_directions(1500);
    dirs.extend([Vec3::x(), Vec3::y(), Vec3::z()]);
    if let Ok(piece) = Piece::convex(Iso3::identity(), points) {
        if let PieceKind::Convex { planes, .. } = piece.kind {
            dirs.extend(planes.into_iter().map(|(n, _)| n));
        }
    }
    dirs.iter()
        .map(|d| {
            let (lo, hi) = points
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                    let s = p.dot(d);
                    (lo.min(s), hi.max(s))
                });
            hi - lo
        })
        .fold(f32::INFINITY, f32::min)
}
