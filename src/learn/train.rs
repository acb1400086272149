//! Training: Adam with warm-up + cosine learning rate, class-balanced cross-entropy, validation
//! on held-out scenes every epoch, best model kept, resumable checkpoints.

use std::borrow::Cow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::prelude::*;
use burn::tensor::activation::log_softmax;
use burn::tensor::Bytes;
use serde::{Deserialize, Serialize};

use super::file::{self, FileKind, Header};
use super::infer::Classifier;
use super::metrics::{evaluate, Metrics};
use super::model::{featurize, Input, ModelSpec, Net};
use super::samples::Samples;
use crate::rng::Rng;
use crate::{Error, Result};

/// Training hyper-parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainOptions {
    /// Passes over the training set.
    pub epochs: usize,
    /// Crops per step.
    pub batch_size: usize,
    /// Peak learning rate (after warm-up).
    pub lr: f64,
    /// Final learning rate of the cosine schedule.
    pub lr_min: f64,
    /// Linear warm-up steps.
    pub warmup_steps: usize,
    /// L2 weight decay of Adam.
    pub weight_decay: f32,
    /// Seed of the initial weights, the shuffling, dropout and augmentation.
    pub seed: u64,
    /// Weight the loss by inverse class frequency.
    pub class_balance: bool,
    /// Random mirror images y → −y and z → −z (symmetries of the parallel gripper).
    pub augment: bool,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            epochs: 20,
            batch_size: 32,
            lr: 1e-3,
            lr_min: 1e-5,
            warmup_steps: 100,
            weight_decay: 1e-5,
            seed: 0,
            class_balance: true,
            augment: true,
        }
    }
}

impl TrainOptions {
    /// The learning rate at global step `step` of `total`.
    pub fn lr_at(&self, step: usize, total: usize) -> f64 {
        let warm = self.warmup_steps.min(total / 5);
        if step < warm {
            return self.lr * (step + 1) as f64 / warm as f64;
        }
        let t = (step - warm) as f64 / (total - warm).max(1) as f64;
        self.lr_min + (self.lr - self.lr_min) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
    }
}

/// What happened in one epoch.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// 1-based epoch number.
    pub epoch: usize,
    /// Mean (class-weighted) training loss.
    pub train_loss: f64,
    /// Training accuracy during the epoch (dropout and batch statistics on).
    pub train_accuracy: f64,
    /// Validation cross-entropy.
    pub val_loss: f64,
    /// Validation accuracy (threshold 0.5).
    pub val_accuracy: f64,
    /// Validation ROC-AUC.
    pub val_roc_auc: Option<f64>,
    /// Learning rate at the end of the epoch.
    pub lr: f64,
    /// Wall time of the epoch including validation.
    pub seconds: f64,
}

/// Progress reported during training.
#[derive(Clone, Debug)]
pub enum Progress {
    /// After each step: running loss and accuracy of the epoch so far.
    Step {
        /// 1-based epoch.
        epoch: usize,
        /// Total epochs.
        epochs: usize,
        /// Steps done in this epoch.
        step: usize,
        /// Steps per epoch.
        steps: usize,
        /// Running mean loss.
        loss: f64,
        /// Running accuracy.
        accuracy: f64,
    },
    /// After each epoch's validation.
    Epoch(EpochStats),
    /// Training continues from a checkpoint after this many epochs (0: `--resume` found no
    /// checkpoint yet and starts at epoch 1).
    Resumed(usize),
}

/// Where training writes: the best model and the resumable last checkpoint.
#[derive(Clone, Debug)]
pub struct TrainFiles {
    /// Best-so-far model (by validation accuracy).
    pub model: PathBuf,
    /// Last epoch's checkpoint (network + optimizer + history).
    pub checkpoint: PathBuf,
    /// The gripper the training data was labelled and cropped for (the dataset manifest's
    /// `config.gripper`), recorded in the model so a planner for another gripper refuses it.
    pub gripper: Option<serde_json::Value>,
}

