//! The simulated cell as a [`TrialCell`]: scenes built from a seed, attempts judged from the
//! simulator's truth, every attempt logged to a rerun recording.

use crate::error::{Error, Result};
use crate::hardware::moves::{go_home, HOME_STEP_TIMEOUT_S};
use crate::hardware::safety::SafetyConfig;
use crate::hardware::Robot;
use crate::math::iso_to_rows;
use crate::object::{Category, LibraryObject, ObjectLibrary, ObjectSelection, SceneSpec};
use crate::plan::GraspPlanner;
use crate::robot::Approach;
use crate::sim::cell::Cell;
use crate::sim::record::{log_cell, log_frame, log_poses};
use crate::sim::sim_robot::{SimRobotConfig, SimTruth};
use crate::trial::executor::{ExecConfig, Grasp};
use crate::trial::judge::{failure_of, judge_attempt, Failure, JudgeOptions, Verdict};
use crate::trial::protocol::{Judged, Mode, NamedObject, Protocol, Reply, TrialCell};
use crate::trial::results::ChosenGrasp;
use crate::viz::{paths, pts, score_colour, Recorder};
use std::sync::Arc;

/// How the simulated cell runs attempts: the executor, the approach, the simulated robot.
#[derive(Clone, Debug, Default)]
pub struct SimCellConfig {
    /// How the hand moves and grips.
    pub exec: ExecConfig,
    /// The path to and from each grasp (the planner's checks follow the same).
    pub approach: Approach,
    /// Simulated robot settings (camera noise etc.); its seed is each scene's.
    pub robot: SimRobotConfig,
    /// The safety layer's limits over the simulated robot (a robot file's `[safety]`).
    pub safety: SafetyConfig,
}

/// The simulated cell of a trial: the base scene (table, arrangement), the library, and the
/// cell of the current scene.
pub struct SimTrialCell<'a> {
    base: &'a SceneSpec,
    lib: &'a ObjectLibrary,
    cfg: &'a SimCellConfig,
    protocol: Protocol,
    seed: u64,
    rec: &'a Recorder,
    objects: Vec<Arc<LibraryObject>>,
    cell: Option<Cell>,
    scene_seed: u64,
    /// The single-target object (its id in the current cell).
    intended: Option<u32>,
    mode: Mode,
    removed: usize,
}

/// The lowercase category name used in results.
pub fn category_name(c: Category) -> String {
    format!("{c:?}").to_lowercase()
}

impl<'a> SimTrialCell<'a> {
    /// A cell for `mode` on `base` (a `single` or a clutter scene: its table and arrangement;
    /// its object selection is replaced by the protocol's); scenes are seeded from `seed`.
    pub fn new(
        mode: Mode,
        base: &'a SceneSpec,
        lib: &'a ObjectLibrary,
        protocol: &Protocol,
        cfg: &'a SimCellConfig,
        seed: u64,
        rec: &'a Recorder,
    ) -> Result<Self> {
        let objects: Vec<_> = lib
            .with_split(protocol.split)
            .into_iter()
            .cloned()
            .collect();
        if mode == Mode::Single && objects.is_empty() {
            return Err(Error::invalid(
                "single experiment",
                format!("the library has no {:?} objects", protocol.split),
            ));
        }
        Ok(SimTrialCell {
            base,
            lib,
            cfg,
            protocol: protocol.clone(),
            seed,
            rec,
            objects,
            cell: None,
            scene_seed: 0,
            intended: None,
            mode,
            removed: 0,
        })
    }

    fn build(&mut self, spec: SceneSpec, seed: u64, step: usize) -> Result<&mut Cell> {
        let cell =
            Cell::seeded(spec, self.lib, seed, &self.cfg.robot)?.with_safety(&self.cfg.safety)?;
        self.scene_seed = seed;
        self.rec.set_step("attempt", step as i64);
        if self.rec.is_enabled() {
            self.rec.clear(paths::OBJECTS)?;
            self.rec.set_time(cell.sim().time());
            log_cell(self.rec, cell.sim(), &cell.placed)?;
        }
        Ok(self.cell.insert(cell))
    }

    fn cell(&mut self) -> Result<&mut Cell> {
        self.cell
            .as_mut()
            .ok_or_else(|| Error::invalid("trial", "an attempt before any scene was set up"))
    }

