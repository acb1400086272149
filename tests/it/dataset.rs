//! Dataset shards end to end: a labelled synthetic scene written as `.npz` shards plus
//! `manifest.json`, read back (by us and, when NumPy is installed, by `numpy.load`), balanced,
//! split by scene, byte-for-byte reproducible, whole after an interrupted run; and the
//! `ssgrasp label` command on a simulated capture.

use ssgrasp::dataset::build::{add_scene, SceneSource};
use ssgrasp::dataset::{
    read_split, split_for_scene, DatasetWriter, Manifest, Sample, Shard, Split, MANIFEST,
};
use ssgrasp::grasp::crop::crop_region;
use ssgrasp::grasp::pipeline::LabelConfig;
use ssgrasp::grasp::surface::{sample_box, sample_cylinder, sample_sphere};
use ssgrasp::grasp::Cloud;
use ssgrasp::math::{Iso3, Pt3, Vec3};
use std::path::{Path, PathBuf};
use std::process::Command;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-dataset-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Objects on a table at z = 0 (2 mm samples), the table patch, and three "single views":
/// the points facing each of three cameras.
struct Synthetic {
    complete: Cloud,
    objects: (Vec<Pt3>, Vec<Vec3>),
    views: Vec<Cloud>,
}

fn synthetic(shift: f32) -> Synthetic {
    let s = 0.002;
    let (mut p, mut n) = (Vec::new(), Vec::new());
    let mut add = |(a, b): (Vec<Pt3>, Vec<Vec3>)| {
        p.extend(a);
        n.extend(b);
    };
    add(sample_box(
        &Iso3::new(
            Vec3::new(0.45 + shift, -0.06, 0.03),
            Vec3::new(0.0, 0.0, 0.4),
        ),
        &Vec3::new(0.02, 0.03, 0.03),
        s,
    ));
    add(sample_cylinder(
        &Iso3::new(
            Vec3::new(0.52, 0.05 + shift, 0.02),
            Vec3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0),
        ),
        0.02,
        0.045,
        s,
    ));
    add(sample_sphere(&Pt3::new(0.6, -0.05, 0.025), 0.025, s));
    let objects = (p.clone(), n.clone());
    for i in 0..150 {
        for j in 0..150 {
            p.push(Pt3::new(0.35 + s * i as f32, -0.15 + s * j as f32, 0.0));
            n.push(Vec3::z());
        }
    }
    let views = [
        Pt3::new(0.5, -0.4, 0.4),
        Pt3::new(0.9, 0.0, 0.4),
        Pt3::new(0.5, 0.4, 0.5),
    ]
    .iter()
    .map(|cam| {
        let v: Vec<Pt3> = p
            .iter()
            .zip(&n)
            .filter(|(q, nn)| nn.dot(&(cam - *q)) > 0.0)
            .map(|(q, _)| *q)
            .collect();
        Cloud::new(&v, &[]).unwrap()
    })
    .collect();
    Synthetic {
        complete: Cloud::new(&p, &n).unwrap(),
        objects,
        views,
    }
}

fn config() -> LabelConfig {
    LabelConfig {
        grasps: 40,
        max_samples: 600,
        ..Default::default()
    }
}

fn build(dir: &Path, seed: u64, shard_size: usize) -> Manifest {
    let cfg = config();
    let m = Manifest::new(
        seed,
        0.2,
        cfg.crop.points,
        true,
        shard_size,
        serde_json::to_value(&cfg).unwrap(),
    );
    let mut w = DatasetWriter::create(dir, m).unwrap();
    for (k, shift) in [0.0f32, 0.01].into_iter().enumerate() {
        let sc = synthetic(shift);
        let src = SceneSource {
            complete: &sc.complete,
            seeds: (&sc.objects.0, &sc.objects.1),
            table_z: Some(0.0),
            views: &sc.views,
            truth: Some(&sc.complete),
            recon: "synthetic",
            captures: "synthetic",
        };
        let force = (k == 1).then_some(Split::Test);
        let out = add_scene(&mut w, &src, &cfg, seed, force).unwrap();
        // Balanced: as many good as bad grasps kept, all of them good or bad.
        assert_eq!(out.entry.kept.good, out.entry.kept.bad, "{:?}", out.entry);
        assert_eq!(out.entry.kept.good, 20, "{:?}", out.entry.labelled);
        let ag = out.agreement.unwrap();
        assert_eq!(ag.rate, 1.0, "the same cloud agrees with itself");
        assert_eq!(
            out.entry.samples.total() + out.entry.skipped_pairs,
            40 * 3,
            "every kept grasp × view is written or counted as skipped"
        );
    }
    w.finish().unwrap()
}