impl TrainFiles {
    /// `out` and `out` + `.ckpt`.
    pub fn beside(out: &Path) -> Self {
        let mut c = out.as_os_str().to_owned();
        c.push(".ckpt");
        TrainFiles {
            model: out.to_path_buf(),
            checkpoint: PathBuf::from(c),
            gripper: None,
        }
    }
}

/// The result of a training run.
#[derive(Clone, Debug)]
pub struct TrainReport {
    /// Per-epoch statistics (including epochs of earlier runs when resumed).
    pub history: Vec<EpochStats>,
    /// 1-based epoch of the best validation accuracy.
    pub best_epoch: usize,
    /// Validation metrics of the best network.
    pub best: Metrics,
    /// The best network, in validation mode.
    pub net: Net,
    /// Seconds spent training in this run.
    pub seconds: f64,
}

/// Checkpoint state kept in the header's info.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub(super) struct CheckpointState {
    options: TrainOptions,
    history: Vec<EpochStats>,
    best_epoch: usize,
    best: Option<Metrics>,
}

/// Trains a network for `spec` on `train`, validating on `val` each epoch. With `files`, keeps
/// the best model and a checkpoint per epoch; with `resume`, continues from that checkpoint
/// (the spec must match; `opts.epochs` may extend the run).
pub fn train(
    spec: &ModelSpec,
    train: &Samples,
    val: &Samples,
    opts: &TrainOptions,
    files: Option<&TrainFiles>,
    resume: bool,
    progress: &mut dyn FnMut(&Progress),
) -> Result<TrainReport> {
    spec.check()?;
    for (name, s) in [("training", train), ("validation", val)] {
        if s.is_empty() {
            return Err(Error::invalid("data", format!("the {name} split is empty")));
        }
        if s.num_points != spec.num_points {
            return Err(Error::invalid(
                "data",
                format!(
                    "{name} crops have {} points, the model takes {}",
                    s.num_points, spec.num_points
                ),
            ));
        }
    }
    let (train, val) = match spec.needs_normals() {
        true => (super::normals::ensure(train), super::normals::ensure(val)),
        false => (Cow::Borrowed(train), Cow::Borrowed(val)),
    };
    let (train, val) = (train.as_ref(), val.as_ref());
    if opts.batch_size < 2 {
        return Err(Error::invalid("batch size", "batch norm needs at least 2"));
    }
    let train_n = train.len();
    let counts = train.class_counts();
    if counts[0] == 0 || counts[1] == 0 {
        return Err(Error::invalid(
            "data",
            format!(
                "the training split has {} bad and {} good crops; both classes are needed",
                counts[0], counts[1]
            ),
        ));
    }
    let weights = if opts.class_balance {
        [
            train_n as f32 / (2.0 * counts[0] as f32),
            train_n as f32 / (2.0 * counts[1] as f32),
        ]
    } else {
        [1.0, 1.0]
    };

    let dev = super::cpu().autodiff();
    let adam = AdamConfig::new().with_weight_decay(
        (opts.weight_decay > 0.0).then(|| WeightDecayConfig::new(opts.weight_decay)),
    );
    let mut optim: ModuleOptimizer = adam.init();
    let mut net = Net::new(spec, opts.seed, &dev);
    let mut state = CheckpointState {
        options: opts.clone(),
        history: Vec::new(),
        best_epoch: 0,
        best: None,
    };
    if resume {
        let files = files.ok_or_else(|| Error::invalid("resume", "no checkpoint path given"))?;
        let (n, o, s) = read_checkpoint(&files.checkpoint, spec, &dev)?;
        net = n;
        optim = optim
            .from_bytes(Bytes::from_bytes_vec(o))
            .map_err(|e| Error::parse(&files.checkpoint, format!("optimizer: {e}")))?;
        state.history = s.history;
        state.best_epoch = s.best_epoch;
        state.best = s.best;
        progress(&Progress::Resumed(state.history.len()));
    }

    let steps_per_epoch = train_n / opts.batch_size + usize::from(train_n % opts.batch_size >= 2);
    let total_steps = steps_per_epoch * opts.epochs;
    let start = Instant::now();
    let root = Rng::new(opts.seed);
    let mut best_net = None;
    for epoch in state.history.len() + 1..=opts.epochs {
        let t0 = Instant::now();
        let mut rng = root.fork(epoch as u64);
        // The backend's random stream (dropout) is seeded per epoch, not once per run: a run
        // resumed after epoch k then draws the same masks in epoch k + 1 as an uninterrupted one.
        dev.seed(rng.fork(0x000d_20b0).next_u64());
        let mut order: Vec<usize> = (0..train_n).collect();
        rng.shuffle(&mut order);
        let (mut loss_sum, mut weight_sum, mut correct, mut seen) = (0.0f64, 0.0f64, 0usize, 0);
        let mut lr = opts.lr;
        // The optimizer takes the network by value; a clone would keep the old weights alive
        // and make Adam copy instead of updating in place.
        let mut cur = Some(net);
        for_each_batch(
            spec,
            train,
            &order,
            opts,
            &mut rng,
            &dev,
            |step, batch, x| {
                lr = opts.lr_at((epoch - 1) * steps_per_epoch + step, total_steps);
                let n = cur.take().expect("the network is put back after each step");
                let logits = n.forward(x);
                let (loss, wsum) = weighted_ce(logits.clone(), &batch.labels, weights, &dev);
                let l = loss.clone().into_scalar::<f32>() as f64;
                if !l.is_finite() {
                    return Err(Error::invalid(
                        "training",
                        format!("loss became {l} at epoch {epoch} step {step}; try a lower --lr"),
                    ));
                }
                let grads = GradientsParams::from_grads(loss.backward(), &n);
                cur = Some(optim.step(lr, n, grads));
                let pred = logits
                    .detach()
                    .inner()
                    .argmax(1)
                    .try_into_vec_as::<i64>()
                    .map_err(|e| Error::invalid("logits", format!("{e:?}")))?;
                correct += pred
                    .iter()
                    .zip(&batch.labels)
                    .filter(|(p, l)| **p == **l as i64)
                    .count();
                seen += batch.len();
                loss_sum += l * wsum;
                weight_sum += wsum;
                progress(&Progress::Step {
                    epoch,
                    epochs: opts.epochs,
                    step: step + 1,
                    steps: steps_per_epoch,
                    loss: loss_sum / weight_sum,
                    accuracy: correct as f64 / seen as f64,
                });
                Ok(())
            },
        )?;
        net = cur.expect("the network is put back after each step");
        let m = validate(spec, &net, val)?;
        let stats = EpochStats {
            epoch,
            train_loss: loss_sum / weight_sum.max(1e-12),
            train_accuracy: correct as f64 / seen.max(1) as f64,
            val_loss: m.loss,
            val_accuracy: m.accuracy,
            val_roc_auc: m.roc_auc,
            lr,
            seconds: t0.elapsed().as_secs_f64(),
        };
        state.history.push(stats.clone());
        let better = state.best.as_ref().is_none_or(|b| {
            m.accuracy > b.accuracy || (m.accuracy == b.accuracy && m.loss < b.loss)
        });
        if better {
            state.best_epoch = epoch;
            state.best = Some(m.clone());
            let valid = net.valid();
            if let Some(f) = files {
                let mut info = serde_json::json!({
                    "epoch": epoch,
                    "validation": m,
                    "options": opts,
                });
                if let Some(g) = &f.gripper {
                    info["gripper"] = g.clone();
                }
                file::save_model(&f.model, spec, &valid, info)?;
            }
            best_net = Some(valid);
        }
        if let Some(f) = files {
            write_checkpoint(&f.checkpoint, spec, &net, &optim, &state)?;
        }
        progress(&Progress::Epoch(stats));
    }
    let best = state
        .best
        .clone()
        .ok_or_else(|| Error::invalid("training", "no epoch was run (epochs = 0?)"))?;
    let net = match (best_net, files) {
        (Some(n), _) => n,
        // Resumed after the last epoch: the best model is the file.
        (None, Some(f)) => file::load_model(&f.model, &super::cpu())?.1,
        (None, None) => net.valid(),
    };
    Ok(TrainReport {
        history: state.history,
        best_epoch: state.best_epoch,
        best,
        net,
        seconds: start.elapsed().as_secs_f64(),
    })
}

