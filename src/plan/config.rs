//! Settings of the single-view planner (the paper's preprocessing as defaults).

use crate::grasp::CandidateConfig;
use serde::{Deserialize, Serialize};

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
    /// Of those, the most a trained classifier scores: the best by the geometric baseline's
    /// force-closure score on the view's own contacts (a cheap pre-filter); the others score
    /// 0. 0 lets the classifier score them all.
    pub scored_candidates: usize,
    /// Candidate sampler settings (the labeller's, with an odd count of hand rotations).
    pub candidates: CandidateConfig,
    /// Reject approaches pointing upward more than this (z component of the approach axis).
    pub max_approach_z: f32,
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
    /// Re-ranking weight of the fingers' clearance: rank by score + weight · clearance /
    /// `clearance_cap` ([`SingleViewPlanner::finger_clearance`], at most the cap).
    pub clearance_weight: f32,
    /// Clearance (m) of the fingers from the view's points beyond which more does not rank a
    /// grasp higher.
    pub clearance_cap: f32,
    /// Re-ranking weight of a downward approach: rank by score + weight · (−approach z).
    pub top_down_weight: f32,
    /// Re-ranking weight of the grasped object's lever ([`Objects::lever`](super::Objects::lever),
    /// how far its centre lies across the grip axis): rank lower by weight · lever /
    /// `lever_cap` (at most the weight); 0 turns it off.
    pub lever_weight: f32,
    /// Lever (m) beyond which a grasp ranks no lower.
    pub lever_cap: f32,
    /// Largest gap (m) between the points of one object when the view is grouped into objects
    /// for the lever.
    pub object_gap: f32,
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
            // Clutter SR over 20-round trials (built-in arm): 60.9/67.5 % scoring all 256,
            // 62.7/68.6 % with 128, 69.9/67.7 % with 64 on seeds 1-2; seeds 3-4 at 64 held
            // out: 74.8/62.4 % against 74.2/66.0 % (docs/experiments.md, fewer crops scored).
            scored_candidates: 64,
            // An odd count of hand rotations includes φ = 0, the approach straight along the
            // surface normal: on a flat object's top face, that is the vertical grasp with both
            // fingertips at the same height. With the sampler's 8 (±11.25° at best), one finger
            // of every grasp on the 16 mm wafer reached only its top 2 mm (3 of 12 lifted,
            // 11 of 12 with 9).
            candidates: CandidateConfig {
                rotations: 9,
                ..CandidateConfig::default()
            },
            max_approach_z: 0.2,
            hand_margin: 0.003,
            collision_points: 2,
            arm_margin: 0.01,
            // 25 mm rather than 15 lets fewer grasps high on round objects slip out
            // (docs/experiments.md, fingertip reach).
            finger_reach: 0.025,
            // The U of the USB cable dips 9–11 mm; gaps between two objects that the fingers
            // closed on dipped 14–42 mm (40 clutter rounds).
            max_valley: 0.015,
            // Off: refusing grasps with a finger more than 25 % unseen lowered clutter SR, the
            // grasps chosen instead failed as often (docs/experiments.md).
            max_unseen: 1.0,
            failed_radius: 0.02,
            failed_angle: 30.0,
            top_down_weight: 0.3,
            // Grasps with a finger within 3 mm of the view's points succeed far less often
            // than those with 7 mm (docs/experiments.md, finger clearance ranking).
            clearance_weight: 0.3,
            clearance_cap: 0.008,
            // Off: 0.3 gained 2.7 points on VGN's training objects (20 rounds × 4 seeds) and
            // nothing on the held-out ones (docs/experiments.md, the grasped object's lever).
            lever_weight: 0.0,
            lever_cap: 0.06,
            object_gap: 0.004,
            self_filter_margin: 0.01,
            seed: 0,
        }
    }
}
