//! The safety layer: [`Safe`] wraps any [`Robot`] and is itself a [`Robot`]. Every command is
//! checked against [`SafetyLimits`] (from the URDF via [`RobotModel`], tightened by a
//! [`SafetyConfig`]) before it reaches the inner adapter; a command that breaks a limit is
//! refused with [`Error::Limit`] naming the joint or axis and the limit, and the inner adapter
//! never sees it.
//!
//! What is checked, and how:
//! - **NaN / infinity** in any argument (targets, poses, speeds, timeouts, widths, forces).
//! - **Joint positions**: targets within the URDF limits less `position_margin`.
//! - **Maximum step**: each joint's distance from its *measured* position (read from the inner
//!   adapter just before the move) at most `max_joint_step`.
//! - **Velocity and acceleration**: the trait's moves start and end at rest and must arrive
//!   within `timeout`, so a move's velocity is implied by its displacement and its timeout. The
//!   layer computes the shortest time a trapezoidal velocity profile within each joint's
//!   velocity limit `v` and acceleration limit `a` needs for the displacement `d`
//!   (`d/v + v/a`, or `2·√(d/a)` when it never reaches `v`, see [`min_move_duration`]) and refuses
//!   a move whose timeout is shorter: it could only be met by breaking a limit. The inner
//!   adapter must time its trajectories within the same limits (a live driver sends
//!   [`SafetyLimits::velocity`] and [`SafetyLimits::acceleration`] to its controller).
//! - **Workspace box** for the tool centre point (tcp): for a joint move, the tcp along the
//!   whole joint-space straight path is proven inside the box: the path is cut into pieces whose
//!   tcp displacement is bounded by `Σ Rᵢ·|Δqᵢ|` (`Rᵢ` = an upper bound on the distance from joint
//!   i's axis to the tcp, from the URDF's link offsets), and a piece is accepted when the inside
//!   distances of its two ends add up to at least that bound, else it is halved (to 1/4096 of the
//!   path). For a Cartesian move the start and end poses are checked (the box is convex, so the
//!   straight segment between them is inside too).
//! - **Pose moves** are turned into joint moves by the layer's IK (seeded with the measured
//!   joints), so every joint check applies; the inner adapter receives `move_joints`.
//! - **Linear moves**: tcp speed at most `max_tcp_speed` (and `max_tcp_angular_speed`); the
//!   layer solves IK along the line every 5 mm / 0.05 rad and checks every waypoint against the
//!   position limits, the total displacement against `max_joint_step`, and the joint speed
//!   between waypoints (at the commanded tcp speed) against the velocity limits. The ramps at the
//!   ends of a constant-speed line are the adapter's business.
//! - **Gripper**: opening within `[0, max_opening]`, grip force within
//!   `[min_grip_force, max_grip_force]`.
//! - **Timeouts and waits** at most `max_timeout_s`.
//! - **Watchdog**: each inner call runs under a wall-clock limit (a move's timeout plus
//!   `watchdog_margin_s`; `gripper_watchdog_s` for the gripper; `watchdog_s` for reads and
//!   captures). A call that overruns returns [`Error::Timeout`], the stop hook (see
//!   [`Safe::set_stop_hook`]) runs as soon as the deadline passes, and the layer latches
//!   *stopped*: every further motion command is refused until [`Safe::reset`].
//! - **Readings**: a joint state or frame with NaN, or of the wrong size, is an
//!   [`Error::Hardware`]; no move is planned from it.

use super::watchdog::{Overrun, StopHook, Watchdog};
use super::{JointState, Robot};
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::{line_poses, Iso3, Vec3};
use crate::robot::{ArmQ, IkOptions, RobotModel, DOF, TCP_LINK};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Depth of the halving in the workspace path check (pieces down to 1/4096 of the path).
const PATH_DEPTH: u32 = 12;
/// Initial pieces of a joint path are cut so their tcp displacement bound is at most this (m).
const PATH_PIECE_M: f32 = 0.02;
/// Waypoint spacing of the linear-move check: 5 mm of translation or 0.05 rad of rotation.
const LINE_STEP_M: f32 = 0.005;
const LINE_STEP_RAD: f32 = 0.05;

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

