//! The collection loop end to end: counts and files, and `kill -9` + `--resume` giving the same
//! dataset as an uninterrupted run.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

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

/// Every shard's bytes, in manifest order.
fn shards(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "npz"))
        .collect();
    files.sort();
    files
        .into_iter()
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect()
}

#[test]
fn collect_runs_and_resumes_after_kill() {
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

    // The same run, killed part-way and resumed, gives the same shards.
    let b = tmp("b");
    let mut child = ssgrasp().args(args(&b)).spawn().unwrap();
    std::thread::sleep(Duration::from_millis(2500));
    let _ = child.kill(); // SIGKILL
    let _ = child.wait();
    let mut again = args(&b);
    again.push("--resume".into());
    let st = ssgrasp().args(&again).output().unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let mb = ssgrasp::dataset::Manifest::load(&b).unwrap();
    assert_eq!(mb.counts, m.counts);
    assert_eq!(mb.counts.train.total() + mb.counts.test.total(), 600);
    // The same manifest, up to serde_json reading a float back one ulp off.
    let json = |d: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(d.join("manifest.json")).unwrap()).unwrap()
    };
    assert!(
        ssgrasp::dataset::merge::json_close(&json(&a), &json(&b)),
        "resumed manifest differs from the uninterrupted one"
    );
    let rb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(b.join("collect_report.json")).unwrap())
            .unwrap();
    // The log misses an arrangement only if the kill fell between its two writes.
    if rb["unrecorded_arrangements"] == 0 {
        assert_eq!(
            rb["per_object"], report["per_object"],
            "the report covers the whole dataset"
        );
        assert_eq!(rb["pushes_changed"], report["pushes_changed"]);
        assert_eq!(rb["label_agreement"], report["label_agreement"]);
    }
    assert_eq!(
        shards(&a),
        shards(&b),
        "resumed dataset differs from the uninterrupted one"
    );
    std::fs::remove_dir_all(&a).unwrap();
    std::fs::remove_dir_all(&b).unwrap();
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
