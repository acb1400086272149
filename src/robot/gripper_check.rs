//! Measuring the URDF's gripper in the grasp (tcp) frame and checking it against a
//! [`GripperGeometry`], so sampling, crops and the simulator agree with the robot.

use super::model::*;
use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::{GraspBox, GripperGeometry};

/// Largest difference in metres between the URDF and a geometry that still passes the check.
pub const GRIPPER_TOLERANCE: f32 = 1e-4;

/// Axis-aligned bounds, in frame `t` coordinates, of a primitive placed at `t_frame_shape`.
fn bounds(t_frame_shape: &Iso3, shape: &Shape) -> GraspBox {
    let he = match *shape {
        Shape::Box { half_extents } => half_extents,
        Shape::Cylinder {
            radius,
            half_length,
        } => Vec3::new(radius, radius, half_length),
        Shape::Sphere { radius } => Vec3::repeat(radius),
    };
    let r = t_frame_shape.rotation.to_rotation_matrix();
    let ext = r.matrix().abs() * he;
    let c = Pt3::from(t_frame_shape.translation.vector);
    GraspBox {
        min: c - ext,
        max: c + ext,
    }
}

/// Whether a rotation maps the axes onto the axes (a signed permutation), within `tol`.
fn axis_aligned(t: &Iso3, tol: f32) -> bool {
    t.rotation
        .to_rotation_matrix()
        .matrix()
        .iter()
        .all(|v| v.abs() < tol || (v.abs() - 1.0).abs() < tol)
}

/// `T_hand_link` of a finger link at joint position `q`.
fn finger_frame(model: &RobotModel, which: usize, q: f32) -> Iso3 {
    model.finger_joints()[which].transform(q)
}

/// Bounds in the tcp frame of all collision primitives of finger `which` at position `q`.
fn finger_bounds(model: &RobotModel, which: usize, q: f32) -> GraspBox {
    let link = model
        .link(&model.finger_joints()[which].child)
        .expect("validated at load");
    let t = model.t_hand_tcp.inverse() * finger_frame(model, which, q);
    let mut b = GraspBox {
        min: Pt3::new(f32::MAX, f32::MAX, f32::MAX),
        max: Pt3::new(f32::MIN, f32::MIN, f32::MIN),
    };
    for p in &link.collisions {
        let pb = bounds(&(t * p.origin), &p.shape);
        b.min = b.min.inf(&pb.min);
        b.max = b.max.sup(&pb.max);
    }
    b
}

/// Opening between the inner finger faces along the tcp's y axis for finger positions `ql`, `qr`.
pub(super) fn opening_at(model: &RobotModel, ql: f32, qr: f32) -> f32 {
    let (a, b) = (finger_bounds(model, 0, ql), finger_bounds(model, 1, qr));
    if a.center().y > b.center().y {
        a.min.y - b.max.y
    } else {
        b.min.y - a.max.y
    }
}

impl RobotModel {
    /// Finger positions `[left, right]` at full opening (the right one from its `<mimic>`).
    pub fn open_finger_positions(&self) -> [f32; 2] {
        let [l, r] = self.finger_joints();
        let ql = l.limits.upper;
        let qr = match &r.mimic {
            Some(m) => m.multiplier * ql + m.offset,
            None => r.limits.upper,
        };
        [ql, qr]
    }

    /// Finger joint positions `[left, right]` that give an opening of `width` metres between
    /// the inner faces, clamped into the finger limits.
    pub fn finger_positions_for_width(&self, width: f32) -> [f32; 2] {
        let [l, r] = self.finger_joints();
        let [ql, qr] = self.open_finger_positions();
        let closing = (self.max_opening() - width.max(0.0)) * 0.5;
        // Each finger joint moves its inner face along the closing axis one to one.
        [
            (ql - closing).clamp(l.limits.lower, l.limits.upper),
            (qr - closing).clamp(r.limits.lower, r.limits.upper),
        ]
    }

