//! The simulated collection cell: episodes reset from the scene file, pushes replayed.
//!
//! Arrangements are numbered: arrangement `k` is push `k % (pushes + 1)` of episode
//! `k / (pushes + 1)`, and every episode starts from the scene file with its own seed, so a
//! resumed run replays the pushes of the interrupted episode and continues with identical bytes.
//! Shard `I/M` does arrangements `I, I + M, I + 2M, …` and collects its quota of the N samples
//! ([`crate::dataset::merge::shard_quota`]); the last arrangement's samples are cut so the part
//! holds exactly its quota.

use super::capture::capture_views;
use super::cell::{CellTruth, CollectCell, LoopState, PushFrame};
use super::config::CollectConfig;
use super::records::{LogLine, PushRecord};
use super::run::push_once;
use crate::error::{Error, Result};
use crate::grasp::quality::{truth_cloud, PlacedTruth};
use crate::hardware::moves::{go_home, HOME_STEP_TIMEOUT_S};
use crate::hardware::Robot;
use crate::math::Pt3;
use crate::object::{ObjectLibrary, SceneSpec};
use crate::recon::pipeline::reconstruct;
use crate::rng::Rng;
use crate::robot::RobotModel;
use crate::sim::cell::Cell;
use crate::sim::sim_robot::SimTruth;
use crate::viz::Recorder;
use std::time::Instant;

fn episode_seed(seed: u64, episode: u64) -> u64 {
    Rng::new(seed).fork(0xE915_0DE0 + episode).next_u64()
}

/// A simulated cell for collection: the scene of the current episode, rebuilt from the file
/// for every episode.
pub struct SimCollect<'a> {
    base: &'a SceneSpec,
    lib: &'a ObjectLibrary,
    cfg: &'a CollectConfig,
    /// (episode, index of the next push, cell).
    cell: Option<(u64, u64, Cell)>,
    /// Episodes built (from the file) by this process.
    pub resets: u64,
    /// Seconds spent building episodes and replaying pushes.
    pub scene_seconds: f64,
}

impl<'a> SimCollect<'a> {
    /// A cell for `cfg`'s run on `base`; nothing is built until the first arrangement.
    pub fn new(base: &'a SceneSpec, lib: &'a ObjectLibrary, cfg: &'a CollectConfig) -> Self {
        SimCollect {
            base,
            lib,
            cfg,
            cell: None,
            resets: 0,
            scene_seconds: 0.0,
        }
    }

    /// A cell holding `cell` as arrangement `k`'s scene (benchmarks, experiments).
    pub fn with_cell(
        base: &'a SceneSpec,
        lib: &'a ObjectLibrary,
        cfg: &'a CollectConfig,
        cell: Cell,
        k: u64,
    ) -> Self {
        let per = cfg.pushes as u64 + 1;
        SimCollect {
            cell: Some((k / per, k % per, cell)),
            ..Self::new(base, lib, cfg)
        }
    }

    fn per_episode(&self) -> u64 {
        self.cfg.pushes as u64 + 1
    }

    fn cell(&self) -> &Cell {
        &self.cell.as_ref().expect("prepared before use").2
    }

    fn cell_mut(&mut self) -> &mut Cell {
        &mut self.cell.as_mut().expect("prepared before use").2
    }
}

