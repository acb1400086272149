//! An arm from a user's URDF: mesh links found through `package://` and relative paths, a
//! mimic finger, the gripper measured from the finger meshes, FK against the DH parameters the
//! URDF was written from, the arm simulated, and bad URDFs named. Every file is written here.

use ssgrasp::hardware::Robot;
use ssgrasp::robot::RobotModel;
use ssgrasp::robot_file::RobotConfig;
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig};
use ssgrasp::sim::world::{PhysicsParams, World};
use std::f64::consts::FRAC_PI_2;
use std::path::{Path, PathBuf};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-urdf-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Standard DH parameters `(d, a, alpha)` of a 7-DOF arm shaped like a KUKA iiwa.
const DH: [(f64, f64, f64); 7] = [
    (0.34, 0.0, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.4, 0.0, FRAC_PI_2),
    (0.0, 0.0, -FRAC_PI_2),
    (0.4, 0.0, -FRAC_PI_2),
    (0.0, 0.0, FRAC_PI_2),
    (0.126, 0.0, 0.0),
];

/// Appends the links and joints of a DH chain from `base` to `u`: joint i (named `j{i+1}`,
/// limits `(lower, upper, velocity, effort)` from `limits(i)`) turns about its parent frame's z,
/// then DH's fixed part `Tz(d)·Tx(a)·Rx(α)` follows as a fixed joint; `link(name)` writes link
/// `l{i+1}`. Returns the last frame's name, where the hand attaches.
pub fn dh_chain(
    u: &mut String,
    dh: &[(f64, f64, f64)],
    limits: impl Fn(usize) -> (f64, f64, f64, f64),
    link: impl Fn(&str) -> String,
) -> String {
    let mut parent = "base".to_string();
    for (i, (d, a, alpha)) in dh.iter().enumerate() {
        let child = format!("l{}", i + 1);
        let (lo, hi, vel, effort) = limits(i);
        *u += &link(&child);
        *u += &format!(
            "<joint name=\"j{}\" type=\"revolute\"><parent link=\"{parent}\"/><child link=\"{child}\"/><origin xyz=\"0 0 0\" rpy=\"0 0 0\"/><axis xyz=\"0 0 1\"/><limit lower=\"{lo}\" upper=\"{hi}\" velocity=\"{vel}\" effort=\"{effort}\"/></joint>\n",
            i + 1
        );
        let f = format!("f{}", i + 1);
        *u += &format!("<link name=\"{f}\"/>\n");
        *u += &format!(
            "<joint name=\"{f}_fixed\" type=\"fixed\"><parent link=\"{child}\"/><child link=\"{f}\"/><origin xyz=\"{a} 0 {d}\" rpy=\"{alpha} 0 0\"/></joint>\n"
        );
        parent = f;
    }
    parent
}

/// The joints of the hand (fixed to `parent`, 1 cm out) and of its two fingers (prismatic along
/// the hand's ±y, the right one mimicking the left), and the URDF's closing tag: the part both
/// test arms share after their hand and finger links.
pub fn hand_joints(parent: &str) -> String {
    format!(
        "<joint name=\"hand_fixed\" type=\"fixed\"><parent link=\"{parent}\"/><child link=\"hand\"/><origin xyz=\"0 0 0.01\" rpy=\"0 0 0\"/></joint>\n"
    ) + r#"<joint name="left_joint" type="prismatic"><parent link="hand"/><child link="left"/><origin xyz="0 0 0.03"/><axis xyz="0 1 0"/><limit lower="0" upper="0.03" velocity="0.1" effort="30"/></joint>
<joint name="right_joint" type="prismatic"><parent link="hand"/><child link="right"/><origin xyz="0 0 0.03"/><axis xyz="0 -1 0"/><limit lower="0" upper="0.03" velocity="0.1" effort="30"/><mimic joint="left_joint"/></joint>
</robot>
"#
}

/// An OBJ box from `lo` to `hi`.
fn box_obj(lo: [f64; 3], hi: [f64; 3]) -> String {
    let mut s = String::from("o box\n");
    for k in 0..8 {
        let c = |i: usize| if k >> i & 1 == 0 { lo[i] } else { hi[i] };
        s += &format!("v {} {} {}\n", c(0), c(1), c(2));
    }
    for f in [
        [1, 3, 4, 2],
        [5, 6, 8, 7],
        [1, 2, 6, 5],
        [3, 7, 8, 4],
        [1, 5, 7, 3],
        [2, 4, 8, 6],
    ] {
        s += &format!("f {} {} {} {}\n", f[0], f[1], f[2], f[3]);
    }
    s
}

