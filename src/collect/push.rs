//! Pushing objects to make a new arrangement (the paper's Figure 5): a straight Cartesian push at
//! table height chosen from the reconstructed scene, and a depth-difference check of its effect.

use crate::camera::DepthFrame;
use crate::error::Result;
use crate::hardware::moves::move_in_steps;
use crate::hardware::Robot;
use crate::math::{frame_from_xy, Iso3, Pt3, Vec3};
use crate::rng::Rng;
use crate::robot::RobotModel;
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
    /// Distances (xy, m) from the robot base at which push starts and ends are reachable
    /// top-down at table height (tried first).
    pub reach: [f32; 2],
    /// Push directions considered through the target.
    pub directions: usize,
    /// Candidates tried, best first, until the arm executes one.
    pub attempts: usize,
    /// Clearance (xy, m) wanted between the push start and every object point.
    pub clearance: f32,
    /// Ends farther than this (xy, m) from the workspace centre push objects off (tried last).
    pub workspace_radius: f32,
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
            reach: [0.40, 0.70],
            directions: 16,
            attempts: 4,
            clearance: 0.015,
            workspace_radius: 0.2,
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

/// Chooses a push from the segmented objects (world points per object): the best of
/// [`plan_pushes`], if any.
pub fn plan_push(
    objects: &[Vec<Pt3>],
    table_z: f32,
    workspace_center: [f32; 2],
    cfg: &PushConfig,
    rng: &mut Rng,
) -> Option<Push> {
    plan_pushes(objects, table_z, workspace_center, cfg, rng)
        .into_iter()
        .next()
}

/// Candidate pushes, best first, from the segmented objects (world points per object). The
/// target is the densest object (most other objects within 12 cm, then the one nearest their
/// middle), pushed straight through its centre from outside it, in `cfg.directions` directions
/// (starting at a seeded angle). Ranked by: start and end within the arm's reach, the start
/// clear of every object (the fingers go down there), the end inside the workspace, then —
/// for a target far from the workspace centre — pushing towards the centre.
pub fn plan_pushes(
    objects: &[Vec<Pt3>],
    table_z: f32,
    workspace_center: [f32; 2],
    cfg: &PushConfig,
    rng: &mut Rng,
) -> Vec<Push> {
    let clusters: Vec<&Vec<Pt3>> = objects.iter().filter(|o| !o.is_empty()).collect();
    let centroids: Vec<Pt3> = clusters
        .iter()
        .map(|o| Pt3::from(o.iter().map(|p| p.coords).sum::<Vec3>() / o.len() as f32))
        .collect();
    if centroids.is_empty() {
        return vec![];
    }
    let all = Pt3::from(centroids.iter().map(|c| c.coords).sum::<Vec3>() / centroids.len() as f32);
    let neighbours = |i: usize| {
        centroids
            .iter()
            .enumerate()
            .filter(|(j, c)| *j != i && (*c - centroids[i]).xy().norm() < 0.12)
            .count()
    };
    let ti = (0..centroids.len())
        .min_by(|&a, &b| {
            neighbours(b).cmp(&neighbours(a)).then(
                (centroids[a] - all)
                    .xy()
                    .norm()
                    .total_cmp(&(centroids[b] - all).xy().norm()),
            )
        })
        .unwrap_or(0);
    let target = centroids[ti];
    let pts = clusters[ti];
    let centre = nalgebra::Vector2::new(workspace_center[0], workspace_center[1]);
    let to_center = centre - target.xy().coords;
    let far = to_center.norm() > 0.08;
    let z = table_z + cfg.height;
    let a0 = rng.range(0.0, std::f32::consts::TAU);
    let n = cfg.directions.max(1);
    let mut scored: Vec<(f32, usize, Push)> = (0..n)
        .map(|j| {
            let a = a0 + std::f32::consts::TAU * j as f32 / n as f32;
            let dir = Vec3::new(a.cos(), a.sin(), 0.0);
            // Extent of the target against the push direction.
            let back = pts
                .iter()
                .map(|p| (p - target).dot(&dir))
                .fold(0.0f32, f32::min);
            let start = target + dir * (back - cfg.standoff);
            let end = target + dir * cfg.length;
            let reach = |p: &Pt3| {
                let r = p.xy().coords.norm();
                r >= cfg.reach[0] && r <= cfg.reach[1]
            };
            let free = clusters
                .iter()
                .flat_map(|o| o.iter())
                .all(|p| (p - start).xy().norm() >= cfg.clearance);
            let inside = (end.xy().coords - centre).norm() <= cfg.workspace_radius;
            let inward = if far {
                dir.xy().dot(&to_center.normalize())
            } else {
                0.0
            };
            let score = 4.0 * f32::from(u8::from(reach(&start) && reach(&end)))
                + 2.0 * f32::from(u8::from(free))
                + f32::from(u8::from(inside))
                + 0.5 * inward;
            let push = Push {
                start: [start.x, start.y, z],
                end: [end.x, end.y, z],
            };
            (score, j, push)
        })
        .collect();
    scored.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    scored.into_iter().map(|(_, _, p)| p).collect()
}

/// Executes a push through the robot (`model`: the arm's, for the checked steps to the start):
/// closed fingers, top-down, down at the start, straight to the end, back up. The tcp is the centre of the closing region, so it runs half a finger above the
/// fingertips.
pub fn execute_push<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    push: &Push,
    finger_length: f32,
    cfg: &PushConfig,
) -> Result<()> {
    let (s, e) = (Vec3::from(push.start), Vec3::from(push.end));
    let dir = (e - s).try_normalize(1e-6).unwrap_or(Vec3::x());
    let lift = Vec3::new(0.0, 0.0, finger_length * 0.5);
    let above = Vec3::new(0.0, 0.0, 0.10);
    robot.close_gripper(20.0)?;
    // Closing axis across the push: the finger pair's broad side leads. The two signs of the
    // axis are the same hand turned half a turn about the approach; take one the wrist reaches.
    let mut last = None;
    let mut rot = None;
    for sign in [1.0f32, -1.0] {
        let r = frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &(dir * sign));
        // In checked joint steps: from home the wrist may turn by more than one step allows.
        let start = Iso3::from_parts((s + above + lift).into(), r);
        match move_in_steps(robot, model, &start, 15.0) {
            Ok(()) => {
                rot = Some(r);
                break;
            }
            Err(err @ crate::error::Error::Unreachable(_)) => last = Some(err),
            Err(err) => return Err(err),
        }
    }
    let Some(rot) = rot else {
        return Err(last.unwrap_or_else(|| crate::error::Error::Unreachable("push start".into())));
    };
    let pose = |p: Vec3| Iso3::from_parts((p + lift).into(), rot);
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