/// Safety settings (TOML / JSON). Values left out come from the URDF via the robot model; a
/// configuration may only tighten the URDF's limits.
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
/// URDF joint offsets after joint i on the way to the tcp link.
pub fn tcp_lever_bounds(model: &RobotModel) -> ArmQ {
    let joints = model.joints();
    // The joints from the tcp link up to the root.
    let mut path = vec![];
    let mut link = TCP_LINK.to_string();
    while let Some(ji) = model.link(&link).and_then(|l| l.parent_joint) {
        path.push(ji);
        link = joints[ji].parent.clone();
    }
    path.reverse();
    let arm: Vec<&str> = model.arm_joints().map(|j| j.name.as_str()).collect();
    std::array::from_fn(|i| {
        let after = path
            .iter()
            .position(|&j| joints[j].name == arm[i])
            .map_or(0, |k| k + 1);
        path[after..]
            .iter()
            .map(|&j| joints[j].origin.translation.vector.norm())
            .sum()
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
        let (mut lower, mut upper) = ([0.0; DOF], [0.0; DOF]);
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
            if v.len() != DOF {
                return Err(bad(
                    field,
                    format!("{} values for {DOF} arm joints", v.len()),
                ));
            }
            for (i, &x) in v.iter().enumerate() {
                if !(x.is_finite() && x > 0.0) {
                    return Err(bad(
                        &format!("{field}[{i}]"),
                        format!("{x} ({}) must be a positive number", names[i]),
                    ));
                }
            }
            Ok(Some(std::array::from_fn(|i| v[i])))
        };
        let urdf_v: ArmQ = std::array::from_fn(|i| arm[i].limits.velocity);
        let base_v = per_joint("max_velocity", &self.max_velocity)?.unwrap_or(urdf_v);
        for i in 0..DOF {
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
        let velocity: ArmQ = std::array::from_fn(|i| base_v[i] * s);
        positive("acceleration_time", self.acceleration_time as f64)?;
        let acceleration = per_joint("max_acceleration", &self.max_acceleration)?.unwrap_or(
            std::array::from_fn(|i| velocity[i] / self.acceleration_time),
        );
        positive("max_joint_step", self.max_joint_step as f64)?;
        if model.link(TCP_LINK).is_none() {
            return Err(Error::invalid(
                "robot model",
                format!("no `{TCP_LINK}` link"),
            ));
        }
        let reach = tcp_lever_bounds(model)[0]
            + model
                .arm_joints()
                .next()
                .map(|j| j.origin.translation.vector.norm())
                .unwrap_or(0.0);
        let workspace = WorkspaceBox {
            min: self.workspace_min.unwrap_or([-reach, -reach, 0.0]),
            max: self.workspace_max.unwrap_or([reach, reach, reach]),
        };
        for a in 0..3 {
            let (lo, hi) = (workspace.min[a], workspace.max[a]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(bad(
                    "workspace_min",
                    format!(
                        "axis {}: [{lo}, {hi}] is not a finite range with min < max",
                        ["x", "y", "z"][a]
                    ),
                ));
            }
        }
        positive("max_tcp_speed", self.max_tcp_speed as f64)?;
        positive("max_tcp_angular_speed", self.max_tcp_angular_speed as f64)?;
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
        let urdf_open = model.max_opening();
        let max_opening = self.max_opening.unwrap_or(urdf_open);
        positive("max_opening", max_opening as f64)?;
        if max_opening > urdf_open + 1e-6 {
            return Err(bad(
                "max_opening",
                format!("{max_opening} m exceeds the URDF gripper's opening {urdf_open} m"),
            ));
        }
        positive("max_timeout_s", self.max_timeout_s)?;
        positive("watchdog_margin_s", self.watchdog_margin_s)?;
        positive("gripper_watchdog_s", self.gripper_watchdog_s)?;
        positive("watchdog_s", self.watchdog_s)?;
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
        (0..DOF.min(from.len()).min(to.len()))
            .map(|i| {
                (
                    min_move_duration(to[i] - from[i], self.velocity[i], self.acceleration[i]),
                    i,
                )
            })
            .fold((0.0, 0), |a, b| if b.0 > a.0 { b } else { a })
    }
}

/// Counts of what the layer passed and refused.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct SafetyStats {
    /// Commands passed to the inner adapter.
    pub passed: usize,
    /// Commands refused by the layer.
    pub refused: usize,
    /// Refusals by the joint or axis named.
    pub refused_by: BTreeMap<String, usize>,
    /// Watchdog overruns.
    pub overruns: usize,
}

/// A [`Robot`] behind the safety layer (see the module docs).
pub struct Safe<R: Robot> {
    inner: R,
    model: RobotModel,
    limits: SafetyLimits,
    /// IK settings used to turn pose and linear moves into joint positions.
    pub ik: IkOptions,
    lever: ArmQ,
    watchdog: Watchdog,
    stopped: Option<String>,
    stats: SafetyStats,
}

