//! `ssgrasp trial`: the paper's grasp experiments in simulation (single target or clutter).
//! With `--robot FILE.toml` naming a live adapter, the same protocols run on that arm behind
//! the safety layer and the operator judges each attempt on the console
//! ([`crate::trial::operator`]).

use crate::grasp::GripperGeometry;
use crate::hardware::config::{AdapterKind, RobotConfig};
use crate::plan::single_view::PlannerConfig;
use crate::sim::cell::load_scene;
use crate::trial::experiment::{
    results_markdown, run_clutter, run_single, Attempt, ExperimentConfig,
};
use crate::trial::operator::{run_operator_trial, Console, Ended, OperatorConfig};
use crate::viz::Recorder;
use anyhow::Context;
use clap::{Args, ValueEnum};
use std::path::PathBuf;

/// Experiment protocol.
#[derive(Clone, Copy, Debug, ValueEnum)]
pub enum Mode {
    /// Each unknown object alone, `--attempts` per object per set.
    Single,
    /// Six objects piled, up to 10 attempts a round, grasped objects removed.
    Clutter,
}

/// Arguments of `ssgrasp trial`.
#[derive(Debug, Args)]
pub struct TrialArgs {
    /// Single target or clutter.
    #[arg(long, value_enum, default_value = "clutter")]
    pub mode: Mode,
    /// Trained classifier file (or `geometric`); without it the no-learning geometric baseline
    /// plans.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Scene giving the table and arrangement (default: `single` or `pile` by mode).
    #[arg(long)]
    pub scene: Option<String>,
    /// Sets (single) or rounds (clutter).
    #[arg(long, default_value_t = 1)]
    pub rounds: usize,
    /// Attempts per object per set (single mode; the paper: 4).
    #[arg(long, default_value_t = 4)]
    pub attempts: usize,
    /// Seed of the arrangements and the planner's sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Output directory for results.json and results.md.
    #[arg(long, default_value = "out/trial")]
    pub out: PathBuf,
    /// Write a rerun recording of every attempt (view, candidates, chosen grasp, arm motion,
    /// verdict) to this .rrd file.
    #[arg(long)]
    pub rerun: Option<PathBuf>,
    /// Opening beyond the width measured between the fingers (m); planner and executor.
    #[arg(long)]
    pub open_margin: Option<f32>,
    /// Grip force (N; at most the finger joints' effort limit).
    #[arg(long)]
    pub grip_force: Option<f32>,
    /// Re-ranking weight of downward approaches (score + w · −approach_z).
    #[arg(long)]
    pub top_down_weight: Option<f32>,
    /// Re-ranking weight of the fingers' clearance from the view's points (0 = off).
    #[arg(long)]
    pub clearance_weight: Option<f32>,
    /// Finger clearance (m) beyond which more does not rank a grasp higher.
    #[arg(long, value_parser = parse_positive)]
    pub clearance_cap: Option<f32>,
    /// Clearance of the wrist and camera from the view's points (m).
    #[arg(long)]
    pub hand_margin: Option<f32>,
    /// Largest dip of the surface between the fingers (m): deeper is a gap between two objects.
    #[arg(long)]
    pub max_valley: Option<f32>,
    /// Angle (degrees) between closing axes within which a grasp near a failed one is alike
    /// (90 = any).
    #[arg(long)]
    pub failed_angle: Option<f32>,
    /// How far past the deepest point seen between the fingers the fingertips may reach (m).
    #[arg(long)]
    pub finger_reach: Option<f32>,
    /// Surface points the planner samples candidates on.
    #[arg(long)]
    pub samples: Option<usize>,
    /// Most candidates the planner scores.
    #[arg(long)]
    pub max_candidates: Option<usize>,
    /// Largest unseen fraction of a finger's volume at the grasp (0–1; 1 = off).
    #[arg(long)]
    pub max_unseen: Option<f32>,
    /// A grasp this close (m) to one that failed on the same scene, alike in closing axis, is
    /// not chosen again (0 = off).
    #[arg(long)]
    pub failed_radius: Option<f32>,
    /// Height above the grasp of the waypoint the hand descends from (m; 0 = off).
    #[arg(long)]
    pub approach_height: Option<f32>,
    /// Lift speed (m/s).
    #[arg(long)]
    pub lift_speed: Option<f32>,
    /// `sim` (the simulated cell, judged by simulator truth) or a robot file (TOML): with a
    /// `ros2` adapter the attempts run on that arm and the operator judges them on the console;
    /// --scene and --rerun do not apply.
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Real arm: where the gripper opens after an attempt, `x,y,z` of the tcp in the robot base
    /// frame (m), reached pointing down (default: at the home pose).
    #[arg(long, value_parser = parse_xyz)]
    pub drop_pose: Option<[f32; 3]>,
}

