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

/// Timings (not a check): `cargo test --release --test learn -- --ignored --nocapture timings`.
#[test]
#[ignore]
fn timings() {
    learn::tune_allocator();
    use std::time::Instant;
    let data = synthetic::grasp_crops(256, NUM_POINTS, 8, 1);
    for (name, cfg) in [
        ("paper", PointNetConfig::paper()),
        ("cpu", PointNetConfig::cpu()),
    ] {
        let spec = ModelSpec::pointnet(cfg);
        let net = learn::Net::new(&spec, 0, &learn::cpu());
        for threads in [1, 2] {
            for batch in [8, 16, 32] {
                let c = learn::Classifier::new(&spec, &net)
                    .with_threads(threads)
                    .with_batch(batch);
                c.score_samples(&data).unwrap();
                let mut ts = Vec::new();
                for _ in 0..3 {
                    let t = Instant::now();
                    c.score_samples(&data).unwrap();
                    ts.push(t.elapsed().as_secs_f64());
                }
                ts.sort_by(f64::total_cmp);
                eprintln!(
                    "{name}: infer 256x1024, {threads} threads, batch {batch}: {:.0} ms (median of 3)",
                    ts[1] * 1e3
                );
            }
        }
    }
}

/// Component timings of the paper-width forward (not a check).
#[test]
#[ignore]
fn timings_parts() {
    use burn::prelude::*;
    use burn::tensor::Distribution::Default as U;
    use std::time::Instant;
    let dev = learn::cpu();
    let time = |name: &str, f: &(dyn Fn() + Sync)| {
        f();
        let t = Instant::now();
        for _ in 0..5 {
            f();
        }
        let one = t.elapsed().as_secs_f64() * 1e3 / 5.0;
        let t = Instant::now();
        std::thread::scope(|s| {
            s.spawn(|| {
                for _ in 0..5 {
                    f()
                }
            });
            s.spawn(|| {
                for _ in 0..5 {
                    f()
                }
            });
        });
        let two = t.elapsed().as_secs_f64() * 1e3 / 10.0;
        eprintln!("{name}: {one:.1} ms; 2 threads: {two:.1} ms each");
    };
    let b = 16;
    let h = Tensor::<2>::random([b * 1024, 128], U, &dev);
    let w = Tensor::<2>::random([128, 1024], U, &dev);
    time("rows: matmul [16k,128]x[128,1024]", &|| {
        let _ = h.clone().matmul(w.clone()).into_data();
    });
    let wt = Tensor::<2>::random([1024, 128], U, &dev);
    let hc = Tensor::<3>::random([b, 128, 1024], U, &dev);
    time(
        "per-sample channels-first [1,1024,128]x[16,128,1024] + max_dim(2)",
        &|| {
            let _ = wt
                .clone()
                .unsqueeze::<3>()
                .matmul(hc.clone())
                .max_dim(2)
                .into_data();
        },
    );
    let hf = Tensor::<2>::random([128, b * 1024], U, &dev);
    time("flat channels-first [1024,128]x[128,16k] + max", &|| {
        let _ = wt
            .clone()
            .matmul(hf.clone())
            .reshape([1024, b, 1024])
            .max_dim(2)
            .into_data();
    });
    time("flat channels-first [1024,128]x[128,16k] only", &|| {
        let _ = wt.clone().matmul(hf.clone()).into_data();
    });
    let x = Tensor::<3>::random([b, 64, 1024], U, &dev);
    let w2 = Tensor::<3>::random([1, 128, 64], U, &dev);
    let bias = Tensor::<3>::random([1, 128, 1], U, &dev);
    time("channels-first 64->128 + bias + relu", &|| {
        let _ =
            burn::tensor::activation::relu(w2.clone().matmul(x.clone()) + bias.clone()).into_data();
    });
}

