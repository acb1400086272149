//! Conversion of single URDF elements (poses, geometry, inertials, links, joints) into the
//! model's types, each rejecting what the model cannot represent with a message naming it.

use std::collections::HashMap;

use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};

use super::mesh_link::MeshResolver;
use super::model::*;
use crate::math::{Iso3, Vec3};

/// A URDF pose (xyz, fixed-axis roll-pitch-yaw) as a rigid transform.
pub(super) fn iso(p: &urdf_rs::Pose) -> Iso3 {
    let [x, y, z] = *p.xyz;
    let [r, pi, ya] = *p.rpy;
    Iso3::from_parts(
        Translation3::new(x as f32, y as f32, z as f32),
        UnitQuaternion::from_euler_angles(r, pi, ya).cast::<f32>(),
    )
}

/// Whether a URDF pose has only finite values.
pub(super) fn finite(p: &urdf_rs::Pose) -> bool {
    p.xyz.iter().chain(p.rpy.iter()).all(|v| v.is_finite())
}

/// A URDF geometry as shapes: one primitive, or a collision mesh's convex pieces (a visual
/// mesh is checked, not read: nothing uses it); capsules are rejected.
pub(super) fn shapes(
    g: &urdf_rs::Geometry,
    what: &str,
    meshes: &MeshResolver,
    collision: bool,
) -> std::result::Result<Vec<Shape>, String> {
    if let urdf_rs::Geometry::Mesh { filename, scale } = g {
        let scale = scale.map_or([1.0; 3], |s| [s[0] as f32, s[1] as f32, s[2] as f32]);
        let fail = |e: String| format!("{what}: {e}");
        if !collision {
            meshes.check(filename).map_err(fail)?;
            return Ok(vec![]);
        }
        let pieces = meshes.pieces(filename, scale).map_err(fail)?;
        return Ok(pieces
            .into_iter()
            .map(|points| Shape::Convex { points })
            .collect());
    }
    shape(g, what).map(|s| vec![s])
}

/// A URDF primitive geometry as a shape; meshes and capsules are rejected.
fn shape(g: &urdf_rs::Geometry, what: &str) -> std::result::Result<Shape, String> {
    let positive = |v: f64, field: &str| {
        if v.is_finite() && v > 0.0 {
            Ok(v as f32)
        } else {
            Err(format!("{what}: {field} must be positive, got {v}"))
        }
    };
    match g {
        urdf_rs::Geometry::Box { size } => Ok(Shape::Box {
            half_extents: Vec3::new(
                positive(size[0], "box size x")? * 0.5,
                positive(size[1], "box size y")? * 0.5,
                positive(size[2], "box size z")? * 0.5,
            ),
        }),
        urdf_rs::Geometry::Cylinder { radius, length } => Ok(Shape::Cylinder {
            radius: positive(*radius, "cylinder radius")?,
            half_length: positive(*length, "cylinder length")? * 0.5,
        }),
        urdf_rs::Geometry::Sphere { radius } => Ok(Shape::Sphere {
            radius: positive(*radius, "sphere radius")?,
        }),
        urdf_rs::Geometry::Capsule { .. } => Err(format!(
            "{what}: capsule is not supported (use box, cylinder or sphere)"
        )),
        urdf_rs::Geometry::Mesh { filename, .. } => Err(format!(
            "{what}: mesh `{filename}` where a primitive was expected"
        )),
    }
}

/// A link's mass properties, checked to be physical; `None` for a massless frame link.
pub(super) fn inertial(l: &urdf_rs::Link) -> std::result::Result<Option<Inertial>, String> {
    let i = &l.inertial.inertia;
    let m = Matrix3::new(
        i.ixx, i.ixy, i.ixz, i.ixy, i.iyy, i.iyz, i.ixz, i.iyz, i.izz,
    );
    let mass = l.inertial.mass.value;
    // Mass 0 is a frame link, whatever inertia it states (pybullet's Panda has such links).
    if mass == 0.0 {
        return Ok(None);
    }
    let name = &l.name;
    if !(mass.is_finite() && mass > 0.0) {
        return Err(format!("link `{name}`: mass must be positive, got {mass}"));
    }
    if !finite(&l.inertial.origin) || m.iter().any(|v| !v.is_finite()) {
        return Err(format!("link `{name}`: inertial has a non-finite value"));
    }
    let eig = m.symmetric_eigenvalues();
    let (a, b, c) = (eig[0], eig[1], eig[2]);
    let tol = 1e-9 * (a.abs() + b.abs() + c.abs());
    if a <= 0.0 || b <= 0.0 || c <= 0.0 || a + b < c - tol || a + c < b - tol || b + c < a - tol {
        return Err(format!(
            "link `{name}`: inertia tensor is not physical (principal moments {a:.3e}, {b:.3e}, {c:.3e} must be positive and satisfy the triangle inequality)"
        ));
    }
    Ok(Some(Inertial {
        mass: mass as f32,
        com: iso(&l.inertial.origin),
        inertia: m.cast::<f32>(),
    }))
}

