//! Multi-view capture through the [`Robot`] trait: move the camera to each planned view (trying
//! rolls about the optical axis), skip and count unreachable ones, take a depth frame.

use crate::camera::DepthFrame;
use crate::error::{Error, Result};
use crate::hardware::moves::move_in_steps;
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
