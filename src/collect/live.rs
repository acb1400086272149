//! The collection cell without a simulator (a real arm behind the safety layer), for the one
//! loop of [`super::run`]. What the simulated loop does by resetting the scene from its file, the
//! operator does by hand: after every `rearrange_every` pushes, and whenever a push left the
//! scene unchanged (or none could be planned or executed), the loop asks the operator to
//! re-arrange the objects (through an [`Operator`], so tests script the answers).
//!
//! The dataset stops at exactly `samples` (the last arrangement's samples are cut). A resumed
//! run checks the manifest's config, drops a half-written scene and appends new arrangements
//! (a real scene cannot be replayed, so the arrangements after a resume are new ones).
//! `collect_log.jsonl` holds the same arrangement and push records as the simulated loop's,
//! without the fields that need simulator truth (objects on the table, grasp targets, names,
//! label agreement).

use super::cell::{CellTruth, CollectCell, LoopState, PushFrame};
use super::log::Log;
use super::push::PushConfig;
use super::records::{Progress, PushRecord, StageTimes};
use super::resume::{open_dataset, total, Before};
use super::run::{run_loop, LoopJob};
use crate::dataset::{Manifest, MANIFEST};
use crate::error::{Error, Result};
use crate::grasp::pipeline::LabelConfig;
use crate::hardware::moves::go_home;
use crate::hardware::safety::Safe;
use crate::hardware::Robot;
use crate::recon::pipeline::ReconstructConfig;
use crate::recon::views::ViewSphere;
use crate::rng::Rng;
use crate::robot::RobotModel;
use crate::trial::operator::{Operator, Reply};
use crate::viz::Recorder;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Settings of a live collection run.
#[derive(Clone, Debug, Serialize)]
pub struct LiveConfig {
    /// Samples the dataset must hold at the end (exactly).
    pub samples: u64,
    /// Seed of the labelling and push planning.
    pub seed: u64,
    /// Views per arrangement.
    pub views: usize,
    /// Where the views are taken.
    pub sphere: ViewSphere,
    /// Pushes between two re-arrangements by the operator.
    pub rearrange_every: usize,
    /// Reconstruction settings.
    pub recon: ReconstructConfig,
    /// Labelling settings.
    pub label: LabelConfig,
    /// Push settings.
    pub push: PushConfig,
    /// Centre of the workspace on the table (xy, robot base frame, m): pushes aim inside it.
    pub workspace_center: [f32; 2],
    /// Give up after this many arrangements in one process.
    pub max_arrangements: u64,
    /// Timeout of the moves home (s).
    pub move_timeout: f64,
}

/// What a live run did (`collect_report.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct LiveReport {
    /// The adapter, as `--robot` named it.
    pub robot: String,
    /// Samples the dataset must hold.
    pub target_samples: u64,
    /// Samples in the dataset at the end.
    pub samples: u64,
    /// Arrangements (scenes) in the dataset.
    pub arrangements: u64,
    /// Arrangements captured and labelled by this process.
    pub arrangements_this_run: u64,
    /// Pushes that changed the scene (this process).
    pub pushes_changed: u64,
    /// Pushes that did not, failed, or found nothing to push (this process).
    pub pushes_unchanged: u64,
    /// Times the operator re-arranged the scene (this process).
    pub rearrangements: u64,
    /// Whether the operator quit before the dataset was full (resume it with `--resume`).
    pub quit: bool,
    /// Seconds per stage (this process).
    pub seconds: StageTimes,
    /// Wall time of this process (s).
    pub wall_seconds_this_run: f64,
    /// Commands the safety layer passed and refused.
    pub safety_passed: usize,
    /// Commands the safety layer refused.
    pub safety_refused: usize,
}

