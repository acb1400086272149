//! The paper's single-view pipeline (Figure 12) as stages called in order, each a method with
//! a plain output struct: view (organised cloud with normals, depth and workspace crop, the
//! hand dropped) → table (RANSAC plane, points above it) → candidates → scores → rank → choice
//! (the best grasp that is kinematically feasible with a collision-free approach).

use super::config::PlannerConfig;
use super::lever::Objects;
use super::scorer::*;
use super::view::*;
use crate::camera::DepthFrame;
use crate::error::Result;
use crate::grasp::views::{view_points, ViewPoints};
use crate::grasp::{Candidate, CandidateSampler, Cloud};
use crate::math::{iso_to_rows, Iso3, Pt3, Vec3};
use crate::par;
use crate::plan::{GraspPlanner, Plan, RankedGrasp};
use crate::recon::segment::fit_plane;
use crate::rng::Rng;
use crate::robot::{Approach, GripperGeometry, RobotModel};
use std::time::Instant;

/// The single-view planner around a scorer.
pub struct SingleViewPlanner<S: Scorer> {
    /// Settings.
    pub config: PlannerConfig,
    /// The path to and from the grasp that feasibility checks (the executor's).
    pub approach: Approach,
    /// The gripper.
    pub gripper: GripperGeometry,
    /// The scorer (a classifier or the geometric baseline).
    pub scorer: S,
    pub(super) rng: Rng,
    pub(super) failed: Vec<Iso3>,
}

impl<S: Scorer> SingleViewPlanner<S> {
    /// A planner with a scorer that checks grasps along `approach`.
    pub fn new(
        config: PlannerConfig,
        approach: Approach,
        gripper: GripperGeometry,
        scorer: S,
    ) -> Self {
        let rng = Rng::new(config.seed);
        SingleViewPlanner {
            config,
            approach,
            gripper,
            scorer,
            rng,
            failed: vec![],
        }
    }
}

impl<S: Scorer> GraspPlanner for SingleViewPlanner<S> {
    fn name(&self) -> String {
        self.scorer.name()
    }

    fn grasp_failed(&mut self, pose: &Iso3) {
        self.failed.push(*pose);
    }

    fn new_scene(&mut self) {
        self.failed.clear();
    }

    fn plan(&mut self, frame: &DepthFrame, model: &RobotModel, q_now: &[f32]) -> Result<Plan> {
        let t0 = Instant::now();
        let mut lap = Lap::default();
        let view = self.view_stage(frame, model, q_now);
        lap.stage("cloud");
        let scene = self.table_stage(&view);
        lap.stage("table");
        let mut plan = Plan {
            table_z: scene.table_z,
            ..Plan::default()
        };
        if scene.ws_points.is_empty() || view.points.is_empty() {
            plan.pt_s = t0.elapsed().as_secs_f64();
            plan.stages = lap.stages;
            return Ok(plan);
        }
        let full = Cloud::new(&view.points, &view.normals)?;
        let above = Cloud::new(&scene.above_points, &scene.above_normals)?;
        let cands = self.candidate_stage(&full, &scene)?;
        lap.stage("candidates");
        let scores = self
            .scorer
            .score(&full, &view.all, &cands, &self.gripper, &mut self.rng)?;
        lap.stage("score");
        let ranking = self.rank_stage(&above, &cands, &scores);
        self.choice_stage(&mut plan, &ranking, frame, model, &above, q_now);
        lap.stage("rank+ik");
        plan.points = scene.ws_points;
        plan.pt_s = t0.elapsed().as_secs_f64();
        plan.stages = lap.stages;
        Ok(plan)
    }
}

/// Stage times of one plan, in order.
struct Lap {
    last: Instant,
    stages: Vec<(String, f64)>,
}

impl Default for Lap {
    fn default() -> Self {
        Lap {
            last: Instant::now(),
            stages: vec![],
        }
    }
}

impl Lap {
    fn stage(&mut self, name: &str) {
        self.stages
            .push((name.to_string(), self.last.elapsed().as_secs_f64()));
        self.last = Instant::now();
    }
}