#[test]
fn shards_round_trip_balanced_split_and_reproducible() {
    let dir = tmp("build");
    let m = build(&dir, 7, 50);
    assert_eq!(m.scenes.len(), 2);
    assert_eq!(m.scenes[0].split, Some(Split::Train));
    assert_eq!(m.scenes[1].split, Some(Split::Test));
    assert!(m.shards.len() >= 3, "{} shards", m.shards.len());
    // Each shard holds one scene, in its split; counts add up.
    let (m2, train) = read_split(&dir, Split::Train).unwrap();
    let (_, test) = read_split(&dir, Split::Test).unwrap();
    assert_eq!(m2, m);
    let count = |shards: &[Shard]| {
        shards.iter().fold((0u64, 0u64), |(g, b), s| {
            let (sg, sb) = s.class_counts();
            (g + sg as u64, b + sb as u64)
        })
    };
    assert_eq!(count(&train), (m.counts.train.good, m.counts.train.bad));
    assert_eq!(count(&test), (m.counts.test.good, m.counts.test.bad));
    assert!(train.iter().all(|s| s.scene.iter().all(|&x| x == 0)));
    assert!(test.iter().all(|s| s.scene.iter().all(|&x| x == 1)));
    let region = crop_region(&LabelConfig::default().gripper);
    for s in train.iter().chain(&test) {
        assert!(s.len() <= 50 && s.points_per_sample == 1024);
        for i in 0..s.len() {
            let x = s.sample(i);
            assert_eq!(x.points.len(), 1024);
            assert!(x
                .points
                .iter()
                .all(|p| region.contains(&Pt3::new(p[0], p[1], p[2]))));
            let nr = x.normals.as_ref().unwrap();
            assert!(
                nr.iter().all(|n| n == &[0.0; 3]),
                "views without normals store zeros"
            );
            match x.label {
                1 => assert!(x.mu <= 0.45),
                _ => assert!(x.mu >= 0.75, "{}", x.mu),
            }
            assert!(x.width > 0.0 && x.width <= 0.07);
            assert!((x.view as usize) < 3);
        }
    }
    // No temporary files left; the same seed gives the same bytes.
    let names: Vec<String> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.starts_with('.')), "{names:?}");
    let again = tmp("again");
    build(&again, 7, 50);
    for n in &names {
        assert_eq!(
            std::fs::read(dir.join(n)).unwrap(),
            std::fs::read(again.join(n)).unwrap(),
            "{n} differs between two runs with the same seed"
        );
    }
    numpy_reads(&dir, &m);
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&again).unwrap();
}

