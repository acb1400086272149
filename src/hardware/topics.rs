//! The ROS 2 topics of a live arm and its camera, as a robot file's `[topics]` names them.

use serde::{Deserialize, Serialize};

/// ROS 2 topic and action names of a live arm and its camera.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Topics {
    /// DDS domain (default: `ROS_DOMAIN_ID`, else 0).
    pub domain_id: Option<u16>,
    /// Network interfaces (names such as `lo`, or addresses) DDS may use; empty: as
    /// `ROS_LOCALHOST_ONLY` / `ROS_AUTOMATIC_DISCOVERY_RANGE` say, else all.
    pub interfaces: Vec<String>,
    /// `sensor_msgs/msg/JointState` of the arm.
    pub joint_states: String,
    /// `trajectory_msgs/msg/JointTrajectory` command topic of the arm's
    /// joint_trajectory_controller (what the live adapter publishes).
    pub trajectory: String,
    /// `std_msgs/msg/Float64MultiArray` command topic of the gripper's forward_command_controller
    /// (position interface of the two finger joints, in the URDF's order).
    pub gripper_command: String,
    /// `control_msgs/action/FollowJointTrajectory` of the arm controller (reserved: the live
    /// adapter uses the `trajectory` topic).
    pub trajectory_action: String,
    /// `control_msgs/action/GripperCommand` of the gripper controller (reserved: the live
    /// adapter uses the `gripper_command` topic).
    pub gripper_action: String,
    /// Name of the adapter's ROS 2 node.
    pub node_name: String,
    /// A move has arrived when every arm joint is within this many radians of its target.
    pub joint_tolerance: f32,
    /// Seconds to wait at start for every arm and finger joint and the camera info.
    pub connect_timeout_s: f64,
    /// Depth image (`sensor_msgs/msg/Image`, 16UC1 or 32FC1, registered to the optical frame).
    pub depth: String,
    /// `sensor_msgs/msg/CameraInfo` of the depth stream.
    pub camera_info: String,
    /// Dynamic transforms.
    pub tf: String,
    /// Static transforms.
    pub tf_static: String,
}

impl Default for Topics {
    fn default() -> Self {
        Topics {
            domain_id: None,
            interfaces: vec![],
            joint_states: "/joint_states".into(),
            trajectory: "/arm_controller/joint_trajectory".into(),
            gripper_command: "/gripper_controller/commands".into(),
            node_name: "ssgrasp".into(),
            joint_tolerance: 0.01,
            connect_timeout_s: 10.0,
            trajectory_action: "/arm_controller/follow_joint_trajectory".into(),
            gripper_action: "/gripper_controller/gripper_cmd".into(),
            depth: "/camera/depth/image_rect_raw".into(),
            camera_info: "/camera/depth/camera_info".into(),
            tf: "/tf".into(),
            tf_static: "/tf_static".into(),
        }
    }
}
