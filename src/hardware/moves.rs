//! Checked multi-step moves over the [`Robot`] trait: long joint moves and long straight lines
//! as pieces a safety layer checks one by one, and going home.

use super::checks::{LINE_STEP_M, LINE_STEP_RAD};
use super::safety::Safe;
use super::Robot;
use crate::error::{Error, Result};
use crate::math::{line_poses, Iso3};
use crate::robot::{IkOptions, RobotModel};

/// Timeout of each joint step of going home in a simulated cell (s).
pub const HOME_STEP_TIMEOUT_S: f64 = 15.0;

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

/// A straight tcp line to `target` at `speed`, sent as consecutive pieces of the same line,
/// each moving no joint more than [`WAYPOINT_STEP`] from where the piece starts (IK along the
/// line from the measured joints, seeded step by step as the safety layer solves it).
pub fn linear_in_steps<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    target: &Iso3,
    speed: f32,
    timeout: f64,
) -> Result<()> {
    let q0 = robot.joint_state()?.positions;
    let start = model.tcp_pose(&q0)?;
    let local = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    let (mut q, mut piece_start, mut prev) = (q0.clone(), q0, start);
    let mut cuts = vec![];
    for (s, pose) in line_poses(&start, target, LINE_STEP_M, LINE_STEP_RAD) {
        let next = model.ik(&pose, &q, &local).map_err(|e| {
            Error::Unreachable(format!(
                "straight line blocked at {:.0} % of the way: {e}",
                s * 100.0
            ))
        })?;
        let far = next
            .iter()
            .zip(&piece_start)
            .any(|(a, b)| (a - b).abs() > WAYPOINT_STEP);
        if far && q != piece_start {
            cuts.push(prev);
            piece_start.clone_from(&q);
        }
        q = next.to_vec();
        prev = pose;
    }
    for cut in &cuts {
        robot.move_linear(cut, speed, timeout)?;
    }
    robot.move_linear(target, speed, timeout)
}

/// Moves to the robot model's home (view) pose in checked joint steps.
pub fn go_home<R: Robot>(robot: &mut Safe<R>, timeout: f64) -> Result<()> {
    let home = robot.model().home();
    move_joints_in_steps(robot, &home, timeout)
        .map_err(|e| Error::Hardware(format!("moving to the home pose: {e}")))
}
