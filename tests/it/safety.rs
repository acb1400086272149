//! The safety layer: a fuzz run of random commands against a recording fake arm that checks
//! everything it receives, targeted refusals, the watchdog, and the layer over a real
//! `SimRobot`.

use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::{DepthFrame, Intrinsics};
use ssgrasp::error::{Error, Result};
use ssgrasp::hardware::safety::{Safe, SafetyConfig, SafetyLimits};
use ssgrasp::hardware::{JointState, Robot};
use ssgrasp::math::{frame_from_xy, Iso3, Vec3};
use ssgrasp::rng::Rng;
use ssgrasp::robot::{ArmQ, IkOptions, RobotModel};
use ssgrasp::sim::cell::behind_safety;
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig, SimTruth};
use ssgrasp::sim::world::{PhysicsParams, World};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// The built-in arm's joint count.
const DOF: usize = 7;

/// Shortest rest-to-rest time within v and a, written out again here (not the layer's code).
fn t_min(d: f32, v: f32, a: f32) -> f32 {
    let d = d.abs();
    let t_tri = 2.0 * (d / a).sqrt();
    // A triangle profile peaks at sqrt(d·a); above v it must cruise.
    if (d * a).sqrt() <= v {
        t_tri
    } else {
        v / a + d / v
    }
}

/// A fake arm that records every command that reaches it and checks each one against the
/// limits independently of the layer.
struct Fake {
    model: RobotModel,
    limits: SafetyLimits,
    q: ArmQ,
    width: f32,
    received: usize,
    violations: Vec<String>,
    nan_reading: bool,
    delay_s: f64,
}

impl Fake {
    fn new(model: RobotModel, limits: SafetyLimits) -> Self {
        let q = model.home();
        Fake {
            model,
            limits,
            q,
            width: 0.07,
            received: 0,
            violations: vec![],
            nan_reading: false,
            delay_s: 0.0,
        }
    }

    fn violation(&mut self, what: String) {
        if self.violations.len() < 20 {
            self.violations.push(what);
        } else {
            self.violations[19] = format!("… and more, last: {what}");
        }
    }

    fn in_box(&self, q: &[f32]) -> bool {
        let p = self.model.tcp_pose(q).unwrap().translation.vector;
        let b = &self.limits.workspace;
        (0..3).all(|a| p[a] >= b.min[a] && p[a] <= b.max[a])
    }

    fn check_timeout(&mut self, t: f64, cmd: &str) {
        if !(t.is_finite() && t > 0.0 && t <= self.limits.max_timeout_s) {
            self.violation(format!("{cmd}: timeout {t}"));
        }
    }
}

impl Robot for Fake {
    fn joint_state(&mut self) -> Result<JointState> {
        let mut positions = self.q.to_vec();
        if self.nan_reading {
            positions[3] = f32::NAN;
        }
        Ok(JointState {
            names: self.model.arm_joint_names(),
            positions,
            timestamp: 0.0,
        })
    }

    fn move_joints(&mut self, target: &[f32], timeout: f64) -> Result<()> {
        self.received += 1;
        if self.delay_s > 0.0 {
            std::thread::sleep(std::time::Duration::from_secs_f64(self.delay_s));
        }
        if target.len() != DOF || target.iter().any(|v| !v.is_finite()) {
            self.violation(format!("move_joints: bad target {target:?}"));
            return Ok(());
        }
        self.check_timeout(timeout, "move_joints");
        let l = self.limits.clone();
        let mut need = 0.0f32;
        for (i, &t) in target.iter().enumerate() {
            if t < l.lower[i] || t > l.upper[i] {
                self.violation(format!("move_joints: joint {i} target {t} out of limits"));
            }
            let d = (t - self.q[i]).abs();
            if d > l.max_joint_step {
                self.violation(format!("move_joints: joint {i} step {d}"));
            }
            need = need.max(t_min(d, l.velocity[i], l.acceleration[i]));
        }
        if (need as f64) > timeout * (1.0 + 1e-5) {
            self.violation(format!("move_joints: needs {need} s within {timeout} s"));
        }
        // The tcp along the joint path, densely sampled (≤ 0.004 rad per joint per sample).
        let span = (0..DOF)
            .map(|i| (target[i] - self.q[i]).abs())
            .fold(0.0, f32::max);
        let n = ((span / 0.004).ceil() as usize).max(1);
        for k in 0..=n {
            let s = k as f32 / n as f32;
            let q: Vec<f32> = (0..DOF)
                .map(|i| self.q[i] + (target[i] - self.q[i]) * s)
                .collect();
            if !self.in_box(&q) {
                self.violation(format!("move_joints: tcp leaves the box at {s}"));
                break;
            }
        }
        self.q.copy_from_slice(target);
        Ok(())
    }

    fn move_pose(&mut self, t: &Iso3, _timeout: f64) -> Result<()> {
        self.received += 1;
        self.violation(format!(
            "move_pose reached the arm ({t:?}); the layer sends joint moves"
        ));
        Ok(())
    }

