//! The simulated pipeline's steps as library calls over typed settings: a collection run and a
//! trial, each writing the files its command writes (training is [`crate::learn::job`]). The
//! commands, and `table` and `demo` which chain them, call these.

use crate::collect::config::CollectConfig;
use crate::collect::records::{CollectReport, Progress};
use crate::collect::run::collect;
use crate::dataset::MANIFEST;
use crate::error::{write_atomic, Error, Result};
use crate::grasp::pipeline::LabelConfig;
use crate::hardware::checks;
use crate::hardware::safety::SafetyConfig;
use crate::outputs::{check_out, remove_stale_temps, OutLock, Owned};
use crate::robot::RobotModel;
use crate::robot_file::RobotConfig;
use crate::settings::Settings;
use crate::sim::cell::load_scene;
use crate::trial::executor::ExecConfig;
use crate::trial::protocol::{run_trial, Mode, TrialRun};
use crate::trial::results::{Attempt, Results};
use crate::trial::sim_cell::{SimCellConfig, SimTrialCell};
use crate::viz::Recorder;
use std::path::{Path, PathBuf};

/// Name of a collection's report in its dataset directory.
pub const COLLECT_REPORT: &str = "collect_report.json";

/// What a collection writes into its dataset folder.
pub const DATASET: Owned = Owned {
    marker: MANIFEST,
    what: "a dataset",
    entries: &[
        MANIFEST,
        "train_*.npz",
        "test_*.npz",
        crate::collect::run::LOG,
        COLLECT_REPORT,
    ],
};

/// Locks a dataset folder for a collection and refuses one holding other files.
pub fn open_dataset_dir(out: &Path) -> Result<OutLock> {
    let lock = OutLock::acquire(out, "collect")?;
    // A dataset there is refused without resuming by `collect::resume::open_dataset`.
    if !out.join(MANIFEST).exists() {
        // A folder of other files, or of shards without a manifest, is not a dataset to add to.
        check_out(out, &DATASET, false, &[])?;
    }
    Ok(lock)
}

/// A simulated collection run (`ssgrasp collect`).
#[derive(Clone, Debug)]
pub struct CollectJob {
    /// Scene file or built-in name.
    pub scene: String,
    /// Samples of the whole dataset (all shards together).
    pub samples: u64,
    /// Seed of everything.
    pub seed: u64,
    /// Views per arrangement.
    pub views: usize,
    /// Pushes per episode before the scene is reset from the file.
    pub pushes: usize,
    /// This process's part `(I, N)` of the arrangements.
    pub shard: (u64, u64),
    /// Continue the dataset in the output directory.
    pub resume: bool,
    /// Label on the simulator's true surfaces instead of the reconstruction.
    pub truth_labels: bool,
    /// `sim` (the embedded arm) or a robot file for the sim adapter (its arm is simulated).
    pub robot: String,
    /// Reconstruction, labelling, push and cell settings.
    pub settings: Settings,
}

impl CollectJob {
    /// Collects into `out` (refusing a dataset there unless resuming) and writes
    /// `collect_report.json`.
    pub fn run(
        &self,
        out: &Path,
        rec: &Recorder,
        progress: &mut dyn FnMut(&Progress),
    ) -> Result<CollectReport> {
        let _lock = open_dataset_dir(out)?;
        let (spec, lib) = load_scene(&self.scene)?;
        let s = &self.settings;
        let robot = RobotConfig::from_arg(&self.robot)?;
        let arm = robot.sim_cell(&s.cell)?;
        let model = arm.model();
        let label = labelling_for(&s.label, &model)?;
        let cfg = CollectConfig {
            samples: self.samples,
            seed: self.seed,
            views: self.views,
            sphere: robot.view_sphere(),
            pushes: self.pushes,
            shard: self.shard,
            recon: s.recon.clone(),
            label,
            push: s.push.clone(),
            robot: arm,
            safety: robot.safety.clone(),
            max_arrangements: 1000,
            truth_labels: self.truth_labels,
        };
        let report = collect(&spec, &lib, out, &cfg, self.resume, rec, progress)?;
        let json = serde_json::to_string_pretty(&report)
            .map_err(|e| Error::invalid("collect report", e.to_string()))?;
        write_atomic(&out.join(COLLECT_REPORT), json.as_bytes())?;
        Ok(report)
    }
}

/// A trial in the simulated cell (`ssgrasp trial`).
#[derive(Clone, Debug)]
pub struct TrialJob {
    /// Single target or clutter.
    pub mode: Mode,
    /// Sets (single) or rounds (clutter).
    pub rounds: usize,
    /// Seed of the arrangements and the planner's sampling.
    pub seed: u64,
    /// Scene (default: `single` or `pile` by mode).
    pub scene: Option<String>,
    /// Trained classifier file; `None` plans with the no-learning geometric baseline.
    pub model: Option<PathBuf>,
    /// The robot file (or `sim`) it was started with, recorded in the results.
    pub robot: String,
    /// Planner, approach, executor, protocol and cell settings (the planner's seed is
    /// `seed`).
    pub settings: Settings,
}

