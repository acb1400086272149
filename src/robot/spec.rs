//! What a robot file says about its URDF: which links and joints are the base, the hand, the
//! tcp and the fingers, where `package://` meshes are found, and the gripper it expects.

use crate::robot::gripper::GripperGeometry;
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// Names and paths that turn a URDF into an arm with a parallel gripper.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelSpec {
    /// The robot base link (default: the URDF's root link, which it must be).
    #[serde(default)]
    pub base_link: Option<String>,
    /// The hand (flange) link: its z axis is the approach direction.
    #[serde(default = "d_hand")]
    pub hand_link: String,
    /// A link fixed to the hand whose origin is the grasp frame's: the centre of the closing
    /// region (default `tcp` when the URDF has it; else derived from the fingers).
    #[serde(default)]
    pub tcp_link: Option<String>,
    /// The grasp frame's origin in the hand frame (m), instead of `tcp_link`.
    #[serde(default)]
    pub tcp_offset: Option<[f32; 3]>,
    /// The two prismatic finger joints, `[left, right]`: the left one opens along the hand's
    /// +y, the right one along −y (either may `<mimic>` the other).
    #[serde(default = "d_fingers")]
    pub finger_joints: [String; 2],
    /// A link fixed to the hand whose frame is the depth camera's optical frame (default
    /// `camera_optical` when the URDF has it; a robot file's `[hand_eye]` replaces it).
    #[serde(default)]
    pub camera_link: Option<String>,
    /// Folders searched for `package://NAME/...` mesh paths: `DIR/NAME/...`, and `DIR/...` when
    /// `DIR` itself is named `NAME`. The URDF's folder is searched last.
    #[serde(default)]
    pub package_paths: Vec<PathBuf>,
    /// A seed for the home pose's IK, one value per arm joint (default: the middle of each
    /// joint's range).
    #[serde(default)]
    pub home_seed: Option<Vec<f32>>,
    /// The gripper the user expects (metres); the URDF's measured gripper must agree with each
    /// value given, within 1 mm.
    #[serde(default)]
    pub gripper: Option<StatedGripper>,
}

/// A depth camera mounted on a link fixed to the hand: `T_link_cam` (optical frame: x right,
/// y down, z forward), from a hand-eye calibration.
#[derive(Clone, Debug, PartialEq)]
pub struct CameraMount {
    /// The link the calibration is given in (default: the hand link).
    pub link: Option<String>,
    /// `T_link_cam`.
    pub t_link_cam: crate::math::Iso3,
}

/// Gripper dimensions stated in a robot file, each optional.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StatedGripper {
    /// Largest distance between the inner finger faces.
    pub max_opening: Option<f32>,
    /// Length of the fingers in front of the palm, along the approach axis.
    pub finger_length: Option<f32>,
    /// Finger extent across the closing plane.
    pub finger_width: Option<f32>,
    /// Finger thickness along the closing axis.
    pub finger_thickness: Option<f32>,
}

fn d_hand() -> String {
    "hand".into()
}

fn d_fingers() -> [String; 2] {
    ["finger_left_joint".into(), "finger_right_joint".into()]
}

impl Default for ModelSpec {
    /// The names of `robots/ssgrasp_arm.urdf`.
    fn default() -> Self {
        toml::from_str("").expect("all fields have defaults")
    }
}

/// Largest difference (m) between a stated and a measured gripper dimension.
pub const STATED_TOLERANCE: f32 = 1e-3;

impl StatedGripper {
    /// Checks `measured` against every stated value; the message names the first that differs.
    pub fn check(&self, measured: &GripperGeometry) -> std::result::Result<(), String> {
        let stated = [
            self.max_opening,
            self.finger_length,
            self.finger_width,
            self.finger_thickness,
        ];
        for ((name, urdf), stated) in measured.dims().into_iter().zip(stated) {
            if let Some(s) = stated {
                if !(s.is_finite() && (s - urdf).abs() <= STATED_TOLERANCE) {
                    return Err(format!(
                        "gripper.{name} = {s} m, but the URDF's gripper measures {urdf:.4} m"
                    ));
                }
            }
        }
        Ok(())
    }
}
