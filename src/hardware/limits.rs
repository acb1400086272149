//! The safety limits: [`SafetyConfig`] (a robot file's `[safety]` section), [`SafetyLimits`]
//! (the concrete limits the safety layer enforces) and how a configuration is checked against the
//! URDF via [`RobotModel`] and resolved into limits that may only tighten the URDF's.

use crate::error::{Error, Result};
use crate::math::Vec3;
use crate::robot::{ArmQ, RobotModel};
use serde::{Deserialize, Serialize};

/// An axis-aligned box in the world frame (metres).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorkspaceBox {
    /// Lower corner (x, y, z).
    pub min: [f32; 3],
    /// Upper corner (x, y, z).
    pub max: [f32; 3],
}

impl WorkspaceBox {
    /// Distance from `p` to the nearest face, positive inside, negative outside, with that face's
    /// axis (0 = x) and whether it is the upper face.
    pub fn inside_distance(&self, p: &Vec3) -> (f32, usize, bool) {
        let mut best = (f32::INFINITY, 0, false);
        for a in 0..3 {
            for (d, upper) in [(p[a] - self.min[a], false), (self.max[a] - p[a], true)] {
                if d < best.0 || d.is_nan() {
                    best = (d, a, upper);
                }
            }
        }
        best
    }

    /// `Ok` if `p` lies in the box, else the refusal naming `what`'s axis; `context` ends the
    /// message (e.g. where on the path).
    pub fn check(&self, p: &Vec3, what: &str, context: &str) -> Result<()> {
        let (d, a, upper) = self.inside_distance(p);
        if d >= 0.0 {
            return Ok(());
        }
        Err(self.refusal(p, what, a, upper, context))
    }

    fn refusal(&self, p: &Vec3, what: &str, a: usize, upper: bool, context: &str) -> Error {
        let axis = ["x", "y", "z"][a];
        let (side, bound) = if upper {
            ("above the workspace maximum", self.max[a])
        } else {
            ("below the workspace minimum", self.min[a])
        };
        Error::Limit {
            joint: format!("{what}.{axis}"),
            msg: format!("{what} {axis} = {:.4} m {side} {bound:.4} m{context}", p[a]),
        }
    }
}

/// Safety settings (TOML / JSON). Values left out come from the URDF via the robot model or
/// are the defaults below; a configuration may only tighten both: every value must lie on the
/// strict side of the URDF's limit and of the default (the layer's own envelope).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyConfig {
    /// Margin kept inside each joint's URDF position limits (rad).
    pub position_margin: f32,
    /// Factor (0, 1] applied to the velocity limits.
    pub velocity_scale: f32,
    /// Per-joint velocity limits (rad/s), at most the URDF's; left out = the URDF's.
    pub max_velocity: Option<Vec<f32>>,
    /// The URDF has no acceleration limits: by default each joint may reach its velocity limit
    /// in this many seconds (a = v / acceleration_time).
    pub acceleration_time: f32,
    /// Per-joint acceleration limits (rad/s²); left out = velocity / `acceleration_time`.
    pub max_acceleration: Option<Vec<f32>>,
    /// Largest distance (rad) between a joint's measured position and its commanded target.
    pub max_joint_step: f32,
    /// Lower corner of the tcp's workspace box (m); left out = `[-R, -R, 0]` with R the arm's
    /// reach bound from the URDF (z = 0 is the robot base plane).
    pub workspace_min: Option<[f32; 3]>,
    /// Upper corner of the tcp's workspace box (m); left out = `[R, R, R]`.
    pub workspace_max: Option<[f32; 3]>,
    /// Largest tcp speed of a linear move (m/s).
    pub max_tcp_speed: f32,
    /// Largest tcp angular speed of a linear move (rad/s).
    pub max_tcp_angular_speed: f32,
    /// Smallest grip force (N).
    pub min_grip_force: f32,
    /// Largest grip force (N); left out = the finger joints' URDF effort.
    pub max_grip_force: Option<f32>,
    /// Largest gripper opening (m); left out = the URDF gripper's maximum opening.
    pub max_opening: Option<f32>,
    /// Largest timeout of a move and longest wait (s).
    pub max_timeout_s: f64,
    /// Wall-clock allowance of a move or wait beyond its timeout before the watchdog stops (s).
    pub watchdog_margin_s: f64,
    /// Wall-clock limit of a gripper command (s).
    pub gripper_watchdog_s: f64,
    /// Wall-clock limit of reads and captures (s).
    pub watchdog_s: f64,
}

