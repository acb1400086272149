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
//! - **Watchdog** (real time only; see [`Safe::on_simulated_time`]): each inner call runs under
//!   a wall-clock limit (a move's timeout plus
//!   `watchdog_margin_s`; `gripper_watchdog_s` for the gripper; `watchdog_s` for reads and
//!   captures). A call that overruns returns [`Error::Timeout`], the stop hook (see
//!   [`Safe::set_stop_hook`]) runs as soon as the deadline passes, and the layer latches
//!   *stopped*: every further motion command is refused until [`Safe::reset`].
//! - **Readings**: a joint state or frame with NaN, or of the wrong size, is an
//!   [`Error::Hardware`]; no move is planned from it.
//!
//! The limit types and their resolution live in [`super::limits`] (re-exported here), the checks
//! as pure functions in [`super::checks`]; this module holds the wrapper that runs them.

use super::checks;
use super::watchdog::{Overrun, StopHook, Watchdog};
use super::{JointState, Robot};
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::{ArmQ, IkOptions, RobotModel};
use serde::Serialize;
use std::collections::BTreeMap;

pub use super::limits::{
    min_move_duration, tcp_lever_bounds, SafetyConfig, SafetyLimits, WorkspaceBox,
};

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
    wall_clock: bool,
    stopped: Option<String>,
    stats: SafetyStats,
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
            wall_clock: true,
            stopped: None,
            stats: SafetyStats::default(),
        }
    }

    /// The same layer over an adapter that runs in simulated time: every check applies, but
    /// the wall-clock watchdog is off, since a simulated move ends by its own timeout in
    /// simulated seconds and a wall-clock limit would make results depend on the machine's load.
    pub fn on_simulated_time(mut self) -> Self {
        self.wall_clock = false;
        self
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
        checks::check_running(self.stopped.as_deref())
    }

    /// Runs an inner call under the watchdog; an overrun stops the layer.
    fn guarded<T>(
        &mut self,
        what: &str,
        limit_s: f64,
        f: impl FnOnce(&mut R) -> Result<T>,
    ) -> Result<T> {
        let inner = &mut self.inner;
        if !self.wall_clock {
            return f(inner);
        }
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
        Ok(ArmQ::from_fn(s.positions.len(), |i| s.positions[i]))
    }

    /// Checks a joint move from `from` to `target` within `timeout` (nothing is sent).
    pub fn check_joint_move(&self, from: &[f32], target: &[f32], timeout: f64) -> Result<()> {
        checks::check_joint_move(
            &self.limits,
            &self.model,
            &self.lever,
            from,
            target,
            timeout,
        )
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
        checks::check_linear_move(
            &self.limits,
            &self.model,
            &self.ik,
            from,
            target,
            speed,
            timeout,
        )
    }

    /// Turns a tcp pose target into checked joint positions from the measured `from`.
    pub fn plan_pose(&self, from: &[f32], t_world_tcp: &Iso3, timeout: f64) -> Result<ArmQ> {
        checks::plan_pose(
            &self.limits,
            &self.model,
            &self.lever,
            &self.ik,
            from,
            t_world_tcp,
            timeout,
        )
    }
}

impl<R: Robot> Robot for Safe<R> {
    fn joint_state(&mut self) -> Result<JointState> {
        let s = self.guarded("joint_state", self.limits.watchdog_s, |r| r.joint_state())?;
        checks::check_joint_state(&self.limits, &s)?;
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
        if let Err(e) = checks::check_opening(&self.limits, width) {
            return self.refuse(e);
        }
        self.stats.passed += 1;
        let limit_s = self.limits.gripper_watchdog_s;
        self.guarded("open_gripper", limit_s, |r| r.open_gripper(width))
    }

    fn close_gripper(&mut self, force: f32) -> Result<f32> {
        if let Err(e) = self.check_running() {
            return self.refuse(e);
        }
        if let Err(e) = checks::check_grip_force(&self.limits, force) {
            return self.refuse(e);
        }
        self.stats.passed += 1;
        let limit_s = self.limits.gripper_watchdog_s;
        let w = self.guarded("close_gripper", limit_s, |r| r.close_gripper(force))?;
        checks::check_width_reading(w)?;
        Ok(w)
    }

    fn gripper_width(&mut self) -> Result<f32> {
        let w = self.guarded("gripper_width", self.limits.watchdog_s, |r| {
            r.gripper_width()
        })?;
        checks::check_width_reading(w)?;
        Ok(w)
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        if let Err(e) = checks::check_wait(&self.limits, seconds) {
            return self.refuse(e);
        }
        self.stats.passed += 1;
        let limit_s = seconds + self.limits.watchdog_margin_s;
        self.guarded("wait", limit_s, |r| r.wait(seconds))
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let f = self.guarded("capture", self.limits.watchdog_s, |r| r.capture())?;
        checks::check_camera_pose_reading(&f.t_world_cam)?;
        Ok(f)
    }

    fn intrinsics(&self) -> Intrinsics {
        self.inner.intrinsics()
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        let t = self.guarded("tcp_pose", self.limits.watchdog_s, |r| r.tcp_pose())?;
        checks::check_tcp_reading(&t)?;
        Ok(t)
    }

    /// Always passed on, even when the layer is stopped.
    fn stop(&mut self) -> Result<()> {
        self.guarded("stop", self.limits.watchdog_s, |r| r.stop())
    }

    /// The limits [`checks::check_linear_move`] holds a line's waypoints to.
    fn line_limits(&self) -> Option<super::LineLimits> {
        Some(super::LineLimits {
            joint_speeds: self.limits.velocity,
            tcp_angular_speed: self.limits.max_tcp_angular_speed,
        })
    }
}
