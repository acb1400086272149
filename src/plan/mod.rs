//! Single-view grasp planning: the planner interface the trials use.

use crate::camera::DepthFrame;
use crate::error::Result;
use crate::math::Iso3;
use crate::robot::RobotModel;
use serde::Serialize;

/// A scored grasp candidate in the world frame.
#[derive(Clone, Debug, Serialize)]
pub struct RankedGrasp {
    /// Position in the ranking (0 = best score).
    pub rank: usize,
    /// `T_world_grasp` as a row-major 4×4.
    #[serde(rename = "T_world_grasp")]
    pub pose_rows: [[f32; 4]; 4],
    /// `T_world_grasp`.
    #[serde(skip)]
    pub pose: Iso3,
    /// Opening width (m).
    pub width: f32,
    /// Classifier (or geometric) score, higher is better.
    pub score: f32,
    /// The fingers' clearance from the view's points (m, at most the planner's cap; 0 when the
    /// planner does not rank by it): the rank orders score + top-down and clearance terms.
    pub clearance: f32,
    /// Whether a collision-free, within-limits arm solution exists for pre-grasp and grasp.
    pub feasible: bool,
    /// Why the grasp was not chosen: the failed feasibility check, or that it was not checked
    /// because a better-ranked grasp was feasible. `None` for the chosen grasp.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
}

/// What a planner returns for one depth frame.
#[derive(Clone, Debug, Default, Serialize)]
pub struct Plan {
    /// Candidates, best first.
    pub ranked: Vec<RankedGrasp>,
    /// Index into `ranked` of the chosen grasp: the best feasible one (None = the paper's ✗).
    pub chosen: Option<usize>,
    /// Preparation time, image to chosen grasp (s).
    pub pt_s: f64,
    /// Time per stage (s), in order.
    pub stages: Vec<(String, f64)>,
    /// The points above the table the candidates were sampled on (world frame), for display.
    #[serde(skip)]
    pub points: Vec<crate::math::Pt3>,
    /// The fitted table plane's height (m), if one was found.
    pub table_z: Option<f32>,
}

impl Plan {
    /// The chosen grasp, if any.
    pub fn best(&self) -> Option<&RankedGrasp> {
        self.chosen.map(|i| &self.ranked[i])
    }
}

/// A grasp planner working from one depth frame.
pub trait GraspPlanner {
    /// Name for result tables (e.g. `pointnet`, `geometric`).
    fn name(&self) -> String;
    /// Plans grasps on `frame`; `q_now` seeds the arm's IK for feasibility checks.
    fn plan(&mut self, frame: &DepthFrame, model: &RobotModel, q_now: &[f32]) -> Result<Plan>;
    /// Hears that the grasp at `pose` (world) failed on the current scene, so later plans on
    /// it can avoid grasps like it.
    fn grasp_failed(&mut self, _pose: &crate::math::Iso3) {}
    /// Hears that a new scene begins: what failed before no longer applies.
    fn new_scene(&mut self) {}
}
pub mod arm_clearance;
pub mod config;
mod feasibility;
pub mod hand;
pub mod learned;
pub mod lever;
mod refine;
pub mod scorer;
pub mod single_view;
pub mod view;

pub use config::PlannerConfig;
pub use lever::Objects;
pub use scorer::{GeometricScorer, Scorer};
pub use single_view::SingleViewPlanner;