impl CollectCell for SimCollect<'_> {
    fn robot(&mut self) -> &mut dyn Robot {
        &mut self.cell_mut().robot
    }

    fn model(&self) -> &RobotModel {
        self.cell().robot.model()
    }

    fn first(&self, done: u64) -> u64 {
        let (si, sn) = self.cfg.shard;
        done * sn + si
    }

    fn prepare(&mut self, k: u64, state: &mut LoopState) -> Result<bool> {
        let (si, sn) = self.cfg.shard;
        let per = self.per_episode();
        let (episode, step) = (k / per, k % per);
        let t = Instant::now();
        // Rebuild the episode when it is not the one in the cell or the cell is past this
        // step (a new episode, a resume); then replay the pushes up to this step.
        if self
            .cell
            .as_ref()
            .is_none_or(|(e, s, _)| *e != episode || *s > step)
        {
            let seed = episode_seed(self.cfg.seed, episode);
            let c = Cell::seeded(self.base.clone(), self.lib, seed, &self.cfg.robot)?
                .with_safety(&self.cfg.safety)?;
            self.resets += 1;
            self.cell = Some((episode, 0, c));
        }
        // Replay the episode's pushes exactly as they were made: capture, reconstruct, push
        // planned from the reconstruction (physics is deterministic). Sharded runs replay the
        // pushes after other shards' arrangements here too.
        let views = self.cfg.sphere.views(self.cfg.views);
        let off = Recorder::disabled();
        let cfg = self.cfg;
        let next = self.cell.as_ref().expect("built").1;
        for p in next..step {
            let c = self.cell_mut();
            let model = c.robot.model().clone();
            let cap = capture_views(&mut c.robot, &model, &views, &mut |_, _| Ok(()))?;
            let r = reconstruct(&cap.frames, &cfg.recon, &off)?;
            let objects: Vec<Vec<Pt3>> = r.objects.iter().map(|o| o.points.clone()).collect();
            let kp = episode * per + p;
            let mut rng = self.push_rng(kp);
            let o = push_once(self, &cfg.push, &mut rng, &objects, 0.0, kp, &off)?;
            // Each push is logged by the shard whose arrangement it makes (once, also when a
            // resumed run replays it).
            if (kp + 1) % sn == si && !state.log.has_push(kp) {
                state.progress.pushes += 1;
                state.progress.pushes_changed += o.changed as u64;
                state.log.append(&LogLine::Push(o))?;
            }
            self.cell.as_mut().expect("built").1 = p + 1;
        }
        self.scene_seconds += t.elapsed().as_secs_f64();
        Ok(true)
    }

    fn place(&self, k: u64) -> (u64, u64, String) {
        let per = self.per_episode();
        let (episode, step) = (k / per, k % per);
        (
            episode,
            step,
            format!("arrangement {k} (episode {episode}, push {step})"),
        )
    }

    fn truth(&self, seed: u64) -> Result<Option<CellTruth<'_>>> {
        let c = self.cell();
        let on_table: Vec<_> = c
            .sim()
            .object_poses()
            .into_iter()
            .filter_map(|(id, p)| c.placed.iter().find(|x| x.id == id).map(|x| (id, p, x)))
            .collect();
        let scene = PlacedTruth {
            objects: on_table
                .iter()
                .map(|(_, p, x)| (x.name().to_string(), *p))
                .collect(),
            table_z: c.spec.table.top_z,
        };
        Ok(Some(CellTruth {
            cloud: truth_cloud(&scene, self.lib, 0.0015, seed)?,
            table_z: c.spec.table.top_z,
            on_table,
        }))
    }

    fn push_follows(&self, k: u64) -> bool {
        k % self.per_episode() + self.cfg.shard.1 < self.per_episode()
    }

    fn push_rng(&self, k: u64) -> Rng {
        let per = self.per_episode();
        Rng::new(episode_seed(self.cfg.seed, k / per)).fork(0x9054 + k % per)
    }

    fn push_frame(&self, _fitted_z: f32) -> PushFrame {
        let c = self.cell();
        PushFrame {
            table_z: c.spec.table.top_z,
            center: c.spec.table.center,
            finger_length: c.sim().gripper.finger_length,
        }
    }

    fn logs_push(&self, k: u64) -> bool {
        let (si, sn) = self.cfg.shard;
        (k + 1) % sn == si
    }

    fn go_home(&mut self) -> Result<()> {
        let c = self.cell_mut();
        let open = c.sim().gripper.max_opening;
        c.robot.open_gripper(open)?;
        go_home(&mut c.robot, HOME_STEP_TIMEOUT_S)
    }

    fn clear_fallen(&mut self) -> Result<Vec<u32>> {
        let c = self.cell_mut();
        let mut removed = vec![];
        for (id, pose) in c.sim().object_poses() {
            if !c.spec.table.on_table(&pose) {
                c.sim_mut().remove_object(id);
                removed.push(id);
            }
        }
        Ok(removed)
    }

    fn push_failed(&mut self, _attempt: usize, _e: &Error) -> Result<bool> {
        Ok(true)
    }

    fn after(&mut self, k: u64, push: Option<&PushRecord>) -> Result<bool> {
        let step = k % self.per_episode();
        if let Some((_, next, _)) = self.cell.as_mut() {
            // Without a push the cell is dropped: the next arrangement starts from the file.
            *next = if push.is_some() { step + 1 } else { u64::MAX };
        }
        Ok(true)
    }

    fn next(&self, k: u64) -> u64 {
        k + self.cfg.shard.1
    }
}