    fn move_linear(&mut self, t: &Iso3, speed: f32, timeout: f64) -> Result<()> {
        self.received += 1;
        self.check_timeout(timeout, "move_linear");
        if !(speed.is_finite() && speed > 0.0 && speed <= self.limits.max_tcp_speed) {
            self.violation(format!("move_linear: speed {speed}"));
        }
        let p = t.translation.vector;
        let b = self.limits.workspace;
        if !(0..3).all(|a| p[a] >= b.min[a] && p[a] <= b.max[a]) || !self.in_box(&self.q.clone()) {
            self.violation(format!(
                "move_linear: an end of the line is outside the box ({p:?})"
            ));
        }
        // Walk the line as an arm would (IK every 5 mm), checking the joints on the way.
        let start = self.model.tcp_pose(&self.q).unwrap();
        let dist = (p - start.translation.vector).norm();
        let ang = start.rotation.angle_to(&t.rotation);
        let steps = ((dist / 0.005).max(ang / 0.05).ceil() as usize).max(1);
        let opts = IkOptions {
            restarts: 0,
            ..IkOptions::default()
        };
        let mut q = self.q;
        for k in 1..=steps {
            let s = k as f32 / steps as f32;
            let pose = Iso3::from_parts(
                start.translation.vector.lerp(&p, s).into(),
                start.rotation.slerp(&t.rotation, s),
            );
            match self.model.ik(&pose, &q, &opts) {
                Ok(next) => q = next,
                Err(e) => {
                    self.violation(format!("move_linear: line not feasible: {e}"));
                    return Ok(());
                }
            }
            for (i, &v) in q.iter().enumerate() {
                let l = &self.limits;
                if v < l.lower[i] || v > l.upper[i] || (v - self.q[i]).abs() > l.max_joint_step {
                    self.violation(format!("move_linear: joint {i} at {v} on the line"));
                }
            }
        }
        self.q = q;
        Ok(())
    }

    fn open_gripper(&mut self, width: f32) -> Result<()> {
        self.received += 1;
        if !(width.is_finite() && width >= 0.0 && width <= self.limits.max_opening) {
            self.violation(format!("open_gripper: {width}"));
        }
        self.width = width;
        Ok(())
    }

    fn close_gripper(&mut self, force: f32) -> Result<f32> {
        self.received += 1;
        let l = &self.limits;
        if !(force.is_finite() && force >= l.min_grip_force && force <= l.max_grip_force) {
            self.violation(format!("close_gripper: {force} N"));
        }
        self.width = 0.03;
        Ok(self.width)
    }

    fn gripper_width(&mut self) -> Result<f32> {
        Ok(self.width)
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        self.received += 1;
        if !(seconds.is_finite() && seconds >= 0.0 && seconds <= self.limits.max_timeout_s) {
            self.violation(format!("wait: {seconds}"));
        }
        Ok(())
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let k = self.intrinsics();
        Ok(DepthFrame {
            intrinsics: k,
            depth: vec![0.5; k.pixels()],
            t_world_cam: self.model.camera_pose(&self.q).unwrap(),
            timestamp: 0.0,
            joints: self.q.to_vec(),
        })
    }

    fn intrinsics(&self) -> Intrinsics {
        Intrinsics {
            width: 8,
            height: 6,
            fx: 8.0,
            fy: 8.0,
            cx: 3.5,
            cy: 2.5,
        }
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        self.model.tcp_pose(&self.q)
    }
}

/// A fuzz configuration: a box tighter than the arm's reach so box refusals are common.
fn fuzz_config() -> SafetyConfig {
    SafetyConfig {
        position_margin: 0.02,
        workspace_min: Some([0.15, -0.5, 0.05]),
        workspace_max: Some([0.85, 0.5, 0.8]),
        max_joint_step: 0.8,
        ..SafetyConfig::default()
    }
}

fn safe_fake(config: &SafetyConfig) -> Safe<Fake> {
    let model = RobotModel::default_arm();
    let limits = config.resolve(&model).unwrap();
    let fake = Fake::new(model.clone(), limits.clone());
    let mut safe = Safe::with_limits(fake, model, limits);
    safe.ik = IkOptions {
        restarts: 2,
        ..IkOptions::default()
    };
    safe
}

/// A random number that is sometimes NaN, infinite, negative or huge.
fn wild(rng: &mut Rng, lo: f32, hi: f32) -> f32 {
    match rng.below(20) {
        0 => f32::NAN,
        1 => f32::INFINITY,
        2 => -f32::INFINITY,
        3 => -rng.range(0.0, hi.abs() + 1.0),
        4 => rng.range(1e3, 1e9),
        _ => rng.range(lo, hi),
    }
}

fn timeout(rng: &mut Rng) -> f64 {
    match rng.below(12) {
        0 => f64::NAN,
        1 => -1.0,
        2 => 0.0,
        3 => 1e9,
        4..=6 => rng.range(0.01, 0.6) as f64,
        _ => rng.range(1.0, 10.0) as f64,
    }
}

