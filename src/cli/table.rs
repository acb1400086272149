//! `ssgrasp table`: the paper's comparison in one command — two datasets (self-supervised and
//! labelled on the simulator's true surfaces), PointNet / PointNet++ / GPD trained on each, the
//! no-learning baseline, the same single-target and clutter protocol and seeds for all, and one
//! `results.md` in the form of the paper's Tables 1 and 3. Finished steps are kept, so an
//! interrupted run continues where it stopped.

use super::collect::print_progress;
use super::train::train;
use super::trial::print_attempt;
use crate::dataset::MANIFEST;
use crate::jobs::{CollectJob, TrialJob, COLLECT_REPORT, DATASET};
use crate::learn::job::{final_metrics, TrainJob};
use crate::learn::Arch;
use crate::outputs::{remove_own, OutLock};
use crate::trial::protocol::Mode;
use crate::trial::results::{Results, RESULTS_JSON};
use crate::viz::Recorder;
use anyhow::{bail, Context};
use clap::Args;
use serde_json::Value;
use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `ssgrasp table`.
#[derive(Debug, Args)]
pub struct TableArgs {
    /// Output directory (data_*/, models/, trials/, results.md, results.json).
    #[arg(long, default_value = "out/table")]
    pub out: PathBuf,
    /// Samples per dataset.
    #[arg(long, default_value_t = 3000)]
    pub samples: u64,
    /// Views per arrangement while collecting.
    #[arg(long, default_value_t = 10)]
    pub views: usize,
    /// Training epochs per model.
    #[arg(long, default_value_t = 4)]
    pub epochs: usize,
    /// Classifiers to compare (comma-separated: pointnet, pointnet2, gpd).
    #[arg(long, value_delimiter = ',', default_value = "pointnet,pointnet2,gpd")]
    pub models: Vec<String>,
    /// Clutter rounds per planner (the paper: 20); `--rounds 0 --sets 0` prepares the datasets
    /// and models only.
    #[arg(long, default_value_t = 4)]
    pub rounds: usize,
    /// Single-target sets per planner, each 9 objects × `--attempts` (the paper: 5 × 4).
    #[arg(long, default_value_t = 1)]
    pub sets: usize,
    /// Attempts per object per single-target set.
    #[arg(long, default_value_t = 4)]
    pub attempts: usize,
    /// Seed of the datasets, the training and the trials (the same for every planner).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Seed of the trials (default: `--seed`).
    #[arg(long)]
    pub trial_seed: Option<u64>,
    /// Redo every step instead of keeping finished ones.
    #[arg(long)]
    pub fresh: bool,
    /// Settings for the collection and trial steps (`--config FILE`, `--set key=value`).
    #[command(flatten)]
    pub settings: super::settings::SettingsArgs,
}

/// The two label sources of the comparison.
const DATASETS: [(&str, &str); 2] = [
    ("self", "self-supervised (reconstruction)"),
    ("truth", "true object surfaces"),
];

/// One planner of the comparison: a trained model (dataset + architecture) or the baseline.
struct Planner {
    /// Directory name under trials/.
    key: String,
    /// Classifier label for the table.
    method: String,
    /// Label source for the table.
    data: String,
    /// Model file, or `None` for the geometric baseline.
    model: Option<PathBuf>,
}