/// The manifest's `config`: the labelling configuration plus a `collect_live` object.
fn manifest_config(cfg: &LiveConfig) -> Result<serde_json::Value> {
    let enc = |e: serde_json::Error| Error::invalid("collect config", e.to_string());
    let mut v = serde_json::to_value(&cfg.label).map_err(enc)?;
    let live = serde_json::json!({
        "samples": cfg.samples,
        "seed": cfg.seed,
        "views": cfg.views,
        "rearrange_every": cfg.rearrange_every,
        "recon": serde_json::to_value(&cfg.recon).map_err(enc)?,
        "push": serde_json::to_value(&cfg.push).map_err(enc)?,
        "workspace_center": cfg.workspace_center,
    });
    let mut live = live;
    if cfg.sphere != ViewSphere::default() {
        live["view_sphere"] = serde_json::to_value(&cfg.sphere).map_err(enc)?;
    }
    match v.as_object_mut() {
        Some(o) => {
            o.insert("collect_live".into(), live);
        }
        None => v = serde_json::json!({ "label": v, "collect_live": live }),
    }
    Ok(v)
}

/// A real arm with its operator, who arranges the objects and re-arranges them when asked.
struct LiveCell<'a, R: Robot> {
    robot: &'a mut Safe<R>,
    cfg: &'a LiveConfig,
    operator: &'a mut dyn Operator,
    /// Whether the operator has arranged the first scene.
    started: bool,
    /// The arrangement after which the operator last re-arranged, and pushes since.
    episode: u64,
    step: u64,
    since_rearrange: usize,
    rearrangements: u64,
}

impl<R: Robot> CollectCell for LiveCell<'_, R> {
    fn robot(&mut self) -> &mut dyn Robot {
        self.robot
    }

    fn model(&self) -> &RobotModel {
        self.robot.model()
    }

    fn first(&self, done: u64) -> u64 {
        done
    }

    fn prepare(&mut self, _k: u64, _state: &mut LoopState) -> Result<bool> {
        if !self.started {
            self.started = true;
            let p = "arrange the objects on the table for collection";
            return Ok(self.operator.confirm(p)? != Reply::Quit);
        }
        Ok(true)
    }

    fn place(&self, k: u64) -> (u64, u64, String) {
        let (episode, step) = (self.episode, self.step);
        (
            episode,
            step,
            format!("live arrangement {k} (re-arranged {episode}, push {step})"),
        )
    }

    fn truth(&self, _seed: u64) -> Result<Option<CellTruth<'_>>> {
        Ok(None)
    }

    fn push_follows(&self, _k: u64) -> bool {
        self.since_rearrange < self.cfg.rearrange_every
    }

    fn push_rng(&self, k: u64) -> Rng {
        Rng::new(self.cfg.seed).fork(0x9054 + k)
    }

    fn push_frame(&self, fitted_z: f32) -> PushFrame {
        PushFrame {
            table_z: fitted_z,
            center: self.cfg.workspace_center,
            finger_length: self.cfg.label.gripper.finger_length,
        }
    }

    fn logs_push(&self, _k: u64) -> bool {
        true
    }

    fn go_home(&mut self) -> Result<()> {
        go_home(self.robot, self.cfg.move_timeout)?;
        self.robot
            .open_gripper(self.cfg.label.gripper.max_opening)?;
        self.robot.wait(0.2)
    }

    fn clear_fallen(&mut self) -> Result<Vec<u32>> {
        Ok(vec![])
    }

    /// Stops the arm; after a safety stop the operator checks it before it is reset.
    fn push_failed(&mut self, attempt: usize, e: &Error) -> Result<bool> {
        let _ = self.robot.stop();
        self.operator
            .say(&format!("push {attempt}: {e}; the arm was stopped"))?;
        if let Some(why) = self.robot.stopped().map(str::to_string) {
            let p =
                format!("the safety layer stopped ({why}): check the arm, then Enter to reset it");
            if self.operator.confirm(&p)? == Reply::Quit {
                return Ok(false);
            }
            self.robot.reset();
        }
        Ok(true)
    }

    /// A push that changed the scene makes the next arrangement; otherwise (none, unchanged, or
    /// `rearrange_every` reached) the operator re-arranges the objects.
    fn after(&mut self, k: u64, push: Option<&PushRecord>) -> Result<bool> {
        if push.is_some() {
            self.since_rearrange += 1;
        }
        if push.is_some_and(|p| p.changed) {
            self.step += 1;
            return Ok(true);
        }
        let why = if push.is_none() {
            format!("{} pushes since the last arrangement", self.since_rearrange)
        } else {
            "the push did not change the scene".into()
        };
        let p = format!("{why}: re-arrange the objects on the table");
        let quit = self.operator.confirm(&p)? == Reply::Quit;
        self.rearrangements += 1;
        self.since_rearrange = 0;
        self.step = 0;
        self.episode = k + 1;
        Ok(!quit)
    }

    fn next(&self, k: u64) -> u64 {
        k + 1
    }
}

