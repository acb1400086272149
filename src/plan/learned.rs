//! The learned planner: the single-view pipeline scored by a trained grasp-quality classifier.

use crate::plan::single_view::PlannerConfig;
use crate::plan::GraspPlanner;
use std::path::Path;

/// A single-view planner scoring candidates with the classifier in `model`.
pub fn planner(model: &Path, _cfg: PlannerConfig) -> crate::Result<Box<dyn GraspPlanner>> {
    Err(crate::Error::invalid("--model", format!("{}: classifier-scored planning is not wired in yet; run without --model for the geometric baseline", model.display())))
}
