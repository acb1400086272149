//! Motion feasibility: the whole hand and the arm's links against the view, and IK within
//! limits, along the path the executor takes (waypoint → pre-grasp → grasp → lift).

use super::hand::*;
use super::scorer::*;
use super::single_view::SingleViewPlanner;
use crate::grasp::Cloud;
use crate::math::{line_poses, Iso3};
use crate::plan::arm_clearance::ArmShapes;
use crate::robot::{IkOptions, RobotModel};

impl<S: Scorer> SingleViewPlanner<S> {
    /// Whether the grasp can be executed: the whole hand at the planned opening clears the view's
    /// points above the table and the table plane at the grasp and along the straight approach
    /// from the pre-grasp pose; IK within limits reaches the pre-grasp pose, every step of the
    /// straight approach and of the lift. `Err` says which check failed.
    pub fn feasible(
        &self,
        model: &RobotModel,
        above: &Cloud,
        pose: &Iso3,
        width: f32,
        q_now: &[f32],
        table_z: Option<f32>,
    ) -> std::result::Result<(), String> {
        let cfg = &self.config;
        let opening = self.approach.opening(width, &self.gripper);
        let boxes = hand_boxes(model, &self.gripper, opening, cfg.hand_margin);
        let bare = hand_boxes(model, &self.gripper, opening, 0.0);
        let hit = |p: &Iso3| {
            let t = table_z.and_then(|tz| {
                let low = bare
                    .iter()
                    .map(|b| crate::grasp::cloud::world_aabb(p, b).0.z)
                    .fold(f32::INFINITY, f32::min);
                (low < tz + cfg.candidates.table_clearance - 1e-6)
                    .then_some("the hand reaches below the table top")
            });
            t.or_else(|| hand_hit(above, p, &boxes, cfg.collision_points))
        };
        let steps = (self.approach.pregrasp / 0.01).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let back = self.approach.pregrasp * k as f32 / steps as f32;
            if let Some(why) = hit(&self.gripper.retreat(pose, back)) {
                return Err(if k == 0 {
                    format!("{why} at the grasp")
                } else {
                    format!("{why} {:.0} mm before the grasp", back * 1e3)
                });
            }
        }
        let pre = self.approach.pre_grasp(pose, &self.gripper);
        let wp = self.approach.waypoint(pose, &pre);
        let down = wp.map_or(0, |w| {
            ((w.translation.vector.z - pre.translation.vector.z) / 0.01).ceil() as usize
        });
        let above_pre = |k: usize| {
            let mut p = pre;
            if let Some(w) = wp {
                p.translation.vector.z +=
                    (w.translation.vector.z - pre.translation.vector.z) * k as f32 / down as f32;
            }
            p
        };
        for k in 1..=down {
            if let Some(why) = hit(&above_pre(k)) {
                return Err(format!("{why} on the descent to the pre-grasp pose"));
            }
        }
        let global = IkOptions {
            restarts: 8,
            ..IkOptions::default()
        };
        let local = IkOptions {
            restarts: 0,
            ..IkOptions::default()
        };
        // The arm's links (not only the hand) keep clear of the view along the path the
        // executor takes: a straight line from where the hand is to the first waypoint (else a
        // joint-space move), down to the pre-grasp pose, and the approach.
        let arm = ArmShapes::new(model);
        let arm_clear = |q: &[f32], stage: &str| match arm.hit(
            model,
            q,
            above,
            cfg.arm_margin,
            cfg.collision_points,
        ) {
            Some(link) => Err(format!("the arm ({link}) hits the view's points {stage}")),
            None => Ok(()),
        };
        let first = above_pre(down);
        let mut q = match straight_line(model, q_now, &first, &local) {
            Some(path) => {
                for q in &path {
                    arm_clear(q, "on the way to the approach waypoint")?;
                }
                path.last().cloned().unwrap_or_else(|| q_now.to_vec())
            }
            None => {
                let goal = model
                    .ik(&first, q_now, &global)
                    .map_err(|_| {
                        "pre-grasp pose (or the waypoint above it) unreachable".to_string()
                    })?
                    .to_vec();
                let n = 20;
                for k in 1..=n {
                    let s = k as f32 / n as f32;
                    let qk: Vec<f32> = q_now
                        .iter()
                        .zip(&goal)
                        .map(|(a, b)| a + (b - a) * s)
                        .collect();
                    arm_clear(&qk, "on the joint move to the approach waypoint")?;
                }
                goal
            }
        };
        for k in (0..down).rev() {
            q = model
                .ik(&above_pre(k), &q, &local)
                .map_err(|_| "descent to the pre-grasp pose unreachable".to_string())?
                .to_vec();
            arm_clear(&q, "on the descent to the pre-grasp pose")?;
        }
        for k in 1..=steps {
            let back = self.approach.pregrasp * (1.0 - k as f32 / steps as f32);
            q = model
                .ik(&self.gripper.retreat(pose, back), &q, &local)
                .map_err(|_| format!("approach unreachable {:.0} mm before the grasp", back * 1e3))?
                .to_vec();
            arm_clear(&q, &format!("{:.0} mm before the grasp", back * 1e3))?;
        }
        let lift_steps = (self.approach.lift / 0.01).ceil() as usize;
        for k in 1..=lift_steps {
            let mut up = *pose;
            up.translation.vector.z += self.approach.lift * k as f32 / lift_steps as f32;
            q = model
                .ik(&up, &q, &local)
                .map_err(|_| "lift unreachable".to_string())?
                .to_vec();
        }
        Ok(())
    }
}

/// The joint path of a straight tcp line from `q_start`'s pose to `goal` in 1 cm / 0.1 rad steps
/// (local IK from each step to the next, as the executor moves), or `None` where it breaks.
pub(super) fn straight_line(
    model: &RobotModel,
    q_start: &[f32],
    goal: &Iso3,
    local: &IkOptions,
) -> Option<Vec<Vec<f32>>> {
    let start = model.tcp_pose(q_start).ok()?;
    let mut q = q_start.to_vec();
    let mut path = vec![];
    for (_, pose) in line_poses(&start, goal, 0.01, 0.1) {
        q = model.ik(&pose, &q, local).ok()?.to_vec();
        path.push(q.clone());
    }
    Some(path)
}
