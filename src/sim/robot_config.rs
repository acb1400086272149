//! Settings of the simulated robot: motion, gripper force, camera, and which arm it simulates.

use crate::camera::noise::NoiseModel;
use crate::camera::Intrinsics;
use crate::robot::RobotModel;
use serde::{Deserialize, Serialize};

/// Loosest joint tolerance of a simulated move's arrival (rad).
pub const MAX_JOINT_TOLERANCE: f32 = 0.05;
/// Largest finger-pad torsion coefficient (m): a patch radius of centimetres.
pub const MAX_FINGER_TORSION: f32 = 0.02;
/// Loosest tcp tolerance of a simulated move's arrival (m).
pub const MAX_TCP_TOLERANCE: f32 = 0.002;

/// Settings of the simulated robot beyond the physics: motion, gripper and camera.
#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SimRobotConfig {
    /// Joint speed used to interpolate joint-space moves (rad/s).
    pub joint_speed: f32,
    /// A move has arrived when every joint is within this many radians of its target and the
    /// tcp within `tcp_tolerance`.
    pub joint_tolerance: f32,
    /// A move has arrived when the tcp is within this many metres of the target joints' tcp
    /// (and every joint within `joint_tolerance`).
    pub tcp_tolerance: f32,
    /// Force used to open the fingers (N; default: the finger joints' URDF effort).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub open_force: Option<f32>,
    /// Depth camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Maximum depth range of the camera (m); farther returns read 0.
    pub max_range: f32,
    /// Minimum depth range of the camera (m); nearer returns read 0, as on a real depth camera
    /// (a RealSense D435 sees nothing nearer than about 0.1 m).
    pub min_range: f32,
    /// Depth noise model.
    pub noise: NoiseModel,
    /// Hand-eye calibration error applied to the *reported* camera pose: translation (m) and
    /// rotation (rad, axis-angle vector), to study calibration sensitivity.
    pub hand_eye_error: [f32; 6],
    /// Whether the fingers are visible to the depth camera.
    pub fingers_in_view: bool,
    /// Torsional friction of the finger pads (m): the torque a pad holds about its contact
    /// normal is this times its normal force (soft-finger contact; 0: rapier's point contacts
    /// only, about which a gripped object turns freely).
    pub finger_torsion: f32,
    /// Seed of the camera noise.
    pub seed: u64,
    /// The simulated arm (default: the embedded arm); set from a robot file's URDF, never from
    /// a settings file.
    #[serde(skip)]
    pub arm: Option<std::sync::Arc<RobotModel>>,
}

impl SimRobotConfig {
    /// Checks the motion and gripper settings against `model`'s URDF; the message names
    /// `section.key` (e.g. `sim.joint_speed`).
    pub fn check(&self, model: &RobotModel, section: &str) -> std::result::Result<(), String> {
        let fastest = model
            .arm_joints()
            .map(|j| j.limits.velocity)
            .fold(0.0f32, f32::max);
        let v = self.joint_speed;
        if !(v.is_finite() && v > 0.0) {
            return Err(format!(
                "{section}.joint_speed = {v} must be a positive number (rad/s)"
            ));
        }
        if v > fastest * (1.0 + 1e-6) {
            return Err(format!(
                "{section}.joint_speed = {v} rad/s exceeds the URDF's fastest joint ({fastest} rad/s); \
                 the simulator moves no joint faster than its URDF limit"
            ));
        }
        for (key, tol, max_tol, unit) in [
            (
                "joint_tolerance",
                self.joint_tolerance,
                MAX_JOINT_TOLERANCE,
                "rad",
            ),
            ("tcp_tolerance", self.tcp_tolerance, MAX_TCP_TOLERANCE, "m"),
        ] {
            if !(tol.is_finite() && tol > 0.0 && tol <= max_tol) {
                return Err(format!(
                    "{section}.{key} = {tol} {unit} must lie in (0, {max_tol}] {unit}"
                ));
            }
        }
        let effort = finger_effort(model);
        let f = self.open_force.unwrap_or(effort);
        if !(f.is_finite() && f > 0.0 && f <= effort * (1.0 + 1e-6)) {
            return Err(format!(
                "{section}.open_force = {f} N must lie in (0, {effort}] N (the fingers' URDF effort)"
            ));
        }
        let t = self.finger_torsion;
        if !(t.is_finite() && (0.0..=MAX_FINGER_TORSION).contains(&t)) {
            return Err(format!(
                "{section}.finger_torsion = {t} m must lie in [0, {MAX_FINGER_TORSION}] m"
            ));
        }
        if !(self.max_range.is_finite() && self.max_range > 0.0) {
            return Err(format!(
                "{section}.max_range = {} m must be a positive number",
                self.max_range
            ));
        }
        if !(self.min_range.is_finite() && (0.0..self.max_range).contains(&self.min_range)) {
            return Err(format!(
                "{section}.min_range = {} m must lie in [0, max_range)",
                self.min_range
            ));
        }
        Ok(())
    }
}

impl Default for SimRobotConfig {
    fn default() -> Self {
        SimRobotConfig {
            joint_speed: 1.5,
            joint_tolerance: 0.01,
            tcp_tolerance: 0.001,
            open_force: None,
            intrinsics: Intrinsics::default(),
            max_range: 2.0,
            min_range: 0.0,
            noise: NoiseModel::default(),
            hand_eye_error: [0.0; 6],
            fingers_in_view: true,
            finger_torsion: crate::sim::soft_finger::FINGER_TORSION,
            seed: 0,
            arm: None,
        }
    }
}

/// The smaller of the two finger joints' URDF efforts (N).
fn finger_effort(model: &RobotModel) -> f32 {
    model
        .finger_joints()
        .iter()
        .map(|j| j.limits.effort)
        .fold(f32::INFINITY, f32::min)
}

impl SimRobotConfig {
    /// The arm this configuration simulates: [`SimRobotConfig::arm`], else the embedded arm.
    pub fn model(&self) -> RobotModel {
        self.arm
            .as_deref()
            .cloned()
            .unwrap_or_else(RobotModel::default_arm)
    }

    /// The force that opens the fingers (N).
    pub fn open_force(&self, model: &RobotModel) -> f32 {
        self.open_force.unwrap_or_else(|| finger_effort(model))
    }
}
