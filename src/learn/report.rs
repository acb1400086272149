//! Training and evaluation reports: `metrics.json` content and `curves.png`.

use std::path::Path;

use serde::Serialize;

use super::metrics::Metrics;
use super::model::ModelSpec;
use super::plot::{self, Panel, Series};
use super::samples::Samples;
use super::train::{EpochStats, TrainOptions};
use crate::Result;

/// Size and balance of a split, for reports.
#[derive(Clone, Debug, Serialize)]
pub struct SplitSummary {
    /// Crops.
    pub samples: usize,
    /// Good crops.
    pub good: usize,
    /// Bad crops.
    pub bad: usize,
    /// Distinct scenes.
    pub scenes: usize,
}

impl SplitSummary {
    /// Counts of `s`.
    pub fn of(s: &Samples) -> Self {
        let [bad, good] = s.class_counts();
        let mut sc = s.scenes.clone();
        sc.sort_unstable();
        sc.dedup();
        SplitSummary {
            samples: s.len(),
            good,
            bad,
            scenes: sc.len(),
        }
    }
}

/// The content of a training run's `metrics.json`.
#[derive(Clone, Debug, Serialize)]
pub struct TrainMetrics<'a> {
    /// Architecture name.
    pub model: String,
    /// The network.
    pub spec: &'a ModelSpec,
    /// Hyper-parameters.
    pub options: &'a TrainOptions,
    /// Where validation data came from.
    pub validation_source: String,
    /// Training split.
    pub train: SplitSummary,
    /// Validation split.
    pub validation: SplitSummary,
    /// Per epoch: losses, accuracies, learning rate, time.
    pub epochs: &'a [EpochStats],
    /// Epoch of the kept (best) model.
    pub best_epoch: usize,
    /// Validation metrics of the kept model.
    pub final_metrics: &'a Metrics,
    /// Training wall time of this run (s).
    pub train_seconds: f64,
}

/// Draws loss and accuracy against epoch into a PNG (two panels).
pub fn write_curves(path: &Path, history: &[EpochStats]) -> Result<()> {
    let xs = |f: &dyn Fn(&EpochStats) -> f64| -> Vec<(f64, f64)> {
        history.iter().map(|e| (e.epoch as f64, f(e))).collect()
    };
    let blue = [31, 119, 180];
    let orange = [255, 127, 14];
    let loss = Panel {
        title: "loss".into(),
        x_label: "epoch".into(),
        series: vec![
            Series {
                name: "train".into(),
                color: blue,
                points: xs(&|e| e.train_loss),
            },
            Series {
                name: "validation".into(),
                color: orange,
                points: xs(&|e| e.val_loss),
            },
        ],
        y_range: None,
        integer_x: true,
        legend_bottom: false,
    };
    let lo = history
        .iter()
        .flat_map(|e| [e.train_accuracy, e.val_accuracy])
        .fold(1.0f64, f64::min);
    let acc = Panel {
        title: "accuracy".into(),
        x_label: "epoch".into(),
        series: vec![
            Series {
                name: "train".into(),
                color: blue,
                points: xs(&|e| e.train_accuracy),
            },
            Series {
                name: "validation".into(),
                color: orange,
                points: xs(&|e| e.val_accuracy),
            },
        ],
        y_range: Some(((lo * 10.0).floor() / 10.0, 1.0)),
        integer_x: true,
        legend_bottom: true,
    };
    plot::write_png(path, &[loss, acc], 480, 360)
}

/// A short human-readable summary of metrics (several lines).
pub fn metrics_text(m: &Metrics) -> String {
    let c = &m.confusion;
    format!(
        "crops {}  accuracy {:.4}  precision {:.4}  recall {:.4}  ROC-AUC {}  loss {:.4}\n\
         confusion (rows true, cols predicted, threshold {}):\n\
         \x20          bad    good\n\
         \x20 bad  {:>7} {:>7}\n\
         \x20 good {:>7} {:>7}",
        m.n,
        m.accuracy,
        m.precision,
        m.recall,
        m.roc_auc.map_or("n/a".into(), |a| format!("{a:.4}")),
        m.loss,
        m.threshold,
        c.tn,
        c.fp,
        c.fn_,
        c.tp
    )
}