fn limit(joint: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Limit {
        joint: joint.into(),
        msg: msg.into(),
    }
}

/// Refuses a pose with a non-finite or non-unit component.
fn check_pose(t: &Iso3, what: &str) -> Result<()> {
    let p = &t.translation.vector;
    let q = &t.rotation.coords;
    if let Some(i) = p.iter().position(|v| !v.is_finite()) {
        return Err(limit(
            format!("{what}.{}", ["x", "y", "z"][i]),
            format!("target {what} position has {}", p[i]),
        ));
    }
    if q.iter().any(|v| !v.is_finite()) || (q.norm() - 1.0).abs() > 1e-3 {
        return Err(limit(
            format!("{what}.rotation"),
            format!(
                "target {what} rotation {:?} is not a unit quaternion",
                q.as_slice()
            ),
        ));
    }
    Ok(())
}

impl<R: Robot> Safe<R> {
    /// Wraps `inner`; `config` is resolved against `model` (the URDF of the arm behind `inner`).
    pub fn new(inner: R, model: RobotModel, config: &SafetyConfig) -> Result<Self> {
        let limits = config.resolve(&model)?;
        Ok(Self::with_limits(inner, model, limits))
    }

    /// Wraps `inner` with already resolved limits.
    pub fn with_limits(inner: R, model: RobotModel, limits: SafetyLimits) -> Self {
        let lever = tcp_lever_bounds(&model);
        Safe {
            inner,
            model,
            limits,
            ik: IkOptions::default(),
            lever,
            watchdog: Watchdog::new(),
            stopped: None,
            stats: SafetyStats::default(),
        }
    }

    /// The wrapped adapter (read only).
    pub fn inner(&self) -> &R {
        &self.inner
    }

    /// The wrapped adapter, mutable: calls through it **bypass the safety layer** (for
    /// simulator truth and resets in tests).
    pub fn inner_mut(&mut self) -> &mut R {
        &mut self.inner
    }

    /// Unwraps the adapter.
    pub fn into_inner(self) -> R {
        self.inner
    }

    /// The robot model the limits come from.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// The limits enforced.
    pub fn limits(&self) -> &SafetyLimits {
        &self.limits
    }

    /// What has been passed and refused so far.
    pub fn stats(&self) -> &SafetyStats {
        &self.stats
    }

    /// Sets the hook the watchdog runs (on its own thread) as soon as an inner call overruns
    /// its limit, e.g. to cancel the driver's trajectory goal.
    pub fn set_stop_hook(&mut self, hook: StopHook) {
        self.watchdog.set_stop_hook(hook);
    }

    /// Why the layer is stopped (after a watchdog overrun), if it is.
    pub fn stopped(&self) -> Option<&str> {
        self.stopped.as_deref()
    }

    /// Clears the stopped state after the cause has been dealt with.
    pub fn reset(&mut self) {
        self.stopped = None;
    }

    fn refuse<T>(&mut self, e: Error) -> Result<T> {
        self.stats.refused += 1;
        let key = match &e {
            Error::Limit { joint, .. } => joint.clone(),
            Error::Unreachable(_) => "unreachable".into(),
            other => other.to_string(),
        };
        *self.stats.refused_by.entry(key).or_default() += 1;
        Err(e)
    }

    fn check_running(&self) -> Result<()> {
        match &self.stopped {
            Some(why) => Err(limit(
                "watchdog",
                format!("the safety layer is stopped ({why}); check the arm, then call reset()"),
            )),
            None => Ok(()),
        }
    }

    fn check_timeout(&self, timeout: f64, what: &str) -> Result<()> {
        let max = self.limits.max_timeout_s;
        if !(timeout.is_finite() && timeout > 0.0 && timeout <= max) {
            return Err(limit(
                what,
                format!("{what} {timeout} s must be a positive number of at most {max} s"),
            ));
        }
        Ok(())
    }

    /// Runs an inner call under the watchdog; an overrun stops the layer.
    fn guarded<T>(
        &mut self,
        what: &str,
        limit_s: f64,
        f: impl FnOnce(&mut R) -> Result<T>,
    ) -> Result<T> {
        let inner = &mut self.inner;
        let (out, overrun) = self.watchdog.run(what, limit_s, || f(inner));
        if let Some(Overrun {
            what,
            limit_s,
            elapsed_s,
            ..
        }) = overrun
        {
            self.stats.overruns += 1;
            let why =
                format!("{what} took {elapsed_s:.2} s, more than the watchdog's {limit_s:.2} s");
            self.stopped = Some(why.clone());
            return Err(Error::Timeout(format!("{why}; the safety layer stopped")));
        }
        out
    }

