//! Importing recorded ROS 2 sessions (MCAP bags written by the independent Python `mcap` and
//! `mcap-ros2-support` packages, see `tests/fixtures/make_bags.py`) into capture directories.
//!
//! Fixtures (regenerate with `cargo test --release --test bag -- --ignored make_sim_session`,
//! then `~/bagvenv/bin/python tests/fixtures/make_bags.py`):
//! - `sim_session/`: a simulated session (SimRobot, 64×48 depth) as captures: the expected output.
//! - `session.mcap` / `session_lz4.mcap` / `session_zstd.mcap`: that session recorded as a bag
//!   (16UC1 depth, camera info, joint states and TF at 25 Hz + static TF), chunks
//!   uncompressed / lz4 / zstd.
//! - `messy.mcap` (lz4 chunks) + `messy_expected.json`: a moving arm with 32FC1 depth, messages stored out of
//!   order, joint states and TF dropped around two frames, one image lost and one duplicated, a
//!   gripper-only JointState publisher and reordered joint names; expected poses from the
//!   script's own forward kinematics of the URDF.

use ssgrasp::camera::{Captures, Intrinsics};
use ssgrasp::hardware::Robot;
use ssgrasp::math::{iso_from_rows, Iso3};
use ssgrasp::robot::RobotModel;
use ssgrasp::ros::bag::{import_bag, read_session, ImportOptions, MatchMode, PoseSource};
use std::path::{Path, PathBuf};

use ssgrasp::cli::import_bag;

/// The committed fixtures folder.
pub(super) fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-bag-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Translation (m) and rotation (rad) between two poses.
pub(super) fn pose_error(a: &Iso3, b: &Iso3) -> (f32, f32) {
    (
        (a.translation.vector - b.translation.vector).norm(),
        a.rotation.angle_to(&b.rotation),
    )
}

/// Writes `tests/fixtures/sim_session/`: a SimRobot at 64×48 looking at a cube on the table
/// from six arm configurations.
#[test]
#[ignore = "regenerates a fixture"]
fn make_sim_session() {
    use rapier3d::parry::shape::SharedShape;
    use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig};
    use ssgrasp::sim::world::{PhysicsParams, World};
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    w.add_object(
        1,
        "cube",
        SharedShape::cuboid(0.03, 0.03, 0.03),
        &Iso3::translation(0.6, 0.05, 0.03),
        0.05,
        0.5,
    )
    .unwrap();
    w.settle(1.0);
    let config = SimRobotConfig {
        intrinsics: Intrinsics {
            width: 64,
            height: 48,
            fx: 54.0,
            fy: 54.0,
            cx: 31.5,
            cy: 23.5,
        },
        ..SimRobotConfig::default()
    };
    let mut r = SimRobot::new(w, RobotModel::default_arm(), config).unwrap();
    let home = r.model.home();
    let deltas: [[f32; 7]; 6] = [
        [0.0; 7],
        [0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-0.3, 0.1, 0.0, 0.1, 0.0, 0.0, 0.2],
        [0.0, -0.15, 0.2, -0.1, 0.1, 0.1, 0.0],
        [0.2, 0.15, -0.1, 0.15, -0.1, -0.1, -0.3],
        [-0.15, 0.05, 0.1, 0.2, 0.2, -0.2, 0.1],
    ];
    let mut frames = vec![];
    for d in deltas {
        let q: Vec<f32> = home.iter().zip(d).map(|(h, d)| h + d).collect();
        r.move_joints(&q, 10.0).unwrap();
        r.wait(0.5).unwrap();
        frames.push(r.capture().unwrap());
    }
    let dir = fixtures().join("sim_session");
    let _ = std::fs::remove_dir_all(&dir);
    ssgrasp::camera::capture_io::write_captures(&dir, &frames).unwrap();
}

