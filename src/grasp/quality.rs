//! Label quality (simulation only): the labels of the same candidates computed from the true
//! object geometry and from the reconstructed complete cloud, and how often they agree — the
//! number that says the self-supervision works.
//!
//! The true geometry is each object's exact surface (from the object library and the pose in
//! the capture's `truth.json`), sampled densely with exact normals and closed on by the same
//! finger model, so the only difference left is the reconstruction.

use crate::error::{Error, Result};
use crate::grasp::closure::Label;
use crate::grasp::cloud::Cloud;
use crate::grasp::contacts::Labeller;
use crate::grasp::pipeline::LabelledGrasp;
use crate::grasp::surface::sample_object;
use crate::math::Iso3;
use crate::object::ObjectLibrary;
use crate::recon::TruthFile;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

/// The true placement of a simulated scene: the library name and pose of each object on the
/// table, and the table top.
#[derive(Clone, Debug, PartialEq)]
pub struct PlacedTruth {
    /// Library name and `T_world_object` of each object on the table.
    pub objects: Vec<(String, Iso3)>,
    /// Height of the table top.
    pub table_z: f32,
}

impl PlacedTruth {
    /// The placement a capture's `truth.json` records.
    pub fn from_file(file: &TruthFile) -> PlacedTruth {
        PlacedTruth {
            objects: file
                .objects
                .iter()
                .map(|o| (o.name.clone(), o.pose))
                .collect(),
            table_z: file.table.top_z,
        }
    }
}

/// The true surfaces of the scene's objects sampled every ~`spacing` metres, exact normals.
pub fn truth_cloud(
    truth: &PlacedTruth,
    library: &ObjectLibrary,
    spacing: f32,
    seed: u64,
) -> Result<Cloud> {
    let (mut pts, mut ns) = (Vec::new(), Vec::new());
    for (i, (name, pose)) in truth.objects.iter().enumerate() {
        let obj = library.get(name).ok_or_else(|| {
            Error::invalid(
                "truth.json",
                format!(
                    "object {name} is not in the library {}",
                    library.path().display()
                ),
            )
        })?;
        let mut rng = Rng::new(seed).fork(i as u64);
        let (p, n) = sample_object(&obj.shape, pose, spacing, &mut rng);
        pts.extend(p);
        ns.extend(n);
    }
    Cloud::new(&pts, &ns)
}

/// Agreement of reconstruction labels with true-geometry labels.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Agreement {
    /// Candidates compared.
    pub grasps: u64,
    /// Of those, labelled good or bad by both.
    pub both_labelled: u64,
    /// Of those, the same label.
    pub agree: u64,
    /// agree / both_labelled.
    pub rate: f64,
    /// Counts by (reconstruction label, true label), each in [good, bad, between] order.
    pub confusion: [[u64; 3]; 3],
    /// Grasps kept for the dataset (balanced), compared.
    pub kept: u64,
    /// Kept grasps whose true label is the same (a true `between` counts as different).
    pub kept_agree: u64,
    /// kept_agree / kept.
    pub kept_rate: f64,
    /// Candidates with exactly the same ladder score.
    pub same_score: u64,
}

fn index(l: Label) -> usize {
    match l {
        Label::Good => 0,
        Label::Bad => 1,
        Label::Between => 2,
    }
}

impl Agreement {
    /// Counts one candidate.
    pub fn add(&mut self, recon: Label, truth: Label, kept: bool) {
        self.grasps += 1;
        self.confusion[index(recon)][index(truth)] += 1;
        if recon != Label::Between && truth != Label::Between {
            self.both_labelled += 1;
            if recon == truth {
                self.agree += 1;
            }
        }
        if kept {
            self.kept += 1;
            if recon == truth {
                self.kept_agree += 1;
            }
        }
        self.rate = self.agree as f64 / self.both_labelled.max(1) as f64;
        self.kept_rate = self.kept_agree as f64 / self.kept.max(1) as f64;
    }
}

/// Labels every grasp again on the true geometry `truth` and compares with its label;
/// `kept` lists the indices of the grasps kept for the dataset.
pub fn label_agreement(
    grasps: &[LabelledGrasp],
    kept: &[usize],
    truth: &Cloud,
    labeller: &Labeller,
) -> Agreement {
    let mut a = Agreement::default();
    let mut is_kept = vec![false; grasps.len()];
    for &k in kept {
        if let Some(e) = is_kept.get_mut(k) {
            *e = true;
        }
    }
    for (g, &k) in grasps.iter().zip(&is_kept) {
        let t = labeller.evaluate(truth, &g.candidate.pose);
        if t.score == g.quality.score {
            a.same_score += 1;
        }
        a.add(g.quality.label, t.label, k);
    }
    a
}