/// Parses a finite number greater than 0.
fn parse_positive(s: &str) -> Result<f32, String> {
    match s.trim().parse::<f32>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(format!("{s:?}: expected a number greater than 0")),
    }
}

/// Parses `x,y,z` (metres).
fn parse_xyz(s: &str) -> Result<[f32; 3], String> {
    let v: Vec<f32> = s
        .split(',')
        .map(|t| t.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("{s:?}: expected x,y,z in metres ({e})"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => Err(format!(
            "{s:?}: expected three finite numbers x,y,z in metres"
        )),
    }
}

/// The experiment and planner settings from the command line (the planner checks what the
/// executor will do).
fn configs(a: &TrialArgs) -> (ExperimentConfig, PlannerConfig) {
    let mut cfg = ExperimentConfig {
        rounds: a.rounds,
        attempts_per_object: a.attempts,
        seed: a.seed,
        ..Default::default()
    };
    let mut pcfg = PlannerConfig {
        seed: a.seed,
        ..Default::default()
    };
    let e = &mut cfg.exec;
    if let Some(v) = a.open_margin {
        e.open_margin = v;
    }
    if let Some(v) = a.grip_force {
        e.grip_force = v;
    }
    if let Some(v) = a.approach_height {
        e.approach_height = v;
    }
    if let Some(v) = a.lift_speed {
        e.lift_speed = v;
    }
    if let Some(v) = a.top_down_weight {
        pcfg.top_down_weight = v;
    }
    if let Some(v) = a.clearance_weight {
        pcfg.clearance_weight = v;
    }
    if let Some(v) = a.clearance_cap {
        pcfg.clearance_cap = v;
    }
    if let Some(v) = a.hand_margin {
        pcfg.hand_margin = v;
    }
    if let Some(v) = a.max_valley {
        pcfg.max_valley = v;
    }
    if let Some(v) = a.failed_angle {
        pcfg.failed_angle = v;
    }
    if let Some(v) = a.finger_reach {
        pcfg.finger_reach = v;
    }
    if let Some(v) = a.samples {
        pcfg.samples = v;
    }
    if let Some(v) = a.max_candidates {
        pcfg.max_candidates = v;
    }
    if let Some(v) = a.max_unseen {
        pcfg.max_unseen = v;
    }
    if let Some(v) = a.failed_radius {
        pcfg.failed_radius = v;
    }
    // The planner checks what the executor will do.
    pcfg.open_margin = e.open_margin;
    pcfg.approach_height = e.approach_height;
    pcfg.pregrasp = e.pregrasp;
    pcfg.lift = e.lift;
    (cfg, pcfg)
}

/// Runs `ssgrasp trial`.
pub fn run(a: &TrialArgs) -> anyhow::Result<()> {
    let robot = RobotConfig::from_arg(&a.robot)?;
    if robot.adapter != AdapterKind::Sim {
        return run_operator(a, &robot);
    }
    if a.drop_pose.is_some() {
        eprintln!("warning: --drop-pose applies to a real arm only; ignored");
    }
    let scene = a.scene.clone().unwrap_or_else(|| match a.mode {
        Mode::Single => "single".into(),
        Mode::Clutter => "pile".into(),
    });
    let (base, lib) = load_scene(&scene)?;
    let (mut cfg, pcfg) = configs(a);
    if robot.source.is_some() {
        // A robot file for the simulator: its [sim] settings; the trial builds the embedded arm
        // for every cell, so a hand-eye override or another URDF cannot apply.
        if robot.urdf.is_some() || robot.hand_eye.is_some() {
            anyhow::bail!(
                "--robot {}: the simulated trial builds the embedded arm with its own camera \
                 mount; leave `urdf` and `[hand_eye]` out (or use a `ros2` adapter)",
                a.robot
            );
        }
        cfg.robot = robot.sim_config();
    }
    let model = planner_name(a);
    let mut planner = super::plan::make_planner(&model, pcfg)?;
    let rec = match &a.rerun {
        Some(p) => Recorder::to_file(p)?,
        None => Recorder::disabled(),
    };
    let mut progress = |at: &Attempt| {
        eprintln!(
            "round {} attempt {}: {} {}{}{}",
            at.round,
            at.index,
            at.object.as_deref().unwrap_or("-"),
            if at.verdict.success {
                "success"
            } else {
                "fail"
            },
            at.verdict
                .failure
                .map(|f| format!(" ({f:?})"))
                .unwrap_or_default(),
            if at.verdict.detail.is_empty() {
                String::new()
            } else {
                format!(": {}", at.verdict.detail)
            }
        );
    };
    let results = match a.mode {
        Mode::Single => run_single(&base, &lib, planner.as_mut(), &cfg, &mut progress, &rec)?,
        Mode::Clutter => run_clutter(&base, &lib, planner.as_mut(), &cfg, &mut progress, &rec)?,
    };
    rec.finish()?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    crate::error::write_atomic(
        &a.out.join("results.json"),
        serde_json::to_string_pretty(&results)?.as_bytes(),
    )?;
    let md = results_markdown(&results);
    crate::error::write_atomic(&a.out.join("results.md"), md.as_bytes())?;
    println!("{md}");
    Ok(())
}

/// The planner argument of `make_planner`: the model file, or `geometric`.
fn planner_name(a: &TrialArgs) -> String {
    a.model
        .as_ref()
        .map_or("geometric".to_string(), |p| p.display().to_string())
}

/// `ssgrasp trial --robot FILE.toml` with a live adapter: the same protocol on that arm behind
/// the safety layer, judged by the operator on the console (stdin), results rewritten in --out
/// after every attempt.
fn run_operator(a: &TrialArgs, config: &RobotConfig) -> anyhow::Result<()> {
    if a.scene.is_some() || a.rerun.is_some() {
        eprintln!("warning: --scene and --rerun apply to the simulated cell only; ignored");
    }
    if config.adapter == AdapterKind::Replay {
        anyhow::bail!(
            "--robot {}: the replay adapter plays a recording and cannot move the arm; a trial \
             needs a live arm (adapter = \"ros2\")",
            a.robot
        );
    }
    let (cfg, pcfg) = configs(a);
    let mut planner = super::plan::make_planner(&planner_name(a), pcfg)?;
    let ocfg = OperatorConfig {
        clutter: matches!(a.mode, Mode::Clutter),
        rounds: a.rounds,
        attempts: match a.mode {
            Mode::Single => cfg.attempts_per_object,
            Mode::Clutter => cfg.clutter_attempts,
        },
        exec: cfg.exec.clone(),
        drop_position: a.drop_pose,
        seed: a.seed,
        ..Default::default()
    };
    let mut robot = config.open(None)?;
    let stdin = std::io::stdin();
    let mut console = Console::new(stdin.lock(), std::io::stderr());
    let run = run_operator_trial(
        &mut robot,
        planner.as_mut(),
        &GripperGeometry::default(),
        &ocfg,
        &mut console,
        Some(&a.out),
    )
    .with_context(|| {
        format!(
            "trial on {} (results so far in {})",
            a.robot,
            a.out.display()
        )
    })?;
    let stats = robot.stats();
    eprintln!(
        "{} ({} commands passed, {} refused by the safety layer); wrote {}",
        match run.ended {
            Ended::Done => "done",
            Ended::Quit => "quit by the operator",
        },
        stats.passed,
        stats.refused,
        a.out.join("results.json").display()
    );
    println!("{}", results_markdown(&run.results));
    Ok(())
}