#[test]
fn fuzz_no_out_of_limit_command_reaches_the_arm() {
    const N: usize = 100_000;
    let t0 = Instant::now();
    let mut safe = safe_fake(&fuzz_config());
    let model = RobotModel::default_arm();
    let (lo, hi) = (model.lower(), model.upper());
    let mut rng = Rng::new(8);
    let (mut passed, mut refused, mut by_kind) = (
        0usize,
        0usize,
        std::collections::BTreeMap::<String, usize>::new(),
    );
    for n in 0..N {
        if n % 2000 == 0 {
            // Back home now and then (bypassing the layer, as a reset would).
            safe.inner_mut().q = model.home();
        }
        safe.inner_mut().nan_reading = rng.below(200) == 0;
        let before = safe.inner().received;
        let q = safe.inner().q;
        let kind = rng.below(100);
        let (name, res): (&str, Result<()>) = match kind {
            0..=39 => {
                let mut t: Vec<f32> = match rng.below(10) {
                    0..=5 => (0..DOF).map(|i| q[i] + rng.range(-0.3, 0.3)).collect(),
                    6 => (0..DOF).map(|i| rng.range(lo[i], hi[i])).collect(),
                    7 => (0..DOF)
                        .map(|i| q[i] + rng.range(-0.1, 0.1) * if i == 3 { 40.0 } else { 1.0 })
                        .collect(),
                    8 => (0..DOF)
                        .map(|i| rng.range(lo[i] - 0.5, hi[i] + 0.5))
                        .collect(),
                    _ => (0..DOF).map(|_| wild(&mut rng, -3.0, 3.0)).collect(),
                };
                if rng.below(50) == 0 {
                    t.push(0.0);
                }
                ("move_joints", safe.move_joints(&t, timeout(&mut rng)))
            }
            40..=49 => {
                // FK of a nearby configuration (reachable), or a pose far away, or a broken one.
                let near: Vec<f32> = (0..DOF)
                    .map(|i| (q[i] + rng.range(-0.4, 0.4)).clamp(lo[i], hi[i]))
                    .collect();
                let mut pose = model.tcp_pose(&near).unwrap();
                match rng.below(6) {
                    0 => pose.translation.vector.z = rng.range(-1.0, 0.04),
                    1 => pose.translation.vector.x = wild(&mut rng, -2.0, 2.0),
                    2 => {
                        pose.rotation = nalgebra::UnitQuaternion::new_unchecked(
                            nalgebra::Quaternion::new(f32::NAN, 0.0, 0.0, 1.0),
                        )
                    }
                    _ => {}
                }
                ("move_pose", safe.move_pose(&pose, timeout(&mut rng)))
            }
            50..=59 => {
                let mut pose = model.tcp_pose(&q).unwrap();
                let d = Vec3::new(
                    rng.range(-0.04, 0.04),
                    rng.range(-0.04, 0.04),
                    rng.range(-0.04, 0.04),
                );
                pose.translation.vector += if rng.below(8) == 0 { d * 30.0 } else { d };
                if rng.below(10) == 0 {
                    pose.translation.vector.y = f32::NAN;
                }
                let speed = match rng.below(6) {
                    0 => wild(&mut rng, 0.0, 5.0),
                    _ => rng.range(0.01, 0.3),
                };
                (
                    "move_linear",
                    safe.move_linear(&pose, speed, timeout(&mut rng)),
                )
            }
            60..=71 => (
                "open_gripper",
                safe.open_gripper(wild(&mut rng, -0.02, 0.12)),
            ),
            72..=83 => (
                "close_gripper",
                safe.close_gripper(wild(&mut rng, -10.0, 80.0)).map(|_| ()),
            ),
            84..=89 => ("wait", safe.wait(wild(&mut rng, -1.0, 80.0) as f64)),
            90..=93 => ("joint_state", safe.joint_state().map(|_| ())),
            94..=96 => ("tcp_pose", safe.tcp_pose().map(|_| ())),
            _ => ("capture", safe.capture().map(|_| ())),
        };
        let reached = safe.inner().received > before;
        match (&res, reached) {
            (Ok(()), _) => passed += 1,
            (Err(e), false) => {
                refused += 1;
                let reason = match e {
                    Error::Limit { joint, msg } => {
                        assert!(
                            !joint.is_empty() && !msg.is_empty(),
                            "{name}: empty reason {e:?}"
                        );
                        format!("limit {}", joint.split('.').next().unwrap_or(joint))
                    }
                    Error::Unreachable(m) => {
                        assert!(!m.is_empty());
                        "unreachable (IK)".into()
                    }
                    Error::Hardware(m) => {
                        assert!(m.contains("NaN"), "{m}");
                        "hardware (NaN reading)".into()
                    }
                    other => panic!("{name}: refusal without a limit reason: {other}"),
                };
                *by_kind.entry(reason).or_default() += 1;
            }
            (Err(e), true) => panic!("{name}: reached the arm and failed: {e}"),
        }
    }
    let fake = safe.inner();
    assert!(
        fake.violations.is_empty(),
        "out-of-limit commands reached the arm: {:#?}",
        fake.violations
    );
    let stats = safe.stats();
    eprintln!(
        "fuzz: {N} commands in {:.1} s: {passed} ok, {refused} refused, {} reached the arm, 0 violations\n  refusals: {by_kind:?}\n  layer stats: passed {} refused {}",
        t0.elapsed().as_secs_f64(),
        fake.received,
        stats.passed,
        stats.refused
    );
    assert_eq!(passed + refused, N);
    assert_eq!(
        stats.passed, fake.received,
        "every passed command reached the arm once"
    );
    // Not a layer that refuses everything.
    assert!(
        fake.received > N / 5,
        "only {} commands passed",
        fake.received
    );
    assert!(refused > N / 5, "only {refused} refusals");
    for k in [
        "limit tcp",
        "limit joint1",
        "limit joint4",
        "limit grip force",
        "limit gripper opening",
        "limit timeout",
        "limit wait",
        "limit tcp speed",
    ] {
        assert!(
            by_kind.contains_key(k),
            "no refusal of kind {k}: {by_kind:?}"
        );
    }
}