    /// Reads and validates the measured arm joints.
    fn measured(&mut self) -> Result<ArmQ> {
        let s = self.joint_state()?;
        Ok(std::array::from_fn(|i| s.positions[i]))
    }

    /// Checks a joint move from `from` to `target` within `timeout` (nothing is sent).
    pub fn check_joint_move(&self, from: &[f32], target: &[f32], timeout: f64) -> Result<()> {
        let l = &self.limits;
        if target.len() != DOF {
            return Err(limit(
                "joint target",
                format!("{} values for {DOF} arm joints", target.len()),
            ));
        }
        for i in 0..DOF {
            let (v, name) = (target[i], &l.joint_names[i]);
            if !v.is_finite() {
                return Err(limit(name, format!("target {v} is not a number")));
            }
            if v < l.lower[i] || v > l.upper[i] {
                return Err(limit(
                    name,
                    format!(
                        "target {v:.4} rad outside the position limits [{:.4}, {:.4}] rad",
                        l.lower[i], l.upper[i]
                    ),
                ));
            }
            let step = (v - from[i]).abs();
            if step > l.max_joint_step {
                return Err(limit(
                    name,
                    format!(
                        "step {step:.4} rad from the measured {:.4} rad exceeds the maximum step {:.4} rad between commands",
                        from[i], l.max_joint_step
                    ),
                ));
            }
        }
        self.check_timeout(timeout, "timeout")?;
        let (need, i) = l.min_duration(from, target);
        if (need as f64) > timeout {
            return Err(limit(
                &l.joint_names[i],
                format!(
                    "moving {:.4} rad within the {timeout:.3} s timeout breaks the velocity limit {:.4} rad/s or the acceleration limit {:.4} rad/s² (needs at least {need:.3} s)",
                    (target[i] - from[i]).abs(),
                    l.velocity[i],
                    l.acceleration[i]
                ),
            ));
        }
        self.check_joint_path(from, target)
    }

    /// Proves the tcp stays in the workspace along the joint-space straight path (module docs).
    fn check_joint_path(&self, from: &[f32], to: &[f32]) -> Result<()> {
        let q_at = |s: f32| -> ArmQ { std::array::from_fn(|i| from[i] + (to[i] - from[i]) * s) };
        let bound = |s0: f32, s1: f32| -> f32 {
            (0..DOF)
                .map(|i| self.lever[i] * ((to[i] - from[i]) * (s1 - s0)).abs())
                .sum()
        };
        let ws = &self.limits.workspace;
        let tcp = |s: f32| -> Result<Vec3> {
            let p = self.model.tcp_pose(&q_at(s))?.translation.vector;
            ws.check(
                &p,
                "tcp",
                &format!(" at {:.0} % of the joint path", s * 100.0),
            )?;
            Ok(p)
        };
        let pieces = (bound(0.0, 1.0) / PATH_PIECE_M).ceil().clamp(1.0, 4096.0) as usize;
        let mut stack: Vec<(f32, f32, Vec3, Vec3, u32)> = Vec::new();
        let mut prev = (0.0, tcp(0.0)?);
        for k in 1..=pieces {
            let s = k as f32 / pieces as f32;
            let p = tcp(s)?;
            stack.push((prev.0, s, prev.1, p, 0));
            prev = (s, p);
        }
        while let Some((s0, s1, p0, p1, depth)) = stack.pop() {
            let (d0, ..) = ws.inside_distance(&p0);
            let (d1, ..) = ws.inside_distance(&p1);
            if d0 + d1 >= bound(s0, s1) {
                continue;
            }
            let sm = 0.5 * (s0 + s1);
            let pm = tcp(sm)?;
            if depth >= PATH_DEPTH {
                let (d, a, upper) = ws.inside_distance(&pm);
                let (axis, side) = (
                    ["x", "y", "z"][a],
                    if upper { "maximum" } else { "minimum" },
                );
                return Err(limit(
                    format!("tcp.{axis}"),
                    format!(
                        "the tcp passes within {d:.4} m of the workspace {side} {:.4} m at {:.0} % of the joint path and cannot be proven to stay inside",
                        if upper { ws.max[a] } else { ws.min[a] },
                        sm * 100.0
                    ),
                ));
            }
            stack.push((s0, sm, p0, pm, depth + 1));
            stack.push((sm, s1, pm, p1, depth + 1));
        }
        Ok(())
    }

