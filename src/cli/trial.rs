//! `ssgrasp trial`: the paper's grasp experiments in simulation (single target or clutter).

use crate::grasp::GripperGeometry;
use crate::plan::single_view::{GeometricScorer, PlannerConfig, SingleViewPlanner};
use crate::plan::GraspPlanner;
use crate::sim::cell::load_scene;
use crate::trial::experiment::{
    results_markdown, run_clutter, run_single, Attempt, ExperimentConfig,
};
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
    /// Trained classifier file; without it the no-learning geometric baseline plans.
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
}

/// Runs `ssgrasp trial`.
pub fn run(a: &TrialArgs) -> anyhow::Result<()> {
    let scene = a.scene.clone().unwrap_or_else(|| match a.mode {
        Mode::Single => "single".into(),
        Mode::Clutter => "pile".into(),
    });
    let (base, lib) = load_scene(&scene)?;
    let cfg = ExperimentConfig {
        rounds: a.rounds,
        attempts_per_object: a.attempts,
        seed: a.seed,
        ..Default::default()
    };
    let pcfg = PlannerConfig {
        seed: a.seed,
        ..Default::default()
    };
    let mut planner: Box<dyn GraspPlanner> = match &a.model {
        None => Box::new(SingleViewPlanner::new(
            pcfg,
            GripperGeometry::default(),
            GeometricScorer::default(),
        )),
        Some(path) => crate::plan::learned::planner(path, pcfg)?,
    };
    let mut progress = |at: &Attempt| {
        eprintln!(
            "round {} attempt {}: {} {}{}",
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
                .unwrap_or_default()
        );
    };
    let results = match a.mode {
        Mode::Single => run_single(&base, &lib, planner.as_mut(), &cfg, &mut progress)?,
        Mode::Clutter => run_clutter(&base, &lib, planner.as_mut(), &cfg, &mut progress)?,
    };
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
