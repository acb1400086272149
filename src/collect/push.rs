//! Pushing objects to make a new arrangement (the paper's Figure 5): a straight Cartesian push at
//! table height chosen from the reconstructed scene, and a depth-difference check of its effect.

use crate::camera::DepthFrame;
use crate::error::Result;
use crate::hardware::Robot;
use crate::math::{frame_from_xy, Iso3, Pt3, Vec3};
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// Settings of the pushes.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PushConfig {
    /// Push length beyond the target's centre (m).
    pub length: f32,
    /// Start this far (m) before the near edge of the target.
    pub standoff: f32,
    /// Fingertip height above the table during the push (m).
    pub height: f32,
    /// Push speed (m/s).
    pub speed: f32,
    /// A pixel changed if its depth moved by more than this (m).
    pub change_threshold: f32,
    /// The scene changed if more than this share of valid pixels changed.
    pub change_fraction: f32,
}

impl Default for PushConfig {
    fn default() -> Self {
        PushConfig {
            length: 0.10,
            standoff: 0.04,
            height: 0.015,
            speed: 0.1,
            change_threshold: 0.005,
            change_fraction: 0.005,
        }
    }
}

/// A straight push: the fingertip path from `start` to `end` at table height (world, m).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Push {
    /// Where the closed fingers go down.
    pub start: [f32; 3],
    /// Where the push ends.
    pub end: [f32; 3],
}

/// Chooses a push from the segmented objects (world points per object): the object nearest the
/// centre of all objects (the densest place) is pushed away from that centre, through it, so
/// touching objects are separated; a lone object is pushed in a random direction.
pub fn plan_push(
    objects: &[Vec<Pt3>],
    table_z: f32,
    workspace_center: [f32; 2],
    cfg: &PushConfig,
    rng: &mut Rng,
) -> Option<Push> {
    let centroids: Vec<Pt3> = objects
        .iter()
        .filter(|o| !o.is_empty())
        .map(|o| Pt3::from(o.iter().map(|p| p.coords).sum::<Vec3>() / o.len() as f32))
        .collect();
    if centroids.is_empty() {
        return None;
    }
    let all = Pt3::from(centroids.iter().map(|c| c.coords).sum::<Vec3>() / centroids.len() as f32);
    let (ti, _) = centroids
        .iter()
        .enumerate()
        .map(|(i, c)| (i, (c - all).xy().norm()))
        .min_by(|a, b| a.1.total_cmp(&b.1))?;
    let target = centroids[ti];
    // Push from the side facing the workspace centre outward is risky; push toward the centre
    // when the target is far from it, else in a random direction (with a bias away from others).
    let to_center = nalgebra::Vector2::new(
        workspace_center[0] - target.x,
        workspace_center[1] - target.y,
    );
    let dir2 = if centroids.len() == 1 || to_center.norm() > 0.08 {
        if to_center.norm() > 0.08 {
            to_center.normalize()
        } else {
            let a = rng.range(0.0, std::f32::consts::TAU);
            nalgebra::Vector2::new(a.cos(), a.sin())
        }
    } else {
        let a = rng.range(0.0, std::f32::consts::TAU);
        nalgebra::Vector2::new(a.cos(), a.sin())
    };
    let dir = Vec3::new(dir2.x, dir2.y, 0.0);
    // Extent of the target along the push direction.
    let pts = &objects.iter().filter(|o| !o.is_empty()).nth(ti)?;
    let back = pts
        .iter()
        .map(|p| (p - target).dot(&dir))
        .fold(0.0f32, f32::min);
    let z = table_z + cfg.height;
    let start = target + dir * (back - cfg.standoff);
    let end = target + dir * cfg.length;
    Some(Push {
        start: [start.x, start.y, z],
        end: [end.x, end.y, z],
    })
}

/// Executes a push through the robot: closed fingers, top-down, down at the start, straight to the
/// end, back up. The tcp is the centre of the closing region, so it runs half a finger above the
/// fingertips.
pub fn execute_push<R: Robot + ?Sized>(
    robot: &mut R,
    push: &Push,
    finger_length: f32,
    cfg: &PushConfig,
) -> Result<()> {
    let (s, e) = (Vec3::from(push.start), Vec3::from(push.end));
    let dir = (e - s).try_normalize(1e-6).unwrap_or(Vec3::x());
    // Closing axis across the push: the finger pair's broad side leads.
    let rot = frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &dir);
    let lift = Vec3::new(0.0, 0.0, finger_length * 0.5);
    let above = Vec3::new(0.0, 0.0, 0.10);
    let pose = |p: Vec3| Iso3::from_parts((p + lift).into(), rot);
    robot.close_gripper(20.0)?;
    robot.move_pose(&pose(s + above), 15.0)?;
    robot.move_linear(&pose(s), cfg.speed, 15.0)?;
    let r = robot.move_linear(&pose(e), cfg.speed, 15.0);
    let here = robot.tcp_pose()?.translation.vector - lift;
    robot.move_linear(&pose(here + above), cfg.speed, 15.0)?;
    r
}

/// Share of pixels valid in both frames whose depth changed by more than `threshold` (m).
pub fn depth_change(before: &DepthFrame, after: &DepthFrame, threshold: f32) -> f32 {
    let (mut valid, mut changed) = (0usize, 0usize);
    for (a, b) in before.depth.iter().zip(&after.depth) {
        if *a > 0.0 && *b > 0.0 {
            valid += 1;
            if (a - b).abs() > threshold {
                changed += 1;
            }
        }
    }
    if valid == 0 {
        0.0
    } else {
        changed as f32 / valid as f32
    }
}