/// Batches that train ahead of the step using them: the data pipeline (subset, mirror,
/// featurize) runs on a second thread while the network computes.
const AHEAD: usize = 2;

/// One step's crops (the subset `idx` of `train`, mirrored when augmenting, drawing from `rng`)
/// and the network input made of them.
fn batch(
    spec: &ModelSpec,
    train: &Samples,
    idx: &[usize],
    opts: &TrainOptions,
    rng: &mut Rng,
    dev: &Device,
) -> Result<(Samples, Input)> {
    let mut batch = train.subset(idx);
    if opts.augment {
        mirror(&mut batch, rng);
    }
    let x = featurize(spec, &batch.points, batch.normals.as_deref(), dev)?;
    Ok((batch, x))
}

/// Calls `f(step, crops, input)` for each batch of `order` (chunks of the batch size; a last
/// chunk of one crop is skipped, batch norm needs two) in order, the batches made by [`batch`]
/// in that order on a second thread up to [`AHEAD`] steps ahead: the same batches, random draws
/// and order as making each one before its step. Stops at the first error.
fn for_each_batch(
    spec: &ModelSpec,
    train: &Samples,
    order: &[usize],
    opts: &TrainOptions,
    rng: &mut Rng,
    dev: &Device,
    mut f: impl FnMut(usize, Samples, Input) -> Result<()>,
) -> Result<()> {
    std::thread::scope(|s| {
        let (tx, rx) = std::sync::mpsc::sync_channel(AHEAD);
        s.spawn(move || {
            for (step, idx) in order.chunks(opts.batch_size).enumerate() {
                if idx.len() < 2 {
                    continue;
                }
                let b = batch(spec, train, idx, opts, rng, dev);
                // The receiver is gone when `f` failed: stop.
                if tx.send((step, b)).is_err() {
                    return;
                }
            }
        });
        for (step, b) in rx {
            let (crops, x) = b?;
            f(step, crops, x)?;
        }
        Ok(())
    })
}

