//! Object shapes from meshes (the surface mesh is the true surface, convex pieces collide) and
//! uniformly scaled copies of any object shape.

use super::mesh::TriMeshData;
use super::piece::{collider_of, nv, pv, Piece, PieceKind};
use super::shape::{min_width, ObjectShape, SurfacePoint};
use super::spec::ShapeSpec;
use crate::math::{Iso3, Pt3, Vec3};
use nalgebra::Translation3;
use rapier3d::parry::math::Vector as PVec;
use rapier3d::parry::query::PointQueryWithLocation;
use rapier3d::parry::shape::{SharedShape, TriMesh, TriMeshFlags};

impl ObjectShape {
    /// A mesh object: `mesh` (object frame, outward) is the true surface and what the camera
    /// sees; `hulls` (point sets, object frame) are the convex collision pieces.
    pub fn from_mesh(
        spec: &ShapeSpec,
        mesh: TriMeshData,
        hulls: &[Vec<[f32; 3]>],
    ) -> std::result::Result<Self, String> {
        let mut pieces = Vec::with_capacity(hulls.len());
        for (i, h) in hulls.iter().enumerate() {
            let pts: Vec<Vec3> = h.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
            match Piece::convex(Iso3::identity(), &pts) {
                Ok(p) => pieces.push(p),
                // Slivers of a decomposition: skipped unless nothing is left.
                Err(e) if hulls.len() == 1 => return Err(format!("convex piece {i}: {e}")),
                Err(_) => {}
            }
        }
        if pieces.is_empty() {
            return Err("no convex piece of the collision mesh has volume".into());
        }
        let shape = collider_of(&pieces);
        let surface = trimesh(&mesh)?;
        let all: Vec<Vec3> = mesh.vertices.iter().map(|p| Vec3::from(*p)).collect();
        let clampable_width = min_width(&all);
        let narrowest_part = pieces
            .iter()
            .filter_map(|p| match &p.kind {
                PieceKind::Convex { verts, .. } => Some(min_width(verts)),
                _ => None,
            })
            .fold(clampable_width, f32::min);
        let piece_r = pieces.iter().map(piece_radius).fold(0.0f32, f32::max);
        let bounding_radius = all.iter().map(|v| v.norm()).fold(piece_r, f32::max);
        let collider_volume = pieces.iter().map(Piece::volume).sum();
        Ok(ObjectShape {
            spec: spec.clone(),
            pieces,
            shape,
            volume: mesh.volume(),
            mesh,
            surface: None,
            mesh_surface: Some(SharedShape::new(surface)),
            tess_tol: 0.0,
            clampable_width,
            narrowest_part,
            bounding_radius,
            collider_volume,
        })
    }

    /// The same shape scaled uniformly by `s` about the object-frame origin.
    pub fn scaled(&self, s: f32) -> std::result::Result<Self, String> {
        if !(s.is_finite() && s > 0.0) {
            return Err(format!("scale must be positive, got {s}"));
        }
        let mut pieces = Vec::with_capacity(self.pieces.len());
        for p in &self.pieces {
            pieces.push(scaled_piece(p, s)?);
        }
        let shape = collider_of(&pieces);
        let mesh = TriMeshData {
            vertices: self
                .mesh
                .vertices
                .iter()
                .map(|v| v.map(|c| c * s))
                .collect(),
            triangles: self.mesh.triangles.clone(),
        };
        let surface = match self.surface {
            Some(_) => Some(plain_trimesh(&mesh)?),
            None => None,
        };
        let mesh_surface = match self.mesh_surface {
            Some(_) => Some(SharedShape::new(trimesh(&mesh)?)),
            None => None,
        };
        Ok(ObjectShape {
            spec: self.spec.clone(),
            pieces,
            shape,
            mesh,
            surface,
            mesh_surface,
            tess_tol: self.tess_tol * s,
            clampable_width: self.clampable_width * s,
            narrowest_part: self.narrowest_part * s,
            bounding_radius: self.bounding_radius * s,
            volume: self.volume * s * s * s,
            collider_volume: self.collider_volume * s * s * s,
        })
    }
}

fn piece_radius(p: &Piece) -> f32 {
    match &p.kind {
        PieceKind::Convex { verts, .. } => verts
            .iter()
            .map(|v| (p.pose * Pt3::from(*v)).coords.norm())
            .fold(0.0, f32::max),
        _ => 0.0,
    }
}

fn scaled_piece(p: &Piece, s: f32) -> std::result::Result<Piece, String> {
    let kind = match &p.kind {
        PieceKind::Ball { r } => PieceKind::Ball { r: r * s },
        PieceKind::Cuboid { h } => PieceKind::Cuboid { h: h * s },
        PieceKind::Cylinder { r, hh } => PieceKind::Cylinder {
            r: r * s,
            hh: hh * s,
        },
        PieceKind::Capsule { r, hh } => PieceKind::Capsule {
            r: r * s,
            hh: hh * s,
        },
        PieceKind::Convex {
            planes,
            verts,
            tris,
        } => PieceKind::Convex {
            planes: planes.iter().map(|(n, d)| (*n, d * s)).collect(),
            verts: verts.iter().map(|v| v * s).collect(),
            tris: tris.clone(),
        },
    };
    let pose = Iso3::from_parts(
        Translation3::from(p.pose.translation.vector * s),
        p.pose.rotation,
    );
    Piece::new(pose, kind)
}

fn points(mesh: &TriMeshData) -> Vec<PVec> {
    mesh.vertices
        .iter()
        .map(|p| PVec::new(p[0], p[1], p[2]))
        .collect()
}

fn plain_trimesh(mesh: &TriMeshData) -> std::result::Result<TriMesh, String> {
    TriMesh::new(points(mesh), mesh.triangles.clone()).map_err(|e| format!("surface mesh: {e:?}"))
}

/// The surface as a parry `TriMesh` with pseudo-normals (inside / outside tests) and, where
/// the mesh is manifold, its half-edge topology (the camera skips back faces of closed meshes).
fn trimesh(mesh: &TriMeshData) -> std::result::Result<TriMesh, String> {
    let flags = TriMeshFlags::ORIENTED | TriMeshFlags::HALF_EDGE_TOPOLOGY;
    TriMesh::with_flags(points(mesh), mesh.triangles.clone(), flags)
        .or_else(|_| {
            TriMesh::with_flags(points(mesh), mesh.triangles.clone(), TriMeshFlags::ORIENTED)
        })
        .map_err(|e| format!("surface mesh: {e:?}"))
}

/// Signed distance, outward normal and closest point of a mesh surface (object frame). Inside
/// is decided by the mesh's pseudo-normals, or by the convex pieces where it has none.
pub(super) fn mesh_query(surface: &SharedShape, pieces: &[Piece], p: &Pt3) -> SurfacePoint {
    let tm = surface
        .as_trimesh()
        .expect("a mesh object's surface is a TriMesh");
    let (proj, (tri, _)) = tm.project_local_point_and_get_location(pv(&p.coords), false);
    let q = nv(proj.point);
    let inside = if tm.pseudo_normals().is_some() {
        proj.is_inside
    } else {
        pieces.iter().any(|pc| pc.sdf(&p.coords).0 < 0.0)
    };
    let d = (p.coords - q).norm();
    let face = tm.triangle(tri).normal().map(nv).unwrap_or(Vec3::z());
    let normal = if d > 1e-6 {
        let n = (p.coords - q) / d;
        if inside {
            -n
        } else {
            n
        }
    } else {
        face
    };
    SurfacePoint {
        distance: if inside { -d } else { d },
        normal,
        closest: Pt3::from(q),
    }
}
