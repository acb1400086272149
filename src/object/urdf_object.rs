//! URDF object files (VGN style): one link with a visual and / or collision `<mesh filename
//! scale>`, `<inertial><mass>` and `<contact><lateral_friction>`.

use crate::error::{Error, Result};
use crate::math::Iso3;
use std::path::{Path, PathBuf};

/// Largest URDF object file read (bytes).
const MAX_URDF_BYTES: u64 = 4 << 20;

/// A mesh a URDF link names: file (resolved against the URDF's folder), scale and origin.
#[derive(Clone, Debug, PartialEq)]
pub struct MeshRef {
    /// The mesh file.
    pub path: PathBuf,
    /// Per-axis scale (`scale="sx sy sz"`, default 1).
    pub scale: [f32; 3],
    /// The mesh frame in the link (object) frame (`<origin xyz rpy>`).
    pub origin: Iso3,
}

/// What an object URDF gives: its meshes, mass and friction.
#[derive(Clone, Debug, PartialEq)]
pub struct UrdfObject {
    /// `<robot name>`.
    pub name: String,
    /// The first `<visual>` mesh, if any.
    pub visual: Option<MeshRef>,
    /// The first `<collision>` mesh, if any.
    pub collision: Option<MeshRef>,
    /// `<inertial><mass value>` when positive.
    pub mass: Option<f32>,
    /// `<contact><lateral_friction value>`, if given.
    pub friction: Option<f32>,
}

/// Reads an object URDF; errors name the file and the element at fault.
pub fn read_urdf_object(path: &Path) -> Result<UrdfObject> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    if meta.len() > MAX_URDF_BYTES {
        return Err(Error::parse(
            path,
            format!("{} bytes: too large for an object URDF", meta.len()),
        ));
    }
    let text = std::fs::read_to_string(path).map_err(|e| Error::io(path, e))?;
    parse_urdf_object(&text, path)
}

/// Parses object URDF text; `path` names the file in errors and anchors mesh file names.
pub fn parse_urdf_object(text: &str, path: &Path) -> Result<UrdfObject> {
    let bad = |m: String| Error::parse(path, m);
    let robot = urdf_robot(text).map_err(|e| bad(format!("not a valid URDF: {e}")))?;
    let link = match robot.links.as_slice() {
        [l] => l,
        [] => return Err(bad("the URDF has no <link>".into())),
        ls => {
            return Err(bad(format!(
                "an object URDF has one <link>, this one has {}",
                ls.len()
            )))
        }
    };
    let dir = path.parent().unwrap_or(Path::new(""));
    let mesh_ref = |what: &str,
                    geometry: &urdf_rs::Geometry,
                    origin: &urdf_rs::Pose|
     -> Result<Option<MeshRef>> {
        let urdf_rs::Geometry::Mesh { filename, scale } = geometry else {
            return Ok(None);
        };
        let field = format!("link '{}' <{what}> <mesh filename>", link.name);
        if filename.trim().is_empty() {
            return Err(bad(format!("{field} is empty")));
        }
        if filename.contains("://") {
            return Err(bad(format!(
                "{field} '{filename}': only file names relative to the URDF are supported"
            )));
        }
        let scale = scale.map(|s| s.0.map(|v| v as f32)).unwrap_or([1.0; 3]);
        if scale.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(bad(format!(
                "link '{}' <{what}> <mesh scale> must be positive, got {scale:?}",
                link.name
            )));
        }
        let (x, r) = (origin.xyz.0, origin.rpy.0);
        if x.iter().chain(r.iter()).any(|v| !v.is_finite()) {
            return Err(bad(format!(
                "link '{}' <{what}> <origin> has a NaN or infinite entry",
                link.name
            )));
        }
        let origin = Iso3::from_parts(
            nalgebra::Translation3::new(x[0] as f32, x[1] as f32, x[2] as f32),
            nalgebra::UnitQuaternion::from_euler_angles(r[0] as f32, r[1] as f32, r[2] as f32),
        );
        Ok(Some(MeshRef {
            path: dir.join(filename),
            scale,
            origin,
        }))
    };
    let visual = match link.visual.first() {
        Some(v) => mesh_ref("visual", &v.geometry, &v.origin)?,
        None => None,
    };
    let collision = match link.collision.first() {
        Some(c) => mesh_ref("collision", &c.geometry, &c.origin)?,
        None => None,
    };
    if visual.is_none() && collision.is_none() {
        return Err(bad(format!(
            "link '{}' has no <visual> or <collision> <mesh>",
            link.name
        )));
    }
    let m = link.inertial.mass.value;
    if !m.is_finite() || m < 0.0 {
        return Err(bad(format!("<inertial><mass value> must be ≥ 0, got {m}")));
    }
    Ok(UrdfObject {
        name: robot.name.clone(),
        visual,
        collision,
        mass: (m > 0.0).then_some(m as f32),
        friction: lateral_friction(text).map_err(bad)?,
    })
}

fn urdf_robot(text: &str) -> std::result::Result<urdf_rs::Robot, String> {
    urdf_rs::read_from_string(text).map_err(|e| e.to_string())
}

/// The `value` of the first `<lateral_friction .../>` element, if any (urdf-rs skips
/// `<contact>`, so it is read here).
fn lateral_friction(text: &str) -> std::result::Result<Option<f32>, String> {
    let Some(at) = text.find("<lateral_friction") else {
        return Ok(None);
    };
    let rest = &text[at..];
    let tag = &rest[..rest.find('>').ok_or("<lateral_friction is not closed")?];
    let v = tag
        .split("value=")
        .nth(1)
        .ok_or("<lateral_friction> has no value attribute")?;
    let q = v.chars().next().filter(|c| *c == '"' || *c == '\'');
    let v = match q {
        Some(q) => v[1..].split(q).next().unwrap_or(""),
        None => "",
    };
    let f: f32 = v
        .trim()
        .parse()
        .map_err(|_| format!("<lateral_friction value=\"{v}\"> is not a number"))?;
    if !(f.is_finite() && f >= 0.0) {
        return Err(format!("<lateral_friction value> must be ≥ 0, got {f}"));
    }
    Ok(Some(f))
}
