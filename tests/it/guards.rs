//! Regression guards at the README's headline figures: reconstruction accuracy and
//! completeness, label agreement with the true geometry, classifier accuracy on a fixed
//! (seeded) dataset and a seeded trial's success count. Every run here is seeded, so each
//! guard sees the same figure on every run; a threshold is that measured figure minus a stated
//! margin (room for a deliberate small change, not for noise), next to the README's figure.

use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-guard-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Runs `ssgrasp args` to success; returns stdout + stderr.
fn run(args: &[&str], paths: &[&Path]) -> String {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ssgrasp"));
    c.args(args).args(paths);
    let o = c.output().unwrap();
    let text =
        String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "ssgrasp {args:?} {paths:?}: {text}");
    text
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(path).unwrap()).unwrap()
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap()
}

/// Thresholds of one reconstruction + labelling guard (metres and shares).
struct Bounds {
    median: f64,
    p95: f64,
    objects_p95: f64,
    completeness: f64,
    acc_match: f64,
    agreement: f64,
    kept_agreement: f64,
}

/// The README's reconstruction and labelling rows, by their own commands: `scene --views 30
/// --seed 1` (pile; `--noise` for the D435-like noise row), `reconstruct --voxel 0.002`,
/// `label --seed 1`; checked against `b`.
fn recon_and_labels(noise: bool, b: &Bounds) {
    let name = if noise { "noisy" } else { "clean" };
    let (c, r, d) = (
        tmp(&format!("caps-{name}")),
        tmp(&format!("recon-{name}")),
        tmp(&format!("labels-{name}")),
    );
    let scene = ["scene", "--views", "30", "--seed", "1", "--noise", "--out"];
    let scene: Vec<&str> = scene
        .into_iter()
        .filter(|a| noise || *a != "--noise")
        .collect();
    run(&scene, &[&c]);
    run(
        &["reconstruct", "--voxel", "0.002", "--captures"],
        &[&c, Path::new("--out"), &r],
    );
    run(
        &["label", "--seed", "1", "--recon"],
        &[&r, Path::new("--captures"), &c, Path::new("--out"), &d],
    );
    let report = json(&r.join("report.json"));
    let (acc, objects) = (&report["accuracy_m"], &report["accuracy_objects_m"]);
    let completeness = f(&report["completeness"]);
    let acc_match = f(&report["acc_match"]["0.002"]);
    let m = ssgrasp::dataset::Manifest::load(&d).unwrap();
    let a = m.scenes[0].agreement.as_ref().unwrap();
    eprintln!(
        "guard ({name}): accuracy median {:.4} mm p95 {:.4} mm, objects p95 {:.4} mm, completeness {completeness:.5}, acc_Match(2 mm) {acc_match:.5}, label agreement {} kept {}",
        f(&acc["median"]) * 1e3,
        f(&acc["p95"]) * 1e3,
        f(&objects["p95"]) * 1e3,
        a["rate"],
        a["kept_rate"]
    );
    assert!(f(&acc["median"]) <= b.median, "accuracy median {acc}");
    assert!(f(&acc["p95"]) <= b.p95, "accuracy p95 {acc}");
    assert!(
        f(&objects["p95"]) <= b.objects_p95,
        "object accuracy p95 {objects}"
    );
    assert!(
        completeness >= b.completeness,
        "completeness {completeness}"
    );
    assert!(acc_match >= b.acc_match, "acc_Match(2 mm) {acc_match}");
    assert!(f(&a["rate"]) >= b.agreement, "label agreement {a}");
    assert!(
        f(&a["kept_rate"]) >= b.kept_agreement,
        "agreement of the kept grasps {a}"
    );
    assert!(
        f(&a["both_labelled"]) >= 300.0,
        "candidates labelled by both {a}"
    );
    for dir in [c, r, d] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn reconstruction_and_label_agreement_stay_at_the_readme_figures() {
    recon_and_labels(
        false,
        &Bounds {
            // README: median 0.05 mm, p95 0.41 mm; measured here 0.045 / 0.404 mm; margins
            // 0.025 / 0.046 mm.
            median: 0.000_07,
            p95: 0.000_45,
            // README: objects p95 0.60 mm; measured 0.599 mm; margin 0.06 mm.
            objects_p95: 0.000_66,
            // README: completeness (3 mm) 100.0 %; measured 99.985 %; margin 0.18 points.
            completeness: 0.998,
            // README: acc_Match(2 mm) 0.999; measured 0.99925; margin 0.0012.
            acc_match: 0.998,
            // README: agreement with labels from the true geometry 97.8 % of the candidates,
            // 90.5 % of the 200 kept grasps; measured 99.2 % (360 of 363) and 91.0 % (182 of
            // 200); margins 1.7 points (6 candidates) and 3 points (6 kept grasps).
            agreement: 0.975,
            kept_agreement: 0.88,
        },
    );
}

#[test]
fn noisy_reconstruction_and_label_agreement_stay_at_the_readme_figures() {
    recon_and_labels(
        true,
        &Bounds {
            // README (noise on): median 0.10 mm, p95 0.36 mm; measured 0.099 / 0.359 mm;
            // margins 0.02 / 0.04 mm.
            median: 0.000_12,
            p95: 0.000_40,
            // README: objects p95 0.42 mm; measured 0.421 mm; margin 0.05 mm.
            objects_p95: 0.000_47,
            // README: completeness 100.0 %; measured 99.967 %; margin 0.17 points.
            completeness: 0.998,
            // README: acc_Match(2 mm) 0.988; measured 0.98869; margin 0.0037.
            acc_match: 0.985,
            // README: 96.6 % of the candidates, 91.0 % of the kept grasps; measured 98.1 %
            // (367 of 374) and 91.5 % (183 of 200); margins 1.6 points (6 candidates) and 3
            // points (6 kept grasps).
            agreement: 0.965,
            kept_agreement: 0.885,
        },
    );
}

/// A fixed dataset (`collect --samples 1200 --seed 1`, 6 views: 16 arrangements, 3 of them
/// held out) and the tiny PointNet trained on it for 8 epochs from seed 0, scored by `eval`
/// on the held-out scenes. The README's 93.3 % needs 20,000 samples and 30 min of training,
/// beyond CI; this guards the same pipeline (collection, labels, crops, training) at CI size.
#[test]
fn classifier_accuracy_on_a_fixed_dataset_stays_at_its_figure() {
    let (d, m) = (tmp("data"), tmp("model"));
    run(
        &[
            "collect",
            "--samples",
            "1200",
            "--views",
            "6",
            "--set",
            "label.grasps=20",
            "--set",
            "label.max_views=4",
            "--pushes",
            "2",
            "--seed",
            "1",
            "--out",
        ],
        &[&d],
    );
    let model = m.join("model.bpk");
    run(
        &[
            "train", "--model", "pointnet", "--preset", "tiny", "--epochs", "8", "--seed", "0",
            "--quiet", "--data",
        ],
        &[&d, Path::new("--out"), &model],
    );
    run(&["eval", "--data"], &[&d, Path::new("--model"), &model]);
    let e = json(&m.join("eval_test.json"));
    let accuracy = f(&e["metrics"]["accuracy"]);
    let auc = f(&e["metrics"]["roc_auc"]);
    let n = e["metrics"]["n"].as_u64().unwrap();
    eprintln!("guard: classifier accuracy {accuracy:.4} ROC-AUC {auc:.4} on {n} crops");
    assert_eq!(n, 237, "the fixed dataset's held-out crops");
    // README: 93.3 % (CPU preset, 20,110 samples); measured here (the cell behind the safety
    // layer, the arm's hold with integral action, the soft-finger pads, which move the pushes)
    // 89.5 % (212 of 237), ROC-AUC 0.936 (85.8 % of 232 and 0.877 with point contacts only);
    // margins 3 points (7 crops) and 0.03.
    assert!(accuracy >= 0.865, "classifier accuracy {accuracy}");
    assert!(auc >= 0.906, "classifier ROC-AUC {auc}");
    let _ = std::fs::remove_dir_all(&d);
    let _ = std::fs::remove_dir_all(&m);
}

/// The no-learning baseline in the single-target protocol, seed 1: one set, 9 unknown objects ×
/// 2 attempts.
#[test]
fn seeded_single_target_trial_keeps_its_success_count() {
    let out = tmp("trial");
    run(
        &[
            "trial",
            "--mode",
            "single",
            "--rounds",
            "1",
            "--attempts",
            "2",
            "--seed",
            "1",
            "--out",
        ],
        &[&out],
    );
    let r = json(&out.join("results.json"));
    let (n, k) = (
        r["attempts"].as_u64().unwrap(),
        r["successes"].as_u64().unwrap(),
    );
    eprintln!("guard: single-target baseline {k} / {n}");
    assert_eq!(n, 18);
    // Measured here with the soft-finger pads (cell.finger_torsion 0.003): 15 / 18 (2 slipped,
    // 1 dropped); 14 / 18 with point contacts only (ba24959, the strict judge behind the safety
    // layer), 16 / 18 under the old judge; margin 1 attempt.
    assert!(
        k >= 14,
        "single-target successes {k} / {n}: {}",
        r["failures"]
    );
    let _ = std::fs::remove_dir_all(&out);
}

/// The no-learning baseline in the clutter protocol, seed 1: two rounds of 6 unknown objects.
#[test]
fn seeded_clutter_trial_keeps_its_success_rate() {
    let out = tmp("clutter");
    run(
        &[
            "trial", "--mode", "clutter", "--rounds", "2", "--seed", "1", "--out",
        ],
        &[&out],
    );
    let r = json(&out.join("results.json"));
    let (n, k) = (
        r["attempts"].as_u64().unwrap(),
        r["successes"].as_u64().unwrap(),
    );
    eprintln!("guard: clutter baseline {k} / {n}");
    // README: the baseline's clutter SR 54.8 % over 20 rounds × seeds 1–4 (strict judge, behind
    // the safety layer); measured here 12 / 13 (1 collision), both rounds cleared, with the
    // soft-finger pads (cell.finger_torsion 0.003); 11 / 20 with point contacts only (5
    // slipped, 2 touched another, 1 collision, 1 dropped; one round at the 10-attempt limit),
    // since the arm's position hold has integral action; margin 1 attempt.
    let sr = k as f64 / n as f64;
    assert!(
        k >= 11 && sr >= 11.0 / 14.0,
        "clutter successes {k} / {n}: {}",
        r["failures"]
    );
    let ends = &r["round_ends"];
    let ended = |k: &str| ends[k].as_u64().unwrap_or(0);
    assert!(
        ended("cleared") >= 1 && ended("cleared") + ended("attempt_limit") == 2,
        "{ends}"
    );
    let _ = std::fs::remove_dir_all(&out);
}
