//! The collection loop on a cell without a simulator (a real arm): the same capture, fusion,
//! labelling, dataset and push code as [`super::run`], over the [`Robot`] trait behind the
//! safety layer. What the simulated loop does by resetting the scene from its file, the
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

use crate::collect::capture::capture_views;
use crate::collect::push::{depth_change, execute_push, plan_pushes, PushConfig};
use crate::collect::records::{ArrangementRecord, PushRecord, StageTimes};
use crate::collect::resume::{cut_to, open_dataset, remove_strays, total};
use crate::collect::run::{LabelInputs, LOG};
use crate::dataset::build::add_scene;
use crate::dataset::Manifest;
use crate::error::{Error, Result};
use crate::grasp::pipeline::LabelConfig;
use crate::hardware::moves::go_home;
use crate::hardware::safety::Safe;
use crate::hardware::Robot;
use crate::math::Pt3;
use crate::recon::pipeline::{reconstruct, ReconstructConfig};
use crate::recon::views::ViewSphere;
use crate::rng::Rng;
use crate::trial::operator::{Operator, Reply};
use crate::viz::Recorder;
use serde::Serialize;
use std::io::Write;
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

/// One line of `collect_log.jsonl` (the simulated loop's format).
#[derive(Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum Line<'a> {
    Arrangement(&'a ArrangementRecord),
    Push(&'a PushRecord),
}

fn append_log(dir: &Path, line: &Line) -> Result<()> {
    let path = dir.join(LOG);
    let text =
        serde_json::to_string(line).map_err(|e| Error::invalid("collect log", e.to_string()))?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&path)
        .map_err(|e| Error::io(&path, e))?;
    writeln!(f, "{text}").map_err(|e| Error::io(&path, e))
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
    match v.as_object_mut() {
        Some(o) => {
            o.insert("collect_live".into(), live);
        }
        None => v = serde_json::json!({ "label": v, "collect_live": live }),
    }
    Ok(v)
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
    let wall = Instant::now();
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
    let mut writer = open_dataset(out, config, cfg.seed, &cfg.label, resume)?;
    let mut report = LiveReport {
        target_samples: cfg.samples,
        ..Default::default()
    };
    let views = ViewSphere::default().views(cfg.views);
    let off = Recorder::disabled();
    let model = robot.model().clone();
    let mut k = writer.manifest().scenes.len() as u64;
    let mut since_rearrange = 0usize;
    let mut step = 0u64;
    let mut episode = k;
    if operator.confirm("arrange the objects on the table for collection")? == Reply::Quit {
        report.quit = true;
    }
    while !report.quit && total(writer.manifest()) < cfg.samples {
        if report.arrangements_this_run >= cfg.max_arrangements {
            return Err(Error::invalid(
                "collection",
                format!(
                    "{} arrangements gave only {} of {} samples",
                    report.arrangements_this_run,
                    total(writer.manifest()),
                    cfg.samples
                ),
            ));
        }
        // Capture, fuse, label, write.
        let mut sec = StageTimes::default();
        let t = Instant::now();
        let cap = capture_views(robot, &model, &views, &mut |_, _| Ok(()))?;
        sec.capture = t.elapsed().as_secs_f64();
        if cap.frames.is_empty() {
            return Err(Error::Hardware(format!(
                "none of the {} planned views was reachable",
                views.len()
            )));
        }
        let t = Instant::now();
        let r = reconstruct(&cap.frames, &cfg.recon, &off)?;
        sec.acc_match = r.timings.acc_match;
        sec.reconstruct = (t.elapsed().as_secs_f64() - sec.acc_match).max(0.0);
        let t = Instant::now();
        let inputs = LabelInputs::new(&r, &cap.frames)?;
        let name = format!("live arrangement {k} (re-arranged {episode}, push {step})");
        let src = inputs.source(&name);
        let outcome = add_scene(&mut writer, &src, &cfg.label, cfg.seed ^ k, None)?;
        sec.label = t.elapsed().as_secs_f64();
        let record = ArrangementRecord {
            scene: outcome.entry.id,
            k,
            episode,
            step,
            frames: cap.frames.len(),
            unreachable: cap.unreachable.len() + cap.refused.len(),
            objects_on_table: 0,
            clusters: r.objects.len(),
            samples: outcome.entry.samples,
            agreement: None,
            kept_agreement: None,
            acc_match_2mm: r.acc.scene.values().get(1).copied().flatten(),
            seconds: sec.clone(),
            targets: vec![],
            labels: outcome
                .pairs
                .iter()
                .map(|&(gi, _)| {
                    u8::from(
                        outcome.labels.grasps[gi].quality.label
                            == crate::grasp::closure::Label::Good,
                    )
                })
                .collect(),
            names: Default::default(),
        };
        append_log(out, &Line::Arrangement(&record))?;
        add_times(&mut report.seconds, &sec);
        report.arrangements_this_run += 1;
        progress(total(writer.manifest()).min(cfg.samples), cfg.samples);
        if total(writer.manifest()) >= cfg.samples {
            break;
        }
        // Push, or ask for a re-arrangement.
        let objects: Vec<Vec<Pt3>> = r.objects.iter().map(|o| o.points.clone()).collect();
        let mut rng = Rng::new(cfg.seed).fork(0x9054 + k);
        let push = if since_rearrange < cfg.rearrange_every {
            Some(push_once(
                robot,
                cfg,
                &mut rng,
                &objects,
                inputs.table_z,
                k,
                operator,
            )?)
        } else {
            None
        };
        let changed = push.as_ref().is_some_and(|p| p.changed);
        if let Some(p) = &push {
            append_log(out, &Line::Push(p))?;
            report.seconds.push += p.seconds;
            since_rearrange += 1;
            if p.changed {
                report.pushes_changed += 1;
            } else {
                report.pushes_unchanged += 1;
            }
        }
        if changed {
            step += 1;
        } else {
            let why = if push.is_none() {
                format!("{} pushes since the last arrangement", since_rearrange)
            } else {
                "the push did not change the scene".into()
            };
            let p = format!("{why}: re-arrange the objects on the table");
            if operator.confirm(&p)? == Reply::Quit {
                report.quit = true;
            }
            report.rearrangements += 1;
            since_rearrange = 0;
            step = 0;
            episode = k + 1;
        }
        k += 1;
    }
    writer.finish()?;
    cut_to(out, cfg.samples)?;
    remove_strays(out)?;
    let m = Manifest::load(out)?;
    report.samples = total(&m);
    report.arrangements = m.scenes.len() as u64;
    report.wall_seconds_this_run = wall.elapsed().as_secs_f64();
    report.safety_passed = robot.stats().passed;
    report.safety_refused = robot.stats().refused;
    Ok(report)
}