    /// Plans and checks a linear tcp move from joints `from` to `target` at `speed`; returns
    /// the waypoints (nothing is sent).
    pub fn check_linear_move(
        &self,
        from: &[f32],
        target: &Iso3,
        speed: f32,
        timeout: f64,
    ) -> Result<Vec<ArmQ>> {
        let l = &self.limits;
        check_pose(target, "tcp")?;
        if !(speed.is_finite() && speed > 0.0 && speed <= l.max_tcp_speed) {
            return Err(limit(
                "tcp speed",
                format!(
                    "speed {speed} m/s must be a positive number of at most {} m/s",
                    l.max_tcp_speed
                ),
            ));
        }
        self.check_timeout(timeout, "timeout")?;
        let ws = &l.workspace;
        ws.check(&target.translation.vector, "tcp", " at the end of the line")?;
        let start = self.model.tcp_pose(from)?;
        ws.check(
            &start.translation.vector,
            "tcp",
            " at the start of the line",
        )?;
        let dist = (target.translation.vector - start.translation.vector).norm();
        let ang = start.rotation.angle_to(&target.rotation);
        let line = line_poses(&start, target, LINE_STEP_M, LINE_STEP_RAD);
        let steps = line.len();
        let dt = (dist / steps as f32 / speed).max(ang / steps as f32 / l.max_tcp_angular_speed);
        let local = IkOptions {
            restarts: 0,
            ..self.ik.clone()
        };
        let mut q: ArmQ = std::array::from_fn(|i| from[i]);
        let mut path = Vec::with_capacity(steps);
        for (s, pose) in line {
            let next = self.model.ik(&pose, &q, &local).map_err(|e| {
                Error::Unreachable(format!(
                    "straight line blocked at {:.0} % of the way: {e}",
                    s * 100.0
                ))
            })?;
            for i in 0..DOF {
                let name = &l.joint_names[i];
                if next[i] < l.lower[i] || next[i] > l.upper[i] {
                    return Err(limit(
                        name,
                        format!(
                            "{:.4} rad at {:.0} % of the line is outside the position limits [{:.4}, {:.4}] rad",
                            next[i], s * 100.0, l.lower[i], l.upper[i]
                        ),
                    ));
                }
                let v = (next[i] - q[i]).abs() / dt;
                if v > l.velocity[i] {
                    return Err(limit(
                        name,
                        format!(
                            "{v:.4} rad/s near {:.0} % of the line at {speed} m/s exceeds the velocity limit {:.4} rad/s",
                            s * 100.0, l.velocity[i]
                        ),
                    ));
                }
                let step = (next[i] - from[i]).abs();
                if step > l.max_joint_step {
                    return Err(limit(
                        name,
                        format!(
                            "the line moves it {step:.4} rad from the measured {:.4} rad, more than the maximum step {:.4} rad",
                            from[i], l.max_joint_step
                        ),
                    ));
                }
            }
            q = next;
            path.push(q);
        }
        Ok(path)
    }

    /// Turns a tcp pose target into checked joint positions from the measured `from`.
    pub fn plan_pose(&self, from: &[f32], t_world_tcp: &Iso3, timeout: f64) -> Result<ArmQ> {
        check_pose(t_world_tcp, "tcp")?;
        self.check_timeout(timeout, "timeout")?;
        self.limits.workspace.check(
            &t_world_tcp.translation.vector,
            "tcp",
            " at the target pose",
        )?;
        let q = self.model.ik(t_world_tcp, from, &self.ik)?;
        self.check_joint_move(from, &q, timeout)?;
        Ok(q)
    }
}

impl<R: Robot> Robot for Safe<R> {
    fn joint_state(&mut self) -> Result<JointState> {
        let s = self.guarded("joint_state", self.limits.watchdog_s, |r| r.joint_state())?;
        if s.positions.len() != DOF {
            return Err(Error::Hardware(format!(
                "joint state has {} positions for {DOF} arm joints",
                s.positions.len()
            )));
        }
        if let Some(i) = s.positions.iter().position(|v| !v.is_finite()) {
            return Err(Error::Hardware(format!(
                "joint state of {} is {}",
                self.limits.joint_names[i], s.positions[i]
            )));
        }
        if !s.names.is_empty() && s.names != self.limits.joint_names {
            return Err(Error::Hardware(format!(
                "joint state names {:?} differ from the model's {:?}",
                s.names, self.limits.joint_names
            )));
        }
        Ok(s)
    }

    fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        let from = self.measured()?;
        if let Err(e) = self.check_joint_move(&from, target, timeout) {
            return self.refuse(e);
        }
        self.stats.passed += 1;
        let limit_s = timeout + self.limits.watchdog_margin_s;
        self.guarded("move_joints", limit_s, |r| r.move_joints(target, timeout))
    }

    fn move_pose(&mut self, t_world_tcp: &Iso3, timeout: f64) -> Result<()> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        let from = self.measured()?;
        let q = match self.plan_pose(&from, t_world_tcp, timeout) {
            Ok(q) => q,
            Err(e) => return self.refuse(e),
        };
        self.stats.passed += 1;
        let limit_s = timeout + self.limits.watchdog_margin_s;
        self.guarded("move_pose", limit_s, |r| r.move_joints(&q, timeout))
    }

    fn move_linear(&mut self, t_world_tcp: &Iso3, speed: f32, timeout: f64) -> Result<()> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        let from = self.measured()?;
        if let Err(e) = self.check_linear_move(&from, t_world_tcp, speed, timeout) {
            return self.refuse(e);
        }
        self.stats.passed += 1;
        let limit_s = timeout + self.limits.watchdog_margin_s;
        self.guarded("move_linear", limit_s, |r| {
            r.move_linear(t_world_tcp, speed, timeout)
        })
    }

    fn open_gripper(&mut self, width: f32) -> Result<()> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        let max = self.limits.max_opening;
        if !(width.is_finite() && (0.0..=max).contains(&width)) {
            return self.refuse(limit(
                "gripper opening",
                format!("opening {width} m outside [0, {max}] m"),
            ));
        }
        self.stats.passed += 1;
        let limit_s = self.limits.gripper_watchdog_s;
        self.guarded("open_gripper", limit_s, |r| r.open_gripper(width))
    }

    fn close_gripper(&mut self, force: f32) -> Result<f32> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        let (lo, hi) = (self.limits.min_grip_force, self.limits.max_grip_force);
        if !(force.is_finite() && force >= lo && force <= hi) {
            return self.refuse(limit(
                "grip force",
                format!("grip force {force} N outside [{lo}, {hi}] N"),
            ));
        }
        self.stats.passed += 1;
        let limit_s = self.limits.gripper_watchdog_s;
        let w = self.guarded("close_gripper", limit_s, |r| r.close_gripper(force))?;
        if !w.is_finite() {
            return Err(Error::Hardware(format!("gripper reported width {w}")));
        }
        Ok(w)
    }

    fn gripper_width(&mut self) -> Result<f32> {
        let w = self.guarded("gripper_width", self.limits.watchdog_s, |r| {
            r.gripper_width()
        })?;
        if !w.is_finite() {
            return Err(Error::Hardware(format!("gripper reported width {w}")));
        }
        Ok(w)
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        let max = self.limits.max_timeout_s;
        if !(seconds.is_finite() && (0.0..=max).contains(&seconds)) {
            return self.refuse(limit(
                "wait",
                format!("wait {seconds} s must lie in [0, {max}] s"),
            ));
        }
        self.stats.passed += 1;
        let limit_s = seconds + self.limits.watchdog_margin_s;
        self.guarded("wait", limit_s, |r| r.wait(seconds))
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let f = self.guarded("capture", self.limits.watchdog_s, |r| r.capture())?;
        let t = &f.t_world_cam;
        if t.translation
            .vector
            .iter()
            .chain(t.rotation.coords.iter())
            .any(|v| !v.is_finite())
        {
            return Err(Error::Hardware(
                "captured frame has a NaN camera pose".into(),
            ));
        }
        Ok(f)
    }

    fn intrinsics(&self) -> Intrinsics {
        self.inner.intrinsics()
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        let t = self.guarded("tcp_pose", self.limits.watchdog_s, |r| r.tcp_pose())?;
        check_pose(&t, "tcp").map_err(|e| Error::Hardware(format!("inner tcp pose: {e}")))?;
        Ok(t)
    }

    /// Always passed on, even when the layer is stopped.
    fn stop(&mut self) -> Result<()> {
        self.guarded("stop", self.limits.watchdog_s, |r| r.stop())
    }
}
