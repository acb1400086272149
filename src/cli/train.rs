//! `ssgrasp train`: trains a grasp-quality classifier on dataset shards, keeps the best model,
//! a resumable checkpoint, `metrics.json` and `curves.png`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::dataset::Split;
use crate::learn::report::{self, SplitSummary, TrainMetrics};
use crate::learn::{self, Arch, ModelSpec, Progress, TrainFiles, TrainOptions};

/// Arguments of `ssgrasp train`.
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Dataset directory (manifest.json + .npz shards).
    #[arg(long)]
    pub data: PathBuf,
    /// Architecture: pointnet, pointnet2 or gpd.
    #[arg(long, default_value = "pointnet")]
    pub model: String,
    /// Model file to write (best validation accuracy); the checkpoint goes to FILE.ckpt,
    /// metrics.json and curves.png beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Epochs (with --resume: the total to reach).
    #[arg(long, default_value_t = 20)]
    pub epochs: usize,
    /// Seed of the initial weights, shuffling, dropout and augmentation.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Width preset: paper, cpu (trains on two cores) or tiny.
    #[arg(long, default_value = "cpu")]
    pub preset: String,
    /// PointNet only: learn the 3×3 input transform (T-Net).
    #[arg(long)]
    pub tnet: bool,
    /// Crops per training step.
    #[arg(long, default_value_t = 32)]
    pub batch_size: usize,
    /// Peak learning rate (Adam; warm-up then cosine decay to 1e-5).
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f64,
    /// Continue from FILE.ckpt (same network and data).
    #[arg(long)]
    pub resume: bool,
    /// Validate on this fraction of the training scenes instead of the test split.
    #[arg(long, default_value_t = 0.0)]
    pub val_fraction: f64,
    /// Train on at most this many crops (a seeded random subset), for quick runs.
    #[arg(long)]
    pub max_train: Option<usize>,
    /// No mirror augmentation.
    #[arg(long)]
    pub no_augment: bool,
    /// No class-balanced loss weights.
    #[arg(long)]
    pub no_balance: bool,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `ssgrasp train`.
pub fn run(a: &TrainArgs) -> anyhow::Result<()> {
    learn::tune_allocator();
    let arch: Arch = a.model.parse()?;
    let spec = ModelSpec::preset(arch, &a.preset, a.tnet)?;
    let mut train = learn::data::load_split(&a.data, Split::Train)?;
    if let Some(max) = a.max_train.filter(|&m| m < train.len()) {
        let mut idx: Vec<usize> = (0..train.len()).collect();
        crate::rng::Rng::new(a.seed ^ 0x5eed).shuffle(&mut idx);
        idx.truncate(max);
        idx.sort_unstable();
        train = train.subset(&idx);
    }
    let (train, val, source) = if a.val_fraction > 0.0 {
        let (t, v) = train.split_by_scene(a.val_fraction, a.seed);
        let src = format!("{:.0}% of the training scenes", a.val_fraction * 100.0);
        (t, v, src)
    } else {
        let v = learn::data::load_split(&a.data, Split::Test)?;
        (train, v, "the test split (held-out scenes)".to_string())
    };
    let opts = TrainOptions {
        epochs: a.epochs,
        batch_size: a.batch_size,
        lr: a.lr,
        seed: a.seed,
        class_balance: !a.no_balance,
        augment: !a.no_augment,
        ..TrainOptions::default()
    };
    let files = TrainFiles::beside(&a.out);
    let dir = a
        .out
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .map_or_else(|| PathBuf::from("."), PathBuf::from);
    let (ts, vs) = (SplitSummary::of(&train), SplitSummary::of(&val));
    eprintln!(
        "{arch} ({} preset{}): train {} crops ({} good, {} bad, {} scenes); validation {} crops ({} scenes, {source})",
        a.preset,
        if a.tnet { ", T-Net" } else { "" },
        ts.samples,
        ts.good,
        ts.bad,
        ts.scenes,
        vs.samples,
        vs.scenes
    );
    let mut bar = Bar::new(a.quiet);
    let report = learn::train(
        &spec,
        &train,
        &val,
        &opts,
        Some(&files),
        a.resume,
        &mut |p| bar.show(p),
    )?;
    let m = TrainMetrics {
        model: arch.to_string(),
        spec: &spec,
        options: &opts,
        validation_source: source,
        train: ts,
        validation: vs,
        epochs: &report.history,
        best_epoch: report.best_epoch,
        final_metrics: &report.best,
        train_seconds: report.seconds,
    };
    let metrics_path = dir.join("metrics.json");
    let json = serde_json::to_string_pretty(&m)?;
    crate::error::write_atomic(&metrics_path, json.as_bytes())?;
    let curves = dir.join("curves.png");
    report::write_curves(&curves, &report.history)?;
    println!(
        "best epoch {} of {} ({:.0} s this run)\n{}",
        report.best_epoch,
        report.history.len(),
        report.seconds,
        report::metrics_text(&report.best)
    );
    println!(
        "wrote {}, {}, {}, {}",
        a.out.display(),
        files.checkpoint.display(),
        metrics_path.display(),
        curves.display()
    );
    Ok(())
}

/// A one-line progress bar on stderr, a summary line per epoch.
struct Bar {
    quiet: bool,
    last: Option<Instant>,
    epoch_start: Instant,
}

impl Bar {
    fn new(quiet: bool) -> Self {
        Bar {
            quiet,
            last: None,
            epoch_start: Instant::now(),
        }
    }

    fn show(&mut self, p: &Progress) {
        let mut err = std::io::stderr();
        match p {
            Progress::Step {
                epoch,
                epochs,
                step,
                steps,
                loss,
                accuracy,
            } => {
                if *step == 1 {
                    self.epoch_start = Instant::now();
                }
                let now = Instant::now();
                if self.quiet
                    || (step < steps
                        && self
                            .last
                            .is_some_and(|t| now.duration_since(t).as_millis() < 200))
                {
                    return;
                }
                self.last = Some(now);
                let width = 24;
                let done = width * step / (*steps).max(1);
                let el = self.epoch_start.elapsed().as_secs_f64();
                let eta = el / *step as f64 * (steps - step) as f64;
                let _ = write!(
                    err,
                    "\repoch {epoch:>3}/{epochs} [{}{}] {step:>5}/{steps} loss {loss:.4} acc {accuracy:.3} {el:>5.0}s eta {eta:>4.0}s ",
                    "#".repeat(done),
                    "-".repeat(width - done)
                );
                let _ = err.flush();
            }
            Progress::Epoch(e) => {
                let _ = writeln!(
                    err,
                    "\repoch {:>3}: train loss {:.4} acc {:.4} | val loss {:.4} acc {:.4} auc {} | lr {:.1e} | {:.0} s{}",
                    e.epoch,
                    e.train_loss,
                    e.train_accuracy,
                    e.val_loss,
                    e.val_accuracy,
                    e.val_roc_auc.map_or("n/a".into(), |a| format!("{a:.4}")),
                    e.lr,
                    e.seconds,
                    " ".repeat(20)
                );
            }
            Progress::Resumed(n) => {
                let _ = writeln!(err, "resuming after epoch {n}");
            }
        }
    }
}
