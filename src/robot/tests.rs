//! Tests of the robot model: loading, forward kinematics against hand-computed poses, IK round
//! trips, the gripper check.

use std::f32::consts::FRAC_PI_2;

use super::*;
use crate::error::Error;
use crate::math::{Iso3, Vec3};
use crate::rng::Rng;
use crate::robot::gripper::GripperGeometry;

// Link lengths of robots/ssgrasp_arm.urdf.
const SHOULDER: f32 = 0.34;
const UPPER_ARM: f32 = 0.40;
const FOREARM: f32 = 0.40;
const WRIST_FLANGE: f32 = 0.126;
const FLANGE_TCP: f32 = 0.045;

fn model() -> RobotModel {
    RobotModel::default_arm()
}

fn assert_pos(t: &Iso3, p: [f32; 3], what: &str) {
    let d = (t.translation.vector - Vec3::from(p)).norm();
    assert!(
        d < 1e-5,
        "{what}: position {:?}, expected {p:?}",
        t.translation.vector.as_slice()
    );
}

fn assert_axes(t: &Iso3, x: [f32; 3], y: [f32; 3], what: &str) {
    let (ax, ay) = (t.rotation * Vec3::x(), t.rotation * Vec3::y());
    assert!(
        (ax - Vec3::from(x)).norm() < 1e-5,
        "{what}: x axis {:?}, expected {x:?}",
        ax.as_slice()
    );
    assert!(
        (ay - Vec3::from(y)).norm() < 1e-5,
        "{what}: y axis {:?}, expected {y:?}",
        ay.as_slice()
    );
}

fn q_with(i: usize, v: f32) -> ArmQ {
    let mut q = ArmQ::zeros(7);
    q[i] = v;
    q
}

#[test]
fn loads_default_and_file() {
    let m = model();
    assert_eq!(m.name(), "ssgrasp_arm");
    assert_eq!(m.root_link(), "base_link");
    let names = m.arm_joint_names();
    assert_eq!(
        names,
        (1..=7).map(|i| format!("joint{i}")).collect::<Vec<_>>()
    );
    let deg = [170.0f32, 120.0, 170.0, 120.0, 170.0, 120.0, 175.0];
    let effort = [176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0];
    for ((j, d), e) in m.arm_joints().zip(deg).zip(effort) {
        assert_eq!(j.kind, JointKind::Revolute);
        assert!(
            (j.limits.upper - d.to_radians()).abs() < 1e-5
                && (j.limits.lower + d.to_radians()).abs() < 1e-5
        );
        assert_eq!(j.limits.effort, e);
        assert!(j.limits.velocity > 1.0);
    }
    // Masses decrease outwards along the arm; every body link has collision and visual geometry.
    let masses: Vec<f32> = (1..=7)
        .map(|i| m.link(&format!("link{i}")).unwrap().inertial.unwrap().mass)
        .collect();
    assert!(masses.windows(2).all(|w| w[0] >= w[1]), "{masses:?}");
    for l in m.links() {
        let frame_only = l.name == "tcp" || l.name == "camera_optical";
        assert_eq!(l.collisions.is_empty(), frame_only, "{}", l.name);
        assert_eq!(l.visuals.is_empty(), frame_only, "{}", l.name);
        assert_eq!(l.inertial.is_none(), frame_only, "{}", l.name);
    }
    let [l, r] = m.finger_joints();
    assert_eq!(
        (l.kind, r.kind),
        (JointKind::Prismatic, JointKind::Prismatic)
    );
    assert_eq!(r.mimic.as_ref().unwrap().joint, "finger_left_joint");
    assert!((m.max_opening() - 0.07).abs() < 1e-6);

    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/robots/ssgrasp_arm.urdf");
    let f = RobotModel::load(path).unwrap();
    assert_eq!(f.links(), m.links());
    assert_eq!(f.joints(), m.joints());
    let missing = RobotModel::load("/nonexistent/arm.urdf")
        .unwrap_err()
        .to_string();
    assert!(missing.contains("/nonexistent/arm.urdf"), "{missing}");
}

