//! The self-supervised collection loop (the paper's Figure 5), written once over a
//! [`CollectCell`]: capture multi-view depth through the robot, fuse (TSDF), segment, label
//! candidates by force closure on the reconstructed cloud, crop single views into dataset shards,
//! push, repeat until N samples exist. The simulated cell ([`super::sim_cell`]) resets episodes
//! from the scene file and replays pushes; the real one ([`super::live`]) asks its operator.
//!
//! Besides the dataset, the run keeps `collect_log.jsonl` (one line per arrangement and per push:
//! counts, agreement, acc_Match, stage times, the object each sample's grasp targets), from
//! which the reports are built, so a resumed run reports on the whole dataset.

use super::cell::{CollectCell, LoopState};
use super::config::*;
use super::log::*;
use super::records::*;
use super::resume::*;
use super::sim_cell::SimCollect;
use crate::camera::DepthFrame;
use crate::collect::capture::capture_views;
use crate::collect::push::{depth_change, execute_push, plan_pushes, PushConfig};
use crate::dataset::build::{add_scene, SceneSource};
pub use crate::dataset::merge::shard_quota;
use crate::dataset::{DatasetWriter, Manifest, MANIFEST};
use crate::error::{Error, Result};
use crate::grasp::closure::Label;
use crate::grasp::cloud::Cloud;
use crate::grasp::pipeline::LabelConfig;
use crate::grasp::views::view_cloud;
use crate::math::{Iso3, Pt3, Vec3};
use crate::object::{ObjectLibrary, SceneSpec};
use crate::recon::pipeline::{reconstruct, ReconstructConfig, Reconstruction, RERUN_ROOT};
use crate::rng::Rng;
use crate::viz::{paths, Recorder};
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

/// Name of the per-arrangement log in the dataset directory.
pub const LOG: &str = "collect_log.jsonl";

/// A grasp targets the true object whose surface is nearest its sampled point, if within this.
const TARGET_RADIUS: f32 = 0.01;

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

/// What the loop needs besides its cell.
pub struct LoopJob<'a> {
    /// Samples this process must reach (exactly).
    pub quota: u64,
    /// Seed of the labelling.
    pub seed: u64,
    /// Camera poses of one arrangement's capture.
    pub views: Vec<Iso3>,
    /// Reconstruction settings.
    pub recon: &'a ReconstructConfig,
    /// Labelling settings.
    pub label: &'a LabelConfig,
    /// Push settings.
    pub push: &'a PushConfig,
    /// Give up after this many arrangements in one process.
    pub max_arrangements: u64,
    /// Label on the cell's true surfaces (a simulator's) instead of the reconstruction.
    pub truth_labels: bool,
}

impl<'a> LoopJob<'a> {
    /// The job of a simulated run's shard.
    pub fn of(cfg: &'a CollectConfig) -> Self {
        LoopJob {
            quota: shard_quota(cfg.samples, cfg.shard),
            seed: cfg.seed,
            views: cfg.sphere.views(cfg.views),
            recon: &cfg.recon,
            label: &cfg.label,
            push: &cfg.push,
            max_arrangements: cfg.max_arrangements,
            truth_labels: cfg.truth_labels,
        }
    }
}

/// How the loop ended.
#[derive(Clone, Debug, Default)]
pub struct LoopEnd {
    /// The operator quit before the dataset was full.
    pub quit: bool,
    /// Seconds per stage, this process.
    pub seconds: StageTimes,
}