/// A Python with NumPy: `$SSGRASP_PYTHON`, else `python3` or `python` if it imports numpy.
fn python_with_numpy() -> Option<String> {
    let mut cands: Vec<String> = std::env::var("SSGRASP_PYTHON").into_iter().collect();
    cands.extend(["python3".into(), "python".into()]);
    cands.into_iter().find(|py| {
        Command::new(py)
            .args(["-c", "import numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// `numpy.load` reads every shard as it is, and we read what `numpy.savez` writes.
fn numpy_reads(dir: &Path, m: &Manifest) {
    let Some(py) = python_with_numpy() else {
        // CI sets SSGRASP_REQUIRE_NUMPY so the check cannot pass there by being skipped.
        assert!(
            std::env::var_os("SSGRASP_REQUIRE_NUMPY").is_none(),
            "SSGRASP_REQUIRE_NUMPY is set but no Python imports numpy (set SSGRASP_PYTHON)"
        );
        eprintln!("numpy not installed: skipping the numpy.load check (set SSGRASP_PYTHON)");
        return;
    };
    let script = r#"
import json, sys, numpy as np
d = sys.argv[1]
m = json.load(open(d + "/manifest.json"))
out = []
for s in m["shards"]:
    z = np.load(d + "/" + s["file"])
    n = z["label"].shape[0]
    assert z["points"].dtype == np.float32 and z["points"].shape == (n, 1024, 3)
    assert z["normals"].shape == (n, 1024, 3)
    assert z["label"].dtype == np.uint8 and z["mu"].dtype == np.float32
    assert z["pose"].shape == (n, 4, 4) and np.allclose(z["pose"][:, 3], [0, 0, 0, 1])
    assert z["scene"].dtype == np.uint32 and z["view"].dtype == np.uint32
    assert int(z["label"].sum()) == s["samples"]["good"]
    out.append(float(z["points"].astype(np.float64).sum()))
np.savez(d + "/from_numpy.npz", points=np.arange(6, dtype=np.float32).reshape(1, 2, 3),
         label=np.array([1], np.uint8), mu=np.array([0.3], np.float32),
         pose=np.eye(4, dtype=np.float32)[None], width=np.array([0.05], np.float32),
         scene=np.array([3], np.uint32), view=np.array([4], np.uint32))
print(json.dumps(out))
"#;
    let o = Command::new(&py)
        .args(["-c", script])
        .arg(dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "numpy.load failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let sums: Vec<f64> = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(sums.len(), m.shards.len());
    for (s, want) in m.shards.iter().zip(&sums) {
        let sh = Shard::read(&dir.join(&s.file)).unwrap();
        let got: f64 = sh.points.iter().map(|&v| v as f64).sum();
        assert!(
            (got - want).abs() < 1e-6 * (1.0 + want.abs()),
            "{got} vs {want}"
        );
    }
    let back = Shard::read(&dir.join("from_numpy.npz")).unwrap();
    assert_eq!(back.len(), 1);
    let x = back.sample(0);
    assert_eq!(x.points, vec![[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]);
    assert_eq!((x.label, x.scene, x.view), (1, 3, 4));
    assert_eq!(x.pose, Iso3::identity());
    std::fs::remove_file(dir.join("from_numpy.npz")).unwrap();
    eprintln!("numpy.load read {} shards ({py})", m.shards.len());
}

fn sample(scene: u32, label: u8) -> Sample {
    Sample {
        points: vec![[0.001, 0.002, 0.003]; 1024],
        normals: None,
        label,
        mu: if label == 1 { 0.3 } else { f32::INFINITY },
        pose: Iso3::translation(0.1, 0.2, 0.3),
        width: 0.04,
        scene,
        view: 2,
    }
}

#[test]
fn interrupted_runs_leave_whole_shards_and_appending_keeps_scenes_apart() {
    let dir = tmp("kill");
    let m = Manifest::new(1, 0.5, 1024, false, 4, serde_json::json!({}));
    let mut w = DatasetWriter::create(&dir, m).unwrap();
    assert!(DatasetWriter::create(
        &dir,
        Manifest::new(1, 0.5, 1024, false, 4, serde_json::json!({}))
    )
    .is_err());
    let (id, split) = w.begin_scene(None).unwrap();
    assert_eq!((id, split), (0, Split::Train));
    for i in 0..10 {
        w.push(&sample(0, (i % 2) as u8)).unwrap();
    }
    assert!(
        w.push(&sample(5, 1)).is_err(),
        "samples of another scene are refused"
    );
    drop(w); // killed: 2 full shards on disk, 2 samples lost
    let m = Manifest::load(&dir).unwrap();
    assert_eq!(m.shards.len(), 2);
    assert_eq!(m.counts.train.total(), 8);
    assert!(m.scenes.is_empty(), "the scene did not finish");
    for p in m.shard_paths(&dir, Split::Train) {
        let s = Shard::read(&p).unwrap();
        assert_eq!(s.len(), 4);
        assert_eq!((s.sample(0).mu, s.sample(1).mu), (f32::INFINITY, 0.3));
        assert_eq!(s.sample(0).pose, Iso3::translation(0.1, 0.2, 0.3));
    }
    // Appending continues after the interrupted scene: scene 1 is a test scene at f = 0.5.
    let mut w = DatasetWriter::append(&dir).unwrap();
    let (id, split) = w.begin_scene(None).unwrap();
    assert_eq!((id, split), (1, Split::Test));
    w.push(&sample(1, 1)).unwrap();
    w.end_scene(Default::default()).unwrap();
    let m = w.finish().unwrap();
    assert_eq!(m.scenes.len(), 1);
    assert_eq!(m.counts.test.good, 1);
    assert_eq!(m.shards.last().unwrap().file, "test_00000.npz");
    // A truncated shard is an error naming the file.
    let p = dir.join("train_00000.npz");
    let bytes = std::fs::read(&p).unwrap();
    std::fs::write(&p, &bytes[..bytes.len() / 2]).unwrap();
    let e = Shard::read(&p).unwrap_err().to_string();
    assert!(e.contains("train_00000.npz"), "{e}");
    assert!(dir.join(MANIFEST).exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn scene_split_rule() {
    let test: Vec<u32> = (0..20)
        .filter(|&i| split_for_scene(i, 0.2) == Split::Test)
        .collect();
    assert_eq!(test, vec![4, 9, 14, 19]);
    assert!((0..10).all(|i| split_for_scene(i, 0.0) == Split::Train));
    assert!((0..10).all(|i| split_for_scene(i, 1.0) == Split::Test));
    let third = (0..30)
        .filter(|&i| split_for_scene(i, 1.0 / 3.0) == Split::Test)
        .count();
    assert_eq!(third, 10);
}

/// Runs the binary; panics with its stderr when it fails. Returns stderr.
fn run_ok(args: &[&std::ffi::OsStr]) -> String {
    let o = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "ssgrasp {args:?} failed: {err}");
    err
}

fn os(s: &str) -> &std::ffi::OsStr {
    s.as_ref()
}

/// The issue's check: on the default pile scene (noise off), labels from the TSDF
/// reconstruction agree with labels from the true geometry on ≥ 90 % of the candidates.
#[test]
fn label_command_on_the_reconstructed_pile_agrees_with_the_truth() {
    let caps = tmp("pile");
    let recon = tmp("pile-recon");
    let out = tmp("pile-label");
    run_ok(&[
        os("scene"),
        os("--views"),
        os("12"),
        os("--out"),
        caps.as_os_str(),
    ]);
    run_ok(&[
        os("reconstruct"),
        os("--captures"),
        caps.as_os_str(),
        os("--out"),
        recon.as_os_str(),
    ]);
    let err = run_ok(&[
        os("label"),
        os("--recon"),
        recon.as_os_str(),
        os("--captures"),
        caps.as_os_str(),
        os("--out"),
        out.as_os_str(),
        os("--seed"),
        os("1"),
    ]);
    assert!(err.contains("label agreement"), "{err}");
    let m = Manifest::load(&out).unwrap();
    let s = &m.scenes[0];
    let a = s.agreement.as_ref().unwrap();
    let rate = a["rate"].as_f64().unwrap();
    assert!(rate >= 0.9, "agreement {rate}: {a}");
    assert_eq!(s.kept.good, 100, "{s:?}");
    assert_eq!(s.kept.bad, 100, "{s:?}");
    assert!(m.counts.train.total() > 1000, "{:?}", m.counts);
    eprintln!("pile: label agreement {rate:.3}, kept {}", a["kept_rate"]);
    for d in [caps, recon, out] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

#[test]
fn label_command_on_a_simulated_capture() {
    let bin = env!("CARGO_BIN_EXE_ssgrasp");
    let caps = tmp("caps");
    let st = Command::new(bin)
        .args(["scene", "--scene", "single", "--views", "4", "--out"])
        .arg(&caps)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let out = tmp("label");
    let st = Command::new(bin)
        .args([
            "label",
            "--merge-views",
            "--grasps",
            "20",
            "--seed",
            "3",
            "--split",
            "test",
        ])
        .arg("--recon")
        .arg(&caps)
        .arg("--captures")
        .arg(&caps)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&st.stderr);
    assert!(st.status.success(), "{err}");
    assert!(err.contains("label agreement"), "{err}");
    let m = Manifest::load(&out).unwrap();
    assert_eq!(m.scenes.len(), 1);
    assert_eq!(m.scenes[0].split, Some(Split::Test));
    assert!(m.scenes[0].agreement.is_some());
    assert!(m.counts.test.total() > 0, "{m:?}");
    // Without --append an existing dataset is refused.
    let st = Command::new(bin)
        .args(["label", "--merge-views", "--recon"])
        .arg(&caps)
        .arg("--captures")
        .arg(&caps)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("already holds a dataset"));
    // A reconstruction directory without complete.ply is an error naming the file.
    let st = Command::new(bin)
        .args(["label", "--recon"])
        .arg(&caps)
        .arg("--captures")
        .arg(&caps)
        .arg("--out")
        .arg(tmp("none"))
        .output()
        .unwrap();
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("complete.ply"));
    std::fs::remove_dir_all(&caps).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}
