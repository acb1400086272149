//! Checked multi-step moves over the [`Robot`] trait: long joint moves and long straight lines
//! as pieces a safety layer checks one by one, and going home.

use super::checks::{LINE_STEP_M, LINE_STEP_RAD};
use super::safety::Safe;
use super::{LineLimits, Robot};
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

/// Fraction of a joint's speed limit a slowed line plans for: the safety layer checks each
/// piece again on its own waypoints, which sit a little apart from the plan's.
const SLOWED_MARGIN: f32 = 0.8;
/// Each speed level of a slowed line is this fraction of the one above.
const SPEED_LEVEL: f32 = 0.7;
/// Fewest waypoints of a piece before the speed may change again (no 5 mm pieces).
const MIN_PIECE_WAYPOINTS: usize = 4;
/// Slowest tcp speed a line is slowed to (m/s); a line that needs slower (through a singular
/// wrist) cannot be executed within the joints' speed limits and is refused before it moves.
pub const MIN_LINE_SPEED: f32 = 0.005;

/// One piece of a planned line: where it ends and its tcp speed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LinePiece {
    /// The tcp pose at the end of the piece.
    pub end: Iso3,
    /// Its tcp speed (m/s).
    pub speed: f32,
}

/// Plans a straight tcp line from joints `q0` to `target` at most at `speed` as pieces the
/// safety layer accepts: IK along the line as the layer solves it (from `q0`, every 5 mm /
/// 0.05 rad, no restarts, waypoints as far apart in time as the layer takes them); where a
/// waypoint would move a joint faster than `limits` allow (when given), the stretch around it
/// goes slower, in levels of [`SPEED_LEVEL`], aiming at [`SLOWED_MARGIN`] of the limit; with `max_step`, a piece also ends before a joint moves more
/// than that from the piece's start; a slowed piece lasts at most half of `timeout`. A line no
/// joint limits is one piece at `speed` (but for `max_step` cuts). Refuses a line that would
/// need less than [`MIN_LINE_SPEED`] (`Error::Unreachable`: not within the limits).
pub fn plan_line(
    model: &RobotModel,
    q0: &[f32],
    target: &Iso3,
    speed: f32,
    limits: Option<&LineLimits>,
    max_step: Option<f32>,
    timeout: f64,
) -> Result<Vec<LinePiece>> {
    let start = model.tcp_pose(q0)?;
    let local = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    let line = line_poses(&start, target, LINE_STEP_M, LINE_STEP_RAD);
    let dist = (target.translation.vector - start.translation.vector).norm();
    let ang = start.rotation.angle_to(&target.rotation);
    // The safety layer's waypoint interval at `speed` (as `check_linear_move` takes it).
    let steps = line.len() as f32;
    let seg = dist / steps;
    let joint_speeds = limits.map(|l| &l.joint_speeds[..]);
    let turn = limits.map_or(0.0, |l| ang / steps / l.tcp_angular_speed);
    let dt = (dist / steps / speed).max(turn);
    // Each waypoint's joints and its worst joint speed over its limit at `speed`.
    let mut q = q0.to_vec();
    let mut path = Vec::with_capacity(line.len());
    for (s, pose) in line {
        let next = model.ik(&pose, &q, &local).map_err(|e| {
            Error::Unreachable(format!(
                "straight line blocked at {:.0} % of the way: {e}",
                s * 100.0
            ))
        })?;
        let worst = joint_speeds.map_or((0.0f32, 0), |v: &[f32]| {
            (0..next.len())
                .map(|i| ((next[i] - q[i]).abs() / dt / v[i], i))
                .fold((0.0f32, 0), |a, b| if b.0 > a.0 { b } else { a })
        });
        q = next.to_vec();
        path.push((s, pose, q.clone(), worst));
    }
    let margin = if path.iter().any(|w| w.3 .0 > 1.0) {
        SLOWED_MARGIN
    } else {
        1.0
    };
    let level_speed = |m: i32| speed * SPEED_LEVEL.powi(m);
    let (mut piece_start, mut prev_q, mut prev) = (q0.to_vec(), q0.to_vec(), start);
    let mut pieces = vec![];
    let (mut level, mut count) = (0, 0usize);
    for (s, pose, next, (worst, i)) in path {
        // The level this waypoint needs: 0 where it keeps within the margin at `speed`.
        let mut m = 0;
        if worst > margin {
            // The tcp speed that spaces the waypoints `worst / margin` times as far in time.
            let allowed = seg / (dt * worst / margin);
            if allowed < MIN_LINE_SPEED {
                let v = joint_speeds.map_or(0.0, |v| v[i]);
                return Err(Error::Unreachable(format!(
                    "the straight line cannot keep {} within its speed limit {v:.4} rad/s near {:.0} % of the way: it would need a tcp speed of {allowed:.4} m/s, below the slowest {MIN_LINE_SPEED} m/s (a singular wrist?)",
                    model.arm_joint_names()[i],
                    s * 100.0
                )));
            }
            m = ((allowed / speed).ln() / SPEED_LEVEL.ln()).ceil().max(1.0) as i32;
        }
        let far = max_step.is_some_and(|step| {
            next.iter()
                .zip(&piece_start)
                .any(|(a, b)| (a - b).abs() > step)
        });
        let slower = m.max(level);
        let long =
            slower > 0 && ((count + 1) as f32 * seg / level_speed(slower)) as f64 > 0.5 * timeout;
        let changes = m != level && count >= MIN_PIECE_WAYPOINTS;
        if count > 0 && ((far && prev_q != piece_start) || changes || long) {
            pieces.push(LinePiece {
                end: prev,
                speed: level_speed(level),
            });
            piece_start.clone_from(&prev_q);
            (level, count) = (m, 0);
        } else {
            level = slower;
        }
        count += 1;
        prev_q = next;
        prev = pose;
    }
    pieces.push(LinePiece {
        end: *target,
        speed: level_speed(level),
    });
    Ok(pieces)
}

/// A straight tcp line to `target` at most at `speed`, sent as the pieces of [`plan_line`] from
/// the measured joints, each at its own speed (slower where a joint would exceed the robot's
/// [`Robot::line_limits`]); with `max_step`, no piece moves a joint more than that.
pub fn timed_line<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    target: &Iso3,
    speed: f32,
    timeout: f64,
    max_step: Option<f32>,
) -> Result<()> {
    let q0 = robot.joint_state()?.positions;
    let limits = robot.line_limits();
    let pieces = plan_line(
        model,
        &q0,
        target,
        speed,
        limits.as_ref(),
        max_step,
        timeout,
    )?;
    for p in &pieces {
        robot.move_linear(&p.end, p.speed, timeout)?;
    }
    Ok(())
}

/// A straight tcp line to `target` at `speed` as consecutive pieces, each moving no joint more
/// than [`WAYPOINT_STEP`] from where the piece starts ([`timed_line`]).
pub fn linear_in_steps<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    target: &Iso3,
    speed: f32,
    timeout: f64,
) -> Result<()> {
    timed_line(robot, model, target, speed, timeout, Some(WAYPOINT_STEP))
}

/// Moves to the robot model's home (view) pose in checked joint steps.
pub fn go_home<R: Robot>(robot: &mut Safe<R>, timeout: f64) -> Result<()> {
    let home = robot.model().home();
    move_joints_in_steps(robot, &home, timeout)
        .map_err(|e| Error::Hardware(format!("moving to the home pose: {e}")))
}