/// The collection loop: arrangements on `cell` into `writer` until it holds `job.quota`
/// samples (the last arrangement's samples cut) or the operator quits; `progress` is called
/// after each arrangement.
pub fn run_loop<C: CollectCell + ?Sized>(
    cell: &mut C,
    job: &LoopJob,
    mut writer: DatasetWriter,
    state: &mut LoopState,
    out: &Path,
    rec: &Recorder,
    progress: &mut dyn FnMut(&Progress),
) -> Result<LoopEnd> {
    let mut end = LoopEnd::default();
    let mut k = cell.first(writer.manifest().scenes.len() as u64);
    while total(writer.manifest()) < job.quota {
        if state.progress.arrangements_this_run >= job.max_arrangements {
            return Err(Error::invalid(
                "collection",
                format!(
                    "{} arrangements gave only {} of {} samples; the scene yields too few labelled grasps",
                    state.progress.arrangements_this_run,
                    total(writer.manifest()),
                    job.quota
                ),
            ));
        }
        if !cell.prepare(k, state)? {
            end.quit = true;
            break;
        }
        rec.set_step("arrangement", k as i64);
        let before = total(writer.manifest());
        let a = arrangement(cell, job, &mut writer, k, rec)?;
        end.seconds.add(&a.record.seconds);
        state.log.append(&LogLine::Arrangement(a.record))?;
        let p = &mut state.progress;
        p.arrangements_this_run += 1;
        let m = writer.manifest();
        p.samples = total(m).min(job.quota);
        p.samples_this_run += total(m).min(job.quota) - before.min(job.quota);
        p.arrangements = m.scenes.len() as u64;
        progress(p);
        if total(m) >= job.quota {
            break;
        }
        let push = if cell.push_follows(k) {
            let mut rng = cell.push_rng(k);
            let o = push_once(cell, job.push, &mut rng, &a.objects, a.table_z, k, rec)?;
            end.seconds.push += o.seconds;
            if cell.logs_push(k) {
                state.progress.pushes += 1;
                state.progress.pushes_changed += o.changed as u64;
                state.log.append(&LogLine::Push(o.clone()))?;
            }
            Some(o)
        } else {
            None
        };
        if !cell.after(k, push.as_ref())? {
            end.quit = true;
            break;
        }
        k = cell.next(k);
    }
    writer.finish()?;
    cut_to(out, job.quota)?;
    remove_strays(out)?;
    Ok(end)
}

/// Runs (or resumes) simulated collection into `out` until it holds exactly this shard's quota
/// of samples; `rec` sees frames, fused clouds, labelled candidates and pushes; `progress` is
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
    cfg.validate()?;
    let config = manifest_config(base, cfg)?;
    let before = Before::of(out);
    collect_into(base, lib, out, cfg, config, resume, rec, progress)
        .map_err(|e| before.failed(out, e))
}

/// [`collect`] once its settings are checked.
#[allow(clippy::too_many_arguments)]
fn collect_into(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    out: &Path,
    cfg: &CollectConfig,
    config: serde_json::Value,
    resume: bool,
    rec: &Recorder,
    progress: &mut dyn FnMut(&Progress),
) -> Result<CollectReport> {
    let wall = Instant::now();
    let job = LoopJob::of(cfg);
    let exists = out.join(MANIFEST).exists();
    let writer = open_dataset(out, config, cfg.seed, &cfg.label, resume)?;
    let scenes = writer.manifest().scenes.len() as u64;
    let start_samples = total(writer.manifest());
    let mut state = LoopState {
        log: Log::open(out, exists, scenes, cfg.shard)?,
        progress: Progress {
            target: job.quota,
            ..Default::default()
        },
    };
    let mut cell = SimCollect::new(base, lib, cfg);
    run_loop(&mut cell, &job, writer, &mut state, out, rec, progress)?;
    let m = Manifest::load(out)?;
    let mut report = build_report(&m, &state.log, cfg.shard, job.quota);
    report.arrangements_this_run = state.progress.arrangements_this_run;
    report.resets = cell.resets;
    report.seconds.scene += cell.scene_seconds;
    report.wall_seconds_this_run = wall.elapsed().as_secs_f64();
    report.samples_this_run = total(&m).saturating_sub(start_samples.min(job.quota));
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
    /// Height of the fitted table plane (m).
    pub table_z: f32,
}

