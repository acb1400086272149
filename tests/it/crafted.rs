//! Crafted model files through the commands that load them: `ssgrasp plan --model` and
//! `ssgrasp eval --model` exit with an error (1) naming the file, never a panic (101) or an
//! abort.

use ssgrasp::learn::{self, file, ModelSpec, Net, PointNetConfig};
use std::path::{Path, PathBuf};
use std::process::Command;

/// The reported files and a few more: a valid tiny model with one size field overwritten.
fn crafted(dir: &Path) -> Vec<(PathBuf, &'static str)> {
    std::fs::create_dir_all(dir).unwrap();
    let spec = ModelSpec {
        num_points: 32,
        ..ModelSpec::pointnet(PointNetConfig::tiny())
    };
    let valid_path = dir.join("valid.ssg");
    let net = Net::new(&spec, 1, &learn::cpu());
    file::save_model(&valid_path, &spec, &net, serde_json::json!({})).unwrap();
    let valid = std::fs::read(&valid_path).unwrap();
    let hlen = u64::from_le_bytes(valid[12..20].try_into().unwrap()) as usize;
    let patches: [(&str, usize, &[u8], &str); 5] = [
        (
            "header_len.bpk",
            12,
            &u64::MAX.to_le_bytes(),
            "truncated in the header",
        ),
        (
            "blob_count.bpk",
            20 + hlen,
            &u32::MAX.to_le_bytes(),
            "blob count",
        ),
        (
            "blob_len.bpk",
            24 + hlen,
            &u64::MAX.to_le_bytes(),
            "truncated in the blob 0",
        ),
        (
            "blob_len_2_31.bpk",
            24 + hlen,
            &(1u64 << 31).to_le_bytes(),
            "truncated",
        ),
        ("cut.bpk", valid.len() - 5, &[], "truncated"),
    ];
    let mut out = vec![];
    for (name, at, bytes, what) in patches {
        let mut b = valid.clone();
        if bytes.is_empty() {
            b.truncate(at);
        } else {
            b[at..at + bytes.len()].copy_from_slice(bytes);
        }
        let p = dir.join(name);
        std::fs::write(&p, &b).unwrap();
        out.push((p, what));
    }
    // A header asking for a network far larger than the weights.
    let (mut h, blobs) = file::read_container(&valid_path).unwrap();
    h.spec.arch = serde_json::from_str(
        r#"{"pointnet":{"point_mlp":[1048576,1048576],"head":[16],"tnet":false,"dropout":0.0}}"#,
    )
    .unwrap();
    let p = dir.join("huge_net.bpk");
    file::write_container(&p, &h, &[&blobs[0]]).unwrap();
    out.push((p, "weights"));
    out
}

#[test]
fn crafted_models_are_errors_naming_the_file_in_plan_and_eval() {
    let dir = std::env::temp_dir().join(format!("ssgrasp-crafted-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let caps = concat!(env!("CARGO_MANIFEST_DIR"), "/tests/fixtures/sim_session");
    for (model, what) in crafted(&dir) {
        let m = model.to_str().unwrap();
        let runs = [
            vec!["plan", "--captures", caps, "--model", m],
            vec!["eval", "--data", caps, "--model", m],
        ];
        for args in runs {
            let o = Command::new(env!("CARGO_BIN_EXE_ssgrasp"))
                .args(&args)
                .output()
                .unwrap();
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(1), "{args:?}: {err}");
            assert!(err.contains(m) && err.contains(what), "{args:?}: {err}");
            assert!(!err.contains("panicked"), "{args:?}: {err}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