#[test]
fn fk_zero_configuration() {
    let m = model();
    let q = [0.0; 7];
    let flange = SHOULDER + UPPER_ARM + FOREARM + WRIST_FLANGE;
    let hand = m.hand_pose(&q).unwrap();
    assert_pos(&hand, [0.0, 0.0, flange], "hand");
    assert_axes(&hand, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], "hand");
    assert_pos(
        &m.link_pose(&q, "link2").unwrap(),
        [0.0, 0.0, SHOULDER],
        "shoulder",
    );
    assert_pos(
        &m.link_pose(&q, "link4").unwrap(),
        [0.0, 0.0, SHOULDER + UPPER_ARM],
        "elbow",
    );
    assert_pos(
        &m.link_pose(&q, "link6").unwrap(),
        [0.0, 0.0, SHOULDER + UPPER_ARM + FOREARM],
        "wrist",
    );
    // tcp: approach (x) straight up, closing axis y = world y, z = x × y = −world x.
    let tcp = m.tcp_pose(&q).unwrap();
    assert_pos(&tcp, [0.0, 0.0, flange + FLANGE_TCP], "tcp");
    assert_axes(&tcp, [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], "tcp");
    let tree = m.link_pose(&q, "tcp").unwrap();
    assert!(
        (tree.translation.vector - tcp.translation.vector).norm() < 1e-6
            && tree.rotation.angle_to(&tcp.rotation) < 1e-5
    );
    // Camera: 7 cm along hand x, 12.5 mm forward; optical z tilted 0.2 rad towards the axis.
    let (s, c) = 0.2f32.sin_cos();
    let cam = m.camera_pose(&q).unwrap();
    assert_pos(&cam, [0.07, 0.0, flange + 0.0125], "camera");
    assert_axes(&cam, [0.0, 1.0, 0.0], [-c, 0.0, -s], "camera");
    assert!((cam.rotation * Vec3::z() - Vec3::new(-s, 0.0, c)).norm() < 1e-5);
    assert!(
        (m.link_pose(&q, "camera_optical")
            .unwrap()
            .translation
            .vector
            - cam.translation.vector)
            .norm()
            < 1e-6
    );
    // Fingers fully open: inner faces 35 mm either side of the hand's y = 0 plane.
    assert_pos(
        &m.link_pose(&q, "finger_left").unwrap(),
        [0.0, 0.035, flange + 0.02],
        "left finger",
    );
    assert_pos(
        &m.link_pose(&q, "finger_right").unwrap(),
        [0.0, -0.035, flange + 0.02],
        "right finger",
    );
    let q9 = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.01];
    assert_pos(
        &m.link_pose(&q9, "finger_right").unwrap(),
        [0.0, -0.01, flange + 0.02],
        "closed right finger",
    );
    assert!(m
        .link_pose(&q, "nope")
        .unwrap_err()
        .to_string()
        .contains("nope"));
    assert!(m.tcp_pose(&[0.0; 3]).is_err());
}

#[test]
fn fk_single_joint_rotations() {
    let m = model();
    let wrist = SHOULDER + UPPER_ARM + FOREARM;
    let flange = wrist + WRIST_FLANGE;
    // joint1 by 90° about z: the column stays, the hand turns (x → y).
    let t = m.hand_pose(&q_with(0, FRAC_PI_2)).unwrap();
    assert_pos(&t, [0.0, 0.0, flange], "q1 hand");
    assert_axes(&t, [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], "q1 hand");
    assert_pos(
        &m.camera_pose(&q_with(0, FRAC_PI_2)).unwrap(),
        [0.0, 0.07, flange + 0.0125],
        "q1 camera",
    );
    // joint2 by 90° about y at the shoulder: the arm lies along +x at shoulder height.
    let reach = UPPER_ARM + FOREARM + WRIST_FLANGE;
    let t = m.tcp_pose(&q_with(1, FRAC_PI_2)).unwrap();
    assert_pos(&t, [reach + FLANGE_TCP, 0.0, SHOULDER], "q2 tcp");
    assert_axes(&t, [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], "q2 tcp");
    // joint4 by −90° about −y at the elbow: the forearm points along +x.
    let t = m.hand_pose(&q_with(3, -FRAC_PI_2)).unwrap();
    assert_pos(
        &t,
        [FOREARM + WRIST_FLANGE, 0.0, SHOULDER + UPPER_ARM],
        "q4 hand",
    );
    // joint6 by 90° about y at the wrist.
    let t = m.tcp_pose(&q_with(5, FRAC_PI_2)).unwrap();
    assert_pos(&t, [WRIST_FLANGE + FLANGE_TCP, 0.0, wrist], "q6 tcp");
    // joint7 turns the hand about its approach axis only.
    let t = m.hand_pose(&q_with(6, FRAC_PI_2)).unwrap();
    assert_pos(&t, [0.0, 0.0, flange], "q7 hand");
    assert_axes(&t, [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], "q7 hand");
    // joints 2 and 4 together: upper arm along +x, forearm back up.
    let mut q = q_with(1, FRAC_PI_2);
    q[3] = FRAC_PI_2;
    assert_pos(
        &m.hand_pose(&q).unwrap(),
        [UPPER_ARM, 0.0, SHOULDER + FOREARM + WRIST_FLANGE],
        "q2+q4 hand",
    );
}

