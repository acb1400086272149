//! The operator-judged trial (the real-arm path of `ssgrasp trial --robot FILE.toml`) over a
//! simulated cell opened as a generic `Box<dyn Robot>` behind the safety layer, with the
//! operator's answers scripted: the results count the answers, a refused command is a recorded
//! failure (the arm stopped and sent home, no panic), and `q` ends the run with the results
//! written.

use ssgrasp::hardware::Robot;
use ssgrasp::plan::GraspPlanner;
use ssgrasp::plan::{GeometricScorer, PlannerConfig, SingleViewPlanner};
use ssgrasp::robot::GripperGeometry;
use ssgrasp::robot_file::{RobotConfig, SafeRobot};
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::SimRobotConfig;
use ssgrasp::sim::world::PhysicsParams;
use ssgrasp::trial::operator::{run_operator_trial, Console, Ended, OperatorConfig, OperatorRun};
use ssgrasp::trial::Failure;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// The "bin": above the table's near edge, where the gripper opens after each attempt.
const DROP: Option<[f32; 3]> = Some([0.45, 0.0, 0.3]);

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-operator-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A settled `scene` cell's simulated robot, opened through the robot file `toml` as the
/// boxed adapter a real arm would be.
fn open_cell(scene: &str, seed: u64, toml: &str) -> SafeRobot {
    let (spec, lib) = load_scene(scene).unwrap();
    let cell = Cell::build(
        spec,
        &lib,
        seed,
        PhysicsParams::default(),
        SimRobotConfig {
            seed,
            // After a grasp the simulated wrist (joint7) stays 0.02–0.04 rad off its target
            // (the sim experiments teleport home and never meet this); a real arm has its own.
            joint_tolerance: 0.05,
            ..Default::default()
        },
    )
    .unwrap();
    let ik = cell.robot.ik.clone();
    let config = RobotConfig::from_toml_str(toml, Path::new("cell.toml")).unwrap();
    let mut robot = config.open(Some(cell.robot.into_inner())).unwrap();
    robot.ik = ik;
    robot
}

/// The trial CLI's planner: geometric, checking what the executor will do.
fn planner(cfg: &OperatorConfig) -> SingleViewPlanner<GeometricScorer> {
    SingleViewPlanner::new(
        PlannerConfig::default(),
        cfg.approach.clone(),
        GripperGeometry::default(),
        GeometricScorer::default(),
    )
}

fn run(
    robot: &mut SafeRobot,
    cfg: &OperatorConfig,
    script: &str,
    out: &Path,
) -> (OperatorRun, String) {
    run_with(robot, &mut planner(cfg), cfg, script, out)
}

/// Runs the trial with `planner`, the operator's answers from `script`; returns the run and
/// what the console said.
fn run_with(
    robot: &mut SafeRobot,
    planner: &mut dyn GraspPlanner,
    cfg: &OperatorConfig,
    script: &str,
    out: &Path,
) -> (OperatorRun, String) {
    let mut said = vec![];
    let mut console = Console::new(Cursor::new(script.as_bytes().to_vec()), &mut said);
    let run = run_operator_trial(
        robot,
        planner,
        &GripperGeometry::default(),
        cfg,
        &mut console,
        Some(out),
    );
    let said = String::from_utf8(said).unwrap();
    match run {
        Ok(run) => (run, said),
        Err(e) => panic!("{e}\noperator console:\n{said}"),
    }
}

fn read_json(p: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap()
}

