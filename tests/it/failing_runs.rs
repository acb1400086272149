//! A failing command leaves no output of its own behind (issue 19, item 6): `label` on a
//! truncated cloud and `collect` on a scene it cannot arrange leave their output folder as it
//! was, so a rerun with good input is not refused.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-failing-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn ssgrasp(args: &[&str], paths: &[(&str, &Path)]) -> Output {
    let mut c = Command::new(env!("CARGO_BIN_EXE_ssgrasp"));
    c.args(args);
    for (flag, p) in paths {
        c.arg(flag).arg(p);
    }
    c.output().unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The names and bytes of every file under `dir` (hidden ones too), sorted.
fn snapshot(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .map(|p| {
            let name = p.file_name().unwrap().to_string_lossy().into_owned();
            (name, std::fs::read(&p).unwrap())
        })
        .collect();
    v.sort();
    v
}

/// The folder `dir`'s parent holds no partial folder or lock of `dir` after a run.
fn no_leftovers_beside(dir: &Path) {
    let name = dir.file_name().unwrap().to_string_lossy().into_owned();
    for e in std::fs::read_dir(dir.parent().unwrap()).unwrap() {
        let n = e.unwrap().file_name().to_string_lossy().into_owned();
        assert!(
            !(n.starts_with(&format!(".{name}."))
                && (n.contains("partial") || n.ends_with(".lock"))),
            "{n} left beside {}",
            dir.display()
        );
    }
}

#[test]
fn a_failing_label_leaves_the_dataset_folder_as_it_was() {
    let root = tmp("label");
    let caps = root.join("caps");
    let o = ssgrasp(
        &["scene", "--scene", "single", "--views", "3"],
        &[("--out", &caps)],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    // A reconstruction whose complete.ply ends inside its first vertex.
    let recon = root.join("recon");
    std::fs::create_dir_all(&recon).unwrap();
    let mut ply = b"ply\nformat binary_little_endian 1.0\nelement vertex 1000\n".to_vec();
    for p in ["x", "y", "z", "nx", "ny", "nz"] {
        ply.extend_from_slice(format!("property float {p}\n").as_bytes());
    }
    ply.extend_from_slice(b"end_header\nabc");
    std::fs::write(recon.join("complete.ply"), &ply).unwrap();
    let out = root.join("data");
    let label = |extra: &[&str], recon: &Path| {
        let mut args = vec!["label", "--grasps", "10", "--split", "train"];
        args.extend_from_slice(extra);
        ssgrasp(
            &args,
            &[("--recon", recon), ("--captures", &caps), ("--out", &out)],
        )
    };
    let o = label(&[], &recon);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("complete.ply"), "{}", stderr(&o));
    assert!(
        !out.exists(),
        "a failed label left {:?}",
        std::fs::read_dir(&out).map(|d| d.count())
    );
    no_leftovers_beside(&out);
    // The rerun with good input is not refused.
    let o = label(&["--merge-views"], &caps);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = snapshot(&out);
    assert!(before.iter().any(|(n, _)| n == "manifest.json"));
    // A failing --append leaves the dataset byte for byte as it was.
    let o = label(&["--append"], &recon);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(snapshot(&out), before);
    no_leftovers_beside(&out);
    // And a good --append adds a scene.
    let o = label(&["--append", "--merge-views"], &caps);
    assert!(o.status.success(), "{}", stderr(&o));
    let m = ssgrasp::dataset::Manifest::load(&out).unwrap();
    assert_eq!(m.scenes.len(), 2);
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn a_collect_that_fails_before_any_sample_leaves_nothing() {
    let root = tmp("collect");
    std::fs::create_dir_all(&root).unwrap();
    // A packed region narrower than any object: the first arrangement fails.
    let lib = concat!(env!("CARGO_MANIFEST_DIR"), "/scenes/objects.toml");
    let scene = root.join("tight.toml");
    std::fs::write(
        &scene,
        format!(
            "name = \"tight\"\nseed = 1\nlibrary = {lib:?}\n[table]\ntop_z = 0.0\n\
             center = [0.5, 0.0]\nsize = [0.6, 0.8]\nthickness = 0.05\nfriction = 0.5\n\
             [objects]\ndraw = 1\nsplit = \"test\"\n[arrangement]\nmode = \"packed\"\n\
             center = [0.5, 0.0]\nsize = [0.03, 0.03]\nclearance = 0.002\n"
        ),
    )
    .unwrap();
    let collect = |out: &Path| {
        ssgrasp(
            &["collect", "--samples", "10", "--views", "2"],
            &[("--scene", &scene), ("--out", out)],
        )
    };
    // A new folder: not even the folder is left.
    let out = root.join("new");
    let o = collect(&out);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert!(stderr(&o).contains("tight.toml"), "{}", stderr(&o));
    assert!(
        !out.exists(),
        "{:?}",
        std::fs::read_dir(&out).map(|d| d.count())
    );
    no_leftovers_beside(&out);
    // An existing empty folder stays, empty.
    let out = root.join("empty");
    std::fs::create_dir_all(&out).unwrap();
    let o = collect(&out);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(snapshot(&out), vec![]);
    std::fs::remove_dir_all(&root).unwrap();
}