    /// The gripper as the URDF builds it, measured in the tcp frame at full opening: each finger
    /// and the hand's `palm` collision must be one box aligned with the tcp axes.
    pub fn gripper_geometry(&self) -> Result<GripperGeometry> {
        let bad = |msg: String| Error::invalid(format!("gripper of {}", self.source), msg);
        let [ql, qr] = self.open_finger_positions();
        let mut fingers = Vec::new();
        for (which, q) in [(0, ql), (1, qr)] {
            let link = self
                .link(&self.finger_joints()[which].child)
                .expect("validated at load");
            let t = self.t_hand_tcp.inverse() * finger_frame(self, which, q);
            match link.collisions.as_slice() {
                [p] if matches!(p.shape, Shape::Box { .. }) && axis_aligned(&(t * p.origin), 1e-4) => {
                    fingers.push(bounds(&(t * p.origin), &p.shape))
                }
                _ => {
                    return Err(bad(format!(
                        "finger link `{}` must have exactly one collision box aligned with the tcp axes",
                        link.name
                    )))
                }
            }
        }
        let hand = &self.links[self.hand];
        let boxes: Vec<&Primitive> = hand
            .collisions
            .iter()
            .filter(|p| matches!(p.shape, Shape::Box { .. }))
            .collect();
        let palm = boxes
            .iter()
            .find(|p| p.name.as_deref() == Some("palm"))
            .or(if boxes.len() == 1 {
                boxes.first()
            } else {
                None
            })
            .ok_or_else(|| {
                bad(format!(
                    "link `{HAND_LINK}` has no collision box named `palm`"
                ))
            })?;
        let t_tcp_palm = self.t_hand_tcp.inverse() * palm.origin;
        if !axis_aligned(&t_tcp_palm, 1e-4) {
            return Err(bad("the palm box is not aligned with the tcp axes".into()));
        }
        let palm = bounds(&t_tcp_palm, &palm.shape);
        let (lo, hi) = if fingers[0].center().y < fingers[1].center().y {
            (fingers[0], fingers[1])
        } else {
            (fingers[1], fingers[0])
        };
        let size = |b: &GraspBox| b.max - b.min;
        Ok(GripperGeometry {
            max_opening: hi.min.y - lo.max.y,
            finger_length: size(&lo).x,
            finger_width: size(&lo).z,
            finger_thickness: size(&lo).y,
            palm_depth: size(&palm).x,
            palm_width: size(&palm).z,
        })
    }

    /// Checks that the URDF's gripper matches `g` (dimensions and placement relative to the tcp,
    /// within [`GRIPPER_TOLERANCE`]); the error names the first mismatching dimension.
    pub fn check_gripper(&self, g: &GripperGeometry) -> Result<()> {
        let bad = |msg: String| Error::invalid(format!("gripper of {}", self.source), msg);
        let m = self.gripper_geometry()?;
        let dims = [
            ("max_opening", m.max_opening, g.max_opening),
            ("finger_length", m.finger_length, g.finger_length),
            ("finger_width", m.finger_width, g.finger_width),
            ("finger_thickness", m.finger_thickness, g.finger_thickness),
            ("palm_depth", m.palm_depth, g.palm_depth),
            ("palm_width", m.palm_width, g.palm_width),
        ];
        for (name, urdf, geom) in dims {
            if (urdf - geom).abs() > GRIPPER_TOLERANCE {
                return Err(bad(format!(
                    "{name}: URDF has {urdf:.4} m, the gripper geometry {geom:.4} m"
                )));
            }
        }
        // Placement: both fingers (in either order) and the palm where the geometry puts them.
        let [ql, qr] = self.open_finger_positions();
        let mut urdf_fingers = [finger_bounds(self, 0, ql), finger_bounds(self, 1, qr)];
        urdf_fingers.sort_by(|a, b| a.center().y.total_cmp(&b.center().y));
        let near = |a: &GraspBox, b: &GraspBox| {
            (a.min - b.min).abs().max() <= GRIPPER_TOLERANCE
                && (a.max - b.max).abs().max() <= GRIPPER_TOLERANCE
        };
        for (u, e) in urdf_fingers.iter().zip(g.fingers(g.max_opening).iter()) {
            if !near(u, e) {
                return Err(bad(format!(
                    "finger placement: a finger spans {:?}..{:?} in the tcp frame, the geometry puts it at {:?}..{:?} (is the tcp at the centre of the closing region?)",
                    u.min.coords.as_slice(),
                    u.max.coords.as_slice(),
                    e.min.coords.as_slice(),
                    e.max.coords.as_slice()
                )));
            }
        }
        let hand = &self.links[self.hand];
        let palm = hand
            .collisions
            .iter()
            .find(|p| p.name.as_deref() == Some("palm"))
            .or_else(|| {
                hand.collisions
                    .iter()
                    .find(|p| matches!(p.shape, Shape::Box { .. }))
            })
            .expect("found by gripper_geometry");
        let u = bounds(&(self.t_hand_tcp.inverse() * palm.origin), &palm.shape);
        let e = g.palm();
        if !near(&u, &e) {
            return Err(bad(format!(
                "palm placement: the palm spans {:?}..{:?} in the tcp frame, the geometry puts it at {:?}..{:?}",
                u.min.coords.as_slice(),
                u.max.coords.as_slice(),
                e.min.coords.as_slice(),
                e.max.coords.as_slice()
            )));
        }
        Ok(())
    }
}
