//! The robot adapter trait: everything above it (collection, planning, trials) talks only to
//! [`Robot`], so the same loops drive the simulator or a real arm.

use crate::camera::{DepthFrame, Intrinsics};
use crate::error::Result;
use crate::math::Iso3;
use crate::robot::ArmQ;

/// Arm joint positions at one instant.
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    /// Joint names in chain order.
    pub names: Vec<String>,
    /// Positions in radians.
    pub positions: Vec<f32>,
    /// Time of the reading in seconds.
    pub timestamp: f64,
}

/// The speed limits a robot holds a straight line's waypoints to.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LineLimits {
    /// Joint speed limits (rad/s, one per arm joint).
    pub joint_speeds: ArmQ,
    /// Largest tcp angular speed (rad/s): a turning line's waypoints are this far apart in time.
    pub tcp_angular_speed: f32,
}

/// What the loops need from a robot cell (arm, parallel gripper, wrist depth camera).
pub trait Robot {
    /// Current arm joint positions.
    fn joint_state(&mut self) -> Result<JointState>;
    /// Moves the arm to joint positions; errors if not reached within `timeout` seconds.
    fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()>;
    /// Moves the tool centre point (the grasp frame) to `t_world_tcp` by joint-space
    /// interpolation; `Error::Unreachable` if no joint solution within limits exists.
    fn move_pose(&mut self, t_world_tcp: &Iso3, timeout: f64) -> Result<()>;
    /// Moves the tool centre point along a straight Cartesian line to `t_world_tcp`.
    fn move_linear(&mut self, t_world_tcp: &Iso3, speed: f32, timeout: f64) -> Result<()>;
    /// Opens the gripper to `width` metres between the fingers.
    fn open_gripper(&mut self, width: f32) -> Result<()>;
    /// Closes the gripper with `force` newtons; returns the width at which it stopped.
    fn close_gripper(&mut self, force: f32) -> Result<f32>;
    /// Current distance between the fingers in metres.
    fn gripper_width(&mut self) -> Result<f32>;
    /// Waits `seconds` while holding the current targets.
    fn wait(&mut self, seconds: f64) -> Result<()>;
    /// Takes one depth frame with its timestamp and camera pose (FK × hand-eye).
    fn capture(&mut self) -> Result<DepthFrame>;
    /// The depth camera's intrinsics.
    fn intrinsics(&self) -> Intrinsics;
    /// Forward kinematics of the tool centre point for the current joints.
    fn tcp_pose(&mut self) -> Result<Iso3>;
    /// Stops any motion in progress now (best effort: a live adapter cancels its goals). The
    /// default does nothing: adapters whose moves return only once finished have none to stop.
    fn stop(&mut self) -> Result<()> {
        Ok(())
    }
    /// The limits this robot refuses a straight line's waypoints beyond, where it has them (a
    /// safety layer does); `None` (the default): the robot times its lines itself.
    fn line_limits(&self) -> Option<LineLimits> {
        None
    }
}

/// Forwards every call (with `stop`) to the robot behind the box or reference.
macro_rules! forward_robot {
    ($($t:ty),*) => {$(
        impl<R: Robot + ?Sized> Robot for $t {
            fn joint_state(&mut self) -> Result<JointState> {
                (**self).joint_state()
            }
            fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()> {
                (**self).move_joints(target, timeout)
            }
            fn move_pose(&mut self, t_world_tcp: &Iso3, timeout: f64) -> Result<()> {
                (**self).move_pose(t_world_tcp, timeout)
            }
            fn move_linear(&mut self, t_world_tcp: &Iso3, speed: f32, timeout: f64) -> Result<()> {
                (**self).move_linear(t_world_tcp, speed, timeout)
            }
            fn open_gripper(&mut self, width: f32) -> Result<()> {
                (**self).open_gripper(width)
            }
            fn close_gripper(&mut self, force: f32) -> Result<f32> {
                (**self).close_gripper(force)
            }
            fn gripper_width(&mut self) -> Result<f32> {
                (**self).gripper_width()
            }
            fn wait(&mut self, seconds: f64) -> Result<()> {
                (**self).wait(seconds)
            }
            fn capture(&mut self) -> Result<DepthFrame> {
                (**self).capture()
            }
            fn intrinsics(&self) -> Intrinsics {
                (**self).intrinsics()
            }
            fn tcp_pose(&mut self) -> Result<Iso3> {
                (**self).tcp_pose()
            }
            fn stop(&mut self) -> Result<()> {
                (**self).stop()
            }
            fn line_limits(&self) -> Option<LineLimits> {
                (**self).line_limits()
            }
        }
    )*};
}
forward_robot!(Box<R>, &mut R);

pub mod checks;
pub mod discovery;
pub mod limits;
pub mod moves;
pub mod replay;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod safety;
pub mod topics;
pub mod watchdog;
