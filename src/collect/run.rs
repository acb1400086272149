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

use crate::camera::DepthFrame;
use crate::collect::capture::capture_views;
use crate::collect::push::{depth_change, execute_push, plan_pushes, Push, PushConfig};
use crate::dataset::build::{add_scene, SceneSource};
use crate::dataset::merge::json_close;
pub use crate::dataset::merge::shard_quota;
use crate::dataset::{ClassCounts, DatasetWriter, Manifest, Shard, MANIFEST};
use crate::error::{write_atomic, Error, Result};
use crate::grasp::closure::Label;
use crate::grasp::cloud::Cloud;
use crate::grasp::pipeline::LabelConfig;
use crate::grasp::quality::{truth_cloud, TruthScene};
use crate::grasp::views::view_cloud;
use crate::hardware::Robot;
use crate::math::{Iso3, Pt3, Vec3};
use crate::recon::pipeline::{reconstruct, ReconstructConfig, Reconstruction, RERUN_ROOT};
use crate::recon::views::ViewSphere;
use crate::rng::Rng;
use crate::sim::cell::Cell;
use crate::sim::scene::{ObjectLibrary, SceneSpec};
use crate::sim::sim_robot::{SimRobotConfig, SimTruth};
use crate::sim::world::PhysicsParams;
use crate::viz::{paths, Recorder};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, HashSet};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Name of the per-arrangement log in the dataset directory.
pub const LOG: &str = "collect_log.jsonl";

/// A grasp targets the true object whose surface is nearest its sampled point, if within this.
const TARGET_RADIUS: f32 = 0.01;

/// Settings of a collection run.
#[derive(Clone, Debug)]
pub struct CollectConfig {
    /// Samples of the whole dataset (all shards together); this process collects
    /// [`shard_quota`]`(samples, shard)` of them, exactly.
    pub samples: u64,
    /// Seed of everything.
    pub seed: u64,
    /// Views per arrangement.
    pub views: usize,
    /// Pushes per episode before the scene is reset from the file.
    pub pushes: usize,
    /// Only arrangements `k` with `k % shards.1 == shards.0` (parallel jobs).
    pub shard: (u64, u64),
    /// Reconstruction settings.
    pub recon: ReconstructConfig,
    /// Labelling settings.
    pub label: LabelConfig,
    /// Push settings.
    pub push: PushConfig,
    /// Simulated robot settings.
    pub robot: SimRobotConfig,
    /// Give up after this many arrangements in one process (guards against a scene that
    /// yields nothing).
    pub max_arrangements: u64,
    /// Label on the simulator's true object surfaces instead of the reconstruction (the
    /// paper's perfect-object-model comparison); crops still come from the single views.
    pub truth_labels: bool,
}

impl CollectConfig {
    fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::invalid("collect", m));
        if self.samples == 0 {
            return bad("samples must be at least 1".into());
        }
        if self.views == 0 {
            return bad("views must be at least 1".into());
        }
        if self.shard.1 == 0 || self.shard.0 >= self.shard.1 {
            return bad(format!(
                "shard {}/{}: need 0 ≤ I < N",
                self.shard.0, self.shard.1
            ));
        }
        if shard_quota(self.samples, self.shard) == 0 {
            return bad(format!(
                "shard {}/{} of {} samples gets none; use fewer shards",
                self.shard.0, self.shard.1, self.samples
            ));
        }
        self.recon
            .validate()
            .map_err(|m| Error::invalid("collect recon", m))?;
        self.label.validate()
    }
}

