//! A 6-DOF arm shaped like a UR5 (its standard DH parameters) with a parallel gripper whose
//! second finger mimics the first: FK against the DH product, IK round trips within limits,
//! the robot file, and the simulated arm moved through the safety layer. Every file is written
//! here.

use crate::urdf_arm::{dh_chain, hand_joints};
use ssgrasp::hardware::Robot;
use ssgrasp::robot::{IkOptions, RobotModel};
use ssgrasp::robot_file::RobotConfig;
use ssgrasp::sim::sim_robot::SimRobot;
use ssgrasp::sim::world::{PhysicsParams, World};
use std::f64::consts::{FRAC_PI_2, PI, TAU};
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-six-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The UR5's standard DH parameters `(d, a, alpha)`.
const DH: [(f64, f64, f64); 6] = [
    (0.089159, 0.0, FRAC_PI_2),
    (0.0, -0.425, 0.0),
    (0.0, -0.39225, 0.0),
    (0.10915, 0.0, FRAC_PI_2),
    (0.09465, 0.0, -FRAC_PI_2),
    (0.0823, 0.0, 0.0),
];

/// Joint limits `(lower, upper)` in radians: the UR5's ±2π, the elbow ±π.
const LIMITS: [(f64, f64); 6] = [
    (-TAU, TAU),
    (-TAU, TAU),
    (-PI, PI),
    (-TAU, TAU),
    (-TAU, TAU),
    (-TAU, TAU),
];

const INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.005" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/></inertial>"#;

/// The URDF: joint i turns about its parent frame's z, then DH's fixed part `Tz(d)·Tx(a)·Rx(α)`
/// follows as a fixed joint; a cylinder per link, a box palm and two box fingers. With
/// `joints` < 6 the chain stops early (a bad arm).
fn urdf(joints: usize) -> String {
    let mut u = String::from("<?xml version=\"1.0\"?>\n<robot name=\"ur_like\">\n");
    let link = |name: &str| {
        format!(
            "<link name=\"{name}\">{INERTIAL}<collision><geometry><cylinder radius=\"0.03\" length=\"0.06\"/></geometry></collision></link>\n"
        )
    };
    u += &link("base");
    let parent = dh_chain(
        &mut u,
        &DH[..joints.min(DH.len())],
        |i| (LIMITS[i].0, LIMITS[i].1, PI, 150.0),
        link,
    );
    // The palm: its front face 4 cm out along the hand's z; fingers 1.2 cm thick from their
    // inner faces outwards, 5 cm long.
    u += &format!(
        "<link name=\"hand\">{INERTIAL}<collision><origin xyz=\"0 0 0.02\"/><geometry><box size=\"0.06 0.12 0.04\"/></geometry></collision></link>\n"
    );
    for (name, y) in [("left", 0.006), ("right", -0.006)] {
        u += &format!(
            "<link name=\"{name}\">{INERTIAL}<collision><origin xyz=\"0 {y} 0.025\"/><geometry><box size=\"0.02 0.012 0.05\"/></geometry></collision></link>\n"
        );
    }
    u += &hand_joints(&parent);
    u
}