#[test]
fn session_bag_reproduces_the_simulated_captures() {
    let want = Captures::load(fixtures().join("sim_session")).unwrap();
    let model = RobotModel::default_arm();
    for (bag, source) in [
        ("session.mcap", PoseSource::Joints),
        ("session.mcap", PoseSource::Tf),
        ("session_lz4.mcap", PoseSource::Auto),
        ("session_zstd.mcap", PoseSource::Auto),
    ] {
        let out = tmp(&format!("{bag}-{source:?}"));
        let opts = ImportOptions {
            pose_source: source,
            ..ImportOptions::default()
        };
        let r = import_bag(&fixtures().join(bag), &out, &model, &opts, false).unwrap();
        assert_eq!(r.images, want.frames.len(), "{bag}");
        assert_eq!(r.frames, want.frames.len(), "{bag}");
        assert!(r.unmatched.is_empty() && r.rejected.is_empty(), "{r:?}");
        for codec in ["lz4", "zstd"] {
            if bag.contains(codec) {
                assert!(
                    r.chunks.get(codec).copied().unwrap_or(0) > 1 && r.chunks.len() == 1,
                    "{bag}: {:?}",
                    r.chunks
                );
            }
        }
        let got = Captures::load(&out).unwrap();
        assert_eq!(got.intrinsics, want.intrinsics);
        assert_eq!(got.frames.len(), want.frames.len());
        for (g, w) in got.frames.iter().zip(&want.frames) {
            let (dp, dr) = pose_error(&g.t_world_cam, &w.t_world_cam);
            assert!(
                dp < 1e-4 && dr < 1e-4,
                "{bag} {source:?}: pose off by {dp} m / {dr} rad"
            );
            assert!((g.timestamp - w.timestamp).abs() < 1e-6);
            assert_eq!(g.depth, w.depth, "{bag}: depth differs");
            if source != PoseSource::Tf {
                for (a, b) in g.joints.iter().zip(&w.joints) {
                    assert!((a - b).abs() < 1e-6);
                }
            }
        }
        assert!(out.join("import_report.json").exists());
        std::fs::remove_dir_all(&out).unwrap();
    }
}

