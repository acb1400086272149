//! The paper's single-view pipeline (Figure 12): depth frame → organised cloud with normals →
//! depth crop → workspace crop → RANSAC table removal → candidates above the table → scores →
//! ranked → the best grasp that is kinematically feasible with a collision-free approach.

use crate::camera::deproject::deproject;
use crate::camera::DepthFrame;
use crate::error::Result;
use crate::grasp::gripper::GraspBox;
use crate::grasp::{Candidate, CandidateConfig, CandidateSampler, Cloud, GripperGeometry};
use crate::math::{iso_to_rows, line_poses, Iso3, Pt3, Vec3};
use crate::plan::arm_clearance::ArmShapes;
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
    /// Workspace box in the world frame (min, max corners, m): grasps are sampled on the points
    /// inside it.
    pub workspace: [[f32; 3]; 2],
    /// Points up to this far (m) outside the workspace box in x and y are still obstacles to
    /// the hand and arm, and part of the crops (an object across the box's edge is whole to
    /// the collision checks).
    pub obstacle_margin: f32,
    /// RANSAC iterations for the table plane.
    pub ransac_iterations: usize,
    /// RANSAC inlier distance (m); points closer than this to the plane are the table.
    pub ransac_threshold: f32,
    /// Surface points sampled for candidates (uniform over the points above the table).
    pub samples: usize,
    /// Most candidates scored (a random subset beyond that).
    pub max_candidates: usize,
    /// Candidate sampler settings (the labeller's, with an odd count of hand rotations).
    pub candidates: CandidateConfig,
    /// Pre-grasp distance for the feasibility check (m).
    pub pregrasp: f32,
    /// Reject approaches pointing upward more than this (z component of the approach axis).
    pub max_approach_z: f32,
    /// Extra opening beyond the width measured between the fingers (m); the collision check
    /// uses this opening, so it must match the executor's `open_margin`.
    pub open_margin: f32,
    /// Clearance (m) the whole hand (fingers, palm, camera, flange) keeps from the view's points
    /// at the grasp and along the approach from the pre-grasp pose.
    pub hand_margin: f32,
    /// Points inside the hand boxes (inflated by `hand_margin`) or an arm link's primitive
    /// (grown by `arm_margin`) that make a collision.
    pub collision_points: usize,
    /// Clearance (m) the arm's links above the hand (upper arm, forearm, wrist) keep from the
    /// view's points along the executor's path to the grasp.
    pub arm_margin: f32,
    /// How far (m) the fingertips may reach past the deepest view point between the fingers:
    /// below that the view has seen nothing, and in clutter it is often another object, hidden
    /// under the one grasped.
    pub finger_reach: f32,
    /// Largest dip (m) of the surface seen between the fingers, across the closing axis, below
    /// its higher parts on both sides ([`SingleViewPlanner::valley`]): a deeper one is a gap
    /// between two objects, and the fingers would close on both.
    pub max_valley: f32,
    /// Largest fraction of a finger's volume at the grasp (above the table) that the view has
    /// not seen ([`unseen_fraction`]): in clutter, what is hidden there is often another object.
    pub max_unseen: f32,
    /// A grasp whose centre lies within this distance (m) of one that failed on the same scene,
    /// with its closing axis within `failed_angle`, is not chosen again; 0 turns it off.
    pub failed_radius: f32,
    /// Angle (degrees) between closing axes within which a grasp near a failed one is alike.
    pub failed_angle: f32,
    /// Lift height checked for reachability (m); matches the executor's `lift`.
    pub lift: f32,
    /// Height of the waypoint above the grasp the hand descends from to the pre-grasp pose (m);
    /// matches the executor's `approach_height`.
    pub approach_height: f32,
    /// Re-ranking weight of the fingers' clearance: rank by score + weight · clearance /
    /// `clearance_cap` ([`SingleViewPlanner::finger_clearance`], at most the cap).
    pub clearance_weight: f32,
    /// Clearance (m) of the fingers from the view's points beyond which more does not rank a
    /// grasp higher.
    pub clearance_cap: f32,
    /// Re-ranking weight of a downward approach: rank by score + weight · (−approach z).
    pub top_down_weight: f32,
    /// Points within this margin (m) of the robot's own hand at the capture pose are dropped
    /// (the wrist camera sees its own fingers).
    pub self_filter_margin: f32,
    /// Seed of the sampling.
    pub seed: u64,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        PlannerConfig {
            depth_range: [0.0, 0.6],
            workspace: [[0.3, -0.2, -0.02], [0.7, 0.2, 0.3]],
            obstacle_margin: 0.15,
            ransac_iterations: 200,
            ransac_threshold: 0.004,
            samples: 150,
            max_candidates: 256,
            // An odd count of hand rotations includes φ = 0, the approach straight along the
            // surface normal: on a flat object's top face, that is the vertical grasp with both
            // fingertips at the same height. With the sampler's 8 (±11.25° at best), one finger
            // of every grasp on the 16 mm wafer reached only its top 2 mm (3 of 12 lifted,
            // 11 of 12 with 9).
            candidates: CandidateConfig {
                rotations: 9,
                ..CandidateConfig::default()
            },
            pregrasp: 0.10,
            max_approach_z: 0.2,
            open_margin: 0.016,
            hand_margin: 0.003,
            approach_height: 0.15,
            collision_points: 2,
            arm_margin: 0.01,
            lift: 0.10,
            // 15 mm in session 4; 25 mm lets fewer grasps high on round objects slip out:
            // clutter SR 84.0 → 85.4 % over seeds 1–4 (456 / 543 → 456 / 534).
            finger_reach: 0.025,
            // The U of the USB cable dips 9–11 mm; gaps between two objects that the fingers
            // closed on dipped 14–42 mm (40 clutter rounds).
            max_valley: 0.015,
            // Off. Over 40 clutter rounds, 9 of the 28 chosen grasps with a finger more than
            // 20 % unseen collided on the way in (6 of the 204 with none unseen did), but
            // refusing those above 25 % lowered clutter SR on seeds 1 and 2 (reach 15 mm) from
            // 85.4 % to 82.0 %: the grasps chosen instead failed as often.
            max_unseen: 1.0,
            failed_radius: 0.02,
            failed_angle: 30.0,
            top_down_weight: 0.3,
            // Over 80 clutter rounds (seeds 1–4), grasps chosen with a finger within 3 mm
            // of the view's points succeeded 39 % of the time, 87–95 % from 7 mm. Ranking
            // by it: SR 86.1 → 89.1 % on seeds 1–4 (tuned there), 83.4 → 87.4 % on the
            // held-out seeds 5–8.
            clearance_weight: 0.3,
            clearance_cap: 0.008,
            self_filter_margin: 0.01,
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
    failed: Vec<Iso3>,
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
            failed: vec![],
        }
    }
}

