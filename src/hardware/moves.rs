//! Checked multi-step moves over the [`Robot`] trait: long joint moves as waypoints a safety
//! layer checks one by one, and going home.

use super::safety::Safe;
use super::Robot;
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::RobotModel;

/// Largest joint change of one waypoint of [`move_in_steps`] (rad).
pub const WAYPOINT_STEP: f32 = 0.75;

/// Moves to the IK solution for `tcp` (seeded at the current joints) along straight joint-space
/// waypoints no joint of which moves more than [`WAYPOINT_STEP`].
pub fn move_in_steps<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    tcp: &Iso3,
    timeout: f64,
) -> Result<()> {
    let q0 = robot.joint_state()?.positions;
    let q1 = model.ik(tcp, &q0, &Default::default())?;
    steps_from(robot, &q0, &q1, timeout)
}

/// Moves to the joint positions `q1` along straight joint-space waypoints no joint of which
/// moves more than [`WAYPOINT_STEP`] (each one a separate command a safety layer checks).
pub fn move_joints_in_steps<R: Robot + ?Sized>(
    robot: &mut R,
    q1: &[f32],
    timeout: f64,
) -> Result<()> {
    let q0 = robot.joint_state()?.positions;
    if q0.len() != q1.len() {
        return Err(Error::invalid(
            "joint target",
            format!("{} values for {} joints", q1.len(), q0.len()),
        ));
    }
    steps_from(robot, &q0, q1, timeout)
}

/// The waypoints of [`move_joints_in_steps`] from `q0`, where the arm is.
fn steps_from<R: Robot + ?Sized>(
    robot: &mut R,
    q0: &[f32],
    q1: &[f32],
    timeout: f64,
) -> Result<()> {
    let span = q0
        .iter()
        .zip(q1.iter())
        .map(|(a, b)| (b - a).abs())
        .fold(0.0f32, f32::max);
    let n = (span / WAYPOINT_STEP).ceil().max(1.0) as usize;
    for k in 1..=n {
        let t = k as f32 / n as f32;
        let q: Vec<f32> = q0
            .iter()
            .zip(q1.iter())
            .map(|(a, b)| a + (b - a) * t)
            .collect();
        robot.move_joints(&q, timeout)?;
    }
    Ok(())
}

/// Moves to the robot model's home (view) pose in checked joint steps.
pub fn go_home<R: Robot>(robot: &mut Safe<R>, timeout: f64) -> Result<()> {
    let home = robot.model().home();
    move_joints_in_steps(robot, &home, timeout)
        .map_err(|e| Error::Hardware(format!("moving to the home pose: {e}")))
}