/// The zstd bag with its chunks' compression renamed, or one compressed byte flipped.
fn patched_zstd_bag(name: &str, patch: impl FnOnce(&mut Vec<u8>)) -> PathBuf {
    let mut bytes = std::fs::read(fixtures().join("session_zstd.mcap")).unwrap();
    patch(&mut bytes);
    let p = tmp(name).with_extension("mcap");
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn unknown_and_corrupt_chunks_are_named_in_the_error() {
    const TAG: &[u8] = b"\x04\x00\x00\x00zstd";
    let renamed = patched_zstd_bag("brot", |b| {
        let i = b.windows(TAG.len()).position(|w| w == TAG).unwrap();
        b[i + 4..i + 8].copy_from_slice(b"brot");
    });
    let model = RobotModel::default_arm();
    let e = read_session(&renamed, &model, &ImportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("brot.mcap") && e.contains("`brot`") && e.contains("not supported"),
        "{e}"
    );
    // A byte in the middle of the first chunk's compressed data (its length follows the tag).
    let corrupt = patched_zstd_bag("corrupt", |b| {
        let i = b.windows(TAG.len()).position(|w| w == TAG).unwrap() + TAG.len();
        let n = u64::from_le_bytes(b[i..i + 8].try_into().unwrap()) as usize;
        b[i + 8 + n / 2] ^= 0x5a;
    });
    let e = read_session(&corrupt, &model, &ImportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("corrupt.mcap") && (e.contains("zstd chunk") || e.contains("CRC")),
        "{e}"
    );
    for p in [renamed, corrupt] {
        std::fs::remove_file(p).unwrap();
    }
}

#[derive(serde::Deserialize)]
struct Expected {
    tolerance_ms: f64,
    images_written: usize,
    frames: Vec<ExpectedFrame>,
    unmatched_stamps: Vec<f64>,
    duplicate_stamps: Vec<f64>,
}

#[derive(serde::Deserialize)]
struct ExpectedFrame {
    stamp: f64,
    #[serde(rename = "T_world_cam")]
    t_world_cam: [[f32; 4]; 4],
    joints: Vec<f32>,
    depth_mm_sum: u64,
    depth_zeros: usize,
    depth_mm_row10: Vec<u16>,
}

fn expected() -> Expected {
    let text = std::fs::read_to_string(fixtures().join("messy_expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

#[test]
fn messy_bag_matches_interpolates_and_reports_what_it_discarded() {
    let exp = expected();
    let model = RobotModel::default_arm();
    for source in [PoseSource::Joints, PoseSource::Tf] {
        let out = tmp(&format!("messy-{source:?}"));
        let opts = ImportOptions {
            tolerance_s: exp.tolerance_ms * 1e-3,
            pose_source: source,
            ..ImportOptions::default()
        };
        let r = import_bag(&fixtures().join("messy.mcap"), &out, &model, &opts, false).unwrap();
        assert_eq!(r.images, exp.images_written, "{r:?}");
        assert_eq!(r.frames, exp.frames.len(), "{r:?}");
        assert_eq!(
            r.interpolated,
            exp.frames.len(),
            "every frame lies between two states"
        );
        let unmatched: Vec<f64> = r.unmatched.iter().map(|d| d.stamp).collect();
        assert_eq!(
            unmatched.len(),
            exp.unmatched_stamps.len(),
            "{:?}",
            r.unmatched
        );
        for (a, b) in unmatched.iter().zip(&exp.unmatched_stamps) {
            assert!(
                (a - b).abs() < 1e-6,
                "{unmatched:?} vs {:?}",
                exp.unmatched_stamps
            );
        }
        assert_eq!(
            r.rejected.len(),
            exp.duplicate_stamps.len(),
            "{:?}",
            r.rejected
        );
        assert!(r.rejected.iter().all(|d| d.reason.contains("duplicate")));
        assert!(
            r.out_of_order.values().sum::<usize>() > 10,
            "{:?}",
            r.out_of_order
        );
        if source == PoseSource::Joints {
            assert!(
                r.joint_states_skipped > 0,
                "the gripper-only messages are skipped"
            );
            assert!(
                r.unmatched[0]
                    .reason
                    .contains("no joint state within 20.0 ms"),
                "{:?}",
                r.unmatched
            );
        }
        let got = Captures::load(&out).unwrap();
        assert_eq!(got.frames.len(), exp.frames.len());
        let mut worst = 0.0f32;
        for (g, w) in got.frames.iter().zip(&exp.frames) {
            assert!(
                (g.timestamp - w.stamp).abs() < 1e-6,
                "{} vs {}",
                g.timestamp,
                w.stamp
            );
            let want = iso_from_rows(&w.t_world_cam).unwrap();
            let (dp, dr) = pose_error(&g.t_world_cam, &want);
            worst = worst.max(dp);
            assert!(
                dp < 1e-4 && dr < 1e-4,
                "{source:?}: pose off by {dp} m / {dr} rad"
            );
            if source == PoseSource::Joints {
                for (a, b) in g.joints.iter().zip(&w.joints) {
                    assert!((a - b).abs() < 1e-5, "{:?} vs {:?}", g.joints, w.joints);
                }
            }
            let mm: Vec<u16> = g
                .depth
                .iter()
                .map(|z| (z * 1000.0).round() as u16)
                .collect();
            assert_eq!(mm.iter().map(|&v| v as u64).sum::<u64>(), w.depth_mm_sum);
            assert_eq!(mm.iter().filter(|&&v| v == 0).count(), w.depth_zeros);
            assert_eq!(mm[640..704], w.depth_mm_row10[..]);
        }
        eprintln!(
            "messy.mcap via {source:?}: worst position error {:.2e} m",
            worst
        );
        std::fs::remove_dir_all(&out).unwrap();
    }
    // Nearest matching also imports, within the tolerance, without interpolating.
    let opts = ImportOptions {
        tolerance_s: exp.tolerance_ms * 1e-3,
        matching: MatchMode::Nearest,
        ..ImportOptions::default()
    };
    let s = read_session(&fixtures().join("messy.mcap"), &model, &opts).unwrap();
    assert_eq!(
        (s.report.frames, s.report.interpolated),
        (exp.frames.len(), 0)
    );
    // A tolerance too tight for the stream's spacing discards everything, and says so.
    let opts = ImportOptions {
        tolerance_s: 1e-4,
        ..ImportOptions::default()
    };
    let out = tmp("tight");
    let e = import_bag(&fixtures().join("messy.mcap"), &out, &model, &opts, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no depth image could be matched") && e.contains("nearest"),
        "{e}"
    );
    assert!(!out.exists());
}

#[test]
fn cli_imports_and_refuses_to_overwrite() {
    use clap::Parser;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: import_bag::ImportBagArgs,
    }
    let out = tmp("cli");
    let bag = fixtures().join("messy.mcap");
    let args = |extra: &[&str]| {
        let mut v = vec![
            "x".to_string(),
            bag.display().to_string(),
            "--out".into(),
            out.display().to_string(),
        ];
        v.extend(extra.iter().map(|s| s.to_string()));
        Cli::try_parse_from(v).unwrap().a
    };
    import_bag::run(&args(&["--tolerance-ms", "20"])).unwrap();
    let e = import_bag::run(&args(&[])).unwrap_err().to_string();
    assert!(e.contains("--overwrite"), "{e}");
    import_bag::run(&args(&[
        "--overwrite",
        "--pose-source",
        "tf",
        "--matching",
        "nearest",
    ]))
    .unwrap();
    let e = import_bag::run(&args(&["--overwrite", "--depth-topic", "/nope"]))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("/nope") && e.contains("/camera/depth/image_rect_raw"),
        "{e}"
    );
    assert!(Cli::try_parse_from(["x", "b", "--out", "o", "--matching", "best"]).is_err());
    let robot = fixtures().join("../../robots/real_arm.example.toml");
    import_bag::run(&args(&[
        "--overwrite",
        "--robot",
        &robot.display().to_string(),
    ]))
    .unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn replay_adapter_plays_the_session_behind_the_safety_layer() {
    use ssgrasp::hardware::safety::Safe;
    use ssgrasp::robot_file::RobotConfig;
    let want = Captures::load(fixtures().join("sim_session")).unwrap();
    let dir = tmp("replay");
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("robot.toml");
    let bag = fixtures().join("session_lz4.mcap");
    std::fs::write(
        &file,
        format!(
            "adapter = \"replay\"\n[replay]\nbag = {:?}\n",
            bag.display().to_string()
        ),
    )
    .unwrap();
    let config = RobotConfig::load(&file).unwrap();
    let replay = config.open_replay().unwrap();
    assert_eq!(replay.remaining(), want.frames.len());
    let model = config.model().unwrap();
    let limits = config.safety_limits(&model).unwrap();
    let mut r = Safe::with_limits(replay, model, limits);
    assert_eq!(r.intrinsics(), want.intrinsics);
    for w in &want.frames {
        let f = r.capture().unwrap();
        assert!(pose_error(&f.t_world_cam, &w.t_world_cam).0 < 1e-4);
        assert_eq!(r.joint_state().unwrap().positions, f.joints);
    }
    let e = r.capture().unwrap_err().to_string();
    assert!(e.contains("no more frames"), "{e}");
    let q = r.joint_state().unwrap().positions;
    let e = r.move_joints(&q, 5.0).unwrap_err().to_string();
    assert!(e.contains("cannot move"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn rosbag2_directories_and_truncated_recordings() {
    let model = RobotModel::default_arm();
    let opts = ImportOptions::default();
    // A rosbag2 directory (metadata.yaml beside the .mcap) reads like the file.
    let dir = tmp("rosbag2");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::copy(fixtures().join("session.mcap"), dir.join("session_0.mcap")).unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        "rosbag2_bagfile_information: {}\n",
    )
    .unwrap();
    let s = read_session(&dir, &model, &opts).unwrap();
    assert_eq!(s.frames.len(), 6);
    // An interrupted recording (no footer, the last chunk cut) gives what was complete.
    let bytes = std::fs::read(fixtures().join("session.mcap")).unwrap();
    let cut = dir.join("session_0.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() * 2 / 3]).unwrap();
    let s = read_session(&cut, &model, &opts).unwrap();
    assert!(s.report.truncated, "{:?}", s.report);
    assert!(
        (1..6).contains(&s.frames.len()),
        "{} frames",
        s.frames.len()
    );
    assert!(s.report.warnings.iter().any(|w| w.contains("footer")));
    // Not a bag at all: neither storage's magic.
    std::fs::write(&cut, b"rosbag2 was here").unwrap();
    let e = read_session(&cut, &model, &opts).unwrap_err().to_string();
    assert!(
        e.contains("session_0.mcap") && e.contains("not an MCAP file"),
        "{e}"
    );
    // A SQLite header cut short (the SQLite storage is read: tests/it/bag_db3.rs).
    std::fs::write(&cut, b"SQLite format 3\0").unwrap();
    let e = read_session(&cut, &model, &opts).unwrap_err().to_string();
    assert!(
        e.contains("session_0.mcap") && e.contains("truncated SQLite"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
