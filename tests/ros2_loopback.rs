//! The live ROS 2 adapter (feature `ros2`) against fake arms on loopback, each playing a
//! ros2_control robot (joint_trajectory_controller topic, forward_command_controller gripper,
//! joint_state_broadcaster, depth camera) that the adapter drives from a robot file through the
//! safety layer: one on RustDDS in this process, one on Cyclone DDS in a Python process
//! (`tests/peers/cyclone_fake_arm.py`, the `cyclonedds` package from PyPI). Every participant
//! is localhost-only, and a test checks that such a participant sends nothing through another
//! interface.
//!
//! `cargo test --release --features ros2 --test ros2_loopback` (the Cyclone test needs
//! `pip install cyclonedds`; with `SSGRASP_REQUIRE_CYCLONEDDS=1`, as in CI, its absence fails).

use ros2_client::qos::History;
use ros2_client::{
    MessageTypeName, Name, Node, NodeName, NodeOptions, Publisher, QosProfile, Subscription,
};
use ssgrasp::error::Error;
use ssgrasp::hardware::discovery::{local_interfaces, participant, DiscoveryRange};
use ssgrasp::hardware::ros2::now_s;
use ssgrasp::hardware::Robot;
use ssgrasp::math::Iso3;
use ssgrasp::robot::RobotModel;
use ssgrasp::robot_file::RobotConfig;
use ssgrasp::ros::msgs::{
    CameraInfo, Float64MultiArray, Header, Image, JointStateMsg, JointTrajectoryMsg, Time,
};
use std::io::{BufRead, BufReader, Write};
use std::net::{IpAddr, Ipv4Addr, SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The built-in arm's joint count.
const DOF: usize = 7;

/// Width at which the fake gripper's fingers stall on an object (m).
const OBJECT_WIDTH: f32 = 0.03;
/// Fake depth camera: 32×24, 0.5 m everywhere but pixel 0 (no return).
const W: u32 = 32;
const H: u32 = 24;

/// One trajectory point as a fake arm received it.
#[derive(Clone, Debug)]
struct Point {
    t: f64,
    positions: Vec<f64>,
    velocities: Vec<f64>,
}

/// One trajectory as a fake arm received it.
#[derive(Clone, Debug)]
struct Traj {
    joint_names: Vec<String>,
    points: Vec<Point>,
}

impl From<&JointTrajectoryMsg> for Traj {
    fn from(m: &JointTrajectoryMsg) -> Self {
        Traj {
            joint_names: m.joint_names.clone(),
            points: m
                .points
                .iter()
                .map(|p| Point {
                    t: p.time_from_start.secs(),
                    positions: p.positions.clone(),
                    velocities: p.velocities.clone(),
                })
                .collect(),
        }
    }
}

/// Commands a fake arm received.
#[derive(Default)]
struct Seen {
    trajectories: Vec<Traj>,
    /// Finger positions of each gripper command.
    gripper: Vec<Vec<f64>>,
}

/// A fake arm: what it received, and a switch that makes it stuck.
trait FakeArm {
    fn seen(&self) -> std::sync::MutexGuard<'_, Seen>;
    /// Ignore trajectories from now on (a stuck arm), except a stop.
    fn freeze(&self);
}

/// The fake arm on RustDDS, in this process.
struct RustFake {
    seen: Arc<Mutex<Seen>>,
    freeze: Arc<AtomicBool>,
    quit: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl FakeArm for RustFake {
    fn seen(&self) -> std::sync::MutexGuard<'_, Seen> {
        self.seen.lock().unwrap()
    }
    fn freeze(&self) {
        self.freeze.store(true, Ordering::SeqCst);
    }
}

impl Drop for RustFake {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::SeqCst);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn topic(node: &Node, name: &str, pkg: &str, ty: &str) -> ros2_client::dds::rustdds::Topic {
    node.create_topic(
        &Name::parse(name).unwrap(),
        MessageTypeName::new(pkg, ty),
        // A depth of 1 would let the second of two back-to-back messages (arm, then fingers)
        // replace the first before RustDDS sends it.
        &QosProfile::publisher_default().history(History::KeepLast { depth: 64 }),
    )
    .unwrap()
}

/// Linear motion from `from` (at `t0`) through the trajectory's points.
struct Motion {
    t0: f64,
    from: Vec<f64>,
    points: Vec<(f64, Vec<f64>)>,
}

impl Motion {
    fn at(&self, t: f64) -> Vec<f64> {
        let dt = t - self.t0;
        let (mut pt, mut pq) = (0.0, &self.from);
        for (ti, qi) in &self.points {
            if dt < *ti {
                let s = ((dt - pt) / (ti - pt)).clamp(0.0, 1.0);
                return pq.iter().zip(qi).map(|(a, b)| a + s * (b - a)).collect();
            }
            (pt, pq) = (*ti, qi);
        }
        pq.clone()
    }
}

/// Starts the RustDDS fake arm node on `domain`, localhost-only, with topics under `ns`.
fn start_rust_fake(domain: u16, ns: &str, model: &RobotModel) -> RustFake {
    let ctx = participant(domain, &DiscoveryRange::localhost()).unwrap();
    let mut node = ctx
        .new_node(NodeName::new("/", "fake_arm").unwrap(), NodeOptions::new())
        .unwrap();
    let t_traj = topic(
        &node,
        &format!("{ns}/arm_controller/joint_trajectory"),
        "trajectory_msgs",
        "JointTrajectory",
    );
    let t_grip = topic(
        &node,
        &format!("{ns}/gripper_controller/commands"),
        "std_msgs",
        "Float64MultiArray",
    );
    let t_js = topic(
        &node,
        &format!("{ns}/joint_states"),
        "sensor_msgs",
        "JointState",
    );
    let t_img = topic(&node, &format!("{ns}/camera/depth"), "sensor_msgs", "Image");
    let t_info = topic(
        &node,
        &format!("{ns}/camera/info"),
        "sensor_msgs",
        "CameraInfo",
    );
    let traj: Subscription<JointTrajectoryMsg> = node.create_subscription(&t_traj, None).unwrap();
    let grip: Subscription<Float64MultiArray> = node.create_subscription(&t_grip, None).unwrap();
    let js: Publisher<JointStateMsg> = node.create_publisher(&t_js, None).unwrap();
    let img: Publisher<Image> = node.create_publisher(&t_img, None).unwrap();
    let info: Publisher<CameraInfo> = node.create_publisher(&t_info, None).unwrap();
    let seen = Arc::new(Mutex::new(Seen::default()));
    let freeze = Arc::new(AtomicBool::new(false));
    let quit = Arc::new(AtomicBool::new(false));
    let arm_names = model.arm_joint_names();
    let finger_names: Vec<String> = model
        .finger_joints()
        .iter()
        .map(|j| j.name.clone())
        .collect();
    let home: Vec<f64> = model.home().iter().map(|&v| v as f64).collect();
    let open = model.open_finger_positions();
    let stall = model.finger_positions_for_width(OBJECT_WIDTH);
    let thread = {
        let (seen, freeze, quit) = (seen.clone(), freeze.clone(), quit.clone());
        std::thread::spawn(move || {
            let _node = node;
            let mut motion = Motion {
                t0: now_s(),
                from: home.clone(),
                points: vec![],
            };
            let mut fingers = [open[0] as f64, open[1] as f64];
            let mut finger_goal = fingers;
            let (mut last_js, mut last_img) = (0.0, 0.0);
            let mut last_tick = now_s();
            while !quit.load(Ordering::SeqCst) {
                let now = now_s();
                while let Ok(Some((m, _))) = traj.take() {
                    let q = motion.at(now);
                    if !freeze.load(Ordering::SeqCst) || m.points.is_empty() {
                        motion = Motion {
                            t0: now,
                            from: q,
                            points: m
                                .points
                                .iter()
                                .map(|p| (p.time_from_start.secs(), p.positions.clone()))
                                .collect(),
                        };
                    }
                    seen.lock().unwrap().trajectories.push(Traj::from(&m));
                }
                while let Ok(Some((m, _))) = grip.take() {
                    finger_goal = [m.data[0], m.data[1]];
                    seen.lock().unwrap().gripper.push(m.data.clone());
                }
                // Fingers at 0.1 m/s each, stopped by the object when closing past it.
                let step = 0.1 * (now - last_tick);
                last_tick = now;
                for i in 0..2 {
                    let d = (finger_goal[i] - fingers[i]).clamp(-step, step);
                    fingers[i] = (fingers[i] + d).max(if finger_goal[i] < stall[i] as f64 {
                        stall[i] as f64
                    } else {
                        f64::MIN
                    });
                }
                let stamp = Time::from_secs(now);
                if now - last_js >= 0.01 {
                    last_js = now;
                    // The arm and the gripper publish separately (merged by name).
                    let q = motion.at(now);
                    let _ = js.publish(JointStateMsg {
                        header: Header {
                            stamp,
                            frame_id: String::new(),
                        },
                        name: arm_names.clone(),
                        position: q,
                        velocity: vec![],
                        effort: vec![],
                    });
                    let _ = js.publish(JointStateMsg {
                        header: Header {
                            stamp,
                            frame_id: String::new(),
                        },
                        name: finger_names.clone(),
                        position: fingers.to_vec(),
                        velocity: vec![],
                        effort: vec![],
                    });
                }
                if now - last_img >= 1.0 / 30.0 {
                    last_img = now;
                    let header = Header {
                        stamp,
                        frame_id: "camera_optical".into(),
                    };
                    let mut k = [0.0; 9];
                    (k[0], k[2], k[4], k[5], k[8]) = (27.0, 15.5, 27.0, 11.5, 1.0);
                    let _ = info.publish(CameraInfo {
                        header: header.clone(),
                        height: H,
                        width: W,
                        distortion_model: "plumb_bob".into(),
                        d: vec![0.0; 5],
                        k,
                        ..Default::default()
                    });
                    let mut data: Vec<u8> = (0..W * H).flat_map(|_| 500u16.to_le_bytes()).collect();
                    data[0] = 0;
                    data[1] = 0;
                    let _ = img.publish(Image {
                        header,
                        height: H,
                        width: W,
                        encoding: "16UC1".into(),
                        is_bigendian: 0,
                        step: W * 2,
                        data,
                    });
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        })
    };
    RustFake {
        seen,
        freeze,
        quit,
        thread: Some(thread),
    }
}

fn robot_file(domain: u16, ns: &str) -> String {
    format!(
        r#"adapter = "ros2"
[safety]
velocity_scale = 0.5
max_joint_step = 1.0
[topics]
domain_id = {domain}
interfaces = ["lo"]
node_name = "ssgrasp_loopback"
joint_states = "{ns}/joint_states"
trajectory = "{ns}/arm_controller/joint_trajectory"
gripper_command = "{ns}/gripper_controller/commands"
depth = "{ns}/camera/depth"
camera_info = "{ns}/camera/info"
connect_timeout_s = 30.0
joint_tolerance = 0.002
"#
    )
}

fn close(a: &[f32], b: &[f32], tol: f32) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() <= tol)
}

/// Drives `fake` (on `domain`, topics under `ns`) through the adapter and checks what it
/// received: joint states, a joint move, a capture, a refusal, pose and linear moves, the
/// gripper, and the stop of a move that times out.
fn drive(fake: &dyn FakeArm, domain: u16, ns: &str, model: &RobotModel) {
    let config =
        RobotConfig::from_toml_str(&robot_file(domain, ns), Path::new("loopback.toml")).unwrap();
    let t_connect = Instant::now();
    let mut robot = config.open(None).unwrap_or_else(|e| panic!("connect: {e}"));
    eprintln!("connected in {:.2} s", t_connect.elapsed().as_secs_f64());
    let limits = robot.limits().clone();

    // Joint states come in, merged from the arm's and the gripper's messages.
    let home = model.home();
    let s = robot.joint_state().unwrap();
    assert_eq!(s.names, model.arm_joint_names());
    assert!(
        close(&s.positions, &home, 1e-5),
        "{:?} vs {home:?}",
        s.positions
    );
    assert!((robot.gripper_width().unwrap() - model.max_opening()).abs() < 1e-4);

    // A joint move: one rest-to-rest point timed within the limits, arrived on /joint_states.
    let mut target = home;
    target[0] += 0.2;
    target[3] -= 0.1;
    robot.move_joints(&target, 5.0).unwrap_or_else(|e| {
        panic!(
            "{e}; the fake received {} trajectories",
            fake.seen().trajectories.len()
        )
    });
    let s = robot.joint_state().unwrap();
    assert!(close(&s.positions, &target, 0.002), "{:?}", s.positions);
    {
        let seen = fake.seen();
        assert_eq!(seen.trajectories.len(), 1);
        let m = &seen.trajectories[0];
        assert_eq!(m.joint_names, model.arm_joint_names());
        assert_eq!(m.points.len(), 1);
        let p = &m.points[0];
        assert!(close(
            &p.positions.iter().map(|&v| v as f32).collect::<Vec<_>>(),
            &target,
            1e-6
        ));
        let min = limits.min_duration(&home, &target).0 as f64;
        assert!(p.t >= min - 1e-6, "{} < {min}", p.t);
        assert!(p.velocities.iter().all(|v| *v == 0.0));
    }

    // A capture: the image after the call, posed by FK(joints) × hand-eye.
    let f = robot.capture().unwrap();
    assert_eq!((f.intrinsics.width, f.intrinsics.height), (W, H));
    assert_eq!(f.intrinsics.fx, 27.0);
    assert_eq!(f.depth[0], 0.0);
    assert!(f.depth[1..].iter().all(|d| (d - 0.5).abs() < 1e-6));
    let want = model.camera_pose(&f.joints).unwrap();
    assert!((f.t_world_cam.translation.vector - want.translation.vector).norm() < 1e-6);
    assert!(close(&f.joints, &target, 0.002));
    assert!((f.timestamp - now_s()).abs() < 5.0);

    // A refused command never reaches the arm.
    let mut bad = target;
    bad[1] = limits.upper[1] + 0.1;
    match robot.move_joints(&bad, 5.0) {
        Err(Error::Limit { joint, .. }) => assert_eq!(joint, limits.joint_names[1]),
        other => panic!("{other:?}"),
    }
    assert_eq!(fake.seen().trajectories.len(), 1);

    // Pose and linear moves.
    let tcp = robot.tcp_pose().unwrap();
    let down = Iso3::translation(0.0, 0.0, -0.03) * tcp;
    robot.move_pose(&down, 5.0).unwrap_or_else(|e| {
        panic!(
            "{e}; the fake received {} trajectories",
            fake.seen().trajectories.len()
        )
    });
    let got = robot.tcp_pose().unwrap();
    assert!((got.translation.vector - down.translation.vector).norm() < 0.002);
    let side = Iso3::translation(0.02, 0.0, 0.0) * got;
    robot.move_linear(&side, 0.05, 5.0).unwrap_or_else(|e| {
        panic!(
            "{e}; the fake received {} trajectories",
            fake.seen().trajectories.len()
        )
    });
    let got = robot.tcp_pose().unwrap();
    assert!((got.translation.vector - side.translation.vector).norm() < 0.002);
    {
        let seen = fake.seen();
        let line = seen.trajectories.last().unwrap();
        assert!(line.points.len() >= 4, "{} waypoints", line.points.len());
        assert!(line.points.windows(2).all(|w| w[1].t > w[0].t));
        // 2 cm at 0.05 m/s: at least 0.4 s.
        assert!(line.points.last().unwrap().t >= 0.4 - 1e-6);
    }

    // Gripper: positions for the width; closing stalls on the object.
    robot.open_gripper(0.06).unwrap();
    assert!((robot.gripper_width().unwrap() - 0.06).abs() < 0.002);
    let w = robot.close_gripper(20.0).unwrap();
    assert!((w - OBJECT_WIDTH).abs() < 0.002, "stalled at {w}");
    {
        let seen = fake.seen();
        let open = model.finger_positions_for_width(0.06);
        assert_eq!(seen.gripper.len(), 2);
        assert!(close(
            &seen.gripper[0]
                .iter()
                .map(|&v| v as f32)
                .collect::<Vec<_>>(),
            &open,
            1e-6
        ));
    }
    assert!(matches!(
        robot.close_gripper(500.0),
        Err(Error::Limit { .. })
    ));
    assert_eq!(fake.seen().gripper.len(), 2);

    // A stuck arm: the move times out and the adapter stops it (an empty trajectory).
    fake.freeze();
    let n = fake.seen().trajectories.len();
    let q = robot.joint_state().unwrap().positions;
    let mut t2 = [0.0; DOF];
    t2.copy_from_slice(&q);
    t2[6] += 0.3;
    let e = robot.move_joints(&t2, 1.5).unwrap_err();
    assert!(matches!(e, Error::Timeout(_)), "{e}");
    assert!(e.to_string().contains(&limits.joint_names[6]), "{e}");
    // The stop message is in flight: wait for it to arrive (at most 2 s).
    let t = Instant::now();
    while fake.seen().trajectories.len() < n + 2 && t.elapsed().as_secs() < 2 {
        std::thread::sleep(Duration::from_millis(10));
    }
    let seen = fake.seen();
    assert_eq!(seen.trajectories.len(), n + 2);
    assert!(seen.trajectories[n + 1].points.is_empty());
    let stats = robot.stats();
    assert_eq!(stats.refused, 2);
    eprintln!(
        "{} commands passed, {} refused",
        stats.passed, stats.refused
    );
}

#[test]
fn live_adapter_drives_a_rustdds_fake_arm_on_loopback() {
    let pid = std::process::id();
    let domain = (100 + pid % 40) as u16;
    let ns = format!("/loop{pid}");
    let model = RobotModel::default_arm();
    let fake = start_rust_fake(domain, &ns, &model);
    drive(&fake, domain, &ns, &model);
}

/// The fake arm on Cyclone DDS, a Python process.
struct CycloneFake {
    seen: Arc<Mutex<Seen>>,
    child: Child,
    stdin: Mutex<ChildStdin>,
    _config: tempdir::Dir,
}

/// A folder removed on drop.
mod tempdir {
    pub struct Dir(pub std::path::PathBuf);
    impl Drop for Dir {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

impl FakeArm for CycloneFake {
    fn seen(&self) -> std::sync::MutexGuard<'_, Seen> {
        self.seen.lock().unwrap()
    }
    fn freeze(&self) {
        let mut i = self.stdin.lock().unwrap();
        writeln!(i, "freeze").unwrap();
        i.flush().unwrap();
    }
}

impl Drop for CycloneFake {
    fn drop(&mut self) {
        if let Ok(mut i) = self.stdin.lock() {
            let _ = writeln!(i, "quit");
            let _ = i.flush();
        }
        let t = Instant::now();
        while t.elapsed() < Duration::from_secs(5) {
            if let Ok(Some(_)) = self.child.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Cyclone DDS pinned to the loopback interface: no multicast, unicast discovery of 127.0.0.1.
const CYCLONE_LOOPBACK: &str = r#"<CycloneDDS><Domain Id="any">
  <General><Interfaces><NetworkInterface name="lo"/></Interfaces>
    <AllowMulticast>false</AllowMulticast></General>
  <Discovery><ParticipantIndex>auto</ParticipantIndex>
    <Peers><Peer Address="127.0.0.1"/></Peers></Discovery>
</Domain></CycloneDDS>"#;

/// Whether `python3` can import cyclonedds; its absence fails when the environment requires it.
fn cyclonedds_available() -> bool {
    let ok = Command::new("python3")
        .args(["-c", "import cyclonedds.domain"])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var("SSGRASP_REQUIRE_CYCLONEDDS").as_deref() != Ok("1"),
            "SSGRASP_REQUIRE_CYCLONEDDS=1 but `python3 -c 'import cyclonedds'` fails \
             (pip install cyclonedds)"
        );
    }
    ok
}

/// Starts `tests/peers/cyclone_fake_arm.py` on `domain` with topics under `ns`; waits for it
/// to be ready.
fn start_cyclone_fake(domain: u16, ns: &str, model: &RobotModel) -> CycloneFake {
    let dir = std::env::temp_dir().join(format!("ssgrasp_cyclone_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let dir = tempdir::Dir(dir);
    let xml = dir.0.join("cyclonedds.xml");
    std::fs::write(&xml, CYCLONE_LOOPBACK).unwrap();
    let f = |v: &[f32]| v.iter().map(|&x| x as f64).collect::<Vec<f64>>();
    let config = serde_json::json!({
        "domain": domain,
        "ns": ns,
        "arm_names": model.arm_joint_names(),
        "finger_names": model.finger_joints().iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "home": f(&model.home()),
        "open": f(&model.open_finger_positions()),
        "stall": f(&model.finger_positions_for_width(OBJECT_WIDTH)),
        "width": W,
        "height": H,
    });
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/peers/cyclone_fake_arm.py");
    let mut child = Command::new("python3")
        .arg(&script)
        .arg(config.to_string())
        .env("CYCLONEDDS_URI", format!("file://{}", xml.display()))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("{}: {e}", script.display()));
    let stdin = child.stdin.take().unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    match lines.next() {
        Some(Ok(l)) if l == "\"ready\"" => {}
        other => panic!("{}: not ready: {other:?}", script.display()),
    }
    let seen = Arc::new(Mutex::new(Seen::default()));
    {
        let seen = seen.clone();
        std::thread::spawn(move || {
            for line in lines.map_while(|l| l.ok()) {
                let v: serde_json::Value = serde_json::from_str(&line)
                    .unwrap_or_else(|e| panic!("fake arm printed {line:?}: {e}"));
                let floats = |v: &serde_json::Value| -> Vec<f64> {
                    v.as_array()
                        .unwrap()
                        .iter()
                        .map(|x| x.as_f64().unwrap())
                        .collect()
                };
                let mut s = seen.lock().unwrap();
                if let Some(t) = v.get("traj") {
                    s.trajectories.push(Traj {
                        joint_names: t["joint_names"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|n| n.as_str().unwrap().to_string())
                            .collect(),
                        points: t["points"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .map(|p| Point {
                                t: p["t"].as_f64().unwrap(),
                                positions: floats(&p["positions"]),
                                velocities: floats(&p["velocities"]),
                            })
                            .collect(),
                    });
                } else if let Some(g) = v.get("grip") {
                    s.gripper.push(floats(g));
                }
            }
        });
    }
    CycloneFake {
        seen,
        child,
        stdin: Mutex::new(stdin),
        _config: dir,
    }
}

#[test]
fn live_adapter_drives_a_cyclone_dds_fake_arm_on_loopback() {
    if !cyclonedds_available() {
        eprintln!(
            "SKIPPED: the Python package cyclonedds is not installed (pip install cyclonedds)"
        );
        return;
    }
    let pid = std::process::id();
    let domain = (140 + pid % 40) as u16;
    let ns = format!("/cyclone{pid}");
    let model = RobotModel::default_arm();
    let fake = start_cyclone_fake(domain, &ns, &model);
    drive(&fake, domain, &ns, &model);
}

/// This machine's IPv4 addresses other than loopback.
fn lan_addresses() -> Vec<Ipv4Addr> {
    let lan: Vec<Ipv4Addr> = local_interfaces()
        .into_iter()
        .filter_map(|i| match i.ip {
            IpAddr::V4(ip) if !ip.is_loopback() => Some(ip),
            _ => None,
        })
        .collect();
    assert!(
        !lan.is_empty(),
        "this check needs a non-loopback IPv4 interface to listen on: {:?}",
        local_interfaces()
    );
    lan
}

/// DDS discovery multicast: group and the well-known port of `domain`.
fn spdp_group(domain: u16) -> SocketAddr {
    SocketAddr::from(([239, 255, 0, 1], 7400 + 250 * domain))
}

/// Datagrams to the SPDP group of `domain` received over `secs` seconds through this
/// machine's interfaces other than loopback: the senders' addresses.
fn spdp_heard_off_loopback(domain: u16, secs: f64) -> Vec<SocketAddr> {
    use socket2::{Domain, Protocol, Socket, Type};
    let group = spdp_group(domain);
    let s = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).unwrap();
    s.set_reuse_address(true).unwrap();
    s.set_reuse_port(true).unwrap();
    s.bind(&SocketAddr::from(([0, 0, 0, 0], group.port())).into())
        .unwrap();
    let u: UdpSocket = s.into();
    let IpAddr::V4(g) = group.ip() else {
        unreachable!()
    };
    for ip in &lan_addresses() {
        u.join_multicast_v4(&g, ip).unwrap();
    }
    u.set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let (mut heard, mut buf) = (vec![], vec![0u8; 65536]);
    let t = Instant::now();
    while t.elapsed().as_secs_f64() < secs {
        if let Ok((_, from)) = u.recv_from(&mut buf) {
            heard.push(from);
        }
    }
    heard
}

/// Sends a datagram to the SPDP group of `domain` through a LAN interface every 0.2 s for
/// `secs` seconds, with TTL 0: delivered to this machine's listeners, never put on the wire.
fn probe_off_loopback(domain: u16, secs: f64) -> std::thread::JoinHandle<()> {
    let ip = lan_addresses()[0];
    std::thread::spawn(move || {
        let u = UdpSocket::bind(SocketAddr::from((ip, 0))).unwrap();
        u.set_multicast_ttl_v4(0).unwrap();
        u.set_multicast_loop_v4(true).unwrap();
        let t = Instant::now();
        while t.elapsed().as_secs_f64() < secs {
            let _ = u.send_to(b"probe", spdp_group(domain));
            std::thread::sleep(Duration::from_millis(200));
        }
    })
}

#[test]
fn a_localhost_only_participant_sends_nothing_through_other_interfaces() {
    let pid = std::process::id();
    let domain = 180 + (pid % 40) as u16;
    // The listener hears what is sent to the group through a LAN interface (a local probe that
    // never leaves this machine stands in for a participant on every interface).
    let probe = probe_off_loopback(domain, 1.5);
    let heard = spdp_heard_off_loopback(domain, 2.0);
    probe.join().unwrap();
    assert!(
        !heard.is_empty() && heard.iter().all(|a| !a.ip().is_loopback()),
        "the listener did not hear the probe: {heard:?}"
    );
    // A localhost-only participant, as the adapter makes it for `interfaces = ["lo"]`.
    let range = ssgrasp::hardware::discovery::discovery_range(
        &["lo".into()],
        |_| None,
        &local_interfaces(),
    )
    .unwrap();
    assert_eq!(range, DiscoveryRange::localhost());
    let local = participant(domain, &range).unwrap();
    let heard = spdp_heard_off_loopback(domain, 6.0);
    drop(local);
    assert!(heard.is_empty(), "heard off loopback: {heard:?}");
}

#[test]
fn connect_names_what_is_missing() {
    let pid = std::process::id();
    let domain = (220 + pid % 10) as u16;
    let mut text = robot_file(domain, &format!("/nobody{pid}"));
    text = text.replace("connect_timeout_s = 30.0", "connect_timeout_s = 1.0");
    let config = RobotConfig::from_toml_str(&text, Path::new("nobody.toml")).unwrap();
    let e = config
        .open(None)
        .err()
        .expect("no robot on this domain")
        .to_string();
    assert!(
        e.contains("joint_states") && e.contains("camera/info") && e.contains("ROS_DOMAIN_ID"),
        "{e}"
    );
}