impl Default for SafetyConfig {
    fn default() -> Self {
        SafetyConfig {
            position_margin: 0.0,
            velocity_scale: 1.0,
            max_velocity: None,
            acceleration_time: 0.5,
            max_acceleration: None,
            max_joint_step: std::f32::consts::FRAC_PI_2,
            workspace_min: None,
            workspace_max: None,
            max_tcp_speed: 0.25,
            max_tcp_angular_speed: 1.0,
            min_grip_force: 1.0,
            max_grip_force: None,
            max_opening: None,
            max_timeout_s: 60.0,
            watchdog_margin_s: 2.0,
            gripper_watchdog_s: 5.0,
            watchdog_s: 2.0,
        }
    }
}

/// `Ok` when `v` (the robot file's `safety.field`) is at most the layer's own limit `bound`: a
/// robot file may only tighten.
fn at_most(field: &str, v: f32, bound: f32, unit: &str) -> Result<()> {
    if v <= bound * (1.0 + 1e-6) + 1e-9 {
        return Ok(());
    }
    Err(loosens(field, v, "above", bound, unit))
}

/// `Ok` when `v` is at least the layer's own limit `bound` (a larger value is the tighter one).
fn at_least(field: &str, v: f32, bound: f32, unit: &str) -> Result<()> {
    if v >= bound - bound.abs() * 1e-6 - 1e-9 {
        return Ok(());
    }
    Err(loosens(field, v, "below", bound, unit))
}

fn loosens(field: &str, v: f32, side: &str, bound: f32, unit: &str) -> Error {
    Error::invalid(
        format!("safety.{field}"),
        format!(
            "{v} {unit} is {side} the safety layer's own limit {bound} {unit}: a robot file may \
             only tighten limits"
        ),
    )
}

/// The resolved limits the layer enforces (all values concrete).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SafetyLimits {
    /// Arm joint names in chain order.
    pub joint_names: Vec<String>,
    /// Lowest allowed target per joint (URDF lower + margin), rad.
    pub lower: ArmQ,
    /// Highest allowed target per joint (URDF upper − margin), rad.
    pub upper: ArmQ,
    /// Velocity limit per joint, rad/s.
    pub velocity: ArmQ,
    /// Acceleration limit per joint, rad/s².
    pub acceleration: ArmQ,
    /// Largest step between the measured joints and a target, rad.
    pub max_joint_step: f32,
    /// Workspace box of the tcp.
    pub workspace: WorkspaceBox,
    /// Largest tcp speed of a linear move, m/s.
    pub max_tcp_speed: f32,
    /// Largest tcp angular speed of a linear move, rad/s.
    pub max_tcp_angular_speed: f32,
    /// Smallest grip force, N.
    pub min_grip_force: f32,
    /// Largest grip force, N.
    pub max_grip_force: f32,
    /// Largest gripper opening, m.
    pub max_opening: f32,
    /// Largest move timeout and wait, s.
    pub max_timeout_s: f64,
    /// Watchdog allowance beyond a move's timeout, s.
    pub watchdog_margin_s: f64,
    /// Watchdog limit of gripper commands, s.
    pub gripper_watchdog_s: f64,
    /// Watchdog limit of reads and captures, s.
    pub watchdog_s: f64,
}

/// Shortest time (s) to move a distance `d` from rest to rest with a trapezoidal velocity
/// profile within velocity `v` and acceleration `a`.
pub fn min_move_duration(d: f32, v: f32, a: f32) -> f32 {
    let d = d.abs();
    if d * a >= v * v {
        d / v + v / a
    } else {
        2.0 * (d / a).sqrt()
    }
}