fn limit_of(e: Error) -> (String, String) {
    match e {
        Error::Limit { joint, msg } => (joint, msg),
        other => panic!("expected a limit refusal, got {other}"),
    }
}

#[test]
fn refusals_name_the_joint_and_the_limit() {
    let mut safe = safe_fake(&SafetyConfig::default());
    let home = RobotModel::default_arm().home();
    let mut t = home;
    t[1] = 2.5;
    let (j, m) = limit_of(safe.move_joints(&t, 10.0).unwrap_err());
    assert!(
        j == "joint2" && m.contains("2.0944") && m.contains("position limits"),
        "{j}: {m}"
    );
    let mut t = home;
    t[0] += 1.6;
    let (j, m) = limit_of(safe.move_joints(&t, 10.0).unwrap_err());
    assert!(
        j == "joint1" && m.contains("maximum step 1.5708"),
        "{j}: {m}"
    );
    let mut t = home;
    t[3] += 1.0;
    let (j, m) = limit_of(safe.move_joints(&t, 0.5).unwrap_err());
    assert!(
        j == "joint4" && m.contains("velocity limit 1.3090") && m.contains("acceleration"),
        "{j}: {m}"
    );
    safe.move_joints(&t, 2.0).unwrap();
    let mut t = home;
    t[5] = f32::NAN;
    let (j, m) = limit_of(safe.move_joints(&t, 10.0).unwrap_err());
    assert!(j == "joint6" && m.contains("NaN"), "{j}: {m}");
    let (j, m) = limit_of(safe.close_gripper(41.0).unwrap_err());
    assert!(j == "grip force" && m.contains("40"), "{j}: {m}");
    let (j, m) = limit_of(safe.open_gripper(0.08).unwrap_err());
    assert!(j == "gripper opening" && m.contains("0.07"), "{j}: {m}");
    let below = Iso3::from_parts(
        Vec3::new(0.5, 0.0, -0.05).into(),
        frame_from_xy(&-Vec3::z(), &Vec3::y()),
    );
    let (j, m) = limit_of(safe.move_pose(&below, 10.0).unwrap_err());
    assert!(j == "tcp.z" && m.contains("minimum 0.0000"), "{j}: {m}");
    let (j, _) = limit_of(safe.move_linear(&below, 1.0, 10.0).unwrap_err());
    assert_eq!(j, "tcp speed");
    assert_eq!(
        safe.inner().received,
        1,
        "only the one good move reached the arm"
    );
    assert!(safe.inner().violations.is_empty());
}

#[test]
fn joint_path_that_leaves_the_box_is_refused() {
    // Swinging joint 1 from −0.75 to 0.75 rad sweeps the tcp through x ≈ 0.5 m; both ends lie at
    // x ≈ 0.37 m, inside a box that ends at x = 0.45 m.
    let config = SafetyConfig {
        workspace_max: Some([0.45, 1.0, 1.0]),
        ..SafetyConfig::default()
    };
    let mut safe = safe_fake(&config);
    let mut a = RobotModel::default_arm().home();
    a[0] = -0.75;
    let mut b = a;
    b[0] = 0.75;
    safe.inner_mut().q = a;
    let (j, m) = limit_of(safe.move_joints(&b, 10.0).unwrap_err());
    assert!(j == "tcp.x" && m.contains("of the joint path"), "{j}: {m}");
    assert_eq!(safe.inner().received, 0);
    // Half the swing stays inside.
    let mut c = a;
    c[0] = -0.5;
    safe.move_joints(&c, 10.0).unwrap();
    assert!(safe.inner().violations.is_empty());
}