/// Points (world) and normals of a frame within the depth range and workspace box; normals from
/// the organised neighbours, facing the camera.
pub fn preprocess(frame: &DepthFrame, cfg: &PlannerConfig) -> (Vec<Pt3>, Vec<Vec3>) {
    let (pts, nrm, inside) = preprocess_wide(frame, cfg);
    pts.into_iter()
        .zip(nrm)
        .zip(inside)
        .filter(|(_, i)| *i)
        .map(|(pn, _)| pn)
        .unzip()
}

/// [`preprocess`] over the workspace box grown by `obstacle_margin` in x and y, with a flag per
/// point: inside the workspace box itself.
pub fn preprocess_wide(
    frame: &DepthFrame,
    cfg: &PlannerConfig,
) -> (Vec<Pt3>, Vec<Vec3>, Vec<bool>) {
    let org = deproject(frame);
    let (w, h) = (org.width as i64, org.height as i64);
    let get = |u: i64, v: i64| -> Option<Pt3> {
        if u < 0 || v < 0 || u >= w || v >= h {
            return None;
        }
        org.get(u as u32, v as u32)
    };
    let t = frame.t_world_cam;
    let (ws_lo, ws_hi) = (Pt3::from(cfg.workspace[0]), Pt3::from(cfg.workspace[1]));
    let grow = Vec3::new(cfg.obstacle_margin, cfg.obstacle_margin, 0.0);
    let (lo, hi) = (ws_lo - grow, ws_hi + grow);
    let (mut pts, mut nrm, mut inside) = (vec![], vec![], vec![]);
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
            inside.push(pw.x >= ws_lo.x && pw.y >= ws_lo.y && pw.x <= ws_hi.x && pw.y <= ws_hi.y);
        }
    }
    (pts, nrm, inside)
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