/// Upper bounds `Rᵢ` on the distance from each arm joint's axis to the tcp: the sum of the
/// URDF joint offsets after joint i on the way to the hand link, plus the tcp's offset from
/// the hand.
pub fn tcp_lever_bounds(model: &RobotModel) -> ArmQ {
    let joints = model.joints();
    let hand_to_tcp = model.t_hand_tcp().translation.vector.norm();
    // The joints from the hand link up to the root.
    let mut path = vec![];
    let mut link = model.hand_link().to_string();
    while let Some(ji) = model.link(&link).and_then(|l| l.parent_joint) {
        path.push(ji);
        link = joints[ji].parent.clone();
    }
    path.reverse();
    let arm: Vec<&str> = model.arm_joints().map(|j| j.name.as_str()).collect();
    ArmQ::from_fn(arm.len(), |i| {
        let after = path
            .iter()
            .position(|&j| joints[j].name == arm[i])
            .map_or(0, |k| k + 1);
        path[after..]
            .iter()
            .map(|&j| joints[j].origin.translation.vector.norm())
            .sum::<f32>()
            + hand_to_tcp
    })
}

impl SafetyConfig {
    /// This configuration with every model-derived value filled in from `model` (what
    /// [`SafetyConfig::resolve`] would use).
    pub fn from_model(model: &RobotModel) -> Result<Self> {
        let l = SafetyConfig::default().resolve(model)?;
        Ok(SafetyConfig {
            max_velocity: Some(l.velocity.to_vec()),
            max_acceleration: Some(l.acceleration.to_vec()),
            workspace_min: Some(l.workspace.min),
            workspace_max: Some(l.workspace.max),
            max_grip_force: Some(l.max_grip_force),
            max_opening: Some(l.max_opening),
            ..SafetyConfig::default()
        })
    }

