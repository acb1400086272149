//! The classifiers through the public API: overfitting a small separable set, generalising to
//! held-out scenes of the same distribution, save → load, bad input.

use ssgrasp::learn::{self, synthetic, train, ModelSpec, PointNetConfig, TrainOptions, NUM_POINTS};

#[test]
fn tiny_pointnet_overfits_a_small_separable_set() {
    let spec = ModelSpec::pointnet(PointNetConfig::tiny());
    let data = synthetic::grasp_crops(40, NUM_POINTS, 4, 11);
    let opts = TrainOptions {
        epochs: 25,
        batch_size: 8,
        lr: 5e-3,
        warmup_steps: 5,
        augment: false,
        ..TrainOptions::default()
    };
    let t = std::time::Instant::now();
    let report = train(&spec, &data, &data, &opts, None, false, &mut |_| {}).unwrap();
    let secs = t.elapsed().as_secs_f64();
    let last = report.history.last().unwrap();
    eprintln!(
        "overfit: {secs:.1} s, best epoch {}, val acc {:.3}, last train loss {:.4}",
        report.best_epoch, report.best.accuracy, last.train_loss
    );
    assert_eq!(report.best.accuracy, 1.0, "{:?}", report.history);
    // The returned network scores the same as the reported validation.
    let again = learn::train::validate(&spec, &report.net, &data).unwrap();
    assert_eq!(again, report.best);
}

/// Writes `s` as a dataset directory: scenes in `test_scenes` go to the test split.
pub(crate) fn write_dataset(dir: &std::path::Path, s: &learn::Samples, test_scenes: &[u32]) {
    use ssgrasp::dataset::{ClassCounts, Manifest, Sample, Shard, ShardEntry, Split};
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir).unwrap();
    let mut m = Manifest::new(0, 0.25, s.num_points, true, 1000, serde_json::json!({}));
    for split in [Split::Train, Split::Test] {
        let mut shard = Shard::new(s.num_points, true);
        for i in 0..s.len() {
            if test_scenes.contains(&s.scenes[i]) != (split == Split::Test) {
                continue;
            }
            shard
                .push(&Sample {
                    points: s.crop(i).to_vec(),
                    normals: s.crop_normals(i).map(<[_]>::to_vec),
                    label: s.labels[i],
                    mu: if s.labels[i] == 1 { 0.3 } else { 1.0 },
                    pose: ssgrasp::math::Iso3::identity(),
                    width: 0.03,
                    scene: s.scenes[i],
                    view: 0,
                })
                .unwrap();
        }
        if shard.is_empty() {
            continue;
        }
        let file = format!("{}_00000.npz", split.name());
        shard.write(&dir.join(&file)).unwrap();
        let (good, bad) = shard.class_counts();
        let counts = match split {
            Split::Train => &mut m.counts.train,
            Split::Test => &mut m.counts.test,
        };
        (counts.good, counts.bad) = (good as u64, bad as u64);
        m.shards.push(ShardEntry {
            file,
            split,
            scene: 0,
            samples: ClassCounts {
                good: good as u64,
                bad: bad as u64,
            },
        });
    }
    m.write(dir).unwrap();
}

fn ssgrasp(args: &[&str]) -> (bool, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    (out.status.success(), text)
}

