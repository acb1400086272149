//! `ssgrasp trial`: the paper's grasp experiments in simulation (single target or clutter).

use crate::plan::single_view::PlannerConfig;
use crate::sim::cell::load_scene;
use crate::trial::experiment::{
    results_markdown, run_clutter, run_single, Attempt, ExperimentConfig,
};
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
    /// Clearance of the wrist and camera from the view's points (m).
    #[arg(long)]
    pub hand_margin: Option<f32>,
    /// Height above the grasp of the waypoint the hand descends from (m; 0 = off).
    #[arg(long)]
    pub approach_height: Option<f32>,
    /// Lift speed (m/s).
    #[arg(long)]
    pub lift_speed: Option<f32>,
}

/// Runs `ssgrasp trial`.
pub fn run(a: &TrialArgs) -> anyhow::Result<()> {
    let scene = a.scene.clone().unwrap_or_else(|| match a.mode {
        Mode::Single => "single".into(),
        Mode::Clutter => "pile".into(),
    });
    let (base, lib) = load_scene(&scene)?;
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
    if let Some(v) = a.hand_margin {
        pcfg.hand_margin = v;
    }
    // The planner checks what the executor will do.
    pcfg.open_margin = e.open_margin;
    pcfg.approach_height = e.approach_height;
    pcfg.pregrasp = e.pregrasp;
    pcfg.lift = e.lift;
    let model = a
        .model
        .as_ref()
        .map_or("geometric".to_string(), |p| p.display().to_string());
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
