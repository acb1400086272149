//! `ssgrasp train`: trains a grasp-quality classifier on dataset shards, keeps the best model,
//! a resumable checkpoint, `metrics.json` and `curves.png`.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use clap::Args;

use crate::learn::job::TrainJob;
use crate::learn::report;
use crate::learn::{Arch, Progress, TrainOptions};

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
    /// Continue from FILE.ckpt (same network and data): the same weights and metrics as an
    /// uninterrupted run; without a checkpoint yet, training starts at epoch 1.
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

impl TrainArgs {
    /// The training job these arguments describe.
    pub fn job(&self) -> anyhow::Result<TrainJob> {
        Ok(TrainJob {
            data: self.data.clone(),
            arch: self.model.parse::<Arch>()?,
            preset: self.preset.clone(),
            tnet: self.tnet,
            out: self.out.clone(),
            options: TrainOptions {
                epochs: self.epochs,
                batch_size: self.batch_size,
                lr: self.lr,
                seed: self.seed,
                class_balance: !self.no_balance,
                augment: !self.no_augment,
                ..TrainOptions::default()
            },
            resume: self.resume,
            val_fraction: self.val_fraction,
            max_train: self.max_train,
        })
    }
}

/// Runs `ssgrasp train`.
pub fn run(a: &TrainArgs) -> anyhow::Result<()> {
    train(&a.job()?, a.quiet)
}

/// Runs a training job with a progress bar (none with `quiet`) and prints where it wrote.
pub(super) fn train(job: &TrainJob, quiet: bool) -> anyhow::Result<()> {
    let prepared = job.prepare()?;
    eprintln!("{}", prepared.summary());
    let mut bar = Bar::new(quiet);
    let t = prepared.train(&mut |p| bar.show(p))?;
    println!(
        "best epoch {} of {} ({:.0} s this run)\n{}",
        t.best_epoch,
        t.epochs,
        t.seconds,
        report::metrics_text(&t.best)
    );
    let [model, ckpt, metrics, curves] = &t.files;
    println!(
        "wrote {}, {}, {}, {}",
        model.display(),
        ckpt.display(),
        metrics.display(),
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
            Progress::Resumed(0) => {
                let _ = writeln!(err, "no checkpoint yet: starting at epoch 1");
            }
            Progress::Resumed(n) => {
                let _ = writeln!(err, "resuming after epoch {n}");
            }
        }
    }
}