/// Collision or visual elements as placed primitives.
pub(super) fn primitives<'a>(
    items: impl Iterator<
        Item = (
            Option<&'a String>,
            &'a urdf_rs::Pose,
            &'a urdf_rs::Geometry,
            [f32; 4],
        ),
    >,
    link: &str,
    what: &str,
    meshes: &MeshResolver,
) -> std::result::Result<Vec<Primitive>, String> {
    let mut out = vec![];
    for (k, (name, origin, geometry, rgba)) in items.enumerate() {
        let label = format!("link `{link}` {what} {k}");
        if !finite(origin) {
            return Err(format!("{label}: origin has a non-finite value"));
        }
        for shape in shapes(geometry, &label, meshes, what == "collision")? {
            out.push(Primitive {
                name: name.cloned(),
                origin: iso(origin),
                shape,
                rgba,
            });
        }
    }
    Ok(out)
}

/// Colour of visuals without a material colour.
const GREY: [f32; 4] = [0.6, 0.6, 0.6, 1.0];

/// A URDF link (visual colours resolved through the robot-level materials).
pub(super) fn link(
    l: &urdf_rs::Link,
    materials: &HashMap<String, [f32; 4]>,
    meshes: &MeshResolver,
) -> std::result::Result<Link, String> {
    let collisions = primitives(
        l.collision
            .iter()
            .map(|c| (c.name.as_ref(), &c.origin, &c.geometry, GREY)),
        &l.name,
        "collision",
        meshes,
    )?;
    let visuals = primitives(
        l.visual.iter().map(|v| {
            let rgba = v
                .material
                .as_ref()
                .and_then(|m| {
                    m.color
                        .as_ref()
                        .map(|c| c.rgba.map(|x| x as f32))
                        .or_else(|| materials.get(&m.name).copied())
                })
                .unwrap_or(GREY);
            (v.name.as_ref(), &v.origin, &v.geometry, rgba)
        }),
        &l.name,
        "visual",
        meshes,
    )?;
    Ok(Link {
        name: l.name.clone(),
        parent_joint: None,
        inertial: inertial(l)?,
        collisions,
        visuals,
    })
}

/// A URDF joint, with its type, axis and limits checked.
pub(super) fn joint(j: &urdf_rs::Joint) -> std::result::Result<Joint, String> {
    let name = &j.name;
    let continuous = j.joint_type == urdf_rs::JointType::Continuous;
    let kind = match j.joint_type {
        urdf_rs::JointType::Revolute | urdf_rs::JointType::Continuous => JointKind::Revolute,
        urdf_rs::JointType::Prismatic => JointKind::Prismatic,
        urdf_rs::JointType::Fixed => JointKind::Fixed,
        ref other => {
            return Err(format!(
            "joint `{name}`: type {other:?} is not supported (only revolute, continuous, prismatic and fixed)"
        ))
        }
    };
    if !finite(&j.origin) {
        return Err(format!("joint `{name}`: origin has a non-finite value"));
    }
    let (axis, limits) = if kind == JointKind::Fixed {
        (
            Vec3::zeros(),
            JointLimits {
                lower: 0.0,
                upper: 0.0,
                velocity: 0.0,
                effort: 0.0,
            },
        )
    } else {
        let a = Vector3::from(*j.axis.xyz);
        let n = a.norm();
        if !n.is_finite() || n < 1e-9 {
            return Err(format!(
                "joint `{name}`: axis {:?} is not a direction",
                *j.axis.xyz
            ));
        }
        let mut l = j.limit.clone();
        if continuous {
            // A continuous joint turns freely; ±2π covers every angle twice, which IK needs.
            (l.lower, l.upper) = (-std::f64::consts::TAU, std::f64::consts::TAU);
        }
        if !(l.lower.is_finite() && l.upper.is_finite() && l.lower < l.upper) {
            return Err(format!(
                "joint `{name}`: bad limits: lower {} must be below upper {} (is <limit> missing?)",
                l.lower, l.upper
            ));
        }
        if !(l.velocity.is_finite() && l.velocity > 0.0 && l.effort.is_finite() && l.effort > 0.0) {
            return Err(format!(
                "joint `{name}`: bad limits: velocity {} and effort {} must be positive",
                l.velocity, l.effort
            ));
        }
        let limits = JointLimits {
            lower: l.lower as f32,
            upper: l.upper as f32,
            velocity: l.velocity as f32,
            effort: l.effort as f32,
        };
        ((a / n).cast::<f32>(), limits)
    };
    let mimic = j.mimic.as_ref().map(|m| Mimic {
        joint: m.joint.clone(),
        multiplier: m.multiplier.unwrap_or(1.0) as f32,
        offset: m.offset.unwrap_or(0.0) as f32,
    });
    Ok(Joint {
        name: name.clone(),
        kind,
        parent: j.parent.link.clone(),
        child: j.child.link.clone(),
        origin: iso(&j.origin),
        axis,
        limits,
        mimic,
    })
}
