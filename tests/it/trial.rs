//! The grasp executor and the sim-only judge, through full simulated attempts.

use rapier3d::parry::shape::SharedShape;
use ssgrasp::hardware::safety::{Safe, SafetyConfig};
use ssgrasp::math::{frame_from_xy, Iso3, Vec3};
use ssgrasp::plan::{GeometricScorer, PlannerConfig, SingleViewPlanner};
use ssgrasp::robot::{Approach, RobotModel};
use ssgrasp::sim::cell::behind_safety;
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig};
use ssgrasp::sim::world::{PhysicsParams, World};
use ssgrasp::trial::protocol::{Mode, Protocol, TrialRun};
use ssgrasp::trial::results::{results_markdown, Attempt, Results};
use ssgrasp::trial::sim_cell::{run_sim_trial, SimCellConfig};
use ssgrasp::trial::{judge_attempt, ExecConfig, Failure, Grasp, JudgeOptions};
use ssgrasp::viz::Recorder;

/// A top-down grasp at `p`: approach −z, closing along world y.
fn top_down(p: Vec3, width: f32) -> Grasp {
    Grasp {
        pose: Iso3::from_parts(
            p.into(),
            frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &Vec3::new(0.0, 1.0, 0.0)),
        ),
        width,
    }
}

fn robot_with(objects: &[(SharedShape, Iso3)], mu: f32) -> Safe<SimRobot> {
    robot_heavy(objects, mu, 0.08)
}

/// The simulated robot behind the default safety layer over a table and `objects` of `mass` kg
/// and friction `mu`.
fn robot_heavy(objects: &[(SharedShape, Iso3)], mu: f32, mass: f32) -> Safe<SimRobot> {
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    for (i, (s, p)) in objects.iter().enumerate() {
        w.add_object(i as u32 + 1, "obj", s.clone(), p, mass, mu)
            .unwrap();
    }
    w.settle(1.0);
    let sim = SimRobot::new(w, RobotModel::default_arm(), SimRobotConfig::default()).unwrap();
    behind_safety(sim, &SafetyConfig::default()).unwrap()
}

#[test]
fn known_good_box_grasp_succeeds() {
    let mut r = robot_with(
        &[(
            SharedShape::cuboid(0.02, 0.02, 0.02),
            Iso3::translation(0.5, 0.0, 0.02),
        )],
        0.5,
    );
    let g = r.inner().gripper;
    let v = judge_attempt(
        &mut r,
        &top_down(Vec3::new(0.5, 0.0, 0.03), 0.04),
        &g,
        &ExecConfig::default(),
        &Approach::default(),
        JudgeOptions {
            intended: Some(1),
            weak: false,
        },
        &Recorder::disabled(),
    );
    assert!(v.success, "{v:?}");
    assert_eq!(v.target, Some(1));
}

#[test]
fn grasp_needing_more_friction_than_the_sim_has_fails() {
    // A 0.5 kg cube weighs 4.9 N; 20 N on each finger holds it by friction only when
    // 2·μ·20 N exceeds that: μ = 0.1 (4 N) slips, μ = 0.6 (24 N) holds.
    let grasp = top_down(Vec3::new(0.5, 0.0, 0.03), 0.04);
    let cube = SharedShape::cuboid(0.02, 0.02, 0.02);
    let attempt = |mu: f32| {
        let mut r = robot_heavy(
            &[(cube.clone(), Iso3::translation(0.5, 0.0, 0.02))],
            mu,
            0.5,
        );
        let g = r.inner().gripper;
        judge_attempt(
            &mut r,
            &grasp,
            &g,
            &ExecConfig::default(),
            &Approach::default(),
            JudgeOptions {
                intended: Some(1),
                weak: false,
            },
            &Recorder::disabled(),
        )
    };
    let v = attempt(0.1);
    assert!(!v.success, "μ = 0.1 should not hold 0.5 kg: {v:?}");
    assert!(
        matches!(
            v.failure,
            Some(Failure::Slipped) | Some(Failure::DroppedInHold)
        ),
        "{v:?}"
    );
    let v = attempt(0.6);
    assert!(v.success, "μ = 0.6 should hold 0.5 kg: {v:?}");
}