/// An ASCII STL box from `lo` to `hi` (two triangles a face, outward).
fn box_stl(lo: [f64; 3], hi: [f64; 3]) -> String {
    let v = |k: usize| {
        let c = |i: usize| if k >> i & 1 == 0 { lo[i] } else { hi[i] };
        format!("vertex {} {} {}", c(0), c(1), c(2))
    };
    let mut s = String::from("solid b\n");
    for f in [
        [0, 2, 3, 1],
        [4, 5, 7, 6],
        [0, 1, 5, 4],
        [2, 6, 7, 3],
        [0, 4, 6, 2],
        [1, 3, 7, 5],
    ] {
        for t in [[f[0], f[1], f[2]], [f[0], f[2], f[3]]] {
            s += &format!(
                "facet normal 0 0 0\nouter loop\n{}\n{}\n{}\nendloop\nendfacet\n",
                v(t[0]),
                v(t[1]),
                v(t[2])
            );
        }
    }
    s + "endsolid b\n"
}

const INERTIAL: &str = r#"<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial>"#;

/// Writes the arm's meshes under `dir/my_arm_description/meshes` and its URDF at
/// `dir/urdf/arm.urdf`; returns the URDF path.
fn write_arm(dir: &Path) -> PathBuf {
    let meshes = dir.join("my_arm_description/meshes");
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::create_dir_all(dir.join("urdf")).unwrap();
    std::fs::write(
        meshes.join("link.obj"),
        box_obj([-0.04, -0.04, -0.04], [0.04, 0.04, 0.04]),
    )
    .unwrap();
    // The palm: its front face 4 cm out along the hand's z.
    std::fs::write(
        meshes.join("hand.stl"),
        box_stl([-0.03, -0.06, 0.0], [0.03, 0.06, 0.04]),
    )
    .unwrap();
    // A finger: 1.2 cm thick from its inner face (y = 0) outwards, 5 cm long.
    std::fs::write(
        meshes.join("finger.obj"),
        box_obj([-0.01, 0.0, 0.0], [0.01, 0.012, 0.05]),
    )
    .unwrap();
    let mut u = String::from("<?xml version=\"1.0\"?>\n<robot name=\"dh_arm\">\n");
    let link = |name: &str, mesh: &str| {
        format!(
            "<link name=\"{name}\">{INERTIAL}<visual><geometry><mesh filename=\"{mesh}\"/></geometry></visual><collision><geometry><mesh filename=\"{mesh}\"/></geometry></collision></link>\n"
        )
    };
    u += &link("base", "package://my_arm_description/meshes/link.obj");
    let parent = dh_chain(
        &mut u,
        &DH,
        |_| (-2.9, 2.9, 1.5, 100.0),
        |name| link(name, "../my_arm_description/meshes/link.obj"),
    );
    u += &link("hand", "package://my_arm_description/meshes/hand.stl");
    let finger = "package://my_arm_description/meshes/finger.obj";
    u += &format!(
        "<link name=\"left\">{INERTIAL}<collision><geometry><mesh filename=\"{finger}\"/></geometry></collision></link>\n"
    );
    u += &format!(
        "<link name=\"right\">{INERTIAL}<collision><origin xyz=\"0 0 0\" rpy=\"0 0 3.14159265359\"/><geometry><mesh filename=\"{finger}\"/></geometry></collision></link>\n"
    );
    u += &hand_joints(&parent);
    let path = dir.join("urdf/arm.urdf");
    std::fs::write(&path, u).unwrap();
    path
}

