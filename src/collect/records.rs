//! What the collection loop records: stage times, one record per arrangement and per push,
//! the report built from them, and the progress it reports.

use crate::collect::push::Push;
use crate::dataset::ClassCounts;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;

/// Time per stage (s).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct StageTimes {
    /// Building and settling scenes (and replaying pushes on resume).
    pub scene: f64,
    /// Multi-view capture (arm motion and rendering).
    pub capture: f64,
    /// TSDF fusion, surface extraction, segmentation.
    pub reconstruct: f64,
    /// acc_Match of the single views (measurement only).
    pub acc_match: f64,
    /// Candidates, force closure, crops, shards (includes the label-agreement evaluation).
    pub label: f64,
    /// Sampling the true surfaces and finding grasp targets (simulation only).
    pub truth: f64,
    /// Pushing (arm motion, settling, depth-change check).
    pub push: f64,
    /// Rerun logging.
    pub rerun: f64,
}

impl StageTimes {
    pub(crate) fn add(&mut self, o: &StageTimes) {
        self.scene += o.scene;
        self.capture += o.capture;
        self.reconstruct += o.reconstruct;
        self.acc_match += o.acc_match;
        self.label += o.label;
        self.truth += o.truth;
        self.push += o.push;
        self.rerun += o.rerun;
    }

    /// Sum of the stages.
    pub fn total(&self) -> f64 {
        self.scene
            + self.capture
            + self.reconstruct
            + self.acc_match
            + self.label
            + self.truth
            + self.push
            + self.rerun
    }
}

/// One arrangement as logged in `collect_log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArrangementRecord {
    /// Scene id in this process's dataset.
    pub scene: u32,
    /// Arrangement number (global over shards).
    pub k: u64,
    /// Episode (scene reset) it belongs to.
    pub episode: u64,
    /// Pushes since the reset.
    pub step: u64,
    /// Frames captured.
    pub frames: usize,
    /// Planned views that were unreachable.
    pub unreachable: usize,
    /// Objects on the table (simulator truth).
    pub objects_on_table: usize,
    /// Clusters the segmentation found.
    pub clusters: usize,
    /// Samples written, by class (before the final cut to N).
    pub samples: ClassCounts,
    /// Label agreement with simulator truth over all candidates compared.
    pub agreement: Option<f64>,
    /// Label agreement over the kept (balanced) grasps.
    pub kept_agreement: Option<f64>,
    /// acc_Match at 2 mm of the single views against the complete cloud.
    pub acc_match_2mm: Option<f64>,
    /// Stage times of this arrangement.
    pub seconds: StageTimes,
    /// Object id (simulator truth) each written sample's grasp targets, in writing order; -1
    /// when no true surface is within 1 cm of the grasp's sampled point.
    pub targets: Vec<i64>,
    /// Label of each written sample, in writing order.
    pub labels: Vec<u8>,
    /// Library name of each object id on the table.
    #[serde(deserialize_with = "names_by_id")]
    pub names: BTreeMap<u32, String>,
}

/// Reads [`ArrangementRecord::names`] through string keys: inside the internally tagged
/// [`LogLine`] serde buffers the line, and a buffered JSON key is a string, which a `u32` key
/// refuses — every arrangement line of a resumed log was dropped as torn.
fn names_by_id<'de, D: serde::Deserializer<'de>>(d: D) -> Result<BTreeMap<u32, String>, D::Error> {
    BTreeMap::<String, String>::deserialize(d)?
        .into_iter()
        .map(|(k, v)| Ok((k.parse().map_err(serde::de::Error::custom)?, v)))
        .collect()
}

/// One push as logged in `collect_log.jsonl`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PushRecord {
    /// The arrangement the push was planned from; arrangement `k + 1` is its result (the
    /// shard doing `k + 1` logs it).
    pub k: u64,
    /// The push, when one could be planned.
    pub push: Option<Push>,
    /// Whether the arm executed it without an error.
    pub executed: bool,
    /// Share of home-view pixels whose depth changed.
    pub change: f32,
    /// `change` above the threshold.
    pub changed: bool,
    /// Objects that left the table and were removed.
    pub removed: Vec<u32>,
    /// Seconds it took (planning, motion, settling, the two home-view captures).
    pub seconds: f64,
    /// Candidates tried (the arm could not execute the ones before the last).
    pub attempts: usize,
    /// Why the last candidate tried failed, when it did.
    pub error: Option<String>,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub(crate) enum LogLine {
    Arrangement(ArrangementRecord),
    Push(PushRecord),
}

/// Samples of one object (or cluster) by class.
pub type PerObject = BTreeMap<String, ClassCounts>;

