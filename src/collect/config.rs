//! Settings of a simulated collection run and the manifest `config` that records them.

use crate::collect::push::PushConfig;
use crate::dataset::merge::shard_quota;
use crate::error::{Error, Result};
use crate::grasp::pipeline::LabelConfig;
use crate::hardware::safety::SafetyConfig;
use crate::object::SceneSpec;
use crate::recon::pipeline::ReconstructConfig;
use crate::sim::sim_robot::SimRobotConfig;

/// Settings of a collection run.
#[derive(Clone, Debug)]
pub struct CollectConfig {
    /// Samples of the whole dataset (all shards together); this process collects
    /// [`shard_quota`]`(samples, shard)` of them, exactly.
    pub samples: u64,
    /// Seed of everything.
    pub seed: u64,
    /// Views per arrangement.
    pub views: usize,
    /// Where the views are taken.
    pub sphere: crate::recon::views::ViewSphere,
    /// Pushes per episode before the scene is reset from the file.
    pub pushes: usize,
    /// Only arrangements `k` with `k % shards.1 == shards.0` (parallel jobs).
    pub shard: (u64, u64),
    /// Reconstruction settings.
    pub recon: ReconstructConfig,
    /// Labelling settings.
    pub label: LabelConfig,
    /// Push settings.
    pub push: PushConfig,
    /// Simulated robot settings.
    pub robot: SimRobotConfig,
    /// The safety layer's limits over the simulated robot (a robot file's `[safety]`).
    pub safety: SafetyConfig,
    /// Give up after this many arrangements in one process (guards against a scene that
    /// yields nothing).
    pub max_arrangements: u64,
    /// Label on the simulator's true object surfaces instead of the reconstruction (the
    /// paper's perfect-object-model comparison); crops still come from the single views.
    pub truth_labels: bool,
}

impl CollectConfig {
    pub(crate) fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::invalid("collect", m));
        if self.samples == 0 {
            return bad("samples must be at least 1".into());
        }
        if self.views == 0 {
            return bad("views must be at least 1".into());
        }
        if self.shard.1 == 0 || self.shard.0 >= self.shard.1 {
            return bad(format!(
                "shard {}/{}: need 0 ≤ I < N",
                self.shard.0, self.shard.1
            ));
        }
        if shard_quota(self.samples, self.shard) == 0 {
            return bad(format!(
                "shard {}/{} of {} samples gets none; use fewer shards",
                self.shard.0, self.shard.1, self.samples
            ));
        }
        self.recon
            .validate()
            .map_err(|m| Error::invalid("collect recon", m))?;
        self.label.validate()
    }
}

/// The manifest's `config`: the labelling configuration plus a `collect` object holding
/// everything else that decides the samples (scene, seed, views, pushes, shard, targets).
pub fn manifest_config(base: &SceneSpec, cfg: &CollectConfig) -> Result<serde_json::Value> {
    let enc = |e: serde_json::Error| Error::invalid("collect config", e.to_string());
    let mut v = serde_json::to_value(&cfg.label).map_err(enc)?;
    let collect = serde_json::json!({
        "scene": base.name,
        "samples": cfg.samples,
        "seed": cfg.seed,
        "views": cfg.views,
        "pushes": cfg.pushes,
        "shard": [cfg.shard.0, cfg.shard.1],
        "recon": serde_json::to_value(&cfg.recon).map_err(enc)?,
        "push": serde_json::to_value(&cfg.push).map_err(enc)?,
        "robot": serde_json::to_value(&cfg.robot).map_err(enc)?,
        "truth_labels": cfg.truth_labels,
    });
    let mut collect = collect;
    // Recorded when not the defaults, so datasets of the default cell keep their config.
    if cfg.sphere != crate::recon::views::ViewSphere::default() {
        collect["view_sphere"] = serde_json::to_value(&cfg.sphere).map_err(enc)?;
    }
    if let Some(arm) = &cfg.robot.arm {
        collect["arm"] = serde_json::json!({ "urdf": arm.source(), "gripper": arm.gripper() });
    }
    match v.as_object_mut() {
        Some(o) => {
            o.insert("collect".into(), collect);
        }
        None => v = serde_json::json!({ "label": v, "collect": collect }),
    }
    Ok(v)
}
