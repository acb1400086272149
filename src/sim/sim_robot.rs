//! `SimRobot`: the [`Robot`] adapter trait implemented by stepping the rapier world, and the
//! sim-only [`SimTruth`] interface used for judging and for measuring data quality.

use crate::camera::raycast::RenderScene;
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::hardware::safety::SafetyConfig;
use crate::hardware::{JointState, Robot};
use crate::math::{line_poses, Iso3, Vec3};
use crate::rng::Rng;
use crate::robot::GripperGeometry;
use crate::robot::{IkOptions, RobotModel};
use crate::sim::arm_build::{arm_build, ArmBuild};
use crate::sim::world::World;

pub use super::robot_config::{SimRobotConfig, MAX_JOINT_TOLERANCE, MAX_TCP_TOLERANCE};
pub use super::truth::SimTruth;

/// Integral gain of the arm's position hold (1/s): a steady sag is taken out in ~1/this s.
const ARM_INTEGRAL_GAIN: f32 = 10.0;
/// Largest integral correction per joint (rad).
const ARM_INTEGRAL_LIMIT: f32 = 0.01;
/// Joint errors integrate only within this band (rad): a sag under load, not a blocked or
/// still-moving arm, whose wound-up correction would jerk it when freed.
const ARM_INTEGRAL_BAND: f32 = 0.01;

/// What the fingers' controller drives toward: goal joint positions and the force cap; `hold`
/// once a grip has closed (the fingers then squeeze from position targets, see
/// [`SimRobot::close_gripper`], and the drive rests).
#[derive(Clone, Copy, Debug)]
struct FingerDrive {
    goal: [f32; 2],
    force: f32,
    hold: bool,
}

/// The simulated arm, gripper and wrist camera in a rapier world.
pub struct SimRobot {
    /// The physical world (table, objects, arm): reached from outside only through
    /// [`SimTruth`] and the methods here.
    pub(super) world: World,
    /// The arm's kinematic model (FK, IK, limits, hand-eye).
    pub model: RobotModel,
    /// Gripper geometry (the same the grasp code uses).
    pub gripper: GripperGeometry,
    /// Robot settings.
    pub config: SimRobotConfig,
    /// How URDF links map to simulated bodies.
    pub build: ArmBuild,
    /// IK settings for pose moves.
    pub ik: IkOptions,
    rng: Rng,
    /// Objects touched by any robot link since the last [`SimRobot::reset_touches`].
    touches: std::collections::BTreeSet<u32>,
    arm_dofs: usize,
    hand_body: usize,
    fingers: FingerDrive,
    /// Joint positions after the last step and the fastest speed of each joint (arm joints,
    /// then fingers) since [`SimRobot::reset_peak_speeds`].
    last_q: Vec<f32>,
    peak_speeds: Vec<f32>,
    /// The arm's position hold's integral correction per joint (rad), added to every joint
    /// target; it persists from move to move, as a real controller's does.
    arm_bias: Vec<f32>,
    /// Objects in real contact with each finger at some step since the last
    /// [`SimRobot::take_held`].
    held: [std::collections::BTreeSet<u32>; 2],
}

impl SimRobot {
    /// Lets the objects come to rest after an attempt, as they would while a real arm goes
    /// home (at most 3 s).
    pub fn settle_objects(&mut self) {
        self.world.settle_below(3.0, 0.001, 0.02, 0.25);
    }

    /// One physics step with the current motor targets and no contact bookkeeping
    /// (benchmarks of the world alone).
    pub fn step_physics(&mut self) {
        self.world.step();
    }

    /// Ids of the objects in the scene, in order.
    pub fn object_ids(&self) -> Vec<u32> {
        self.world.objects.iter().map(|o| o.id).collect()
    }

