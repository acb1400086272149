//! Figures over several seeds of one trial: mean ± sample standard deviation of each run's
//! success rate, completion (declutter) rate and VGN-test rate, and the pooled planning time,
//! as VGN and its successors report their benchmark.

use crate::trial::results::Results;
use serde::Serialize;

/// Mean and sample standard deviation over runs (std 0 for one run).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Sample standard deviation (n − 1).
    pub std: f64,
}

impl MeanStd {
    /// Over `xs` (`None` when empty).
    pub fn of(xs: &[f64]) -> Option<MeanStd> {
        if xs.is_empty() {
            return None;
        }
        let n = xs.len() as f64;
        let mean = xs.iter().sum::<f64>() / n;
        let std = if xs.len() < 2 {
            0.0
        } else {
            (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt()
        };
        Some(MeanStd { mean, std })
    }
}

/// One trial's figures over its seeds.
#[derive(Clone, Debug, Serialize)]
pub struct SeedSummary {
    /// Protocol (`single`, `clutter`, `vgn`).
    pub mode: String,
    /// Planner.
    pub planner: String,
    /// The runs' seeds, in order.
    pub seeds: Vec<u64>,
    /// Attempts and successes, summed.
    pub attempts: usize,
    /// Successes, summed.
    pub successes: usize,
    /// Success rate per run.
    pub sr: MeanStd,
    /// Completion (declutter) rate per run, where every run has one.
    pub cr: Option<MeanStd>,
    /// VGN-test success rate per run, where every run has one.
    pub weak_sr: Option<MeanStd>,
    /// Planning time over all attempts: mean (s).
    pub pt_mean_s: f64,
    /// Planning time: the largest of the runs' 95th percentiles (s).
    pub pt_p95_s: f64,
}

/// The runs' figures (all of one mode and planner), or an error naming the first that differs.
pub fn over_seeds(runs: &[Results]) -> std::result::Result<SeedSummary, String> {
    let first = runs.first().ok_or("no runs given")?;
    for r in runs {
        if r.mode != first.mode || r.planner != first.planner {
            return Err(format!(
                "seed {} is a {} trial of planner {}, seed {} a {} trial of {}: summarise one \
                 trial at a time",
                first.seed, first.mode, first.planner, r.seed, r.mode, r.planner
            ));
        }
    }
    let all =
        |f: &dyn Fn(&Results) -> Option<f64>| -> Option<Vec<f64>> { runs.iter().map(f).collect() };
    let attempts: usize = runs.iter().map(|r| r.attempts).sum();
    let pt_sum: f64 = runs.iter().map(|r| r.pt_s.mean * r.attempts as f64).sum();
    Ok(SeedSummary {
        mode: first.mode.clone(),
        planner: first.planner.clone(),
        seeds: runs.iter().map(|r| r.seed).collect(),
        attempts,
        successes: runs.iter().map(|r| r.successes).sum(),
        sr: MeanStd::of(&runs.iter().map(|r| r.sr).collect::<Vec<_>>()).expect("non-empty"),
        cr: all(&|r| r.cr).and_then(|v| MeanStd::of(&v)),
        weak_sr: all(&|r| r.weak_sr).and_then(|v| MeanStd::of(&v)),
        pt_mean_s: if attempts == 0 {
            0.0
        } else {
            pt_sum / attempts as f64
        },
        pt_p95_s: runs.iter().map(|r| r.pt_s.p95).fold(0.0, f64::max),
    })
}

/// The summary as one Markdown table row with its header.
pub fn summary_markdown(s: &SeedSummary) -> String {
    let pct = |m: Option<MeanStd>| {
        m.map_or("–".to_string(), |m| {
            format!("{:.1} ± {:.1} %", 100.0 * m.mean, 100.0 * m.std)
        })
    };
    let (sr, cr) = if s.mode == "vgn" {
        ("GSR", "DR")
    } else {
        ("SR", "CR")
    };
    format!(
        "| Model | {sr} | {cr} | {sr}, VGN's test | PT mean | PT p95 | attempts | seeds |\n\
         |---|---|---|---|---|---|---|---|\n\
         | {} | {} | {} | {} | {:.2} s | {:.2} s | {} ({} successes) | {} |\n",
        s.planner,
        pct(Some(s.sr)),
        pct(s.cr),
        pct(s.weak_sr),
        s.pt_mean_s,
        s.pt_p95_s,
        s.attempts,
        s.successes,
        s.seeds
            .iter()
            .map(|x| x.to_string())
            .collect::<Vec<_>>()
            .join(", ")
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(seed: u64, sr: f64, cr: f64) -> Results {
        Results {
            mode: "vgn".into(),
            planner: "p".into(),
            seed,
            sr,
            cr: Some(cr),
            attempts: 10,
            successes: (sr * 10.0) as usize,
            ..Default::default()
        }
    }

    #[test]
    fn mean_and_sample_std_over_seeds() {
        let s = over_seeds(&[run(1, 0.8, 0.9), run(2, 0.6, 0.7)]).unwrap();
        assert!((s.sr.mean - 0.7).abs() < 1e-12);
        // Sample std of {0.8, 0.6}: 0.1414…
        assert!((s.sr.std - 0.02f64.sqrt()).abs() < 1e-12, "{:?}", s.sr);
        assert!((s.cr.unwrap().mean - 0.8).abs() < 1e-12);
        assert_eq!(s.weak_sr, None);
        assert_eq!((s.attempts, s.successes), (20, 14));
        assert!(summary_markdown(&s).contains("70.0 ± 14.1 %"));
    }

    #[test]
    fn runs_of_different_trials_are_refused() {
        let mut b = run(2, 0.5, 0.5);
        b.planner = "q".into();
        let e = over_seeds(&[run(1, 0.5, 0.5), b]).unwrap_err();
        assert!(e.contains("planner p") && e.contains(" q"), "{e}");
        assert!(over_seeds(&[]).is_err());
    }
}
