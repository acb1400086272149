//! Triangle meshes: measures, transforms and OBJ / PLY export.

use crate::error::{write_atomic, Result};
use crate::math::{Iso3, Pt3, Vec3};
use std::path::Path;

/// A triangle mesh in some frame: vertices and counter-clockwise (outward) triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMeshData {
    /// Vertex positions in metres.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices of each triangle, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMeshData {
    /// Enclosed volume by the signed-volume (divergence) sum; exact for a closed outward mesh.
    pub fn volume(&self) -> f32 {
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        self.triangles
            .iter()
            .map(|t| v(t[0]).dot(&v(t[1]).cross(&v(t[2]))))
            .sum::<f32>()
            / 6.0
    }

    /// Total surface area (m²).
    pub fn area(&self) -> f32 {
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        self.triangles
            .iter()
            .map(|t| (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0]))).norm() * 0.5)
            .sum()
    }

    /// The mesh with every vertex mapped by `pose` (e.g. object frame → world).
    pub fn transformed(&self, pose: &Iso3) -> TriMeshData {
        let vertices = self
            .vertices
            .iter()
            .map(|v| {
                let p = pose * Pt3::new(v[0], v[1], v[2]);
                [p.x, p.y, p.z]
            })
            .collect();
        TriMeshData {
            vertices,
            triangles: self.triangles.clone(),
        }
    }

    /// Area-weighted unit vertex normals.
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let mut acc = vec![Vec3::zeros(); self.vertices.len()];
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        for t in &self.triangles {
            let n = (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0])));
            for &k in t {
                acc[k as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| {
                let n = n.try_normalize(1e-20).unwrap_or(Vec3::z());
                [n.x, n.y, n.z]
            })
            .collect()
    }

    /// The mesh as Wavefront OBJ text (`v` and 1-based `f` lines).
    pub fn to_obj_string(&self) -> String {
        use std::fmt::Write;
        let mut s = String::with_capacity(40 * (self.vertices.len() + self.triangles.len()) + 64);
        let _ = writeln!(
            s,
            "# ssgrasp object mesh: {} vertices, {} triangles",
            self.vertices.len(),
            self.triangles.len()
        );
        for v in &self.vertices {
            let _ = writeln!(s, "v {} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s
    }

    /// The mesh as binary little-endian PLY with vertex normals.
    pub fn to_ply_bytes(&self) -> Vec<u8> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment ssgrasp object mesh\nelement vertex {}\n\
             property float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.vertices.len(),
            self.triangles.len()
        );
        let mut out =
            Vec::with_capacity(header.len() + 24 * self.vertices.len() + 13 * self.triangles.len());
        out.extend_from_slice(header.as_bytes());
        for (v, n) in self.vertices.iter().zip(self.vertex_normals()) {
            for c in v.iter().chain(n.iter()) {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        for t in &self.triangles {
            out.push(3);
            for &k in t {
                out.extend_from_slice(&(k as i32).to_le_bytes());
            }
        }
        out
    }

    /// Writes the mesh as Wavefront OBJ (atomically).
    pub fn write_obj(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_obj_string().as_bytes())
    }

    /// Writes the mesh as binary little-endian PLY with vertex normals (atomically).
    pub fn write_ply(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_ply_bytes())
    }
}
