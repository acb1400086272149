//! PLY files for point clouds with normals (and triangle meshes): written as binary
//! little-endian with float `x y z nx ny nz` vertices, as Open3D and MeshLab read them; read from
//! ASCII, binary little- or big-endian files with any scalar property types (other properties
//! and elements are skipped).

use super::cloud::PointCloud;
use crate::error::{write_atomic, Error, Result};
use crate::math::{Pt3, Vec3};
use std::path::Path;

/// The bytes of a binary little-endian PLY of `cloud` (normals written when it has them).
pub fn cloud_to_ply_bytes(cloud: &PointCloud, comment: &str) -> Vec<u8> {
    let normals = cloud.has_normals();
    let mut header = format!(
        "ply\nformat binary_little_endian 1.0\ncomment {}\nelement vertex {}\n\
         property float x\nproperty float y\nproperty float z\n",
        comment.replace('\n', " "),
        cloud.len()
    );
    if normals {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    header.push_str("end_header\n");
    let stride = if normals { 24 } else { 12 };
    let mut out = Vec::with_capacity(header.len() + stride * cloud.len());
    out.extend_from_slice(header.as_bytes());
    for (i, p) in cloud.points.iter().enumerate() {
        for c in [p.x, p.y, p.z] {
            out.extend_from_slice(&c.to_le_bytes());
        }
        if normals {
            let n = cloud.normals[i];
            for c in [n.x, n.y, n.z] {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
    }
    out
}

/// Writes `cloud` as a binary little-endian PLY (atomically).
pub fn write_cloud(path: &Path, cloud: &PointCloud, comment: &str) -> Result<()> {
    cloud
        .validate()
        .map_err(|m| Error::invalid(format!("point cloud for {}", path.display()), m))?;
    write_atomic(path, &cloud_to_ply_bytes(cloud, comment))
}

/// A triangle mesh with per-vertex normals (world frame).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Mesh {
    /// Vertex positions and unit normals.
    pub vertices: PointCloud,
    /// Counter-clockwise (seen from outside) vertex index triples.
    pub triangles: Vec<[u32; 3]>,
}

/// Writes `mesh` as a binary little-endian PLY with vertex normals and a face list (atomically).
pub fn write_mesh(path: &Path, mesh: &Mesh, comment: &str) -> Result<()> {
    let v = &mesh.vertices;
    v.validate()
        .map_err(|m| Error::invalid(format!("mesh for {}", path.display()), m))?;
    let mut bytes = cloud_to_ply_bytes(v, comment);
    let end = b"end_header\n";
    let at = bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("header written above");
    let face = format!(
        "element face {}\nproperty list uchar int vertex_indices\n",
        mesh.triangles.len()
    );
    bytes.splice(at..at, face.bytes());
    for t in &mesh.triangles {
        bytes.push(3);
        for &k in t {
            bytes.extend_from_slice(&(k as i32).to_le_bytes());
        }
    }
    write_atomic(path, &bytes)
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Format {
    Ascii,
    Little,
    Big,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(s: &str) -> Option<Scalar> {
        Some(match s {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read(self, b: &[u8], fmt: Format) -> f64 {
        macro_rules! get {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().expect("length checked");
                (if fmt == Format::Big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => get!(i16, 2),
            Scalar::U16 => get!(u16, 2),
            Scalar::I32 => get!(i32, 4),
            Scalar::U32 => get!(u32, 4),
            Scalar::F32 => get!(f32, 4),
            Scalar::F64 => get!(f64, 8),
        }
    }
}

#[derive(Clone, Debug)]
enum Property {
    Scalar(String, Scalar),
    List(Scalar, Scalar),
}

#[derive(Clone, Debug)]
struct Element {
    name: String,
    count: usize,
    props: Vec<Property>,
}

/// Reads the `vertex` element of a PLY file: positions (`x y z`, required) and normals
/// (`nx ny nz`, when all three are present). Errors name the file and what is wrong.
pub fn read_cloud(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_cloud(&bytes).map_err(|m| Error::parse(path, m))
}

/// Parses PLY bytes into a cloud (see [`read_cloud`]).
pub fn parse_cloud(bytes: &[u8]) -> std::result::Result<PointCloud, String> {
    let end = b"end_header";
    let at = bytes
        .windows(end.len())
        .position(|w| w == end)
        .ok_or("not a PLY file: no end_header line")?;
    let mut body = at + end.len();
    if bytes.get(body) == Some(&b'\r') {
        body += 1;
    }
    if bytes.get(body) == Some(&b'\n') {
        body += 1;
    }
    let header = std::str::from_utf8(&bytes[..at]).map_err(|_| "PLY header is not text")?;
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err("not a PLY file: the first line must be `ply`".into());
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for (n, line) in lines.enumerate() {
        let words: Vec<&str> = line.split_whitespace().collect();
        let bad = || format!("header line {}: cannot read `{line}`", n + 2);
        match words.as_slice() {
            [] | ["comment", ..] | ["obj_info", ..] => {}
            ["format", f, _] => {
                format = Some(match *f {
                    "ascii" => Format::Ascii,
                    "binary_little_endian" => Format::Little,
                    "binary_big_endian" => Format::Big,
                    other => return Err(format!("unknown PLY format `{other}`")),
                })
            }
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count.parse().map_err(|_| bad())?,
                props: vec![],
            }),
            ["property", "list", ct, it, _name] => {
                let e = elements.last_mut().ok_or_else(bad)?;
                let (c, i) = (
                    Scalar::parse(ct).ok_or_else(bad)?,
                    Scalar::parse(it).ok_or_else(bad)?,
                );
                e.props.push(Property::List(c, i));
            }
            ["property", ty, name] => {
                let e = elements.last_mut().ok_or_else(bad)?;
                e.props.push(Property::Scalar(
                    name.to_string(),
                    Scalar::parse(ty).ok_or_else(bad)?,
                ));
            }
            _ => return Err(bad()),
        }
    }
    let format = format.ok_or("PLY header has no format line")?;
    let vi = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or("PLY file has no vertex element")?;
    let find = |name: &str| {
        elements[vi]
            .props
            .iter()
            .position(|p| matches!(p, Property::Scalar(n, _) if n == name))
    };
    let xyz = [find("x"), find("y"), find("z")];
    let [Some(x), Some(y), Some(z)] = xyz else {
        return Err("the vertex element lacks an x, y or z property".into());
    };
    let nrm = match [find("nx"), find("ny"), find("nz")] {
        [Some(a), Some(b), Some(c)] => Some([a, b, c]),
        _ => None,
    };
    let count = elements[vi].count;
    let mut values = vec![0f64; elements[vi].props.len()];
    let mut cloud = PointCloud::default();
    // Each vertex takes at least a byte per property: reserve no more than the body can hold.
    let props = elements[vi].props.len().max(1);
    cloud
        .points
        .reserve(count.min((bytes.len() - body.min(bytes.len())) / props));
    let mut push = |values: &[f64]| {
        cloud.points.push(Pt3::new(
            values[x] as f32,
            values[y] as f32,
            values[z] as f32,
        ));
        if let Some([a, b, c]) = nrm {
            cloud.normals.push(Vec3::new(
                values[a] as f32,
                values[b] as f32,
                values[c] as f32,
            ));
        }
    };
    match format {
        Format::Ascii => {
            let text =
                std::str::from_utf8(&bytes[body..]).map_err(|_| "ASCII PLY body is not text")?;
            let mut tokens = text.split_whitespace();
            let mut next = |what: &str| -> std::result::Result<f64, String> {
                tokens
                    .next()
                    .ok_or_else(|| format!("file ends inside {what}"))?
                    .parse::<f64>()
                    .map_err(|_| format!("a value in {what} is not a number"))
            };
            // An element without properties has nothing to read, whatever its count says.
            for e in elements[..=vi].iter().filter(|e| !e.props.is_empty()) {
                let is_vertex = e.name == "vertex";
                for r in 0..e.count {
                    let what = format!("{} {r}", e.name);
                    for (pi, p) in e.props.iter().enumerate() {
                        match p {
                            Property::Scalar(..) => {
                                let v = next(&what)?;
                                if is_vertex {
                                    values[pi] = v;
                                }
                            }
                            Property::List(..) => {
                                let n = next(&what)? as usize;
                                for _ in 0..n {
                                    next(&what)?;
                                }
                            }
                        }
                    }
                    if is_vertex {
                        push(&values);
                    }
                }
            }
        }
        Format::Little | Format::Big => {
            let mut pos = body;
            let short = |e: &Element, r: usize| {
                format!(
                    "file is truncated: it ends inside {} {r} of {}",
                    e.name, e.count
                )
            };
            for e in &elements[..=vi] {
                let is_vertex = e.name == "vertex";
                let fixed: Option<usize> = e
                    .props
                    .iter()
                    .map(|p| match p {
                        Property::Scalar(_, s) => Some(s.size()),
                        Property::List(..) => None,
                    })
                    .sum();
                if let (Some(stride), false) = (fixed, is_vertex) {
                    pos = stride
                        .checked_mul(e.count)
                        .and_then(|n| n.checked_add(pos))
                        .filter(|&p| p <= bytes.len())
                        .ok_or_else(|| short(e, e.count))?;
                    continue;
                }
                for r in 0..e.count {
                    for (pi, p) in e.props.iter().enumerate() {
                        match p {
                            Property::Scalar(_, s) => {
                                let b =
                                    bytes.get(pos..pos + s.size()).ok_or_else(|| short(e, r))?;
                                values[pi] = s.read(b, format);
                                pos += s.size();
                            }
                            Property::List(c, i) => {
                                let b =
                                    bytes.get(pos..pos + c.size()).ok_or_else(|| short(e, r))?;
                                let n = c.read(b, format);
                                pos = (n >= 0.0 && n < bytes.len() as f64)
                                    .then(|| pos + c.size() + n as usize * i.size())
                                    .filter(|&p| p <= bytes.len())
                                    .ok_or_else(|| short(e, r))?;
                            }
                        }
                    }
                    if is_vertex {
                        push(&values);
                    }
                }
            }
        }
    }
    if let Some(i) = cloud
        .points
        .iter()
        .position(|p| !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite()))
    {
        return Err(format!("vertex {i} has a NaN or infinite coordinate"));
    }
    Ok(cloud)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> PointCloud {
        PointCloud {
            points: vec![Pt3::new(0.1, -0.2, 0.3), Pt3::new(1.5, 2.5, -3.5)],
            normals: vec![Vec3::new(0.0, 0.0, 1.0), Vec3::new(0.6, 0.8, 0.0)],
        }
    }

    #[test]
    fn binary_round_trip() {
        let c = cloud();
        let bytes = cloud_to_ply_bytes(&c, "test");
        assert!(bytes.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
        assert_eq!(parse_cloud(&bytes).unwrap(), c);
        let bare = PointCloud::from_points(c.points.clone());
        assert_eq!(parse_cloud(&cloud_to_ply_bytes(&bare, "x")).unwrap(), bare);
    }

    #[test]
    fn reads_ascii_big_endian_and_skips_other_elements() {
        let ascii = "ply\nformat ascii 1.0\ncomment hi\nelement camera 1\nproperty list uchar int ids\n\
                     element vertex 2\nproperty double z\nproperty uchar red\nproperty float x\nproperty float y\n\
                     element face 1\nproperty list uchar int vertex_indices\nend_header\n\
                     3 7 8 9\n0.3 255 0.1 -0.2\n-3.5 0 1.5 2.5\n3 0 1 1\n";
        let c = parse_cloud(ascii.as_bytes()).unwrap();
        assert_eq!(c.points, cloud().points);
        assert!(c.normals.is_empty());

        let mut big = b"ply\r\nformat binary_big_endian 1.0\r\nelement vertex 1\r\nproperty short q\r\n\
                        property double x\r\nproperty double y\r\nproperty double z\r\nend_header\r\n"
            .to_vec();
        big.extend_from_slice(&7i16.to_be_bytes());
        for v in [1.0f64, 2.0, 3.0] {
            big.extend_from_slice(&v.to_be_bytes());
        }
        assert_eq!(
            parse_cloud(&big).unwrap().points,
            vec![Pt3::new(1.0, 2.0, 3.0)]
        );
    }

    #[test]
    fn mesh_file_reads_back_as_its_vertices() {
        let dir = std::env::temp_dir().join(format!("ssgrasp-ply-{}", std::process::id()));
        let path = dir.join("m.ply");
        let mesh = Mesh {
            vertices: PointCloud {
                points: vec![
                    Pt3::origin(),
                    Pt3::new(1.0, 0.0, 0.0),
                    Pt3::new(0.0, 1.0, 0.0),
                ],
                normals: vec![Vec3::z(); 3],
            },
            triangles: vec![[0, 1, 2]],
        };
        write_mesh(&path, &mesh, "mesh").unwrap();
        assert_eq!(read_cloud(&path).unwrap(), mesh.vertices);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_files_are_explained() {
        let c = cloud_to_ply_bytes(&cloud(), "t");
        let e = parse_cloud(&c[..c.len() - 5]).unwrap_err();
        assert!(e.contains("truncated") && e.contains("vertex 1"), "{e}");
        assert!(parse_cloud(b"hello").unwrap_err().contains("end_header"));
        let e = parse_cloud(
            b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
        )
        .unwrap_err();
        assert!(e.contains("x, y or z"), "{e}");
        let e = parse_cloud(b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nproperty float z\nend_header\n1 2\n")
            .unwrap_err();
        assert!(e.contains("ends inside vertex 0"), "{e}");
        let e = read_cloud(Path::new("/nonexistent/a.ply"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/a.ply"), "{e}");
    }
}