    /// After a clutter attempt: the grasped object leaves, a failed grasp lets go, the rest
    /// settles as it would while a real arm goes home, and what fell off the table is gone.
    fn after_clutter_attempt(&mut self, verdict: &Verdict) -> Result<()> {
        let rec = self.rec;
        let cell = self.cell()?;
        let mut removed = 0;
        if verdict.success {
            if let Some(t) = verdict.target {
                cell.sim_mut().remove_object(t);
                rec.clear(&paths::object(t as usize))?;
                removed += 1;
            }
        }
        // A failed attempt may still hold its object (lifted, but touching another one). A
        // refusal here (the layer stopped) is the next attempt's to report.
        if !verdict.success {
            let open = cell.sim().gripper.max_opening;
            let _ = cell.robot.open_gripper(open);
        }
        cell.sim_mut().settle_objects();
        for (id, pose) in cell.sim().object_poses() {
            if !cell.spec.table.on_table(&pose) {
                cell.sim_mut().remove_object(id);
                rec.clear(&paths::object(id as usize))?;
            }
        }
        self.removed += removed;
        Ok(())
    }
}

impl TrialCell for SimTrialCell<'_> {
    fn single_object(&mut self, _set: usize, index: usize) -> Result<Reply<Option<NamedObject>>> {
        Ok(Reply::Answer(self.objects.get(index).map(|o| {
            (o.name().to_string(), Some(category_name(o.category())))
        })))
    }

    fn place_single(
        &mut self,
        set: usize,
        index: usize,
        k: usize,
        step: usize,
    ) -> Result<Reply<bool>> {
        let obj = self.objects[index].clone();
        let seed = self
            .seed
            .wrapping_mul(1_000_003)
            .wrapping_add((set * 10_000 + index * 100 + k) as u64);
        let spec = SceneSpec {
            name: format!("single_{}", obj.name()),
            seed,
            objects: ObjectSelection {
                names: vec![obj.name().to_string()],
                ..Default::default()
            },
            ..self.base.clone()
        };
        let cell = self.build(spec, seed, step)?;
        let id = cell.sim().object_poses().first().map(|(id, _)| *id);
        self.intended = id;
        Ok(Reply::Answer(id.is_some()))
    }

    fn place_clutter(&mut self, round: usize, step: usize) -> Result<Reply<usize>> {
        let seed = self.seed.wrapping_mul(1_000_003).wrapping_add(round as u64);
        let spec = SceneSpec {
            name: format!("clutter_{round}"),
            seed,
            objects: ObjectSelection {
                draw: Some(match self.mode {
                    Mode::Vgn => self.protocol.vgn_objects,
                    _ => self.protocol.clutter_objects,
                }),
                split: Some(self.protocol.split),
                ..Default::default()
            },
            ..self.base.clone()
        };
        self.intended = None;
        self.removed = 0;
        let mode = self.mode;
        let cell = self.build(spec, seed, step)?;
        Ok(Reply::Answer(match mode {
            // VGN counts what is on the table once the scene is made.
            Mode::Vgn => cell.sim().object_poses().len(),
            _ => cell.placed.len(),
        }))
    }

    fn cleared(&mut self, _successes: usize) -> bool {
        self.cell
            .as_ref()
            .is_none_or(|c| c.sim().object_poses().is_empty())
    }

    fn attempt(
        &mut self,
        planner: &mut dyn GraspPlanner,
        step: usize,
        _name: &str,
    ) -> Result<Option<Judged>> {
        let (rec, cfg, intended, scene_seed) = (self.rec, self.cfg, self.intended, self.scene_seed);
        let mode = self.mode;
        rec.set_step("attempt", step as i64);
        let cell = self.cell()?;
        // Home with the gripper open, through the safety layer like every other move.
        let gripper = cell.sim().gripper;
        let ready = cell
            .robot
            .open_gripper(gripper.max_opening)
            .and_then(|()| go_home(&mut cell.robot, HOME_STEP_TIMEOUT_S))
            .and_then(|()| cell.robot.wait(0.1));
        if let Err(e) = ready {
            let v = Verdict {
                success: false,
                failure: Some(failure_of(&e)),
                target: None,
                touched_others: vec![],
                closed_width: None,
                detail: format!("before the attempt: {e}"),
                weak: None,
            };
            return Ok(Some(Judged {
                verdict: v,
                pt_s: 0.0,
                view_clear: false,
                object: None,
                grasp: None,
                scene_seed: Some(scene_seed),
                target_pose: None,
                quit: false,
            }));
        }
        let robot = &mut cell.robot;
        let frame = robot.capture()?;
        let q = robot.joint_state()?.positions;
        let poses_at_plan = robot.inner().object_poses();
        let plan = planner.plan(&frame, robot.model(), &q)?;
        let pt = plan.pt_s;
        let view_clear = plan.points.is_empty();
        if rec.is_enabled() {
            rec.set_time(robot.inner().time());
            log_poses(rec, robot.inner())?;
            log_frame(rec, &frame)?;
            rec.points(
                &format!("{}/above_table", paths::GRASPS),
                &pts(&plan.points),
                &[[230, 230, 230, 255]],
                0.0015,
            )?;
            let top: Vec<_> = plan.ranked.iter().take(30).collect();
            let poses: Vec<_> = top.iter().map(|g| g.pose).collect();
            let widths: Vec<f32> = top
                .iter()
                .map(|g| g.width + cfg.approach.open_margin)
                .collect();
            let colours: Vec<[u8; 4]> = top.iter().map(|g| score_colour(g.score)).collect();
            rec.grasps(paths::CANDIDATES, &poses, &widths, &gripper, &colours)?;
            match plan.best() {
                Some(b) => rec.grasp(
                    paths::CHOSEN,
                    &b.pose,
                    cfg.approach.opening(b.width, &gripper),
                    &gripper,
                    [40, 120, 255, 255],
                )?,
                None => rec.clear(paths::CHOSEN)?,
            }
            rec.text(
                paths::LOG,
                &format!(
                    "plan: {} candidates, PT {:.2} s, {}",
                    plan.ranked.len(),
                    pt,
                    match plan.best() {
                        Some(b) => format!("chose rank {} (score {:.3})", b.rank, b.score),
                        None => "no feasible grasp (✗)".into(),
                    }
                ),
            )?;
        }
        let pose_of = |id: Option<u32>| {
            id.and_then(|t| poses_at_plan.iter().find(|(i, _)| *i == t))
                .map(|(_, p)| iso_to_rows(p))
        };
        let Some(best) = plan.best() else {
            let v = Verdict {
                success: false,
                failure: Some(Failure::NoGrasp),
                target: None,
                touched_others: vec![],
                closed_width: None,
                detail: String::new(),
                weak: None,
            };
            rec.text(paths::LOG, "verdict: fail (no_grasp)")?;
            if view_clear && self.mode.is_clutter() {
                rec.text(
                    paths::LOG,
                    &format!(
                        "round ends: nothing above the table in view, {} object(s) left outside it",
                        poses_at_plan.len()
                    ),
                )?;
            }
            return Ok(Some(Judged {
                verdict: v,
                pt_s: pt,
                view_clear,
                object: None,
                grasp: None,
                scene_seed: Some(scene_seed),
                target_pose: pose_of(intended),
                quit: false,
            }));
        };
        let chosen = ChosenGrasp {
            pose: iso_to_rows(&best.pose),
            width: best.width,
            score: best.score,
            rank: best.rank,
        };
        let g = Grasp {
            pose: best.pose,
            width: best.width,
        };
        let options = JudgeOptions {
            intended,
            weak: mode == Mode::Vgn,
        };
        let v = judge_attempt(robot, &g, &gripper, &cfg.exec, &cfg.approach, options, rec);
        if !v.success {
            planner.grasp_failed(&g.pose);
        }
        if rec.is_enabled() {
            rec.set_time(robot.inner().time());
            rec.text(
                paths::LOG,
                &format!(
                    "verdict: {}{} {}",
                    if v.success { "success" } else { "fail" },
                    v.failure.map(|f| format!(" ({f:?})")).unwrap_or_default(),
                    v.detail
                ),
            )?;
        }
        let target = intended.or(v.target);
        let object = v
            .target
            .and_then(|t| cell.placed.iter().find(|p| p.id == t))
            .map(|p| {
                (
                    p.name().to_string(),
                    Some(category_name(p.object.category())),
                )
            });
        if self.mode.is_clutter() {
            self.after_clutter_attempt(&v)?;
        }
        Ok(Some(Judged {
            verdict: v,
            pt_s: pt,
            view_clear: false,
            object,
            grasp: Some(chosen),
            scene_seed: Some(scene_seed),
            target_pose: pose_of(target),
            quit: false,
        }))
    }

    fn removed(&mut self, _round: usize, _successes: usize) -> Result<Reply<usize>> {
        Ok(Reply::Answer(self.removed))
    }

    fn say(&mut self, _msg: &str) -> Result<()> {
        Ok(())
    }
}

/// Runs `run` on the simulated cell: scenes from `base` and `lib`, attempts judged from truth
/// and logged to `rec`; `progress` hears of every attempt.
pub fn run_sim_trial(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    planner: &mut dyn GraspPlanner,
    run: &crate::trial::protocol::TrialRun,
    cfg: &SimCellConfig,
    progress: &mut dyn FnMut(&crate::trial::results::Attempt),
    rec: &Recorder,
) -> Result<crate::trial::results::Results> {
    let mut cell = SimTrialCell::new(run.mode, base, lib, &run.protocol, cfg, run.seed, rec)?;
    Ok(crate::trial::protocol::run_trial(&mut cell, planner, run, progress, None)?.results)
}
