//! Binary classification metrics: accuracy, precision, recall, ROC-AUC, confusion matrix.

use serde::{Deserialize, Serialize};

/// Counts at a decision threshold (positive = good grasp, label 1).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Good grasps predicted good.
    pub tp: usize,
    /// Bad grasps predicted good.
    pub fp: usize,
    /// Bad grasps predicted bad.
    pub tn: usize,
    /// Good grasps predicted bad.
    #[serde(rename = "fn")]
    pub fn_: usize,
}

impl Confusion {
    /// As rows = true label (bad, good), columns = predicted (bad, good).
    pub fn matrix(&self) -> [[usize; 2]; 2] {
        [[self.tn, self.fp], [self.fn_, self.tp]]
    }
}

/// Metrics of P(good) scores against labels.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Metrics {
    /// Number of crops.
    pub n: usize,
    /// Fraction classified correctly at the threshold.
    pub accuracy: f64,
    /// tp / (tp + fp); 0 when nothing is predicted good.
    pub precision: f64,
    /// tp / (tp + fn); 0 when there are no good grasps.
    pub recall: f64,
    /// Area under the ROC curve (ties count half); `None` if one class is missing.
    pub roc_auc: Option<f64>,
    /// Mean cross-entropy of the scores (natural log).
    pub loss: f64,
    /// Decision threshold on P(good).
    pub threshold: f32,
    /// Counts at the threshold.
    pub confusion: Confusion,
    /// Rows = true (bad, good), columns = predicted (bad, good).
    pub confusion_matrix: [[usize; 2]; 2],
}

/// Metrics of `scores` (P(good)) against `labels` (0/1), predicting good when score ≥ `threshold`.
pub fn evaluate(scores: &[f32], labels: &[u8], threshold: f32) -> Metrics {
    assert_eq!(scores.len(), labels.len(), "one score per label");
    let mut c = Confusion::default();
    let mut loss = 0.0f64;
    for (&s, &l) in scores.iter().zip(labels) {
        let pred = s >= threshold;
        match (l == 1, pred) {
            (true, true) => c.tp += 1,
            (true, false) => c.fn_ += 1,
            (false, true) => c.fp += 1,
            (false, false) => c.tn += 1,
        }
        let p = if l == 1 { s } else { 1.0 - s } as f64;
        loss -= p.clamp(1e-7, 1.0).ln();
    }
    let n = scores.len();
    let ratio = |a: usize, b: usize| if b == 0 { 0.0 } else { a as f64 / b as f64 };
    Metrics {
        n,
        accuracy: ratio(c.tp + c.tn, n),
        precision: ratio(c.tp, c.tp + c.fp),
        recall: ratio(c.tp, c.tp + c.fn_),
        roc_auc: roc_auc(scores, labels),
        loss: if n == 0 { 0.0 } else { loss / n as f64 },
        threshold,
        confusion: c,
        confusion_matrix: c.matrix(),
    }
}

/// ROC-AUC by the rank-sum (Mann–Whitney) formula, average ranks for ties.
pub fn roc_auc(scores: &[f32], labels: &[u8]) -> Option<f64> {
    let pos = labels.iter().filter(|&&l| l == 1).count();
    let neg = labels.len() - pos;
    if pos == 0 || neg == 0 {
        return None;
    }
    let mut idx: Vec<usize> = (0..scores.len()).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    let mut rank_sum = 0.0f64;
    let mut i = 0;
    while i < idx.len() {
        let mut j = i;
        while j + 1 < idx.len() && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let avg = (i + j) as f64 / 2.0 + 1.0;
        rank_sum += idx[i..=j].iter().filter(|&&k| labels[k] == 1).count() as f64 * avg;
        i = j + 1;
    }
    let p = pos as f64;
    Some((rank_sum - p * (p + 1.0) / 2.0) / (p * neg as f64))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_values() {
        let m = evaluate(&[0.9, 0.8, 0.3, 0.6, 0.1], &[1, 1, 1, 0, 0], 0.5);
        assert_eq!(
            m.confusion,
            Confusion {
                tp: 2,
                fp: 1,
                tn: 1,
                fn_: 1
            }
        );
        assert!((m.accuracy - 0.6).abs() < 1e-12);
        assert!((m.precision - 2.0 / 3.0).abs() < 1e-12);
        assert!((m.recall - 2.0 / 3.0).abs() < 1e-12);
        // Pairs (pos, neg): 0.9>0.6, 0.9>0.1, 0.8>0.6, 0.8>0.1, 0.3<0.6, 0.3>0.1 → 5/6.
        assert!((m.roc_auc.unwrap() - 5.0 / 6.0).abs() < 1e-12);
        assert_eq!(roc_auc(&[0.5, 0.5], &[1, 0]), Some(0.5));
        assert_eq!(roc_auc(&[0.5], &[1]), None);
    }
}
