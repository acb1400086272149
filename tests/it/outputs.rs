//! The output-folder rule through the binary: a command writes only into a new or empty folder
//! or its own earlier output (replaced only with `--overwrite`, and only its own files), never
//! into its inputs, and one output folder has one run at a time.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ssgrasp(args: &[&str], out: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .arg("--out")
        .arg(out)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-outputs-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

const SCENE: [&str; 5] = ["scene", "--views", "2", "--seed", "1"];

#[test]
fn scene_never_deletes_what_it_did_not_write() {
    let d = tmp("scene");
    // A folder of someone else's files: refused, with or without --overwrite, files kept.
    std::fs::write(d.join("thesis.tex"), "mine").unwrap();
    for extra in [&[][..], &["--overwrite"][..]] {
        let args: Vec<&str> = SCENE.iter().copied().chain(extra.iter().copied()).collect();
        let o = ssgrasp(&args, &d);
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(stderr(&o).contains("thesis.tex"), "{}", stderr(&o));
        assert_eq!(
            std::fs::read_to_string(d.join("thesis.tex")).unwrap(),
            "mine"
        );
    }
    // Its own earlier output, with a note the user added: --overwrite replaces only its files.
    let out = d.join("caps");
    let o = ssgrasp(&SCENE, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::write(out.join("notes.txt"), "keep").unwrap();
    std::fs::write(out.join("depth_099.png"), "an old frame").unwrap();
    let o = ssgrasp(&SCENE, &out);
    assert_eq!(o.status.code(), Some(1));
    assert!(stderr(&o).contains("--overwrite"), "{}", stderr(&o));
    let args: Vec<&str> = SCENE.iter().copied().chain(["--overwrite"]).collect();
    let o = ssgrasp(&args, &out);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(out.join("notes.txt")).unwrap(),
        "keep"
    );
    assert!(
        !out.join("depth_099.png").exists(),
        "the old capture's frames are its own"
    );
    assert!(out.join("camera.json").exists() && out.join("truth.json").exists());
    // No partial folder or lock is left beside it.
    let left: Vec<String> = std::fs::read_dir(&d)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with('.'))
        .collect();
    assert!(left.is_empty(), "{left:?}");
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn reconstruct_never_writes_into_its_captures() {
    let d = tmp("recon");
    let caps = d.join("caps");
    let o = ssgrasp(&SCENE, &caps);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read_dir(&caps).unwrap().count();
    for out in [caps.clone(), caps.join("recon"), d.clone()] {
        let o = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
            .args(["reconstruct", "--overwrite", "--captures"])
            .arg(&caps)
            .arg("--out")
            .arg(&out)
            .output()
            .unwrap();
        assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
        assert!(stderr(&o).contains("overlaps the input"), "{}", stderr(&o));
    }
    assert_eq!(std::fs::read_dir(&caps).unwrap().count(), before);
    assert!(caps.join("camera.json").exists());
    let _ = std::fs::remove_dir_all(&d);
}

#[test]
fn collect_refuses_a_foreign_folder_and_a_folder_in_use() {
    let d = tmp("collect");
    std::fs::write(d.join("results.csv"), "mine").unwrap();
    let o = ssgrasp(&["collect", "--samples", "10"], &d);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("results.csv"), "{}", stderr(&o));
    assert_eq!(
        std::fs::read_to_string(d.join("results.csv")).unwrap(),
        "mine"
    );
    assert!(!d.join("manifest.json").exists());
    // A live process holding the folder's lock (this test process) keeps a second run out.
    let data = d.join("data");
    let lock = ssgrasp::outputs::OutLock::acquire(&data, "collect").unwrap();
    let o = ssgrasp(&["collect", "--samples", "10"], &data);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(
        stderr(&o).contains("in use by another run"),
        "{}",
        stderr(&o)
    );
    assert!(!data.join("manifest.json").exists());
    drop(lock);
    let _ = std::fs::remove_dir_all(&d);
}