    /// Builds the arm into `world` at the model's zero pose, then moves it to home instantly.
    pub fn new(mut world: World, model: RobotModel, config: SimRobotConfig) -> Result<Self> {
        config
            .check(&model, "sim")
            .map_err(|m| Error::invalid("simulated robot settings", m))?;
        let build = arm_build(&model)?;
        world.add_articulation(&Iso3::identity(), &build.links, &build.joints)?;
        let gripper = model.gripper();
        let arm_dofs = model.arm_joints().len();
        let hand_index = model.hand_index();
        let hand_body = build.link_bodies[hand_index].0;
        let rng = Rng::new(config.seed);
        let mut robot = SimRobot {
            world,
            model,
            gripper,
            config,
            build,
            ik: IkOptions::default(),
            rng,
            arm_dofs,
            hand_body,
            fingers: FingerDrive {
                goal: [0.0; 2],
                force: 0.0,
                hold: false,
            },
            touches: Default::default(),
            last_q: vec![],
            peak_speeds: vec![],
            arm_bias: vec![],
            held: Default::default(),
        };
        robot.fingers.force = robot.config.open_force(&robot.model);
        let home = robot.model.home();
        robot.teleport(&home, robot.gripper.max_opening)?;
        Ok(robot)
    }

    /// Sets the arm joints and finger opening instantly (resets; no dynamics in between).
    pub fn teleport(&mut self, q: &[f32], width: f32) -> Result<()> {
        self.check_len(q)?;
        let mut all = q.to_vec();
        let fingers = self.model.finger_positions_for_width(width);
        all.extend(fingers);
        self.world.set_joint_positions(&all)?;
        self.fingers.goal = fingers;
        self.fingers.hold = false;
        // A reset is no motion: speeds are measured from here, the hold starts afresh.
        self.last_q.clear();
        self.arm_bias.clear();
        Ok(())
    }