/// The hand's collision boxes in the grasp frame at opening `opening`: the two fingers, the palm
/// (from [`GripperGeometry`]) and the rest of the hand and flange link (camera bracket and
/// housing, flange cylinder), taken from the robot model's collision primitives, grown by
/// `margin` except on the faces towards the object.
pub fn hand_boxes(
    model: &RobotModel,
    gripper: &GripperGeometry,
    opening: f32,
    margin: f32,
) -> Vec<GraspBox> {
    let [f0, f1] = gripper.fingers(opening);
    let mut boxes = vec![f0, f1, gripper.palm()];
    let t_tcp_hand = model.t_hand_tcp().inverse();
    let mut add = |t_tcp_link: Iso3, link: Option<&crate::robot::Link>| {
        for prim in link.map(|l| l.collisions.as_slice()).unwrap_or_default() {
            let h = match prim.shape {
                crate::robot::Shape::Box { half_extents } => half_extents,
                crate::robot::Shape::Cylinder {
                    radius,
                    half_length,
                } => Vec3::new(radius, radius, half_length),
                crate::robot::Shape::Sphere { radius } => Vec3::repeat(radius),
            };
            let t = t_tcp_link * prim.origin;
            let (mut lo, mut hi) = (Vec3::repeat(f32::INFINITY), Vec3::repeat(f32::NEG_INFINITY));
            for k in 0..8 {
                let c = Vec3::new(
                    if k & 1 == 0 { -h.x } else { h.x },
                    if k & 2 == 0 { -h.y } else { h.y },
                    if k & 4 == 0 { -h.z } else { h.z },
                );
                let p = t * Pt3::from(c);
                lo = lo.inf(&p.coords);
                hi = hi.sup(&p.coords);
            }
            boxes.push(GraspBox {
                min: lo.into(),
                max: hi.into(),
            });
        }
    };
    let hand = model.link(crate::robot::HAND_LINK);
    // The palm primitive is the gripper geometry's palm; the fingers are separate links.
    add(t_tcp_hand, hand);
    add(
        t_tcp_hand * model.t_link7_hand().inverse(),
        model.link(model.last_arm_link()),
    );
    // Every box grows by `margin`, except the faces towards the object: the fingers' inner
    // faces (their clearance is the opening margin) and the palm's front (the candidate sampler
    // puts it as deep as the view allows).
    for (i, b) in boxes.iter_mut().enumerate() {
        let (lo, hi) = (b.min, b.max);
        b.min -= Vec3::repeat(margin);
        b.max += Vec3::repeat(margin);
        match i {
            0 => b.max.y = hi.y,
            1 => b.min.y = lo.y,
            2 => b.max.x = hi.x,
            _ => {}
        }
    }
    boxes
}

/// Why the hand at `pose` collides with the view: a box holding at least `min_points` points
/// of `cloud`; `None` when clear.
fn hand_hit(
    cloud: &Cloud,
    pose: &Iso3,
    boxes: &[GraspBox],
    min_points: usize,
) -> Option<&'static str> {
    for (i, b) in boxes.iter().enumerate() {
        let mut n = 0;
        cloud.visit_box(pose, b, |_, _| n += 1);
        if n >= min_points.max(1) {
            return Some(match i {
                0 | 1 => "a finger hits the view's points",
                2 => "the palm hits the view's points",
                _ => "the wrist or camera hits the view's points",
            });
        }
    }
    None
}

/// The fraction of the box `b` (grasp frame, at `pose`) above `table_z` + 5 mm that the frame
/// has not seen: behind a surface it saw (by more than 5 mm), outside the image, or where it
/// has no return; the robot's own hand (returns nearer than 0.2 m) hides what is behind it.
/// Sampled on a 5 × 2 × 3 grid.
pub fn unseen_fraction(frame: &DepthFrame, pose: &Iso3, b: &GraspBox, table_z: Option<f32>) -> f32 {
    let k = &frame.intrinsics;
    let inv = frame.t_world_cam.inverse();
    let (mut n, mut unseen) = (0usize, 0usize);
    let steps = [5usize, 2, 3];
    for i in 0..steps[0] {
        for j in 0..steps[1] {
            for l in 0..steps[2] {
                let f = |s: usize, t: usize| (t as f32 + 0.5) / s as f32;
                let q = Pt3::new(
                    b.min.x + (b.max.x - b.min.x) * f(steps[0], i),
                    b.min.y + (b.max.y - b.min.y) * f(steps[1], j),
                    b.min.z + (b.max.z - b.min.z) * f(steps[2], l),
                );
                let w = pose * q;
                if table_z.is_some_and(|tz| w.z < tz + 0.005) {
                    continue;
                }
                n += 1;
                let c = inv * w;
                if c.z <= 0.0 {
                    unseen += 1;
                    continue;
                }
                let u = (k.fx * c.x / c.z + k.cx).round();
                let v = (k.fy * c.y / c.z + k.cy).round();
                if u < 0.0 || v < 0.0 || u >= k.width as f32 || v >= k.height as f32 {
                    unseen += 1;
                    continue;
                }
                let d = frame.depth[v as usize * k.width as usize + u as usize];
                if d <= 0.2 || d < c.z - 0.005 {
                    unseen += 1;
                }
            }
        }
    }
    if n == 0 {
        0.0
    } else {
        unseen as f32 / n as f32
    }
}