/// The manifest's `config`: the labelling configuration plus a `collect` object holding
/// everything else that decides the samples (scene, seed, views, pushes, shard, targets).
pub fn manifest_config(base: &SceneSpec, cfg: &CollectConfig) -> Result<serde_json::Value> {
    let enc = |e: serde_json::Error| Error::invalid("collect config", e.to_string());
    let mut v = serde_json::to_value(&cfg.label).map_err(enc)?;
    let collect = serde_json::json!({
        "scene": base.name,
        "samples": cfg.samples,
        "seed": cfg.seed,
        "views": cfg.views,
        "pushes": cfg.pushes,
        "shard": [cfg.shard.0, cfg.shard.1],
        "recon": serde_json::to_value(&cfg.recon).map_err(enc)?,
        "push": serde_json::to_value(&cfg.push).map_err(enc)?,
        "robot": serde_json::to_value(&cfg.robot).map_err(enc)?,
        "truth_labels": cfg.truth_labels,
    });
    match v.as_object_mut() {
        Some(o) => {
            o.insert("collect".into(), collect);
        }
        None => v = serde_json::json!({ "label": v, "collect": collect }),
    }
    Ok(v)
}

/// Time per stage (s).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StageTimes {
    /// Building and settling scenes (and replaying pushes on resume).
    pub scene: f64,
    /// Multi-view capture (arm motion and rendering).
    pub capture: f64,
    /// TSDF fusion, surface extraction, segmentation.
    pub reconstruct: f64,
    /// acc_Match of the single views (measurement only).
    pub acc_match: f64,
    /// Candidates, force closure, crops, shards (includes the label-agreement evaluation).
    pub label: f64,
    /// Sampling the true surfaces and finding grasp targets (simulation only).
    pub truth: f64,
    /// Pushing (arm motion, settling, depth-change check).
    pub push: f64,
    /// Rerun logging.
    pub rerun: f64,
}

impl StageTimes {
    fn add(&mut self, o: &StageTimes) {
        self.scene += o.scene;
        self.capture += o.capture;
        self.reconstruct += o.reconstruct;
        self.acc_match += o.acc_match;
        self.label += o.label;
        self.truth += o.truth;
        self.push += o.push;
        self.rerun += o.rerun;
    }

    /// Sum of the stages.
    pub fn total(&self) -> f64 {
        self.scene
            + self.capture
            + self.reconstruct
            + self.acc_match
            + self.label
            + self.truth
            + self.push
            + self.rerun
    }
}

/// One arrangement as logged in `collect_log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArrangementRecord {
    /// Scene id in this process's dataset.
    pub scene: u32,
    /// Arrangement number (global over shards).
    pub k: u64,
    /// Episode (scene reset) it belongs to.
    pub episode: u64,
    /// Pushes since the reset.
    pub step: u64,
    /// Frames captured.
    pub frames: usize,
    /// Planned views that were unreachable.
    pub unreachable: usize,
    /// Objects on the table (simulator truth).
    pub objects_on_table: usize,
    /// Clusters the segmentation found.
    pub clusters: usize,
    /// Samples written, by class (before the final cut to N).
    pub samples: ClassCounts,
    /// Label agreement with simulator truth over all candidates compared.
    pub agreement: Option<f64>,
    /// Label agreement over the kept (balanced) grasps.
    pub kept_agreement: Option<f64>,
    /// acc_Match at 2 mm of the single views against the complete cloud.
    pub acc_match_2mm: Option<f64>,
    /// Stage times of this arrangement.
    pub seconds: StageTimes,
    /// Object id (simulator truth) each written sample's grasp targets, in writing order; -1
    /// when no true surface is within 1 cm of the grasp's sampled point.
    pub targets: Vec<i64>,
    /// Label of each written sample, in writing order.
    pub labels: Vec<u8>,
    /// Library name of each object id on the table.
    pub names: BTreeMap<u32, String>,
}

/// One push as logged in `collect_log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PushRecord {
    /// The arrangement the push was planned from; arrangement `k + 1` is its result (the
    /// shard doing `k + 1` logs it).
    pub k: u64,
    /// The push, when one could be planned.
    pub push: Option<Push>,
    /// Whether the arm executed it without an error.
    pub executed: bool,
    /// Share of home-view pixels whose depth changed.
    pub change: f32,
    /// `change` above the threshold.
    pub changed: bool,
    /// Objects that left the table and were removed.
    pub removed: Vec<u32>,
    /// Seconds it took (planning, motion, settling, the two home-view captures).
    pub seconds: f64,
    /// Candidates tried (the arm could not execute the ones before the last).
    pub attempts: usize,
    /// Why the last candidate tried failed, when it did.
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
enum LogLine {
    Arrangement(ArrangementRecord),
    Push(PushRecord),
}