    fn check_len(&self, q: &[f32]) -> Result<()> {
        if q.len() != self.arm_dofs {
            return Err(Error::invalid(
                "joint target",
                format!("{} values for {} arm joints", q.len(), self.arm_dofs),
            ));
        }
        if let Some(i) = q.iter().position(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "joint target",
                format!("{} is {}", self.joint_name(i), q[i]),
            ));
        }
        Ok(())
    }

    fn joint_name(&self, i: usize) -> String {
        self.model
            .arm_joints()
            .nth(i)
            .map(|j| j.name.clone())
            .unwrap_or_default()
    }

    /// Speed limit of arm joint `i` in the simulator: the URDF's, capped by `joint_speed`.
    fn joint_velocity(&self, i: usize) -> f32 {
        let urdf = self
            .model
            .arm_joints()
            .nth(i)
            .map_or(self.config.joint_speed, |j| j.limits.velocity);
        urdf.min(self.config.joint_speed).max(1e-3)
    }

    /// Duration of a smooth (cubic) rest-to-rest move of arm joint `i` over `d` radians whose
    /// peak speed (1.5·d/T) and peak acceleration (6·d/T²) stay within the joint's velocity
    /// limit and the safety layer's default acceleration (velocity / acceleration time).
    fn smooth_move_time(&self, i: usize, d: f32) -> f32 {
        let v = self.joint_velocity(i);
        let a = v / SafetyConfig::default().acceleration_time;
        (1.5 * d / v).max((6.0 * d / a).sqrt())
    }

    /// Sets the fingers' goal (joint positions) and force cap, then steps until the width has
    /// been still for 50 ms (arrived or blocked), `done(width)` holds, or `max_s` simulated
    /// seconds passed. Returns the final width.
    fn move_fingers(
        &mut self,
        goal: [f32; 2],
        force: f32,
        max_s: f64,
        done: impl Fn(f32) -> bool,
    ) -> Result<f32> {
        self.fingers = FingerDrive {
            goal,
            force,
            hold: false,
        };
        let dt = self.world.params.dt as f64;
        let t0 = self.world.time;
        let mut last = self.gripper_width()?;
        let mut still = 0.0;
        while self.world.time - t0 < max_s {
            self.step();
            let w = self.gripper_width()?;
            still = if (w - last).abs() < 2e-6 {
                still + dt
            } else {
                0.0
            };
            last = w;
            if still > 0.05 || done(w) {
                break;
            }
        }
        Ok(last)
    }

    /// One step of the fingers' controller: each finger is driven toward its goal at a speed
    /// proportional to the distance left, at most its URDF velocity, with the force capped.
    fn drive_fingers(&mut self) -> Result<()> {
        const GAIN: f32 = 50.0; // 1/s: full speed until 2 mm (at 0.1 m/s) from the goal
        if self.fingers.hold {
            return Ok(());
        }
        let n = self.arm_dofs;
        let v = self
            .model
            .finger_joints()
            .first()
            .map_or(0.1, |j| j.limits.velocity);
        let q = self.world.joint_positions()?;
        for k in 0..2 {
            let cmd = (GAIN * (self.fingers.goal[k] - q[n + k])).clamp(-v, v);
            self.world
                .drive_joint_velocity(n + k, cmd, self.fingers.force)?;
        }
        Ok(())
    }

    fn arm_q(&self) -> Result<Vec<f32>> {
        let mut q = self.world.joint_positions()?;
        q.truncate(self.arm_dofs);
        Ok(q)
    }

    /// Sets the arm's joint targets to `q` plus the integral correction.
    fn set_arm_targets(&mut self, q: &[f32]) -> Result<()> {
        for (i, &v) in q.iter().enumerate() {
            let b = self.arm_bias.get(i).copied().unwrap_or(0.0);
            self.world.set_joint_target(i, v + b, None)?;
        }
        Ok(())
    }

    /// Steps the world until the arm is within tolerance of `q` or `timeout` simulated seconds
    /// pass. The joint motors are PD springs, which sag under a held load; an integral term
    /// (like a real arm's controller) takes the sag out.
    fn settle_arm(&mut self, q: &[f32], timeout: f64) -> Result<()> {
        let start = self.world.time;
        let goal = self.model.tcp_pose(q)?.translation.vector;
        self.arm_bias.resize(q.len(), 0.0);
        let dt = self.world.params.dt;
        loop {
            let now = self.arm_q()?;
            for ((b, want), got) in self.arm_bias.iter_mut().zip(q).zip(&now) {
                let e = want - got;
                if e.abs() < ARM_INTEGRAL_BAND {
                    *b = (*b + ARM_INTEGRAL_GAIN * dt * e)
                        .clamp(-ARM_INTEGRAL_LIMIT, ARM_INTEGRAL_LIMIT);
                }
            }
            self.set_arm_targets(q)?;
            let err = now
                .iter()
                .zip(q)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            if err < self.config.joint_tolerance {
                let off = (self.model.tcp_pose(&now)?.translation.vector - goal).norm();
                if off < self.config.tcp_tolerance {
                    return Ok(());
                }
            }
            if self.world.time - start > timeout {
                let worst = now
                    .iter()
                    .zip(q)
                    .enumerate()
                    .max_by(|a, b| (a.1 .0 - a.1 .1).abs().total_cmp(&(b.1 .0 - b.1 .1).abs()))
                    .map(|(i, _)| i)
                    .unwrap_or(0);
                let off = (self.model.tcp_pose(&now)?.translation.vector - goal).norm();
                return Err(Error::Timeout(format!(
                    "arm did not reach its target within {timeout:.1} s (joint {} off by {:.3} rad, \
                     tcp by {:.1} mm; blocked by a contact?)",
                    self.joint_name(worst),
                    err,
                    off * 1e3
                )));
            }
            self.step();
        }
    }

    /// The camera pose the robot *reports*: FK of measured joints × hand-eye (with the configured
    /// calibration error).
    fn reported_camera_pose(&self, q: &[f32]) -> Result<Iso3> {
        let e = &self.config.hand_eye_error;
        let err = Iso3::new(Vec3::new(e[0], e[1], e[2]), Vec3::new(e[3], e[4], e[5]));
        Ok(self.model.camera_pose(q)? * err)
    }

    /// Advances the world one step and records which objects the robot touches and how fast
    /// each joint moved (sim-only truth).
    pub fn step(&mut self) {
        if let Err(e) = self.drive_fingers() {
            debug_assert!(false, "finger drive: {e}");
        }
        self.world.step();
        for id in self.objects_touching_robot() {
            self.touches.insert(id);
        }
        let [a, b] = self.objects_held_by_each_finger();
        self.held[0].extend(a);
        self.held[1].extend(b);
        if let Ok(q) = self.world.joint_positions() {
            let dt = self.world.params.dt;
            if self.last_q.len() == q.len() {
                self.peak_speeds.resize(q.len(), 0.0);
                for (i, (a, b)) in q.iter().zip(&self.last_q).enumerate() {
                    self.peak_speeds[i] = self.peak_speeds[i].max((a - b).abs() / dt);
                }
            }
            self.last_q = q;
        }
    }

    /// The fastest speed of each joint (arm joints in chain order, then the two fingers; rad/s
    /// or m/s) over the steps since the last [`SimRobot::reset_peak_speeds`].
    pub fn peak_speeds(&self) -> &[f32] {
        &self.peak_speeds
    }

    /// Objects each finger really touched (force-carrying contact) at some step since the last
    /// call (−y finger first); starts the next period.
    pub fn take_held(&mut self) -> [Vec<u32>; 2] {
        std::mem::take(&mut self.held).map(|h| h.into_iter().collect())
    }

    /// Starts measuring [`SimRobot::peak_speeds`] afresh.
    pub fn reset_peak_speeds(&mut self) {
        self.peak_speeds.clear();
        self.last_q.clear();
    }

    /// Forgets the recorded touches.
    pub fn reset_touches(&mut self) {
        self.touches.clear();
    }

    /// Ids of objects any robot link touched since the last reset (checked at every step).
    pub fn touched(&self) -> Vec<u32> {
        self.touches.iter().copied().collect()
    }

    /// The simulated (true) pose of the hand link, for judging and tests.
    pub fn true_hand_pose(&self) -> Result<Iso3> {
        let hand_index = self.model.hand_index();
        Ok(self.world.link_pose(self.hand_body)? * self.build.link_bodies[hand_index].1)
    }

    /// The true camera pose in the simulation: the simulated hand link × hand-eye.
    fn true_camera_pose(&self) -> Result<Iso3> {
        Ok(self.true_hand_pose()? * self.model.t_hand_cam())
    }

    /// Robot links visible to the camera (the fingers, when configured).
    fn visible_links(&self) -> Vec<usize> {
        if self.config.fingers_in_view {
            let n = self.world.arm.as_ref().map(|a| a.links.len()).unwrap_or(0);
            vec![n - 2, n - 1]
        } else {
            vec![]
        }
    }
}

