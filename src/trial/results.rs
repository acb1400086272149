//! Trial results: the attempt log, SR / CR / PT, per-object and per-category tallies,
//! `results.json` and `results.md`.

use crate::error::{Error, Result};
use crate::trial::judge::Verdict;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// One attempt's record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Attempt {
    /// Set (single) or round (clutter) index.
    pub round: usize,
    /// Attempt index within the round.
    pub index: usize,
    /// Object the attempt was about (single) or that was grasped (clutter), by name.
    pub object: Option<String>,
    /// Its category.
    pub category: Option<String>,
    /// The judge's verdict.
    pub verdict: Verdict,
    /// Preparation time, image to chosen grasp (s).
    pub pt_s: f64,
    /// Seed of the scene the attempt ran on (simulation; `None` on a real cell).
    pub scene_seed: Option<u64>,
    /// The chosen grasp (`None`: no feasible grasp, the paper's ✗).
    pub grasp: Option<ChosenGrasp>,
    /// The target's pose `T_world_object` (row-major 4×4) when the view was planned
    /// (simulation: the object the attempt was about, or the one the fingers closed on).
    #[serde(rename = "T_world_target")]
    pub target_pose: Option<[[f32; 4]; 4]>,
}

/// The grasp an attempt executed, as the planner chose it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChosenGrasp {
    /// `T_world_grasp` as a row-major 4×4.
    #[serde(rename = "T_world_grasp")]
    pub pose: [[f32; 4]; 4],
    /// Opening width between the fingers (m), before the approach margin.
    pub width: f32,
    /// The planner's score.
    pub score: f32,
    /// Its place in the planner's ranking (0 = best).
    pub rank: usize,
}

/// Success counts for a group (object or category).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Tally {
    /// Attempts made.
    pub attempts: usize,
    /// Successes.
    pub successes: usize,
}

impl Tally {
    /// Success rate (0 when there were no attempts).
    pub fn rate(&self) -> f64 {
        if self.attempts == 0 {
            0.0
        } else {
            self.successes as f64 / self.attempts as f64
        }
    }
}

/// Results of an experiment (`results.json`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Results {
    /// `single` or `clutter`.
    pub mode: String,
    /// Planner name.
    pub planner: String,
    /// Seed.
    pub seed: u64,
    /// Success rate: successes / attempts.
    pub sr: f64,
    /// Completion rate (clutter; VGN's declutter rate): objects removed / objects placed.
    pub cr: Option<f64>,
    /// Success rate by VGN's weaker test (after the lift the fingers still touch an object),
    /// where the trial judged it (`vgn`); an attempt that never reached the lift fails it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weak_sr: Option<f64>,
    /// Preparation time mean and 95th percentile (s).
    pub pt_s: PtStats,
    /// Attempts made.
    pub attempts: usize,
    /// Successes.
    pub successes: usize,
    /// Per object name.
    pub per_object: BTreeMap<String, Tally>,
    /// Per category.
    pub per_category: BTreeMap<String, Tally>,
    /// Failure reasons and their counts.
    pub failures: BTreeMap<String, usize>,
    /// Clutter: how the rounds ended (`cleared`, `attempt_limit`, `no_grasp`, `view_clear`)
    /// and their counts.
    pub round_ends: BTreeMap<String, usize>,
    /// What the run was started with beyond the settings (scene, model, robot file, rounds).
    pub run: serde_json::Value,
    /// The resolved settings of the run (planner, approach, executor, protocol, cell), so the
    /// results file alone reproduces it.
    pub settings: serde_json::Value,
    /// Every attempt.
    pub log: Vec<Attempt>,
}

impl Results {
    /// Reads `DIR/results.json` as a trial writes it.
    pub fn load(dir: &Path) -> Result<Results> {
        let path = dir.join(RESULTS_JSON);
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        crate::json::from_str(&text, &path)
    }
}

/// Name of a trial's results file in its output directory.
pub const RESULTS_JSON: &str = "results.json";

/// Mean and p95 of the preparation time.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PtStats {
    /// Mean (s).
    pub mean: f64,
    /// 95th percentile (s).
    pub p95: f64,
}

