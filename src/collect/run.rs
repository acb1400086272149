//! The self-supervised collection loop (the paper's Figure 5): capture multi-view depth through
//! the robot, fuse (TSDF), segment, label candidates by force closure on the reconstructed
//! cloud, crop single views into dataset shards, push, repeat until N samples exist.
//!
//! Arrangements are numbered: arrangement `k` is push `k % (pushes + 1)` of episode
//! `k / (pushes + 1)`, and every episode starts from the scene file with its own seed, so a
//! resumed run replays the pushes of the interrupted episode and continues with identical bytes.

use crate::collect::capture::capture_views;
use crate::collect::push::{depth_change, execute_push, plan_push, PushConfig};
use crate::dataset::build::{add_scene, SceneSource};
use crate::dataset::{DatasetWriter, Manifest};
use crate::error::Result;
use crate::grasp::cloud::Cloud;
use crate::grasp::pipeline::LabelConfig;
use crate::grasp::quality::{truth_cloud, TruthScene};
use crate::grasp::views::view_cloud;
use crate::hardware::Robot;
use crate::math::Pt3;
use crate::recon::pipeline::{reconstruct, ReconstructConfig};
use crate::recon::views::ViewSphere;
use crate::rng::Rng;
use crate::sim::cell::Cell;
use crate::sim::scene::{ObjectLibrary, SceneSpec};
use crate::sim::sim_robot::{SimRobotConfig, SimTruth};
use crate::sim::world::PhysicsParams;
use crate::viz::Recorder;
use serde::Serialize;
use std::path::Path;
use std::time::Instant;

/// Settings of a collection run.
#[derive(Clone, Debug)]
pub struct CollectConfig {
    /// Stop once the dataset holds at least this many samples.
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
    /// Give up after this many arrangements (guards against a scene that yields nothing).
    pub max_arrangements: u64,
}

/// What the run did (`collect_report.json`).
#[derive(Clone, Debug, Default, Serialize)]
pub struct CollectReport {
    /// Arrangements captured and labelled by this process.
    pub arrangements: u64,
    /// Pushes that changed the scene.
    pub pushes_changed: u64,
    /// Pushes that did not (or failed to execute).
    pub pushes_unchanged: u64,
    /// Scene resets from the file.
    pub resets: u64,
    /// Samples in the dataset at the end.
    pub samples: u64,
    /// Good / bad samples.
    pub good: u64,
    /// Bad samples.
    pub bad: u64,
    /// Label agreement with simulator truth per arrangement (share of candidates).
    pub label_agreement: Vec<f64>,
    /// acc_Match at 2 mm (single views vs the complete cloud) per arrangement.
    pub acc_match_2mm: Vec<Option<f64>>,
    /// Seconds per stage.
    pub seconds: StageTimes,
}

/// Time per stage (s).
#[derive(Clone, Debug, Default, Serialize)]
pub struct StageTimes {
    /// Building and settling scenes (and replaying pushes on resume).
    pub scene: f64,
    /// Multi-view capture.
    pub capture: f64,
    /// TSDF fusion, extraction, segmentation, acc_Match.
    pub reconstruct: f64,
    /// Candidates, force closure, crops, shards.
    pub label: f64,
    /// Pushing.
    pub push: f64,
}

fn episode_seed(seed: u64, episode: u64) -> u64 {
    Rng::new(seed).fork(0xE915_0DE0 + episode).next_u64()
}

