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
    let again = train::validate(&spec, &report.net, &data).unwrap();
    assert_eq!(again, report.best);
}