/// The view stage's output: the whole view, and its points with proper normals in the grown
/// workspace with the robot's own hand dropped.
struct View {
    all: ViewPoints,
    points: Vec<Pt3>,
    normals: Vec<Vec3>,
    inside: Vec<bool>,
}

/// The table stage's output: the table height, the points above it (obstacles), and of those
/// the ones inside the workspace (where grasps are sampled).
struct Scene {
    table_z: Option<f32>,
    above_points: Vec<Pt3>,
    above_normals: Vec<Vec3>,
    ws_points: Vec<Pt3>,
    ws_normals: Vec<Vec3>,
}

/// The rank stage's output: each candidate centred between the fingers with its opening, its
/// score and clearance, and the order to try them in.
struct Ranking {
    centred: Vec<(Iso3, f32)>,
    scores: Vec<f32>,
    clearance: Vec<f32>,
    order: Vec<usize>,
}

impl<S: Scorer> SingleViewPlanner<S> {
    /// The view stage: the frame's points, the workspace selection, the hand filtered out.
    fn view_stage(&self, frame: &DepthFrame, model: &RobotModel, q_now: &[f32]) -> View {
        let cfg = &self.config;
        let all = view_points(frame);
        let (points, normals, inside) = select(&all, cfg);
        // The capture's own joint reading places the hand the camera sees.
        let q_cap: &[f32] = if frame.joints.len() == q_now.len() && !frame.joints.is_empty() {
            &frame.joints
        } else {
            q_now
        };
        let (points, normals, inside) = match model.tcp_pose(q_cap) {
            Ok(tcp) => self_filter(
                points,
                normals,
                inside,
                model,
                &self.gripper,
                &tcp,
                cfg.self_filter_margin,
            ),
            Err(_) => (points, normals, inside),
        };
        View {
            all,
            points,
            normals,
            inside,
        }
    }

    /// The table stage: RANSAC's table plane, the points above it, those in the workspace.
    fn table_stage(&mut self, view: &View) -> Scene {
        let cfg = &self.config;
        let table = fit_plane(&view.points, &table_fit(cfg), &mut self.rng);
        let is_above = |p: &Pt3| table.is_none_or(|t| t.distance(p) > cfg.ransac_threshold);
        let mut scene = Scene {
            table_z: table.map(|t| t.offset / t.normal.z),
            above_points: vec![],
            above_normals: vec![],
            ws_points: vec![],
            ws_normals: vec![],
        };
        for ((p, n), i) in view.points.iter().zip(&view.normals).zip(&view.inside) {
            if is_above(p) {
                scene.above_points.push(*p);
                scene.above_normals.push(*n);
                if *i {
                    scene.ws_points.push(*p);
                    scene.ws_normals.push(*n);
                }
            }
        }
        scene
    }

    /// The candidate stage: GPD-style hands on the workspace points, not pointing up, at most
    /// `max_candidates` of them.
    fn candidate_stage(&mut self, full: &Cloud, scene: &Scene) -> Result<Vec<Candidate>> {
        let cfg = &self.config;
        let sampler = CandidateSampler::new(full, self.gripper, cfg.candidates, scene.table_z)?;
        let (mut cands, _) = sampler.sample(
            &scene.ws_points,
            &scene.ws_normals,
            cfg.samples,
            &mut self.rng,
        );
        cands.retain(|c| (c.pose.rotation * Vec3::x()).z <= cfg.max_approach_z);
        if cands.len() > cfg.max_candidates {
            self.rng.shuffle(&mut cands);
            cands.truncate(cfg.max_candidates);
        }
        Ok(cands)
    }

