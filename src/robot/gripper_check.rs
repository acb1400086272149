//! Measuring the URDF's gripper in the grasp (tcp) frame and checking it against a
//! [`GripperGeometry`], so sampling, crops and the simulator agree with the robot.

use super::model::*;
use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::{GraspBox, GripperGeometry};

/// Largest difference in metres between the URDF and a geometry that still passes the check.
pub const GRIPPER_TOLERANCE: f32 = 1e-4;

/// Points whose bounding box in any frame contains the primitive's (box and cylinder: the
/// corners of their box; a convex piece: its points).
fn hull_points(shape: &Shape) -> Vec<Vec3> {
    if let Shape::Convex { points } = shape {
        return points.iter().map(|p| Vec3::from(*p)).collect();
    }
    let (c, h) = shape.local_box();
    (0..8)
        .map(|k| {
            c + Vec3::new(
                if k & 1 == 0 { -h.x } else { h.x },
                if k & 2 == 0 { -h.y } else { h.y },
                if k & 4 == 0 { -h.z } else { h.z },
            )
        })
        .collect()
}

/// Axis-aligned bounds, in frame `t`'s coordinates, of primitives placed by `t * origin`.
fn bounds<'a>(t: &Iso3, prims: impl IntoIterator<Item = &'a Primitive>) -> Option<GraspBox> {
    let mut b: Option<GraspBox> = None;
    for p in prims {
        for v in hull_points(&p.shape) {
            let q = t * p.origin * Pt3::from(v);
            let bb = b.get_or_insert(GraspBox { min: q, max: q });
            bb.min = bb.min.inf(&q);
            bb.max = bb.max.sup(&q);
        }
    }
    b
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
    bounds(&t, &link.collisions).expect("fingers have collisions (validated at load)")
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

/// Cosine below which two directions count as different.
const SAME_DIRECTION: f32 = 0.999;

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

    /// The grasp frame `T_hand_grasp` and the gripper, measured from the finger and hand
    /// collision geometry at full opening: x = the hand's z (approach), y = the left finger's
    /// opening direction, origin at the centre of the closing region (between the inner finger
    /// faces, from the palm's front to the fingertips). The palm is the hand's collision named
    /// `palm`, else all of the hand's collisions.
    pub(super) fn measure_gripper(&self) -> std::result::Result<(Iso3, GripperGeometry), String> {
        let [fl, fr] = self.finger_joints();
        let dir = |j: &Joint| j.origin.rotation * j.axis;
        let (dl, dr) = (dir(fl), dir(fr));
        let approach = Vec3::z();
        for (j, d) in [(fl, dl), (fr, dr)] {
            if d.dot(&approach).abs() > 1.0 - SAME_DIRECTION {
                return Err(format!(
                    "finger joint `{}` moves along {:?} in the hand frame: it must move across the hand's z (approach) axis",
                    j.name,
                    d.as_slice()
                ));
            }
        }
        if dl.dot(&dr) > -SAME_DIRECTION {
            return Err(format!(
                "finger joints `{}` and `{}` open along {:?} and {:?} in the hand frame: a parallel gripper's fingers open in opposite directions",
                fl.name,
                fr.name,
                dl.as_slice(),
                dr.as_slice()
            ));
        }
        let y = (dl - approach * dl.dot(&approach)).normalize();
        let rot = crate::math::frame_from_xy(&approach, &y);
        let t_rot = Iso3::from_parts(nalgebra::Translation3::identity(), rot);
        let [ql, qr] = self.open_finger_positions();
        let inv = t_rot.inverse();
        let finger = |which: usize, q: f32| {
            let link = self
                .link(&self.finger_joints()[which].child)
                .expect("validated at load");
            bounds(&(inv * finger_frame(self, which, q)), &link.collisions)
                .expect("fingers have collisions (validated at load)")
        };
        let (left, right) = (finger(0, ql), finger(1, qr));
        let hand = &self.links[self.hand];
        let named: Vec<&Primitive> = hand
            .collisions
            .iter()
            .filter(|p| p.name.as_deref() == Some("palm"))
            .collect();
        let palm = if named.is_empty() {
            bounds(&inv, &hand.collisions)
        } else {
            bounds(&inv, named)
        }
        .ok_or_else(|| {
            format!(
                "hand link `{}` has no collision geometry (the palm)",
                hand.name
            )
        })?;
        let tip = left.max.x.min(right.max.x);
        let front = palm.max.x;
        let finger_length = tip - front;
        if finger_length <= 0.0 {
            return Err(format!(
                "the fingertips (at {tip:.4} m along the approach axis) do not reach past the palm's front ({front:.4} m)"
            ));
        }
        let opening = left.min.y - right.max.y;
        if opening <= 0.0 {
            return Err(format!(
                "at full opening the fingers overlap by {:.4} m along the closing axis",
                -opening
            ));
        }
        let size = |b: &GraspBox| b.max - b.min;
        let centre = Vec3::new(
            0.5 * (front + tip),
            0.5 * (left.min.y + right.max.y),
            0.25 * (left.min.z + left.max.z + right.min.z + right.max.z),
        );
        let geometry = GripperGeometry {
            max_opening: opening,
            finger_length,
            finger_width: size(&left).z.min(size(&right).z),
            finger_thickness: size(&left).y.min(size(&right).y),
            palm_depth: size(&palm).x,
            palm_width: size(&palm).z,
        };
        let t_hand_grasp = Iso3::from_parts((rot * centre).into(), rot);
        Ok((t_hand_grasp, geometry))
    }

    /// Checks that the URDF's gripper matches `g` within [`GRIPPER_TOLERANCE`]; the error names
    /// the first mismatching dimension.
    pub fn check_gripper(&self, g: &GripperGeometry) -> Result<()> {
        let bad = |msg: String| Error::invalid(format!("gripper of {}", self.source), msg);
        match self.gripper.first_difference(g, 6, GRIPPER_TOLERANCE) {
            Some((name, urdf, geom)) => Err(bad(format!(
                "{name}: URDF has {urdf:.4} m, the gripper geometry {geom:.4} m"
            ))),
            None => Ok(()),
        }
    }
}