/// Runs (or resumes) collection into `out`; `progress(samples, arrangements, pushes)` is called
/// after each arrangement.
pub fn collect(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    out: &Path,
    cfg: &CollectConfig,
    resume: bool,
    progress: &mut dyn FnMut(&CollectReport),
) -> Result<CollectReport> {
    let mut writer = if resume && out.join("manifest.json").exists() {
        DatasetWriter::append(out)?
    } else {
        let m = Manifest::new(
            cfg.seed,
            0.2,
            cfg.label.crop.points,
            false,
            1024,
            serde_json::json!({ "collect": { "views": cfg.views, "pushes": cfg.pushes, "shard": [cfg.shard.0, cfg.shard.1] } }),
        );
        DatasetWriter::create(out, m)?
    };
    let mut report = CollectReport::default();
    let per_episode = cfg.pushes as u64 + 1;
    // Scenes already in the dataset are arrangements already done by this shard.
    let done = writer.manifest().scenes.len() as u64;
    let mut k = done * cfg.shard.1 + cfg.shard.0;
    let views = ViewSphere::default().views(cfg.views);
    let rec = Recorder::disabled();
    let mut cell: Option<(u64, u64, Cell)> = None; // (episode, next push index, cell)
    let mut arrangements = 0;
    while writer.manifest().counts.train.total() + writer.manifest().counts.test.total()
        < cfg.samples
    {
        if arrangements >= cfg.max_arrangements {
            return Err(crate::Error::invalid("collection", format!("{} arrangements gave only {} samples; the scene yields too few labelled grasps", arrangements, writer.manifest().counts.train.total() + writer.manifest().counts.test.total())));
        }
        let (episode, step) = (k / per_episode, k % per_episode);
        let t = Instant::now();
        // Rebuild the episode when we are not exactly at its next step (new episode or resume).
        if cell
            .as_ref()
            .is_none_or(|(e, s, _)| *e != episode || *s != step)
        {
            let seed = episode_seed(cfg.seed, episode);
            let mut c = Cell::build(
                base.clone(),
                lib,
                seed,
                PhysicsParams::default(),
                SimRobotConfig {
                    seed,
                    ..cfg.robot.clone()
                },
            )?;
            report.resets += 1;
            // Replay the episode's earlier pushes exactly as they were made: capture,
            // reconstruct, push planned from the reconstruction (physics is deterministic).
            for p in 0..step {
                let model = c.robot.model.clone();
                let run = capture_views(&mut c.robot, &model, &views, &mut |_, _| Ok(()))?;
                let r = reconstruct(&run.frames, &cfg.recon, &rec)?;
                let objects: Vec<Vec<Pt3>> = r.objects.iter().map(|o| o.points.clone()).collect();
                let mut rng = Rng::new(seed).fork(0x9054 + p);
                let _ = push_once(&mut c, cfg, &mut rng, Some(&objects));
            }
            cell = Some((episode, step, c));
        }
        report.seconds.scene += t.elapsed().as_secs_f64();
        let (_, next, c) = cell.as_mut().expect("cell");
        // Capture.
        let t = Instant::now();
        let model = c.robot.model.clone();
        let run = capture_views(&mut c.robot, &model, &views, &mut |_, _| Ok(()))?;
        report.seconds.capture += t.elapsed().as_secs_f64();
        // Reconstruct.
        let t = Instant::now();
        let r = reconstruct(&run.frames, &cfg.recon, &rec)?;
        report.seconds.reconstruct += t.elapsed().as_secs_f64();
        report
            .acc_match_2mm
            .push(r.acc.scene.values().get(1).copied().flatten());
        // Label.
        let t = Instant::now();
        let complete = Cloud::new(&r.complete.points, &r.complete.normals)?;
        let (sp, sn): (Vec<Pt3>, Vec<_>) = r
            .objects
            .iter()
            .flat_map(|o| o.points.iter().copied().zip(o.normals.iter().copied()))
            .unzip();
        let table_z = Some(-r.segmentation.plane.offset / r.segmentation.plane.normal.z);
        let view_clouds = run
            .frames
            .iter()
            .map(|f| view_cloud(f, false))
            .collect::<Result<Vec<_>>>()?;
        let truth = TruthScene {
            objects: c
                .robot
                .object_poses()
                .iter()
                .filter_map(|(id, p)| {
                    c.placed
                        .iter()
                        .find(|x| x.id == *id)
                        .map(|x| (x.name().to_string(), *p))
                })
                .collect(),
            table_z: c.spec.table.top_z,
        };
        let truth = truth_cloud(&truth, lib, 0.0015, cfg.seed)?;
        let name = format!("arrangement {k} (episode {episode}, push {step})");
        let src = SceneSource {
            complete: &complete,
            seeds: (&sp, &sn),
            table_z,
            views: &view_clouds,
            truth: Some(&truth),
            recon: &name,
            captures: &name,
        };
        let outcome = add_scene(&mut writer, &src, &cfg.label, cfg.seed ^ k, None)?;
        if let Some(a) = &outcome.agreement {
            report.label_agreement.push(a.rate);
        }
        report.seconds.label += t.elapsed().as_secs_f64();
        report.arrangements += 1;
        arrangements += 1;
        // Push to make the next arrangement of this episode (or let the next episode reset).
        let t = Instant::now();
        if step + 1 < per_episode {
            let objects: Vec<Vec<Pt3>> = r.objects.iter().map(|o| o.points.clone()).collect();
            let mut rng = Rng::new(episode_seed(cfg.seed, episode)).fork(0x9054 + step);
            match push_once(c, cfg, &mut rng, Some(&objects)) {
                Ok(true) => report.pushes_changed += 1,
                _ => report.pushes_unchanged += 1,
            }
            *next = step + 1;
        } else {
            *next = u64::MAX;
        }
        report.seconds.push += t.elapsed().as_secs_f64();
        let m = writer.manifest();
        report.samples = m.counts.train.total() + m.counts.test.total();
        report.good = m.counts.train.good + m.counts.test.good;
        report.bad = m.counts.train.bad + m.counts.test.bad;
        progress(&report);
        k += cfg.shard.1;
    }
    let m = writer.finish()?;
    report.samples = m.counts.train.total() + m.counts.test.total();
    Ok(report)
}

/// One push: planned from the given object clouds (or, when replaying, the true object
/// vertices, so a replay needs no reconstruction); true if the home view changed.
fn push_once(
    c: &mut Cell,
    cfg: &CollectConfig,
    rng: &mut Rng,
    objects: Option<&[Vec<Pt3>]>,
) -> Result<bool> {
    let owned: Vec<Vec<Pt3>>;
    let objects = match objects {
        Some(o) => o,
        None => {
            owned = c
                .robot
                .object_poses()
                .iter()
                .filter_map(|(id, pose)| {
                    c.placed.iter().find(|p| p.id == *id).map(|p| {
                        p.object
                            .shape
                            .mesh()
                            .vertices
                            .iter()
                            .map(|v| pose * Pt3::from(*v))
                            .collect()
                    })
                })
                .collect();
            &owned
        }
    };
    let Some(push) = plan_push(
        objects,
        c.spec.table.top_z,
        c.spec.table.center,
        &cfg.push,
        rng,
    ) else {
        return Ok(false);
    };
    let home = c.robot.model.home();
    c.robot.teleport(&home, c.robot.gripper.max_opening)?;
    let before = c.robot.capture()?;
    let fl = c.robot.gripper.finger_length;
    let pushed = execute_push(&mut c.robot, &push, fl, &cfg.push);
    let home = c.robot.model.home();
    c.robot.teleport(&home, c.robot.gripper.max_opening)?;
    c.robot.wait(0.5)?;
    for (id, pose) in c.robot.object_poses() {
        if !c.spec.table.on_table(&pose) {
            c.robot.remove_object(id);
        }
    }
    let after = c.robot.capture()?;
    Ok(pushed.is_ok()
        && depth_change(&before, &after, cfg.push.change_threshold) > cfg.push.change_fraction)
}