/// SR, CR, PT and the tallies of an attempt log.
pub fn summarise(
    mode: &str,
    planner: &str,
    seed: u64,
    log: Vec<Attempt>,
    cr: Option<f64>,
) -> Results {
    let mut per_object: BTreeMap<String, Tally> = BTreeMap::new();
    let mut per_category: BTreeMap<String, Tally> = BTreeMap::new();
    let mut failures: BTreeMap<String, usize> = BTreeMap::new();
    let mut pts: Vec<f64> = vec![];
    for a in &log {
        if let Some(o) = &a.object {
            let t = per_object.entry(o.clone()).or_default();
            t.attempts += 1;
            t.successes += a.verdict.success as usize;
        }
        if let Some(c) = &a.category {
            let t = per_category.entry(c.clone()).or_default();
            t.attempts += 1;
            t.successes += a.verdict.success as usize;
        }
        if let Some(f) = a.verdict.failure {
            *failures
                .entry(
                    serde_json::to_value(f)
                        .ok()
                        .and_then(|v| v.as_str().map(String::from))
                        .unwrap_or_default(),
                )
                .or_default() += 1;
        }
        pts.push(a.pt_s);
    }
    pts.sort_by(f64::total_cmp);
    let pt_s = if pts.is_empty() {
        PtStats::default()
    } else {
        PtStats {
            mean: pts.iter().sum::<f64>() / pts.len() as f64,
            p95: pts[((pts.len() as f64 * 0.95).ceil() as usize).clamp(1, pts.len()) - 1],
        }
    };
    let successes = log.iter().filter(|a| a.verdict.success).count();
    let attempts = log.len();
    let weak_sr = log.iter().any(|a| a.verdict.weak.is_some()).then(|| {
        let n = log.iter().filter(|a| a.verdict.weak == Some(true)).count();
        n as f64 / attempts as f64
    });
    Results {
        mode: mode.into(),
        planner: planner.into(),
        seed,
        sr: if attempts == 0 {
            0.0
        } else {
            successes as f64 / attempts as f64
        },
        cr,
        weak_sr,
        pt_s,
        attempts,
        successes,
        per_object,
        per_category,
        failures,
        round_ends: BTreeMap::new(),
        run: serde_json::Value::Null,
        settings: serde_json::Value::Null,
        log,
    }
}

/// The results as a Markdown table in the form of the paper's Tables 1 and 3.
pub fn results_markdown(r: &Results) -> String {
    let pct = |x: f64| format!("{:.1}%", 100.0 * x);
    let mut s = String::new();
    if r.mode == "single" {
        s += "| Model | Fruit | Box | Column | Avg |\n|---|---|---|---|---|\n";
        let cat = |c: &str| {
            r.per_category
                .get(c)
                .map(|t| pct(t.rate()))
                .unwrap_or_else(|| "–".into())
        };
        s += &format!(
            "| {} | {} | {} | {} | {} |\n",
            r.planner,
            cat("fruit"),
            cat("box"),
            cat("column"),
            pct(r.sr)
        );
    } else if r.mode == "vgn" {
        s += "| Model | GSR | DR | GSR, VGN's test | PT mean | PT p95 |\n|---|---|---|---|---|---|\n";
        s += &format!(
            "| {} | {} | {} | {} | {:.2} s | {:.2} s |\n",
            r.planner,
            pct(r.sr),
            r.cr.map(pct).unwrap_or_else(|| "–".into()),
            r.weak_sr.map(pct).unwrap_or_else(|| "–".into()),
            r.pt_s.mean,
            r.pt_s.p95
        );
    } else {
        s += "| Model | SR | CR | PT mean | PT p95 |\n|---|---|---|---|---|\n";
        s += &format!(
            "| {} | {} | {} | {:.2} s | {:.2} s |\n",
            r.planner,
            pct(r.sr),
            r.cr.map(pct).unwrap_or_else(|| "–".into()),
            r.pt_s.mean,
            r.pt_s.p95
        );
    }
    s += &format!(
        "\n{} attempts, {} successes, seed {}.",
        r.attempts, r.successes, r.seed
    );
    for (label, counts) in [("Failures", &r.failures), ("Rounds ended", &r.round_ends)] {
        if !counts.is_empty() {
            let list: Vec<String> = counts.iter().map(|(k, v)| format!("{k} {v}")).collect();
            s += &format!(" {label}: {}.", list.join(", "));
        }
    }
    s.push('\n');
    s
}

/// Writes `results.json` and `results.md` into `dir` (atomically).
pub fn write_results(dir: &Path, results: &Results) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io(dir, e))?;
    let json = serde_json::to_string_pretty(results)
        .map_err(|e| Error::invalid("results", e.to_string()))?;
    crate::error::write_atomic(&dir.join("results.json"), json.as_bytes())?;
    crate::error::write_atomic(
        &dir.join("results.md"),
        results_markdown(results).as_bytes(),
    )
}
