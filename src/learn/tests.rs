//! Unit tests of the networks and model files.

use super::*;
use burn::module::Module;

fn scores(net: &Net, spec: &ModelSpec, s: &Samples) -> Vec<f32> {
    let x = featurize(spec, &s.points, None, &cpu()).unwrap();
    let logits = net.forward(x);
    logits.try_into_vec_as::<f32>().unwrap()
}

#[test]
fn pointnet_forward_shapes() {
    let dev = cpu();
    for tnet in [false, true] {
        let mut cfg = PointNetConfig::tiny();
        cfg.tnet = tnet;
        let spec = ModelSpec {
            num_points: 64,
            ..ModelSpec::pointnet(cfg)
        };
        let net = Net::new(&spec, 1, &dev);
        let s = synthetic::grasp_crops(3, 64, 2, 1);
        let x = featurize(&spec, &s.points, None, &dev).unwrap();
        assert_eq!(net.forward(x).dims(), [3, 2]);
        // Training mode on the autodiff device too.
        let tnet_dev = dev.clone().autodiff();
        let net = Net::new(&spec, 1, &tnet_dev);
        let x = featurize(&spec, &s.points, None, &tnet_dev).unwrap();
        assert_eq!(net.forward(x).dims(), [3, 2]);
    }
}

#[test]
fn save_load_gives_identical_scores() {
    let dev = cpu();
    let mut cfg = PointNetConfig::tiny();
    cfg.tnet = true;
    let spec = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(cfg)
    };
    let net = Net::new(&spec, 7, &dev).valid();
    let s = synthetic::grasp_crops(4, 32, 2, 2);
    let dir = std::env::temp_dir().join(format!("ssgrasp-learn-{}", std::process::id()));
    let path = dir.join("m.ssg");
    file::save_model(&path, &spec, &net, serde_json::json!({"note": "test"})).unwrap();
    let (spec2, net2, info) = file::load_model(&path, &dev).unwrap();
    assert_eq!(spec2, spec);
    assert_eq!(info["note"], "test");
    assert_eq!(scores(&net, &spec, &s), scores(&net2, &spec2, &s));
    // A file of another architecture's widths under this header is refused, naming it.
    let other = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(PointNetConfig::cpu())
    };
    let (mut h, blobs) = file::read_container(&path).unwrap();
    h.spec = other;
    file::write_container(&path, &h, &[&blobs[0]]).unwrap();
    let e = file::load_model(&path, &dev).unwrap_err().to_string();
    assert!(e.contains("do not fit the pointnet network"), "{e}");
    // Another format version and a non-model file.
    let mut bytes = std::fs::read(&path).unwrap();
    bytes[8] = 9;
    std::fs::write(&path, &bytes).unwrap();
    let e = file::load_model(&path, &dev).unwrap_err().to_string();
    assert!(e.contains("format version 9"), "{e}");
    std::fs::write(&path, b"hello world, not a model at all").unwrap();
    let e = file::load_model(&path, &dev).unwrap_err().to_string();
    assert!(e.contains("not an ssgrasp model file"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Up-samples each crop of `s` from its first `keep` points (repeats, like the crop resampler).
fn upsampled(s: &Samples, keep: usize) -> Samples {
    let mut out = s.clone();
    let n = s.num_points;
    for i in 0..s.len() {
        for k in keep..n {
            out.points[i * n + k] = s.points[i * n + (k * 7919) % keep];
        }
    }
    out
}

#[test]
fn folded_inference_matches_the_network_with_and_without_repeats() {
    let dev = cpu();
    let mut cfg = PointNetConfig::tiny();
    cfg.tnet = true;
    let spec = ModelSpec {
        num_points: 128,
        ..ModelSpec::pointnet(cfg)
    };
    // Give batch norm non-trivial running statistics with a few training-mode passes.
    let ad = dev.clone().autodiff();
    let net = Net::new(&spec, 3, &ad);
    let s = upsampled(&synthetic::grasp_crops(10, 128, 2, 5), 40);
    for _ in 0..3 {
        let _ = net.forward(featurize(&spec, &s.points, None, &ad).unwrap());
    }
    let net = net.valid();
    let plain: Vec<f32> = scores(&net, &spec, &s)
        .chunks(2)
        .map(|c| infer::prob_good(c[0], c[1]))
        .collect();
    let base = Classifier::new(&spec, &net)
        .with_dedup(false)
        .with_threads(1);
    let fast = Classifier::new(&spec, &net).with_batch(3).with_threads(2);
    let a = base.score_samples(&s).unwrap();
    let b = fast.score_samples(&s).unwrap();
    for ((p, x), y) in plain.iter().zip(&a).zip(&b) {
        assert!((p - x).abs() < 1e-4 && (x - y).abs() < 1e-5, "{p} {x} {y}");
    }
    assert_eq!(infer::distinct(s.crop(0)).len(), 40);
    let e = base.score(&s.points[..100], None).unwrap_err().to_string();
    assert!(e.contains("128-point crops"), "{e}");
}

#[test]
fn baselines_forward_save_load_and_learn() {
    let dev = cpu();
    let s = synthetic::grasp_crops(24, NUM_POINTS, 4, 8);
    for arch in [Arch::PointNet2, Arch::Gpd] {
        let spec = ModelSpec::preset(arch, "tiny", false).unwrap();
        let net = Net::new(&spec, 1, &dev);
        let x = featurize(&spec, &s.points[..3 * NUM_POINTS], None, &dev).unwrap();
        assert_eq!(net.forward(x).dims(), [3, 2], "{arch}");
        let opts = TrainOptions {
            epochs: 30,
            batch_size: 8,
            lr: 3e-3,
            warmup_steps: 3,
            augment: false,
            ..TrainOptions::default()
        };
        let t = std::time::Instant::now();
        let r = train(&spec, &s, &s, &opts, None, false, &mut |_| {}).unwrap();
        eprintln!(
            "{arch}: {:.1} s, train accuracy {:.3}",
            t.elapsed().as_secs_f64(),
            r.best.accuracy
        );
        assert!(r.best.accuracy >= 0.9, "{arch}: {:?}", r.history);
        let dir = std::env::temp_dir().join(format!("ssgrasp-learn-{arch}-{}", std::process::id()));
        let path = dir.join("m.ssg");
        file::save_model(&path, &spec, &r.net, serde_json::json!({})).unwrap();
        let a = Classifier::new(&spec, &r.net).score_samples(&s).unwrap();
        let b = Classifier::load(&path).unwrap().score_samples(&s).unwrap();
        assert_eq!(a, b, "{arch}");
        std::fs::remove_dir_all(&dir).ok();
    }
}