    /// Checks the configuration against `model` and resolves it into concrete limits; errors
    /// name the field.
    pub fn resolve(&self, model: &RobotModel) -> Result<SafetyLimits> {
        let bad = |field: &str, msg: String| Error::invalid(format!("safety.{field}"), msg);
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("{v} must be a positive number")))
            }
        };
        let arm: Vec<_> = model.arm_joints().cloned().collect();
        let names: Vec<String> = arm.iter().map(|j| j.name.clone()).collect();
        let m = self.position_margin;
        if !(m.is_finite() && m >= 0.0) {
            return Err(bad("position_margin", format!("{m} must be ≥ 0")));
        }
        let n = arm.len();
        let (mut lower, mut upper) = (ArmQ::zeros(n), ArmQ::zeros(n));
        for (i, j) in arm.iter().enumerate() {
            lower[i] = j.limits.lower + m;
            upper[i] = j.limits.upper - m;
            if lower[i] >= upper[i] {
                return Err(bad(
                    "position_margin",
                    format!(
                        "{m} rad leaves no range for {} ([{}, {}] rad)",
                        j.name, j.limits.lower, j.limits.upper
                    ),
                ));
            }
        }
        let s = self.velocity_scale;
        if !(s.is_finite() && s > 0.0 && s <= 1.0) {
            return Err(bad("velocity_scale", format!("{s} must lie in (0, 1]")));
        }
        let per_joint = |field: &str, v: &Option<Vec<f32>>| -> Result<Option<ArmQ>> {
            let Some(v) = v else { return Ok(None) };
            if v.len() != n {
                return Err(bad(field, format!("{} values for {n} arm joints", v.len())));
            }
            for (i, &x) in v.iter().enumerate() {
                if !(x.is_finite() && x > 0.0) {
                    return Err(bad(
                        &format!("{field}[{i}]"),
                        format!("{x} ({}) must be a positive number", names[i]),
                    ));
                }
            }
            Ok(Some(ArmQ::from_fn(n, |i| v[i])))
        };
        let urdf_v = ArmQ::from_fn(n, |i| arm[i].limits.velocity);
        let base_v = per_joint("max_velocity", &self.max_velocity)?.unwrap_or(urdf_v);
        for i in 0..n {
            if base_v[i] > urdf_v[i] * (1.0 + 1e-6) {
                return Err(bad(
                    &format!("max_velocity[{i}]"),
                    format!(
                        "{} rad/s exceeds {}'s URDF limit {} rad/s (the configuration may only tighten the URDF's limits)",
                        base_v[i], names[i], urdf_v[i]
                    ),
                ));
            }
        }
        let velocity = ArmQ::from_fn(n, |i| base_v[i] * s);
        let d = SafetyConfig::default();
        positive("acceleration_time", self.acceleration_time as f64)?;
        at_least(
            "acceleration_time",
            self.acceleration_time,
            d.acceleration_time,
            "s",
        )?;
        let acceleration = per_joint("max_acceleration", &self.max_acceleration)?
            .unwrap_or(ArmQ::from_fn(n, |i| velocity[i] / self.acceleration_time));
        for i in 0..n {
            at_most(
                &format!("max_acceleration[{i}]"),
                acceleration[i],
                urdf_v[i] / d.acceleration_time,
                "rad/s²",
            )?;
        }
        positive("max_joint_step", self.max_joint_step as f64)?;
        at_most(
            "max_joint_step",
            self.max_joint_step,
            d.max_joint_step,
            "rad",
        )?;
        let reach = tcp_lever_bounds(model)[0]
            + model
                .arm_joints()
                .next()
                .map(|j| j.origin.translation.vector.norm())
                .unwrap_or(0.0);
        let (reach_min, reach_max) = ([-reach, -reach, 0.0], [reach, reach, reach]);
        let workspace = WorkspaceBox {
            min: self.workspace_min.unwrap_or(reach_min),
            max: self.workspace_max.unwrap_or(reach_max),
        };
        for a in 0..3 {
            let (lo, hi) = (workspace.min[a], workspace.max[a]);
            let axis = ["x", "y", "z"][a];
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(bad(
                    "workspace_min",
                    format!("axis {axis}: [{lo}, {hi}] is not a finite range with min < max"),
                ));
            }
            at_least(&format!("workspace_min[{a}]"), lo, reach_min[a], "m")?;
            at_most(&format!("workspace_max[{a}]"), hi, reach_max[a], "m")?;
        }
        positive("max_tcp_speed", self.max_tcp_speed as f64)?;
        at_most("max_tcp_speed", self.max_tcp_speed, d.max_tcp_speed, "m/s")?;
        positive("max_tcp_angular_speed", self.max_tcp_angular_speed as f64)?;
        let (w, dw) = (self.max_tcp_angular_speed, d.max_tcp_angular_speed);
        at_most("max_tcp_angular_speed", w, dw, "rad/s")?;
        let effort = model.finger_joints()[0].limits.effort;
        let max_grip_force = self.max_grip_force.unwrap_or(effort);
        positive("max_grip_force", max_grip_force as f64)?;
        if max_grip_force > effort * (1.0 + 1e-6) {
            return Err(bad(
                "max_grip_force",
                format!("{max_grip_force} N exceeds the fingers' URDF effort {effort} N"),
            ));
        }
        let f0 = self.min_grip_force;
        if !(f0.is_finite() && f0 >= 0.0 && f0 < max_grip_force) {
            return Err(bad(
                "min_grip_force",
                format!("{f0} N must lie in [0, max_grip_force = {max_grip_force}) N"),
            ));
        }
        at_least(
            "min_grip_force",
            f0,
            d.min_grip_force.min(max_grip_force),
            "N",
        )?;
        let urdf_open = model.max_opening();
        let max_opening = self.max_opening.unwrap_or(urdf_open);
        positive("max_opening", max_opening as f64)?;
        if max_opening > urdf_open + 1e-6 {
            return Err(bad(
                "max_opening",
                format!("{max_opening} m exceeds the URDF gripper's opening {urdf_open} m"),
            ));
        }
        for (field, v, dv) in [
            ("max_timeout_s", self.max_timeout_s, d.max_timeout_s),
            (
                "watchdog_margin_s",
                self.watchdog_margin_s,
                d.watchdog_margin_s,
            ),
            (
                "gripper_watchdog_s",
                self.gripper_watchdog_s,
                d.gripper_watchdog_s,
            ),
            ("watchdog_s", self.watchdog_s, d.watchdog_s),
        ] {
            positive(field, v)?;
            at_most(field, v as f32, dv as f32, "s")?;
        }
        Ok(SafetyLimits {
            joint_names: names,
            lower,
            upper,
            velocity,
            acceleration,
            max_joint_step: self.max_joint_step,
            workspace,
            max_tcp_speed: self.max_tcp_speed,
            max_tcp_angular_speed: self.max_tcp_angular_speed,
            min_grip_force: f0,
            max_grip_force,
            max_opening,
            max_timeout_s: self.max_timeout_s,
            watchdog_margin_s: self.watchdog_margin_s,
            gripper_watchdog_s: self.gripper_watchdog_s,
            watchdog_s: self.watchdog_s,
        })
    }
}