/// Runs `ssgrasp table`.
pub fn run(a: &TableArgs) -> anyhow::Result<()> {
    for m in &a.models {
        if !matches!(m.as_str(), "pointnet" | "pointnet2" | "gpd") {
            bail!("--models: unknown model {m:?} (pointnet, pointnet2, gpd)");
        }
    }
    let t0 = std::time::Instant::now();
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let _lock = OutLock::acquire(&a.out, "table")?;
    let path = |p: &str| a.out.join(p);
    let arg = |p: &str| path(p).display().to_string();
    let trial_seed = a.trial_seed.unwrap_or(a.seed);
    let settings = a.settings.load()?;
    let no_rec = Recorder::disabled();

    // 1. The two datasets, from the same seed (the same arrangements and pushes).
    for (data, _) in DATASETS {
        let dir = format!("data_{data}");
        if !a.fresh && path(&dir).join(COLLECT_REPORT).exists() {
            eprintln!("keeping {} (collect_report.json present)", arg(&dir));
            continue;
        }
        if a.fresh {
            remove_own(&path(&dir), &DATASET)?;
        }
        eprintln!("\n== collect {dir}: {} samples", a.samples);
        CollectJob {
            scene: "pile".into(),
            samples: a.samples,
            seed: a.seed,
            views: a.views,
            pushes: 3,
            shard: (0, 1),
            resume: path(&dir).join(MANIFEST).exists(),
            truth_labels: data == "truth",
            robot: "sim".into(),
            settings: settings.clone(),
        }
        .run(&path(&dir), &no_rec, &mut print_progress(Instant::now()))?;
    }

    // 2. Every classifier on every dataset.
    let mut planners = vec![];
    for (data, data_label) in DATASETS {
        for m in &a.models {
            let key = format!("{data}_{m}");
            let model = path("models").join(&key).join("model.bpk");
            let metrics = model.with_file_name("metrics.json");
            if a.fresh || !(model.exists() && metrics.exists()) {
                eprintln!("\n== train {key}");
                let job = TrainJob {
                    resume: !a.fresh && model.with_extension("bpk.ckpt").exists(),
                    ..TrainJob::cpu(
                        path(&format!("data_{data}")),
                        m.parse::<Arch>()?,
                        model.clone(),
                        a.epochs,
                        a.seed,
                    )
                };
                train(&job, true)?;
            } else {
                eprintln!("keeping {}", model.display());
            }
            planners.push(Planner {
                key,
                method: method_name(m).into(),
                data: data_label.into(),
                model: Some(model),
            });
        }
    }
    planners.push(Planner {
        key: "geometric".into(),
        method: "no learning (geometric antipodal score)".into(),
        data: "—".into(),
        model: None,
    });

    if a.rounds == 0 && a.sets == 0 {
        eprintln!(
            "\n--rounds 0 --sets 0: datasets and models are ready in {}; no trials run",
            a.out.display()
        );
        return Ok(());
    }

    // 3. The same protocol and seeds for every planner.
    let modes: Vec<(Mode, usize)> = [(Mode::Single, a.sets), (Mode::Clutter, a.rounds)]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .collect();
    for p in &planners {
        for (mode, n) in &modes {
            let dir = path("trials").join(format!("{}_{}", p.key, mode.name()));
            if !a.fresh && dir.join(RESULTS_JSON).exists() {
                eprintln!("keeping {}", dir.display());
                continue;
            }
            eprintln!("\n== trial {}", dir.display());
            let mut settings = settings.clone();
            settings.protocol.attempts_per_object = a.attempts;
            TrialJob {
                mode: *mode,
                rounds: *n,
                seed: trial_seed,
                scene: None,
                model: p.model.clone(),
                robot: "sim".into(),
                settings,
            }
            .run(&dir, &no_rec, &mut print_attempt)?;
        }
    }

    // 4. The table.
    let (md, json) = summarise(a, &planners, &modes, trial_seed)?;
    crate::error::write_atomic(&path("results.md"), md.as_bytes())?;
    crate::error::write_atomic(
        &path("results.json"),
        serde_json::to_string_pretty(&json)?.as_bytes(),
    )?;
    println!("\n{md}");
    println!(
        "table finished in {:.0} s; {}",
        t0.elapsed().as_secs_f64(),
        arg("results.md")
    );
    Ok(())
}

fn method_name(m: &str) -> &'static str {
    match m {
        "pointnet" => "PointNet",
        "pointnet2" => "PointNet++",
        _ => "GPD (3-channel CNN)",
    }
}

fn pct(v: Option<f64>) -> String {
    v.map_or("—".into(), |x| format!("{:.1} %", 100.0 * x))
}

