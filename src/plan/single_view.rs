//! The paper's single-view pipeline (Figure 12): depth frame → organised cloud with normals →
//! depth crop → workspace crop → RANSAC table removal → candidates above the table → scores →
//! ranked → the best grasp that is kinematically feasible with a collision-free approach.

use crate::camera::deproject::deproject;
use crate::camera::DepthFrame;
use crate::error::Result;
use crate::grasp::candidates::hand_collides;
use crate::grasp::{Candidate, CandidateConfig, CandidateSampler, Cloud, GripperGeometry};
use crate::math::{iso_to_rows, Iso3, Pt3, Vec3};
use crate::plan::{GraspPlanner, Plan, RankedGrasp};
use crate::rng::Rng;
use crate::robot::{IkOptions, RobotModel};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// Settings of the single-view planner (the paper's preprocessing as defaults).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlannerConfig {
    /// Depth range kept (m): the paper's 0–0.6.
    pub depth_range: [f32; 2],
    /// Workspace box in the world frame (min, max corners, m).
    pub workspace: [[f32; 3]; 2],
    /// RANSAC iterations for the table plane.
    pub ransac_iterations: usize,
    /// RANSAC inlier distance (m); points closer than this to the plane are the table.
    pub ransac_threshold: f32,
    /// Surface points sampled for candidates (uniform over the points above the table).
    pub samples: usize,
    /// Most candidates scored (a random subset beyond that).
    pub max_candidates: usize,
    /// Candidate sampler settings.
    pub candidates: CandidateConfig,
    /// Pre-grasp distance for the feasibility check (m).
    pub pregrasp: f32,
    /// Reject approaches pointing upward more than this (z component of the approach axis).
    pub max_approach_z: f32,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            depth_range: [0.0, 0.6],
            workspace: [[0.3, -0.2, -0.02], [0.7, 0.2, 0.3]],
            ransac_iterations: 200,
            ransac_threshold: 0.004,
            samples: 150,
            max_candidates: 256,
            candidates: CandidateConfig::default(),
            pregrasp: 0.10,
            max_approach_z: 0.2,
            seed: 0,
        }
    }
}

/// Scores candidates; higher is better.
pub trait Scorer {
    /// Name for tables.
    fn name(&self) -> String;
    /// One score per candidate, computed from the single-view cloud only.
    fn score(
        &mut self,
        cloud: &Cloud,
        candidates: &[Candidate],
        gripper: &GripperGeometry,
        rng: &mut Rng,
    ) -> Result<Vec<f32>>;
}

/// The no-learning baseline: the force-closure μ of the single view's own contacts
/// (score = 1 − μ/3; no closure = 0).
#[derive(Default)]
pub struct GeometricScorer {
    /// Contact and μ-ladder settings.
    pub labeller: crate::grasp::Labeller,
}

impl Scorer for GeometricScorer {
    fn name(&self) -> String {
        "geometric".into()
    }
    fn score(
        &mut self,
        cloud: &Cloud,
        candidates: &[Candidate],
        _g: &GripperGeometry,
        _rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        Ok(candidates
            .iter()
            .map(|c| {
                self.labeller
                    .evaluate(cloud, &c.pose)
                    .score
                    .map_or(0.0, |mu| 1.0 - mu / 3.0)
            })
            .collect())
    }
}

/// The single-view planner around a scorer.
pub struct SingleViewPlanner<S: Scorer> {
    /// Settings.
    pub config: PlannerConfig,
    /// The gripper.
    pub gripper: GripperGeometry,
    /// The scorer (a classifier or the geometric baseline).
    pub scorer: S,
    rng: Rng,
}

impl<S: Scorer> SingleViewPlanner<S> {
    /// A planner with a scorer.
    pub fn new(config: PlannerConfig, gripper: GripperGeometry, scorer: S) -> Self {
        let rng = Rng::new(config.seed);
        SingleViewPlanner {
            config,
            gripper,
            scorer,
            rng,
        }
    }
}

/// Points (world) and normals of a frame within the depth range and workspace box; normals from
/// the organised neighbours, facing the camera.
pub fn preprocess(frame: &DepthFrame, cfg: &PlannerConfig) -> (Vec<Pt3>, Vec<Vec3>) {
    let org = deproject(frame);
    let (w, h) = (org.width as i64, org.height as i64);
    let get = |u: i64, v: i64| -> Option<Pt3> {
        if u < 0 || v < 0 || u >= w || v >= h {
            return None;
        }
        org.get(u as u32, v as u32)
    };
    let t = frame.t_world_cam;
    let (lo, hi) = (Pt3::from(cfg.workspace[0]), Pt3::from(cfg.workspace[1]));
    let (mut pts, mut nrm) = (vec![], vec![]);
    for v in 0..h {
        for u in 0..w {
            let Some(p) = get(u, v) else { continue };
            if p.z < cfg.depth_range[0] || p.z > cfg.depth_range[1] {
                continue;
            }
            let pw = t * p;
            if pw.x < lo.x
                || pw.y < lo.y
                || pw.z < lo.z
                || pw.x > hi.x
                || pw.y > hi.y
                || pw.z > hi.z
            {
                continue;
            }
            let (Some(a), Some(b), Some(c), Some(d)) =
                (get(u + 1, v), get(u - 1, v), get(u, v + 1), get(u, v - 1))
            else {
                continue;
            };
            if [a, b, c, d].iter().any(|q| (q.z - p.z).abs() > 0.01) {
                continue;
            }
            let Some(mut n) = (a - b).cross(&(c - d)).try_normalize(1e-12) else {
                continue;
            };
            if n.dot(&p.coords) > 0.0 {
                n = -n;
            }
            pts.push(pw);
            nrm.push(t.rotation * n);
        }
    }
    (pts, nrm)
}

