//! `ssgrasp plan`: plans grasps on one frame of a capture directory (the paper's Figure 12
//! pipeline), prints the ranking and writes it as JSON. With `--robot FILE.toml` the file's
//! arm model (URDF and hand-eye) plans; with `--live` the frame is captured from that robot
//! now (the arm is not moved).

use crate::camera::capture_io::{write_captures, Captures};
use crate::camera::DepthFrame;
use crate::hardware::Robot;
use crate::plan::PlannerConfig;
use crate::plan::{GraspPlanner, Plan};
use crate::robot::Approach;
use crate::robot::RobotModel;
use crate::robot_file::{AdapterKind, RobotConfig};
use anyhow::Context;
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `ssgrasp plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Capture directory (camera.json + depth PNGs, as written by `ssgrasp scene`).
    #[arg(long, required_unless_present = "live")]
    pub captures: Option<PathBuf>,
    /// Index of the frame to plan on (0-based, in camera.json order).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Trained classifier file, or `geometric` for the no-learning baseline.
    #[arg(long, default_value = "geometric")]
    pub model: String,
    /// Seed of the candidate sampling (`planner.seed`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ranked grasps printed (all are written to the JSON).
    #[arg(long, default_value_t = 10)]
    pub top: usize,
    /// JSON file to write the ranking to (nothing is written without it).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `sim` (the embedded arm) or a robot file (TOML) whose arm model (URDF, hand-eye) plans.
    #[arg(long, default_value = "sim")]
    pub robot: String,
    /// Capture one frame from the --robot (a `ros2` or `replay` adapter) where it stands now and
    /// plan on it instead of reading --captures; the arm is not moved.
    #[arg(long, conflicts_with_all = ["captures", "frame"])]
    pub live: bool,
    /// With --live: also write the frame as a capture directory (camera.json + one depth PNG),
    /// so the plan can be re-run offline with `--captures DIR --frame 0`.
    #[arg(long, requires = "live")]
    pub save_capture: Option<PathBuf>,
    /// Planner and approach settings.
    #[command(flatten)]
    pub settings: super::settings::SettingsArgs,
}

/// One stage's time in the JSON.
#[derive(Serialize)]
struct StageTime {
    stage: String,
    seconds: f64,
}

/// The JSON written by `ssgrasp plan`.
#[derive(Serialize)]
struct PlanFile<'a> {
    captures: String,
    frame: usize,
    frames: usize,
    planner: String,
    /// `ok` or `no feasible grasp` (the paper's ✗).
    status: &'static str,
    /// Rank of the chosen grasp.
    chosen: Option<usize>,
    pt_s: f64,
    stages: Vec<StageTime>,
    table_z: Option<f32>,
    points_above_table: usize,
    grasps: &'a [crate::plan::RankedGrasp],
    /// The resolved settings the plan was made with.
    settings: serde_json::Value,
}

/// Builds the planner named by `model` (`geometric` or a model file).
pub fn make_planner(
    model: &str,
    cfg: PlannerConfig,
    approach: Approach,
    gripper: crate::robot::GripperGeometry,
) -> anyhow::Result<Box<dyn GraspPlanner>> {
    crate::plan::learned::planner_named(model, cfg, approach, gripper)
        .with_context(|| format!("loading model {model}"))
}

/// Captures one frame from the robot file's adapter where the arm stands (no motion) and,
/// with `save`, writes it as a one-frame capture directory.
fn capture_live(config: &RobotConfig, save: Option<&Path>) -> anyhow::Result<DepthFrame> {
    if config.adapter == AdapterKind::Sim {
        anyhow::bail!(
            "--live captures from a real or replayed arm: pass --robot FILE.toml with adapter \
             \"ros2\" or \"replay\" (for the simulated cell, capture with `ssgrasp scene` and \
             plan with --captures)"
        );
    }
    let mut robot = config.open(None)?;
    let mut frame = robot.capture()?;
    if frame.joints.is_empty() {
        frame.joints = robot.joint_state()?.positions;
    }
    if let Some(dir) = save {
        write_captures(dir, std::slice::from_ref(&frame))?;
        eprintln!("wrote the frame to {}", dir.display());
    }
    Ok(frame)
}

/// Runs `ssgrasp plan`.
pub fn run(a: &PlanArgs) -> anyhow::Result<()> {
    let config = RobotConfig::from_arg(&a.robot)?;
    let model: RobotModel = config.model()?;
    // The frame, the file its errors name, the frames there, its index, and its name in the JSON.
    let (frame, source, n, frame_index, label) = match &a.captures {
        Some(dir) if !a.live => {
            let mut caps = Captures::load(dir)
                .with_context(|| format!("reading captures {}", dir.display()))?;
            let n = caps.frames.len();
            if a.frame >= n {
                anyhow::bail!(
                    "--frame {}: {} holds {n} frame{} (valid: 0..={})",
                    a.frame,
                    dir.display(),
                    if n == 1 { "" } else { "s" },
                    n.saturating_sub(1)
                );
            }
            let frame = caps.frames.swap_remove(a.frame);
            let label = dir.display().to_string();
            (frame, dir.join("camera.json"), n, a.frame, label)
        }
        _ => {
            let frame = capture_live(&config, a.save_capture.as_deref())?;
            let label = match &a.save_capture {
                Some(dir) => dir.display().to_string(),
                None => format!("live:{}", a.robot),
            };
            (frame, PathBuf::from(&a.robot), 1, 0, label)
        }
    };
    let frame = &frame;
    if frame.joints.len() != model.arm_joints().len() {
        anyhow::bail!(
            "{}: frame {} has {} joint values, the arm has {}",
            source.display(),
            frame_index,
            frame.joints.len(),
            model.arm_joints().len()
        );
    }
    let mut settings = a.settings.load()?;
    settings.planner.seed = a.seed;
    let mut planner = make_planner(
        &a.model,
        settings.planner.clone(),
        settings.approach.clone(),
        model.gripper(),
    )?;
    let plan: Plan = planner.plan(frame, &model, &frame.joints)?;
    print_plan(&plan, &planner.name(), a.top);
    if let Some(out) = &a.out {
        let file = PlanFile {
            captures: label.clone(),
            frame: frame_index,
            frames: n,
            planner: planner.name(),
            status: if plan.chosen.is_some() {
                "ok"
            } else {
                "no feasible grasp"
            },
            chosen: plan.chosen,
            pt_s: plan.pt_s,
            stages: plan
                .stages
                .iter()
                .map(|(s, t)| StageTime {
                    stage: s.clone(),
                    seconds: *t,
                })
                .collect(),
            table_z: plan.table_z,
            points_above_table: plan.points.len(),
            grasps: &plan.ranked,
            settings: settings.to_json(),
        };
        if let Some(dir) = out.parent().filter(|p| !p.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        }
        crate::error::write_atomic(out, serde_json::to_string_pretty(&file)?.as_bytes())?;
        eprintln!("wrote {}", out.display());
    }
    Ok(())
}

/// Prints the ranking, the chosen grasp (or ✗) and the stage times.
fn print_plan(plan: &Plan, name: &str, top: usize) {
    println!(
        "planner {name}: {} candidates on {} points above the table",
        plan.ranked.len(),
        plan.points.len()
    );
    println!("rank  score   width     clear   approach (world)        feasible");
    for g in plan.ranked.iter().take(top) {
        let a = g.pose.rotation * crate::math::Vec3::x();
        let p = g.pose.translation.vector;
        println!(
            "{:>4}  {:.3}  {:>5.1} mm  {:>4.1} mm  ({:+.2} {:+.2} {:+.2}) at ({:.3} {:.3} {:.3})  {}",
            g.rank,
            g.score,
            g.width * 1e3,
            g.clearance * 1e3,
            a.x,
            a.y,
            a.z,
            p.x,
            p.y,
            p.z,
            if g.feasible {
                "yes (chosen)".to_string()
            } else {
                format!("no: {}", g.reason.as_deref().unwrap_or("-"))
            }
        );
    }
    match plan.best() {
        Some(g) => println!("chosen: rank {} (score {:.3})", g.rank, g.score),
        None => println!("✗ no feasible grasp"),
    }
    let stages: Vec<String> = plan
        .stages
        .iter()
        .map(|(s, t)| format!("{s} {:.3} s", t))
        .collect();
    println!("PT {:.3} s ({})", plan.pt_s, stages.join(", "));
}