/// Drops points within `margin` of the robot's own hand (fingers at full opening, palm,
/// wrist) at the tcp pose `tcp`.
fn self_filter(
    pts: Vec<Pt3>,
    nrm: Vec<Vec3>,
    inside: Vec<bool>,
    model: &RobotModel,
    gripper: &GripperGeometry,
    tcp: &Iso3,
    margin: f32,
) -> (Vec<Pt3>, Vec<Vec3>, Vec<bool>) {
    let mut boxes = hand_boxes(model, gripper, gripper.max_opening, 0.0);
    boxes.push(gripper.closing_region(gripper.max_opening));
    for b in boxes.iter_mut() {
        b.min -= Vec3::repeat(margin);
        b.max += Vec3::repeat(margin);
    }
    let inv = tcp.inverse();
    let (mut out_p, mut out_n, mut out_i) = (vec![], vec![], vec![]);
    for ((p, n), i) in pts.into_iter().zip(nrm).zip(inside) {
        let q = inv * p;
        if !boxes.iter().any(|b| b.contains(&q)) {
            out_p.push(p);
            out_n.push(n);
            out_i.push(i);
        }
    }
    (out_p, out_n, out_i)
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
        let (pts, nrm, inside) = preprocess_wide(frame, &cfg);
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
            .score(&full, &cands, &self.gripper, &mut self.rng)?;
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

impl<S: Scorer> SingleViewPlanner<S> {
    /// Centres the grasp on the points between the fingers: shifts it along the closing axis to
    /// the middle of their extent (the fingers close symmetrically), and back along the approach
    /// so the fingertips reach at most `finger_reach` past the deepest of those points (what
    /// lies further down is unseen). Returns the pose and the extent as the width to open to
    /// (before the margin).
    pub fn centre(&self, above: &Cloud, pose: &Iso3) -> (Iso3, f32) {
        let region = self.gripper.closing_region(self.gripper.max_opening);
        let mut deep = f32::NEG_INFINITY;
        above.visit_box(pose, &region, |_, q| deep = deep.max(q.x));
        if deep == f32::NEG_INFINITY {
            return (*pose, self.gripper.max_opening);
        }
        let back = (region.max.x - deep - self.config.finger_reach).max(0.0);
        let pose = pose * Iso3::translation(-back, 0.0, 0.0);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        above.visit_box(&pose, &region, |_, q| {
            lo = lo.min(q.y);
            hi = hi.max(q.y);
        });
        let shifted = pose * Iso3::translation(0.0, 0.5 * (lo + hi), 0.0);
        (shifted, (hi - lo).max(0.002))
    }

    /// How far (m) the fingers at the grasp (planned opening) are from the view's points
    /// around them, up to `clearance_cap`: the distance to the nearest points outside each
    /// finger (the `collision_points`-th nearest, as the collision check counts), not those
    /// between the fingers.
    pub fn finger_clearance(&self, above: &Cloud, pose: &Iso3, width: f32) -> f32 {
        let cfg = &self.config;
        let cap = cfg.clearance_cap.max(0.0);
        let opening = (width + cfg.open_margin).min(self.gripper.max_opening);
        let k = cfg.collision_points.max(1);
        let mut dist: Vec<f32> = vec![];
        for (i, f) in self.gripper.fingers(opening).iter().enumerate() {
            let mut grown = GraspBox {
                min: f.min - Vec3::repeat(cap),
                max: f.max + Vec3::repeat(cap),
            };
            // The inner face looks at the object: what lies between the fingers is the grasp.
            if i == 0 {
                grown.max.y = f.max.y;
            } else {
                grown.min.y = f.min.y;
            }
            above.visit_box(pose, &grown, |_, q| {
                let d = (f.min - q).sup(&(q - f.max)).sup(&Vec3::zeros());
                dist.push(d.norm());
            });
        }
        if dist.len() < k {
            return cap;
        }
        dist.select_nth_unstable_by(k - 1, f32::total_cmp);
        dist[k - 1].min(cap)
    }

    /// The distance (m) to a grasp that failed on this scene and is like the one at `pose`:
    /// centre within `failed_radius`, closing axis within `failed_angle`.
    pub fn like_failed(&self, pose: &Iso3) -> Option<f32> {
        let cos = self.config.failed_angle.to_radians().cos();
        let y = pose.rotation * Vec3::y();
        self.failed
            .iter()
            .filter(|f| (f.rotation * Vec3::y()).dot(&y).abs() >= cos)
            .map(|f| (f.translation.vector - pose.translation.vector).norm())
            .filter(|d| *d <= self.config.failed_radius)
            .min_by(f32::total_cmp)
    }

    /// The larger unseen fraction of the two fingers at the grasp (planned opening), when it
    /// exceeds `max_unseen`.
    pub fn unseen_finger(
        &self,
        frame: &DepthFrame,
        pose: &Iso3,
        width: f32,
        table_z: Option<f32>,
    ) -> Option<f32> {
        if self.config.max_unseen >= 1.0 {
            return None; // off: no fraction exceeds 1
        }
        let opening = (width + self.config.open_margin).min(self.gripper.max_opening);
        let worst = self
            .gripper
            .fingers(opening)
            .iter()
            .map(|b| unseen_fraction(frame, pose, b, table_z))
            .fold(0.0, f32::max);
        (worst > self.config.max_unseen).then_some(worst)
    }

    /// How far (m) the surface seen between the fingers dips between two higher parts across
    /// the closing axis: 0 over one convex object, about the gap's depth where the fingers
    /// would close on two objects side by side (4 mm bins; a bin with no point counts as the
    /// closing region's bottom).
    pub fn valley(&self, above: &Cloud, pose: &Iso3, width: f32) -> f32 {
        let region = self.gripper.closing_region(width);
        let bin = 0.004f32;
        let n = ((width / bin).ceil() as usize).max(1);
        let mut top = vec![region.max.x; n];
        above.visit_box(pose, &region, |_, q| {
            let b = (((q.y - region.min.y) / bin).max(0.0) as usize).min(n - 1);
            top[b] = top[b].min(q.x);
        });
        // Height of each bin above the region's bottom, and the highest bin on either side.
        let h: Vec<f32> = top.iter().map(|t| region.max.x - t).collect();
        let (mut left, mut right) = (vec![0.0f32; n], vec![0.0f32; n]);
        for i in 1..n {
            left[i] = left[i - 1].max(h[i - 1]);
        }
        for i in (0..n - 1).rev() {
            right[i] = right[i + 1].max(h[i + 1]);
        }
        (0..n)
            .map(|i| (left[i].min(right[i]) - h[i]).max(0.0))
            .fold(0.0, f32::max)
    }

    /// Whether the grasp can be executed: the whole hand at the planned opening clears the view's
    /// points above the table and the table plane at the grasp and along the straight approach
    /// from the pre-grasp pose; IK within limits reaches the pre-grasp pose, every step of the
    /// straight approach and of the lift. `Err` says which check failed.
    pub fn feasible(
        &self,
        model: &RobotModel,
        above: &Cloud,
        pose: &Iso3,
        width: f32,
        q_now: &[f32],
        table_z: Option<f32>,
    ) -> std::result::Result<(), String> {
        let cfg = &self.config;
        let opening = (width + cfg.open_margin).min(self.gripper.max_opening);
        let boxes = hand_boxes(model, &self.gripper, opening, cfg.hand_margin);
        let bare = hand_boxes(model, &self.gripper, opening, 0.0);
        let hit = |p: &Iso3| {
            let t = table_z.and_then(|tz| {
                let low = bare
                    .iter()
                    .map(|b| crate::grasp::cloud::world_aabb(p, b).0.z)
                    .fold(f32::INFINITY, f32::min);
                (low < tz + cfg.candidates.table_clearance - 1e-6)
                    .then_some("the hand reaches below the table top")
            });
            t.or_else(|| hand_hit(above, p, &boxes, cfg.collision_points))
        };
        let steps = (cfg.pregrasp / 0.01).ceil().max(1.0) as usize;
        for k in 0..=steps {
            let back = cfg.pregrasp * k as f32 / steps as f32;
            if let Some(why) = hit(&self.gripper.retreat(pose, back)) {
                return Err(if k == 0 {
                    format!("{why} at the grasp")
                } else {
                    format!("{why} {:.0} mm before the grasp", back * 1e3)
                });
            }
        }
        let pre = self.gripper.retreat(pose, cfg.pregrasp);
        let wp = crate::trial::executor::waypoint(pose, &pre, cfg.approach_height);
        let down = wp.map_or(0, |w| {
            ((w.translation.vector.z - pre.translation.vector.z) / 0.01).ceil() as usize
        });
        let above_pre = |k: usize| {
            let mut p = pre;
            if let Some(w) = wp {
                p.translation.vector.z +=
                    (w.translation.vector.z - pre.translation.vector.z) * k as f32 / down as f32;
            }
            p
        };
        for k in 1..=down {
            if let Some(why) = hit(&above_pre(k)) {
                return Err(format!("{why} on the descent to the pre-grasp pose"));
            }
        }
        let global = IkOptions {
            restarts: 8,
            ..IkOptions::default()
        };
        let local = IkOptions {
            restarts: 0,
            ..IkOptions::default()
        };
        // The arm's links (not only the hand) keep clear of the view along the path the
        // executor takes: a straight line from where the hand is to the first waypoint (else a
        // joint-space move), down to the pre-grasp pose, and the approach.
        let arm = ArmShapes::new(model);
        let arm_clear = |q: &[f32], stage: &str| match arm.hit(
            model,
            q,
            above,
            cfg.arm_margin,
            cfg.collision_points,
        ) {
            Some(link) => Err(format!("the arm ({link}) hits the view's points {stage}")),
            None => Ok(()),
        };
        let first = above_pre(down);
        let mut q = match straight_line(model, q_now, &first, &local) {
            Some(path) => {
                for q in &path {
                    arm_clear(q, "on the way to the approach waypoint")?;
                }
                path.last().cloned().unwrap_or_else(|| q_now.to_vec())
            }
            None => {
                let goal = model
                    .ik(&first, q_now, &global)
                    .map_err(|_| {
                        "pre-grasp pose (or the waypoint above it) unreachable".to_string()
                    })?
                    .to_vec();
                let n = 20;
                for k in 1..=n {
                    let s = k as f32 / n as f32;
                    let qk: Vec<f32> = q_now
                        .iter()
                        .zip(&goal)
                        .map(|(a, b)| a + (b - a) * s)
                        .collect();
                    arm_clear(&qk, "on the joint move to the approach waypoint")?;
                }
                goal
            }
        };
        for k in (0..down).rev() {
            q = model
                .ik(&above_pre(k), &q, &local)
                .map_err(|_| "descent to the pre-grasp pose unreachable".to_string())?
                .to_vec();
            arm_clear(&q, "on the descent to the pre-grasp pose")?;
        }
        for k in 1..=steps {
            let back = cfg.pregrasp * (1.0 - k as f32 / steps as f32);
            q = model
                .ik(&self.gripper.retreat(pose, back), &q, &local)
                .map_err(|_| format!("approach unreachable {:.0} mm before the grasp", back * 1e3))?
                .to_vec();
            arm_clear(&q, &format!("{:.0} mm before the grasp", back * 1e3))?;
        }
        let lift_steps = (cfg.lift / 0.01).ceil() as usize;
        for k in 1..=lift_steps {
            let mut up = *pose;
            up.translation.vector.z += cfg.lift * k as f32 / lift_steps as f32;
            q = model
                .ik(&up, &q, &local)
                .map_err(|_| "lift unreachable".to_string())?
                .to_vec();
        }
        Ok(())
    }
}

/// The joint path of a straight tcp line from `q_start`'s pose to `goal` in 1 cm / 0.1 rad steps
/// (local IK from each step to the next, as the executor moves), or `None` where it breaks.
fn straight_line(
    model: &RobotModel,
    q_start: &[f32],
    goal: &Iso3,
    local: &IkOptions,
) -> Option<Vec<Vec<f32>>> {
    let start = model.tcp_pose(q_start).ok()?;
    let mut q = q_start.to_vec();
    let mut path = vec![];
    for (_, pose) in line_poses(&start, goal, 0.01, 0.1) {
        q = model.ik(&pose, &q, local).ok()?.to_vec();
        path.push(q.clone());
    }
    Some(path)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::math::frame_from_xy;

    fn planner() -> SingleViewPlanner<GeometricScorer> {
        SingleViewPlanner::new(
            PlannerConfig::default(),
            GripperGeometry::default(),
            GeometricScorer::default(),
        )
    }

    /// A square grid of points (1 mm apart, side `side`) at height `z` around (x, y), normals up.
    fn patch(x: f32, y: f32, z: f32, side: f32) -> (Vec<Pt3>, Vec<Vec3>) {
        let n = (side / 0.001).round() as i32;
        let mut pts = vec![];
        for i in 0..=n {
            for j in 0..=n {
                let (u, v) = (i as f32 * 0.001 - side / 2.0, j as f32 * 0.001 - side / 2.0);
                pts.push(Pt3::new(x + u, y + v, z));
            }
        }
        let nrm = vec![Vec3::z(); pts.len()];
        (pts, nrm)
    }

    #[test]
    fn fingertips_reach_at_most_finger_reach_past_the_deepest_seen_point() {
        let p = planner();
        let reach = p.config.finger_reach;
        // The top face of a block, 5 cm up; a top-down grasp whose fingertips go 4.5 cm lower.
        let (pts, nrm) = patch(0.5, 0.0, 0.05, 0.03);
        let cloud = Cloud::new(&pts, &nrm).unwrap();
        let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
        let deep = Iso3::from_parts(Vec3::new(0.5, 0.004, 0.03).into(), down);
        let (pose, width) = p.centre(&cloud, &deep);
        let tip = pose * Pt3::new(p.gripper.finger_length * 0.5, 0.0, 0.0);
        assert!(
            (tip.z - (0.05 - reach)).abs() < 1e-4,
            "fingertips at {}",
            tip.z
        );
        // Centred on the patch along the closing axis, opened to its width.
        assert!(pose.translation.vector.y.abs() < 1e-4);
        assert!((width - 0.03).abs() < 1e-4, "width {width}");
        // A grasp that already stops within reach keeps its depth.
        let shallow = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.07).into(), down);
        let (pose, _) = p.centre(&cloud, &shallow);
        assert!((pose.translation.vector.z - 0.07).abs() < 1e-6);
    }

    #[test]
    fn a_gap_between_two_objects_is_a_valley_and_one_top_is_not() {
        let p = planner();
        let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
        // Two block tops 4 cm up, 2 cm wide each, 2 cm apart along y (the closing axis).
        let (mut pts, mut nrm) = patch(0.5, -0.02, 0.04, 0.02);
        let (p2, n2) = patch(0.5, 0.02, 0.04, 0.02);
        pts.extend(p2);
        nrm.extend(n2);
        let two = Cloud::new(&pts, &nrm).unwrap();
        let straddle = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down);
        let (pose, width) = p.centre(&two, &straddle);
        assert!((width - 0.06).abs() < 1e-3, "width {width}");
        // Nothing is seen in the gap: it dips to the bottom of the closing region.
        let dip = p.valley(&two, &pose, width);
        assert!(dip > p.config.max_valley, "dip {dip}");
        // One block's top, and a ridge (a hump), do not dip.
        let (one, _) = patch(0.5, 0.0, 0.04, 0.03);
        let ridge: Vec<Pt3> = one
            .iter()
            .map(|q| Pt3::new(q.x, q.y, q.z + 0.01 - (q.y / 0.015).powi(2) * 0.01))
            .collect();
        for cloud_pts in [one, ridge] {
            let c = Cloud::new(&cloud_pts, &vec![Vec3::z(); cloud_pts.len()]).unwrap();
            let (pose, width) = p.centre(&c, &straddle);
            let dip = p.valley(&c, &pose, width);
            assert!(dip < 1e-6, "dip {dip}");
        }
    }

    #[test]
    fn finger_clearance_is_the_gap_to_a_neighbour_outside_a_finger() {
        let p = planner();
        let cap = p.config.clearance_cap;
        let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
        // A block's top, 3 cm across and 4 cm up; a top-down grasp closing along y.
        let (mut pts, mut nrm) = patch(0.5, 0.0, 0.04, 0.03);
        let alone = Cloud::new(&pts, &nrm).unwrap();
        let (pose, width) = p.centre(
            &alone,
            &Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down),
        );
        assert!((width - 0.03).abs() < 1e-3, "width {width}");
        // Nothing but the block itself, between the fingers: as clear as it counts.
        assert_eq!(p.finger_clearance(&alone, &pose, width), cap);
        // A neighbour's side 5 mm beyond the +y finger's outer face.
        let outer = (width + p.config.open_margin) / 2.0 + p.gripper.finger_thickness;
        for i in 0..=20 {
            for j in 0..=50 {
                pts.push(Pt3::new(
                    0.49 + i as f32 * 0.001,
                    outer + 0.005,
                    j as f32 * 0.001,
                ));
                nrm.push(-Vec3::y());
            }
        }
        let near = Cloud::new(&pts, &nrm).unwrap();
        let c = p.finger_clearance(&near, &pose, width);
        assert!((c - 0.005).abs() < 5e-4, "clearance {c}");
    }

    #[test]
    fn space_behind_a_seen_surface_is_unseen_and_open_space_is_seen() {
        // A camera 0.5 m above the table looking straight down, over a 4 × 4 cm block 5 cm high
        // at (0.5, 0): the depth image of what it sees.
        let k = Intrinsics::default();
        let t_world_cam = Iso3::from_parts(
            Vec3::new(0.5, 0.0, 0.5).into(),
            frame_from_xy(&Vec3::x(), &-Vec3::y()),
        );
        let mut depth = vec![0.5f32; k.pixels()];
        for v in 0..k.height {
            for u in 0..k.width {
                let (x, y) = ((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy);
                let top = t_world_cam * Pt3::new(x * 0.45, y * 0.45, 0.45);
                if (top.x - 0.5).abs() < 0.02 && top.y.abs() < 0.02 {
                    depth[(v * k.width + u) as usize] = 0.45;
                }
            }
        }
        let frame = DepthFrame {
            intrinsics: k,
            depth,
            t_world_cam,
            timestamp: 0.0,
            joints: vec![],
        };
        let world_box = |y0: f32, y1: f32| GraspBox {
            min: Pt3::new(0.49, y0, 0.01),
            max: Pt3::new(0.51, y1, 0.04),
        };
        let id = Iso3::identity();
        // Beside the block the camera sees the table through the box: all seen.
        assert_eq!(
            unseen_fraction(&frame, &id, &world_box(0.03, 0.04), Some(0.0)),
            0.0
        );
        // Under the block's top: all unseen.
        assert_eq!(
            unseen_fraction(&frame, &id, &world_box(-0.01, 0.01), Some(0.0)),
            1.0
        );
        // Half under it.
        let half = unseen_fraction(&frame, &id, &world_box(0.01, 0.03), Some(0.0));
        assert!((half - 0.5).abs() < 1e-6, "{half}");
        // Below the table top: not counted at all.
        let sunk = GraspBox {
            min: Pt3::new(0.49, -0.01, -0.03),
            max: Pt3::new(0.51, 0.01, 0.0),
        };
        assert_eq!(unseen_fraction(&frame, &id, &sunk, Some(0.0)), 0.0);
    }

    #[test]
    fn a_grasp_like_one_that_failed_is_avoided_until_the_scene_changes() {
        let mut p = planner();
        let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
        let failed = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down);
        assert_eq!(p.like_failed(&failed), None);
        p.grasp_failed(&failed);
        // 1 cm away with the same closing axis: alike.
        let near = Iso3::from_parts(Vec3::new(0.5, 0.01, 0.03).into(), down);
        assert!(p
            .like_failed(&near)
            .is_some_and(|d| (d - 0.01).abs() < 1e-5));
        // Same place, closing axis turned 90°: a different grasp.
        let turned = Iso3::from_parts(
            Vec3::new(0.5, 0.0, 0.03).into(),
            frame_from_xy(&-Vec3::z(), &Vec3::x()),
        );
        assert_eq!(p.like_failed(&turned), None);
        // 3 cm away: a different grasp.
        let far = Iso3::from_parts(Vec3::new(0.53, 0.0, 0.03).into(), down);
        assert_eq!(p.like_failed(&far), None);
        p.new_scene();
        assert_eq!(p.like_failed(&near), None);
    }

    #[test]
    fn the_planner_samples_the_grasp_straight_down_a_flat_top() {
        // A 16 mm thick slab's top face, 4 cm across, on a table at z = 0.
        let (pts, nrm) = patch(0.5, 0.0, 0.016, 0.04);
        let cloud = Cloud::new(&pts, &nrm).unwrap();
        let steepest = |candidates: CandidateConfig| {
            let sampler =
                CandidateSampler::new(&cloud, GripperGeometry::default(), candidates, Some(0.0))
                    .unwrap();
            let (cands, _) = sampler.sample(&pts, &nrm, 40, &mut Rng::new(3));
            assert!(!cands.is_empty());
            cands
                .iter()
                .map(|c| (c.pose.rotation * Vec3::x()).z)
                .fold(f32::INFINITY, f32::min)
        };
        // The planner's odd rotation count includes the approach along the normal ...
        let planner = PlannerConfig::default().candidates;
        assert_eq!(planner.rotations % 2, 1);
        assert!(steepest(planner) < -0.9999);
        // ... which an even count misses: its best is 11.25° off, one fingertip 1 cm higher.
        let even = CandidateConfig {
            rotations: 8,
            ..planner
        };
        assert!(steepest(even) > -0.99);
    }

    /// A camera 0.4 m above the table looking straight down at (0.5, 0, 0), seeing the table.
    fn table_frame() -> DepthFrame {
        let intrinsics = Intrinsics::default();
        let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
        // Optical frame: z forward (down), x right (world −y), y down (world −x).
        let rot = frame_from_xy(&-Vec3::y(), &-Vec3::x());
        let cam = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.4).into(), rot);
        DepthFrame {
            intrinsics,
            depth: vec![0.4; w * h],
            t_world_cam: cam,
            timestamp: 0.0,
            joints: vec![],
        }
    }

    #[test]
    fn points_just_outside_the_workspace_are_kept_as_obstacles() {
        let frame = table_frame();
        let cfg = PlannerConfig {
            workspace: [[0.45, -0.05, -0.02], [0.55, 0.05, 0.3]],
            obstacle_margin: 0.05,
            ..PlannerConfig::default()
        };
        let (pts, _, inside) = preprocess_wide(&frame, &cfg);
        let (ws, _) = preprocess(&frame, &cfg);
        assert!(!pts.is_empty());
        assert_eq!(ws.len(), inside.iter().filter(|i| **i).count());
        for (p, i) in pts.iter().zip(&inside) {
            let in_ws = (0.45..=0.55).contains(&p.x) && (-0.05..=0.05).contains(&p.y);
            assert_eq!(*i, in_ws, "{p:?}");
            assert!(
                p.x >= 0.4 - 1e-4 && p.x <= 0.6 + 1e-4,
                "{p:?} beyond the margin"
            );
        }
        // Both sides of the box's edge are there: inside it and within the margin.
        assert!(pts.iter().any(|p| p.x > 0.57));
        assert!(ws.iter().all(|p| p.x <= 0.55 + 1e-6));
    }
}
