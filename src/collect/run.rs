//! The self-supervised collection loop (the paper's Figure 5): capture multi-view depth through
//! the robot, fuse (TSDF), segment, label candidates by force closure on the reconstructed
//! cloud, crop single views into dataset shards, push, repeat until N samples exist.
//!
//! Arrangements are numbered: arrangement `k` is push `k % (pushes + 1)` of episode
//! `k / (pushes + 1)`, and every episode starts from the scene file with its own seed, so a
//! resumed run replays the pushes of the interrupted episode and continues with identical bytes.
//! Shard `I/M` does arrangements `I, I + M, I + 2M, …` and collects its quota of the N samples
//! ([`shard_quota`]); the last arrangement's samples are cut so the part holds exactly its quota.
//!
//! Besides the dataset, the run keeps `collect_log.jsonl` (one line per arrangement and per push:
//! counts, agreement, acc_Match, stage times, the object each sample's grasp targets), from
//! which [`CollectReport`] is built, so a resumed run reports on the whole dataset.

use super::config::*;
use super::log::*;
use super::records::*;
use super::resume::*;
use crate::camera::DepthFrame;
use crate::collect::capture::capture_views;
use crate::collect::push::{depth_change, execute_push, plan_pushes};
use crate::dataset::build::{add_scene, SceneSource};
pub use crate::dataset::merge::shard_quota;
use crate::dataset::{DatasetWriter, Manifest, MANIFEST};
use crate::error::{Error, Result};
use crate::grasp::closure::Label;
use crate::grasp::cloud::Cloud;
use crate::grasp::quality::{truth_cloud, PlacedTruth};
use crate::grasp::views::view_cloud;
use crate::hardware::Robot;
use crate::math::{Iso3, Pt3, Vec3};
use crate::object::{ObjectLibrary, SceneSpec};
use crate::recon::pipeline::{reconstruct, Reconstruction, RERUN_ROOT};
use crate::recon::views::ViewSphere;
use crate::rng::Rng;
use crate::sim::cell::Cell;
use crate::sim::sim_robot::{SimRobotConfig, SimTruth};
use crate::sim::world::PhysicsParams;
use crate::viz::{paths, Recorder};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Name of the per-arrangement log in the dataset directory.
pub const LOG: &str = "collect_log.jsonl";

/// A grasp targets the true object whose surface is nearest its sampled point, if within this.
const TARGET_RADIUS: f32 = 0.01;

fn episode_seed(seed: u64, episode: u64) -> u64 {
    Rng::new(seed).fork(0xE915_0DE0 + episode).next_u64()
}

/// What labelling takes from one arrangement: the fused cloud, the segmented objects' points
/// as sample seeds, the fitted table height and the single views' clouds.
pub(crate) struct LabelInputs {
    complete: Cloud,
    seeds: (Vec<Pt3>, Vec<Vec3>),
    /// Height of the fitted table plane (m).
    pub(crate) table_z: f32,
    views: Vec<Cloud>,
}

impl LabelInputs {
    /// The inputs from a reconstruction and the frames it fused.
    pub(crate) fn new(r: &Reconstruction, frames: &[DepthFrame]) -> Result<Self> {
        Ok(LabelInputs {
            complete: Cloud::new(&r.complete.points, &r.complete.normals)?,
            seeds: r
                .objects
                .iter()
                .flat_map(|o| o.points.iter().copied().zip(o.normals.iter().copied()))
                .unzip(),
            table_z: -r.segmentation.plane.offset / r.segmentation.plane.normal.z,
            views: frames
                .iter()
                .map(|f| view_cloud(f, false))
                .collect::<Result<Vec<_>>>()?,
        })
    }

    /// The labelling source (no truth to compare with) named `name`.
    pub(crate) fn source<'a>(&'a self, name: &'a str) -> SceneSource<'a> {
        SceneSource {
            complete: &self.complete,
            seeds: (&self.seeds.0, &self.seeds.1),
            table_z: Some(self.table_z),
            views: &self.views,
            truth: None,
            recon: name,
            captures: name,
        }
    }
}