/// Runs (or resumes) live collection into `out` until it holds exactly `cfg.samples` samples,
/// or the operator quits (the dataset is then complete up to its last arrangement and can be
/// resumed). `progress` is called after each arrangement with (samples, target).
pub fn collect_live<R: Robot>(
    robot: &mut Safe<R>,
    out: &Path,
    cfg: &LiveConfig,
    resume: bool,
    operator: &mut dyn Operator,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<LiveReport> {
    if cfg.samples == 0 || cfg.views == 0 {
        return Err(Error::invalid(
            "collect",
            "samples and views must be at least 1",
        ));
    }
    cfg.recon
        .validate()
        .map_err(|m| Error::invalid("collect recon", m))?;
    cfg.label.validate()?;
    let config = manifest_config(cfg)?;
    let before = Before::of(out);
    live_into(robot, out, cfg, config, resume, operator, progress)
        .map_err(|e| before.failed(out, e))
}

/// [`collect_live`] once its settings are checked.
fn live_into<R: Robot>(
    robot: &mut Safe<R>,
    out: &Path,
    cfg: &LiveConfig,
    config: serde_json::Value,
    resume: bool,
    operator: &mut dyn Operator,
    progress: &mut dyn FnMut(u64, u64),
) -> Result<LiveReport> {
    let wall = Instant::now();
    let exists = out.join(MANIFEST).exists();
    let writer = open_dataset(out, config, cfg.seed, &cfg.label, resume)?;
    let scenes = writer.manifest().scenes.len() as u64;
    let mut state = LoopState {
        log: Log::open(out, exists, scenes, (0, 1))?,
        progress: Progress {
            target: cfg.samples,
            ..Default::default()
        },
    };
    let job = LoopJob {
        quota: cfg.samples,
        seed: cfg.seed,
        views: cfg.sphere.views(cfg.views),
        recon: &cfg.recon,
        label: &cfg.label,
        push: &cfg.push,
        max_arrangements: cfg.max_arrangements,
        truth_labels: false,
    };
    let mut cell = LiveCell {
        robot,
        cfg,
        operator,
        started: false,
        episode: scenes,
        step: 0,
        since_rearrange: 0,
        rearrangements: 0,
    };
    let end = run_loop(
        &mut cell,
        &job,
        writer,
        &mut state,
        out,
        &Recorder::disabled(),
        &mut |p| progress(p.samples, p.target),
    )?;
    let m = Manifest::load(out)?;
    let p = &state.progress;
    Ok(LiveReport {
        robot: String::new(),
        target_samples: cfg.samples,
        samples: total(&m),
        arrangements: m.scenes.len() as u64,
        arrangements_this_run: p.arrangements_this_run,
        pushes_changed: p.pushes_changed,
        pushes_unchanged: p.pushes - p.pushes_changed,
        rearrangements: cell.rearrangements,
        quit: end.quit,
        seconds: end.seconds,
        wall_seconds_this_run: wall.elapsed().as_secs_f64(),
        safety_passed: cell.robot.stats().passed,
        safety_refused: cell.robot.stats().refused,
    })
}
