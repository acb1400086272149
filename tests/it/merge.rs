//! `ssgrasp merge`: two `collect --shard I/2` parts of a tiny run joined into one dataset, and
//! the parts it must refuse (the same part twice, a missing part, an incomplete part).

use ssgrasp::dataset::{read_split, Manifest, Split};
use std::collections::HashSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn ssgrasp(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
        .args(args)
        .output()
        .unwrap()
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-merge-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

fn collect_part(out: &Path, shard: &str) {
    let o = out.display().to_string();
    let st = ssgrasp(&[
        "collect",
        "--samples",
        "250",
        "--views",
        "5",
        "--set",
        "label.grasps=16",
        "--set",
        "label.max_views=3",
        "--pushes",
        "1",
        "--seed",
        "7",
        "--shard",
        shard,
        "--out",
        &o,
    ]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
}

fn merge(out: &Path, parts: &[&Path]) -> Output {
    let mut args = vec![
        "merge".to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(parts.iter().map(|p| p.display().to_string()));
    let a: Vec<&str> = args.iter().map(String::as_str).collect();
    ssgrasp(&a)
}

#[test]
fn merges_two_shards_and_refuses_bad_parts() {
    let (p0, p1) = (tmp("p0"), tmp("p1"));
    collect_part(&p0, "0/2");
    collect_part(&p1, "1/2");
    let (m0, m1) = (Manifest::load(&p0).unwrap(), Manifest::load(&p1).unwrap());
    let n = |m: &Manifest| m.counts.train.total() + m.counts.test.total();
    assert_eq!((n(&m0), n(&m1)), (125, 125), "each shard holds its quota");

    let out = tmp("out");
    let st = merge(&out, &[&p0, &p1]);
    assert!(
        st.status.success(),
        "{}",
        String::from_utf8_lossy(&st.stderr)
    );
    let (m, train) = read_split(&out, Split::Train).unwrap();
    let (_, test) = read_split(&out, Split::Test).unwrap();
    assert_eq!(n(&m), 250);
    assert_eq!(
        m.counts.train.total(),
        m0.counts.train.total() + m1.counts.train.total()
    );
    assert_eq!(
        m.counts.test.total(),
        m0.counts.test.total() + m1.counts.test.total()
    );
    assert_eq!(m.scenes.len(), m0.scenes.len() + m1.scenes.len());
    let rows: usize = train.iter().chain(&test).map(|s| s.len()).sum();
    assert_eq!(rows as u64, 250, "the shards hold every sample once");
    // Scene ids unique, each scene's split kept, no (scene, view, pose) row twice.
    let ids: HashSet<u32> = m.scenes.iter().map(|s| s.id).collect();
    assert_eq!(ids.len(), m.scenes.len());
    let splits = |m: &Manifest| {
        let mut v: Vec<(String, Split)> = m
            .scenes
            .iter()
            .map(|s| (s.recon.clone(), s.split.unwrap()))
            .collect();
        v.sort_by(|a, b| a.0.cmp(&b.0));
        v
    };
    let mut want = splits(&m0);
    want.extend(splits(&m1));
    want.sort_by(|a, b| a.0.cmp(&b.0));
    assert_eq!(splits(&m), want, "every scene keeps its split");
    let mut seen = HashSet::new();
    for (split, shards) in [(Split::Train, &train), (Split::Test, &test)] {
        for s in shards.iter() {
            for i in 0..s.len() {
                let scene = s.scene[i];
                assert!(ids.contains(&scene));
                let entry = m.scenes.iter().find(|e| e.id == scene).unwrap();
                assert_eq!(entry.split, Some(split));
                let pose: Vec<u32> = s.pose[i * 16..(i + 1) * 16]
                    .iter()
                    .map(|x| x.to_bits())
                    .collect();
                assert!(seen.insert((scene, s.view[i], pose)), "duplicate row");
            }
        }
    }

    // Refused: the same part twice, a missing part, an existing output, an incomplete part.
    let again = tmp("again");
    let st = merge(&again, &[&p0, &p0]);
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("overlap"));
    let st = merge(&again, &[&p0]);
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("missing"));
    let st = merge(&out, &[&p0, &p1]);
    assert!(
        !st.status.success(),
        "an existing dataset is not overwritten"
    );
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(p1.join("manifest.json")).unwrap()).unwrap();
    v["scenes"].as_array_mut().unwrap().pop();
    std::fs::write(p1.join("manifest.json"), v.to_string()).unwrap();
    let st = merge(&again, &[&p0, &p1]);
    assert!(!st.status.success());
    assert!(String::from_utf8_lossy(&st.stderr).contains("incomplete"));
    assert!(!again.join("manifest.json").exists());

    for d in [p0, p1, out] {
        std::fs::remove_dir_all(d).unwrap();
    }
    let _ = std::fs::remove_dir_all(again);
}