#[test]
fn train_eval_resume_through_the_cli() {
    let dir = std::env::temp_dir().join(format!("ssgrasp-learn-cli-{}", std::process::id()));
    let data = dir.join("data");
    write_dataset(
        &data,
        &synthetic::grasp_crops(96, NUM_POINTS, 8, 4),
        &[0, 1],
    );
    let model = dir.join("run/model.ssg");
    let (d, m) = (data.to_str().unwrap(), model.to_str().unwrap());
    let base = [
        "train", "--data", d, "--model", "pointnet", "--out", m, "--preset", "tiny",
    ];
    let (ok, text) = ssgrasp(&[&base[..], &["--epochs", "2", "--seed", "3", "--quiet"]].concat());
    assert!(ok, "{text}");
    let run = dir.join("run");
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["epochs"].as_array().unwrap().len(), 2);
    assert!(metrics["final_metrics"]["roc_auc"].as_f64().is_some());
    assert!(metrics["final_metrics"]["confusion"]["tp"].is_u64());
    assert!(std::fs::read(run.join("curves.png"))
        .unwrap()
        .starts_with(b"\x89PNG"));
    // Resume to 3 epochs: the history continues.
    let (ok, text) = ssgrasp(
        &[
            &base[..],
            &["--epochs", "3", "--seed", "3", "--resume", "--quiet"],
        ]
        .concat(),
    );
    assert!(ok, "{text}");
    assert!(text.contains("resuming after epoch 2"), "{text}");
    let metrics: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("metrics.json")).unwrap()).unwrap();
    assert_eq!(metrics["epochs"].as_array().unwrap().len(), 3);
    // Resuming with other widths is refused, naming the checkpoint's network.
    let other = [
        "train", "--data", d, "--model", "pointnet", "--out", m, "--preset", "cpu",
    ];
    let (ok, text) = ssgrasp(&[&other[..], &["--epochs", "3", "--resume", "--quiet"]].concat());
    assert!(
        !ok && text.contains("checkpoint is of another network"),
        "{text}"
    );
    // Evaluation prints and writes the metrics.
    let (ok, text) = ssgrasp(&["eval", "--data", d, "--model", m]);
    assert!(ok, "{text}");
    assert!(
        text.contains("ROC-AUC") && text.contains("confusion"),
        "{text}"
    );
    let e: serde_json::Value =
        serde_json::from_slice(&std::fs::read(run.join("eval_test.json")).unwrap()).unwrap();
    assert!(e["metrics"]["accuracy"].as_f64().unwrap() >= 0.0);
    // An empty split is a clear error.
    let empty = dir.join("empty");
    write_dataset(&empty, &synthetic::grasp_crops(8, NUM_POINTS, 2, 4), &[]);
    let (ok, text) = ssgrasp(&["eval", "--data", empty.to_str().unwrap(), "--model", m]);
    assert!(
        !ok && text.contains("the test split holds no samples"),
        "{text}"
    );
    // Crops of another size than the model's.
    let small = dir.join("small");
    write_dataset(&small, &synthetic::grasp_crops(8, 64, 2, 4), &[0]);
    let (ok, text) = ssgrasp(&["eval", "--data", small.to_str().unwrap(), "--model", m]);
    assert!(
        !ok && text.contains("crops have 64 points, the model expects 1024"),
        "{text}"
    );
    // A model file that is not one.
    std::fs::write(dir.join("junk.ssg"), b"0123456789abcdefghijklmnop").unwrap();
    let (ok, text) = ssgrasp(&[
        "eval",
        "--data",
        d,
        "--model",
        dir.join("junk.ssg").to_str().unwrap(),
    ]);
    assert!(!ok && text.contains("not an ssgrasp model file"), "{text}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes a synthetic dataset for manual runs:
/// `SSG_SYNTH=DIR SSG_SYNTH_N=4000 cargo test --release --test learn -- --ignored synth_dataset`.
#[test]
#[ignore]
fn synth_dataset() {
    let dir = std::env::var("SSG_SYNTH").expect("SSG_SYNTH=DIR");
    let n = std::env::var("SSG_SYNTH_N").map_or(4000, |v| v.parse().unwrap());
    let s = synthetic::grasp_crops(n, NUM_POINTS, 50, 99);
    write_dataset(std::path::Path::new(&dir), &s, &(0..10).collect::<Vec<_>>());
}

#[test]
fn trained_on_one_seed_generalises_to_another() {
    let spec = ModelSpec::pointnet(PointNetConfig::tiny());
    let train_set = synthetic::grasp_crops(320, NUM_POINTS, 16, 21);
    let (tr, val) = train_set.split_by_scene(0.2, 1);
    let opts = TrainOptions {
        epochs: 8,
        batch_size: 16,
        lr: 3e-3,
        warmup_steps: 10,
        ..TrainOptions::default()
    };
    let t = std::time::Instant::now();
    let report = train(&spec, &tr, &val, &opts, None, false, &mut |_| {}).unwrap();
    let other = synthetic::grasp_crops(400, NUM_POINTS, 16, 22);
    let clf = learn::Classifier::new(&spec, &report.net);
    let m = learn::evaluate(&clf.score_samples(&other).unwrap(), &other.labels, 0.5);
    eprintln!(
        "generalisation: {:.1} s, val acc {:.3} (epoch {}), other seed acc {:.3} auc {:.3}",
        t.elapsed().as_secs_f64(),
        report.best.accuracy,
        report.best_epoch,
        m.accuracy,
        m.roc_auc.unwrap()
    );
    assert!(m.accuracy >= 0.9, "{m:?}");
}