#[test]
fn jacobian_matches_finite_differences() {
    let m = model();
    let q = [0.3f32, 0.5, -0.4, -1.2, 0.7, 0.9, -0.5];
    let j = m.tcp_jacobian(&q).unwrap();
    let t0 = m.tcp_pose(&q).unwrap();
    let h = 1e-3f32;
    for i in 0..7 {
        let mut qp = q;
        qp[i] += h;
        let t1 = m.tcp_pose(&qp).unwrap();
        let v = (t1.translation.vector - t0.translation.vector) / h;
        let w = (t1.rotation * t0.rotation.inverse()).scaled_axis() / h;
        assert!(
            (v - j.fixed_view::<3, 1>(0, i)).norm() < 2e-3,
            "joint {i} linear"
        );
        assert!(
            (w - j.fixed_view::<3, 1>(3, i)).norm() < 2e-3,
            "joint {i} angular"
        );
    }
}

#[test]
fn home_points_down_over_the_workspace() {
    let m = model();
    let q = m.home();
    assert!(m.within_limits(&q, 0.0));
    let tcp = m.tcp_pose(&q).unwrap();
    assert_pos(&tcp, HOME_TCP_POSITION, "home tcp");
    assert!(
        (tcp.rotation * Vec3::x() - Vec3::new(0.0, 0.0, -1.0)).norm() < 1e-4,
        "approach down"
    );
    assert!(
        (tcp.rotation * Vec3::y() - Vec3::y()).norm() < 1e-4,
        "closing along y"
    );
    assert!(q[3] < -1.0, "elbow up: {q:?}");
    // The camera looks down at the table (z = 0) close to below the tcp.
    let cam = m.camera_pose(&q).unwrap();
    let dir = cam.rotation * Vec3::z();
    assert!(dir.z < -0.9, "{dir:?}");
    let hit = cam.translation.vector + dir * (-cam.translation.vector.z / dir.z);
    assert!(
        (hit.xy() - tcp.translation.vector.xy()).norm() < 0.1,
        "camera centre ray hits {hit:?}"
    );
}

#[test]
fn ik_round_trip_random_poses() {
    let m = model();
    let opts = IkOptions::default();
    let mut rng = Rng::new(42);
    let (lo, hi) = (m.lower(), m.upper());
    let n = 1000;
    let (mut solved, mut attempts, mut worst) = (0, 0, std::time::Duration::ZERO);
    let start = std::time::Instant::now();
    for k in 0..n {
        let q = ArmQ::from_fn(lo.len(), |i| rng.range(lo[i], hi[i]));
        let target = m.tcp_pose(&q).unwrap();
        let t = std::time::Instant::now();
        let r = m.ik_solution(
            &target,
            &m.t_hand_tcp(),
            "tcp",
            &m.home(),
            &IkOptions {
                seed: k,
                ..opts.clone()
            },
        );
        worst = worst.max(t.elapsed());
        if let Ok(s) = r {
            assert!(
                m.within_limits(&s.q, 0.0),
                "solution out of limits: {:?}",
                s.q
            );
            let got = m.tcp_pose(&s.q).unwrap();
            let dp = (got.translation.vector - target.translation.vector).norm();
            let dr = got.rotation.angle_to(&target.rotation);
            assert!(
                dp <= 1e-3 + 1e-6 && dr <= 0.5f32.to_radians() + 1e-5,
                "residual {dp} m {dr} rad"
            );
            solved += 1;
            attempts += s.attempts;
        }
    }
    let per = start.elapsed() / n as u32;
    eprintln!(
        "IK: {solved}/{n} solved, {:.2} attempts per solve, {per:?} per solve, worst {worst:?}",
        attempts as f32 / solved.max(1) as f32
    );
    assert!(solved * 100 >= n as usize * 99, "only {solved}/{n} solved");
}

#[test]
fn ik_from_nearby_seed_stays_near() {
    let m = model();
    let home = m.home();
    let mut target = m.tcp_pose(&home).unwrap();
    target.translation.vector += Vec3::new(0.05, -0.03, 0.02);
    let q = m.ik(&target, &home, &IkOptions::default()).unwrap();
    let d: f32 = q
        .iter()
        .zip(&home)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(d < 0.5, "moved {d} rad from home: {q:?}");
    // Deterministic: same inputs, same bytes.
    assert_eq!(q, m.ik(&target, &home, &IkOptions::default()).unwrap());
    // Camera IK round trip.
    let cam = m.camera_pose(&home).unwrap();
    let qc = m.ik_camera(&cam, &[0.0; 7], &IkOptions::default()).unwrap();
    assert!(
        (m.camera_pose(&qc).unwrap().translation.vector - cam.translation.vector).norm() < 1e-3
    );
}

