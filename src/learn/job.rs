//! A training run as one call, as `ssgrasp train` makes it: the dataset's splits, the network,
//! the best model with its checkpoint, `metrics.json` and `curves.png` beside it.

use crate::dataset::Split;
use crate::error::{write_atomic, Error, Result};
use crate::learn::report::{self, SplitSummary, TrainMetrics};
use crate::learn::{self, data, Arch, Metrics, ModelSpec, Progress, Samples};
use crate::learn::{TrainFiles, TrainOptions, TrainReport};
use crate::outputs::OutLock;
use crate::rng::Rng;
use std::path::{Path, PathBuf};

/// What to train, on what, into which file.
#[derive(Clone, Debug)]
pub struct TrainJob {
    /// Dataset directory (manifest.json + .npz shards).
    pub data: PathBuf,
    /// Architecture.
    pub arch: Arch,
    /// Width preset: paper, cpu or tiny.
    pub preset: String,
    /// PointNet only: learn the 3×3 input transform (T-Net).
    pub tnet: bool,
    /// Model file (best validation accuracy); checkpoint, metrics and curves go beside it.
    pub out: PathBuf,
    /// Optimiser, schedule, epochs, seed and augmentation.
    pub options: TrainOptions,
    /// Continue from the checkpoint (same network and data); without one yet (a run killed in
    /// its first epoch) training starts at epoch 1.
    pub resume: bool,
    /// Validate on this fraction of the training scenes instead of the test split.
    pub val_fraction: f64,
    /// Train on at most this many crops (a seeded random subset).
    pub max_train: Option<usize>,
}

/// A job with its data loaded, ready to train.
pub struct Prepared<'a> {
    job: &'a TrainJob,
    spec: ModelSpec,
    train: Samples,
    val: Samples,
    source: String,
}

/// What a finished training run wrote and reached.
#[derive(Clone, Debug)]
pub struct Trained {
    /// Validation metrics of the kept model.
    pub best: Metrics,
    /// Epoch (1-based) of the kept model.
    pub best_epoch: usize,
    /// Epochs in the history (including a resumed run's earlier ones).
    pub epochs: usize,
    /// Training seconds of this run.
    pub seconds: f64,
    /// The model, checkpoint, metrics.json and curves.png written.
    pub files: [PathBuf; 4],
}

/// Reads the kept model's validation metrics from the `metrics.json` beside a model file.
pub fn final_metrics(model: &Path) -> Result<Metrics> {
    #[derive(serde::Deserialize)]
    struct File {
        final_metrics: Metrics,
    }
    let path = model.with_file_name("metrics.json");
    let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
    let f: File = crate::json::from_str(&text, &path)?;
    Ok(f.final_metrics)
}

impl TrainJob {
    /// A fresh run of the CPU preset for `epochs` from `seed`, validated on the test split.
    pub fn cpu(data: PathBuf, arch: Arch, out: PathBuf, epochs: usize, seed: u64) -> Self {
        TrainJob {
            data,
            arch,
            preset: "cpu".into(),
            tnet: false,
            out,
            options: TrainOptions {
                epochs,
                seed,
                ..TrainOptions::default()
            },
            resume: false,
            val_fraction: 0.0,
            max_train: None,
        }
    }

    /// Loads the splits (the seeded subset, the validation source) and the network spec.
    pub fn prepare(&self) -> Result<Prepared<'_>> {
        learn::tune_allocator();
        let spec = ModelSpec::preset(self.arch, &self.preset, self.tnet)?;
        let seed = self.options.seed;
        let mut train = data::load_split(&self.data, Split::Train)?;
        if let Some(max) = self.max_train.filter(|&m| m < train.len()) {
            let mut idx: Vec<usize> = (0..train.len()).collect();
            Rng::new(seed ^ 0x5eed).shuffle(&mut idx);
            idx.truncate(max);
            idx.sort_unstable();
            train = train.subset(&idx);
        }
        let (train, val, source) = if self.val_fraction > 0.0 {
            let (t, v) = train.split_by_scene(self.val_fraction, seed);
            let src = format!("{:.0}% of the training scenes", self.val_fraction * 100.0);
            (t, v, src)
        } else {
            let v = data::load_split(&self.data, Split::Test)?;
            (train, v, "the test split (held-out scenes)".to_string())
        };
        Ok(Prepared {
            job: self,
            spec,
            train,
            val,
            source,
        })
    }
}

impl Prepared<'_> {
    /// One line naming the network and the splits.
    pub fn summary(&self) -> String {
        let (ts, vs) = (SplitSummary::of(&self.train), SplitSummary::of(&self.val));
        format!(
            "{} ({} preset{}): train {} crops ({} good, {} bad, {} scenes); validation {} crops ({} scenes, {})",
            self.job.arch,
            self.job.preset,
            if self.job.tnet { ", T-Net" } else { "" },
            ts.samples,
            ts.good,
            ts.bad,
            ts.scenes,
            vs.samples,
            vs.scenes,
            self.source
        )
    }

    /// Trains, keeps the best model and writes `metrics.json` and `curves.png` beside it.
    pub fn train(self, progress: &mut dyn FnMut(&Progress)) -> Result<Trained> {
        let job = self.job;
        let _lock = OutLock::acquire(&job.out, "train")?;
        let files = TrainFiles {
            gripper: crate::dataset::manifest::Manifest::load(&job.data)?
                .config
                .get("gripper")
                .cloned(),
            ..TrainFiles::beside(&job.out)
        };
        // A run killed before its first checkpoint has nothing to continue: it starts over.
        let resume = job.resume && files.checkpoint.exists();
        if job.resume && !resume {
            progress(&Progress::Resumed(0));
        }
        let report: TrainReport = learn::train(
            &self.spec,
            &self.train,
            &self.val,
            &job.options,
            Some(&files),
            resume,
            progress,
        )?;
        let dir = job
            .out
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), PathBuf::from);
        let m = TrainMetrics {
            model: job.arch.to_string(),
            spec: &self.spec,
            options: &job.options,
            validation_source: self.source.clone(),
            train: SplitSummary::of(&self.train),
            validation: SplitSummary::of(&self.val),
            epochs: &report.history,
            best_epoch: report.best_epoch,
            final_metrics: &report.best,
            train_seconds: report.seconds,
        };
        let metrics_path = dir.join("metrics.json");
        let json = serde_json::to_string_pretty(&m)
            .map_err(|e| Error::invalid("metrics.json", e.to_string()))?;
        write_atomic(&metrics_path, json.as_bytes())?;
        let curves = dir.join("curves.png");
        report::write_curves(&curves, &report.history)?;
        Ok(Trained {
            best: report.best,
            best_epoch: report.best_epoch,
            epochs: report.history.len(),
            seconds: report.seconds,
            files: [files.model, files.checkpoint, metrics_path, curves],
        })
    }
}
