//! `manifest.json` and the shard writer: the dataset directory is `manifest.json` plus
//! `train_NNNNN.npz` / `test_NNNNN.npz` shards. Every shard and every manifest update is written
//! atomically, and the manifest is rewritten after each shard, so a killed run leaves whole
//! shards and a manifest that lists exactly them. A shard holds samples of one scene only; the
//! train/test split is by scene.

use super::shard::{Sample, Shard};
use crate::error::{write_atomic, Error, Result};
use crate::grasp::pipeline::LabelCounts;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Name of the index file of a dataset directory.
pub const MANIFEST: &str = "manifest.json";
/// The manifest's `format` value.
pub const FORMAT: &str = "ssgrasp-grasp-dataset";
/// The manifest's `format_version`.
pub const FORMAT_VERSION: u32 = 1;

/// Train or test.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// Training data.
    Train,
    /// Held-out test data.
    Test,
}

impl Split {
    /// `train` or `test`.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
        }
    }
}

/// The split of scene `id` (0, 1, 2, … in labelling order) for a test fraction `f`: scene `id`
/// is a test scene when ⌊(id + 1)·f⌋ > ⌊id·f⌋, so every prefix of scenes holds ⌊n·f⌋ test scenes
/// (f = 0.2: scenes 4, 9, 14, …) and appending scenes never moves an old one.
pub fn split_for_scene(id: u32, test_fraction: f32) -> Split {
    let f = test_fraction.clamp(0.0, 1.0) as f64;
    let a = ((id as f64 + 1.0) * f + 1e-9).floor();
    let b = (id as f64 * f + 1e-9).floor();
    if a > b {
        Split::Test
    } else {
        Split::Train
    }
}

/// Good and bad counts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClassCounts {
    /// Label 1.
    pub good: u64,
    /// Label 0.
    pub bad: u64,
}

impl ClassCounts {
    /// good + bad.
    pub fn total(&self) -> u64 {
        self.good.saturating_add(self.bad)
    }
}

/// One shard file of the manifest.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardEntry {
    /// File name within the dataset directory.
    pub file: String,
    /// Train or test.
    pub split: Split,
    /// The scene all its samples come from.
    pub scene: u32,
    /// Samples by class.
    pub samples: ClassCounts,
}

/// What labelling one scene produced (one per scene in the manifest).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SceneEntry {
    /// Scene id (the `scene` array's value).
    pub id: u32,
    /// Its split (`None` only while being built).
    pub split: Option<Split>,
    /// Reconstruction directory it was labelled from.
    pub recon: String,
    /// Capture directory of its single views.
    pub captures: String,
    /// Single views used for crops.
    pub views: u64,
    /// Candidate sampling counts.
    pub sampling: crate::grasp::CandidateStats,
    /// Candidates labelled: good, bad, between the thresholds.
    pub labelled: LabelCounts,
    /// Grasps kept (balanced).
    pub kept: ClassCounts,
    /// Samples written (kept grasp × view pairs with enough points).
    pub samples: ClassCounts,
    /// (grasp, view) pairs skipped for too few points in the closing region.
    pub skipped_pairs: u64,
    /// Label agreement of the true geometry with the reconstruction (simulation only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub agreement: Option<serde_json::Value>,
}

/// The content of `manifest.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Always [`FORMAT_VERSION`].
    pub format_version: u32,
    /// `ssgrasp X.Y.Z` that wrote it.
    pub tool: String,
    /// The labelling seed.
    pub seed: u64,
    /// Test fraction of the scene split.
    pub test_fraction: f32,
    /// Points per crop (P).
    pub points_per_sample: usize,
    /// Whether shards carry `normals`.
    pub normals: bool,
    /// Largest number of samples per shard.
    pub shard_size: usize,
    /// The labelling configuration (gripper, ladder, thresholds, sampler, crops).
    pub config: serde_json::Value,
    /// Samples per split.
    pub counts: SplitCounts,
    /// Completed scenes.
    pub scenes: Vec<SceneEntry>,
    /// Shard files, in writing order.
    pub shards: Vec<ShardEntry>,
}

/// Samples per split and class.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitCounts {
    /// Training samples.
    pub train: ClassCounts,
    /// Test samples.
    pub test: ClassCounts,
}

impl Manifest {
    /// An empty manifest.
    pub fn new(
        seed: u64,
        test_fraction: f32,
        points_per_sample: usize,
        normals: bool,
        shard_size: usize,
        config: serde_json::Value,
    ) -> Manifest {
        Manifest {
            format: FORMAT.into(),
            format_version: FORMAT_VERSION,
            tool: format!("ssgrasp {}", env!("CARGO_PKG_VERSION")),
            seed,
            test_fraction,
            points_per_sample,
            normals,
            shard_size,
            config,
            counts: SplitCounts::default(),
            scenes: Vec::new(),
            shards: Vec::new(),
        }
    }

    /// Reads and checks `DIR/manifest.json`.
    pub fn load(dir: &Path) -> Result<Manifest> {
        let path = dir.join(MANIFEST);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let m: Manifest = crate::json::from_str(&text, &path)?;
        if m.format != FORMAT || m.format_version != FORMAT_VERSION {
            return Err(Error::parse(
                &path,
                format!(
                    "format {} v{} is not {FORMAT} v{FORMAT_VERSION}",
                    m.format, m.format_version
                ),
            ));
        }
        Ok(m)
    }