#[test]
fn ik_unreachable() {
    let m = model();
    let far = Iso3::translation(2.0, 0.0, 0.5);
    let e = m.ik(&far, &m.home(), &IkOptions::default()).unwrap_err();
    assert!(matches!(e, Error::Unreachable(_)), "{e}");
    assert!(e.to_string().contains("residual"), "{e}");
    // Within the reach bound but not reachable: the tcp at 1.05 m approaching back towards the base.
    let back = Iso3::from_parts(
        nalgebra::Translation3::new(1.05, 0.0, SHOULDER),
        crate::math::frame_from_xy(&-Vec3::x(), &Vec3::y()),
    );
    let t = std::time::Instant::now();
    let e = m.ik(&back, &m.home(), &IkOptions::default()).unwrap_err();
    eprintln!("unreachable in reach bound: {:?}: {e}", t.elapsed());
    assert!(matches!(e, Error::Unreachable(_)), "{e}");
    assert!(m.ik(&far, &[0.0; 5], &IkOptions::default()).is_err());
}

fn edited(from: &str, to: &str) -> String {
    assert!(DEFAULT_URDF.contains(from), "{from}");
    DEFAULT_URDF.replacen(from, to, 1)
}

fn without_joint(name: &str) -> String {
    let start = DEFAULT_URDF
        .find(&format!("<joint name=\"{name}\""))
        .unwrap();
    let end = start + DEFAULT_URDF[start..].find("</joint>").unwrap() + "</joint>".len();
    format!("{}{}", &DEFAULT_URDF[..start], &DEFAULT_URDF[end..])
}

fn load_err(text: &str) -> String {
    let e = RobotModel::from_urdf_str(text, "bad.urdf")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("bad.urdf: "), "{e}");
    e
}

#[test]
fn malformed_urdf_errors() {
    let e = load_err("<robot name=\"x\"><link name=\"a\"></robot>");
    assert!(e.contains("parse error"), "{e}");
    let e = load_err(&without_joint("joint4"));
    assert!(e.contains("root link") && e.contains("link4"), "{e}");
    let e = load_err(&without_joint("finger_left_joint"));
    assert!(e.contains("finger_left"), "{e}");
    let e = load_err(&edited(
        "<joint name=\"joint3\" type=\"revolute\">",
        "<joint name=\"joint3\" type=\"prismatic\">",
    ));
    assert!(e.contains("joint3") && e.contains("prismatic"), "{e}");
    // Six revolute joints make a 6-DOF arm; five are refused.
    let six = edited(
        "<joint name=\"joint3\" type=\"revolute\">",
        "<joint name=\"joint3\" type=\"fixed\">",
    );
    assert_eq!(
        RobotModel::from_urdf_str(&six, "six.urdf").unwrap().dof(),
        6
    );
    let five = six.replacen(
        "<joint name=\"joint5\" type=\"revolute\">",
        "<joint name=\"joint5\" type=\"fixed\">",
        1,
    );
    let e = load_err(&five);
    assert!(
        e.contains("5 revolute joints") && e.contains("expected 6 or 7"),
        "{e}"
    );
    // A continuous joint is a revolute one over ±2π.
    let m = RobotModel::from_urdf_str(
        &edited(
            "<joint name=\"joint3\" type=\"revolute\">",
            "<joint name=\"joint3\" type=\"continuous\">",
        ),
        "c.urdf",
    )
    .unwrap();
    let l = m.joint("joint3").unwrap().limits;
    assert!((l.upper - std::f32::consts::TAU).abs() < 1e-6 && l.lower == -l.upper);
    let e = load_err(&edited(
        "<joint name=\"joint3\" type=\"revolute\">",
        "<joint name=\"joint3\" type=\"floating\">",
    ));
    assert!(e.contains("joint3") && e.contains("Floating"), "{e}");
    let e = load_err(&edited(
        "lower=\"-2.094395\" upper=\"2.094395\"",
        "lower=\"2.094395\" upper=\"-2.094395\"",
    ));
    assert!(e.contains("joint2") && e.contains("bad limits"), "{e}");
    let e = load_err(&edited("<link name=\"tcp\"/>", ""));
    assert!(e.contains("tcp"), "{e}");
    let e = load_err(&edited(
        "<sphere radius=\"0.06\"/>",
        "<mesh filename=\"wrist.stl\"/>",
    ));
    assert!(e.contains("link6") && e.contains("mesh"), "{e}");
    let e = load_err(&edited("<mass value=\"4\"/>", "<mass value=\"-4\"/>"));
    assert!(e.contains("link1") && e.contains("mass"), "{e}");
}

