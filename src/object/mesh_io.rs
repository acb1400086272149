//! Mesh files: Wavefront OBJ (with `o` / `g` groups) and STL (binary and ASCII) to a welded,
//! outward triangle mesh. Every count is bounded by the bytes read; bad input is an error
//! naming the file and line (or byte offset), never a panic.

use super::mesh::TriMeshData;
use crate::error::{Error, Result};
use std::collections::HashMap;
use std::ops::Range;
use std::path::Path;

/// Largest mesh file read (bytes).
pub const MAX_MESH_BYTES: u64 = 512 << 20;

/// A named run of triangles of a mesh (an OBJ `o` / `g` group).
#[derive(Clone, Debug, PartialEq)]
pub struct MeshGroup {
    /// The group's name as written (empty before the first `o` / `g` line).
    pub name: String,
    /// Its triangles: indices into [`MeshFile::mesh`]'s triangle list.
    pub triangles: Range<usize>,
}

/// A mesh read from a file: the triangles (welded, oriented outward) and their groups.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshFile {
    /// All triangles of the file.
    pub mesh: TriMeshData,
    /// The non-empty groups in file order (one group when the file has none).
    pub groups: Vec<MeshGroup>,
}

impl MeshFile {
    /// The vertices used by group `g`.
    pub fn group_points(&self, g: usize) -> Vec<[f32; 3]> {
        group_points(&self.mesh, self.groups[g].triangles.clone())
    }
}

/// The vertices used by the triangles `tris` of `mesh`, each once, in first-use order.
pub fn group_points(mesh: &TriMeshData, tris: Range<usize>) -> Vec<[f32; 3]> {
    let mut seen = vec![false; mesh.vertices.len()];
    let mut out = Vec::new();
    for t in &mesh.triangles[tris] {
        for &k in t {
            if !std::mem::replace(&mut seen[k as usize], true) {
                out.push(mesh.vertices[k as usize]);
            }
        }
    }
    out
}

/// Reads an OBJ or STL file (by extension, case-insensitive) and checks it encloses a volume.
pub fn read_mesh(path: &Path) -> Result<(MeshFile, Vec<u8>)> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.len() > MAX_MESH_BYTES {
        return Err(Error::parse(
            path,
            format!(
                "{} bytes: larger than the {MAX_MESH_BYTES}-byte limit for a mesh",
                meta.len()
            ),
        ));
    }
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let ext = path
        .extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
        .unwrap_or_default();
    let file = match ext.as_str() {
        "obj" => parse_obj(&bytes),
        "stl" => parse_stl(&bytes),
        _ => Err(format!("unknown mesh format '.{ext}' (use .obj or .stl)")),
    }
    .and_then(finish)
    .map_err(|m| Error::parse(path, m))?;
    Ok((file, bytes))
}

/// Parses OBJ text: `v` lines (3 coordinates, extra ones ignored), `f` lines (polygons as
/// fans; `i`, `i/t`, `i//n`, `i/t/n`; negative indices count back), `o` / `g` group lines.
pub fn parse_obj(bytes: &[u8]) -> std::result::Result<MeshFile, String> {
    let text = std::str::from_utf8(bytes).map_err(|e| format!("not UTF-8 text: {e}"))?;
    let mut mesh = TriMeshData::default();
    let mut groups: Vec<MeshGroup> = Vec::new();
    let mut name = String::new();
    let mut start = 0;
    let mut face = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let at = |m: String| format!("line {}: {m}", ln + 1);
        let line = line.split('#').next().unwrap_or("").trim();
        let mut it = line.split_ascii_whitespace();
        match it.next() {
            Some("v") => {
                let mut p = [0.0f32; 3];
                for (k, c) in p.iter_mut().enumerate() {
                    let s = it
                        .next()
                        .ok_or_else(|| at(format!("vertex has {k} coordinates, needs 3")))?;
                    *c = s
                        .parse::<f32>()
                        .map_err(|_| at(format!("vertex coordinate '{s}' is not a number")))?;
                    if !c.is_finite() {
                        return Err(at(format!("vertex coordinate '{s}' is NaN or infinite")));
                    }
                }
                mesh.vertices.push(p);
            }
            Some("f") => {
                face.clear();
                for w in it {
                    let s = w.split('/').next().unwrap_or("");
                    let i: i64 = s
                        .parse()
                        .map_err(|_| at(format!("face index '{w}' is not an integer")))?;
                    let n = mesh.vertices.len() as i64;
                    let k = if i < 0 { n + i } else { i - 1 };
                    if i == 0 || !(0..n).contains(&k) {
                        return Err(at(format!(
                            "face index {i} refers to no vertex ({n} defined so far)"
                        )));
                    }
                    face.push(k as u32);
                }
                if face.len() < 3 {
                    return Err(at(format!("a face needs 3 vertices, got {}", face.len())));
                }
                for j in 1..face.len() - 1 {
                    mesh.triangles.push([face[0], face[j], face[j + 1]]);
                }
            }
            Some("o") | Some("g") => {
                close_group(&mut groups, &name, start, mesh.triangles.len());
                start = mesh.triangles.len();
                name = it.collect::<Vec<_>>().join(" ");
            }
            _ => {} // vn, vt, s, usemtl, mtllib, l, comments, blank lines
        }
    }
    close_group(&mut groups, &name, start, mesh.triangles.len());
    Ok(MeshFile { mesh, groups })
}

fn close_group(groups: &mut Vec<MeshGroup>, name: &str, start: usize, end: usize) {
    if end > start {
        groups.push(MeshGroup {
            name: name.to_string(),
            triangles: start..end,
        });
    }
}