/// Runs (or resumes) collection into `out` until it holds exactly this shard's quota of
/// samples; `rec` sees frames, fused clouds, labelled candidates and pushes; `progress` is
/// called after each arrangement.
pub fn collect(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    out: &Path,
    cfg: &CollectConfig,
    resume: bool,
    rec: &Recorder,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CollectReport> {
    let wall = Instant::now();
    cfg.validate()?;
    let quota = shard_quota(cfg.samples, cfg.shard);
    let config = manifest_config(base, cfg)?;
    let exists = out.join(MANIFEST).exists();
    let mut writer = open_dataset(out, config, cfg.seed, &cfg.label, resume)?;
    let mut log = Log::open(
        out,
        exists,
        writer.manifest().scenes.len() as u64,
        cfg.shard,
    )?;
    let start_samples = total(writer.manifest());
    let (si, sn) = cfg.shard;
    let per_episode = cfg.pushes as u64 + 1;
    // Scenes already in the dataset are arrangements already done by this shard.
    let done = writer.manifest().scenes.len() as u64;
    let mut k = done * sn + si;
    let views = ViewSphere::default().views(cfg.views);
    let off = Recorder::disabled();
    let mut cell: Option<(u64, u64, Cell)> = None; // (episode, next push index, cell)
    let mut run = Progress {
        target: quota,
        ..Default::default()
    };
    let (mut resets, mut scene_seconds) = (0u64, 0.0f64);
    while total(writer.manifest()) < quota {
        if run.arrangements_this_run >= cfg.max_arrangements {
            return Err(Error::invalid(
                "collection",
                format!(
                    "{} arrangements gave only {} of {quota} samples; the scene yields too few labelled grasps",
                    run.arrangements_this_run,
                    total(writer.manifest())
                ),
            ));
        }
        let (episode, step) = (k / per_episode, k % per_episode);
        let t = Instant::now();
        // Rebuild the episode when it is not the one in the cell or the cell is past this
        // step (a new episode, a resume); then replay the pushes up to this step.
        if cell
            .as_ref()
            .is_none_or(|(e, s, _)| *e != episode || *s > step)
        {
            let seed = episode_seed(cfg.seed, episode);
            let c = Cell::build(
                base.clone(),
                lib,
                seed,
                PhysicsParams::default(),
                SimRobotConfig {
                    seed,
                    ..cfg.robot.clone()
                },
            )?;
            resets += 1;
            cell = Some((episode, 0, c));
        }
        {
            // Replay the episode's pushes exactly as they were made: capture, reconstruct,
            // push planned from the reconstruction (physics is deterministic). Sharded runs
            // replay the pushes after other shards' arrangements here too.
            let (_, next, c) = cell.as_mut().expect("cell");
            let seed = episode_seed(cfg.seed, episode);
            for p in *next..step {
                let model = c.robot.model.clone();
                let cap = capture_views(&mut c.robot, &model, &views, &mut |_, _| Ok(()))?;
                let r = reconstruct(&cap.frames, &cfg.recon, &off)?;
                let objects: Vec<Vec<Pt3>> = r.objects.iter().map(|o| o.points.clone()).collect();
                let mut rng = Rng::new(seed).fork(0x9054 + p);
                let kp = episode * per_episode + p;
                let o = push_once(c, cfg, &mut rng, &objects, kp, &off)?;
                // Each push is logged by the shard whose arrangement it makes (once, also when
                // a resumed run replays it).
                if (kp + 1) % sn == si && !log.has_push(kp) {
                    run.pushes += 1;
                    run.pushes_changed += o.changed as u64;
                    log.append(&LogLine::Push(o))?;
                }
                *next = p + 1;
            }
        }
        scene_seconds += t.elapsed().as_secs_f64();
        let (_, next, c) = cell.as_mut().expect("cell");
        rec.set_step("arrangement", k as i64);
        let before = total(writer.manifest());
        let a = arrangement(c, lib, &views, cfg, &mut writer, k, rec)?;
        log.append(&LogLine::Arrangement(a.record))?;
        run.arrangements_this_run += 1;
        // Push to make this shard's next arrangement when it is in the same episode (else the
        // cell is dropped; the next episode starts from the file); none after the last one.
        if step + sn < per_episode && total(writer.manifest()) < quota {
            let mut rng = Rng::new(episode_seed(cfg.seed, episode)).fork(0x9054 + step);
            let o = push_once(c, cfg, &mut rng, &a.objects, k, rec)?;
            if (k + 1) % sn == si {
                run.pushes += 1;
                run.pushes_changed += o.changed as u64;
                log.append(&LogLine::Push(o))?;
            }
            *next = step + 1;
        } else {
            *next = u64::MAX;
        }
        let m = writer.manifest();
        run.samples = total(m).min(quota);
        run.samples_this_run += total(m).min(quota) - before.min(quota);
        run.arrangements = m.scenes.len() as u64;
        progress(&run);
        k += sn;
    }
    writer.finish()?;
    cut_to(out, quota)?;
    remove_strays(out)?;
    let m = Manifest::load(out)?;
    let mut report = build_report(&m, &log, cfg.shard, quota);
    report.arrangements_this_run = run.arrangements_this_run;
    report.resets = resets;
    report.seconds.scene += scene_seconds;
    report.wall_seconds_this_run = wall.elapsed().as_secs_f64();
    report.samples_this_run = total(&m).saturating_sub(start_samples.min(quota));
    report.samples_per_minute_this_run = (report.wall_seconds_this_run > 0.0)
        .then(|| report.samples_this_run as f64 * 60.0 / report.wall_seconds_this_run);
    Ok(report)
}

/// What one arrangement produced.
#[derive(Clone, Debug)]
pub struct Arrangement {
    /// Its log record.
    pub record: ArrangementRecord,
    /// The segmented object clouds (world), which the next push is planned from.
    pub objects: Vec<Vec<Pt3>>,
}

/// One arrangement of the loop on the cell as it stands: multi-view capture, TSDF fusion,
/// segmentation, candidate labelling on the complete cloud, crops from the single views, one
/// scene appended to `writer` (labelling seed `cfg.seed ^ k`). Simulator truth is used only
/// for the agreement figure and the grasp targets in the record, unless `cfg.truth_labels`.
pub fn arrangement(
    c: &mut Cell,
    lib: &ObjectLibrary,
    views: &[Iso3],
    cfg: &CollectConfig,
    writer: &mut DatasetWriter,
    k: u64,
    rec: &Recorder,
) -> Result<Arrangement> {
    let per_episode = cfg.pushes as u64 + 1;
    let (episode, step) = (k / per_episode, k % per_episode);
    let mut sec = StageTimes::default();
    if rec.is_enabled() {
        rec.clear(RERUN_ROOT)?;
        rec.clear(paths::GRASPS)?;
    }
    // Capture.
    let t = Instant::now();
    let model = c.robot.model.clone();
    let cap = capture_views(&mut c.robot, &model, views, &mut |_, _| Ok(()))?;
    sec.capture = t.elapsed().as_secs_f64();
    // Reconstruct (the recorder sees every frame and the fused, segmented cloud).
    let t = Instant::now();
    let r = reconstruct(&cap.frames, &cfg.recon, rec)?;
    sec.acc_match = r.timings.acc_match;
    sec.reconstruct = (t.elapsed().as_secs_f64() - sec.acc_match).max(0.0);
    // Truth (simulation only): the true surfaces, for the agreement figure.
    let t = Instant::now();
    let poses = c.robot.object_poses();
    let on_table: Vec<(u32, Iso3, &crate::object::PlacedObject)> = poses
        .iter()
        .filter_map(|(id, p)| c.placed.iter().find(|x| x.id == *id).map(|x| (*id, *p, x)))
        .collect();
    let truth = PlacedTruth {
        objects: on_table
            .iter()
            .map(|(_, p, x)| (x.name().to_string(), *p))
            .collect(),
        table_z: c.spec.table.top_z,
    };
    let truth = truth_cloud(&truth, lib, 0.0015, cfg.seed)?;
    sec.truth = t.elapsed().as_secs_f64();
    // Label and crop.
    let t = Instant::now();
    let inputs = LabelInputs::new(&r, &cap.frames)?;
    let name = format!("arrangement {k} (episode {episode}, push {step})");
    let src = if cfg.truth_labels {
        // Labels from the true surfaces: nothing left to compare them with.
        SceneSource {
            complete: &truth,
            seeds: (truth.points(), truth.normals()),
            table_z: Some(c.spec.table.top_z),
            views: &inputs.views,
            truth: None,
            recon: &name,
            captures: &name,
        }
    } else {
        SceneSource {
            truth: Some(&truth),
            ..inputs.source(&name)
        }
    };
    let outcome = add_scene(writer, &src, &cfg.label, cfg.seed ^ k, None)?;
    sec.label = t.elapsed().as_secs_f64();
    // Grasp targets: the true object nearest each kept grasp's sampled surface point.
    let t = Instant::now();
    let mut target_of: BTreeMap<usize, i64> = BTreeMap::new();
    let (mut targets, mut labels) = (Vec::new(), Vec::new());
    for &(gi, _) in &outcome.pairs {
        let g = &outcome.labels.grasps[gi];
        let id = *target_of.entry(gi).or_insert_with(|| {
            on_table
                .iter()
                .map(|(id, pose, x)| {
                    let d = x.object.shape.surface_query(pose, &g.candidate.sample);
                    (*id, d.distance.abs())
                })
                .filter(|(_, d)| *d <= TARGET_RADIUS)
                .min_by(|a, b| a.1.total_cmp(&b.1))
                .map_or(-1, |(id, _)| id as i64)
        });
        targets.push(id);
        labels.push(u8::from(g.quality.label == Label::Good));
    }
    sec.truth += t.elapsed().as_secs_f64();
    let t = Instant::now();
    log_candidates(rec, cfg, &outcome.labels.grasps)?;
    sec.rerun = t.elapsed().as_secs_f64();
    let record = ArrangementRecord {
        scene: outcome.entry.id,
        k,
        episode,
        step,
        frames: cap.frames.len(),
        unreachable: cap.unreachable.len() + cap.refused.len(),
        objects_on_table: on_table.len(),
        clusters: r.objects.len(),
        samples: outcome.entry.samples,
        agreement: outcome.agreement.as_ref().map(|a| a.rate),
        kept_agreement: outcome.agreement.as_ref().map(|a| a.kept_rate),
        acc_match_2mm: r.acc.scene.values().get(1).copied().flatten(),
        seconds: sec,
        targets,
        labels,
        names: on_table
            .iter()
            .map(|(id, _, x)| (*id, x.name().to_string()))
            .collect(),
    };
    Ok(Arrangement {
        record,
        objects: r.objects.iter().map(|o| o.points.clone()).collect(),
    })
}

/// Labelled candidates: green good, red bad (at most 25 each, so the objects stay visible).
fn log_candidates(
    rec: &Recorder,
    cfg: &CollectConfig,
    grasps: &[crate::grasp::pipeline::LabelledGrasp],
) -> Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    let width = cfg.label.gripper.max_opening;
    for (label, name, colour) in [
        (Label::Good, "good", [40, 200, 60, 255]),
        (Label::Bad, "bad", [220, 40, 40, 255]),
    ] {
        let all: Vec<Iso3> = grasps
            .iter()
            .filter(|g| g.quality.label == label)
            .map(|g| g.candidate.pose)
            .collect();
        let step = all.len().div_ceil(25).max(1);
        let shown: Vec<Iso3> = all.into_iter().step_by(step).collect();
        rec.grasps(
            &format!("{}/{name}", paths::CANDIDATES),
            &shown,
            &[width],
            &cfg.label.gripper,
            &[colour],
        )?;
    }
    Ok(())
}