/// Writes `s` as a dataset directory: scenes in `test_scenes` go to the test split.
fn write_dataset(dir: &std::path::Path, s: &learn::Samples, test_scenes: &[u32]) {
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
    assert!(!ok && text.contains("crops have 64 points, the model expects 1024"), "{text}");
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

/// Training-step timings (not a check): `... -- --ignored --nocapture train_step_timings`.
#[test]
#[ignore]
fn train_step_timings() {
    learn::tune_allocator();
    use burn::module::Module;
    use burn::optim::{AdamConfig, GradientsParams};
    use std::time::Instant;
    let data = synthetic::grasp_crops(32, NUM_POINTS, 2, 1);
    let which = std::env::var("SSG_MODELS").unwrap_or("pointnet:cpu,pointnet:paper".into());
    for name in which.split(',') {
        let (arch, preset) = name.split_once(':').unwrap();
        let spec = ModelSpec::preset(arch.parse().unwrap(), preset, false).unwrap();
        let dev = learn::cpu().autodiff();
        let mut net = learn::Net::new(&spec, 0, &dev);
        let mut optim = AdamConfig::new().init();
        let mut ts = Vec::new();
        for _ in 0..4 {
            let t = Instant::now();
            let x = learn::featurize(&spec, &data.points, data.normals.as_deref(), &dev).unwrap();
            let logits = net.forward(x);
            let t_fwd = t.elapsed().as_secs_f64();
            let loss = burn::tensor::activation::log_softmax(logits, 1).sum().neg();
            let g = loss.backward();
            let t_bwd = t.elapsed().as_secs_f64();
            let grads = GradientsParams::from_grads(g, &net);
            net = optim.step(1e-4, net, grads);
            ts.push((t_fwd, t_bwd, t.elapsed().as_secs_f64()));
        }
        ts.sort_by(|a, b| a.2.total_cmp(&b.2));
        let (f, b, s) = ts[1];
        eprintln!(
            "{name}: train step batch 32: {:.0} ms (forward {:.0}, +backward {:.0})",
            s * 1e3,
            f * 1e3,
            b * 1e3
        );
        let _ = net.valid();
    }
}

/// Training-op timings on the autodiff device (not a check).
#[test]
#[ignore]
fn train_op_timings() {
    use burn::prelude::*;
    use burn::tensor::Distribution::Default as U;
    use std::time::Instant;
    let dev = learn::cpu().autodiff();
    let time = |name: &str, f: &dyn Fn()| {
        f();
        let t = Instant::now();
        for _ in 0..3 {
            f();
        }
        eprintln!("{name}: {:.1} ms", t.elapsed().as_secs_f64() * 1e3 / 3.0);
    };
    let m = 32 * 1024;
    let x = Tensor::<2>::random([m, 64], U, &dev).require_grad();
    let w = Tensor::<2>::random([64, 256], U, &dev).require_grad();
    time("matmul [32k,64]x[64,256] fwd", &|| {
        let _ = x.clone().matmul(w.clone()).sum().into_scalar::<f32>();
    });
    time("matmul fwd+bwd", &|| {
        let _ = x.clone().matmul(w.clone()).sum().backward();
    });
    let bn = burn::nn::BatchNormConfig::new(256).init(&dev);
    let y = Tensor::<2>::random([m, 256], U, &dev).require_grad();
    time("batchnorm train [32k,256] fwd", &|| {
        let _ = bn.forward(y.clone()).sum().into_scalar::<f32>();
    });
    time("batchnorm train fwd+bwd", &|| {
        let _ = bn.forward(y.clone()).sum().backward();
    });
    time("own batch_norm [32k,256] fwd", &|| {
        let _ = learn::layers::batch_norm(&bn, y.clone())
            .sum()
            .into_scalar::<f32>();
    });
    time("own batch_norm fwd+bwd", &|| {
        let _ = learn::layers::batch_norm(&bn, y.clone()).sum().backward();
    });
    time("sub+square+mean fwd+bwd", &|| {
        let _ = y
            .clone()
            .sub(y.clone().mean_dim(0))
            .square()
            .mean_dim(0)
            .sum()
            .backward();
    });
    time("mul row fwd+bwd", &|| {
        let _ = y.clone().mul(y.clone().mean_dim(0)).sum().backward();
    });
    time("add row fwd+bwd", &|| {
        let _ = y.clone().add(y.clone().mean_dim(0)).sum().backward();
    });
    let y3 = Tensor::<3>::random([32, 256, 1024], U, &dev).require_grad();
    time("batchnorm train [32,256,1024] fwd+bwd", &|| {
        let _ = bn.forward(y3.clone()).sum().backward();
    });
    time("relu [32k,256] fwd+bwd", &|| {
        let _ = burn::tensor::activation::relu(y.clone()).sum().backward();
    });
    time("max_dim(1) [32,1024,256] fwd+bwd", &|| {
        let _ = y
            .clone()
            .reshape([32, 1024, 256])
            .max_dim(1)
            .sum()
            .backward();
    });
    time("max_dim(2) [32,256,1024] fwd+bwd", &|| {
        let _ = y3.clone().max_dim(2).sum().backward();
    });
    time("mean_dim(0) [32k,256] fwd", &|| {
        let _ = y.clone().mean_dim(0).sum().into_scalar::<f32>();
    });
    time("sum [32k,256] fwd", &|| {
        let _ = y.clone().sum().into_scalar::<f32>();
    });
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