/// One arrangement of the loop on the cell as it stands: multi-view capture, TSDF fusion,
/// segmentation, candidate labelling on the complete cloud, crops from the single views, one
/// scene appended to `writer` (labelling seed `job.seed ^ k`). The cell's truth (a
/// simulator's) is used only for the agreement figure and the grasp targets in the record,
/// unless `job.truth_labels`.
pub fn arrangement<C: CollectCell + ?Sized>(
    cell: &mut C,
    job: &LoopJob,
    writer: &mut DatasetWriter,
    k: u64,
    rec: &Recorder,
) -> Result<Arrangement> {
    let (episode, step, name) = cell.place(k);
    let mut sec = StageTimes::default();
    if rec.is_enabled() {
        rec.clear(RERUN_ROOT)?;
        rec.clear(paths::GRASPS)?;
    }
    // Capture.
    let t = Instant::now();
    let model = cell.model().clone();
    let cap = capture_views(cell.robot(), &model, &job.views, &mut |_, _| Ok(()))?;
    sec.capture = t.elapsed().as_secs_f64();
    if cap.frames.is_empty() {
        return Err(Error::Hardware(format!(
            "none of the {} planned views was reachable",
            job.views.len()
        )));
    }
    // Reconstruct (the recorder sees every frame and the fused, segmented cloud).
    let t = Instant::now();
    let r = reconstruct(&cap.frames, job.recon, rec)?;
    sec.acc_match = r.timings.acc_match;
    sec.reconstruct = (t.elapsed().as_secs_f64() - sec.acc_match).max(0.0);
    // Truth (simulation only): the true surfaces, for the agreement figure.
    let t = Instant::now();
    let truth = cell.truth(job.seed)?;
    sec.truth = t.elapsed().as_secs_f64();
    // Label and crop.
    let t = Instant::now();
    let inputs = LabelInputs::new(&r, &cap.frames)?;
    let src = match &truth {
        // Labels from the true surfaces: nothing left to compare them with.
        Some(tr) if job.truth_labels => SceneSource {
            complete: &tr.cloud,
            seeds: (tr.cloud.points(), tr.cloud.normals()),
            table_z: Some(tr.table_z),
            views: &inputs.views,
            truth: None,
            recon: &name,
            captures: &name,
        },
        Some(tr) => SceneSource {
            truth: Some(&tr.cloud),
            ..inputs.source(&name)
        },
        None if job.truth_labels => {
            return Err(Error::invalid(
                "collect",
                "truth labels need a simulated cell (its true surfaces)",
            ))
        }
        None => inputs.source(&name),
    };
    let outcome = add_scene(writer, &src, job.label, job.seed ^ k, None)?;
    sec.label = t.elapsed().as_secs_f64();
    // Grasp targets: the true object nearest each kept grasp's sampled surface point.
    let t = Instant::now();
    let mut target_of: BTreeMap<usize, i64> = BTreeMap::new();
    let (mut targets, mut labels) = (Vec::new(), Vec::new());
    for &(gi, _) in &outcome.pairs {
        let g = &outcome.labels.grasps[gi];
        if let Some(tr) = &truth {
            let id = *target_of.entry(gi).or_insert_with(|| {
                tr.on_table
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
        }
        labels.push(u8::from(g.quality.label == Label::Good));
    }
    sec.truth += t.elapsed().as_secs_f64();
    let t = Instant::now();
    log_candidates(rec, job.label, &outcome.labels.grasps)?;
    sec.rerun = t.elapsed().as_secs_f64();
    let on_table = truth.as_ref().map_or(&[][..], |t| &t.on_table[..]);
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
        table_z: inputs.table_z,
    })
}

/// Labelled candidates: green good, red bad (at most 25 each, so the objects stay visible).
fn log_candidates(
    rec: &Recorder,
    cfg: &LabelConfig,
    grasps: &[crate::grasp::pipeline::LabelledGrasp],
) -> Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    let width = cfg.gripper.max_opening;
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
            &cfg.gripper,
            &[colour],
        )?;
    }
    Ok(())
}

/// One push planned from the segmented object clouds, tried best first from home: executed,
/// the scene settled, objects that left the table removed, the home view compared before and
/// after.
pub(crate) fn push_once<C: CollectCell + ?Sized>(
    cell: &mut C,
    cfg: &PushConfig,
    rng: &mut Rng,
    objects: &[Vec<Pt3>],
    fitted_z: f32,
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
    let frame = cell.push_frame(fitted_z);
    let candidates = plan_pushes(objects, frame.table_z, frame.center, cfg, rng);
    if candidates.is_empty() {
        return Ok(out);
    }
    cell.go_home()?;
    let before = cell.robot().capture()?;
    // Best first; a candidate the arm cannot execute is followed by the next, from home.
    for push in candidates.into_iter().take(cfg.attempts.max(1)) {
        if out.attempts > 0 {
            cell.go_home()?;
        }
        out.attempts += 1;
        out.push = Some(push);
        let model = cell.model().clone();
        match execute_push(cell.robot(), &model, &push, frame.finger_length, cfg) {
            Ok(()) => {
                out.executed = true;
                out.error = None;
                break;
            }
            Err(e) => {
                out.error = Some(e.to_string());
                if !cell.push_failed(out.attempts, &e)? {
                    break;
                }
            }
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
    cell.go_home()?;
    cell.robot().wait(0.5)?;
    out.removed = cell.clear_fallen()?;
    let after = cell.robot().capture()?;
    out.change = depth_change(&before, &after, cfg.change_threshold);
    out.changed = out.change > cfg.change_fraction;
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
