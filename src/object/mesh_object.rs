//! Building a library object's shape from a mesh or URDF entry: read the files, scale and
//! place them, take the convex pieces (groups as given, the hull of a convex mesh, or V-HACD).

use super::mesh::TriMeshData;
use super::mesh_io::{group_points, read_mesh, MeshFile};
use super::shape::ObjectShape;
use super::spec::ShapeSpec;
use super::urdf_object::{read_urdf_object, MeshRef};
use super::vhacd::{Cached, VhacdSettings};
use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3};
use rapier3d::parry;
use std::path::{Path, PathBuf};

/// A mesh object's built shape and what its files say about it.
#[derive(Debug)]
pub struct MeshObject {
    /// The shape.
    pub shape: ObjectShape,
    /// Mass from the URDF, if it gives one.
    pub mass: Option<f32>,
    /// Friction from the URDF, if it gives one.
    pub friction: Option<f32>,
    /// How the collision pieces were found.
    pub pieces_from: PiecesFrom,
}

/// Where a mesh object's convex pieces came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PiecesFrom {
    /// One piece per `o` / `g` group of the collision (or only) mesh.
    Groups,
    /// The mesh is convex: its hull.
    Hull,
    /// V-HACD, read from its cache or computed.
    Vhacd(Cached),
}

/// Resolves `p` against the folder of the file that names it.
pub fn resolve(base_file: &Path, p: &Path) -> PathBuf {
    if p.is_relative() {
        base_file.parent().unwrap_or(Path::new("")).join(p)
    } else {
        p.to_path_buf()
    }
}

/// Builds the shape of a `mesh` or `urdf` entry; relative paths are relative to `lib_file`.
pub fn load_mesh_object(
    spec: &ShapeSpec,
    lib_file: &Path,
    vhacd: &VhacdSettings,
) -> Result<MeshObject> {
    let (visual, collision, mass, friction, origin_file) = match spec {
        ShapeSpec::Mesh {
            file,
            collision,
            scale,
        } => {
            check_scale(lib_file, *scale)?;
            let r = |p: &PathBuf| MeshRef {
                path: resolve(lib_file, p),
                scale: [*scale; 3],
                origin: Iso3::identity(),
            };
            (
                Some(r(file)),
                collision.as_ref().map(r),
                None,
                None,
                lib_file.to_path_buf(),
            )
        }
        ShapeSpec::Urdf { file, scale } => {
            check_scale(lib_file, *scale)?;
            let path = resolve(lib_file, file);
            let u = read_urdf_object(&path)?;
            let sc = |m: MeshRef| MeshRef {
                scale: m.scale.map(|c| c * scale),
                ..m
            };
            (
                u.visual.map(sc),
                u.collision.map(sc),
                u.mass,
                u.friction,
                path,
            )
        }
        _ => {
            return Err(Error::invalid(
                "shape",
                "load_mesh_object takes mesh and urdf shapes only",
            ))
        }
    };
    let read = |m: &MeshRef| -> Result<(MeshFile, TriMeshData)> {
        let (f, _) = read_mesh(&m.path)?;
        let placed = place(&f.mesh, m);
        Ok((f, placed))
    };
    let vis = visual.as_ref().map(read).transpose()?;
    let col = collision.as_ref().map(read).transpose()?;
    let (src_ref, (src_file, src_mesh)) = match (&collision, &col, &visual, &vis) {
        (Some(r), Some(c), _, _) => (r, c),
        (_, _, Some(r), Some(v)) => (r, v),
        _ => {
            return Err(Error::parse(
                &origin_file,
                "the object names no visual or collision mesh",
            ))
        }
    };
    let (hulls, pieces_from) = convex_pieces(src_file, src_mesh, &src_ref.path, vhacd)?;
    let surface = match &vis {
        Some((_, v)) => v.clone(),
        None => src_mesh.clone(),
    };
    let surface_file = visual.as_ref().unwrap_or(src_ref).path.clone();
    let shape = ObjectShape::from_mesh(spec, surface, &hulls)
        .map_err(|m| Error::parse(&surface_file, m))?;
    Ok(MeshObject {
        shape,
        mass,
        friction,
        pieces_from,
    })
}

fn check_scale(file: &Path, s: f32) -> Result<()> {
    if s.is_finite() && s > 0.0 {
        Ok(())
    } else {
        Err(Error::parse(
            file,
            format!("shape.scale must be positive, got {s}"),
        ))
    }
}

/// The mesh's vertices scaled, then moved by the mesh origin (the object frame).
pub fn place(mesh: &TriMeshData, m: &MeshRef) -> TriMeshData {
    let mut out = TriMeshData {
        vertices: mesh
            .vertices
            .iter()
            .map(|v| {
                let p =
                    m.origin * Pt3::new(v[0] * m.scale[0], v[1] * m.scale[1], v[2] * m.scale[2]);
                [p.x, p.y, p.z]
            })
            .collect(),
        triangles: mesh.triangles.clone(),
    };
    if out.volume() < 0.0 {
        out.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    out
}

/// The convex pieces (point sets in `placed`'s frame) of a mesh read from `path`: its groups,
/// its hull when it is convex, else V-HACD's parts.
pub fn convex_pieces(
    file: &MeshFile,
    placed: &TriMeshData,
    path: &Path,
    vhacd: &VhacdSettings,
) -> Result<(Vec<Vec<[f32; 3]>>, PiecesFrom)> {
    let placed_points = |g: usize| group_points(placed, file.groups[g].triangles.clone());
    if file.groups.len() > 1 {
        let hulls = (0..file.groups.len()).map(placed_points).collect();
        return Ok((hulls, PiecesFrom::Groups));
    }
    if is_convex(placed) {
        return Ok((vec![placed_points(0)], PiecesFrom::Hull));
    }
    let (hulls, cached) = vhacd
        .decompose(placed)
        .map_err(|e| Error::parse(path, format!("convex decomposition: {e}")))?;
    Ok((hulls, PiecesFrom::Vhacd(cached)))
}

/// Whether a closed mesh is convex: its volume is within 0.5 % of its hull's.
fn is_convex(mesh: &TriMeshData) -> bool {
    let pts: Vec<parry::math::Vector> = mesh
        .vertices
        .iter()
        .map(|v| parry::math::Vector::new(v[0], v[1], v[2]))
        .collect();
    let Ok((hv, ht)) = parry::transformation::try_convex_hull(&pts) else {
        return false;
    };
    let hull = TriMeshData {
        vertices: hv.iter().map(|p| [p.x, p.y, p.z]).collect(),
        triangles: ht,
    };
    let (v, h) = (mesh.volume(), hull.volume().abs());
    h > 0.0 && v >= 0.995 * h
}
