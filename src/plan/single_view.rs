//! The paper's single-view pipeline (Figure 12): depth frame → organised cloud with normals →
//! depth crop → workspace crop → RANSAC table removal → candidates above the table → scores →
//! ranked → the best grasp that is kinematically feasible with a collision-free approach.

use super::config::PlannerConfig;
use super::scorer::*;
use super::view::*;
use crate::camera::DepthFrame;
use crate::error::Result;
use crate::grasp::views::view_points;
use crate::grasp::{CandidateSampler, Cloud};
use crate::math::{iso_to_rows, Iso3, Pt3, Vec3};
use crate::plan::{GraspPlanner, Plan, RankedGrasp};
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
        let mut stages = vec![];
        let mut lap = {
            let mut last = Instant::now();
            move |name: &str, stages: &mut Vec<(String, f64)>| {
                stages.push((name.to_string(), last.elapsed().as_secs_f64()));
                last = Instant::now();
            }
        };
        let cfg = self.config.clone();
        let view = view_points(frame, true);
        let (pts, nrm, inside) = select(&view, &cfg);
        // The capture's own joint reading places the hand the camera sees.
        let q_cap: &[f32] = if frame.joints.len() == q_now.len() && !frame.joints.is_empty() {
            &frame.joints
        } else {
            q_now
        };
        let (pts, nrm, inside) = match model.tcp_pose(q_cap) {
            Ok(tcp) => self_filter(
                pts,
                nrm,
                inside,
                model,
                &self.gripper,
                &tcp,
                cfg.self_filter_margin,
            ),
            Err(_) => (pts, nrm, inside),
        };
        lap("cloud", &mut stages);
        let table = ransac_table(
            &pts,
            cfg.ransac_iterations,
            cfg.ransac_threshold,
            &mut self.rng,
        );
        let is_above =
            |p: &Pt3| table.is_none_or(|(n, d, _)| n.dot(&p.coords) + d > cfg.ransac_threshold);
        // Above the table: all of them are obstacles; those inside the workspace are where
        // grasps are sampled.
        let (mut above_p, mut above_n, mut ws_p, mut ws_n) = (vec![], vec![], vec![], vec![]);
        for ((p, n), i) in pts.iter().zip(&nrm).zip(&inside) {
            if is_above(p) {
                above_p.push(*p);
                above_n.push(*n);
                if *i {
                    ws_p.push(*p);
                    ws_n.push(*n);
                }
            }
        }
        let table_z = table.map(|(n, d, _)| -d / n.z);
        lap("table", &mut stages);
        let mut plan = Plan {
            table_z,
            ..Plan::default()
        };
        if ws_p.is_empty() || pts.is_empty() {
            plan.pt_s = t0.elapsed().as_secs_f64();
            plan.stages = stages;
            return Ok(plan);
        }
        let full = Cloud::new(&pts, &nrm)?;
        let above = Cloud::new(&above_p, &above_n)?;
        let sampler = CandidateSampler::new(&full, self.gripper, cfg.candidates, table_z)?;
        let (mut cands, _) = sampler.sample(&ws_p, &ws_n, cfg.samples, &mut self.rng);
        cands.retain(|c| (c.pose.rotation * Vec3::x()).z <= cfg.max_approach_z);
        if cands.len() > cfg.max_candidates {
            self.rng.shuffle(&mut cands);
            cands.truncate(cfg.max_candidates);
        }
        lap("candidates", &mut stages);
        let scores = self
            .scorer
            .score(&full, &view, &cands, &self.gripper, &mut self.rng)?;
        lap("score", &mut stages);
        let centred: Vec<(Iso3, f32)> =
            cands.iter().map(|c| self.centre(&above, &c.pose)).collect();
        let ranks_clearance = cfg.clearance_weight != 0.0 && cfg.clearance_cap > 0.0;
        let clearance: Vec<f32> = centred
            .iter()
            .map(|(pose, width)| {
                if ranks_clearance {
                    self.finger_clearance(&above, pose, *width)
                } else {
                    0.0
                }
            })
            .collect();
        let key: Vec<f32> = cands
            .iter()
            .zip(&scores)
            .zip(&clearance)
            .map(|((c, s), clear)| {
                let down = s - cfg.top_down_weight * (c.pose.rotation * Vec3::x()).z;
                if ranks_clearance {
                    down + cfg.clearance_weight * (clear / cfg.clearance_cap)
                } else {
                    down
                }
            })
            .collect();
        let mut order: Vec<usize> = (0..cands.len()).collect();
        order.sort_by(|&a, &b| key[b].total_cmp(&key[a]));
        for (rank, &i) in order.iter().enumerate() {
            let (pose, width) = centred[i];
            let mut ranked = RankedGrasp {
                rank,
                pose_rows: iso_to_rows(&pose),
                pose,
                width,
                score: scores[i],
                clearance: clearance[i],
                feasible: false,
                reason: Some("not checked: a better-ranked grasp was chosen".into()),
            };
            if plan.chosen.is_none() {
                let check = if let Some(d) = self.like_failed(&pose) {
                    Err(format!(
                        "a grasp like it failed on this scene ({:.0} mm away)",
                        d * 1e3
                    ))
                } else if let Some(dip) =
                    Some(self.valley(&above, &pose, width)).filter(|d| *d > cfg.max_valley)
                {
                    Err(format!(
                        "the fingers would close on two objects: the surface between them dips \
                         {:.0} mm",
                        dip * 1e3
                    ))
                } else if let Some(f) = self.unseen_finger(frame, &pose, width, table_z) {
                    Err(format!(
                        "a finger would go where the view has not seen ({:.0} % of its volume)",
                        f * 100.0
                    ))
                } else {
                    self.feasible(model, &above, &pose, width, q_now, table_z)
                };
                match check {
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
        lap("rank+ik", &mut stages);
        plan.points = ws_p;
        plan.pt_s = t0.elapsed().as_secs_f64();
        plan.stages = stages;
        Ok(plan)
    }
}

#[cfg(test)]
#[path = "single_view_tests.rs"]
mod tests;
