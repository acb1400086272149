//! The paper's grasp experiments in simulation: single target (each unknown object alone, several
//! attempts per set) and clutter (6 objects, up to 10 attempts a round), with SR / CR / PT.

use crate::error::{Error, Result};
use crate::hardware::Robot;
use crate::plan::GraspPlanner;
use crate::sim::cell::Cell;
use crate::sim::record::{log_cell, log_frame, log_poses};
use crate::sim::scene::{Category, ObjectLibrary, ObjectSelection, SceneSpec, Split};
use crate::sim::sim_robot::{SimRobotConfig, SimTruth};
use crate::sim::world::PhysicsParams;
use crate::trial::executor::{ExecConfig, Grasp};
use crate::trial::judge::{judge_attempt, Failure, Verdict};
use crate::viz::{paths, pts, score_colour, Recorder};
use serde::Serialize;
use std::collections::BTreeMap;

/// One attempt's record.
#[derive(Clone, Debug, Serialize)]
pub struct Attempt {
    /// Set (single) or round (clutter) index.
    pub round: usize,
    /// Attempt index within the round.
    pub index: usize,
    /// Object the attempt was about (single) or that was grasped (clutter), by name.
    pub object: Option<String>,
    /// Its category.
    pub category: Option<String>,
    /// The judge's verdict.
    pub verdict: Verdict,
    /// Preparation time, image to chosen grasp (s).
    pub pt_s: f64,
}

/// Success counts for a group (object or category).
#[derive(Clone, Debug, Default, Serialize)]
pub struct Tally {
    /// Attempts made.
    pub attempts: usize,
    /// Successes.
    pub successes: usize,
}

impl Tally {
    /// Success rate (0 when there were no attempts).
    pub fn rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            self.successes as f64 / self.attempts as f64
        }
    }
}

/// Results of an experiment (`results.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Results {
    /// `single` or `clutter`.
    pub mode: String,
    /// Planner name.
    pub planner: String,
    /// Seed.
    pub seed: u64,
    /// Success rate: successes / attempts.
    pub sr: f64,
    /// Completion rate (clutter): objects removed / objects placed.
    pub cr: Option<f64>,
    /// Preparation time mean and 95th percentile (s).
    pub pt_s: PtStats,
    /// Attempts made.
    pub attempts: usize,
    /// Successes.
    pub successes: usize,
    /// Per object name.
    pub per_object: BTreeMap<String, Tally>,
    /// Per category.
    pub per_category: BTreeMap<String, Tally>,
    /// Failure reasons and their counts.
    pub failures: BTreeMap<String, usize>,
    /// Clutter: how the rounds ended (`cleared`, `attempt_limit`, `no_grasp`, `view_clear`)
    /// and their counts.
    pub round_ends: BTreeMap<String, usize>,
    /// Every attempt.
    pub log: Vec<Attempt>,
}

/// Mean and p95 of the preparation time.
#[derive(Clone, Debug, Default, Serialize)]
pub struct PtStats {
    /// Mean (s).
    pub mean: f64,
    /// 95th percentile (s).
    pub p95: f64,
}

/// Settings of an experiment.
#[derive(Clone, Debug)]
pub struct ExperimentConfig {
    /// Sets (single) or rounds (clutter).
    pub rounds: usize,
    /// Attempts per object per set (single; the paper: 4).
    pub attempts_per_object: usize,
    /// Objects per clutter round (the paper: 6).
    pub clutter_objects: usize,
    /// Attempt limit per clutter round (the paper: 10).
    pub clutter_attempts: usize,
    /// Which library split the objects come from (the paper: the unknown `test` objects).
    pub split: Split,
    /// Execution parameters.
    pub exec: ExecConfig,
    /// Simulated robot settings (camera noise etc.).
    pub robot: SimRobotConfig,
    /// Seed.
    pub seed: u64,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        ExperimentConfig {
            rounds: 1,
            attempts_per_object: 4,
            clutter_objects: 6,
            clutter_attempts: 10,
            split: Split::Test,
            exec: ExecConfig::default(),
            robot: SimRobotConfig::default(),
            seed: 0,
        }
    }
}

fn category_name(c: Category) -> String {
    format!("{c:?}").to_lowercase()
}

