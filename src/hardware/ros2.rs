//! The live ROS 2 adapter (cargo feature `ros2`): a real arm driven through the standard
//! ros2_control interfaces, over `ros2-client` (pure-Rust RustDDS, no ROS installation needed).
//!
//! - **Arm**: `trajectory_msgs/msg/JointTrajectory` published on the joint_trajectory_controller's
//!   command topic (`topics.trajectory`, default `/arm_controller/joint_trajectory`). A move is one
//!   point (or, for a linear move, IK waypoints every 5 mm) ending at rest, timed within the
//!   safety layer's velocity and acceleration limits; it has arrived when `/joint_states` is
//!   within `topics.joint_tolerance` of the target. A move that does not arrive within its
//!   timeout is stopped (an empty trajectory, which the controller takes as "hold position").
//! - **Joint states**: `sensor_msgs/msg/JointState` (`topics.joint_states`), merged by joint name
//!   (arm and gripper may publish separately), kept as a short history.
//! - **Gripper**: `std_msgs/msg/Float64MultiArray` with the two finger joint positions (URDF
//!   order) on a forward_command_controller (`topics.gripper_command`); closing commands the
//!   closed positions and returns the width where the fingers stall. The grip force is not
//!   carried by a position interface: the gripper's own force/current limit must be set at or
//!   below the robot file's `safety.max_grip_force`.
//! - **Camera**: `sensor_msgs/msg/Image` (16UC1 mm or 32FC1 m, `topics.depth`) and
//!   `sensor_msgs/msg/CameraInfo` (`topics.camera_info`). A capture waits for an image that
//!   arrives after the call; its pose is FK(joint state nearest to the image stamp) × hand-eye.
//!
//! A reader thread drains the subscriptions into shared state; the node's spinner runs on a
//! second thread. Run behind [`super::safety::Safe`] (see
//! [`crate::robot_file::RobotConfig::open`]), which checks every command first.

