//! The `ssgrasp scene` command end to end: files written, formats, and bad input.

use std::path::Path;
use std::process::Command;

fn ssgrasp() -> Command {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
}

fn tmp(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn scene_writes_captures_truth_and_meshes() {
    let out = tmp("scene");
    let st = ssgrasp()
        .args([
            "scene", "--scene", "packed", "--views", "3", "--seed", "3", "--out",
        ])
        .arg(&out)
        .output()
        .unwrap();
    assert!(
        st.status.success(),
        "stderr: {}",
        String::from_utf8_lossy(&st.stderr)
    );
    let cam: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("camera.json")).unwrap()).unwrap();
    assert_eq!(cam["width"], 640);
    assert_eq!(cam["depth_scale"].as_f64(), Some(1000.0));
    let frames = cam["frames"].as_array().unwrap();
    assert!(!frames.is_empty() && frames.len() <= 3);
    for f in frames {
        let t = f["T_world_cam"].as_array().unwrap();
        assert_eq!(t.len(), 4);
        assert_eq!(
            t[3].as_array()
                .unwrap()
                .iter()
                .map(|v| v.as_f64().unwrap())
                .collect::<Vec<_>>(),
            vec![0.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(f["joints"].as_array().unwrap().len(), 7);
        let png = out.join(f["file"].as_str().unwrap());
        let (w, h, depth) = ssgrasp::camera::capture_io::read_depth_png(&png, 1000.0).unwrap();
        assert_eq!((w, h), (640, 480));
        let valid = depth.iter().filter(|d| **d > 0.0).count();
        assert!(valid > 640 * 480 / 4, "only {valid} pixels with depth");
        assert!(depth.iter().all(|d| *d == 0.0 || (0.05..2.0).contains(d)));
    }
    // The captures load back through the reader that `reconstruct` uses.
    let caps = ssgrasp::camera::capture_io::Captures::load(&out).unwrap();
    assert_eq!(caps.frames.len(), frames.len());
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("truth.json")).unwrap()).unwrap();
    let objects = truth["objects"].as_array().unwrap();
    assert_eq!(
        objects.len() + truth["fell_off"].as_array().unwrap().len(),
        6
    );
    for o in objects {
        let mesh = out.join(o["mesh"].as_str().unwrap());
        let text = std::fs::read_to_string(&mesh).unwrap();
        assert!(
            text.lines().filter(|l| l.starts_with("v ")).count() >= 8,
            "{}",
            mesh.display()
        );
        assert!(["fruit", "box", "column"].contains(&o["category"].as_str().unwrap()));
    }
    assert_eq!(truth["table"]["top_z"].as_f64(), Some(0.0));
    // A second run without --overwrite refuses and leaves the capture alone.
    let again = ssgrasp()
        .args(["scene", "--scene", "packed", "--views", "1", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--overwrite"));
    assert!(out.join("camera.json").exists());
    std::fs::remove_dir_all(&out).unwrap();
}

fn write(dir: &Path, name: &str, text: &str) -> std::path::PathBuf {
    std::fs::create_dir_all(dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn bad_scene_files_are_clear_errors_and_write_nothing() {
    let dir = tmp("bad");
    let lib = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/objects.toml"))
        .unwrap();
    write(&dir, "objects.toml", &lib);
    let good = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/packed.toml"))
        .unwrap();
    let cases = [
        (
            "unknown_key.toml",
            good.replacen("[table]", "[table]\ncolour = \"red\"", 1),
            "colour",
        ),
        (
            "unknown_object.toml",
            good.replacen("[objects]", "[objects]\nnames = [\"no_such_fruit\"]", 1)
                .replace("draw = 6", "")
                .replace("split = \"test\"", ""),
            "no_such_fruit",
        ),
        ("malformed.toml", "seed = [".to_string(), "malformed.toml"),
    ];
    for (name, text, needle) in cases {
        let p = write(&dir, name, &text);
        let out = dir.join(format!("out_{name}"));
        let r = ssgrasp()
            .args(["scene", "--views", "1", "--scene"])
            .arg(&p)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success(), "{name} should fail");
        assert!(
            err.contains(needle),
            "{name}: error should name {needle}: {err}"
        );
        assert!(
            err.contains(name),
            "{name}: error should name the file: {err}"
        );
        assert!(!out.exists(), "{name}: nothing may be written");
    }
    let missing = ssgrasp()
        .args(["scene", "--scene", "/no/such/scene.toml", "--out"])
        .arg(dir.join("x"))
        .output()
        .unwrap();
    assert!(!missing.status.success());
    assert!(String::from_utf8_lossy(&missing.stderr).contains("/no/such/scene.toml"));
    std::fs::remove_dir_all(&dir).unwrap();
}
