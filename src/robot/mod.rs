//! Robot model: URDF loading, forward kinematics and inverse kinematics of a 6- or 7-DOF arm
//! with its parallel gripper and wrist camera.
//!
//! - [`model`]: the public data the simulator builds the arm from (links, joints, inertials,
//!   collision primitives) and the fixed hand frames `T_link7_hand`, `T_hand_tcp`, `T_hand_cam`.
//! - [`load`]: URDF → [`RobotModel`] with validation; [`RobotModel::default_arm`] is embedded.
//! - [`spec`]: what a robot file names (base, hand, tcp, fingers, camera, mesh paths);
//!   [`mesh_link`]: link meshes found and cut into convex pieces.
//! - [`arm_q`]: [`ArmQ`], the arm's joint positions (6 or 7, no allocation).
//! - [`kinematics`]: link poses, tcp and camera poses (eq. 1), the tcp Jacobian.
//! - [`ik`]: limit-respecting IK with restarts; [`home`]: the ready pose.
//! - [`approach`]: the approach geometry planner and executor share.
//! - [`gripper`]: the one gripper geometry (grasp frame: x approach, y closing);
//!   [`gripper_check`]: the URDF's gripper against it.
//! - [`reach`]: where the gripper can point straight down.
//! - [`graspable`]: whether a library object can be grasped at all (width, weight).

#![warn(missing_docs)]

pub mod approach;
pub mod arm_q;
mod chain;
mod convert;
pub mod graspable;
pub mod gripper;
pub mod gripper_check;
pub mod home;
pub mod ik;
pub mod kinematics;
pub mod load;
pub mod mesh_link;
pub mod model;
pub mod reach;
pub mod spec;
#[cfg(test)]
mod tests;

pub use approach::Approach;
pub use gripper::{GraspBox, GripperGeometry};
pub use home::{home_tcp_pose, HOME_TCP_POSITION};
pub use ik::{IkOptions, IkSolution};
pub use kinematics::Jacobian;
pub use load::DEFAULT_URDF;
pub use model::{
    ArmQ, Inertial, Joint, JointKind, JointLimits, Link, Mimic, Primitive, RobotModel, Shape,
    MAX_DOF, MIN_DOF,
};
pub use spec::{CameraMount, ModelSpec, StatedGripper};
