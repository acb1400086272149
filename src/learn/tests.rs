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
fn array_kernel_matches_the_folded_network_on_burn() {
    let dev = cpu();
    for tnet in [false, true] {
        let mut cfg = PointNetConfig::cpu();
        cfg.tnet = tnet;
        // 300 points: two full tiles of the kernel and a partial one.
        let spec = ModelSpec {
            num_points: 300,
            ..ModelSpec::pointnet(cfg)
        };
        let ad = dev.clone().autodiff();
        let net = Net::new(&spec, 11, &ad);
        let s = upsampled(&synthetic::grasp_crops(7, 300, 2, 9), 170);
        for _ in 0..3 {
            let _ = net.forward(featurize(&spec, &s.points, None, &ad).unwrap());
        }
        let net = net.valid();
        for dedup in [false, true] {
            let on_burn = Classifier::new(&spec, &net)
                .with_kernel(false)
                .with_dedup(dedup);
            let kernel = Classifier::new(&spec, &net).with_dedup(dedup).with_batch(2);
            let a = on_burn.logits(&s.points, None).unwrap();
            let b = kernel.logits(&s.points, None).unwrap();
            for (x, y) in a.iter().flatten().zip(b.iter().flatten()) {
                assert!(
                    (x - y).abs() <= 1e-4 * (1.0 + x.abs()),
                    "tnet {tnet} dedup {dedup}: {x} vs {y}"
                );
            }
            // Not all the same: the comparison sees the input.
            assert!(a.iter().any(|l| (l[0] - a[0][0]).abs() > 1e-3), "{a:?}");
        }
    }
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

/// The offsets of the size and count fields of a container from [`file::write_container`].
fn container_fields(b: &[u8]) -> Vec<(usize, usize)> {
    let hlen = u64::from_le_bytes(b[12..20].try_into().unwrap()) as usize;
    let count = u32::from_le_bytes(b[20 + hlen..24 + hlen].try_into().unwrap());
    let mut f = vec![(12, 8), (20 + hlen, 4)];
    let mut at = 24 + hlen;
    for _ in 0..count {
        f.push((at, 8));
        at += 8 + u64::from_le_bytes(b[at..at + 8].try_into().unwrap()) as usize;
    }
    f
}

/// Seeded corruptions of a checkpoint-shaped container (header length, blob count, each blob
/// length and random aligned words set to 0, 2^31, 2^32−1, 2^64−1, truncations, bit flips):
/// every parse is Ok or an Err naming the file, none panics or allocates what it lacks.
#[test]
fn mutated_containers_are_errors_naming_the_file() {
    use crate::rng::mutate::mutants;
    let dir = std::env::temp_dir().join(format!("ssgrasp-container-{}", std::process::id()));
    let path = dir.join("crafted.ckpt");
    let header = file::Header {
        kind: file::FileKind::Checkpoint,
        spec: ModelSpec::pointnet(PointNetConfig::tiny()),
        info: serde_json::json!({"epoch": 3}),
    };
    let (w, o) = (vec![7u8; 300], vec![9u8; 120]);
    file::write_container(&path, &header, &[&w, &o]).unwrap();
    let valid = std::fs::read(&path).unwrap();
    assert_eq!(file::read_container(&path).unwrap().1, vec![w, o]);
    let (mut tried, mut errors) = (0, 0);
    for m in mutants(&valid, &container_fields(&valid), 47, 10_000) {
        tried += 1;
        if let Err(e) = file::parse_container(&m, &path) {
            errors += 1;
            let e = e.to_string();
            assert!(e.contains("crafted.ckpt"), "{e}");
        }
    }
    eprintln!("model container: {tried} malformed inputs, {errors} errors, 0 panics");
    // The reported files: lengths of 2^64−1 and a count of 2^32−1, through the file reader.
    let hlen = 12;
    let count_at = 20 + u64::from_le_bytes(valid[12..20].try_into().unwrap()) as usize;
    for (at, width) in [(hlen, 8), (count_at, 4), (count_at + 4, 8)] {
        let mut b = valid.clone();
        crate::rng::mutate::put(&mut b, at, width, u64::MAX);
        std::fs::write(&path, &b).unwrap();
        let e = file::read_container(&path).unwrap_err().to_string();
        assert!(e.contains("crafted.ckpt") && e.contains("left"), "{e}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// Seeded corruptions of a whole tiny model through `load_model` (a network is built for each
/// that gets past the container, so fewer than the container's 10^4: 2000), and headers asking
/// for huge networks or crops: every load is Ok or an Err naming the file, and the huge ones
/// fail before building.
#[test]
fn mutated_models_are_errors_naming_the_file() {
    use crate::rng::mutate::mutants;
    let dev = cpu();
    let dir = std::env::temp_dir().join(format!("ssgrasp-model-fuzz-{}", std::process::id()));
    let path = dir.join("crafted.ssg");
    let spec = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(PointNetConfig::tiny())
    };
    file::save_model(
        &path,
        &spec,
        &Net::new(&spec, 1, &dev),
        serde_json::json!({}),
    )
    .unwrap();
    let valid = std::fs::read(&path).unwrap();
    let (mut tried, mut errors) = (0, 0);
    let mut load = |b: &[u8]| -> Option<String> {
        std::fs::write(&path, b).unwrap();
        tried += 1;
        let e = file::load_model(&path, &dev).err()?.to_string();
        errors += 1;
        assert!(e.contains("crafted.ssg"), "{e}");
        Some(e)
    };
    for m in mutants(&valid, &container_fields(&valid), 53, 2_000) {
        load(&m);
    }
    let (header, blobs) = file::parse_container(&valid, &path).unwrap();
    let huge = [
        r#"{"pointnet":{"point_mlp":[1048576,1048576],"head":[16],"tnet":false,"dropout":0.0}}"#,
        r#"{"pointnet":{"point_mlp":[4294967296,4294967296],"head":[16],"tnet":false,"dropout":0.0}}"#,
        r#"{"pointnet2":{"centroids":16,"radius":0.4,"group_size":16,"local_mlp":[65536],"global_mlp":[65536],"head":[16],"dropout":0.0}}"#,
        r#"{"gpd":{"image":60,"half_extent":[0.1,0.1,0.1],"conv":[4,8],"fc":1000000,"dropout":0.0}}"#,
    ];
    for arch in huge {
        let mut h = header.clone();
        h.spec.arch = serde_json::from_str(arch).unwrap();
        file::write_container(&path, &h, &[&blobs[0]]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let t = std::time::Instant::now();
        let e = load(&bytes).expect("refused");
        assert!(e.contains("weights"), "{e}");
        assert!(t.elapsed().as_secs_f32() < 1.0, "{arch}");
    }
    for n in [1usize << 40, usize::MAX] {
        let mut h = header.clone();
        h.spec.num_points = n;
        file::write_container(&path, &h, &[&blobs[0]]).unwrap();
        let e = load(&std::fs::read(&path).unwrap()).expect("refused");
        assert!(e.contains("num_points"), "{e}");
    }
    eprintln!("model file: {tried} malformed inputs, {errors} errors, 0 panics");
    std::fs::remove_dir_all(&dir).ok();
}

/// A checkpoint does not load as a model, nor a model as a checkpoint: each error names the
/// file and what it is.
#[test]
fn a_checkpoint_is_not_a_model_nor_a_model_a_checkpoint() {
    let dev = cpu();
    let dir = std::env::temp_dir().join(format!("ssgrasp-kinds-{}", std::process::id()));
    let spec = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(PointNetConfig::tiny())
    };
    let net = Net::new(&spec, 1, &dev);
    let model = dir.join("m.ssg");
    file::save_model(&model, &spec, &net, serde_json::json!({})).unwrap();
    let e = super::train::read_checkpoint(&model, &spec, &dev)
        .unwrap_err()
        .to_string();
    assert!(e.contains("m.ssg") && e.contains("is a model file"), "{e}");
    let ckpt = dir.join("m.ssg.ckpt");
    let header = file::Header {
        kind: file::FileKind::Checkpoint,
        spec: spec.clone(),
        info: serde_json::json!({}),
    };
    let w = file::net_bytes(&net).unwrap();
    file::write_container(&ckpt, &header, &[&w, b"opt"]).unwrap();
    let e = file::load_model(&ckpt, &dev).unwrap_err().to_string();
    assert!(
        e.contains("m.ssg.ckpt") && e.contains("is a training checkpoint"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
