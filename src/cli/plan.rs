//! `ssgrasp plan`: plans grasps on one frame of a capture directory (the paper's Figure 12
//! pipeline), prints the ranking and writes it as JSON.

use crate::camera::capture_io::Captures;
use crate::grasp::GripperGeometry;
use crate::plan::single_view::{GeometricScorer, PlannerConfig, SingleViewPlanner};
use crate::plan::{GraspPlanner, Plan};
use crate::robot::RobotModel;
use anyhow::Context;
use clap::Args;
use serde::Serialize;
use std::path::{Path, PathBuf};

/// Arguments of `ssgrasp plan`.
#[derive(Debug, Args)]
pub struct PlanArgs {
    /// Capture directory (camera.json + depth PNGs, as written by `ssgrasp scene`).
    #[arg(long)]
    pub captures: PathBuf,
    /// Index of the frame to plan on (0-based, in camera.json order).
    #[arg(long, default_value_t = 0)]
    pub frame: usize,
    /// Trained classifier file, or `geometric` for the no-learning baseline.
    #[arg(long, default_value = "geometric")]
    pub model: String,
    /// Seed of the candidate sampling.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Ranked grasps printed (all are written to the JSON).
    #[arg(long, default_value_t = 10)]
    pub top: usize,
    /// JSON file to write the ranking to (nothing is written without it).
    #[arg(long)]
    pub out: Option<PathBuf>,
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
}

/// Builds the planner named by `model` (`geometric` or a model file).
pub fn make_planner(model: &str, cfg: PlannerConfig) -> anyhow::Result<Box<dyn GraspPlanner>> {
    if model == "geometric" {
        return Ok(Box::new(SingleViewPlanner::new(
            cfg,
            GripperGeometry::default(),
            GeometricScorer::default(),
        )));
    }
    let path = Path::new(model);
    if !path.is_file() {
        anyhow::bail!("--model {model}: no such model file (or pass `geometric`)");
    }
    crate::plan::learned::planner(path, cfg).with_context(|| format!("loading model {model}"))
}

/// Runs `ssgrasp plan`.
pub fn run(a: &PlanArgs) -> anyhow::Result<()> {
    let caps = Captures::load(&a.captures)
        .with_context(|| format!("reading captures {}", a.captures.display()))?;
    let n = caps.frames.len();
    let Some(frame) = caps.frames.get(a.frame) else {
        anyhow::bail!(
            "--frame {}: {} holds {n} frame{} (valid: 0..={})",
            a.frame,
            a.captures.display(),
            if n == 1 { "" } else { "s" },
            n.saturating_sub(1)
        );
    };
    let model = RobotModel::default_arm();
    if frame.joints.len() != model.arm_joints().len() {
        anyhow::bail!(
            "{}: frame {} has {} joint values, the arm has {}",
            a.captures.join("camera.json").display(),
            a.frame,
            frame.joints.len(),
            model.arm_joints().len()
        );
    }
    let cfg = PlannerConfig {
        seed: a.seed,
        ..Default::default()
    };
    let mut planner = make_planner(&a.model, cfg)?;
    let plan: Plan = planner.plan(frame, &model, &frame.joints)?;
    print_plan(&plan, &planner.name(), a.top);
    if let Some(out) = &a.out {
        let file = PlanFile {
            captures: a.captures.display().to_string(),
            frame: a.frame,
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
    println!("rank  score   width  approach (world)        feasible");
    for g in plan.ranked.iter().take(top) {
        let a = g.pose.rotation * crate::math::Vec3::x();
        let p = g.pose.translation.vector;
        println!(
            "{:>4}  {:.3}  {:>5.1} mm  ({:+.2} {:+.2} {:+.2}) at ({:.3} {:.3} {:.3})  {}",
            g.rank,
            g.score,
            g.width * 1e3,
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