/// RANSAC plane among points whose normals are near vertical: returns (unit normal pointing up, d)
/// with n·p + d = 0, and the inlier count.
pub fn ransac_table(
    points: &[Pt3],
    iterations: usize,
    threshold: f32,
    rng: &mut Rng,
) -> Option<(Vec3, f32, usize)> {
    if points.len() < 3 {
        return None;
    }
    let mut best: Option<(Vec3, f32, usize)> = None;
    // Score on a subsample for speed; refit count on all points at the end.
    let sub: Vec<&Pt3> = if points.len() > 4000 {
        (0..4000)
            .map(|_| &points[rng.below(points.len())])
            .collect()
    } else {
        points.iter().collect()
    };
    for _ in 0..iterations {
        let (a, b, c) = (
            sub[rng.below(sub.len())],
            sub[rng.below(sub.len())],
            sub[rng.below(sub.len())],
        );
        let Some(mut n) = (b - a).cross(&(c - a)).try_normalize(1e-12) else {
            continue;
        };
        if n.z < 0.0 {
            n = -n;
        }
        if n.z < 0.9 {
            continue;
        }
        let d = -n.dot(&a.coords);
        let count = sub
            .iter()
            .filter(|p| (n.dot(&p.coords) + d).abs() < threshold)
            .count();
        if best.is_none_or(|(_, _, c)| count > c) {
            best = Some((n, d, count));
        }
    }
    best.map(|(n, d, _)| {
        (
            n,
            d,
            points
                .iter()
                .filter(|p| (n.dot(&p.coords) + d).abs() < threshold)
                .count(),
        )
    })
}

impl<S: Scorer> GraspPlanner for SingleViewPlanner<S> {
    fn name(&self) -> String {
        self.scorer.name()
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
        let (pts, nrm) = preprocess(frame, &cfg);
        lap("cloud", &mut stages);
        let table = ransac_table(
            &pts,
            cfg.ransac_iterations,
            cfg.ransac_threshold,
            &mut self.rng,
        );
        let (above_p, above_n): (Vec<Pt3>, Vec<Vec3>) = match table {
            Some((n, d, _)) => pts
                .iter()
                .zip(&nrm)
                .filter(|(p, _)| n.dot(&p.coords) + d > cfg.ransac_threshold)
                .map(|(p, n)| (*p, *n))
                .unzip(),
            None => (pts.clone(), nrm.clone()),
        };
        let table_z = table.map(|(n, d, _)| -d / n.z);
        lap("table", &mut stages);
        let mut plan = Plan::default();
        if above_p.is_empty() || pts.is_empty() {
            plan.pt_s = t0.elapsed().as_secs_f64();
            plan.stages = stages;
            return Ok(plan);
        }
        let full = Cloud::new(&pts, &nrm)?;
        let sampler = CandidateSampler::new(&full, self.gripper, cfg.candidates, table_z)?;
        let (mut cands, _) = sampler.sample(&above_p, &above_n, cfg.samples, &mut self.rng);
        cands.retain(|c| (c.pose.rotation * Vec3::x()).z <= cfg.max_approach_z);
        if cands.len() > cfg.max_candidates {
            self.rng.shuffle(&mut cands);
            cands.truncate(cfg.max_candidates);
        }
        lap("candidates", &mut stages);
        let scores = self
            .scorer
            .score(&full, &cands, &self.gripper, &mut self.rng)?;
        lap("score", &mut stages);
        let mut order: Vec<usize> = (0..cands.len()).collect();
        order.sort_by(|&a, &b| scores[b].total_cmp(&scores[a]));
        let ik = IkOptions {
            restarts: 4,
            ..IkOptions::default()
        };
        for (rank, &i) in order.iter().enumerate() {
            let c = &cands[i];
            let width =
                crate::grasp::close_fingers(&full, &c.pose, &self.gripper, &Default::default())
                    .map_or(self.gripper.max_opening, |f| f.width);
            let mut ranked = RankedGrasp {
                pose_rows: iso_to_rows(&c.pose),
                pose: c.pose,
                width,
                score: scores[i],
                feasible: false,
            };
            if plan.chosen.is_none() {
                ranked.feasible = self.feasible(model, &full, &c.pose, q_now, table_z, &ik);
                if ranked.feasible {
                    plan.chosen = Some(rank);
                }
            }
            plan.ranked.push(ranked);
        }
        lap("rank+ik", &mut stages);
        plan.pt_s = t0.elapsed().as_secs_f64();
        plan.stages = stages;
        Ok(plan)
    }
}

impl<S: Scorer> SingleViewPlanner<S> {
    /// IK within limits for the pre-grasp and the grasp, and a hand that clears the cloud along
    /// the straight approach.
    fn feasible(
        &self,
        model: &RobotModel,
        cloud: &Cloud,
        pose: &Iso3,
        q_now: &[f32],
        table_z: Option<f32>,
        ik: &IkOptions,
    ) -> bool {
        let pre = self.gripper.retreat(pose, self.config.pregrasp);
        for k in 1..=4 {
            let p = self
                .gripper
                .retreat(pose, self.config.pregrasp * (1.0 - k as f32 / 4.0));
            if hand_collides(
                cloud,
                &p,
                &self.gripper,
                table_z,
                self.config.candidates.table_clearance,
            ) {
                return false;
            }
        }
        let Ok(q_pre) = model.ik(&pre, q_now, ik) else {
            return false;
        };
        model.ik(pose, &q_pre, ik).is_ok()
    }
}
