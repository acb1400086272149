//! One scene's labelling: sample candidates on the complete cloud until enough good and bad
//! grasps are found, label each by force closure, keep a balanced set, and crop the kept grasps
//! from the single views.

use crate::error::{Error, Result};
use crate::grasp::candidates::{Candidate, CandidateConfig, CandidateSampler, CandidateStats};
use crate::grasp::closure::{Label, MuLadder, Thresholds};
use crate::grasp::cloud::Cloud;
use crate::grasp::contacts::{ContactConfig, GraspQuality, Labeller};
use crate::grasp::crop::{crop, Crop, CropConfig};
use crate::math::{Pt3, Vec3};
use crate::rng::Rng;
use crate::robot::gripper::GripperGeometry;
use serde::{Deserialize, Serialize};

/// Everything that decides a scene's labels and crops (written into the dataset manifest).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelConfig {
    /// The gripper.
    pub gripper: GripperGeometry,
    /// The μ ladder, largest first.
    pub ladder: MuLadder,
    /// Good / bad thresholds.
    pub thresholds: Thresholds,
    /// Finger closing.
    pub contact: ContactConfig,
    /// Candidate sampling.
    pub candidates: CandidateConfig,
    /// Closing-region crops.
    pub crop: CropConfig,
    /// Grasps kept per scene: half good, half bad (fewer if a class runs short).
    pub grasps: usize,
    /// Surface points sampled at most per scene.
    pub max_samples: usize,
    /// Surface points per sampling round (sampling stops once both classes are full).
    pub batch: usize,
    /// Surface points are sampled this far (m) or more above the table.
    pub object_band: f32,
    /// Single views cropped per grasp at most (the paper: 50).
    pub max_views: usize,
}

impl Default for LabelConfig {
    /// The paper's values: 200 grasps a scene, up to 50 views each.
    fn default() -> Self {
        LabelConfig {
            gripper: GripperGeometry::default(),
            ladder: MuLadder::default(),
            thresholds: Thresholds::default(),
            contact: ContactConfig::default(),
            candidates: CandidateConfig::default(),
            crop: CropConfig::default(),
            grasps: 200,
            max_samples: 5000,
            batch: 100,
            object_band: 0.005,
            max_views: 50,
        }
    }
}

impl LabelConfig {
    /// The labeller these settings describe.
    pub fn labeller(&self) -> Labeller {
        Labeller {
            gripper: self.gripper,
            ladder: self.ladder.clone(),
            thresholds: self.thresholds,
            contact: self.contact,
        }
    }

    /// Checks the parts.
    pub fn validate(&self) -> Result<()> {
        self.thresholds.validate()?;
        self.candidates.validate()?;
        self.crop.validate()?;
        if self.batch == 0 || self.max_views == 0 {
            return Err(Error::invalid(
                "label config",
                "batch and max_views must be at least 1",
            ));
        }
        Ok(())
    }
}

/// A candidate with its force-closure evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LabelledGrasp {
    /// The hand.
    pub candidate: Candidate,
    /// Contacts, score and label.
    pub quality: GraspQuality,
}

/// Counts of labels over candidates.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LabelCounts {
    /// μ ≤ good threshold.
    pub good: u64,
    /// μ ≥ bad threshold, including those not closed at the largest μ.
    pub bad: u64,
    /// Of the bad: not closed at the largest μ (marked negatives).
    pub not_closed: u64,
    /// Between the thresholds (left out).
    pub between: u64,
}

impl LabelCounts {
    /// Counts one evaluation.
    pub fn add(&mut self, q: &GraspQuality) {
        match q.label {
            Label::Good => self.good += 1,
            Label::Bad => {
                self.bad += 1;
                if q.score.is_none() {
                    self.not_closed += 1;
                }
            }
            Label::Between => self.between += 1,
        }
    }
}

/// The labelled candidates of a scene.
#[derive(Clone, Debug, Default)]
pub struct SceneLabels {
    /// Every candidate found, in sampling order.
    pub grasps: Vec<LabelledGrasp>,
    /// Sampler counts.
    pub sampling: CandidateStats,
    /// Label counts over `grasps`.
    pub counts: LabelCounts,
}