/// Samples of one object (or cluster) by class.
pub type PerObject = BTreeMap<String, ClassCounts>;

/// One arrangement in the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ArrangementSummary {
    /// Scene id.
    pub scene: u32,
    /// Arrangement number.
    pub k: u64,
    /// Episode.
    pub episode: u64,
    /// Pushes since the reset.
    pub step: u64,
    /// Samples in the dataset (after the cut to N).
    pub samples: ClassCounts,
    /// Label agreement with simulator truth (all compared candidates).
    pub agreement: Option<f64>,
    /// acc_Match at 2 mm.
    pub acc_match_2mm: Option<f64>,
    /// Objects on the table.
    pub objects_on_table: usize,
    /// Clusters segmented.
    pub clusters: usize,
}

/// What the run did (`collect_report.json`); counts cover the whole dataset in the directory
/// (all runs of it), except the `*_this_run` fields.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CollectReport {
    /// This process's shard `[I, N]`.
    pub shard: [u64; 2],
    /// Samples this shard must hold (its quota of the run's N).
    pub target_samples: u64,
    /// Arrangements (scenes) in the dataset.
    pub arrangements: u64,
    /// Arrangements captured and labelled by this process.
    pub arrangements_this_run: u64,
    /// Arrangements of the dataset missing from the log (a kill between the two writes).
    pub unrecorded_arrangements: u64,
    /// Pushes that changed the scene.
    pub pushes_changed: u64,
    /// Pushes that did not (or failed to execute, or found nothing to push).
    pub pushes_unchanged: u64,
    /// Pushes the arm could not execute (unreachable, error); counted in `pushes_unchanged`
    /// unless the scene changed anyway.
    pub pushes_failed: u64,
    /// pushes_changed / all pushes.
    pub push_changed_share: Option<f64>,
    /// Scene resets from the file (episodes started) in this process.
    pub resets: u64,
    /// Samples in the dataset at the end.
    pub samples: u64,
    /// Good samples.
    pub good: u64,
    /// Bad samples.
    pub bad: u64,
    /// Samples by the true object their grasp targets (`"03 mug"`; `"none"` when no true
    /// surface is within 1 cm of the grasp's sampled point). Simulation only: the sampled point
    /// lies on a segmented cluster, mapped to the nearest true object surface.
    pub per_object: PerObject,
    /// Label agreement with simulator truth per arrangement (share of compared candidates).
    pub label_agreement: Vec<Option<f64>>,
    /// Mean of `label_agreement`.
    pub label_agreement_mean: Option<f64>,
    /// acc_Match at 2 mm (single views vs the complete cloud) per arrangement.
    pub acc_match_2mm: Vec<Option<f64>>,
    /// Mean of `acc_match_2mm`.
    pub acc_match_2mm_mean: Option<f64>,
    /// Per arrangement, in scene order.
    pub per_arrangement: Vec<ArrangementSummary>,
    /// Seconds per stage over all logged arrangements and pushes (scene building: this run).
    pub seconds: StageTimes,
    /// Wall time of this process (s).
    pub wall_seconds_this_run: f64,
    /// Samples added by this process.
    pub samples_this_run: u64,
    /// samples_this_run per wall minute of this process.
    pub samples_per_minute_this_run: Option<f64>,
}

/// Progress after each arrangement.
#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// Samples in the dataset.
    pub samples: u64,
    /// Samples this process must reach.
    pub target: u64,
    /// Arrangements in the dataset.
    pub arrangements: u64,
    /// Arrangements done by this process.
    pub arrangements_this_run: u64,
    /// Pushes made by this process.
    pub pushes: u64,
    /// Of those, pushes that changed the scene.
    pub pushes_changed: u64,
    /// Samples added by this process.
    pub samples_this_run: u64,
}

fn episode_seed(seed: u64, episode: u64) -> u64 {
    Rng::new(seed).fork(0xE915_0DE0 + episode).next_u64()
}

