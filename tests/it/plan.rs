//! `ssgrasp plan` end to end: a capture written by `ssgrasp scene` gives a ranked JSON, and bad
//! input gets a clear error.

use std::process::Command;

fn ssgrasp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-plan-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn plan_on_a_scene_capture_ranks_grasps_and_rejects_a_bad_frame() {
    let dir = tmp("dir");
    let caps = dir.join("caps");
    let st = ssgrasp()
        .args([
            "scene", "--scene", "pile", "--views", "2", "--seed", "2", "--out",
        ])
        .arg(&caps)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "scene failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let json = dir.join("plan.json");
    let st = ssgrasp()
        .args(["plan", "--frame", "0", "--model", "geometric", "--captures"])
        .arg(&caps)
        .arg("--out")
        .arg(&json)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&st.stdout);
    assert!(
        st.status.success(),
        "plan failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    assert!(stdout.contains("PT "), "{stdout}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(v["planner"], "geometric");
    assert_eq!(v["frame"], 0);
    let grasps = v["grasps"].as_array().unwrap();
    assert!(!grasps.is_empty(), "no ranked grasp: {v}");
    // Ranked best first by score plus the planner's preferences for downward approaches and
    // for clearance around the fingers.
    let cfg = ssgrasp::plan::PlannerConfig::default();
    let (w, wc, cap) = (
        cfg.top_down_weight as f64,
        cfg.clearance_weight as f64,
        cfg.clearance_cap as f64,
    );
    let keys: Vec<f64> = grasps
        .iter()
        .map(|g| {
            let approach_z = g["T_world_grasp"][2][0].as_f64().unwrap();
            let clearance = g["clearance"].as_f64().unwrap();
            assert!((0.0..=cap + 1e-6).contains(&clearance), "{g}");
            g["score"].as_f64().unwrap() - w * approach_z + wc * clearance / cap
        })
        .collect();
    // Not every grasp is as clear as the cap: the clearance term varies.
    assert!(
        grasps
            .iter()
            .any(|g| g["clearance"].as_f64().unwrap() < cap - 1e-4),
        "every grasp at the cap: {v}"
    );
    assert!(keys.windows(2).all(|k| k[0] >= k[1] - 1e-5), "{keys:?}");
    for (i, g) in grasps.iter().enumerate() {
        assert_eq!(g["rank"].as_u64(), Some(i as u64));
        let t = g["T_world_grasp"].as_array().unwrap();
        assert_eq!(t.len(), 4);
        assert_eq!(t[3][3].as_f64(), Some(1.0));
        let w = g["width"].as_f64().unwrap();
        assert!(w > 0.0 && w <= 0.0700001, "width {w}");
        // Every grasp not chosen says why.
        if g["feasible"] == false {
            assert!(g["reason"].as_str().is_some_and(|r| !r.is_empty()), "{g}");
        }
    }
    // The status agrees with the chosen grasp.
    match v["chosen"].as_u64() {
        Some(c) => {
            assert_eq!(v["status"], "ok");
            assert_eq!(grasps[c as usize]["feasible"], true);
        }
        None => assert_eq!(v["status"], "no feasible grasp"),
    }
    let stages: Vec<&str> = v["stages"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["stage"].as_str().unwrap())
        .collect();
    assert_eq!(stages[0], "cloud");
    assert!(v["pt_s"].as_f64().unwrap() > 0.0);

    // A frame index past the end names the frame count; nothing is written.
    let bad = dir.join("bad.json");
    let st = ssgrasp()
        .args(["plan", "--frame", "7", "--model", "geometric", "--captures"])
        .arg(&caps)
        .arg("--out")
        .arg(&bad)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(!st.status.success());
    let n = v["frames"].as_u64().unwrap();
    assert!(
        err.contains("--frame 7") && err.contains(&format!("holds {n} frame")),
        "{err}"
    );
    assert!(!bad.exists());

    // A model file that does not exist is an error naming it.
    let st = ssgrasp()
        .args(["plan", "--model", "/nonexistent/m.bin", "--captures"])
        .arg(&caps)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && err.contains("/nonexistent/m.bin"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn plan_live_captures_from_the_robot_file_and_uses_its_model() {
    let dir = tmp("live");
    std::fs::create_dir_all(&dir).unwrap();
    let bag = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/session.mcap");
    let robot = dir.join("replay.toml");
    std::fs::write(
        &robot,
        format!("adapter = \"replay\"\n[replay]\nbag = {bag:?}\n"),
    )
    .unwrap();
    let caps = dir.join("caps");
    let json = dir.join("live.json");
    let st = ssgrasp()
        .args(["plan", "--live", "--robot"])
        .arg(&robot)
        .arg("--save-capture")
        .arg(&caps)
        .arg("--out")
        .arg(&json)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "plan --live failed: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let live: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    assert_eq!(live["frames"], 1);
    assert_eq!(live["captures"], caps.display().to_string());
    assert!(!live["grasps"].as_array().unwrap().is_empty(), "{live}");
    // The saved frame plans offline to the same ranking.
    let again = dir.join("again.json");
    let st = ssgrasp()
        .args(["plan", "--frame", "0", "--robot"])
        .arg(&robot)
        .arg("--captures")
        .arg(&caps)
        .arg("--out")
        .arg(&again)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let offline: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&again).unwrap()).unwrap();
    assert_eq!(offline["grasps"], live["grasps"]);
    assert_eq!(offline["chosen"], live["chosen"]);

    // The robot file's URDF is the model: a missing one is an error naming it.
    let bad = dir.join("bad_urdf.toml");
    std::fs::write(&bad, "urdf = \"no_such_arm.urdf\"\n").unwrap();
    let st = ssgrasp()
        .args(["plan", "--robot"])
        .arg(&bad)
        .arg("--captures")
        .arg(&caps)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && err.contains("no_such_arm.urdf"),
        "{err}"
    );
    // --live needs a robot that is not the simulator.
    let st = ssgrasp().args(["plan", "--live"]).output().unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && err.contains("--robot FILE.toml"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Keeps the view the planner hands its scorer to crop (and scores every candidate alike).
struct KeepCrops {
    crops: Vec<ssgrasp::math::Pt3>,
    poses: Vec<ssgrasp::math::Iso3>,
}

impl ssgrasp::plan::Scorer for KeepCrops {
    fn name(&self) -> String {
        "keep".into()
    }
    fn score(
        &mut self,
        _cloud: &ssgrasp::grasp::Cloud,
        view: &ssgrasp::grasp::views::ViewPoints,
        candidates: &[ssgrasp::grasp::Candidate],
        _g: &ssgrasp::robot::GripperGeometry,
        _rng: &mut ssgrasp::rng::Rng,
    ) -> ssgrasp::Result<Vec<f32>> {
        self.crops = view.points.clone();
        self.poses = candidates.iter().map(|c| c.pose).collect();
        Ok(vec![0.5; candidates.len()])
    }
}

#[test]
fn a_stored_frame_gives_the_same_crops_to_the_labeller_and_the_planner() {
    use ssgrasp::camera::capture_io::{write_captures, Captures};
    use ssgrasp::grasp::crop::{crop, CropConfig};
    use ssgrasp::grasp::views::view_cloud;
    use ssgrasp::hardware::Robot;
    use ssgrasp::plan::{GraspPlanner, PlannerConfig, SingleViewPlanner};
    use ssgrasp::robot::{Approach, GripperGeometry};
    use ssgrasp::sim::cell::{load_scene, Cell};
    use ssgrasp::sim::sim_robot::SimRobotConfig;
    use ssgrasp::sim::world::PhysicsParams;
    // A frame of the pile from the home pose, written and read back as a capture.
    let (spec, lib) = load_scene("pile").unwrap();
    let seed = spec.seed;
    let mut cell = Cell::build(
        spec,
        &lib,
        seed,
        PhysicsParams::default(),
        SimRobotConfig::default(),
    )
    .unwrap();
    let frame = cell.robot.capture().unwrap();
    let dir = tmp("crops");
    write_captures(&dir, std::slice::from_ref(&frame)).unwrap();
    let frame = Captures::load(&dir).unwrap().frames.remove(0);
    // The labeller's path: the view's cloud as collection crops it.
    let label_cloud = view_cloud(&frame, false).unwrap();
    // The planner's path: what plan() hands its scorer.
    let mut planner = SingleViewPlanner::new(
        PlannerConfig::default(),
        Approach::default(),
        GripperGeometry::default(),
        KeepCrops {
            crops: vec![],
            poses: vec![],
        },
    );
    let model = cell.robot.model().clone();
    planner.plan(&frame, &model, &frame.joints).unwrap();
    let kept = &planner.scorer;
    assert!(!kept.poses.is_empty(), "no candidates on the pile");
    assert_eq!(kept.crops.as_slice(), label_cloud.points());
    // And so every crop, with the same sampler seed, is the same 1024 points.
    let plan_cloud = ssgrasp::grasp::Cloud::new(&kept.crops, &[]).unwrap();
    let cfg = CropConfig::default();
    let g = GripperGeometry::default();
    let mut same = 0;
    for (i, pose) in kept.poses.iter().enumerate().take(40) {
        let mut r1 = ssgrasp::rng::Rng::new(i as u64);
        let mut r2 = ssgrasp::rng::Rng::new(i as u64);
        let a = crop(&label_cloud, pose, &g, &cfg, &mut r1);
        let b = crop(&plan_cloud, pose, &g, &cfg, &mut r2);
        assert_eq!(a.as_ref().map(|c| &c.points), b.as_ref().map(|c| &c.points));
        same += a.is_some() as usize;
    }
    assert!(same > 0, "no candidate had points in its closing region");
    let _ = std::fs::remove_dir_all(&dir);
}