#[test]
fn answers_are_counted_and_quit_keeps_the_results() {
    let out = tmp("answers");
    let mut robot = open_cell("pile", 3, "");
    let cfg = OperatorConfig {
        clutter: true,
        rounds: 2,
        attempts: 10,
        drop_position: DROP,
        ..Default::default()
    };
    // Six on the table; then success, slipped, dropped, and quit at the fourth question.
    let (run, said) = run(&mut robot, &cfg, "6\ny\nn\nd\nq\n", &out);
    assert_eq!(run.ended, Ended::Quit);
    assert!(said.contains("success? [y]es"), "{said}");
    let r = &run.results;
    // Attempts judged by the operator carry "operator:"; the others (no grasp, refusals) were
    // automatic and asked nothing.
    let judged: Vec<Option<Failure>> = r
        .log
        .iter()
        .filter(|a| a.verdict.detail.starts_with("operator:"))
        .map(|a| a.verdict.failure)
        .collect();
    assert_eq!(
        judged,
        vec![None, Some(Failure::Slipped), Some(Failure::DroppedInHold)],
        "{said}"
    );
    assert_eq!(r.successes, 1);
    assert_eq!(r.failures.get("slipped"), Some(&1));
    assert_eq!(r.failures.get("dropped_in_hold"), Some(&1));
    assert_eq!(r.mode, "clutter");
    // Quit in round 0: one of the six removed.
    assert_eq!(r.cr, Some(1.0 / 6.0));
    assert!(r.log.iter().all(|a| a.round == 0));
    // The files on disk hold the same run.
    let json = read_json(&out.join("results.json"));
    assert_eq!(json["attempts"].as_u64(), Some(r.attempts as u64));
    assert_eq!(json["successes"].as_u64(), Some(1));
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("| geometric |"), "{md}");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_refused_command_is_a_recorded_failure_and_the_arm_goes_home() {
    let out = tmp("refused");
    // The robot file allows less grip force than the executor asks for (20 N).
    let mut robot = open_cell("pile", 3, "[safety]\nmax_grip_force = 10.0\n");
    let cfg = OperatorConfig {
        clutter: true,
        rounds: 1,
        attempts: 2,
        drop_position: DROP,
        ..Default::default()
    };
    // Six on the table; at the end the default count (six left).
    let (run, said) = run(&mut robot, &cfg, "6\n\n", &out);
    assert_eq!(run.ended, Ended::Done);
    let r = &run.results;
    assert_eq!(r.attempts, 2, "{said}");
    assert_eq!(r.successes, 0);
    for a in &r.log {
        match a.verdict.failure {
            Some(Failure::Refused) => assert!(
                a.verdict.detail.contains("grip force"),
                "{}",
                a.verdict.detail
            ),
            Some(Failure::NoGrasp) => {}
            other => panic!("unexpected verdict {other:?}: {}", a.verdict.detail),
        }
    }
    assert!(r.failures.get("refused").is_some_and(|n| *n >= 1), "{said}");
    assert!(robot.stats().refused >= 1);
    assert_eq!(r.cr, Some(0.0));
    // After the refusal the arm was stopped, the gripper opened and the arm sent home.
    let q = robot.joint_state().unwrap().positions;
    let home = robot.model().home();
    let off = q
        .iter()
        .zip(home.iter())
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(off < 0.05, "{off} rad from home");
    assert!(read_json(&out.join("results.json"))["failures"]["refused"].as_u64() >= Some(1));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn single_target_sets_name_the_object_and_count_its_attempts() {
    let out = tmp("single");
    let mut robot = open_cell("single", 5, "");
    let cfg = OperatorConfig {
        clutter: false,
        rounds: 1,
        attempts: 2,
        drop_position: DROP,
        ..Default::default()
    };
    // "cube box" is placed; attempt 0 judged y, put back (Enter), attempt 1 judged n; then no
    // more objects (an empty answer). An automatic failure asks nothing, and the answers after
    // it are re-asked where they do not fit, so the counts hold either way.
    let (run, said) = run(&mut robot, &cfg, "cube box\ny\n\nn\n\n\n", &out);
    let r = &run.results;
    assert_eq!(r.mode, "single");
    let cube = r.per_object.get("cube").expect("cube attempts");
    assert_eq!(cube.attempts, 2, "{said}");
    assert_eq!(r.per_category.get("box").map(|t| t.attempts), Some(2));
    assert!(r.successes <= 1);
    assert_eq!(r.cr, None);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("| Fruit | Box | Column |"), "{md}");
    let _ = std::fs::remove_dir_all(&out);
}

/// A planner that never finds a feasible grasp (the paper's ✗); with `sees` it still sees
/// points above the table, without them the view is clear.
struct Blind {
    sees: bool,
    calls: usize,
    new_scenes: usize,
}

impl GraspPlanner for Blind {
    fn name(&self) -> String {
        "blind".into()
    }
    fn plan(
        &mut self,
        _frame: &ssgrasp::camera::DepthFrame,
        _model: &ssgrasp::robot::RobotModel,
        _q: &[f32],
    ) -> ssgrasp::Result<ssgrasp::plan::Plan> {
        self.calls += 1;
        let mut plan = ssgrasp::plan::Plan::default();
        if self.sees {
            plan.points = vec![ssgrasp::math::Pt3::new(0.5, 0.0, 0.02)];
        }
        Ok(plan)
    }
    fn new_scene(&mut self) {
        self.new_scenes += 1;
    }
}

#[test]
fn a_no_grasp_ends_the_operators_clutter_round() {
    let out = tmp("no-grasp");
    let mut robot = open_cell("pile", 3, "");
    let cfg = OperatorConfig {
        clutter: true,
        rounds: 2,
        attempts: 10,
        drop_position: DROP,
        ..Default::default()
    };
    let mut blind = Blind {
        sees: true,
        calls: 0,
        new_scenes: 0,
    };
    // Each round: six on the table, and at its end the default count (six left).
    let (run, said) = run_with(&mut robot, &mut blind, &cfg, "6\n\n6\n\n", &out);
    // One ✗ per round, counted as a failed attempt; then the round's end is asked.
    assert_eq!(blind.calls, 2, "{said}");
    assert_eq!(blind.new_scenes, 2);
    let r = &run.results;
    assert_eq!(r.attempts, 2);
    assert_eq!(r.failures.get("no_grasp"), Some(&2));
    assert_eq!(r.log.iter().map(|a| a.round).collect::<Vec<_>>(), [0, 1]);
    assert!(said.contains("the round ends"), "{said}");
    assert_eq!(r.cr, Some(0.0));
    assert_eq!(r.round_ends.get("no_grasp"), Some(&2));
    // Nothing above the table in view: not an attempt, and the round ends as in simulation.
    let out = tmp("clear-view");
    let mut clear = Blind {
        sees: false,
        calls: 0,
        new_scenes: 0,
    };
    let (run, said) = run_with(&mut robot, &mut clear, &cfg, "6\n\n6\n\n", &out);
    assert_eq!(clear.calls, 2, "{said}");
    let r = &run.results;
    assert_eq!(r.attempts, 0);
    assert_eq!(r.round_ends.get("view_clear"), Some(&2));
    assert!(said.contains("nothing above the table in view"), "{said}");
    assert_eq!(r.cr, Some(0.0));
}