impl Robot for SimRobot {
    fn joint_state(&mut self) -> Result<JointState> {
        Ok(JointState {
            names: self.model.arm_joint_names(),
            positions: self.arm_q()?,
            timestamp: self.world.time,
        })
    }

    fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()> {
        self.check_len(target)?;
        for (j, &v) in self.model.arm_joints().zip(target) {
            if v < j.limits.lower - 1e-4 || v > j.limits.upper + 1e-4 {
                return Err(Error::Limit {
                    joint: j.name.clone(),
                    msg: format!(
                        "target {v:.4} rad outside [{:.4}, {:.4}]",
                        j.limits.lower, j.limits.upper
                    ),
                });
            }
        }
        let start_q = self.arm_q()?;
        let duration = (0..target.len())
            .map(|i| self.smooth_move_time(i, (target[i] - start_q[i]).abs()))
            .fold(0.0f32, f32::max) as f64;
        let t0 = self.world.time;
        let mut q = start_q.clone();
        while self.world.time - t0 < duration {
            let s = (((self.world.time - t0) / duration.max(1e-9)) as f32).clamp(0.0, 1.0);
            // Smooth (cubic) time scaling keeps accelerations bounded.
            let s = s * s * (3.0 - 2.0 * s);
            for i in 0..q.len() {
                q[i] = start_q[i] + (target[i] - start_q[i]) * s;
            }
            self.set_arm_targets(&q)?;
            self.step();
            if self.world.time - t0 > timeout {
                return Err(Error::Timeout(format!(
                    "joint move needs {duration:.1} s, more than the {timeout:.1} s allowed"
                )));
            }
        }
        self.set_arm_targets(target)?;
        let left = (timeout - (self.world.time - t0)).max(0.2);
        self.settle_arm(target, left)
    }

    fn move_pose(&mut self, t_world_tcp: &Iso3, timeout: f64) -> Result<()> {
        let seed = self.arm_q()?;
        let q = self.model.ik(t_world_tcp, &seed, &self.ik)?;
        self.move_joints(&q, timeout)
    }

