//! The collection loop end to end: counts and files (`kill -9` + `--resume`: `killed.rs`).

use std::path::Path;
use std::process::Command;

fn ssgrasp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-collect-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn args(out: &Path) -> Vec<String> {
    [
        "collect",
        "--samples",
        "600",
        "--views",
        "6",
        "--set",
        "label.grasps=20",
        "--set",
        "label.max_views=4",
        "--pushes",
        "2",
        "--seed",
        "4",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

#[test]
fn collect_runs_to_exactly_n_and_reports() {
    let a = tmp("a");
    let st = ssgrasp().args(args(&a)).output().unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("collect_report.json")).unwrap())
            .unwrap();
    let samples = report["samples"].as_u64().unwrap();
    assert_eq!(samples, 600, "the run stops at exactly --samples");
    let per_object: u64 = report["per_object"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c["good"].as_u64().unwrap() + c["bad"].as_u64().unwrap())
        .sum();
    assert_eq!(
        per_object, samples,
        "every sample is counted under one object"
    );
    let arrangements = report["arrangements"].as_u64().unwrap() as usize;
    assert_eq!(
        report["acc_match_2mm"].as_array().unwrap().len(),
        arrangements
    );
    assert_eq!(
        report["label_agreement"].as_array().unwrap().len(),
        arrangements
    );
    assert!(report["seconds"]["capture"].as_f64().unwrap() > 0.0);
    assert_eq!(
        report["good"].as_u64().unwrap() + report["bad"].as_u64().unwrap(),
        samples
    );
    assert!(report["arrangements"].as_u64().unwrap() >= 2);
    assert!(
        report["pushes_changed"].as_u64().unwrap() + report["pushes_unchanged"].as_u64().unwrap()
            >= 1
    );
    let m = ssgrasp::dataset::Manifest::load(&a).unwrap();
    let total: u64 = m.counts.train.total() + m.counts.test.total();
    assert_eq!(total, samples);
    let (_, train) = ssgrasp::dataset::read_split(&a, ssgrasp::dataset::Split::Train).unwrap();
    let (_, test) = ssgrasp::dataset::read_split(&a, ssgrasp::dataset::Split::Test).unwrap();
    let n: usize = train.iter().chain(&test).map(|s| s.label.len()).sum();
    assert_eq!(n as u64, samples, "shards hold every sample once");

    // kill -9 and --resume: killed.rs.
    std::fs::remove_dir_all(&a).unwrap();
}

#[test]
fn truth_labels_label_on_the_true_surfaces() {
    // Same loop with labels from the simulator's object surfaces (the perfect-model column):
    // exact count, recorded in the manifest, no agreement figure (nothing to compare with),
    // and a resume with the other labelling source is refused.
    let t = tmp("truth");
    let mut a: Vec<String> = args(&t);
    a[2] = "200".into();
    a.push("--truth-labels".into());
    let st = ssgrasp().args(&a).output().unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let m: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.join("manifest.json")).unwrap()).unwrap();
    assert_eq!(m["config"]["collect"]["truth_labels"], true);
    let count = |s: &str| {
        m["counts"][s]["good"].as_u64().unwrap() + m["counts"][s]["bad"].as_u64().unwrap()
    };
    assert_eq!(count("train") + count("test"), 200);
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(t.join("collect_report.json")).unwrap())
            .unwrap();
    let agreement = r["label_agreement"].as_array().unwrap();
    assert!(
        !agreement.is_empty() && agreement.iter().all(|v| v.is_null()),
        "{agreement:?}"
    );
    // Refused on resume with the other labelling source.
    let mut b = args(&t);
    b[2] = "200".into();
    b.push("--resume".into());
    let st = ssgrasp().args(&b).output().unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(
        !st.status.success() && err.contains("truth_labels"),
        "{err}"
    );
    let _ = std::fs::remove_dir_all(&t);
}

#[test]
fn shard_auto_takes_its_index_from_the_cluster_environment() {
    // A Kubernetes Indexed Job's pod 1 of 2 collects shard 1/2; without a cluster's variables
    // `auto` is refused before anything is written.
    let d = tmp("auto");
    let mut a = args(&d);
    a[2] = "60".into();
    a.extend(["--shard".into(), "auto/2".into()]);
    let st = ssgrasp()
        .args(&a)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env("JOB_COMPLETION_INDEX", "1")
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let m = ssgrasp::dataset::Manifest::load(&d).unwrap();
    assert_eq!(m.config["collect"]["shard"], serde_json::json!([1, 2]));
    assert_eq!(m.counts.train.total() + m.counts.test.total(), 30);
    std::fs::remove_dir_all(&d).unwrap();
    let st = ssgrasp()
        .args(&a)
        .env_remove("SLURM_ARRAY_TASK_ID")
        .env_remove("JOB_COMPLETION_INDEX")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert_eq!(st.status.code(), Some(1), "{err}");
    assert!(
        err.contains("SLURM_ARRAY_TASK_ID") && err.contains("JOB_COMPLETION_INDEX"),
        "{err}"
    );
    assert!(!d.exists(), "a refused run wrote {}", d.display());
}