/// One arrangement in the report.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ArrangementSummary {
    /// Scene id.
    pub scene: u32,
    /// Arrangement number.
    pub k: u64,
    /// Episode.
    pub episode: u64,
    /// Pushes since the reset.
    pub step: u64,
    /// Samples in the dataset (after the cut to N).
    pub samples: ClassCounts,
    /// Label agreement with simulator truth (all compared candidates).
    pub agreement: Option<f64>,
    /// acc_Match at 2 mm.
    pub acc_match_2mm: Option<f64>,
    /// Objects on the table.
    pub objects_on_table: usize,
    /// Clusters segmented.
    pub clusters: usize,
}

/// What the run did (`collect_report.json`); counts cover the whole dataset in the directory
/// (all runs of it), except the `*_this_run` fields.
#[derive(Clone, Debug, Default, Serialize)]
pub struct CollectReport {
    /// This process's shard `[I, N]`.
    pub shard: [u64; 2],
    /// Samples this shard must hold (its quota of the run's N).
    pub target_samples: u64,
    /// Arrangements (scenes) in the dataset.
    pub arrangements: u64,
    /// Arrangements captured and labelled by this process.
    pub arrangements_this_run: u64,
    /// Arrangements of the dataset missing from the log (a kill between the two writes).
    pub unrecorded_arrangements: u64,
    /// Pushes that changed the scene.
    pub pushes_changed: u64,
    /// Pushes that did not (or failed to execute, or found nothing to push).
    pub pushes_unchanged: u64,
    /// Pushes the arm could not execute (unreachable, error); counted in `pushes_unchanged`
    /// unless the scene changed anyway.
    pub pushes_failed: u64,
    /// pushes_changed / all pushes.
    pub push_changed_share: Option<f64>,
    /// Scene resets from the file (episodes started) in this process.
    pub resets: u64,
    /// Samples in the dataset at the end.
    pub samples: u64,
    /// Good samples.
    pub good: u64,
    /// Bad samples.
    pub bad: u64,
    /// Samples by the true object their grasp targets (`"03 mug"`; `"none"` when no true
    /// surface is within 1 cm of the grasp's sampled point). Simulation only: the sampled point
    /// lies on a segmented cluster, mapped to the nearest true object surface.
    pub per_object: PerObject,
    /// Label agreement with simulator truth per arrangement (share of compared candidates).
    pub label_agreement: Vec<Option<f64>>,
    /// Mean of `label_agreement`.
    pub label_agreement_mean: Option<f64>,
    /// acc_Match at 2 mm (single views vs the complete cloud) per arrangement.
    pub acc_match_2mm: Vec<Option<f64>>,
    /// Mean of `acc_match_2mm`.
    pub acc_match_2mm_mean: Option<f64>,
    /// Per arrangement, in scene order.
    pub per_arrangement: Vec<ArrangementSummary>,
    /// Seconds per stage over all logged arrangements and pushes (scene building: this run).
    pub seconds: StageTimes,
    /// Wall time of this process (s).
    pub wall_seconds_this_run: f64,
    /// Samples added by this process.
    pub samples_this_run: u64,
    /// samples_this_run per wall minute of this process.
    pub samples_per_minute_this_run: Option<f64>,
}

/// Progress after each arrangement.
#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// Samples in the dataset.
    pub samples: u64,
    /// Samples this process must reach.
    pub target: u64,
    /// Arrangements in the dataset.
    pub arrangements: u64,
    /// Arrangements done by this process.
    pub arrangements_this_run: u64,
    /// Pushes made by this process.
    pub pushes: u64,
    /// Of those, pushes that changed the scene.
    pub pushes_changed: u64,
    /// Samples added by this process.
    pub samples_this_run: u64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arrangement_log_line_reads_back() {
        let line = r#"{"kind":"arrangement","scene":0,"k":0,"episode":0,"step":0,"frames":3,"unreachable":1,"objects_on_table":6,"clusters":5,"samples":{"good":1,"bad":1},"agreement":0.94,"kept_agreement":0.93,"acc_match_2mm":0.998,"seconds":{"scene":0.0,"capture":0.1,"reconstruct":0.1,"acc_match":0.1,"label":0.2,"truth":0.07,"push":0.0,"rerun":1e-6},"targets":[3,-1],"labels":[0,1],"names":{"1":"lemon","3":"banana"}}"#;
        let l: LogLine = serde_json::from_str(line).unwrap();
        let LogLine::Arrangement(a) = &l else {
            panic!("{l:?}")
        };
        assert_eq!(a.names[&3], "banana");
        let again: LogLine = serde_json::from_str(&serde_json::to_string(&l).unwrap()).unwrap();
        assert!(matches!(again, LogLine::Arrangement(b) if b == *a));
    }
}