/// Writes the URDF (`joints` arm joints) and a robot file for it, with `extra` lines appended
/// (TOML after the `[model]` table's keys); returns the robot file's path.
fn write_cell(dir: &Path, joints: usize, extra: &str) -> PathBuf {
    std::fs::write(dir.join("ur_like.urdf"), urdf(joints)).unwrap();
    let text = format!(
        "adapter = \"sim\"\nurdf = \"ur_like.urdf\"\n\n[model]\nbase_link = \"base\"\n\
         hand_link = \"hand\"\nfinger_joints = [\"left_joint\", \"right_joint\"]\n{extra}\n\n\
         [hand_eye]\nlink = \"hand\"\ntranslation = [0.07, 0.0, 0.0]\n\
         rotation_xyzw = [0, 0, 0.7071068, 0.7071068]\n\n\
         [safety]\nvelocity_scale = 0.5\nmax_velocity = [3.0, 3.0, 3.0, 3.14, 3.14, 3.14]\n"
    );
    let p = dir.join("ur_like.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn model(dir: &Path) -> (RobotConfig, RobotModel) {
    let config = RobotConfig::load(write_cell(dir, 6, "")).unwrap();
    let m = config.model().unwrap();
    (config, m)
}

/// `T_base_flange` from the DH parameters (standard convention).
fn dh_fk(q: &[f32]) -> nalgebra::Isometry3<f64> {
    let mut t = nalgebra::Isometry3::identity();
    for (i, (d, a, alpha)) in DH.iter().enumerate() {
        let rz = nalgebra::Isometry3::rotation(nalgebra::Vector3::z() * q[i] as f64);
        let fixed = nalgebra::Isometry3::translation(*a, 0.0, *d)
            * nalgebra::Isometry3::rotation(nalgebra::Vector3::x() * *alpha);
        t = t * rz * fixed;
    }
    t
}

fn random_q(rng: &mut ssgrasp::rng::Rng, m: &RobotModel) -> Vec<f32> {
    let (lo, hi) = (m.lower(), m.upper());
    (0..m.dof()).map(|i| rng.range(lo[i], hi[i])).collect()
}

#[test]
fn a_six_joint_arm_has_fk_as_its_dh_parameters_and_a_home_pointing_down() {
    let dir = tmp("fk");
    let (_, m) = model(&dir);
    assert_eq!(m.dof(), 6);
    assert_eq!(m.arm_joint_names(), ["j1", "j2", "j3", "j4", "j5", "j6"]);
    let mut rng = ssgrasp::rng::Rng::new(5);
    for _ in 0..50 {
        let q = random_q(&mut rng, &m);
        let dh = dh_fk(&q);
        for ours in [
            m.link_pose(&q, "f6").unwrap(),
            // The hand is 1 cm out of the flange along its z.
            m.hand_pose(&q).unwrap() * ssgrasp::math::Iso3::translation(0.0, 0.0, -0.01),
        ] {
            let ours = ours.cast::<f64>();
            let dp = (ours.translation.vector - dh.translation.vector).norm();
            let dr = ours.rotation.angle_to(&dh.rotation);
            assert!(dp < 1e-5 && dr < 1e-5, "q {q:?}: {dp} m, {dr} rad");
        }
        // Fingers given after the six arm joints are accepted (and do not move the hand).
        let mut with_fingers = q.clone();
        with_fingers.extend([0.01, 0.01]);
        let a = m.hand_pose(&with_fingers).unwrap();
        assert!((a.translation.vector - m.hand_pose(&q).unwrap().translation.vector).norm() < 1e-6);
    }
    // Seven values are not a configuration of this arm.
    let e = m.tcp_pose(&[0.0; 7]).unwrap_err().to_string();
    assert!(e.contains("expected 6 arm joints"), "{e}");
    // The Jacobian's seventh column is zero; the others match finite differences of the tcp.
    let q = random_q(&mut rng, &m);
    let j = m.tcp_jacobian(&q).unwrap();
    assert!(j.column(6).norm() == 0.0);
    for i in 0..6 {
        let mut q2 = q.clone();
        q2[i] += 1e-3;
        let d = (m.tcp_pose(&q2).unwrap().translation.vector
            - m.tcp_pose(&q).unwrap().translation.vector)
            / 1e-3;
        assert!((d - j.fixed_view::<3, 1>(0, i)).norm() < 2e-3, "joint {i}");
    }
    // The gripper is measured from the fingers; the mimic finger follows its leader.
    assert!((m.gripper().max_opening - 0.06).abs() < 1e-5);
    let f = m.finger_positions_for_width(0.02);
    assert!(f.iter().all(|v| (v - 0.01).abs() < 1e-6), "{f:?}");
    let home = m.tcp_pose(&m.home()).unwrap();
    assert!((home.rotation * nalgebra::Vector3::x()).z < -0.999);
    let p = ssgrasp::robot::HOME_TCP_POSITION;
    assert!((home.translation.vector - nalgebra::Vector3::from(p)).norm() < 1e-3);
    assert!(m.within_limits(&m.home(), 0.0));
}

#[test]
fn six_joint_ik_reaches_random_poses_within_limits() {
    let dir = tmp("ik");
    let (_, m) = model(&dir);
    let opts = IkOptions::default();
    let mut rng = ssgrasp::rng::Rng::new(11);
    let n = 200;
    let mut solved = 0;
    for k in 0..n {
        // A reachable pose: FK of random joints within the limits; IK from the home pose.
        let q = random_q(&mut rng, &m);
        let target = m.tcp_pose(&q).unwrap();
        let o = IkOptions {
            seed: k as u64,
            ..opts.clone()
        };
        let Ok(s) = m.ik_solution(&target, &m.t_hand_tcp(), "tcp", &m.home(), &o) else {
            continue;
        };
        solved += 1;
        assert_eq!(s.q.len(), 6);
        assert!(m.within_limits(&s.q, 0.0), "{:?}", s.q);
        // Within the stated tolerance: 1 mm and 0.5°.
        let got = m.tcp_pose(&s.q).unwrap();
        let dp = (got.translation.vector - target.translation.vector).norm();
        let dr = got.rotation.angle_to(&target.rotation);
        assert!(dp <= 1e-3 && dr <= 0.5f32.to_radians(), "{dp} m, {dr} rad");
    }
    assert!(solved >= n * 98 / 100, "{solved} of {n} poses solved");
    // Tracking a small step from a nearby seed needs no restart.
    let q = m.home();
    let step = m.tcp_pose(&q).unwrap() * ssgrasp::math::Iso3::translation(0.0, 0.005, 0.0);
    let local = IkOptions {
        restarts: 0,
        ..IkOptions::default()
    };
    let s = m
        .ik_solution(&step, &m.t_hand_tcp(), "tcp", &q, &local)
        .unwrap();
    assert_eq!(s.attempts, 1);
    // Out of reach: an error naming the residual, not a wrong answer.
    let far = ssgrasp::math::Iso3::translation(2.0, 0.0, 0.5);
    let e = m.ik(&far, &q, &opts).unwrap_err().to_string();
    assert!(e.contains("reach at most"), "{e}");
}

#[test]
fn a_robot_file_for_six_joints_checks_its_joint_counts() {
    let dir = tmp("file");
    // A home seed of six values is used; seven is an error naming the field.
    let ok = RobotConfig::load(write_cell(
        &dir,
        6,
        "home_seed = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]",
    ))
    .unwrap()
    .model();
    assert!(ok.is_ok(), "{:?}", ok.err());
    let bad = RobotConfig::load(write_cell(
        &dir,
        6,
        "home_seed = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]",
    ))
    .and_then(|c| c.model())
    .unwrap_err()
    .to_string();
    assert!(
        bad.contains("model.home_seed: 7 values for the arm's 6 joints"),
        "{bad}"
    );
    // Seven safety velocities for six joints are an error naming the field.
    let p = write_cell(&dir, 6, "");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replace("3.14, 3.14, 3.14]", "3.14, 3.14, 3.14, 1.0]"),
    )
    .unwrap();
    let bad = RobotConfig::load(&p)
        .and_then(|c| c.safety.resolve(&c.model()?).map(|_| ()))
        .unwrap_err()
        .to_string();
    assert!(
        bad.contains("safety.max_velocity") && bad.contains("7 values for 6"),
        "{bad}"
    );
    // Five arm joints are refused, naming the URDF and the count.
    let bad = RobotConfig::load(write_cell(&dir, 5, ""))
        .and_then(|c| c.model())
        .unwrap_err()
        .to_string();
    assert!(
        bad.contains("ur_like.urdf")
            && bad.contains("has 5 revolute joints")
            && bad.contains("expected 6 or 7"),
        "{bad}"
    );
}

