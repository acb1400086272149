//! Seeded robustness tests of the text and image files the product reads, through their public
//! loaders (≥ 10^4 mutated inputs each: truncations, bit flips, numbers and binary size fields
//! set to 0, 2^31, 2^32−1, 2^64−1 and worse): every load is Ok or an error naming the file,
//! none panics. (PLY, OBJ and truth.json: `src/recon/fuzz_tests.rs`; model files, npy/npz,
//! LZ4, MCAP, CDR: beside their parsers.)

use ssgrasp::camera::capture_io::write_captures;
use ssgrasp::camera::{Captures, DepthFrame, Intrinsics};
use ssgrasp::dataset::{DatasetWriter, Manifest, Sample, SceneEntry, Split};
use ssgrasp::math::Iso3;
use ssgrasp::object::{ObjectLibrary, SceneSpec};
use ssgrasp::rng::mutate::{mutants, put};
use ssgrasp::rng::mutate_text::{self, exercise, through_file};
use ssgrasp::robot::RobotModel;
use ssgrasp::robot_file::RobotConfig;
use std::path::{Path, PathBuf};

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-fuzz-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn mutated_manifests_are_errors_naming_the_file() {
    let d = dir("manifest");
    let m = Manifest::new(
        5,
        0.5,
        8,
        false,
        4,
        serde_json::json!({"grasps": 20, "mu": [3.0, 0.5]}),
    );
    let mut w = DatasetWriter::create(&d, m).unwrap();
    for split in [Split::Train, Split::Test] {
        let (id, _) = w.begin_scene(Some(split)).unwrap();
        for i in 0..6u32 {
            w.push(&Sample {
                points: vec![[0.01, 0.02, i as f32 * 0.01]; 8],
                normals: None,
                label: (i % 2) as u8,
                mu: 0.5,
                pose: Iso3::identity(),
                width: 0.03,
                scene: id,
                view: i,
            })
            .unwrap();
        }
        w.end_scene(SceneEntry::default()).unwrap();
    }
    w.finish().unwrap();
    let path = d.join("manifest.json");
    let valid = std::fs::read(&path).unwrap();
    let load = |p: &Path| Manifest::load(p.parent().unwrap());
    let (n, _) = exercise(
        "manifest.json",
        "manifest.json",
        mutate_text::mutants(&valid, 81, 10_000),
        through_file(&path, load),
    );
    assert!(n >= 10_000);
    // Through the reader of a split too (its errors name the manifest or a shard it lists).
    let folder = d.display().to_string();
    exercise(
        "manifest.json + shards",
        &folder,
        mutate_text::mutants(&valid, 83, 2_000),
        through_file(&path, |p| {
            ssgrasp::dataset::read_split(p.parent().unwrap(), Split::Train)
        }),
    );
    // A type error names the field path.
    let text = String::from_utf8(valid)
        .unwrap()
        .replacen("\"good\": 3", "\"good\": \"3\"", 1);
    std::fs::write(&path, text).unwrap();
    let e = Manifest::load(&d).unwrap_err().to_string();
    assert!(
        e.contains("manifest.json: field `counts.train.good`: invalid type"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).ok();
}

/// Two 8×6 frames written as a capture directory.
fn capture(d: &Path) {
    let k = Intrinsics {
        width: 8,
        height: 6,
        fx: 10.0,
        fy: 10.0,
        cx: 4.0,
        cy: 3.0,
    };
    let frames: Vec<DepthFrame> = (0..2)
        .map(|f| DepthFrame {
            intrinsics: k,
            depth: (0..48).map(|i| 0.3 + 0.001 * (i + f) as f32).collect(),
            t_world_cam: Iso3::translation(0.5, 0.0, 0.5),
            timestamp: f as f64,
            joints: vec![0.1; 7],
        })
        .collect();
    write_captures(d, &frames).unwrap();
}

/// `bytes` with the CRC of its IHDR chunk at `at` (its length field) recomputed, unless that
/// length no longer says 13.
fn fix_crc(bytes: &mut [u8], at: usize) {
    let len = u32::from_be_bytes(bytes[at..at + 4].try_into().unwrap()) as usize;
    if len != 13 || bytes.len() < at + 12 + len {
        return;
    }
    let crc = ssgrasp::ros::mcap::crc32(&bytes[at + 4..at + 8 + len]);
    bytes[at + 8 + len..at + 12 + len].copy_from_slice(&crc.to_be_bytes());
}

#[test]
fn mutated_captures_are_errors_naming_the_file() {
    let d = dir("capture");
    capture(&d);
    let json = d.join("camera.json");
    let valid = std::fs::read(&json).unwrap();
    let first: serde_json::Value = serde_json::from_slice(&valid).unwrap();
    let png = d.join(first["frames"][0]["file"].as_str().unwrap());
    let png_name = png.file_name().unwrap().to_string_lossy().into_owned();
    let valid_png = std::fs::read(&png).unwrap();
    assert_eq!(Captures::load(&d).unwrap().frames.len(), 2);
    let load = |_: &Path| Captures::load(&d);
    // Its errors name camera.json, or the frame file whose content a changed field (such as
    // `depth_scale`) makes implausible.
    let folder = d.display().to_string();
    let (n, _) = exercise(
        "camera.json",
        &folder,
        mutate_text::mutants(&valid, 87, 10_000),
        through_file(&json, load),
    );
    assert!(n >= 10_000);
    std::fs::write(&json, &valid).unwrap();
    // The PNG: IHDR width and height (big endian) and random words set to the sizes, with and
    // without a valid IHDR CRC, truncations and bit flips.
    let ihdr = [(16, 4), (20, 4)];
    let inputs = mutants(&valid_png, &ihdr, 89, 10_000)
        .enumerate()
        .map(|(i, mut b)| {
            if i % 2 == 0 && b.len() >= 33 {
                fix_crc(&mut b, 8);
            }
            b
        });
    let (n, _) = exercise("depth png", &png_name, inputs, through_file(&png, load));
    assert!(n >= 10_000);
    // A header asking for 2^31 × 2^31 / 65535 × 65535 pixels: refused before allocating.
    for (w, h) in [
        (1u64 << 31, 1u64 << 31),
        (65_535, 65_535),
        (u32::MAX as u64, 1),
    ] {
        let mut b = valid_png.clone();
        put(&mut b, 16, 4, (w as u32).swap_bytes() as u64);
        put(&mut b, 20, 4, (h as u32).swap_bytes() as u64);
        fix_crc(&mut b, 8);
        std::fs::write(&png, &b).unwrap();
        let e = Captures::load(&d).unwrap_err().to_string();
        assert!(e.contains(&png_name), "{e}");
    }
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn mutated_scene_and_library_files_are_errors_naming_the_file() {
    let d = dir("scene");
    let lib_text = include_str!("../../scenes/objects.toml");
    let lib_path = d.join("objects.toml");
    std::fs::write(&lib_path, lib_text).unwrap();
    let mut total = 0;
    for name in ["single", "pile", "packed"] {
        let text = match name {
            "single" => include_str!("../../scenes/single.toml"),
            "pile" => include_str!("../../scenes/pile.toml"),
            _ => include_str!("../../scenes/packed.toml"),
        };
        let path = d.join(format!("{name}.toml"));
        std::fs::write(&path, text).unwrap();
        SceneSpec::load_with_library(&path).unwrap();
        let file = format!("{name}.toml");
        // The scene parser and checks (what `load` does before it reads the library)…
        let parse = |p: &Path| {
            let text = std::fs::read_to_string(p).map_err(|e| ssgrasp::Error::io(p, e))?;
            SceneSpec::from_toml_str(&text, p)
        };
        total += exercise(
            "scene toml",
            &file,
            mutate_text::mutants(text.as_bytes(), 91, 3_400),
            through_file(&path, parse),
        )
        .0;
        // …and whole loads, which read the library the file names and check its names.
        exercise(
            "scene toml + library",
            &file,
            mutate_text::mutants(text.as_bytes(), 92, 300),
            through_file(&path, |p: &Path| SceneSpec::load(p)),
        );
    }
    assert!(total >= 10_000);
    // The library builds every object's geometry per load (slow): 10^2 of them.
    ObjectLibrary::load(&lib_path).unwrap();
    exercise(
        "library toml",
        "objects.toml",
        mutate_text::mutants(lib_text.as_bytes(), 93, 100),
        through_file(&lib_path, |p: &Path| ObjectLibrary::load(p)),
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn mutated_robot_files_are_errors_naming_the_file() {
    let d = dir("robot");
    let text = include_str!("../../robots/real_arm.example.toml");
    let path = d.join("arm.toml");
    std::fs::write(&path, text).unwrap();
    std::fs::write(d.join("ssgrasp_arm.urdf"), ssgrasp::robot::DEFAULT_URDF).unwrap();
    let model = RobotModel::default_arm();
    let load = |p: &Path| -> ssgrasp::Result<()> {
        let c = RobotConfig::load(p)?;
        c.t_hand_cam()?;
        c.safety_limits(&model).map(|_| ())
    };
    load(&path).unwrap();
    // Every error names arm.toml (a URDF it names that cannot be read too, after the file).
    let (mut unnamed, folder) = (0, d.display().to_string());
    let (n, _) = exercise(
        "robot toml",
        &folder,
        mutate_text::mutants(text.as_bytes(), 97, 10_000),
        |b: &[u8]| {
            std::fs::write(&path, b).unwrap();
            let e = load(&path).err()?.to_string();
            unnamed += usize::from(!e.contains("arm.toml"));
            Some(e)
        },
    );
    assert_eq!(
        unnamed, 0,
        "robot-file errors that do not name the robot file"
    );
    assert!(n >= 10_000);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn mutated_urdfs_are_errors_naming_the_file() {
    let d = dir("urdf");
    let path = d.join("arm.urdf");
    let text = ssgrasp::robot::DEFAULT_URDF;
    std::fs::write(&path, text).unwrap();
    RobotModel::load(&path).unwrap();
    let (n, _) = exercise(
        "urdf",
        "arm.urdf",
        mutate_text::mutants(text.as_bytes(), 101, 10_000),
        through_file(&path, |p: &Path| RobotModel::load(p)),
    );
    assert!(n >= 10_000);
    std::fs::remove_dir_all(&d).ok();
}