/// `results.md` and `results.json` from the finished steps' files.
fn summarise(
    a: &TableArgs,
    planners: &[Planner],
    modes: &[(Mode, usize)],
    trial_seed: u64,
) -> anyhow::Result<(String, Value)> {
    let mut md = String::new();
    let mut rows = vec![];
    writeln!(
        md,
        "# ssgrasp comparison (simulation, unknown `test` objects)\n\n\
         Datasets: {} samples each, collection seed {}, {} views per arrangement. Training: CPU \
         preset, {} epochs, seed {}. Trials: seed {}; single target {} set(s) × 9 objects × {} \
         attempts; clutter {} round(s) × 6 objects, ≤ 10 attempts each.\n\
         Regenerate: `ssgrasp table --out {} --samples {} --views {} --epochs {} --models {} \
         --rounds {} --sets {} --attempts {} --seed {}{}`\n",
        a.samples,
        a.seed,
        a.views,
        a.epochs,
        a.seed,
        trial_seed,
        a.sets,
        a.attempts,
        a.rounds,
        a.out.display(),
        a.samples,
        a.views,
        a.epochs,
        a.models.join(","),
        a.rounds,
        a.sets,
        a.attempts,
        a.seed,
        a.trial_seed
            .map_or(String::new(), |t| format!(" --trial-seed {t}"))
    )?;
    writeln!(
        md,
        "| method | labels from | test accuracy | single SR | clutter SR | clutter CR | PT mean / p95 (s) |\n\
         |---|---|---|---|---|---|---|"
    )?;
    let mut categories = vec![];
    for p in planners {
        let acc = match &p.model {
            Some(m) => Some(final_metrics(m)?.accuracy),
            None => None,
        };
        let mut res: BTreeMap<Mode, Results> = BTreeMap::new();
        for (mode, _) in modes {
            let dir = a
                .out
                .join("trials")
                .join(format!("{}_{}", p.key, mode.name()));
            res.insert(*mode, Results::load(&dir)?);
        }
        let count = |mode: Mode| {
            res.get(&mode).map_or(String::new(), |r| {
                format!(" ({}/{})", r.successes, r.attempts)
            })
        };
        // PT over every attempt of both protocols, weighted by attempts.
        let (mut pt_sum, mut pt_n, mut p95) = (0.0, 0.0, f64::NAN);
        for r in res.values() {
            let n = r.attempts as f64;
            pt_sum += r.pt_s.mean * n;
            pt_n += n;
            p95 = p95.max(r.pt_s.p95);
        }
        writeln!(
            md,
            "| {} | {} | {} | {}{} | {}{} | {} | {:.2} / {:.2} |",
            p.method,
            p.data,
            pct(acc),
            pct(res.get(&Mode::Single).map(|r| r.sr)),
            count(Mode::Single),
            pct(res.get(&Mode::Clutter).map(|r| r.sr)),
            count(Mode::Clutter),
            pct(res.get(&Mode::Clutter).and_then(|r| r.cr)),
            if pt_n > 0.0 { pt_sum / pt_n } else { f64::NAN },
            p95
        )?;
        rows.push(serde_json::json!({
            "planner": p.key,
            "method": p.method,
            "labels": p.data,
            "model": p.model.as_ref().map(|m| m.display().to_string()),
            "test_accuracy": acc,
            "single": res.get(&Mode::Single).map(without_log).transpose()?,
            "clutter": res.get(&Mode::Clutter).map(without_log).transpose()?,
        }));
        categories.push((p, res));
    }
    // Table 3's form: success per category, both protocols pooled.
    writeln!(
        md,
        "\nSuccess by category (single + clutter attempts pooled):\n\n\
         | method | labels from | fruit | box | column |\n|---|---|---|---|---|"
    )?;
    for (p, res) in &categories {
        let mut cells = vec![];
        for cat in ["fruit", "box", "column"] {
            let (mut n, mut k) = (0, 0);
            for t in res.values().filter_map(|r| r.per_category.get(cat)) {
                n += t.attempts;
                k += t.successes;
            }
            cells.push(if n == 0 {
                "—".to_string()
            } else {
                format!("{:.1} % ({k}/{n})", 100.0 * k as f64 / n as f64)
            });
        }
        writeln!(md, "| {} | {} | {} |", p.method, p.data, cells.join(" | "))?;
    }
    let json = serde_json::json!({
        "samples": a.samples,
        "views": a.views,
        "epochs": a.epochs,
        "seed": a.seed,
        "trial_seed": trial_seed,
        "rounds": a.rounds,
        "sets": a.sets,
        "attempts": a.attempts,
        "rows": rows,
    });
    Ok((md, json))
}

