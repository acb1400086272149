//! The live collection loop (the real-arm path of `ssgrasp collect --robot FILE.toml`) over a
//! simulated cell opened as a generic `Box<dyn Robot>` behind the safety layer, the operator's
//! re-arrangements scripted: a quit keeps a resumable dataset, and the resumed run ends at
//! exactly N samples with the log of every arrangement and push.

use ssgrasp::collect::live::{collect_live, LiveConfig};
use ssgrasp::dataset::Manifest;
use ssgrasp::grasp::pipeline::LabelConfig;
use ssgrasp::recon::pipeline::ReconstructConfig;
use ssgrasp::robot_file::{RobotConfig, SafeRobot};
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::SimRobotConfig;
use ssgrasp::sim::world::PhysicsParams;
use ssgrasp::trial::operator::Console;
use std::io::Cursor;
use std::path::Path;

fn open_cell() -> (SafeRobot, [f32; 2]) {
    let (spec, lib) = load_scene("pile").unwrap();
    let centre = spec.table.center;
    let cell = Cell::build(
        spec,
        &lib,
        1,
        PhysicsParams::default(),
        SimRobotConfig {
            seed: 1,
            // See tests/operator_trial.rs: the simulated wrist stays a little off after contact.
            joint_tolerance: 0.05,
            ..Default::default()
        },
    )
    .unwrap();
    let ik = cell.robot.ik.clone();
    let config = RobotConfig::from_toml_str("", Path::new("cell.toml")).unwrap();
    let mut robot = config.open(Some(cell.robot.into_inner())).unwrap();
    robot.ik = ik;
    (robot, centre)
}

fn total(m: &Manifest) -> u64 {
    m.counts.train.total() + m.counts.test.total()
}

#[test]
fn live_collection_quits_resumes_and_stops_at_exactly_n() {
    let out = std::env::temp_dir().join(format!("ssgrasp-collect-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let (mut robot, centre) = open_cell();
    let cfg = LiveConfig {
        samples: 150,
        seed: 4,
        views: 4,
        sphere: Default::default(),
        rearrange_every: 1,
        recon: ReconstructConfig::default(),
        label: LabelConfig {
            grasps: 20,
            max_views: 2,
            ..Default::default()
        },
        push: Default::default(),
        workspace_center: centre,
        max_arrangements: 50,
        move_timeout: 15.0,
    };
    // Run 1: the scene is arranged (Enter), then the input ends at the first re-arrangement
    // question: a quit, with the dataset so far kept.
    let mut said = vec![];
    let mut console = Console::new(Cursor::new(b"\n".to_vec()), &mut said);
    let first = collect_live(&mut robot, &out, &cfg, false, &mut console, &mut |_, _| {}).unwrap();
    let said = String::from_utf8(said).unwrap();
    assert!(first.quit, "{said}");
    assert!(said.contains("re-arrange the objects"), "{said}");
    assert!(first.arrangements_this_run >= 1);
    let m = Manifest::load(&out).unwrap();
    let n1 = total(&m);
    assert!(n1 > 0 && n1 < cfg.samples, "{n1} samples after the quit");
    assert_eq!(m.scenes.len() as u64, first.arrangements);
    // Without --resume the directory is refused.
    let mut console = Console::new(Cursor::new(b"\n".to_vec()), std::io::sink());
    let e = collect_live(&mut robot, &out, &cfg, false, &mut console, &mut |_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("already holds a dataset"), "{e}");
    // Run 2 resumes; every re-arrangement is confirmed, and the run stops at exactly N.
    let mut console = Console::new(Cursor::new(b"\n".repeat(60)), std::io::sink());
    let second = collect_live(&mut robot, &out, &cfg, true, &mut console, &mut |_, _| {}).unwrap();
    assert!(!second.quit);
    let m = Manifest::load(&out).unwrap();
    assert_eq!(total(&m), cfg.samples);
    assert_eq!(second.samples, cfg.samples);
    assert!(m.scenes.len() as u64 > first.arrangements);
    // The log holds one arrangement line per scene and the pushes made.
    let log = std::fs::read_to_string(out.join("collect_log.jsonl")).unwrap();
    let kinds: Vec<String> = log
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["kind"].to_string())
        .collect();
    let arrangements = kinds.iter().filter(|k| *k == "\"arrangement\"").count();
    assert_eq!(arrangements, m.scenes.len());
    let pushes = kinds.iter().filter(|k| *k == "\"push\"").count() as u64;
    assert_eq!(
        pushes,
        first.pushes_changed
            + first.pushes_unchanged
            + second.pushes_changed
            + second.pushes_unchanged
    );
    // A resume with other arguments is refused, naming the part of the config that differs.
    let other = LiveConfig {
        views: 5,
        ..cfg.clone()
    };
    let mut console = Console::new(Cursor::new(b"\n".to_vec()), std::io::sink());
    let e = collect_live(&mut robot, &out, &other, true, &mut console, &mut |_, _| {})
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("config differs") && e.contains("collect_live"),
        "{e}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
