//! `ssgrasp table`: the paper's comparison in one command — two datasets (self-supervised and
//! labelled on the simulator's true surfaces), PointNet / PointNet++ / GPD trained on each, the
//! no-learning baseline, the same single-target and clutter protocol and seeds for all, and one
//! `results.md` in the form of the paper's Tables 1 and 3. Finished steps are kept, so an
//! interrupted run continues where it stopped.

use super::demo::step;
use anyhow::{bail, Context};
use clap::Args;
use serde_json::Value;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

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

fn read_json(path: &Path) -> anyhow::Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn s(v: impl ToString) -> String {
    v.to_string()
}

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
    let path = |p: &str| a.out.join(p);
    let arg = |p: &str| path(p).display().to_string();
    let trial_seed = a.trial_seed.unwrap_or(a.seed);

    // 1. The two datasets, from the same seed (the same arrangements and pushes).
    for (data, _) in DATASETS {
        let dir = format!("data_{data}");
        if !a.fresh && path(&dir).join("collect_report.json").exists() {
            eprintln!("keeping {} (collect_report.json present)", arg(&dir));
            continue;
        }
        if a.fresh && path(&dir).exists() {
            std::fs::remove_dir_all(path(&dir))?;
        }
        let mut args = vec![
            s("collect"),
            s("--samples"),
            s(a.samples),
            s("--views"),
            s(a.views),
            s("--seed"),
            s(a.seed),
            s("--out"),
            arg(&dir),
        ];
        if data == "truth" {
            args.push(s("--truth-labels"));
        }
        args.extend(a.settings.to_args());
        if path(&dir).join("manifest.json").exists() {
            args.push(s("--resume"));
        }
        step(&args)?;
    }

    // 2. Every classifier on every dataset.
    let mut planners = vec![];
    for (data, data_label) in DATASETS {
        for m in &a.models {
            let key = format!("{data}_{m}");
            let model = path("models").join(&key).join("model.bpk");
            let metrics = model.with_file_name("metrics.json");
            if a.fresh || !(model.exists() && metrics.exists()) {
                let mut args = vec![
                    s("train"),
                    s("--data"),
                    arg(&format!("data_{data}")),
                    s("--model"),
                    m.clone(),
                    s("--preset"),
                    s("cpu"),
                    s("--epochs"),
                    s(a.epochs),
                    s("--seed"),
                    s(a.seed),
                    s("--out"),
                    model.display().to_string(),
                    s("--quiet"),
                ];
                if !a.fresh && model.with_extension("bpk.ckpt").exists() {
                    args.push(s("--resume"));
                }
                step(&args)?;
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
    let modes: Vec<(&str, usize)> = [("single", a.sets), ("clutter", a.rounds)]
        .into_iter()
        .filter(|(_, n)| *n > 0)
        .collect();
    for p in &planners {
        for (mode, n) in &modes {
            let dir = path("trials").join(format!("{}_{mode}", p.key));
            if !a.fresh && dir.join("results.json").exists() {
                eprintln!("keeping {}", dir.display());
                continue;
            }
            let mut args = vec![
                s("trial"),
                s("--mode"),
                s(mode),
                s("--rounds"),
                s(n),
                s("--attempts"),
                s(a.attempts),
                s("--seed"),
                s(trial_seed),
                s("--out"),
                dir.display().to_string(),
            ];
            if let Some(m) = &p.model {
                args.extend([s("--model"), m.display().to_string()]);
            }
            args.extend(a.settings.to_args());
            step(&args)?;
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

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

/// `results.md` and `results.json` from the finished steps' files.
fn summarise(
    a: &TableArgs,
    planners: &[Planner],
    modes: &[(&str, usize)],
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
        let metrics = match &p.model {
            Some(m) => Some(read_json(&m.with_file_name("metrics.json"))?),
            None => None,
        };
        let acc = metrics
            .as_ref()
            .and_then(|m| m.get("final_metrics"))
            .and_then(|f| num(f, "accuracy"));
        let mut res = serde_json::Map::new();
        for (mode, _) in modes {
            let r = read_json(
                &a.out
                    .join("trials")
                    .join(format!("{}_{mode}", p.key))
                    .join("results.json"),
            )?;
            res.insert(mode.to_string(), r);
        }
        let field = |mode: &str, key: &str| res.get(mode).and_then(|r| num(r, key));
        let count = |mode: &str| {
            res.get(mode).map_or(String::new(), |r| {
                format!(
                    " ({}/{})",
                    r.get("successes").and_then(Value::as_u64).unwrap_or(0),
                    r.get("attempts").and_then(Value::as_u64).unwrap_or(0)
                )
            })
        };
        // PT over every attempt of both protocols, weighted by attempts.
        let (mut pt_sum, mut pt_n, mut p95) = (0.0, 0.0, f64::NAN);
        for r in res.values() {
            let n = num(r, "attempts").unwrap_or(0.0);
            if let Some(pt) = r.get("pt_s") {
                pt_sum += num(pt, "mean").unwrap_or(0.0) * n;
                pt_n += n;
                p95 = p95.max(num(pt, "p95").unwrap_or(f64::NAN));
            }
        }
        writeln!(
            md,
            "| {} | {} | {} | {}{} | {}{} | {} | {:.2} / {:.2} |",
            p.method,
            p.data,
            pct(acc),
            pct(field("single", "sr")),
            count("single"),
            pct(field("clutter", "sr")),
            count("clutter"),
            pct(field("clutter", "cr")),
            if pt_n > 0.0 { pt_sum / pt_n } else { f64::NAN },
            p95
        )?;
        categories.push((p, res.clone()));
        rows.push(serde_json::json!({
            "planner": p.key,
            "method": p.method,
            "labels": p.data,
            "model": p.model.as_ref().map(|m| m.display().to_string()),
            "test_accuracy": acc,
            "single": res.get("single").map(strip_log),
            "clutter": res.get("clutter").map(strip_log),
        }));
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
            for r in res.values() {
                if let Some(t) = r.get("per_category").and_then(|c| c.get(cat)) {
                    n += t.get("attempts").and_then(Value::as_u64).unwrap_or(0);
                    k += t.get("successes").and_then(Value::as_u64).unwrap_or(0);
                }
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
fn strip_log(r: &Value) -> Value {
    let mut r = r.clone();
    if let Some(o) = r.as_object_mut() {
        o.remove("log");
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(path: &Path, v: &Value) {
        std::fs::create_dir_all(path.parent().unwrap()).unwrap();
        std::fs::write(path, serde_json::to_string(v).unwrap()).unwrap();
    }

    fn trial(sr: f64, n: u64, k: u64, pt: f64) -> Value {
        serde_json::json!({
            "sr": sr, "cr": 0.5, "attempts": n, "successes": k,
            "pt_s": {"mean": pt, "p95": 2.0 * pt},
            "per_category": {"box": {"attempts": n, "successes": k}},
            "log": [1, 2, 3]
        })
    }

    #[test]
    fn the_table_reads_every_step_and_pools_categories() {
        let dir = std::env::temp_dir().join(format!("ssgrasp_table_{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let a = TableArgs::try_parse_from_args(&dir);
        let model = dir.join("models/self_pointnet/model.bpk");
        write(
            &model.with_file_name("metrics.json"),
            &serde_json::json!({"final_metrics": {"accuracy": 0.9}}),
        );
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
        let modes = [("single", 1), ("clutter", 2)];
        for p in ["self_pointnet", "geometric"] {
            write(
                &dir.join(format!("trials/{p}_single/results.json")),
                &trial(0.75, 4, 3, 1.0),
            );
            write(
                &dir.join(format!("trials/{p}_clutter/results.json")),
                &trial(0.5, 12, 6, 0.5),
            );
        }
        let (md, json) = summarise(&a, &planners, &modes, 7).unwrap();
        assert!(
            md.contains("| PointNet | self | 90.0 % | 75.0 % (3/4) | 50.0 % (6/12) | 50.0 % | 0.62 / 2.00 |"),
            "{md}"
        );
        assert!(md.contains("| baseline | — | — |"), "{md}");
        // Categories pool both protocols: 9 of 16.
        assert!(md.contains("| 56.2 % (9/16) |"), "{md}");
        assert_eq!(json["trial_seed"], 7);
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