    /// Writes `DIR/manifest.json` atomically.
    pub fn write(&self, dir: &Path) -> Result<()> {
        let json = serde_json::to_string_pretty(self).expect("the manifest serialises");
        write_atomic(&dir.join(MANIFEST), json.as_bytes())
    }

    /// The shard paths of a split.
    pub fn shard_paths(&self, dir: &Path, split: Split) -> Vec<PathBuf> {
        self.shards
            .iter()
            .filter(|s| s.split == split)
            .map(|s| dir.join(&s.file))
            .collect()
    }

    /// The id the next appended scene gets.
    pub fn next_scene_id(&self) -> u32 {
        self.scenes
            .iter()
            .map(|s| s.id + 1)
            .chain(self.shards.iter().map(|s| s.scene + 1))
            .max()
            .unwrap_or(0)
    }
}

/// Writes a dataset directory shard by shard.
#[derive(Debug)]
pub struct DatasetWriter {
    dir: PathBuf,
    manifest: Manifest,
    buffer: Shard,
    scene: Option<(u32, Split)>,
}

impl DatasetWriter {
    /// Starts a new dataset in `dir`; refuses a directory that already has a manifest.
    pub fn create(dir: &Path, manifest: Manifest) -> Result<DatasetWriter> {
        if manifest.shard_size == 0 || manifest.points_per_sample == 0 {
            return Err(Error::invalid(
                "dataset",
                "shard_size and points_per_sample must be at least 1",
            ));
        }
        if dir.join(MANIFEST).exists() {
            return Err(Error::invalid(
                "dataset",
                format!(
                    "{} already holds a dataset ({MANIFEST}); append to it or choose another directory",
                    dir.display()
                ),
            ));
        }
        std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
        manifest.write(dir)?;
        Ok(DatasetWriter {
            dir: dir.to_path_buf(),
            buffer: Shard::new(manifest.points_per_sample, manifest.normals),
            manifest,
            scene: None,
        })
    }

    /// Continues the dataset in `dir` (its manifest fixes points, normals and shard size).
    pub fn append(dir: &Path) -> Result<DatasetWriter> {
        let manifest = Manifest::load(dir)?;
        Ok(DatasetWriter {
            dir: dir.to_path_buf(),
            buffer: Shard::new(manifest.points_per_sample, manifest.normals),
            manifest,
            scene: None,
        })
    }

    /// Continues the dataset in `from`, writing its new shards and manifest into `dir` instead
    /// (a partial folder the caller moves into place once the run succeeds).
    pub fn continue_in(from: &Path, dir: &Path) -> Result<DatasetWriter> {
        let mut w = Self::append(from)?;
        w.dir = dir.to_path_buf();
        Ok(w)
    }

    /// The manifest as written so far.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The dataset directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Starts the next scene; returns its id and split (`force` overrides the split rule).
    pub fn begin_scene(&mut self, force: Option<Split>) -> Result<(u32, Split)> {
        if self.scene.is_some() {
            return Err(Error::invalid(
                "dataset",
                "begin_scene while a scene is open",
            ));
        }
        let id = self.manifest.next_scene_id();
        let split = force.unwrap_or_else(|| split_for_scene(id, self.manifest.test_fraction));
        self.scene = Some((id, split));
        Ok((id, split))
    }

    /// Adds a sample of the open scene; a full shard is written out.
    pub fn push(&mut self, sample: &Sample) -> Result<()> {
        let (id, _) = self
            .scene
            .ok_or_else(|| Error::invalid("dataset", "push outside a scene"))?;
        if sample.scene != id {
            return Err(Error::invalid(
                "dataset sample",
                format!("scene {} pushed while scene {id} is open", sample.scene),
            ));
        }
        self.buffer.push(sample)?;
        if self.buffer.len() >= self.manifest.shard_size {
            self.flush()?;
        }
        Ok(())
    }

    fn flush(&mut self) -> Result<()> {
        let Some((id, split)) = self.scene else {
            return Ok(());
        };
        if self.buffer.is_empty() {
            return Ok(());
        }
        let k = self
            .manifest
            .shards
            .iter()
            .filter(|s| s.split == split)
            .count();
        let file = format!("{}_{k:05}.npz", split.name());
        self.buffer.write(&self.dir.join(&file))?;
        let (good, bad) = self.buffer.class_counts();
        let c = ClassCounts {
            good: good as u64,
            bad: bad as u64,
        };
        self.manifest.shards.push(ShardEntry {
            file,
            split,
            scene: id,
            samples: c,
        });
        let t = match split {
            Split::Train => &mut self.manifest.counts.train,
            Split::Test => &mut self.manifest.counts.test,
        };
        t.good += c.good;
        t.bad += c.bad;
        self.manifest.write(&self.dir)?;
        self.buffer = Shard::new(self.manifest.points_per_sample, self.manifest.normals);
        Ok(())
    }

    /// Writes the scene's last shard and records `entry` (its id and split are filled in).
    pub fn end_scene(&mut self, mut entry: SceneEntry) -> Result<()> {
        let (id, split) = self
            .scene
            .ok_or_else(|| Error::invalid("dataset", "end_scene without begin_scene"))?;
        self.flush()?;
        entry.id = id;
        entry.split = Some(split);
        self.manifest.scenes.push(entry);
        self.manifest.write(&self.dir)?;
        self.scene = None;
        Ok(())
    }

    /// Closes the writer and returns the final manifest.
    pub fn finish(mut self) -> Result<Manifest> {
        self.flush()?;
        self.manifest.write(&self.dir)?;
        Ok(self.manifest)
    }
}