/// One push planned from the segmented object clouds: executed, the scene settled, objects
/// that left the table removed, the home view compared before and after.
fn push_once(
    c: &mut Cell,
    cfg: &CollectConfig,
    rng: &mut Rng,
    objects: &[Vec<Pt3>],
    k: u64,
    rec: &Recorder,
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
    let candidates = plan_pushes(
        objects,
        c.spec.table.top_z,
        c.spec.table.center,
        &cfg.push,
        rng,
    );
    if candidates.is_empty() {
        return Ok(out);
    }
    let home = c.robot.model.home();
    c.robot.teleport(&home, c.robot.gripper.max_opening)?;
    let before = c.robot.capture()?;
    let fl = c.robot.gripper.finger_length;
    // Best first; a candidate the arm cannot execute is followed by the next, from home.
    for push in candidates.into_iter().take(cfg.push.attempts.max(1)) {
        if out.attempts > 0 {
            c.robot.teleport(&home, c.robot.gripper.max_opening)?;
        }
        out.attempts += 1;
        out.push = Some(push);
        match execute_push(&mut c.robot, &push, fl, &cfg.push) {
            Ok(()) => {
                out.executed = true;
                out.error = None;
                break;
            }
            Err(e) => out.error = Some(e.to_string()),
        }
    }
    if let (true, Some(push)) = (rec.is_enabled(), out.push) {
        let (s, e) = (push.start, push.end);
        rec.arrows(
            &format!("{}/push", paths::WORLD),
            &[s],
            &[[e[0] - s[0], e[1] - s[1], e[2] - s[2]]],
            if out.executed {
                [255, 160, 0, 255]
            } else {
                [120, 120, 120, 255]
            },
        )?;
    }
    let home = c.robot.model.home();
    c.robot.teleport(&home, c.robot.gripper.max_opening)?;
    c.robot.wait(0.5)?;
    for (id, pose) in c.robot.object_poses() {
        if !c.spec.table.on_table(&pose) {
            c.robot.remove_object(id);
            out.removed.push(id);
        }
    }
    let after = c.robot.capture()?;
    out.change = depth_change(&before, &after, cfg.push.change_threshold);
    out.changed = out.change > cfg.push.change_fraction;
    if rec.is_enabled() {
        rec.text(
            paths::LOG,
            &format!(
                "push after arrangement {k}: {} ({:.1} % of pixels changed)",
                if out.changed { "changed" } else { "unchanged" },
                out.change * 100.0
            ),
        )?;
    }
    out.seconds = t.elapsed().as_secs_f64();
    Ok(out)
}