/// Validation metrics of `net` on `val` (threshold 0.5).
pub fn validate(spec: &ModelSpec, net: &Net, val: &Samples) -> Result<Metrics> {
    let scores = Classifier::new(spec, net).score_samples(val)?;
    Ok(evaluate(&scores, &val.labels, 0.5))
}

/// Class-weighted mean cross-entropy (weights normalised like PyTorch's) and the weight sum.
fn weighted_ce(logits: Tensor<2>, labels: &[u8], w: [f32; 2], dev: &Device) -> (Tensor<1>, f64) {
    let b = labels.len();
    let mask: Vec<f32> = labels
        .iter()
        .flat_map(|&l| if l == 1 { [0.0, w[1]] } else { [w[0], 0.0] })
        .collect();
    let wsum: f32 = labels.iter().map(|&l| w[l as usize]).sum();
    let mask = Tensor::<2>::from_data(TensorData::new(mask, [b, 2]), dev);
    let loss = log_softmax(logits, 1)
        .mul(mask)
        .sum()
        .neg()
        .div_scalar(wsum);
    (loss, wsum as f64)
}

/// Mirrors each crop with probability ½ in y and ½ in z (normals too).
fn mirror(s: &mut Samples, rng: &mut Rng) {
    let n = s.num_points;
    for i in 0..s.len() {
        let fy = if rng.f32() < 0.5 { -1.0 } else { 1.0 };
        let fz = if rng.f32() < 0.5 { -1.0 } else { 1.0 };
        for p in &mut s.points[i * n..(i + 1) * n] {
            p[1] *= fy;
            p[2] *= fz;
        }
        if let Some(nr) = s.normals.as_mut() {
            for p in &mut nr[i * n..(i + 1) * n] {
                p[1] *= fy;
                p[2] *= fz;
            }
        }
    }
}