#[test]
fn watchdog_stops_the_layer_until_reset() {
    let config = SafetyConfig {
        watchdog_margin_s: 0.05,
        ..SafetyConfig::default()
    };
    let mut safe = safe_fake(&config);
    let hooked = Arc::new(AtomicUsize::new(0));
    let h = hooked.clone();
    safe.set_stop_hook(Arc::new(move |what| {
        assert_eq!(what, "move_joints");
        h.fetch_add(1, Ordering::SeqCst);
    }));
    let home = RobotModel::default_arm().home();
    safe.inner_mut().delay_s = 0.4;
    let e = safe.move_joints(&home, 0.1).unwrap_err();
    assert!(matches!(e, Error::Timeout(_)), "{e}");
    assert!(e.to_string().contains("0.15 s"), "{e}");
    assert_eq!(hooked.load(Ordering::SeqCst), 1);
    assert!(safe.stopped().is_some());
    safe.inner_mut().delay_s = 0.0;
    let (j, m) = limit_of(safe.move_joints(&home, 1.0).unwrap_err());
    assert!(j == "watchdog" && m.contains("reset()"), "{j}: {m}");
    assert!(safe.joint_state().is_ok(), "reads still work while stopped");
    safe.reset();
    safe.move_joints(&home, 1.0).unwrap();
    assert_eq!(safe.stats().overruns, 1);
}

#[test]
fn config_resolves_from_the_urdf_and_only_tightens() {
    let model = RobotModel::default_arm();
    let l = SafetyLimits::from_model(&model).unwrap();
    assert_eq!(l.velocity[3], 1.308997);
    assert!((l.acceleration[3] - 2.0 * 1.308997).abs() < 1e-5);
    assert_eq!(l.max_grip_force, 40.0);
    assert!((l.max_opening - 0.07).abs() < 1e-4);
    assert!(l.workspace.max[0] > 1.0 && l.workspace.min[2] == 0.0);
    let full = SafetyConfig::from_model(&model).unwrap();
    assert_eq!(full.resolve(&model).unwrap(), l);
    let text = toml::to_string(&full).unwrap();
    let back: SafetyConfig = toml::from_str(&text).unwrap();
    assert_eq!(back, full);
    let e = toml::from_str::<SafetyConfig>("max_spede = 1.0")
        .unwrap_err()
        .to_string();
    assert!(e.contains("max_spede"), "{e}");
    let mut fast = full.clone();
    fast.max_velocity.as_mut().unwrap()[2] = 3.0;
    let e = fast.resolve(&model).unwrap_err().to_string();
    assert!(
        e.contains("max_velocity[2]") && e.contains("joint3") && e.contains("tighten"),
        "{e}"
    );
    let strong = SafetyConfig {
        max_grip_force: Some(100.0),
        ..SafetyConfig::default()
    };
    assert!(strong
        .resolve(&model)
        .unwrap_err()
        .to_string()
        .contains("effort"));
}

fn box_robot() -> SimRobot {
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    w.add_object(
        1,
        "cube",
        SharedShape::cuboid(0.02, 0.02, 0.02),
        &Iso3::translation(0.5, 0.0, 0.02),
        0.05,
        0.5,
    )
    .unwrap();
    w.settle(1.0);
    SimRobot::new(w, RobotModel::default_arm(), SimRobotConfig::default()).unwrap()
}

#[test]
fn sim_robot_behind_the_layer() {
    let sim = box_robot();
    let model = sim.model.clone();
    let mut r = Safe::new(sim, model, &SafetyConfig::default()).unwrap();
    let grasp = Iso3::from_parts(
        Vec3::new(0.5, 0.0, 0.03).into(),
        frame_from_xy(&-Vec3::z(), &Vec3::y()),
    );
    let above = r.inner().gripper.retreat(&grasp, 0.10);
    r.open_gripper(0.07).unwrap();
    r.move_pose(&above, 10.0).unwrap();
    r.move_linear(&grasp, 0.1, 10.0).unwrap();
    let w = r.close_gripper(20.0).unwrap();
    assert!((w - 0.04).abs() < 0.003, "closed at {w}");
    let q0 = r.joint_state().unwrap().positions;
    let t0 = r.inner().time();
    // Refused commands leave the simulation untouched.
    let mut bad = q0.clone();
    bad[1] = 3.0;
    assert!(matches!(
        r.move_joints(&bad, 10.0),
        Err(Error::Limit { .. })
    ));
    assert!(matches!(r.close_gripper(80.0), Err(Error::Limit { .. })));
    let mut deep = grasp;
    deep.translation.vector.z = -0.2;
    assert!(matches!(
        r.move_linear(&deep, 0.1, 10.0),
        Err(Error::Limit { .. })
    ));
    assert!(matches!(
        r.move_linear(&above, 3.0, 10.0),
        Err(Error::Limit { .. })
    ));
    assert_eq!(
        r.inner().time(),
        t0,
        "no simulation step for refused commands"
    );
    assert_eq!(r.joint_state().unwrap().positions, q0);
    let mut lift = grasp;
    lift.translation.vector.z += 0.1;
    r.move_linear(&lift, 0.1, 10.0).unwrap();
    let p = r.tcp_pose().unwrap().translation.vector;
    assert!((p.z - 0.13).abs() < 0.005, "{p:?}");
    let s = r.stats();
    assert_eq!((s.passed, s.refused, s.overruns), (5, 4, 0), "{s:?}");
}