/// Opens the dataset in `out`: a new one holding `config`, or (with `resume`) the one there,
/// whose manifest must hold the same `config`; its half-written last scene is dropped.
pub(crate) fn open_dataset(
    out: &Path,
    config: serde_json::Value,
    seed: u64,
    label: &LabelConfig,
    resume: bool,
) -> Result<DatasetWriter> {
    if !out.join(MANIFEST).exists() {
        let m = Manifest::new(seed, 0.2, label.crop.points, false, 1024, config);
        return DatasetWriter::create(out, m);
    }
    if !resume {
        return Err(Error::invalid(
            "collect",
            format!(
                "{} already holds a dataset; resume it or choose another directory",
                out.display()
            ),
        ));
    }
    let m = Manifest::load(out)?;
    if !json_close(&m.config, &config) {
        return Err(Error::parse(
            out.join(MANIFEST),
            format!(
                "config differs from this run's in {}; resume with the arguments it was started with",
                differing_keys(&m.config, &config).join(", ")
            ),
        ));
    }
    drop_incomplete_scene(out)?;
    DatasetWriter::append(out)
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

pub(crate) fn total(m: &Manifest) -> u64 {
    m.counts.train.total() + m.counts.test.total()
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
    let on_table: Vec<(u32, Iso3, &crate::sim::scene::PlacedObject)> = poses
        .iter()
        .filter_map(|(id, p)| c.placed.iter().find(|x| x.id == *id).map(|x| (*id, *p, x)))
        .collect();
    let truth = TruthScene {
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

/// `collect_log.jsonl`: records of the scenes in the manifest, appended line by line.
struct Log {
    path: PathBuf,
    arrangements: BTreeMap<u32, ArrangementRecord>,
    pushes: BTreeMap<u64, PushRecord>,
}

impl Log {
    /// Opens the log; on a resume keeps the records of the `scenes` scenes in the manifest
    /// (dropping a torn last line), on a fresh run starts it empty.
    fn open(dir: &Path, resume: bool, scenes: u64, shard: (u64, u64)) -> Result<Log> {
        let path = dir.join(LOG);
        let mut log = Log {
            path: path.clone(),
            arrangements: BTreeMap::new(),
            pushes: BTreeMap::new(),
        };
        if resume && path.exists() {
            let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
            for line in text.lines() {
                let Ok(l) = serde_json::from_str::<LogLine>(line) else {
                    break; // a line torn by a kill: it and anything after are dropped
                };
                match l {
                    LogLine::Arrangement(a) if (a.scene as u64) < scenes => {
                        log.arrangements.insert(a.scene, a);
                    }
                    // Kept when the arrangement the push made is in the dataset.
                    LogLine::Push(p)
                        if (p.k + 1) % shard.1 == shard.0 && (p.k + 1) / shard.1 < scenes =>
                    {
                        log.pushes.insert(p.k, p);
                    }
                    _ => {}
                }
            }
        }
        let mut text = String::new();
        for a in log.arrangements.values() {
            text += &serde_json::to_string(&LogLine::Arrangement(a.clone())).expect("serialises");
            text.push('\n');
        }
        for p in log.pushes.values() {
            text += &serde_json::to_string(&LogLine::Push(p.clone())).expect("serialises");
            text.push('\n');
        }
        write_atomic(&path, text.as_bytes())?;
        Ok(log)
    }

    fn has_push(&self, k: u64) -> bool {
        self.pushes.contains_key(&k)
    }

    fn append(&mut self, line: &LogLine) -> Result<()> {
        let mut f = std::fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| Error::io(&self.path, e))?;
        let mut s = serde_json::to_string(line).expect("log lines serialise");
        s.push('\n');
        f.write_all(s.as_bytes())
            .and_then(|_| f.sync_data())
            .map_err(|e| Error::io(&self.path, e))?;
        match line {
            LogLine::Arrangement(a) => {
                self.arrangements.insert(a.scene, a.clone());
            }
            LogLine::Push(p) => {
                self.pushes.insert(p.k, p.clone());
            }
        }
        Ok(())
    }
}

/// The report from the final manifest and the log.
fn build_report(m: &Manifest, log: &Log, shard: (u64, u64), quota: u64) -> CollectReport {
    let mut r = CollectReport {
        shard: [shard.0, shard.1],
        target_samples: quota,
        arrangements: m.scenes.len() as u64,
        samples: total(m),
        good: m.counts.train.good + m.counts.test.good,
        bad: m.counts.train.bad + m.counts.test.bad,
        ..Default::default()
    };
    for s in &m.scenes {
        let Some(a) = log.arrangements.get(&s.id) else {
            r.unrecorded_arrangements += 1;
            continue;
        };
        let n = s.samples.total() as usize;
        for (t, l) in a.targets.iter().zip(&a.labels).take(n) {
            let key = match a.names.get(&(*t as u32)) {
                Some(name) if *t >= 0 => format!("{t:02} {name}"),
                _ => "none".to_string(),
            };
            let c = r.per_object.entry(key).or_default();
            if *l == 1 {
                c.good += 1;
            } else {
                c.bad += 1;
            }
        }
        r.label_agreement.push(a.agreement);
        r.acc_match_2mm.push(a.acc_match_2mm);
        r.seconds.add(&a.seconds);
        r.per_arrangement.push(ArrangementSummary {
            scene: s.id,
            k: a.k,
            episode: a.episode,
            step: a.step,
            samples: s.samples,
            agreement: a.agreement,
            acc_match_2mm: a.acc_match_2mm,
            objects_on_table: a.objects_on_table,
            clusters: a.clusters,
        });
    }
    for p in log.pushes.values() {
        if p.changed {
            r.pushes_changed += 1;
        } else {
            r.pushes_unchanged += 1;
        }
        r.pushes_failed += u64::from(p.push.is_some() && !p.executed);
        r.seconds.push += p.seconds;
    }
    let n = r.pushes_changed + r.pushes_unchanged;
    r.push_changed_share = (n > 0).then(|| r.pushes_changed as f64 / n as f64);
    let mean = |v: &[Option<f64>]| {
        let x: Vec<f64> = v.iter().flatten().copied().collect();
        (!x.is_empty()).then(|| x.iter().sum::<f64>() / x.len() as f64)
    };
    r.label_agreement_mean = mean(&r.label_agreement);
    r.acc_match_2mm_mean = mean(&r.acc_match_2mm);
    r
}

/// Names of the top-level (and `collect.*`) keys whose values differ.
pub(crate) fn differing_keys(a: &serde_json::Value, b: &serde_json::Value) -> Vec<String> {
    let mut out = Vec::new();
    let (Some(ao), Some(bo)) = (a.as_object(), b.as_object()) else {
        return vec!["config".into()];
    };
    let keys: std::collections::BTreeSet<&String> = ao.keys().chain(bo.keys()).collect();
    for key in keys {
        match (ao.get(key), bo.get(key)) {
            (Some(x), Some(y)) if json_close(x, y) => {}
            (Some(x), Some(y)) if key == "collect" && x.is_object() && y.is_object() => {
                out.extend(
                    differing_keys(x, y)
                        .into_iter()
                        .map(|k| format!("collect.{k}")),
                );
            }
            _ => out.push(key.clone()),
        }
    }
    out
}

/// Removes the shards of a scene whose manifest entry was never written (a kill between the
/// scene's last shard and its entry), so a resume redoes that scene under the same id.
pub(crate) fn drop_incomplete_scene(dir: &Path) -> Result<()> {
    let mut m = Manifest::load(dir)?;
    let ids: HashSet<u32> = m.scenes.iter().map(|s| s.id).collect();
    let (keep, drop): (Vec<_>, Vec<_>) = m.shards.drain(..).partition(|s| ids.contains(&s.scene));
    m.shards = keep;
    if drop.is_empty() {
        return Ok(());
    }
    for s in &drop {
        let c = match s.split {
            crate::dataset::Split::Train => &mut m.counts.train,
            crate::dataset::Split::Test => &mut m.counts.test,
        };
        c.good -= s.samples.good.min(c.good);
        c.bad -= s.samples.bad.min(c.bad);
    }
    m.write(dir)?;
    for s in &drop {
        remove_if_exists(&dir.join(&s.file))?;
    }
    Ok(())
}

fn remove_if_exists(p: &Path) -> Result<()> {
    match std::fs::remove_file(p) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(Error::io(p, e)),
        _ => Ok(()),
    }
}

/// Cuts the last samples (from the end of the last shards) so the dataset holds exactly `n`;
/// idempotent, so a kill part-way is repaired by running it again: every shard's new length
/// follows from the manifest alone.
pub(crate) fn cut_to(dir: &Path, n: u64) -> Result<()> {
    let mut m = Manifest::load(dir)?;
    let mut excess = total(&m).saturating_sub(n);
    if excess == 0 {
        return Ok(());
    }
    let mut i = m.shards.len();
    while excess > 0 && i > 0 {
        i -= 1;
        let e = m.shards[i].clone();
        let have = e.samples.total();
        let keep = have.saturating_sub(excess);
        excess -= have - keep;
        let path = dir.join(&e.file);
        let new = if keep == 0 {
            remove_if_exists(&path)?;
            m.shards.remove(i);
            ClassCounts::default()
        } else {
            let shard = Shard::read(&path)?;
            if (shard.len() as u64) < keep {
                return Err(Error::parse(
                    &path,
                    format!(
                        "{} samples, the manifest lists {have}; the dataset is damaged",
                        shard.len()
                    ),
                ));
            }
            let cut = prefix(&shard, keep as usize);
            if shard.len() as u64 > keep {
                cut.write(&path)?;
            }
            let (good, bad) = cut.class_counts();
            let c = ClassCounts {
                good: good as u64,
                bad: bad as u64,
            };
            m.shards[i].samples = c;
            c
        };
        let removed = ClassCounts {
            good: e.samples.good - new.good.min(e.samples.good),
            bad: e.samples.bad - new.bad.min(e.samples.bad),
        };
        let split = match e.split {
            crate::dataset::Split::Train => &mut m.counts.train,
            crate::dataset::Split::Test => &mut m.counts.test,
        };
        split.good -= removed.good.min(split.good);
        split.bad -= removed.bad.min(split.bad);
        if let Some(s) = m.scenes.iter_mut().find(|s| s.id == e.scene) {
            s.samples.good -= removed.good.min(s.samples.good);
            s.samples.bad -= removed.bad.min(s.samples.bad);
        }
    }
    m.write(dir)
}

/// The first `n` samples of a shard.
fn prefix(s: &Shard, n: usize) -> Shard {
    let p = s.points_per_sample;
    Shard {
        points_per_sample: p,
        points: s.points[..n * p * 3].to_vec(),
        normals: s.normals.as_ref().map(|v| v[..n * p * 3].to_vec()),
        label: s.label[..n].to_vec(),
        mu: s.mu[..n].to_vec(),
        pose: s.pose[..n * 16].to_vec(),
        width: s.width[..n].to_vec(),
        scene: s.scene[..n].to_vec(),
        view: s.view[..n].to_vec(),
    }
}

/// Removes shard files the manifest does not list (written just before a kill, then cut or
/// never reached again) and temporary files of interrupted writes.
pub(crate) fn remove_strays(dir: &Path) -> Result<()> {
    let m = Manifest::load(dir)?;
    let listed: HashSet<&str> = m.shards.iter().map(|s| s.file.as_str()).collect();
    let entries = std::fs::read_dir(dir).map_err(|e| Error::io(dir, e))?;
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().into_owned();
        let shard = (name.starts_with("train_") || name.starts_with("test_"))
            && name.ends_with(".npz")
            && !listed.contains(name.as_str());
        let tmp = name.starts_with('.') && name.contains(".tmp");
        if shard || tmp {
            remove_if_exists(&e.path())?;
        }
    }
    Ok(())
}
