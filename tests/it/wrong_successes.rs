//! Runs that used to succeed on wrong input (issue 19, item 7): manifest counts that disagree
//! with the shards, a checkpoint passed as a model, a URDF whose gripper is not the one the
//! planner uses, and a URDF whose root element is not `<robot>`.

use ssgrasp::dataset::{DatasetWriter, Manifest, Sample, SceneEntry, Split};
use ssgrasp::learn::{self, file, ModelSpec, Net, PointNetConfig};
use ssgrasp::math::Iso3;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-wrong-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn run(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .output()
        .unwrap()
}

fn failure(args: &[&str]) -> String {
    let o = run(args);
    let e = String::from_utf8_lossy(&o.stderr).into_owned();
    assert_eq!(o.status.code(), Some(1), "{args:?}: {e}");
    e
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// A dataset of 32-point crops: scene 0 (train) and scene 1 (test), 12 samples each (6 good,
/// 6 bad) in one shard per scene.
fn dataset(dir: &Path) {
    dataset_of(dir, 32)
}

/// A dataset of 12 samples a split with `n` points each.
fn dataset_of(dir: &Path, n: usize) {
    let m = Manifest::new(1, 0.5, n, false, 12, serde_json::json!({}));
    let mut w = DatasetWriter::create(dir, m).unwrap();
    for split in [Split::Train, Split::Test] {
        let (id, _) = w.begin_scene(Some(split)).unwrap();
        for i in 0..12u32 {
            w.push(&Sample {
                points: (0..n)
                    .map(|k| [k as f32 * 1e-3, i as f32 * 1e-3, 0.0])
                    .collect(),
                normals: None,
                label: (i % 2) as u8,
                mu: 0.5,
                pose: Iso3::identity(),
                width: 0.03,
                scene: id,
                view: 0,
            })
            .unwrap();
        }
        w.end_scene(SceneEntry::default()).unwrap();
    }
    w.finish().unwrap();
}

/// `dir`'s manifest with `edit` applied to its JSON.
fn edit_manifest(dir: &Path, edit: impl Fn(&mut serde_json::Value)) {
    let p = dir.join("manifest.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&p).unwrap()).unwrap();
    edit(&mut v);
    std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
}

fn tiny_model(path: &Path) -> (ModelSpec, Net) {
    let spec = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(PointNetConfig::tiny())
    };
    let net = Net::new(&spec, 1, &learn::cpu());
    file::save_model(path, &spec, &net, serde_json::json!({})).unwrap();
    (spec, net)
}

#[test]
fn manifest_counts_that_disagree_with_the_shards_are_errors() {
    let root = tmp("counts");
    let model = root.join("m.ssg");
    tiny_model(&model);
    let good = root.join("good");
    dataset(&good);
    let o = run(&[
        "eval",
        "--model",
        s(&model),
        "--data",
        s(&good),
        "--out",
        s(&root.join("e.json")),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The train counts ×10: the manifest's counts disagree with its shards.
    let tenfold = root.join("tenfold");
    dataset(&tenfold);
    edit_manifest(&tenfold, |v| {
        v["counts"]["train"]["good"] = serde_json::json!(60);
        v["counts"]["train"]["bad"] = serde_json::json!(60);
    });
    let out = root.join("model.ssg");
    for e in [
        failure(&[
            "train",
            "--data",
            s(&tenfold),
            "--out",
            s(&out),
            "--epochs",
            "1",
            "--preset",
            "tiny",
            "--quiet",
        ]),
        failure(&[
            "eval",
            "--model",
            s(&model),
            "--data",
            s(&tenfold),
            "--split",
            "train",
        ]),
    ] {
        assert!(
            e.contains("tenfold/manifest.json")
                && e.contains("counts.train: 120 samples")
                && e.contains("hold 12"),
            "{e}"
        );
    }
    assert!(!out.exists());
    // The test shard's entry 5 too few (and the counts with it): the shard holds more.
    let short = root.join("short");
    dataset(&short);
    edit_manifest(&short, |v| {
        let test = v["shards"]
            .as_array_mut()
            .unwrap()
            .iter_mut()
            .find(|s| s["split"] == "test")
            .unwrap();
        test["samples"]["good"] = serde_json::json!(1);
        v["counts"]["test"]["good"] = serde_json::json!(1);
    });
    for e in [
        failure(&[
            "train",
            "--data",
            s(&short),
            "--out",
            s(&out),
            "--epochs",
            "1",
            "--preset",
            "tiny",
            "--quiet",
        ]),
        failure(&["eval", "--model", s(&model), "--data", s(&short)]),
    ] {
        assert!(
            e.contains("short/test_00000.npz")
                && e.contains("holds 12 samples")
                && e.contains("lists 7"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_checkpoint_is_not_a_model() {
    let root = tmp("ckpt");
    let model = root.join("m.ssg");
    let (spec, net) = tiny_model(&model);
    let ckpt = root.join("m.ssg.ckpt");
    let header = file::Header {
        kind: file::FileKind::Checkpoint,
        spec,
        info: serde_json::json!({}),
    };
    let w = file::net_bytes(&net).unwrap();
    file::write_container(&ckpt, &header, &[&w, b"optimizer"]).unwrap();
    let data = root.join("data");
    dataset(&data);
    let caps = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/sim_session");
    for e in [
        failure(&["eval", "--model", s(&ckpt), "--data", s(&data)]),
        failure(&["plan", "--captures", caps, "--model", s(&ckpt)]),
    ] {
        assert!(
            e.contains("m.ssg.ckpt") && e.contains("is a training checkpoint"),
            "{e}"
        );
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn plan_refuses_a_urdf_with_another_gripper_or_another_root_element() {
    let root = tmp("urdf");
    let arm = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/robots/ssgrasp_arm.urdf"
    ))
    .unwrap();
    let caps = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/sim_session");
    let variants = [
        // Fingers that open 1.0 m against the geometry's 7 cm.
        (
            "wide",
            arm.replace("upper=\"0.035\"", "upper=\"0.5\""),
            "opens 1.000 m",
        ),
        (
            "robo",
            arm.replace("<robot ", "<robo ")
                .replace("</robot>", "</robo>"),
            "root element is <robo>",
        ),
    ];
    for (name, text, what) in variants {
        assert_ne!(text, arm, "{name}: the edit changed nothing");
        std::fs::write(root.join(format!("{name}.urdf")), text).unwrap();
        let robot = root.join(format!("{name}.toml"));
        std::fs::write(&robot, format!("urdf = \"{name}.urdf\"\n")).unwrap();
        let e = failure(&["plan", "--captures", caps, "--robot", s(&robot)]);
        assert!(
            e.contains(&format!("{name}.urdf")) && e.contains(what),
            "{e}"
        );
    }
    // The arm itself, through a robot file, still plans.
    std::fs::write(root.join("arm.urdf"), &arm).unwrap();
    std::fs::write(root.join("arm.toml"), "urdf = \"arm.urdf\"\n").unwrap();
    let o = run(&[
        "plan",
        "--captures",
        caps,
        "--robot",
        s(&root.join("arm.toml")),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_model_trained_for_another_gripper_is_refused_by_the_planner() {
    use ssgrasp::plan::learned::planner;
    use ssgrasp::robot::GripperGeometry;
    let root = tmp("gripper");
    let (spec, net) = tiny_model(&root.join("unused.ssg"));
    let panda_like = GripperGeometry {
        max_opening: 0.0797,
        finger_length: 0.0463,
        ..GripperGeometry::default()
    };
    let model = root.join("panda.ssg");
    file::save_model(
        &model,
        &spec,
        &net,
        serde_json::json!({ "gripper": panda_like }),
    )
    .unwrap();
    let plan = |g: GripperGeometry| {
        planner(&model, Default::default(), Default::default(), g).map(|p| p.name())
    };
    let e = plan(GripperGeometry::default()).err().unwrap().to_string();
    assert!(
        e.contains("panda.ssg") && e.contains("max_opening") && e.contains("this arm"),
        "{e}"
    );
    assert!(plan(panda_like).is_ok());
    // A model file without the record (older files) plans as before.
    assert!(planner(
        &root.join("unused.ssg"),
        Default::default(),
        Default::default(),
        GripperGeometry::default()
    )
    .is_ok());
}

#[test]
fn training_records_the_datasets_gripper_in_the_model() {
    let root = tmp("records");
    let data = root.join("data");
    dataset_of(&data, 1024);
    let gripper = serde_json::json!(ssgrasp::robot::GripperGeometry::default());
    edit_manifest(&data, |v| v["config"]["gripper"] = gripper.clone());
    let model = root.join("m.ssg");
    let o = run(&[
        "train",
        "--data",
        s(&data),
        "--model",
        "pointnet",
        "--preset",
        "tiny",
        "--epochs",
        "1",
        "--out",
        s(&model),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (_, _, info) = file::load_model(&model, &learn::cpu()).unwrap();
    assert_eq!(info["gripper"], gripper, "{info}");
}