#[test]
fn judge_flags_contact_with_a_neighbour() {
    // A second cube 6 mm beside the first along the closing axis: the +y finger lands on it.
    let objects = [
        (
            SharedShape::cuboid(0.02, 0.02, 0.02),
            Iso3::translation(0.5, 0.0, 0.02),
        ),
        (
            SharedShape::cuboid(0.02, 0.02, 0.02),
            Iso3::translation(0.5, 0.046, 0.02),
        ),
    ];
    let mut r = robot_with(&objects, 0.5);
    let g = r.inner().gripper;
    let v = judge_attempt(
        &mut r,
        &top_down(Vec3::new(0.5, 0.0, 0.03), 0.04),
        &g,
        &ExecConfig::default(),
        &Approach::default(),
        JudgeOptions {
            intended: Some(1),
            weak: false,
        },
        &Recorder::disabled(),
    );
    assert!(!v.success, "{v:?}");
    assert!(
        matches!(
            v.failure,
            Some(Failure::CollisionOnApproach) | Some(Failure::TouchedOther)
        ),
        "{v:?}"
    );
}

/// One clutter round on the pile with the geometric planner, logged to `rec`.
fn clutter_round(
    objects: usize,
    attempts: usize,
    seed: u64,
    progress: &mut dyn FnMut(&Attempt),
    rec: &Recorder,
) -> Results {
    let (base, lib) = ssgrasp::sim::cell::load_scene("pile").unwrap();
    let mut planner = SingleViewPlanner::new(
        PlannerConfig::default(),
        ssgrasp::robot::Approach::default(),
        ssgrasp::robot::GripperGeometry::default(),
        GeometricScorer::default(),
    );
    let run = clutter_run(1, objects, attempts, seed);
    run_sim_trial(
        &base,
        &lib,
        &mut planner,
        &run,
        &SimCellConfig::default(),
        progress,
        rec,
    )
    .unwrap()
}

/// `rounds` clutter rounds of `objects` objects, at most `attempts` attempts each.
fn clutter_run(rounds: usize, objects: usize, attempts: usize, seed: u64) -> TrialRun {
    TrialRun {
        mode: Mode::Clutter,
        rounds,
        seed,
        protocol: Protocol {
            clutter_objects: objects,
            clutter_attempts: attempts,
            ..Protocol::default()
        },
        invocation: serde_json::Value::Null,
        settings: serde_json::Value::Null,
    }
}

#[test]
fn short_clutter_round_runs_end_to_end() {
    let mut seen = 0;
    let r = clutter_round(3, 3, 5, &mut |_| seen += 1, &Recorder::disabled());
    assert!(r.attempts >= 1 && r.attempts <= 3);
    assert_eq!(seen, r.attempts);
    assert_eq!(
        r.successes,
        r.log.iter().filter(|a| a.verdict.success).count()
    );
    assert!((0.0..=1.0).contains(&r.sr));
    let cr = r.cr.unwrap();
    assert!((0.0..=1.0).contains(&cr));
    assert!(r
        .log
        .iter()
        .all(|a| a.verdict.success || a.verdict.failure.is_some()));
    assert!(r.pt_s.mean > 0.0 && r.pt_s.p95 >= r.pt_s.mean * 0.5);
    let md = results_markdown(&r);
    assert!(md.contains("| geometric |"), "{md}");
}

#[cfg(feature = "rerun")]
#[test]
fn clutter_attempts_are_recorded_for_rerun() {
    let path = std::env::temp_dir().join(format!("ssgrasp-trial-{}.rrd", std::process::id()));
    let rec = Recorder::to_file(&path).unwrap();
    let r = clutter_round(2, 1, 3, &mut |_| {}, &rec);
    rec.finish().unwrap();
    assert_eq!(r.attempts, 1);
    // The view (depth image and cloud) alone is hundreds of kB.
    let len = std::fs::metadata(&path).unwrap().len();
    assert!(len > 100_000, "recording only {len} bytes");
    let _ = std::fs::remove_file(&path);
}