/// A trial's results without the per-attempt log.
fn without_log(r: &Results) -> anyhow::Result<Value> {
    let mut v = serde_json::to_value(r)?;
    if let Some(o) = v.as_object_mut() {
        o.remove("log");
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trial::results::{write_results, PtStats, Tally};
    use std::path::Path;

    fn trial(sr: f64, n: usize, k: usize, pt: f64) -> Results {
        Results {
            sr,
            cr: Some(0.5),
            attempts: n,
            successes: k,
            pt_s: PtStats {
                mean: pt,
                p95: 2.0 * pt,
            },
            per_category: [(
                "box".to_string(),
                Tally {
                    attempts: n,
                    successes: k,
                },
            )]
            .into(),
            ..Default::default()
        }
    }

    #[test]
    fn the_table_reads_every_step_and_pools_categories() {
        let dir = std::env::temp_dir().join(format!("ssgrasp_table_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let a = TableArgs::try_parse_from_args(&dir);
        let model = dir.join("models/self_pointnet/model.bpk");
        std::fs::create_dir_all(model.parent().unwrap()).unwrap();
        let metrics = crate::learn::evaluate(&[0.9, 0.1, 0.8, 0.7], &[1, 0, 1, 0], 0.5);
        std::fs::write(
            model.with_file_name("metrics.json"),
            serde_json::to_string(&serde_json::json!({ "final_metrics": metrics })).unwrap(),
        )
        .unwrap();
        let planners = vec![
            Planner {
                key: "self_pointnet".into(),
                method: "PointNet".into(),
                data: "self".into(),
                model: Some(model),
            },
            Planner {
                key: "geometric".into(),
                method: "baseline".into(),
                data: "—".into(),
                model: None,
            },
        ];
        let modes = [(Mode::Single, 1), (Mode::Clutter, 2)];
        for p in ["self_pointnet", "geometric"] {
            let t = |m: &str| dir.join(format!("trials/{p}_{m}"));
            write_results(&t("single"), &trial(0.75, 4, 3, 1.0)).unwrap();
            write_results(&t("clutter"), &trial(0.5, 12, 6, 0.5)).unwrap();
        }
        let (md, json) = summarise(&a, &planners, &modes, 7).unwrap();
        assert!(
            md.contains("| PointNet | self | 75.0 % | 75.0 % (3/4) | 50.0 % (6/12) | 50.0 % | 0.62 / 2.00 |"),
            "{md}"
        );
        assert!(md.contains("| baseline | — | — |"), "{md}");
        // Categories pool both protocols: 9 of 16.
        assert!(md.contains("| 56.2 % (9/16) |"), "{md}");
        assert_eq!(json["trial_seed"], 7);
        assert_eq!(json["rows"][0]["single"]["successes"], 3);
        assert!(json["rows"][0]["single"].get("log").is_none());
        // A missing step is an error naming its file.
        std::fs::remove_file(dir.join("trials/geometric_clutter/results.json")).unwrap();
        let e = summarise(&a, &planners, &modes, 7).unwrap_err();
        assert!(format!("{e:#}").contains("geometric_clutter"), "{e:#}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    impl TableArgs {
        fn try_parse_from_args(out: &Path) -> TableArgs {
            use clap::Parser;
            #[derive(Parser)]
            struct W {
                #[command(flatten)]
                a: TableArgs,
            }
            W::try_parse_from(["t", "--out", out.to_str().unwrap()])
                .unwrap()
                .a
        }
    }
}
