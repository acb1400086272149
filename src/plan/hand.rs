//! The hand against the view: its collision boxes, hits, and how much of a finger's volume
//! the view has not seen.

use crate::camera::DepthFrame;
use crate::grasp::Cloud;
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::GraspBox;
use crate::robot::{GripperGeometry, RobotModel};

/// The hand's collision boxes in the grasp frame at opening `opening`: the two fingers, the palm
/// (from [`GripperGeometry`]) and the rest of the hand and flange link (camera bracket and
/// housing, flange cylinder), taken from the robot model's collision primitives, grown by
/// `margin` except on the faces towards the object.
pub fn hand_boxes(
    model: &RobotModel,
    gripper: &GripperGeometry,
    opening: f32,
    margin: f32,
) -> Vec<GraspBox> {
    let mut boxes = gripper.boxes(opening).to_vec();
    let t_tcp_hand = model.t_hand_tcp().inverse();
    let mut add = |t_tcp_link: Iso3, link: Option<&crate::robot::Link>| {
        for prim in link.map(|l| l.collisions.as_slice()).unwrap_or_default() {
            let (c, h) = prim.shape.local_box();
            let t = t_tcp_link * prim.origin * Iso3::translation(c.x, c.y, c.z);
            let (mut lo, mut hi) = (Vec3::repeat(f32::INFINITY), Vec3::repeat(f32::NEG_INFINITY));
            for k in 0..8 {
                let c = Vec3::new(
                    if k & 1 == 0 { -h.x } else { h.x },
                    if k & 2 == 0 { -h.y } else { h.y },
                    if k & 4 == 0 { -h.z } else { h.z },
                );
                let p = t * Pt3::from(c);
                lo = lo.inf(&p.coords);
                hi = hi.sup(&p.coords);
            }
            boxes.push(GraspBox {
                min: lo.into(),
                max: hi.into(),
            });
        }
    };
    let hand = model.link(model.hand_link());
    // The palm primitive is the gripper geometry's palm; the fingers are separate links.
    add(t_tcp_hand, hand);
    add(
        t_tcp_hand * model.t_link7_hand().inverse(),
        model.link(model.last_arm_link()),
    );
    // Every box grows by `margin`, except the faces towards the object: the fingers' inner
    // faces (their clearance is the opening margin) and the palm's front (the candidate sampler
    // puts it as deep as the view allows).
    for (i, b) in boxes.iter_mut().enumerate() {
        let (lo, hi) = (b.min, b.max);
        b.min -= Vec3::repeat(margin);
        b.max += Vec3::repeat(margin);
        match i {
            0 => b.max.y = hi.y,
            1 => b.min.y = lo.y,
            2 => b.max.x = hi.x,
            _ => {}
        }
    }
    boxes
}

/// Why the hand at `pose` collides with the view: a box holding at least `min_points` points
/// of `cloud`; `None` when clear.
pub fn hand_hit(
    cloud: &Cloud,
    pose: &Iso3,
    boxes: &[GraspBox],
    min_points: usize,
) -> Option<&'static str> {
    for (i, b) in boxes.iter().enumerate() {
        let mut n = 0;
        cloud.visit_box(pose, b, |_, _| n += 1);
        if n >= min_points.max(1) {
            return Some(match i {
                0 | 1 => "a finger hits the view's points",
                2 => "the palm hits the view's points",
                _ => "the wrist or camera hits the view's points",
            });
        }
    }
    None
}

/// The fraction of the box `b` (grasp frame, at `pose`) above `table_z` + 5 mm that the frame
/// has not seen: behind a surface it saw (by more than 5 mm), outside the image, or where it
/// has no return; the robot's own hand (returns nearer than 0.2 m) hides what is behind it.
/// Sampled on a 5 × 2 × 3 grid.
pub fn unseen_fraction(frame: &DepthFrame, pose: &Iso3, b: &GraspBox, table_z: Option<f32>) -> f32 {
    let k = &frame.intrinsics;
    let inv = frame.t_world_cam.inverse();
    let (mut n, mut unseen) = (0usize, 0usize);
    let steps = [5usize, 2, 3];
    for i in 0..steps[0] {
        for j in 0..steps[1] {
            for l in 0..steps[2] {
                let f = |s: usize, t: usize| (t as f32 + 0.5) / s as f32;
                let q = Pt3::new(
                    b.min.x + (b.max.x - b.min.x) * f(steps[0], i),
                    b.min.y + (b.max.y - b.min.y) * f(steps[1], j),
                    b.min.z + (b.max.z - b.min.z) * f(steps[2], l),
                );
                let w = pose * q;
                if table_z.is_some_and(|tz| w.z < tz + 0.005) {
                    continue;
                }
                n += 1;
                let c = inv * w;
                if c.z <= 0.0 {
                    unseen += 1;
                    continue;
                }
                let u = (k.fx * c.x / c.z + k.cx).round();
                let v = (k.fy * c.y / c.z + k.cy).round();
                if u < 0.0 || v < 0.0 || u >= k.width as f32 || v >= k.height as f32 {
                    unseen += 1;
                    continue;
                }
                let d = frame.depth[v as usize * k.width as usize + u as usize];
                if d <= 0.2 || d < c.z - 0.005 {
                    unseen += 1;
                }
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        unseen as f32 / n as f32
    }
}