/// A planner that never finds a grasp; with `sees` it still sees points above the table.
struct Blind {
    sees: bool,
    calls: usize,
}

impl ssgrasp::plan::GraspPlanner for Blind {
    fn name(&self) -> String {
        "blind".into()
    }
    fn plan(
        &mut self,
        _frame: &ssgrasp::camera::DepthFrame,
        _model: &RobotModel,
        _q: &[f32],
    ) -> ssgrasp::Result<ssgrasp::plan::Plan> {
        self.calls += 1;
        let mut plan = ssgrasp::plan::Plan::default();
        if self.sees {
            plan.points = vec![ssgrasp::math::Pt3::new(0.5, 0.0, 0.02)];
        }
        Ok(plan)
    }
}

#[test]
fn a_clutter_round_ends_at_a_no_grasp_and_at_a_clear_view() {
    let (base, lib) = ssgrasp::sim::cell::load_scene("pile").unwrap();
    let cfg = clutter_run(2, 2, 10, 4);
    let run = |sees: bool| {
        let mut planner = Blind { sees, calls: 0 };
        let r = run_sim_trial(
            &base,
            &lib,
            &mut planner,
            &cfg,
            &SimCellConfig::default(),
            &mut |_| {},
            &Recorder::disabled(),
        )
        .unwrap();
        (r, planner.calls)
    };
    // A ✗ on a scene that did not change is one failed attempt, and the round ends.
    let (r, calls) = run(true);
    assert_eq!((r.attempts, r.successes, calls), (2, 0, 2));
    assert_eq!(r.failures.get("no_grasp"), Some(&2));
    assert_eq!(r.round_ends.get("no_grasp"), Some(&2));
    assert_eq!(r.cr, Some(0.0));
    // Nothing in view: not an attempt; the objects left count against CR.
    let (r, calls) = run(false);
    assert_eq!((r.attempts, calls), (0, 2));
    assert_eq!(r.round_ends.get("view_clear"), Some(&2));
    assert_eq!(r.cr, Some(0.0));
    let md = results_markdown(&r);
    assert!(md.contains("Rounds ended: view_clear 2."), "{md}");
}

#[test]
fn the_simulated_trial_runs_behind_the_robot_files_safety_layer() {
    // A layer whose largest joint step (0.05 rad) no attempt can keep to: every attempt that
    // moves is refused by the layer, and the results say so.
    let (base, lib) = ssgrasp::sim::cell::load_scene("pile").unwrap();
    let mut planner = SingleViewPlanner::new(
        PlannerConfig::default(),
        ssgrasp::robot::Approach::default(),
        ssgrasp::robot::GripperGeometry::default(),
        GeometricScorer::default(),
    );
    let cfg = SimCellConfig {
        safety: SafetyConfig {
            max_joint_step: 0.05,
            ..SafetyConfig::default()
        },
        ..SimCellConfig::default()
    };
    let run = clutter_run(1, 3, 2, 4);
    let r = run_sim_trial(
        &base,
        &lib,
        &mut planner,
        &run,
        &cfg,
        &mut |_| {},
        &Recorder::disabled(),
    )
    .unwrap();
    let moved: Vec<_> = r
        .log
        .iter()
        .filter(|a| a.verdict.failure != Some(Failure::NoGrasp))
        .collect();
    assert!(!moved.is_empty(), "{r:?}");
    for a in moved {
        assert_eq!(a.verdict.failure, Some(Failure::Refused), "{:?}", a.verdict);
        assert!(
            a.verdict.detail.contains("maximum step"),
            "{}",
            a.verdict.detail
        );
    }
}