fn add_times(a: &mut StageTimes, b: &StageTimes) {
    a.capture += b.capture;
    a.reconstruct += b.reconstruct;
    a.acc_match += b.acc_match;
    a.label += b.label;
    a.push += b.push;
}

/// One push planned from the segmented objects, tried best first from the home pose; the home
/// view is compared before and after. A refused or failed push stops the arm and is recorded.
fn push_once<R: Robot>(
    robot: &mut Safe<R>,
    cfg: &LiveConfig,
    rng: &mut Rng,
    objects: &[Vec<Pt3>],
    table_z: f32,
    k: u64,
    operator: &mut dyn Operator,
) -> Result<PushRecord> {
    let t = Instant::now();
    let mut out = PushRecord {
        k,
        push: None,
        executed: false,
        change: 0.0,
        changed: false,
        removed: vec![],
        seconds: 0.0,
        attempts: 0,
        error: None,
    };
    let candidates = plan_pushes(objects, table_z, cfg.workspace_center, &cfg.push, rng);
    if candidates.is_empty() {
        return Ok(out);
    }
    go_home(robot, cfg.move_timeout)?;
    robot.wait(0.2)?;
    let before = robot.capture()?;
    let fl = cfg.label.gripper.finger_length;
    for push in candidates.into_iter().take(cfg.push.attempts.max(1)) {
        if out.attempts > 0 {
            go_home(robot, cfg.move_timeout)?;
        }
        out.attempts += 1;
        out.push = Some(push);
        match execute_push(robot, &push, fl, &cfg.push) {
            Ok(()) => {
                out.executed = true;
                out.error = None;
                break;
            }
            Err(e) => {
                let _ = robot.stop();
                operator.say(&format!("push {}: {e}; the arm was stopped", out.attempts))?;
                out.error = Some(e.to_string());
                if let Some(why) = robot.stopped().map(str::to_string) {
                    let p = format!(
                        "the safety layer stopped ({why}): check the arm, then Enter to reset it"
                    );
                    if operator.confirm(&p)? == Reply::Quit {
                        break;
                    }
                    robot.reset();
                }
            }
        }
    }
    go_home(robot, cfg.move_timeout)?;
    robot.open_gripper(cfg.label.gripper.max_opening)?;
    robot.wait(0.5)?;
    let after = robot.capture()?;
    out.change = depth_change(&before, &after, cfg.push.change_threshold);
    out.changed = out.change > cfg.push.change_fraction;
    out.seconds = t.elapsed().as_secs_f64();
    Ok(out)
}
