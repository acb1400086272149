//! Turning one scene (complete cloud + single views) into dataset samples: label candidates,
//! keep a balanced set, crop every kept grasp from each single view, write the samples.

use super::manifest::{ClassCounts, DatasetWriter, SceneEntry, Split};
use super::shard::Sample;
use crate::error::Result;
use crate::grasp::closure::stored_mu;
use crate::grasp::cloud::Cloud;
use crate::grasp::pipeline::{
    balance, crop_pair, label_scene, views_for_grasp, LabelConfig, SceneLabels,
};
use crate::grasp::quality::{label_agreement, Agreement};
use crate::math::{Pt3, Vec3};
use crate::rng::Rng;

/// What one scene is labelled from.
#[derive(Clone, Copy, Debug)]
pub struct SceneSource<'a> {
    /// The complete (reconstructed) cloud with normals: collisions, contacts, labels.
    pub complete: &'a Cloud,
    /// Surface points (and normals) grasps are sampled around (the object clouds).
    pub seeds: (&'a [Pt3], &'a [Vec3]),
    /// Table top height, if known.
    pub table_z: Option<f32>,
    /// The single-view clouds (world frame), index = view id.
    pub views: &'a [Cloud],
    /// The true geometry (simulation only), for the label-agreement check.
    pub truth: Option<&'a Cloud>,
    /// Names recorded in the manifest.
    pub recon: &'a str,
    /// Names recorded in the manifest.
    pub captures: &'a str,
}

/// What labelling a scene produced.
#[derive(Clone, Debug)]
pub struct SceneOutcome {
    /// The manifest entry written.
    pub entry: SceneEntry,
    /// All labelled candidates.
    pub labels: SceneLabels,
    /// Indices (into `labels.grasps`) of the kept, balanced grasps.
    pub kept: Vec<usize>,
    /// Label agreement with the true geometry, when given.
    pub agreement: Option<Agreement>,
    /// Samples written, in order: (kept grasp index into `labels.grasps`, view).
    pub pairs: Vec<(usize, usize)>,
}

/// Labels a scene and appends its samples to `writer` as the next scene (split by the scene
/// rule unless `force_split`). The samples depend only on the inputs, `cfg` and `seed`.
pub fn add_scene(
    writer: &mut DatasetWriter,
    src: &SceneSource,
    cfg: &LabelConfig,
    seed: u64,
    force_split: Option<Split>,
) -> Result<SceneOutcome> {
    let (id, split) = writer.begin_scene(force_split)?;
    let mut rng = Rng::new(seed).fork(0xA11 + id as u64);
    let labels = label_scene(src.complete, src.seeds, src.table_z, cfg, &mut rng)?;
    let kept = balance(&labels.grasps, cfg.grasps, &mut rng);
    let mut entry = SceneEntry {
        recon: src.recon.to_string(),
        captures: src.captures.to_string(),
        views: src.views.len() as u64,
        sampling: labels.sampling,
        labelled: labels.counts,
        ..Default::default()
    };
    let mut kept_counts = ClassCounts::default();
    let mut pairs = Vec::new();
    for (k, &gi) in kept.iter().enumerate() {
        let g = &labels.grasps[gi];
        let label = g
            .quality
            .label
            .as_u8()
            .expect("kept grasps are good or bad");
        if label == 1 {
            kept_counts.good += 1;
        } else {
            kept_counts.bad += 1;
        }
        for v in views_for_grasp(src.views.len(), cfg.max_views, seed ^ id as u64, k) {
            let Some(c) = crop_pair(&src.views[v], g, &cfg.gripper, &cfg.crop, seed, id, k, v)
            else {
                entry.skipped_pairs += 1;
                continue;
            };
            writer.push(&Sample {
                points: c.points,
                normals: if writer.manifest().normals {
                    Some(c.normals.unwrap_or_else(|| vec![[0.0; 3]; cfg.crop.points]))
                } else {
                    None
                },
                label,
                mu: stored_mu(g.quality.score),
                pose: g.candidate.pose,
                width: g.quality.width(),
                scene: id,
                view: v as u32,
            })?;
            if label == 1 {
                entry.samples.good += 1;
            } else {
                entry.samples.bad += 1;
            }
            pairs.push((gi, v));
        }
    }
    entry.kept = kept_counts;
    let agreement = src
        .truth
        .map(|t| label_agreement(&labels.grasps, &kept, t, &cfg.labeller()));
    if let Some(a) = &agreement {
        entry.agreement = Some(serde_json::to_value(a).expect("agreement serialises"));
    }
    writer.end_scene(entry.clone())?;
    entry.id = id;
    entry.split = Some(split);
    Ok(SceneOutcome {
        entry,
        labels,
        kept,
        agreement,
        pairs,
    })
}