#[test]
fn a_trial_whose_settings_break_the_robot_files_limits_is_refused_at_start() {
    use ssgrasp::jobs::TrialJob;
    use ssgrasp::settings::Settings;
    let dir = std::env::temp_dir().join(format!("ssgrasp-tight-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let file = dir.join("tight.toml");
    for (safety, key) in [
        ("max_grip_force = 5.0", "exec.grip_force"),
        ("max_tcp_speed = 0.01", "exec.speed"),
    ] {
        std::fs::write(&file, format!("adapter = \"sim\"\n[safety]\n{safety}\n")).unwrap();
        let job = TrialJob {
            mode: Mode::Single,
            rounds: 1,
            seed: 1,
            scene: None,
            model: None,
            robot: file.display().to_string(),
            settings: Settings::default(),
        };
        let out = dir.join("out");
        let e = job
            .run(&out, &Recorder::disabled(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains(key) && e.contains("refuse every attempt"), "{e}");
        assert!(!out.join("results.json").exists());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `rounds` rounds of VGN's protocol (5 objects, two failures in a row end a round).
fn vgn_run(rounds: usize, seed: u64) -> TrialRun {
    TrialRun {
        mode: Mode::Vgn,
        rounds,
        seed,
        protocol: Protocol::default(),
        invocation: serde_json::Value::Null,
        settings: serde_json::Value::Null,
    }
}

#[test]
fn a_vgn_round_follows_vgns_rules_and_judges_both_ways() {
    let (base, lib) = ssgrasp::sim::cell::load_scene("vgn_pile").unwrap();
    let mut planner = SingleViewPlanner::new(
        PlannerConfig::default(),
        ssgrasp::robot::Approach::default(),
        ssgrasp::robot::GripperGeometry::default(),
        GeometricScorer::default(),
    );
    let cfg = SimCellConfig::default();
    let r = run_sim_trial(
        &base,
        &lib,
        &mut planner,
        &vgn_run(1, 3),
        &cfg,
        &mut |_| {},
        &Recorder::disabled(),
    )
    .unwrap();
    assert_eq!(r.mode, "vgn");
    assert!(r.attempts >= 1, "{:?}", r.round_ends);
    assert_eq!(r.round_ends.values().sum::<usize>(), 1);
    let end = r.round_ends.keys().next().unwrap().clone();
    assert!(
        ["cleared", "failures_in_a_row", "no_grasp", "view_clear"].contains(&end.as_str()),
        "{end}"
    );
    // A ✗ only ends the round; it is never an attempt.
    assert!(r
        .log
        .iter()
        .all(|a| a.verdict.failure != Some(Failure::NoGrasp)));
    // No two failures in a row before the last attempt; two at the end if that ended it.
    let fails: Vec<bool> = r.log.iter().map(|a| !a.verdict.success).collect();
    let n = fails.len();
    assert!(
        fails[..n.saturating_sub(1)]
            .windows(2)
            .all(|w| !(w[0] && w[1])),
        "{fails:?}"
    );
    if end == "failures_in_a_row" {
        assert!(n >= 2 && fails[n - 1] && fails[n - 2], "{fails:?}");
    }
    // Every attempt is judged by VGN's test too, and a strict success passes it.
    for a in &r.log {
        let weak = a.verdict.weak.expect("VGN's test judged");
        assert!(weak || !a.verdict.success, "{:?}", a.verdict);
    }
    let weak_sr = r.weak_sr.unwrap();
    assert!(
        weak_sr >= r.sr - 1e-9,
        "VGN's test {weak_sr} below ours {}",
        r.sr
    );
    assert!((0.0..=1.0).contains(&r.cr.unwrap()));
    let md = results_markdown(&r);
    assert!(md.contains("VGN's test"), "{md}");

    // A planner that finds nothing ends each round without an attempt.
    let mut blind = Blind {
        sees: true,
        calls: 0,
    };
    let r = run_sim_trial(
        &base,
        &lib,
        &mut blind,
        &vgn_run(2, 3),
        &cfg,
        &mut |_| {},
        &Recorder::disabled(),
    )
    .unwrap();
    assert_eq!((r.attempts, blind.calls), (0, 2));
    assert_eq!(r.round_ends.get("no_grasp"), Some(&2));
    assert_eq!(r.cr, Some(0.0));
}