    /// The rank stage: centre each candidate, measure its clearance, order by score plus the
    /// downward-approach and clearance terms.
    fn rank_stage(&self, above: &Cloud, cands: &[Candidate], scores: &[f32]) -> Ranking {
        let cfg = &self.config;
        let ranks_clearance = cfg.clearance_weight != 0.0 && cfg.clearance_cap > 0.0;
        let measured = par::map(cands, par::cores(), 8, |c| {
            let (pose, width) = self.centre(above, &c.pose);
            let clear = if ranks_clearance {
                self.finger_clearance(above, &pose, width)
            } else {
                0.0
            };
            ((pose, width), clear)
        });
        let (centred, clearance): (Vec<(Iso3, f32)>, Vec<f32>) = measured.into_iter().unzip();
        let ranks_lever = cfg.lever_weight != 0.0 && cfg.lever_cap > 0.0 && cfg.object_gap > 0.0;
        let objects = ranks_lever.then(|| Objects::group(above, cfg.object_gap));
        let key: Vec<f32> = cands
            .iter()
            .zip(scores)
            .zip(&clearance)
            .zip(&centred)
            .map(|(((c, s), clear), (pose, width))| {
                let mut key = s - cfg.top_down_weight * (c.pose.rotation * Vec3::x()).z;
                if ranks_clearance {
                    key += cfg.clearance_weight * (clear / cfg.clearance_cap);
                }
                if let Some(objects) = &objects {
                    let region = self.gripper.closing_region(*width);
                    let lever = objects.lever(above, pose, &region);
                    key -= cfg.lever_weight * (lever / cfg.lever_cap).min(1.0);
                }
                key
            })
            .collect();
        let mut order: Vec<usize> = (0..cands.len()).collect();
        order.sort_by(|&a, &b| key[b].total_cmp(&key[a]));
        Ranking {
            centred,
            scores: scores.to_vec(),
            clearance,
            order,
        }
    }

    /// The choice stage: down the ranking, the first grasp unlike a failed one, not across a
    /// gap, not into unseen space, and feasible for the arm is chosen; every grasp is recorded
    /// with why it was not.
    fn choice_stage(
        &self,
        plan: &mut Plan,
        ranking: &Ranking,
        frame: &DepthFrame,
        model: &RobotModel,
        above: &Cloud,
        q_now: &[f32],
    ) {
        let table_z = plan.table_z;
        for (rank, &i) in ranking.order.iter().enumerate() {
            let (pose, width) = ranking.centred[i];
            let mut ranked = RankedGrasp {
                rank,
                pose_rows: iso_to_rows(&pose),
                pose,
                width,
                score: ranking.scores[i],
                clearance: ranking.clearance[i],
                feasible: false,
                reason: Some("not checked: a better-ranked grasp was chosen".into()),
            };
            if plan.chosen.is_none() {
                match self.check(frame, model, above, &pose, width, q_now, table_z) {
                    Ok(()) => {
                        ranked.feasible = true;
                        ranked.reason = None;
                        plan.chosen = Some(rank);
                    }
                    Err(why) => ranked.reason = Some(why),
                }
            }
            plan.ranked.push(ranked);
        }
    }

    /// Why the grasp at `pose` may not be chosen, in the order checked; `Ok` if it may.
    #[allow(clippy::too_many_arguments)]
    fn check(
        &self,
        frame: &DepthFrame,
        model: &RobotModel,
        above: &Cloud,
        pose: &Iso3,
        width: f32,
        q_now: &[f32],
        table_z: Option<f32>,
    ) -> std::result::Result<(), String> {
        if let Some(d) = self.like_failed(pose) {
            return Err(format!(
                "a grasp like it failed on this scene ({:.0} mm away)",
                d * 1e3
            ));
        }
        let dip = self.valley(above, pose, width);
        if dip > self.config.max_valley {
            return Err(format!(
                "the fingers would close on two objects: the surface between them dips {:.0} mm",
                dip * 1e3
            ));
        }
        if let Some(f) = self.unseen_finger(frame, pose, width, table_z) {
            return Err(format!(
                "a finger would go where the view has not seen ({:.0} % of its volume)",
                f * 100.0
            ));
        }
        self.feasible(model, above, pose, width, q_now, table_z)
    }
}

#[cfg(test)]
#[path = "single_view_tests.rs"]
mod tests;