/// Parses STL: binary when the size is 84 + 50 × the header's triangle count, else ASCII
/// (`solid` … `vertex x y z` … `endsolid`).
pub fn parse_stl(bytes: &[u8]) -> std::result::Result<MeshFile, String> {
    if bytes.len() >= 84 {
        let n = u32::from_le_bytes([bytes[80], bytes[81], bytes[82], bytes[83]]) as u64;
        if 84 + 50 * n == bytes.len() as u64 {
            return parse_binary_stl(&bytes[84..], n as usize);
        }
        if !bytes.starts_with(b"solid") {
            return Err(format!(
                "binary STL header says {n} triangles ({} bytes) but the file has {} bytes",
                84 + 50 * n,
                bytes.len()
            ));
        }
    }
    if !bytes.starts_with(b"solid") {
        return Err(format!(
            "{} bytes: neither a binary STL (84-byte header) nor ASCII STL ('solid')",
            bytes.len()
        ));
    }
    let text = std::str::from_utf8(bytes).map_err(|e| format!("ASCII STL is not UTF-8: {e}"))?;
    let mut raw: Vec<[f32; 3]> = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_ascii_whitespace();
        if it.next() != Some("vertex") {
            continue;
        }
        let mut p = [0.0f32; 3];
        for c in p.iter_mut() {
            let s = it
                .next()
                .ok_or(format!("line {}: vertex needs 3 coordinates", ln + 1))?;
            *c = s
                .parse()
                .map_err(|_| format!("line {}: coordinate '{s}' is not a number", ln + 1))?;
            if !c.is_finite() {
                return Err(format!(
                    "line {}: coordinate '{s}' is NaN or infinite",
                    ln + 1
                ));
            }
        }
        raw.push(p);
    }
    if !raw.len().is_multiple_of(3) {
        return Err(format!(
            "{} vertices: not a whole number of triangles",
            raw.len()
        ));
    }
    Ok(welded(&raw))
}

fn parse_binary_stl(body: &[u8], n: usize) -> std::result::Result<MeshFile, String> {
    let mut raw = Vec::with_capacity(3 * n);
    for (i, rec) in body.chunks_exact(50).enumerate() {
        for k in 0..3 {
            let mut p = [0.0f32; 3];
            for (c, v) in p.iter_mut().enumerate() {
                let o = 12 + 12 * k + 4 * c;
                *v = f32::from_le_bytes([rec[o], rec[o + 1], rec[o + 2], rec[o + 3]]);
            }
            if p.iter().any(|v| !v.is_finite()) {
                return Err(format!(
                    "triangle {i} (byte {}): vertex {k} is NaN or infinite",
                    84 + 50 * i
                ));
            }
            raw.push(p);
        }
    }
    Ok(welded(&raw))
}

/// Triangle soup (three points a triangle) to an indexed mesh sharing bit-identical points.
fn welded(raw: &[[f32; 3]]) -> MeshFile {
    let mut map: HashMap<[u32; 3], u32> = HashMap::new();
    let mut mesh = TriMeshData::default();
    for tri in raw.chunks_exact(3) {
        let t = [0, 1, 2].map(|k| {
            let p = tri[k];
            // +0.0 folds -0.0 into 0.0 so both weld.
            let key = p.map(|c| (c + 0.0).to_bits());
            *map.entry(key).or_insert_with(|| {
                mesh.vertices.push(p);
                (mesh.vertices.len() - 1) as u32
            })
        });
        mesh.triangles.push(t);
    }
    let n = mesh.triangles.len();
    MeshFile {
        mesh,
        groups: vec![MeshGroup {
            name: String::new(),
            triangles: 0..n,
        }],
    }
}

/// Merges bit-identical vertices (OBJ files repeat them at texture seams), drops degenerate
/// triangles, checks the mesh has volume and turns an inside-out one outward.
fn finish(mut f: MeshFile) -> std::result::Result<MeshFile, String> {
    if f.mesh.triangles.is_empty() {
        return Err("the mesh has no triangles".into());
    }
    let mut map: HashMap<[u32; 3], u32> = HashMap::new();
    let mut vertices = Vec::new();
    let remap: Vec<u32> = f
        .mesh
        .vertices
        .iter()
        .map(|p| {
            *map.entry(p.map(|c| (c + 0.0).to_bits()))
                .or_insert_with(|| {
                    vertices.push(*p);
                    (vertices.len() - 1) as u32
                })
        })
        .collect();
    f.mesh.vertices = vertices;
    for t in &mut f.mesh.triangles {
        *t = t.map(|k| remap[k as usize]);
    }
    let mut kept = Vec::with_capacity(f.mesh.triangles.len());
    for g in &mut f.groups {
        let start = kept.len();
        for t in &f.mesh.triangles[g.triangles.clone()] {
            if t[0] != t[1] && t[1] != t[2] && t[0] != t[2] {
                kept.push(*t);
            }
        }
        g.triangles = start..kept.len();
    }
    f.mesh.triangles = kept;
    f.groups.retain(|g| !g.triangles.is_empty());
    let volume = f.mesh.volume();
    let (lo, hi) = f.mesh.vertices.iter().fold(
        ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]),
        |(lo, hi), v| {
            (
                [0, 1, 2].map(|k| lo[k].min(v[k])),
                [0, 1, 2].map(|k| hi[k].max(v[k])),
            )
        },
    );
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
    if f.groups.is_empty()
        || !volume.is_finite()
        || volume.abs() <= 1e-6 * extent.powi(3)
        || extent <= 0.0
    {
        return Err(format!(
            "the mesh encloses no volume ({volume:.3e} m³ over a {extent:.3e} m extent)"
        ));
    }
    if volume < 0.0 {
        for t in &mut f.mesh.triangles {
            t.swap(1, 2);
        }
    }
    Ok(f)
}

#[cfg(test)]
#[path = "mesh_io_tests.rs"]
mod tests;