#[test]
fn gripper_check() {
    let m = model();
    let g = GripperGeometry::default();
    m.check_gripper(&g).unwrap();
    let measured = m.gripper();
    for (a, b) in [
        (measured.max_opening, g.max_opening),
        (measured.finger_length, g.finger_length),
        (measured.finger_width, g.finger_width),
        (measured.finger_thickness, g.finger_thickness),
        (measured.palm_depth, g.palm_depth),
        (measured.palm_width, g.palm_width),
    ] {
        assert!((a - b).abs() < 1e-6, "{measured:?}");
    }
    let e = m
        .check_gripper(&GripperGeometry {
            finger_length: 0.06,
            ..g
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("finger_length"), "{e}");
    let e = m
        .check_gripper(&GripperGeometry {
            max_opening: 0.08,
            ..g
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("max_opening"), "{e}");
    let e = m
        .check_gripper(&GripperGeometry {
            palm_width: 0.05,
            ..g
        })
        .unwrap_err()
        .to_string();
    assert!(e.contains("palm_width"), "{e}");
    // A tcp link moved off the closing region's centre is refused at load, naming it.
    let shifted = edited(
        "<origin xyz=\"0 0 0.045\" rpy=\"0 -1.5707963 0\"/>",
        "<origin xyz=\"0 0 0.05\" rpy=\"0 -1.5707963 0\"/>",
    );
    let e = RobotModel::from_urdf_str(&shifted, "shifted.urdf")
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("shifted.urdf") && e.contains("tcp") && e.contains("0.0450"),
        "{e}"
    );
    // Finger widths map to finger joint positions.
    assert_eq!(m.finger_positions_for_width(0.07), [0.035, 0.035]);
    let [a, b] = m.finger_positions_for_width(0.03);
    assert!((a - 0.015).abs() < 1e-6 && (b - 0.015).abs() < 1e-6);
}

/// Larger IK statistics: `cargo test --release --lib robot::tests::ik_stress -- --ignored --nocapture`.
#[test]
#[ignore]
fn ik_stress() {
    let m = model();
    let mut rng = Rng::new(7);
    let (lo, hi) = (m.lower(), m.upper());
    for (label, seed) in [
        ("home", m.home()),
        ("zero", ArmQ::zeros(7)),
        ("mid", m.mid_range()),
    ] {
        let n = 20000;
        let (mut solved, mut attempts, mut worst) = (0usize, 0usize, std::time::Duration::ZERO);
        let start = std::time::Instant::now();
        for k in 0..n {
            let q = ArmQ::from_fn(lo.len(), |i| rng.range(lo[i], hi[i]));
            let target = m.tcp_pose(&q).unwrap();
            let t = std::time::Instant::now();
            let r = m.ik_solution(
                &target,
                &m.t_hand_tcp(),
                "tcp",
                &seed,
                &IkOptions {
                    seed: k,
                    ..Default::default()
                },
            );
            worst = worst.max(t.elapsed());
            match r {
                Ok(s) => {
                    assert!(m.within_limits(&s.q, 0.0));
                    solved += 1;
                    attempts += s.attempts;
                }
                Err(e) => eprintln!("  {label} failed for q = {q:?}: {e}"),
            }
        }
        eprintln!(
            "IK from {label}: {solved}/{n} solved, {:.2} attempts per solve, {:?} per solve, worst {worst:?}",
            attempts as f32 / solved.max(1) as f32,
            start.elapsed() / n as u32
        );
    }
}

#[test]
fn the_default_arm_points_straight_down_only_beyond_a_third_of_a_metre() {
    let m = model();
    let r = super::reach::top_down_reach(&m, [0.2, 0.0], [0.7, 0.0], 0.05, 0.05);
    assert_eq!(r.xs.len(), 11);
    // Near the base the wrist cannot fold far enough; from the middle of the table on it can.
    assert!(!r.reached[0][0], "{r:?}");
    assert!(r.reached[0][6], "{r:?}");
    let min_x = r.min_x().unwrap();
    assert!((0.3..=0.4).contains(&min_x), "{min_x}");
}