impl SafetyLimits {
    /// The default limits of `model` (a default [`SafetyConfig`] resolved).
    pub fn from_model(model: &RobotModel) -> Result<Self> {
        SafetyConfig::default().resolve(model)
    }

    /// Shortest time (s) a rest-to-rest joint move from `from` to `to` needs within the
    /// velocity and acceleration limits, with the joint that needs it.
    pub fn min_duration(&self, from: &[f32], to: &[f32]) -> (f32, usize) {
        (0..self.velocity.len().min(from.len()).min(to.len()))
            .map(|i| {
                (
                    min_move_duration(to[i] - from[i], self.velocity[i], self.acceleration[i]),
                    i,
                )
            })
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn min_move_duration_cruises_or_not() {
        // Cruises: d·a = 4 ≥ v² = 1, so d/v + v/a = 2 + 0.5.
        assert!((min_move_duration(2.0, 1.0, 2.0) - 2.5).abs() < 1e-6);
        // Never reaches v: 2·√(d/a) = 2·√(0.5 / 2) = 1.
        assert!((min_move_duration(-0.5, 2.0, 2.0) - 1.0).abs() < 1e-6);
        assert_eq!(min_move_duration(0.0, 1.0, 1.0), 0.0);
    }

    #[test]
    fn workspace_box_distances_and_refusals() {
        let ws = WorkspaceBox {
            min: [-1.0, -1.0, 0.0],
            max: [1.0, 1.0, 2.0],
        };
        let (d, a, upper) = ws.inside_distance(&Vec3::new(0.0, 0.0, 0.25));
        assert_eq!((a, upper), (2, false));
        assert!((d - 0.25).abs() < 1e-6);
        let (d, a, upper) = ws.inside_distance(&Vec3::new(1.5, 0.0, 1.0));
        assert_eq!((a, upper), (0, true));
        assert!((d + 0.5).abs() < 1e-6);
        assert!(ws.check(&Vec3::new(0.0, 0.0, 1.0), "tcp", "").is_ok());
        match ws.check(&Vec3::new(0.0, 0.0, -0.1), "tcp", " at the end") {
            Err(Error::Limit { joint, msg }) => {
                assert_eq!(joint, "tcp.z");
                assert!(msg.contains("below the workspace minimum"), "{msg}");
                assert!(msg.ends_with(" at the end"), "{msg}");
            }
            other => panic!("expected a limit, got {other:?}"),
        }
    }

    #[test]
    fn default_config_resolves_and_round_trips_through_from_model() {
        let model = RobotModel::default_arm();
        let l = SafetyLimits::from_model(&model).unwrap();
        assert_eq!(l.joint_names, model.arm_joint_names());
        let c = SafetyConfig::from_model(&model).unwrap();
        assert_eq!(c.resolve(&model).unwrap(), l);
    }

    #[test]
    fn resolve_refuses_loosening_and_names_the_field() {
        let model = RobotModel::default_arm();
        let c = SafetyConfig {
            velocity_scale: 1.5,
            ..SafetyConfig::default()
        };
        let e = c.resolve(&model).unwrap_err().to_string();
        assert!(e.contains("safety.velocity_scale"), "{e}");
        let c = SafetyConfig {
            max_velocity: Some(vec![1.0; 6]),
            ..SafetyConfig::default()
        };
        let e = c.resolve(&model).unwrap_err().to_string();
        assert!(e.contains("safety.max_velocity"), "{e}");
    }
}