#[test]
fn robot_flag_opens_the_sim_behind_the_layer_with_the_files_limits_and_hand_eye() {
    use ssgrasp::robot_file::{open_robot, RobotConfig};
    // `--robot sim`: the cell's SimRobot, boxed, behind the default limits.
    let mut r = open_robot("sim", Some(box_robot())).unwrap();
    let q0 = r.joint_state().unwrap().positions;
    let mut bad = q0.clone();
    bad[1] = 3.0;
    assert!(matches!(
        r.move_joints(&bad, 10.0),
        Err(Error::Limit { .. })
    ));
    r.stop().unwrap();
    assert_eq!(r.stats().refused, 1);
    // No cell to drive: the error says so.
    let e = open_robot("sim", None).err().unwrap().to_string();
    assert!(e.contains("simulated cell"), "{e}");

    // A robot file for the sim adapter: tighter limits and a hand-eye override.
    let dir = std::env::temp_dir().join(format!("ssgrasp-robotfile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("sim.toml");
    std::fs::write(
        &file,
        "adapter = \"sim\"\n[safety]\nmax_joint_step = 0.2\nmax_grip_force = 15.0\n\
         [hand_eye]\ntranslation = [0.05, 0.0, 0.02]\nrotation_xyzw = [0.0, 0.0, 0.0, 1.0]\n",
    )
    .unwrap();
    let mut r = open_robot(file.to_str().unwrap(), Some(box_robot())).unwrap();
    let mut step = r.joint_state().unwrap().positions;
    step[0] += 0.3;
    match r.move_joints(&step, 10.0) {
        Err(Error::Limit { joint, msg }) => {
            assert!(joint == "joint1" && msg.contains("0.2"), "{msg}")
        }
        other => panic!("{other:?}"),
    }
    assert!(matches!(r.close_gripper(20.0), Err(Error::Limit { .. })));
    step[0] -= 0.15;
    r.move_joints(&step, 10.0).unwrap();
    // The frame's pose is FK × the file's hand-eye, not the URDF's camera mount.
    let f = r.capture().unwrap();
    let model = r.model().clone();
    let want = model.hand_pose(&f.joints).unwrap() * Iso3::translation(0.05, 0.0, 0.02);
    assert!((f.t_world_cam.translation.vector - want.translation.vector).norm() < 1e-5);
    assert!(f.t_world_cam.rotation.angle_to(&want.rotation) < 1e-5);
    assert!((model.t_hand_cam().translation.vector - Vec3::new(0.05, 0.0, 0.02)).norm() < 1e-6);
    // A sim file naming a URDF is refused with the file and the field (the sim builds its own arm).
    let urdf = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("robots/ssgrasp_arm.urdf");
    std::fs::write(
        &file,
        format!(
            "adapter = \"sim\"\nurdf = {:?}\n",
            urdf.display().to_string()
        ),
    )
    .unwrap();
    let c = RobotConfig::load(&file).unwrap();
    let e = c.open(Some(box_robot())).err().unwrap().to_string();
    assert!(e.contains("sim.toml") && e.contains("urdf"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn views_refused_as_one_move_are_reached_through_checked_waypoints() {
    use ssgrasp::collect::capture::move_camera;
    use ssgrasp::hardware::moves::WAYPOINT_STEP;
    use ssgrasp::recon::views::ViewSphere;
    use ssgrasp::robot_file::open_robot;
    // A joint step limit just above the waypoint size: big view changes are refused as one
    // command and must arrive through waypoints the layer checks again.
    let dir = std::env::temp_dir().join(format!("ssgrasp-waypoints-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("sim.toml");
    let limit = WAYPOINT_STEP + 0.05;
    std::fs::write(
        &file,
        format!("adapter = \"sim\"\n[safety]\nmax_joint_step = {limit}\n"),
    )
    .unwrap();
    let mut r = open_robot(file.to_str().unwrap(), Some(box_robot())).unwrap();
    let model = r.model().clone();
    let views = ViewSphere::default().views(12);
    let (mut reached, mut skipped) = (0, 0);
    for v in &views {
        match move_camera(&mut r, &model, v, 10.0) {
            Ok(()) => {
                reached += 1;
                let f = r.capture().unwrap();
                let d = (f.t_world_cam.translation.vector - v.translation.vector).norm();
                assert!(d < 0.01, "camera {d} m from the view");
                // The optical axis points where the view looks (any roll about it is allowed).
                let (za, zb) = (f.t_world_cam.rotation * Vec3::z(), v.rotation * Vec3::z());
                assert!(
                    za.dot(&zb) > 0.995,
                    "optical axis off by {}",
                    za.dot(&zb).acos()
                );
            }
            Err(Error::Unreachable(_) | Error::Limit { .. }) => skipped += 1,
            Err(e) => panic!("{e}"),
        }
    }
    let refused = r.stats().refused;
    assert!(
        refused > 0,
        "no view needed waypoints under a {limit} rad step limit"
    );
    assert!(
        reached >= 6,
        "{reached} of {} views reached ({skipped} skipped, {refused} single moves refused)",
        views.len()
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Robot files that try to loosen a limit the layer enforces, each with the key its error must
/// name; every one must be refused.
const LOOSENING: [(&str, &str); 27] = [
    (
        "[safety]\nworkspace_min = [-0.5, -0.5, -0.3]\n",
        "safety.workspace_min[2]",
    ),
    (
        "[safety]\nworkspace_min = [-10.0, -0.5, 0.0]\n",
        "safety.workspace_min[0]",
    ),
    (
        "[safety]\nworkspace_max = [10.0, 10.0, 10.0]\n",
        "safety.workspace_max[0]",
    ),
    (
        "[safety]\nmax_joint_step = 100.0\n",
        "safety.max_joint_step",
    ),
    ("[safety]\nmax_tcp_speed = 100.0\n", "safety.max_tcp_speed"),
    (
        "[safety]\nmax_tcp_angular_speed = 50.0\n",
        "safety.max_tcp_angular_speed",
    ),
    (
        "[safety]\nacceleration_time = 0.001\n",
        "safety.acceleration_time",
    ),
    (
        "[safety]\nmax_acceleration = [1e6, 1, 1, 1, 1, 1, 1]\n",
        "safety.max_acceleration[0]",
    ),
    ("[safety]\nmax_timeout_s = 1e9\n", "safety.max_timeout_s"),
    (
        "[safety]\nwatchdog_margin_s = 1e9\n",
        "safety.watchdog_margin_s",
    ),
    (
        "[safety]\ngripper_watchdog_s = 1e9\n",
        "safety.gripper_watchdog_s",
    ),
    ("[safety]\nwatchdog_s = 1e9\n", "safety.watchdog_s"),
    ("[safety]\nmin_grip_force = 0.0\n", "safety.min_grip_force"),
    ("[safety]\nvelocity_scale = 1.5\n", "safety.velocity_scale"),
    (
        "[safety]\nmax_velocity = [9, 9, 9, 9, 9, 9, 9]\n",
        "safety.max_velocity[0]",
    ),
    (
        "[safety]\nmax_grip_force = 400.0\n",
        "safety.max_grip_force",
    ),
    ("[safety]\nmax_opening = 1.0\n", "safety.max_opening"),
    (
        "[safety]\nposition_margin = -0.5\n",
        "safety.position_margin",
    ),
    ("[sim]\njoint_speed = 50.0\n", "sim.joint_speed"),
    ("[sim]\njoint_speed = 0.0\n", "sim.joint_speed"),
    ("[sim]\njoint_speed = -1.5\n", "sim.joint_speed"),
    ("[sim]\njoint_speed = nan\n", "sim.joint_speed"),
    ("[sim]\nopen_force = 400.0\n", "sim.open_force"),
    ("[sim]\njoint_tolerance = 1.0\n", "sim.joint_tolerance"),
    ("[sim]\ntcp_tolerance = 10.0\n", "sim.tcp_tolerance"),
    (
        "[topics]\njoint_tolerance = 10.0\n",
        "topics.joint_tolerance",
    ),
    (
        "[topics]\njoint_tolerance = 0.0\n",
        "topics.joint_tolerance",
    ),
];

#[test]
fn a_robot_file_can_only_tighten_limits() {
    use ssgrasp::robot_file::RobotConfig;
    let file = std::path::Path::new("cell/loose.toml");
    let mut loosened = vec![];
    for (body, key) in LOOSENING {
        let text = format!("adapter = \"sim\"\n{body}");
        match RobotConfig::from_toml_str(&text, file) {
            Ok(_) => loosened.push(body),
            Err(e) => {
                let e = e.to_string();
                assert!(e.contains("loose.toml") && e.contains(key), "{body}: {e}");
            }
        }
    }
    assert!(
        loosened.is_empty(),
        "accepted loosening files: {loosened:#?}"
    );
    // Every limit can be tightened, and the tightened values are what the layer enforces.
    let tight = "adapter = \"sim\"\n[safety]\nworkspace_min = [0.1, -0.4, 0.01]\n\
                 workspace_max = [0.8, 0.4, 0.9]\nmax_joint_step = 1.0\nmax_tcp_speed = 0.1\n\
                 max_tcp_angular_speed = 0.5\nacceleration_time = 1.0\nmax_timeout_s = 20.0\n\
                 watchdog_margin_s = 1.0\ngripper_watchdog_s = 3.0\nwatchdog_s = 1.0\n\
                 min_grip_force = 5.0\nmax_grip_force = 30.0\nmax_opening = 0.06\n\
                 [sim]\njoint_speed = 1.0\nopen_force = 20.0\njoint_tolerance = 0.005\n\
                 [topics]\njoint_tolerance = 0.005\n";
    let c = RobotConfig::from_toml_str(tight, file).unwrap();
    let l = c.safety_limits(&c.model().unwrap()).unwrap();
    assert_eq!(
        (l.max_joint_step, l.max_tcp_speed, l.min_grip_force),
        (1.0, 0.1, 5.0)
    );
    assert_eq!(l.workspace.min, [0.1, -0.4, 0.01]);
    assert!(
        (l.acceleration[0] - 1.48353).abs() < 1e-4,
        "{:?}",
        l.acceleration
    );
}

#[test]
fn the_simulator_moves_no_joint_faster_than_its_urdf() {
    // Straight on the simulated robot (no layer in between), with a joint speed above joint4's
    // URDF limit (1.31 rad/s) and large moves: the simulator itself keeps every joint within
    // its URDF velocity, and the fingers within theirs (0.1 m/s), closing on nothing.
    let mut sim = box_robot();
    let model = sim.model.clone();
    let limits: Vec<f32> = model
        .arm_joints()
        .chain(model.finger_joints())
        .map(|j| j.limits.velocity)
        .collect();
    let q0 = sim.joint_state().unwrap().positions;
    // joint4 alone over 1.8 rad (it sets the pace), then joint1 and joint7 together.
    let mut bend = q0.clone();
    bend[3] += if q0[3] < 0.0 { 1.8 } else { -1.8 };
    let mut turn = q0.clone();
    turn[0] += 1.2;
    turn[6] += 2.0;
    sim.reset_peak_speeds();
    for q in [&bend, &q0, &turn, &q0] {
        sim.move_joints(q, 30.0).unwrap();
    }
    sim.open_gripper(0.07).unwrap();
    sim.close_gripper(40.0).unwrap();
    sim.open_gripper(0.07).unwrap();
    let peaks = sim.peak_speeds().to_vec();
    assert_eq!(peaks.len(), limits.len());
    for (i, (p, v)) in peaks.iter().zip(&limits).enumerate() {
        // The motors track a profile whose peak is the limit; 5 % covers their lag.
        assert!(*p <= v * 1.05, "joint {i}: peak {p} above the URDF's {v}");
    }
    assert!(peaks[3] > 0.8 * limits[3], "joint4 barely moved: {peaks:?}");
    assert!(
        peaks[7] > 0.5 * limits[7],
        "the fingers barely moved: {peaks:?}"
    );
}

#[test]
fn fuzz_over_the_simulated_cell_keeps_every_joint_inside_its_urdf_envelope() {
    // Random and hostile commands through the layer to the simulated robot itself: whatever
    // passes, no joint leaves its URDF position limits or exceeds its URDF velocity.
    const N: usize = 300;
    let sim = box_robot();
    let model = sim.model.clone();
    let mut safe = behind_safety(sim, &fuzz_config()).unwrap();
    let (lo, hi) = (model.lower(), model.upper());
    let speed_limits: Vec<f32> = model
        .arm_joints()
        .chain(model.finger_joints())
        .map(|j| j.limits.velocity)
        .collect();
    let mut rng = Rng::new(21);
    let mut outside = vec![];
    safe.inner_mut().reset_peak_speeds();
    for n in 0..N {
        let q = safe.joint_state().unwrap().positions;
        let _ = match rng.below(10) {
            0..=4 => {
                let t: Vec<f32> = match rng.below(4) {
                    0..=2 => (0..DOF).map(|i| q[i] + rng.range(-0.3, 0.3)).collect(),
                    _ => (0..DOF).map(|_| wild(&mut rng, -3.0, 3.0)).collect(),
                };
                safe.move_joints(&t, timeout(&mut rng))
            }
            5..=6 => {
                let mut pose = model.tcp_pose(&q).unwrap();
                pose.translation.vector += Vec3::new(
                    rng.range(-0.05, 0.05),
                    rng.range(-0.05, 0.05),
                    rng.range(-0.05, 0.05),
                );
                safe.move_linear(&pose, wild(&mut rng, 0.01, 0.3), timeout(&mut rng))
            }
            7 => safe.open_gripper(wild(&mut rng, -0.02, 0.12)),
            8 => safe.close_gripper(wild(&mut rng, -10.0, 80.0)).map(|_| ()),
            _ => safe.wait(rng.range(0.0, 0.5) as f64),
        };
        let now = safe.inner_mut().joint_state().unwrap().positions;
        for i in 0..DOF {
            if now[i] < lo[i] - 1e-3 || now[i] > hi[i] + 1e-3 {
                outside.push((n, i, now[i]));
            }
        }
    }
    assert!(
        outside.is_empty(),
        "joints outside their limits: {outside:?}"
    );
    let peaks = safe.inner().peak_speeds().to_vec();
    for (i, (p, v)) in peaks.iter().zip(&speed_limits).enumerate() {
        // 10 %: here the hand also sweeps into the cube, and a knock moves a finger a little
        // faster than any command does (commanded motion alone stays within 5 %, above).
        assert!(*p <= v * 1.10, "joint {i}: peak {p} above the URDF's {v}");
    }
    let s = safe.stats();
    assert!(s.passed > N / 4 && s.refused > N / 10, "{s:?}");
}