use super::discovery::{discovery_range, local_interfaces, participant};
use super::safety::SafetyLimits;
use super::topics::Topics;
use super::watchdog::StopHook;
use super::{JointState, Robot};
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::{line_poses, Iso3};
use crate::robot::{ArmQ, IkOptions, RobotModel};
use crate::ros::msgs::{
    CameraInfo, Float64MultiArray, Header, Image, JointStateMsg, JointTrajectoryMsg, Time,
    TrajectoryPoint,
};
use ros2_client::qos::History;
use ros2_client::{
    MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

/// Seconds since the Unix epoch (the ROS wall clock).
pub fn now_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// Joint states kept for matching images to poses.
const HISTORY: usize = 2000;

/// A depth image as received.
struct Frame {
    stamp: f64,
    seq: u64,
    width: u32,
    height: u32,
    depth: std::result::Result<Vec<f32>, String>,
}

#[derive(Default)]
struct State {
    arm: Vec<Option<f32>>,
    fingers: [Option<f32>; 2],
    /// (stamp, arm joints) of each JointState that carried all arm joints (after merging).
    history: VecDeque<(f64, ArmQ)>,
    /// JointState messages received.
    joint_msgs: u64,
    frame: Option<Frame>,
    frames: u64,
    info: Option<Intrinsics>,
    warning: Option<String>,
}

struct Shared {
    state: Mutex<State>,
    changed: Condvar,
    quit: AtomicBool,
}

impl Shared {
    fn lock(&self) -> std::sync::MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

pub(crate) fn ros_err(what: &str, e: impl std::fmt::Debug) -> Error {
    Error::Hardware(format!("ROS 2 {what}: {e:?}"))
}

fn topic_name(field: &str, name: &str) -> Result<Name> {
    Name::parse(name).map_err(|e| {
        Error::invalid(
            format!("topics.{field}"),
            format!("{name:?} is not a ROS 2 name: {e:?}"),
        )
    })
}

/// The live adapter (see the module docs).
pub struct Ros2Robot {
    model: RobotModel,
    limits: SafetyLimits,
    topics: Topics,
    arm_names: Vec<String>,
    shared: Arc<Shared>,
    trajectory: Arc<Mutex<Publisher<JointTrajectoryMsg>>>,
    gripper: Arc<Mutex<Publisher<Float64MultiArray>>>,
    intrinsics: Intrinsics,
    /// IK settings of pose and linear moves.
    pub ik: IkOptions,
    threads: Vec<std::thread::JoinHandle<()>>,
    _node: Node,
}

impl Ros2Robot {
    /// Joins the DDS domain, creates the node, its publishers and subscriptions, and waits up to
    /// `topics.connect_timeout_s` for the first positions of every arm and finger joint and
    /// the camera info.
    pub fn connect(topics: &Topics, model: RobotModel, limits: &SafetyLimits) -> Result<Self> {
        let domain = match topics.domain_id {
            Some(d) => d,
            None => match std::env::var("ROS_DOMAIN_ID") {
                Ok(v) => v.trim().parse().map_err(|_| {
                    Error::invalid("ROS_DOMAIN_ID", format!("{v:?} is not a domain id"))
                })?,
                Err(_) => 0,
            },
        };
        let range = discovery_range(
            &topics.interfaces,
            |k| std::env::var(k).ok(),
            &local_interfaces(),
        )?;
        let context = participant(domain, &range)?;
        let node_name = NodeName::new("/", &topics.node_name).map_err(|e| {
            Error::invalid("topics.node_name", format!("{:?}: {e:?}", topics.node_name))
        })?;
        let mut node = context
            .new_node(node_name, NodeOptions::new())
            .map_err(|e| ros_err("creating the node", e))?;
        let reliable = QosProfile::publisher_default();
        let sensor = QosProfile::subscription_default().reliability_best_effort();
        // Arm and gripper may publish joint states back to back: keep every message between
        // two reads, not only the last (the default depth of 1 loses the arm's).
        let joints = sensor.clone().history(History::KeepLast { depth: 64 });
        let mk = |node: &Node, field: &str, name: &str, pkg: &str, ty: &str, qos: &QosProfile| {
            node.create_topic(
                &topic_name(field, name)?,
                MessageTypeName::new(pkg, ty),
                qos,
            )
            .map_err(|e| ros_err(&format!("topic {name}"), e))
        };
        let t_traj = mk(
            &node,
            "trajectory",
            &topics.trajectory,
            "trajectory_msgs",
            "JointTrajectory",
            &reliable,
        )?;
        let t_grip = mk(
            &node,
            "gripper_command",
            &topics.gripper_command,
            "std_msgs",
            "Float64MultiArray",
            &reliable,
        )?;
        let t_js = mk(
            &node,
            "joint_states",
            &topics.joint_states,
            "sensor_msgs",
            "JointState",
            &joints,
        )?;
        let t_depth = mk(
            &node,
            "depth",
            &topics.depth,
            "sensor_msgs",
            "Image",
            &sensor,
        )?;
        let t_info = mk(
            &node,
            "camera_info",
            &topics.camera_info,
            "sensor_msgs",
            "CameraInfo",
            &sensor,
        )?;
        let trajectory = node
            .create_publisher::<JointTrajectoryMsg>(&t_traj, None)
            .map_err(|e| ros_err("trajectory publisher", e))?;
        let gripper = node
            .create_publisher::<Float64MultiArray>(&t_grip, None)
            .map_err(|e| ros_err("gripper publisher", e))?;
        let js = node
            .create_subscription::<JointStateMsg>(&t_js, None)
            .map_err(|e| ros_err("joint state subscription", e))?;
        let depth = node
            .create_subscription::<Image>(&t_depth, None)
            .map_err(|e| ros_err("depth subscription", e))?;
        let info = node
            .create_subscription::<CameraInfo>(&t_info, None)
            .map_err(|e| ros_err("camera info subscription", e))?;
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                arm: vec![None; model.dof()],
                ..State::default()
            }),
            changed: Condvar::new(),
            quit: AtomicBool::new(false),
        });
        let mut threads = vec![];
        let spinner = node.spinner().map_err(|e| ros_err("node spinner", e))?;
        threads.push(
            std::thread::Builder::new()
                .name("ros2-spin".into())
                .spawn(move || {
                    let _ = futures::executor::block_on(spinner.spin());
                })
                .map_err(|e| ros_err("spawning the spinner", e))?,
        );
        let arm_names = model.arm_joint_names();
        let finger_names: Vec<String> = model
            .finger_joints()
            .iter()
            .map(|j| j.name.clone())
            .collect();
        {
            let shared = shared.clone();
            let arm_names = arm_names.clone();
            threads.push(
                std::thread::Builder::new()
                    .name("ros2-read".into())
                    .spawn(move || read_loop(&shared, js, depth, info, &arm_names, &finger_names))
                    .map_err(|e| ros_err("spawning the reader", e))?,
            );
        }
        let mut robot = Ros2Robot {
            model,
            limits: limits.clone(),
            topics: topics.clone(),
            arm_names,
            shared,
            trajectory: Arc::new(Mutex::new(trajectory)),
            gripper: Arc::new(Mutex::new(gripper)),
            intrinsics: Intrinsics {
                width: 0,
                height: 0,
                fx: 0.0,
                fy: 0.0,
                cx: 0.0,
                cy: 0.0,
            },
            ik: IkOptions::default(),
            threads,
            _node: node,
        };
        let deadline = Instant::now() + Duration::from_secs_f64(topics.connect_timeout_s.max(0.0));
        let info = robot.wait_for(deadline, |s| {
            let joints = s.arm.iter().chain(&s.fingers).all(Option::is_some);
            (s.info.is_some() && joints).then(|| s.info.unwrap())
        });
        match info {
            Some(i) => robot.intrinsics = i,
            None => {
                let s = robot.shared.lock();
                let missing: Vec<&str> = [
                    (
                        s.arm.iter().chain(&s.fingers).any(Option::is_none),
                        topics.joint_states.as_str(),
                    ),
                    (s.info.is_none(), topics.camera_info.as_str()),
                ]
                .into_iter()
                .filter_map(|(m, t)| m.then_some(t))
                .collect();
                let fingers: Vec<String> = robot
                    .model
                    .finger_joints()
                    .iter()
                    .map(|j| j.name.clone())
                    .collect();
                let all: Vec<&String> = robot.arm_names.iter().chain(&fingers).collect();
                let seen: Vec<&&String> = all
                    .iter()
                    .zip(s.arm.iter().chain(&s.fingers))
                    .filter_map(|(n, v)| v.map(|_| n))
                    .collect();
                return Err(Error::Timeout(format!(
                    "ROS 2 domain {domain}: nothing complete on {missing:?} within {} s \
                     ({} joint state messages, joints seen {seen:?} of {all:?}); is the robot \
                     driver running with the same ROS_DOMAIN_ID and topic names?",
                    topics.connect_timeout_s, s.joint_msgs
                )));
            }
        }
        Ok(robot)
    }

    /// A hook for the safety layer's watchdog: publishes an empty trajectory (the
    /// joint_trajectory_controller stops and holds position), from the watchdog's thread.
    pub fn stop_hook(&self) -> StopHook {
        let publisher = self.trajectory.clone();
        let names = self.arm_names.clone();
        Arc::new(move |_why: &str| {
            let p = publisher.lock().unwrap_or_else(|p| p.into_inner());
            let _ = p.publish(JointTrajectoryMsg {
                joint_names: names.clone(),
                ..Default::default()
            });
        })
    }

    /// Waits until `f` returns a value or `deadline` passes.
    fn wait_for<T>(&self, deadline: Instant, mut f: impl FnMut(&State) -> Option<T>) -> Option<T> {
        let mut s = self.shared.lock();
        loop {
            if let Some(v) = f(&s) {
                return Some(v);
            }
            let now = Instant::now();
            if now >= deadline {
                return None;
            }
            s = self
                .shared
                .changed
                .wait_timeout(s, (deadline - now).min(Duration::from_millis(50)))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    fn current(&self) -> Result<ArmQ> {
        let s = self.shared.lock();
        arm_q(&s).ok_or_else(|| Error::Hardware("no complete arm joint state yet".into()))
    }

    fn width_of(&self, fingers: [f32; 2]) -> f32 {
        let [ol, or] = self.model.open_finger_positions();
        self.model.max_opening() - (ol - fingers[0]) - (or - fingers[1])
    }

    fn publish_trajectory(&self, points: Vec<TrajectoryPoint>) -> Result<()> {
        let p = self.trajectory.lock().unwrap_or_else(|p| p.into_inner());
        p.publish(JointTrajectoryMsg {
            header: Header::default(),
            joint_names: self.arm_names.clone(),
            points,
        })
        .map_err(|e| ros_err(&format!("publishing on {}", self.topics.trajectory), e))
    }

    /// Waits until the arm is within tolerance of `target` (in a joint state received after
    /// `after` messages); on timeout stops the arm and names the joints off target.
    fn await_arrival(&mut self, target: &ArmQ, after: u64, timeout: f64) -> Result<()> {
        let tol = self.topics.joint_tolerance;
        let deadline = Instant::now() + Duration::from_secs_f64(timeout);
        let arrived = self.wait_for(deadline, |s| {
            let q = arm_q(s)?;
            (s.joint_msgs > after && q.iter().zip(target).all(|(a, b)| (a - b).abs() <= tol))
                .then_some(())
        });
        if arrived.is_some() {
            return Ok(());
        }
        let _ = self.stop();
        let q = self.current().unwrap_or(*target);
        let off: Vec<String> = (0..target.len())
            .filter(|&i| (q[i] - target[i]).abs() > tol)
            .map(|i| {
                format!(
                    "{} at {:.4} rad, target {:.4}",
                    self.arm_names[i], q[i], target[i]
                )
            })
            .collect();
        Err(Error::Timeout(format!(
            "arm did not reach its target within {timeout} s (tolerance {tol} rad): {}; \
             trajectory stopped",
            off.join(", ")
        )))
    }

    /// Duration of a rest-to-rest move from `from` to `to` within the limits, with a 25 %
    /// margin, at most `timeout` (and never below the limits' minimum).
    fn move_time(&self, from: &[f32], to: &[f32], timeout: f64) -> f64 {
        let min = self.limits.min_duration(from, to).0 as f64;
        (min * 1.25).max(0.1).min(0.8 * timeout).max(min)
    }

    fn gripper_move(&mut self, fingers: [f32; 2], want_width: Option<f32>) -> Result<f32> {
        let after = self.shared.lock().joint_msgs;
        {
            let p = self.gripper.lock().unwrap_or_else(|p| p.into_inner());
            p.publish(Float64MultiArray {
                data: fingers.iter().map(|&v| v as f64).collect(),
                ..Default::default()
            })
            .map_err(|e| ros_err(&format!("publishing on {}", self.topics.gripper_command), e))?;
        }
        // Done when the width is within 2 mm of the goal, or has not changed by 0.5 mm for 0.3 s.
        let deadline =
            Instant::now() + Duration::from_secs_f64(0.9 * self.limits.gripper_watchdog_s);
        let mut last: Option<(f32, Instant)> = None;
        loop {
            let w = self.wait_for(deadline, |s| {
                let f = [s.fingers[0]?, s.fingers[1]?];
                (s.joint_msgs > after).then_some(f)
            });
            let Some(f) = w else {
                return Err(Error::Timeout(format!(
                    "gripper: no finger joint state within {:.1} s",
                    0.9 * self.limits.gripper_watchdog_s
                )));
            };
            let w = self.width_of(f);
            if let Some(goal) = want_width {
                if (w - goal).abs() <= 0.002 {
                    return Ok(w);
                }
            }
            match last {
                Some((lw, t)) if (w - lw).abs() < 0.0005 => {
                    if t.elapsed() >= Duration::from_millis(300) {
                        return Ok(w);
                    }
                }
                _ => last = Some((w, Instant::now())),
            }
            if Instant::now() >= deadline {
                return Err(Error::Timeout(format!(
                    "gripper still moving (width {w:.4} m) after {:.1} s",
                    0.9 * self.limits.gripper_watchdog_s
                )));
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }
}

impl Drop for Ros2Robot {
    fn drop(&mut self) {
        self.shared.quit.store(true, Ordering::SeqCst);
        for t in self.threads.drain(1..) {
            let _ = t.join();
        }
        // The spinner thread ends when the node is dropped (after this).
    }
}

fn arm_q(s: &State) -> Option<ArmQ> {
    let mut q = ArmQ::zeros(s.arm.len());
    for (v, a) in q.iter_mut().zip(&s.arm) {
        *v = (*a)?;
    }
    Some(q)
}

fn read_loop(
    shared: &Shared,
    js: Subscription<JointStateMsg>,
    depth: Subscription<Image>,
    info: Subscription<CameraInfo>,
    arm_names: &[String],
    finger_names: &[String],
) {
    while !shared.quit.load(Ordering::SeqCst) {
        let mut any = false;
        while let Ok(Some((m, _))) = js.take() {
            any = true;
            let mut s = shared.lock();
            s.joint_msgs += 1;
            let mut has_arm = false;
            for (n, p) in m.name.iter().zip(&m.position) {
                if let Some(i) = arm_names.iter().position(|a| a == n) {
                    s.arm[i] = Some(*p as f32);
                    has_arm = true;
                } else if let Some(i) = finger_names.iter().position(|a| a == n) {
                    s.fingers[i] = Some(*p as f32);
                }
            }
            if m.name.len() != m.position.len() {
                s.warning = Some(format!(
                    "a joint state had {} names and {} positions",
                    m.name.len(),
                    m.position.len()
                ));
            }
            if has_arm {
                if let Some(q) = arm_q(&s) {
                    let stamp = m.header.stamp.secs();
                    s.history.push_back((stamp, q));
                    if s.history.len() > HISTORY {
                        s.history.pop_front();
                    }
                }
            }
        }
        while let Ok(Some((m, _))) = info.take() {
            any = true;
            shared.lock().info = Some(Intrinsics {
                width: m.width,
                height: m.height,
                fx: m.k[0] as f32,
                fy: m.k[4] as f32,
                cx: m.k[2] as f32,
                cy: m.k[5] as f32,
            });
        }
        while let Ok(Some((m, _))) = depth.take() {
            any = true;
            let mut s = shared.lock();
            s.frames += 1;
            let seq = s.frames;
            s.frame = Some(Frame {
                stamp: m.header.stamp.secs(),
                seq,
                width: m.width,
                height: m.height,
                depth: m.depth_m(),
            });
        }
        if any {
            shared.changed.notify_all();
        } else {
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

impl Robot for Ros2Robot {
    fn joint_state(&mut self) -> Result<JointState> {
        let q = self.current()?;
        let s = self.shared.lock();
        Ok(JointState {
            names: self.arm_names.clone(),
            positions: q.to_vec(),
            timestamp: s.history.back().map(|h| h.0).unwrap_or_else(now_s),
        })
    }

    fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()> {
        let n = self.arm_names.len();
        if target.len() != n {
            return Err(Error::invalid(
                "joint target",
                format!("{} values for {n} joints", target.len()),
            ));
        }
        let target = ArmQ::from_fn(n, |i| target[i]);
        let from = self.current()?;
        let t = self.move_time(&from, &target, timeout);
        let after = self.shared.lock().joint_msgs;
        self.publish_trajectory(vec![TrajectoryPoint {
            positions: target.iter().map(|&v| v as f64).collect(),
            velocities: vec![0.0; n],
            time_from_start: Time::from_secs(t),
            ..Default::default()
        }])?;
        self.await_arrival(&target, after, timeout)
    }

    fn move_pose(&mut self, t_world_tcp: &Iso3, timeout: f64) -> Result<()> {
        let from = self.current()?;
        let q = self.model.ik(t_world_tcp, &from, &self.ik)?;
        self.move_joints(&q, timeout)
    }

    fn move_linear(&mut self, t_world_tcp: &Iso3, speed: f32, timeout: f64) -> Result<()> {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(Error::invalid("speed", format!("{speed} m/s")));
        }
        let mut q = self.current()?;
        let start = self.model.tcp_pose(&q)?;
        let dist = (t_world_tcp.translation.vector - start.translation.vector).norm();
        let line = line_poses(&start, t_world_tcp, 0.005, 0.05);
        let steps = line.len();
        let local = IkOptions {
            restarts: 0,
            ..self.ik.clone()
        };
        let total = (dist / speed) as f64;
        let mut points = Vec::with_capacity(steps);
        let mut prev = q;
        let mut t = 0.0;
        for (k, (s, pose)) in (1..).zip(line) {
            q = self.model.ik(&pose, &q, &local).map_err(|e| {
                Error::Unreachable(format!("linear move, waypoint {k}/{steps}: {e}"))
            })?;
            // Each waypoint no sooner than its share of the line, nor than the joint limits allow.
            let seg = self.limits.min_duration(&prev, &q).0 as f64;
            t = (t + seg).max(total * s as f64);
            prev = q;
            points.push(TrajectoryPoint {
                positions: q.iter().map(|&v| v as f64).collect(),
                time_from_start: Time::from_secs(t),
                ..Default::default()
            });
        }
        if let Some(last) = points.last_mut() {
            last.velocities = vec![0.0; q.len()];
        }
        let after = self.shared.lock().joint_msgs;
        self.publish_trajectory(points)?;
        self.await_arrival(&q, after, timeout)
    }

    fn open_gripper(&mut self, width: f32) -> Result<()> {
        let f = self.model.finger_positions_for_width(width);
        self.gripper_move(f, Some(width)).map(|_| ())
    }

    fn close_gripper(&mut self, _force: f32) -> Result<f32> {
        let f = self.model.finger_positions_for_width(0.0);
        self.gripper_move(f, Some(0.0))
    }

    fn gripper_width(&mut self) -> Result<f32> {
        let s = self.shared.lock();
        match s.fingers {
            [Some(l), Some(r)] => Ok(self.width_of([l, r])),
            _ => Err(Error::Hardware(format!(
                "no finger joint positions on {} yet",
                self.topics.joint_states
            ))),
        }
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        std::thread::sleep(Duration::from_secs_f64(seconds.max(0.0)));
        Ok(())
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let after = self.shared.lock().frames;
        let limit = 0.9 * self.limits.watchdog_s;
        let deadline = Instant::now() + Duration::from_secs_f64(limit);
        let got = self.wait_for(deadline, |s| {
            let f = s.frame.as_ref().filter(|f| f.seq > after)?;
            // The joint state nearest the image stamp if within 50 ms, else the latest (the
            // trait's moves end at rest, so the arm is still).
            let near = s
                .history
                .iter()
                .min_by(|a, b| (a.0 - f.stamp).abs().total_cmp(&(b.0 - f.stamp).abs()))
                .filter(|h| (h.0 - f.stamp).abs() <= 0.05)
                .map(|h| h.1);
            let q = near.or_else(|| arm_q(s))?;
            Some((f.stamp, f.width, f.height, f.depth.clone(), q))
        });
        let Some((stamp, w, h, depth, q)) = got else {
            return Err(Error::Timeout(format!(
                "no new depth image on {} within {limit:.1} s",
                self.topics.depth
            )));
        };
        let depth = depth.map_err(|m| Error::Hardware(format!("{}: {m}", self.topics.depth)))?;
        let i = &self.intrinsics;
        if (w, h) != (i.width, i.height) {
            return Err(Error::Hardware(format!(
                "depth image {w}×{h} on {} but camera info says {}×{}",
                self.topics.depth, i.width, i.height
            )));
        }
        Ok(DepthFrame {
            intrinsics: self.intrinsics,
            depth,
            t_world_cam: self.model.camera_pose(&q)?,
            timestamp: stamp,
            joints: q.to_vec(),
        })
    }

    fn intrinsics(&self) -> Intrinsics {
        self.intrinsics
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        let q = self.current()?;
        self.model.tcp_pose(&q)
    }

    fn stop(&mut self) -> Result<()> {
        (self.stop_hook())("stop");
        Ok(())
    }
}