    fn move_linear(&mut self, t_world_tcp: &Iso3, speed: f32, timeout: f64) -> Result<()> {
        let mut q = self.arm_q()?;
        let start = self.model.tcp_pose(&q)?;
        let local = IkOptions {
            restarts: 0,
            ..self.ik.clone()
        };
        let dist = (t_world_tcp.translation.vector - start.translation.vector).norm();
        let ang = start.rotation.angle_to(&t_world_tcp.rotation);
        let line = line_poses(&start, t_world_tcp, 0.005, 0.05);
        let steps = line.len();
        // Solve the whole path first, so an unreachable point refuses the move before it starts.
        let mut path = Vec::with_capacity(steps);
        for (s, pose) in line {
            q = self
                .model
                .ik(&pose, &q, &local)
                .map_err(|e| {
                    Error::Unreachable(format!(
                        "straight line blocked at {:.0} % of the way: {e}",
                        s * 100.0
                    ))
                })?
                .to_vec();
            path.push(q.clone());
        }
        let dt_per = (dist.max(ang * 0.1) / speed.max(1e-3)) as f64 / steps as f64;
        let t0 = self.world.time;
        let mut prev = self.arm_q()?;
        for qk in &path {
            self.set_arm_targets(qk)?;
            // No joint faster than its limit between waypoints, whatever the tcp speed asks.
            let dt_joints = (0..qk.len())
                .map(|i| (qk[i] - prev[i]).abs() / self.joint_velocity(i))
                .fold(0.0f32, f32::max) as f64;
            prev.clone_from(qk);
            let until = self.world.time + dt_per.max(dt_joints);
            while self.world.time < until {
                self.step();
            }
            if self.world.time - t0 > timeout {
                return Err(Error::Timeout(format!(
                    "linear move did not finish within {timeout:.1} s"
                )));
            }
        }
        let last = path.last().cloned().unwrap_or(q);
        let left = (timeout - (self.world.time - t0)).max(0.2);
        self.settle_arm(&last, left)
    }

    fn open_gripper(&mut self, width: f32) -> Result<()> {
        if !(0.0..=self.gripper.max_opening + 1e-6).contains(&width) {
            return Err(Error::Limit {
                joint: "gripper".into(),
                msg: format!(
                    "opening {width:.4} m outside [0, {}]",
                    self.gripper.max_opening
                ),
            });
        }
        let goal = self.model.finger_positions_for_width(width);
        let force = self.config.open_force(&self.model);
        self.move_fingers(goal, force, 1.0, |w| (w - width).abs() < 5e-4)?;
        Ok(())
    }

    fn close_gripper(&mut self, force: f32) -> Result<f32> {
        let effort = self.model.finger_joints()[0].limits.effort;
        if !(force.is_finite() && force > 0.0 && force <= effort) {
            return Err(Error::Limit {
                joint: "gripper".into(),
                msg: format!("grip force {force} N outside (0, {effort}] N"),
            });
        }
        // Drive toward past closed (the joint limit stops it) at the fingers' speed limit until
        // blocked; then hold each finger by a position target `HOLD_INSIDE` past where it
        // stopped, with the force capped: the squeeze is `force` through the hold, and a finger
        // that loses its object moves that far and no farther.
        const PAST_CLOSED: f32 = -0.02;
        const HOLD_INSIDE: f32 = 0.003;
        let width = self.move_fingers([PAST_CLOSED; 2], force, 1.5, |_| false)?;
        let n = self.arm_dofs;
        let q = self.world.joint_positions()?;
        for k in 0..2 {
            self.world
                .set_joint_target(n + k, q[n + k] - HOLD_INSIDE, Some(force))?;
        }
        self.fingers.hold = true;
        Ok(width)
    }

    fn gripper_width(&mut self) -> Result<f32> {
        let q = self.world.joint_positions()?;
        let [ol, or] = self.model.open_finger_positions();
        Ok(self.model.max_opening() - (ol - q[self.arm_dofs]) - (or - q[self.arm_dofs + 1]))
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        let t0 = self.world.time;
        while self.world.time - t0 < seconds {
            self.step();
        }
        Ok(())
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let q = self.arm_q()?;
        let t_true = self.true_camera_pose()?;
        let shapes = self.world.render_shapes(&self.visible_links());
        let scene = RenderScene::from_shapes(shapes)?;
        let intr = self.config.intrinsics;
        let mut img = scene.render(&intr, &t_true, self.config.max_range)?;
        let near = self.config.min_range;
        img.depth
            .iter_mut()
            .filter(|d| **d < near)
            .for_each(|d| *d = 0.0);
        self.config.noise.apply(&mut img, &mut self.rng);
        let t_world_cam = self.reported_camera_pose(&q)?;
        Ok(img.into_frame(t_world_cam, self.world.time, q))
    }

    fn intrinsics(&self) -> Intrinsics {
        self.config.intrinsics
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        self.model.tcp_pose(&self.arm_q()?)
    }
}