/// One planning + execution attempt on the cell's current state, logged to `rec`: the verdict,
/// the preparation time, and whether the view held no points above the table.
fn attempt(
    cell: &mut Cell,
    planner: &mut dyn GraspPlanner,
    cfg: &ExperimentConfig,
    intended: Option<u32>,
    rec: &Recorder,
) -> Result<(Verdict, f64, bool)> {
    let robot = &mut cell.robot;
    let home = robot.model.home();
    robot.teleport(&home, robot.gripper.max_opening)?;
    robot.wait(0.1)?;
    let frame = robot.capture()?;
    let q = robot.joint_state()?.positions;
    let plan = planner.plan(&frame, &robot.model, &q)?;
    let pt = plan.pt_s;
    let view_clear = plan.points.is_empty();
    let gripper = robot.gripper;
    if rec.is_enabled() {
        rec.set_time(robot.world.time);
        log_poses(rec, robot)?;
        log_frame(rec, &frame)?;
        rec.points(
            &format!("{}/above_table", paths::GRASPS),
            &pts(&plan.points),
            &[[230, 230, 230, 255]],
            0.0015,
        )?;
        let top: Vec<_> = plan.ranked.iter().take(30).collect();
        let poses: Vec<_> = top.iter().map(|g| g.pose).collect();
        let widths: Vec<f32> = top.iter().map(|g| g.width + cfg.exec.open_margin).collect();
        let colours: Vec<[u8; 4]> = top.iter().map(|g| score_colour(g.score)).collect();
        rec.grasps(paths::CANDIDATES, &poses, &widths, &gripper, &colours)?;
        match plan.best() {
            Some(b) => rec.grasp(
                paths::CHOSEN,
                &b.pose,
                (b.width + cfg.exec.open_margin).min(gripper.max_opening),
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
    let Some(best) = plan.best() else {
        let v = Verdict {
            success: false,
            failure: Some(Failure::NoGrasp),
            target: None,
            touched_others: vec![],
            closed_width: None,
            detail: String::new(),
        };
        rec.text(paths::LOG, "verdict: fail (no_grasp)")?;
        return Ok((v, pt, view_clear));
    };
    let g = Grasp {
        pose: best.pose,
        width: best.width,
    };
    let v = judge_attempt(robot, &g, &gripper, &cfg.exec, intended, rec);
    if !v.success {
        planner.grasp_failed(&g.pose);
    }
    if rec.is_enabled() {
        rec.set_time(robot.world.time);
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
    Ok((v, pt, false))
}

/// Logs a freshly built cell (table, objects, arm) after clearing the previous one's objects.
fn log_new_cell(rec: &Recorder, cell: &Cell) -> Result<()> {
    if rec.is_enabled() {
        rec.clear(paths::OBJECTS)?;
        rec.set_time(cell.robot.world.time);
        log_cell(rec, &cell.robot, &cell.placed)?;
    }
    Ok(())
}

pub(crate) fn summarise(
    mode: &str,
    planner: &str,
    cfg: &ExperimentConfig,
    log: Vec<Attempt>,
    cr: Option<f64>,
) -> Results {
    let mut per_object: BTreeMap<String, Tally> = BTreeMap::new();
    let mut per_category: BTreeMap<String, Tally> = BTreeMap::new();
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    let mut pts: Vec<f64> = vec![];
    for a in &log {
        if let Some(o) = &a.object {
            let t = per_object.entry(o.clone()).or_default();
            t.attempts += 1;
            t.successes += a.verdict.success as usize;
        }
        if let Some(c) = &a.category {
            let t = per_category.entry(c.clone()).or_default();
            t.attempts += 1;
            t.successes += a.verdict.success as usize;
        }
        if let Some(f) = a.verdict.failure {
            *failures
                .entry(
                    serde_json::to_value(f)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default(),
                )
                .or_default() += 1;
        }
        pts.push(a.pt_s);
    }
    pts.sort_by(f64::total_cmp);
    let pt_s = if pts.is_empty() {
        PtStats::default()
    } else {
        PtStats {
            mean: pts.iter().sum::<f64>() / pts.len() as f64,
            p95: pts[((pts.len() as f64 * 0.95).ceil() as usize).clamp(1, pts.len()) - 1],
        }
    };
    let successes = log.iter().filter(|a| a.verdict.success).count();
    let attempts = log.len();
    Results {
        mode: mode.into(),
        planner: planner.into(),
        seed: cfg.seed,
        sr: if attempts == 0 {
            0.0
        } else {
            successes as f64 / attempts as f64
        },
        cr,
        pt_s,
        attempts,
        successes,
        per_object,
        per_category,
        failures,
        round_ends: BTreeMap::new(),
        log,
    }
}

/// Single-target experiment: each object of the split alone in a random pose, `attempts_per_object`
/// attempts each per set (a fresh random pose per attempt), `rounds` sets. `base` gives the table
/// and the arrangement (a `single` scene); its object selection is replaced. Every attempt (view,
/// candidates, chosen grasp, the arm's motion, the verdict) is logged to `rec` on the `attempt`
/// timeline.
pub fn run_single(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    planner: &mut dyn GraspPlanner,
    cfg: &ExperimentConfig,
    progress: &mut dyn FnMut(&Attempt),
    rec: &Recorder,
) -> Result<Results> {
    let objects: Vec<_> = lib.with_split(cfg.split).into_iter().cloned().collect();
    if objects.is_empty() {
        return Err(Error::invalid(
            "single experiment",
            format!("the library has no {:?} objects", cfg.split),
        ));
    }
    let mut log = vec![];
    for set in 0..cfg.rounds {
        for (oi, obj) in objects.iter().enumerate() {
            for k in 0..cfg.attempts_per_object {
                let seed = cfg
                    .seed
                    .wrapping_mul(1_000_003)
                    .wrapping_add((set * 10_000 + oi * 100 + k) as u64);
                let spec = SceneSpec {
                    name: format!("single_{}", obj.name()),
                    seed,
                    objects: ObjectSelection {
                        names: vec![obj.name().to_string()],
                        ..Default::default()
                    },
                    ..base.clone()
                };
                let mut cell = Cell::build(
                    spec,
                    lib,
                    seed,
                    PhysicsParams::default(),
                    SimRobotConfig {
                        seed,
                        ..cfg.robot.clone()
                    },
                )?;
                let id = cell.robot.world.objects.first().map(|o| o.id);
                planner.new_scene();
                rec.set_step("attempt", log.len() as i64);
                log_new_cell(rec, &cell)?;
                let (verdict, pt_s, _) = match id {
                    Some(id) => attempt(&mut cell, planner, cfg, Some(id), rec)?,
                    None => continue, // fell off the table while settling: not an attempt
                };
                let a = Attempt {
                    round: set,
                    index: k,
                    object: Some(obj.name().to_string()),
                    category: Some(category_name(obj.category())),
                    verdict,
                    pt_s,
                };
                progress(&a);
                log.push(a);
            }
        }
    }
    Ok(summarise("single", &planner.name(), cfg, log, None))
}

/// Clutter experiment: `clutter_objects` objects of the split piled on the table, up to
/// `clutter_attempts` attempts a round or until cleared; a grasped object is removed. `base` gives
/// the table and the arrangement (e.g. the `pile` scene); its object selection is replaced.
/// A round also ends at a ✗ (no feasible grasp: counted as a failed attempt; the scene has not
/// changed, so planning it again gives the same answer), and when the view holds nothing above
/// the table although objects remain elsewhere on it (the robot sees a clear workspace: not an
/// attempt). Objects left count against CR either way. Every attempt is logged to `rec` on the
/// `attempt` timeline.
pub fn run_clutter(
    base: &SceneSpec,
    lib: &ObjectLibrary,
    planner: &mut dyn GraspPlanner,
    cfg: &ExperimentConfig,
    progress: &mut dyn FnMut(&Attempt),
    rec: &Recorder,
) -> Result<Results> {
    let mut log = vec![];
    let mut round_ends: BTreeMap<String, usize> = BTreeMap::new();
    let (mut placed_total, mut removed_total) = (0usize, 0usize);
    for round in 0..cfg.rounds {
        let seed = cfg.seed.wrapping_mul(1_000_003).wrapping_add(round as u64);
        let spec = SceneSpec {
            name: format!("clutter_{round}"),
            seed,
            objects: ObjectSelection {
                draw: Some(cfg.clutter_objects),
                split: Some(cfg.split),
                ..Default::default()
            },
            ..base.clone()
        };
        let mut cell = Cell::build(
            spec,
            lib,
            seed,
            PhysicsParams::default(),
            SimRobotConfig {
                seed,
                ..cfg.robot.clone()
            },
        )?;
        placed_total += cell.placed.len();
        planner.new_scene();
        rec.set_step("attempt", log.len() as i64);
        log_new_cell(rec, &cell)?;
        let mut end = "attempt_limit";
        for k in 0..cfg.clutter_attempts {
            if cell.robot.world.objects.is_empty() {
                end = "cleared";
                break;
            }
            rec.set_step("attempt", log.len() as i64);
            let (verdict, pt_s, view_clear) = attempt(&mut cell, planner, cfg, None, rec)?;
            if view_clear {
                end = "view_clear";
                rec.text(
                    paths::LOG,
                    &format!(
                        "round ends: nothing above the table in view, {} object(s) left outside it",
                        cell.robot.world.objects.len()
                    ),
                )?;
                break;
            }
            let no_grasp = verdict.failure == Some(Failure::NoGrasp);
            let obj = verdict
                .target
                .and_then(|t| cell.placed.iter().find(|p| p.id == t));
            let (object, category) = (
                obj.map(|p| p.name().to_string()),
                obj.map(|p| category_name(p.object.category())),
            );
            if verdict.success {
                if let Some(t) = verdict.target {
                    cell.robot.remove_object(t);
                    rec.clear(&paths::object(t as usize))?;
                    removed_total += 1;
                }
            }
            // A failed attempt may still hold its object (lifted, but touching another one):
            // let go of it here. Then the rest settles before the next view, as it would
            // while a real arm goes home (what was dropped or pushed, or leaned on a removed
            // object, comes to rest).
            if !verdict.success {
                let open = cell.robot.gripper.max_opening;
                cell.robot.open_gripper(open)?;
            }
            cell.robot.world.settle_below(3.0, 0.001, 0.02, 0.25);
            // Objects knocked off the table are gone for this round.
            for (id, pose) in cell.robot.object_poses() {
                if !cell.spec.table.on_table(&pose) {
                    cell.robot.remove_object(id);
                    rec.clear(&paths::object(id as usize))?;
                }
            }
            let a = Attempt {
                round,
                index: k,
                object,
                category,
                verdict,
                pt_s,
            };
            progress(&a);
            log.push(a);
            if no_grasp {
                end = "no_grasp";
                break;
            }
        }
        if end == "attempt_limit" && cell.robot.world.objects.is_empty() {
            end = "cleared";
        }
        *round_ends.entry(end.to_string()).or_default() += 1;
    }
    let cr = if placed_total == 0 {
        None
    } else {
        Some(removed_total as f64 / placed_total as f64)
    };
    let mut r = summarise("clutter", &planner.name(), cfg, log, cr);
    r.round_ends = round_ends;
    Ok(r)
}

/// The results as a Markdown table in the form of the paper's Tables 1 and 3.
pub fn results_markdown(r: &Results) -> String {
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    let mut s = String::new();
    if r.mode == "single" {
        s += "| Model | Fruit | Box | Column | Avg |\n|---|---|---|---|---|\n";
        let cat = |c: &str| {
            r.per_category
                .get(c)
                .map(|t| pct(t.rate()))
                .unwrap_or_else(|| "–".into())
        };
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            r.planner,
            cat("fruit"),
            cat("box"),
            cat("column"),
            pct(r.sr)
        );
    } else {
        s += "| Model | SR | CR | PT mean | PT p95 |\n|---|---|---|---|---|\n";
        s += &format!(
            "| {} | {} | {} | {:.2} s | {:.2} s |\n",
            r.planner,
            pct(r.sr),
            r.cr.map(pct).unwrap_or_else(|| "–".into()),
            r.pt_s.mean,
            r.pt_s.p95
        );
    }
    s += &format!(
        "\n{} attempts, {} successes, seed {}.",
        r.attempts, r.successes, r.seed
    );
    for (label, counts) in [("Failures", &r.failures), ("Rounds ended", &r.round_ends)] {
        if !counts.is_empty() {
            let list: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
            s += &format!(" {label}: {}.", list.join(", "));
        }
    }
    s.push('\n');
    s
}