/// A robot file for the arm at `urdf`, with `extra` appended to its `[model]` table.
fn robot_file(dir: &Path, extra: &str) -> PathBuf {
    let text = format!(
        "adapter = \"sim\"\nurdf = \"urdf/arm.urdf\"\n\n[model]\nhand_link = \"hand\"\n\
         finger_joints = [\"left_joint\", \"right_joint\"]\npackage_paths = [\".\"]\n{extra}\n\n\
         [hand_eye]\ntranslation = [0.07, 0.0, 0.0]\nrotation_xyzw = [0, 0, 0.7071068, 0.7071068]\n"
    );
    let p = dir.join("arm.toml");
    std::fs::write(&p, text).unwrap();
    p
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

#[test]
fn a_mesh_arm_loads_with_fk_as_its_dh_parameters_and_a_gripper_measured_from_its_fingers() {
    let dir = tmp("load");
    write_arm(&dir);
    let config = RobotConfig::load(robot_file(&dir, "")).unwrap();
    let m = config.model().unwrap();
    // FK of the URDF equals the DH product at random configurations.
    let mut rng = ssgrasp::rng::Rng::new(3);
    for _ in 0..20 {
        let q: Vec<f32> = (0..7).map(|_| rng.range(-2.5, 2.5)).collect();
        let ours = m.link_pose(&q, "f7").unwrap().cast::<f64>();
        let dh = dh_fk(&q);
        let dp = (ours.translation.vector - dh.translation.vector).norm();
        let dr = ours.rotation.angle_to(&dh.rotation);
        assert!(dp < 1e-5 && dr < 1e-5, "q {q:?}: {dp} m, {dr} rad");
    }
    // Mesh links are convex pieces; the gripper comes from the finger and palm meshes.
    assert!(m
        .link("l3")
        .unwrap()
        .collisions
        .iter()
        .all(|c| matches!(c.shape, ssgrasp::robot::Shape::Convex { .. })));
    let g = m.gripper();
    let near = |a: f32, b: f32| (a - b).abs() < 1e-5;
    assert!(near(g.max_opening, 0.06), "{g:?}");
    assert!(near(g.finger_length, 0.04), "{g:?}");
    assert!(
        near(g.finger_width, 0.02) && near(g.finger_thickness, 0.012),
        "{g:?}"
    );
    assert!(
        near(g.palm_depth, 0.04) && near(g.palm_width, 0.06),
        "{g:?}"
    );
    // The grasp frame: centred between the palm's front (4 cm) and the tips (8 cm).
    let t = m.t_hand_tcp();
    assert!((t.translation.vector - nalgebra::Vector3::new(0.0, 0.0, 0.06)).norm() < 1e-5);
    assert!((t.rotation * nalgebra::Vector3::x() - nalgebra::Vector3::z()).norm() < 1e-5);
    // The mimic finger follows its leader.
    assert_eq!(m.finger_positions_for_width(0.02), [0.01, 0.01]);
    // The camera is the robot file's hand-eye transform from the hand.
    assert!((m.t_hand_cam().translation.vector.x - 0.07).abs() < 1e-6);
    // The home pose points the gripper down at the home position.
    let home = m.tcp_pose(&m.home()).unwrap();
    assert!((home.rotation * nalgebra::Vector3::x()).z < -0.999);
    // A hand-eye given in the flange above the hand (fixed to it) is the same mount.
    let dir2 = tmp("flange");
    write_arm(&dir2);
    let p = robot_file(&dir2, "");
    let text = std::fs::read_to_string(&p).unwrap();
    std::fs::write(
        &p,
        text.replace("[hand_eye]\n", "[hand_eye]\nlink = \"f7\"\n"),
    )
    .unwrap();
    let flange = RobotConfig::load(&p).unwrap().model().unwrap();
    let cam = flange.t_hand_cam().translation.vector;
    assert!(
        (cam.x - 0.07).abs() < 1e-6 && (cam.z + 0.01).abs() < 1e-6,
        "{cam:?}"
    );
    // A stated gripper that agrees passes; a tcp where the closing region is centred passes.
    let ok = RobotConfig::load(robot_file(
        &dir,
        "tcp_offset = [0, 0, 0.06]\ngripper = { max_opening = 0.06, finger_length = 0.04 }",
    ));
    assert!(ok.is_ok(), "{:?}", ok.err());
}

#[test]
fn the_mesh_arm_is_simulated_and_its_mimic_finger_follows() {
    let dir = tmp("sim");
    write_arm(&dir);
    let config = RobotConfig::load(robot_file(&dir, "")).unwrap();
    let model = config.model().unwrap();
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    let sim_config = config.sim_config().unwrap();
    assert_eq!(sim_config.model().source(), model.source());
    let sim = SimRobot::new(w, model.clone(), sim_config).unwrap();
    let mut robot = ssgrasp::sim::cell::behind_safety(sim, &config.safety).unwrap();
    // Both fingers move: the width changes by twice one finger's travel.
    for want in [0.03, 0.05, 0.01] {
        robot.open_gripper(want).unwrap();
        let width = robot.gripper_width().unwrap();
        assert!((width - want).abs() < 2e-3, "width {width} for {want}");
    }
    // A joint move through the safety layer arrives.
    let mut target = model.home();
    target[0] += 0.3;
    robot.move_joints(&target, 10.0).unwrap();
    let q = robot.joint_state().unwrap().positions;
    assert!((q[0] - target[0]).abs() < 0.01, "{q:?}");
}

/// The error of loading the arm's robot file after `edit` replaces `from` by `to` in its URDF.
fn urdf_error(name: &str, from: &str, to: &str, extra: &str) -> String {
    let dir = tmp(name);
    let urdf = write_arm(&dir);
    let text = std::fs::read_to_string(&urdf).unwrap();
    assert!(text.contains(from), "{from}");
    std::fs::write(&urdf, text.replacen(from, to, 1)).unwrap();
    let file = robot_file(&dir, extra);
    match RobotConfig::load(&file) {
        Ok(c) => c.model().unwrap_err().to_string(),
        Err(e) => e.to_string(),
    }
}

#[test]
fn bad_urdfs_are_errors_naming_the_file_and_the_element() {
    let missing = urdf_error("missing", "meshes/hand.stl", "meshes/nothing.stl", "");
    assert!(
        missing.contains("arm.urdf")
            && missing.contains("link `hand`")
            && missing.contains("nothing.stl"),
        "{missing}"
    );
    let dae = urdf_error("dae", "meshes/hand.stl", "meshes/hand.dae", "");
    assert!(dae.contains("hand") && dae.contains("convert"), "{dae}");
    let ply = urdf_error("ply", "meshes/hand.stl", "meshes/hand.ply", "");
    assert!(ply.contains("unknown mesh format"), "{ply}");
    let looped = urdf_error(
        "loop",
        "<parent link=\"base\"/><child link=\"l1\"/>",
        "<parent link=\"l2\"/><child link=\"l1\"/>",
        "",
    );
    assert!(
        looped.contains("arm.urdf") && looped.contains("l1"),
        "{looped}"
    );
    let revolute_finger = urdf_error(
        "finger",
        "<joint name=\"left_joint\" type=\"prismatic\">",
        "<joint name=\"left_joint\" type=\"revolute\">",
        "",
    );
    assert!(
        revolute_finger.contains("left_joint") && revolute_finger.contains("prismatic"),
        "{revolute_finger}"
    );
    let no_hand = urdf_error("nohand", "dh_arm", "dh_arm", "hand_link = \"gripper\"");
    assert!(
        no_hand.contains("hand_link") && no_hand.contains("gripper"),
        "{no_hand}"
    );
    // A gripper that opens 1 m is refused, and one that disagrees with the stated geometry.
    let wide = urdf_error(
        "wide",
        "upper=\"0.03\" velocity=\"0.1\" effort=\"30\"/></joint>\n<joint name=\"right_joint\"",
        "upper=\"0.5\" velocity=\"0.1\" effort=\"30\"/></joint>\n<joint name=\"right_joint\"",
        "",
    );
    assert!(wide.contains("opens"), "{wide}");
    let stated = urdf_error(
        "stated",
        "dh_arm",
        "dh_arm",
        "gripper = { max_opening = 0.08 }",
    );
    assert!(
        stated.contains("gripper.max_opening") && stated.contains("0.0600"),
        "{stated}"
    );
    let tcp = urdf_error("tcp", "dh_arm", "dh_arm", "tcp_offset = [0, 0, 0.08]");
    assert!(
        tcp.contains("tcp_offset") && tcp.contains("0.0600"),
        "{tcp}"
    );
    // With j7 fixed the chain is a 6-DOF arm (`six_dof` tests one of its own, and that five
    // joints are refused).
    let dir = tmp("five");
    let urdf = write_arm(&dir);
    let text = std::fs::read_to_string(&urdf).unwrap();
    let fixed = |t: &str, j: &str| {
        t.replacen(
            &format!("<joint name=\"{j}\" type=\"revolute\">"),
            &format!("<joint name=\"{j}\" type=\"fixed\">"),
            1,
        )
    };
    let six = fixed(&text, "j7");
    std::fs::write(&urdf, &six).unwrap();
    let m = RobotConfig::load(robot_file(&dir, "")).and_then(|c| c.model());
    assert_eq!(m.map(|m| m.dof()).ok(), Some(6));
}

#[test]
fn the_default_arm_measures_as_the_default_gripper() {
    let m = RobotModel::default_arm();
    assert_eq!(
        format!("{:.5?}", m.gripper()),
        format!("{:.5?}", ssgrasp::robot::GripperGeometry::default())
    );
    let c = SimRobotConfig::default();
    assert_eq!(c.open_force(&m), 40.0);
}