/// Samples and labels candidates on `cloud` (the complete cloud, with normals) around surface
/// points drawn from `seeds` (points and normals; those less than `object_band` above the
/// table are dropped), in rounds of `batch`, until `grasps / 2` of each class are found or
/// `max_samples` points were tried.
pub fn label_scene(
    cloud: &Cloud,
    seeds: (&[Pt3], &[Vec3]),
    table_z: Option<f32>,
    cfg: &LabelConfig,
    rng: &mut Rng,
) -> Result<SceneLabels> {
    cfg.validate()?;
    let sampler = CandidateSampler::new(cloud, cfg.gripper, cfg.candidates, table_z)?;
    let labeller = cfg.labeller();
    let (sp, sn) = seeds;
    if sp.len() != sn.len() {
        return Err(Error::invalid(
            "label seeds",
            format!("{} points but {} normals", sp.len(), sn.len()),
        ));
    }
    let floor = table_z.map_or(f32::NEG_INFINITY, |z| z + cfg.object_band);
    let keep: Vec<usize> = (0..sp.len()).filter(|&i| sp[i].z >= floor).collect();
    let (pts, ns): (Vec<Pt3>, Vec<Vec3>) = keep.iter().map(|&i| (sp[i], sn[i])).unzip();
    let mut out = SceneLabels::default();
    if pts.is_empty() {
        return Ok(out);
    }
    let half = cfg.grasps.div_ceil(2) as u64;
    let mut tried = 0;
    let mut cands = Vec::new();
    while tried < cfg.max_samples && (out.counts.good < half || out.counts.bad < half) {
        let n = cfg.batch.min(cfg.max_samples - tried);
        tried += n;
        cands.clear();
        for _ in 0..n {
            let i = rng.below(pts.len());
            sampler.candidates_at(&pts[i], &ns[i], &mut cands, &mut out.sampling);
        }
        for c in &cands {
            let q = labeller.evaluate(cloud, &c.pose);
            out.counts.add(&q);
            out.grasps.push(LabelledGrasp {
                candidate: *c,
                quality: q,
            });
        }
    }
    Ok(out)
}

/// Indices of a balanced subset: k good and k bad grasps drawn at random, k = the smaller of
/// `n / 2` and each class's size; returned in increasing order.
pub fn balance(grasps: &[LabelledGrasp], n: usize, rng: &mut Rng) -> Vec<usize> {
    let mut good: Vec<usize> = (0..grasps.len())
        .filter(|&i| grasps[i].quality.label == Label::Good)
        .collect();
    let mut bad: Vec<usize> = (0..grasps.len())
        .filter(|&i| grasps[i].quality.label == Label::Bad)
        .collect();
    let k = (n / 2).min(good.len()).min(bad.len());
    rng.shuffle(&mut good);
    rng.shuffle(&mut bad);
    let mut out: Vec<usize> = good[..k].iter().chain(&bad[..k]).copied().collect();
    out.sort_unstable();
    out
}

/// The crop of grasp number `grasp` of scene `scene` in view `view`, with the sampler seeded
/// from (seed, scene, grasp, view) alone, so the order of work does not matter.
#[allow(clippy::too_many_arguments)]
pub fn crop_pair(
    view_cloud: &Cloud,
    g: &LabelledGrasp,
    gripper: &GripperGeometry,
    cfg: &CropConfig,
    seed: u64,
    scene: u32,
    grasp: usize,
    view: usize,
) -> Option<Crop> {
    let mut rng = Rng::new(seed)
        .fork(0x5CE0_0000 + scene as u64)
        .fork(((grasp as u64) << 20) | view as u64);
    crop(view_cloud, &g.candidate.pose, gripper, cfg, &mut rng)
}

/// The views to crop a grasp from: all when there are at most `max_views`, else a seeded
/// random subset of that size (in increasing order).
pub fn views_for_grasp(n_views: usize, max_views: usize, seed: u64, grasp: usize) -> Vec<usize> {
    let mut v: Vec<usize> = (0..n_views).collect();
    if n_views > max_views {
        Rng::new(seed)
            .fork(0x71E3_0000 + grasp as u64)
            .shuffle(&mut v);
        v.truncate(max_views);
        v.sort_unstable();
    }
    v
}
