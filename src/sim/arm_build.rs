//! Turns a [`RobotModel`] into the rigid links and joints of a rapier multibody: fixed joints
//! are folded into their parent body, each moving joint becomes a motorised multibody joint.

use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::{JointKind as ModelJointKind, RobotModel, Shape};
use crate::sim::world::{JointBuild, JointKind, LinkBuild};
use rapier3d::parry::shape::SharedShape;

/// The arm as bodies (root first) and joints, plus, for every URDF link, the body it belongs to
/// and its pose in that body.
pub struct ArmBuild {
    /// Rigid bodies; 0 is the fixed base.
    pub links: Vec<LinkBuild>,
    /// One joint per non-root body: arm joints first (chain order), then the two fingers.
    pub joints: Vec<JointBuild>,
    /// For each URDF link (model order): (body index, `T_body_link`).
    pub link_bodies: Vec<(usize, Iso3)>,
}

/// Builds the bodies and joints of the model: the arm joints (6 or 7) in chain order, then the
/// left and right finger (so for a 7-DOF arm body 8 carries the hand, bodies 9 and 10 the
/// fingers).
pub fn arm_build(model: &RobotModel) -> Result<ArmBuild> {
    let links = model.links();
    let joints = model.joints();
    let mut link_bodies: Vec<Option<(usize, Iso3)>> = vec![None; links.len()];
    let mut bodies: Vec<LinkBuild> = vec![];
    let mut out_joints: Vec<JointBuild> = vec![];
    let root = links
        .iter()
        .position(|l| l.parent_joint.is_none())
        .ok_or_else(|| Error::invalid("robot model", "no root link"))?;
    bodies.push(LinkBuild {
        name: links[root].name.clone(),
        inertials: vec![],
        shapes: vec![],
    });
    link_bodies[root] = Some((0, Iso3::identity()));
    // Joints in the model are ordered parent before child; keep resolving until all links placed.
    let mut pending: Vec<usize> = (0..joints.len()).collect();
    let order_arm: Vec<String> = model.arm_joint_names();
    pending.sort_by_key(|&j| {
        order_arm
            .iter()
            .position(|n| *n == joints[j].name)
            .unwrap_or(usize::MAX)
    });
    let mut guard = 0;
    while !pending.is_empty() {
        guard += 1;
        if guard > joints.len() + 2 {
            return Err(Error::invalid(
                "robot model",
                "joint tree is not connected to the root",
            ));
        }
        let mut rest = vec![];
        for &ji in &pending {
            let j = &joints[ji];
            let parent = links
                .iter()
                .position(|l| l.name == j.parent)
                .ok_or_else(|| {
                    Error::invalid(
                        "robot model",
                        format!("joint {} has unknown parent {}", j.name, j.parent),
                    )
                })?;
            let child = links
                .iter()
                .position(|l| l.name == j.child)
                .ok_or_else(|| {
                    Error::invalid(
                        "robot model",
                        format!("joint {} has unknown child {}", j.name, j.child),
                    )
                })?;
            let Some((pb, t_pb_parent)) = link_bodies[parent] else {
                rest.push(ji);
                continue;
            };
            match j.kind {
                ModelJointKind::Fixed => link_bodies[child] = Some((pb, t_pb_parent * j.origin)),
                ModelJointKind::Revolute | ModelJointKind::Prismatic => {
                    bodies.push(LinkBuild {
                        name: links[child].name.clone(),
                        inertials: vec![],
                        shapes: vec![],
                    });
                    let body = bodies.len() - 1;
                    link_bodies[child] = Some((body, Iso3::identity()));
                    let kind = if j.kind == ModelJointKind::Revolute {
                        JointKind::Revolute
                    } else {
                        JointKind::Prismatic
                    };
                    out_joints.push(JointBuild {
                        parent: pb,
                        origin: t_pb_parent * j.origin,
                        axis: j.axis,
                        kind,
                        limits: [j.limits.lower, j.limits.upper],
                        max_effort: j.limits.effort,
                    });
                }
            }
        }
        pending = rest;
    }
    let link_bodies: Vec<(usize, Iso3)> = link_bodies
        .into_iter()
        .map(|b| b.expect("all links placed"))
        .collect();
    for (li, l) in links.iter().enumerate() {
        let (b, t_b_l) = link_bodies[li];
        if let Some(inertial) = &l.inertial {
            bodies[b]
                .inertials
                .push((inertial.mass, t_b_l * inertial.com, inertial.inertia));
        }
        for p in &l.collisions {
            let shape = match &p.shape {
                Shape::Box { half_extents } => {
                    SharedShape::cuboid(half_extents.x, half_extents.y, half_extents.z)
                }
                Shape::Sphere { radius } => SharedShape::ball(*radius),
                Shape::Convex { points } => {
                    let pts: Vec<_> = points
                        .iter()
                        .map(|v| rapier3d::math::Vector::new(v[0], v[1], v[2]))
                        .collect();
                    SharedShape::convex_hull(&pts).ok_or_else(|| {
                        Error::invalid(
                            format!("link `{}`", l.name),
                            "a collision mesh piece has no volume (flat or too few points)",
                        )
                    })?
                }
                Shape::Cylinder {
                    radius,
                    half_length,
                } => {
                    // rapier cylinders run along y; URDF ones along z.
                    let rot = Iso3::rotation(crate::math::Vec3::x() * std::f32::consts::FRAC_PI_2);
                    bodies[b].shapes.push((
                        t_b_l * p.origin * rot,
                        SharedShape::cylinder(*half_length, *radius),
                    ));
                    continue;
                }
            };
            bodies[b].shapes.push((t_b_l * p.origin, shape));
        }
    }
    let dof = model.dof();
    if out_joints.len() != dof + 2 {
        return Err(Error::invalid(
            "robot model",
            format!(
                "expected {dof} arm joints and 2 finger joints, found {} moving joints",
                out_joints.len()
            ),
        ));
    }
    Ok(ArmBuild {
        links: bodies,
        joints: out_joints,
        link_bodies,
    })
}
