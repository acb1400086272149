//! Multi-view capture through the [`Robot`] trait: move the camera to each planned view (trying
//! rolls about the optical axis), skip and count unreachable ones, take a depth frame.

use crate::camera::DepthFrame;
use crate::error::{Error, Result};
use crate::hardware::Robot;
use crate::math::Iso3;
use crate::recon::views::roll;
use crate::robot::RobotModel;

/// Frames captured and views skipped.
pub struct CaptureRun {
    /// Depth frames in capture order.
    pub frames: Vec<DepthFrame>,
    /// Indices (into the planned views) of the views no roll made reachable.
    pub unreachable: Vec<usize>,
    /// Views a safety layer refused even as joint waypoints, with its reason.
    pub refused: Vec<(usize, String)>,
}

/// Moves so the camera is at `t_world_cam` (any roll about the optical axis that is reachable).
pub fn move_camera<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    t_world_cam: &Iso3,
    timeout: f64,
) -> Result<()> {
    let t_cam_tcp = model.t_hand_cam().inverse() * model.t_hand_tcp();
    let mut last = None;
    for r in [
        0.0f32,
        std::f32::consts::FRAC_PI_2,
        -std::f32::consts::FRAC_PI_2,
        std::f32::consts::PI,
    ] {
        let tcp = roll(t_world_cam, r) * t_cam_tcp;
        match robot.move_pose(&tcp, timeout) {
            Ok(()) => return Ok(()),
            Err(e @ Error::Unreachable(_)) => last = Some(e),
            // A safety layer refused the move as one command (e.g. its largest joint step):
            // go through joint waypoints, each checked by that layer again.
            Err(Error::Limit { .. }) => match move_in_steps(robot, model, &tcp, timeout) {
                Ok(()) => return Ok(()),
                Err(e @ (Error::Unreachable(_) | Error::Limit { .. })) => last = Some(e),
                Err(e) => return Err(e),
            },
            Err(e) => return Err(e),
        }
    }
    // The last refusal (Limit) or the last unreachable roll.
    Err(last.unwrap_or_else(|| Error::Unreachable("view".into())))
}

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

/// Captures one frame per reachable view; `on_frame` sees each frame as it is taken.
pub fn capture_views<R: Robot + ?Sized>(
    robot: &mut R,
    model: &RobotModel,
    views: &[Iso3],
    on_frame: &mut dyn FnMut(&mut R, &DepthFrame) -> Result<()>,
) -> Result<CaptureRun> {
    let mut run = CaptureRun {
        frames: vec![],
        unreachable: vec![],
        refused: vec![],
    };
    for (i, v) in views.iter().enumerate() {
        match move_camera(robot, model, v, 10.0) {
            Ok(()) => {}
            Err(Error::Unreachable(_)) => {
                run.unreachable.push(i);
                continue;
            }
            Err(e @ Error::Limit { .. }) => {
                run.refused.push((i, e.to_string()));
                continue;
            }
            Err(e) => return Err(e),
        }
        robot.wait(0.1)?;
        let frame = robot.capture()?;
        on_frame(robot, &frame)?;
        run.frames.push(frame);
    }
    Ok(run)
}
