//! `ssgrasp eval`: scores a split of a dataset with a trained classifier, prints and writes the
//! metrics (accuracy, precision, recall, ROC-AUC, confusion matrix).

use std::path::PathBuf;
use std::time::Instant;

use clap::Args;
use serde::Serialize;

use crate::dataset::Split;
use crate::learn::report::{self, SplitSummary};
use crate::learn::{self, Classifier, Metrics, ModelSpec};

/// Arguments of `ssgrasp eval`.
#[derive(Debug, Args)]
pub struct EvalArgs {
    /// Dataset directory (manifest.json + .npz shards).
    #[arg(long)]
    pub data: PathBuf,
    /// Model file written by `ssgrasp train` (a checkpoint works too).
    #[arg(long)]
    pub model: PathBuf,
    /// Which split: test or train.
    #[arg(long, default_value = "test")]
    pub split: String,
    /// Predict good when P(good) ≥ this.
    #[arg(long, default_value_t = 0.5)]
    pub threshold: f32,
    /// Metrics JSON to write (default: eval_SPLIT.json beside the model).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Scoring threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Serialize)]
struct EvalReport<'a> {
    model_file: String,
    model: String,
    spec: &'a ModelSpec,
    data: String,
    split: &'a str,
    summary: SplitSummary,
    metrics: &'a Metrics,
    seconds: f64,
    crops_per_second: f64,
}

/// Runs `ssgrasp eval`.
pub fn run(a: &EvalArgs) -> anyhow::Result<()> {
    learn::tune_allocator();
    let split = match a.split.as_str() {
        "test" => Split::Test,
        "train" => Split::Train,
        s => anyhow::bail!("--split {s:?}: expected test or train"),
    };
    let mut clf = Classifier::load(&a.model)?;
    if let Some(t) = a.threads {
        clf = clf.with_threads(t);
    }
    let data = learn::data::load_split(&a.data, split)?;
    let t = Instant::now();
    let scores = clf.score_samples(&data)?;
    let secs = t.elapsed().as_secs_f64();
    let m = learn::evaluate(&scores, &data.labels, a.threshold);
    println!(
        "{} on {} ({} split): {:.0} crops/s\n{}",
        clf.spec().arch(),
        a.data.display(),
        split.name(),
        data.len() as f64 / secs,
        report::metrics_text(&m)
    );
    let out = a.out.clone().unwrap_or_else(|| {
        a.model
            .parent()
            .filter(|p| !p.as_os_str().is_empty())
            .map_or_else(|| PathBuf::from("."), PathBuf::from)
            .join(format!("eval_{}.json", split.name()))
    });
    let r = EvalReport {
        model_file: a.model.display().to_string(),
        model: clf.spec().arch().to_string(),
        spec: clf.spec(),
        data: a.data.display().to_string(),
        split: split.name(),
        summary: SplitSummary::of(&data),
        metrics: &m,
        seconds: secs,
        crops_per_second: data.len() as f64 / secs,
    };
    crate::error::write_atomic(&out, serde_json::to_string_pretty(&r)?.as_bytes())?;
    println!("wrote {}", out.display());
    Ok(())
}
