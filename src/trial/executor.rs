//! Executes one grasp through the [`Robot`] trait: pre-grasp back along the approach, straight
//! approach, close with the grip force, lift, hold. Knows nothing about simulation.

use crate::error::{Error, Result};
use crate::hardware::moves::{linear_in_steps, move_in_steps, timed_line};
use crate::hardware::Robot;
use crate::math::Iso3;
use crate::robot::{Approach, GripperGeometry, RobotModel};
use serde::{Deserialize, Serialize};

/// A grasp to execute: the grasp frame in the world (x approach, y closing) and its opening.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Grasp {
    /// `T_world_grasp`.
    pub pose: Iso3,
    /// Opening width the planner chose (m).
    pub width: f32,
}

/// How an attempt moves and grips (its path is the [`Approach`]).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ExecConfig {
    /// Grip force (N).
    pub grip_force: f32,
    /// Hold time after lifting (s).
    pub hold: f64,
    /// Approach speed (m/s).
    pub speed: f32,
    /// Lift speed (m/s), slower than the approach so the object settles in the grip.
    pub lift_speed: f32,
    /// Timeout of each motion (s).
    pub timeout: f64,
    /// Largest distance (m) between the measured tcp and the grasp pose after the approach;
    /// farther, the attempt stops before closing.
    pub reach_tolerance: f32,
}

impl Default for ExecConfig {
    fn default() -> Self {
        ExecConfig {
            grip_force: 20.0,
            hold: 2.0,
            speed: 0.15,
            lift_speed: 0.05,
            timeout: 15.0,
            reach_tolerance: 0.002,
        }
    }
}

/// Phases of an attempt, reported to the observer as each one ends.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Phase {
    /// At the pre-grasp pose, gripper open.
    PreGrasp,
    /// At the grasp pose, before closing.
    Approached,
    /// Fingers closed.
    Closed,
    /// Lifted.
    Lifted,
    /// One slice of the hold (the observer is called every 0.1 s of holding).
    Holding,
    /// The hold finished.
    Held,
}

/// Runs the attempt (`model`: the arm's, for splitting long moves); `observe` is called at the end of each phase (and through the hold), so a
/// judge can watch without the executor knowing about it. Returns the closed width.
pub fn execute<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    grasp: &Grasp,
    gripper: &GripperGeometry,
    cfg: &ExecConfig,
    approach: &Approach,
    observe: &mut dyn FnMut(Phase, &mut R) -> Result<()>,
) -> Result<f32> {
    if !(grasp.width.is_finite() && grasp.width > 0.0) {
        return Err(Error::invalid("grasp width", format!("{}", grasp.width)));
    }
    let open = approach.opening(grasp.width, gripper);
    robot.open_gripper(open)?;
    let pre = approach.pre_grasp(&grasp.pose, gripper);
    // Long moves go as pieces the safety layer accepts one by one (no joint more than
    // `WAYPOINT_STEP` each).
    match approach.waypoint(&grasp.pose, &pre) {
        Some(wp) => {
            // A straight line from where the hand is keeps the arm's configuration (and the
            // hand high); where that line has no IK solution, a joint-space move.
            match linear_in_steps(robot, model, &wp, cfg.speed, cfg.timeout) {
                Err(Error::Unreachable(_)) => move_in_steps(robot, model, &wp, cfg.timeout)?,
                r => r?,
            }
            linear_in_steps(robot, model, &pre, cfg.speed, cfg.timeout)?;
        }
        None => move_in_steps(robot, model, &pre, cfg.timeout)?,
    }
    observe(Phase::PreGrasp, robot)?;
    // The approach and the lift go slower where a joint would exceed the robot's speed limit
    // at their nominal speed (one line otherwise).
    timed_line(robot, model, &grasp.pose, cfg.speed, cfg.timeout, None)?;
    let off = (robot.tcp_pose()?.translation.vector - grasp.pose.translation.vector).norm();
    if off.is_nan() || off > cfg.reach_tolerance {
        return Err(Error::Hardware(format!(
            "the tcp stopped {:.1} mm from the grasp pose (tolerance {:.1} mm)",
            off * 1e3,
            cfg.reach_tolerance * 1e3
        )));
    }
    observe(Phase::Approached, robot)?;
    let width = robot.close_gripper(cfg.grip_force)?;
    observe(Phase::Closed, robot)?;
    let mut up = robot.tcp_pose()?;
    up.translation.vector.z += approach.lift;
    timed_line(robot, model, &up, cfg.lift_speed, cfg.timeout, None)?;
    observe(Phase::Lifted, robot)?;
    let slices = (cfg.hold / 0.1).round().max(1.0) as usize;
    for _ in 0..slices {
        robot.wait(cfg.hold / slices as f64)?;
        observe(Phase::Holding, robot)?;
    }
    observe(Phase::Held, robot)?;
    Ok(width)
}