fn write_checkpoint(
    path: &Path,
    spec: &ModelSpec,
    net: &Net,
    optim: &ModuleOptimizer,
    state: &CheckpointState,
) -> Result<()> {
    let w = file::net_bytes(net)?;
    let o = optim
        .into_bytes()
        .map_err(|e| Error::invalid("optimizer state", e.to_string()))?;
    let header = Header {
        kind: FileKind::Checkpoint,
        spec: spec.clone(),
        info: serde_json::to_value(state).map_err(|e| Error::parse(path, e.to_string()))?,
    };
    file::write_container(path, &header, &[&w, &o])
}

pub(super) fn read_checkpoint(
    path: &Path,
    spec: &ModelSpec,
    dev: &Device,
) -> Result<(Net, Vec<u8>, CheckpointState)> {
    let (header, mut blobs) = file::read_container(path)?;
    if header.kind != FileKind::Checkpoint {
        return Err(Error::parse(
            path,
            "is a model file, not a training checkpoint (a model cannot be resumed)",
        ));
    }
    if blobs.len() != 2 {
        return Err(Error::parse(
            path,
            format!(
                "a training checkpoint holds 2 blobs (weights, optimizer), this one {}",
                blobs.len()
            ),
        ));
    }
    if header.spec != *spec {
        return Err(Error::parse(
            path,
            format!(
                "checkpoint is of another network: it holds {} {:?}, this run asks for {} {:?}",
                header.spec.arch(),
                header.spec,
                spec.arch(),
                spec
            ),
        ));
    }
    let state: CheckpointState = serde_json::from_value(header.info)
        .map_err(|e| Error::parse(path, format!("checkpoint state: {e}")))?;
    let o = blobs.pop().unwrap();
    let net = file::net_from_bytes(path, spec, blobs.pop().unwrap(), dev)?;
    Ok((net, o, state))
}

#[cfg(test)]
mod pipeline_tests {
    use super::*;
    use crate::learn::synthetic;

    /// The prefetching pipeline hands the steps the batches, in the order and with the mirror
    /// draws, of making each batch right before its step; the random stream ends in the same
    /// state (a seeded run is the same run).
    #[test]
    fn prefetched_batches_are_the_sequential_ones() {
        let spec = ModelSpec::preset(super::super::Arch::PointNet, "tiny", false).unwrap();
        let train = synthetic::grasp_crops(45, 16, 3, 7);
        let spec = ModelSpec {
            num_points: 16,
            ..spec
        };
        let opts = TrainOptions {
            batch_size: 4,
            ..TrainOptions::default()
        };
        let dev = super::super::cpu().autodiff();
        let mut order: Vec<usize> = (0..train.len()).collect();
        Rng::new(5).shuffle(&mut order);
        // 45 = 11 × 4 + 1: the last single crop is skipped.
        let mut rng = Rng::new(9);
        let mut want = Vec::new();
        for (step, idx) in order.chunks(opts.batch_size).enumerate() {
            if idx.len() >= 2 {
                let (b, x) = batch(&spec, &train, idx, &opts, &mut rng, &dev).unwrap();
                want.push((step, b, input_values(x)));
            }
        }
        let mut rng2 = Rng::new(9);
        let mut got = Vec::new();
        for_each_batch(
            &spec,
            &train,
            &order,
            &opts,
            &mut rng2,
            &dev,
            |step, b, x| {
                got.push((step, b, input_values(x)));
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(got.len(), 11);
        assert_eq!(got, want);
        assert_eq!(rng.next_u64(), rng2.next_u64());
        // A failing step stops the pipeline and is the result.
        let mut rng3 = Rng::new(9);
        let mut steps = 0;
        let r = for_each_batch(&spec, &train, &order, &opts, &mut rng3, &dev, |_, _, _| {
            steps += 1;
            Err(Error::invalid("step", "stop"))
        });
        assert!(r.is_err());
        assert_eq!(steps, 1);
    }

    fn input_values(x: Input) -> Vec<f32> {
        match x {
            Input::Points(t) => t.to_data().try_to_vec::<f32>().unwrap(),
            _ => unreachable!("PointNet input"),
        }
    }
}