impl TrialJob {
    /// The scene this trial runs: `scene`, else the built-in `single` or `pile` by mode.
    pub fn scene_arg(&self) -> String {
        self.scene.clone().unwrap_or_else(|| match self.mode {
            Mode::Single => "single".into(),
            Mode::Clutter => "pile".into(),
            Mode::Vgn => "vgn_pile".into(),
        })
    }

    /// The planner argument: the model file, or `geometric`.
    pub fn planner_name(&self) -> String {
        self.model
            .as_ref()
            .map_or("geometric".to_string(), |p| p.display().to_string())
    }

    /// The settings the trial runs with: `settings` with the planner seeded by `seed`.
    pub fn resolved(&self) -> Settings {
        let mut s = self.settings.clone();
        s.planner.seed = self.seed;
        s
    }

    /// The trial's identity: protocol, rounds, seed and the settings recorded with its results.
    pub fn trial_run(&self) -> TrialRun {
        let s = self.resolved();
        TrialRun {
            mode: self.mode,
            rounds: self.rounds,
            seed: self.seed,
            protocol: s.protocol.clone(),
            invocation: serde_json::json!({
                "mode": self.mode.name(),
                "rounds": self.rounds,
                "seed": self.seed,
                "scene": self.scene,
                "model": self.planner_name(),
                "robot": self.robot,
            }),
            settings: s.to_json(),
        }
    }

    /// Runs the trial and writes `results.json` and `results.md` into `out`; `rec` sees every
    /// attempt, `progress` each verdict.
    pub fn run(
        &self,
        out: &Path,
        rec: &Recorder,
        progress: &mut dyn FnMut(&Attempt),
    ) -> Result<Results> {
        let _lock = OutLock::acquire(out, "trial")?;
        // A run killed while writing its results left a temporary file; this run rewrites them.
        remove_stale_temps(out);
        let (base, lib) = load_scene(&self.scene_arg())?;
        let s = self.resolved();
        let robot = RobotConfig::from_arg(&self.robot)?;
        let arm = robot.sim_cell(&s.cell)?;
        let model = arm.model();
        let mut planner = crate::plan::learned::planner_named(
            &self.planner_name(),
            s.planner.clone(),
            s.approach.clone(),
            model.gripper(),
        )?;
        let safety = robot.safety.clone();
        check_exec_within(&s.exec, &safety, &model)?;
        let cell = SimCellConfig {
            exec: s.exec.clone(),
            approach: s.approach.clone(),
            robot: arm,
            safety,
        };
        let run = self.trial_run();
        let mut sim =
            SimTrialCell::new(run.mode, &base, &lib, &run.protocol, &cell, run.seed, rec)?;
        // Written after every attempt, so a stopped run keeps what it did.
        Ok(run_trial(&mut sim, planner.as_mut(), &run, progress, Some(out))?.results)
    }
}

/// The labelling settings for `model`'s gripper: `label.gripper` comes from the URDF, and a
/// settings file that sets another one is refused.
pub fn labelling_for(label: &LabelConfig, model: &RobotModel) -> Result<LabelConfig> {
    let default = LabelConfig::default().gripper;
    if label.gripper != default && label.gripper != model.gripper() {
        return Err(Error::invalid(
            "label.gripper",
            format!(
                "{:?} differs from the robot's gripper {:?} ({}): the gripper comes from the URDF",
                label.gripper,
                model.gripper(),
                model.source()
            ),
        ));
    }
    Ok(LabelConfig {
        gripper: model.gripper(),
        ..label.clone()
    })
}

/// Refuses, before any attempt, executor settings that the safety layer would refuse at every
/// attempt (grip force, speeds, timeout), naming the setting and the limit.
fn check_exec_within(exec: &ExecConfig, safety: &SafetyConfig, model: &RobotModel) -> Result<()> {
    let l = safety.resolve(model)?;
    let named = |key: &str, r: Result<()>| {
        r.map_err(|e| {
            Error::invalid(
                format!("exec.{key}"),
                format!("{e}: the safety layer would refuse every attempt"),
            )
        })
    };
    named("grip_force", checks::check_grip_force(&l, exec.grip_force))?;
    named("speed", checks::check_linear_speed(&l, exec.speed))?;
    named(
        "lift_speed",
        checks::check_linear_speed(&l, exec.lift_speed),
    )?;
    named(
        "timeout",
        checks::check_timeout(&l, exec.timeout, "timeout"),
    )
}
