//! The learned planner: the single-view pipeline scored by a trained grasp-quality classifier on
//! closing-region crops made by the same code as the training crops, after a cheap geometric
//! pre-filter (the baseline's force-closure score) has picked the candidates worth scoring.

use crate::error::{Error, Result};
use crate::grasp::cloud::world_aabb;
use crate::grasp::crop::{crop, crop_region, CropConfig};
use crate::grasp::views::ViewPoints;
use crate::grasp::{Candidate, Cloud};
use crate::learn::infer::Classifier;
use crate::math::{Pt3, Vec3};
use crate::plan::GraspPlanner;
use crate::plan::{GeometricScorer, PlannerConfig, Scorer, SingleViewPlanner};
use crate::rng::Rng;
use crate::robot::{Approach, GripperGeometry};
use std::path::Path;

/// Scores candidates by the classifier's P(good) on their single-view crops; a candidate with
/// too few points in its closing region, or left out by the pre-filter, scores 0.
pub struct ClassifierScorer {
    /// The trained model.
    pub classifier: Classifier,
    /// Crop settings (points per crop must match the model).
    pub crop: CropConfig,
    /// Name for tables (the model file's stem).
    pub name: String,
    /// Most candidates the classifier scores, the best by `prefilter`'s score (0: all).
    pub scored: usize,
    /// The pre-filter: the geometric baseline (force closure on the view's own contacts).
    pub prefilter: GeometricScorer,
}

/// Indices of the `k` highest keys, in index order (ties to the lower index).
pub fn best(key: &[f32], k: usize) -> Vec<usize> {
    let mut order: Vec<usize> = (0..key.len()).collect();
    order.sort_by(|&a, &b| key[b].total_cmp(&key[a]));
    order.truncate(k);
    order.sort_unstable();
    order
}

impl Scorer for ClassifierScorer {
    fn name(&self) -> String {
        self.name.clone()
    }
    fn score(
        &mut self,
        cloud: &Cloud,
        view: &ViewPoints,
        candidates: &[Candidate],
        gripper: &GripperGeometry,
        rng: &mut Rng,
    ) -> Result<Vec<f32>> {
        // The pre-filter's choice, or every candidate.
        let chosen = if self.scored == 0 || candidates.len() <= self.scored {
            (0..candidates.len()).collect()
        } else {
            let key = self
                .prefilter
                .score(cloud, view, candidates, gripper, rng)?;
            best(&key, self.scored)
        };
        // The view's points as the labeller crops training samples; only those near a chosen
        // candidate can fall in a crop, and their order (which the resampling follows) is kept.
        let crops = Cloud::new(&near(&view.points, &chosen, candidates, gripper), &[])?;
        let mut points = vec![];
        let mut which = vec![];
        for i in chosen {
            let c = &candidates[i];
            if let Some(cr) = crop(&crops, &c.pose, gripper, &self.crop, rng) {
                points.extend_from_slice(&cr.points);
                which.push(i);
            }
        }
        let mut scores = vec![0.0; candidates.len()];
        if !which.is_empty() {
            let s = self.classifier.score(&points, None)?;
            for (k, i) in which.into_iter().enumerate() {
                scores[i] = s[k];
            }
        }
        Ok(scores)
    }
}

/// The points of `points` (in their order) inside the box around the crop regions of the
/// `chosen` candidates, grown by a millimetre.
fn near(
    points: &[Pt3],
    chosen: &[usize],
    candidates: &[Candidate],
    gripper: &GripperGeometry,
) -> Vec<Pt3> {
    let region = crop_region(gripper);
    let (mut lo, mut hi) = (Vec3::repeat(f32::INFINITY), Vec3::repeat(f32::NEG_INFINITY));
    for &i in chosen {
        let (a, b) = world_aabb(&candidates[i].pose, &region);
        lo = lo.inf(&a);
        hi = hi.sup(&b);
    }
    let grow = Vec3::repeat(1e-3);
    let (lo, hi) = (lo - grow, hi + grow);
    points
        .iter()
        .filter(|p| {
            let c = &p.coords;
            c.x >= lo.x && c.y >= lo.y && c.z >= lo.z && c.x <= hi.x && c.y <= hi.y && c.z <= hi.z
        })
        .copied()
        .collect()
}

/// A single-view planner scoring candidates with the classifier in `model`.
pub fn planner(
    model: &Path,
    cfg: PlannerConfig,
    approach: Approach,
    gripper: GripperGeometry,
) -> Result<Box<dyn GraspPlanner>> {
    let (classifier, info) = Classifier::load_with_info(model)?;
    check_trained_gripper(model, &info, &gripper)?;
    let crop = CropConfig {
        points: classifier.spec().num_points,
        ..CropConfig::default()
    };
    let cfg_scored = cfg.scored_candidates;
    let name = model
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "model".into());
    Ok(Box::new(SingleViewPlanner::new(
        cfg,
        approach,
        gripper,
        ClassifierScorer {
            classifier,
            crop,
            name,
            scored: cfg_scored,
            prefilter: GeometricScorer::for_gripper(gripper),
        },
    )))
}

/// Refuses a model trained on data of another gripper than `gripper` (a model file records its
/// dataset's gripper; older files record none and are taken as they are).
fn check_trained_gripper(
    model: &Path,
    info: &serde_json::Value,
    gripper: &GripperGeometry,
) -> Result<()> {
    let Some(g) = info.get("gripper") else {
        return Ok(());
    };
    let trained: GripperGeometry = serde_json::from_value(g.clone())
        .map_err(|e| Error::parse(model, format!("info.gripper: {e}")))?;
    // The finger dimensions decide labels and crops (the palm only the collision checks).
    match trained.first_difference(gripper, 4, crate::robot::spec::STATED_TOLERANCE) {
        Some((name, t, g)) => Err(Error::parse(
            model,
            format!(
                "trained on data of a gripper with {name} {t:.4} m, but this arm's gripper has {g:.4} m: train on data collected with this arm"
            ),
        )),
        None => Ok(()),
    }
}

/// The planner named by `model`: `geometric` (the no-learning baseline) or a model file.
pub fn planner_named(
    model: &str,
    cfg: PlannerConfig,
    approach: Approach,
    gripper: GripperGeometry,
) -> Result<Box<dyn GraspPlanner>> {
    if model == "geometric" {
        return Ok(Box::new(SingleViewPlanner::new(
            cfg,
            approach,
            gripper,
            GeometricScorer::for_gripper(gripper),
        )));
    }
    let path = Path::new(model);
    if !path.is_file() {
        return Err(Error::invalid(
            "--model",
            format!("{model}: no such model file (or pass `geometric`)"),
        ));
    }
    planner(path, cfg, approach, gripper)
}

#[cfg(test)]
mod tests {
    use super::best;

    #[test]
    fn the_pre_filter_keeps_the_highest_keys_in_candidate_order() {
        let key = [0.5, 0.9, 0.5, 0.1, 0.9, 0.0];
        assert_eq!(
            best(&key, 3),
            vec![0, 1, 4],
            "ties go to the earlier candidate"
        );
        assert_eq!(best(&key, 2), vec![1, 4]);
        assert_eq!(best(&key, 10), vec![0, 1, 2, 3, 4, 5]);
        assert!(best(&key, 0).is_empty());
    }
}
