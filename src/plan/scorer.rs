//! Candidate scorers: the interface a classifier implements, and the no-learning baseline.

use crate::error::Result;
use crate::grasp::views::ViewPoints;
use crate::grasp::{Candidate, Cloud};
use crate::rng::Rng;
use crate::robot::GripperGeometry;

/// Scores candidates; higher is better (shared by the planner's threads).
pub trait Scorer: Sync {
    /// Name for tables.
    fn name(&self) -> String;
    /// One score per candidate, from the single view only: `cloud` holds the points with
    /// proper normals the candidates were sampled on, `view` every point of the view, which a
    /// classifier crops as the labeller crops its training samples.
    fn score(
        &mut self,
        cloud: &Cloud,
        view: &ViewPoints,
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

impl GeometricScorer {
    /// The baseline closing `gripper`'s fingers (the arm's, not the built-in default).
    pub fn for_gripper(gripper: GripperGeometry) -> Self {
        GeometricScorer {
            labeller: crate::grasp::Labeller {
                gripper,
                ..Default::default()
            },
        }
    }
}

impl Scorer for GeometricScorer {
    fn name(&self) -> String {
        "geometric".into()
    }
    fn score(
        &mut self,
        cloud: &Cloud,
        _view: &ViewPoints,
        candidates: &[Candidate],
        _g: &GripperGeometry,
        _rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        Ok(crate::par::map(candidates, crate::par::cores(), 8, |c| {
            self.labeller
                .evaluate(cloud, &c.pose)
                .score
                .map_or(0.0, |mu| 1.0 - mu / 3.0)
        }))
    }
}