#[test]
fn the_six_joint_arm_is_simulated_and_moves_through_the_safety_layer() {
    let dir = tmp("sim");
    let (config, m) = model(&dir);
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    let sim = SimRobot::new(w, m.clone(), config.sim_config().unwrap()).unwrap();
    let mut robot = ssgrasp::sim::cell::behind_safety(sim, &config.safety).unwrap();
    assert_eq!(robot.joint_state().unwrap().positions.len(), 6);
    // The mimic finger follows: the width changes by twice one finger's travel.
    robot.open_gripper(0.04).unwrap();
    assert!((robot.gripper_width().unwrap() - 0.04).abs() < 2e-3);
    // A joint move arrives.
    let mut target = m.home();
    target[0] += 0.3;
    robot.move_joints(&target, 10.0).unwrap();
    let q = robot.joint_state().unwrap().positions;
    assert!((q[0] - target[0]).abs() < 0.01, "{q:?}");
    // A straight line 10 cm down and 5 cm sideways ends at its target.
    let start = robot.tcp_pose().unwrap();
    let goal = ssgrasp::math::Iso3::translation(0.0, 0.05, -0.1) * start;
    robot.move_linear(&goal, 0.05, 10.0).unwrap();
    let end = robot.tcp_pose().unwrap();
    let dp = (end.translation.vector - goal.translation.vector).norm();
    assert!(dp < 5e-3, "the line ended {dp} m from its target");
    // Seven joint values are refused by the safety layer, naming the count.
    let e = robot.move_joints(&[0.0; 7], 10.0).unwrap_err().to_string();
    assert!(e.contains("7 values for 6 arm joints"), "{e}");
}
