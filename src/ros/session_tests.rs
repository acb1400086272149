//! Sessions from bags whose joint states are unusable: the error or warning says what is wrong
//! with them, not only what the TF fallback lacked.

use super::*;

fn fixture() -> (PathBuf, McapFile) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/session.mcap");
    let f = read_mcap(&path).unwrap();
    (path, f)
}

/// `f` with every joint state message's data passed through `edit`, and without TF when `tf`
/// is false.
fn edited(mut f: McapFile, edit: impl Fn(&mut Vec<u8>), tf: bool) -> McapFile {
    let kind = |id: u16| {
        let c = f.channel(id).unwrap();
        f.schema_name(c).to_string()
    };
    let kinds: Vec<String> = f.messages.iter().map(|m| kind(m.channel_id)).collect();
    let mut kept = vec![];
    for (mut m, k) in f.messages.drain(..).zip(kinds) {
        if k == ros_msgs::JOINT_STATE {
            edit(&mut m.data);
        }
        if tf || k != "tf2_msgs/msg/TFMessage" {
            kept.push(m);
        }
    }
    f.messages = kept;
    f
}

/// Renames the arm joints (`joint1` → `jXint1`, same length, so the CDR stays valid).
fn rename(d: &mut [u8]) {
    for i in 0..d.len().saturating_sub(5) {
        if &d[i..i + 5] == b"joint" {
            d[i + 1] = b'X';
        }
    }
}

/// The session of the one-file bag `f` read from `path`.
fn session(path: &Path, f: McapFile, model: &RobotModel, opts: &ImportOptions) -> Result<Session> {
    session_of(path, &[path.to_path_buf()], &[f], model, opts)
}

#[test]
fn unusable_joint_states_are_named_in_the_error() {
    let (path, f) = fixture();
    let model = RobotModel::default_arm();
    let opts = ImportOptions::default();
    let ok = session(&path, f.clone(), &model, &opts).unwrap();
    assert!(!ok.frames.is_empty());
    // Renamed joints, no TF: the error says the joint states name other joints.
    let bad = edited(f.clone(), |d| rename(d), false);
    let e = session(&path, bad, &model, &opts).unwrap_err().to_string();
    assert!(
        e.contains("session.mcap") && e.contains("joint states is usable") && e.contains("jXint1"),
        "{e}"
    );
    // Undecodable joint states (cut short), no TF.
    let cut = edited(f.clone(), |d| d.truncate(10), false);
    let e = session(&path, cut, &model, &opts).unwrap_err().to_string();
    assert!(e.contains("undecodable"), "{e}");
    // Asked for joint poses explicitly: the same reason.
    let bad = edited(f.clone(), |d| rename(d), true);
    let joints = ImportOptions {
        pose_source: PoseSource::Joints,
        ..ImportOptions::default()
    };
    let e = session(&path, bad.clone(), &model, &joints)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no usable joint states") && e.contains("jXint1"),
        "{e}"
    );
    // With TF the fallback poses the images, and the report warns why.
    let s = session(&path, bad, &model, &opts).unwrap();
    assert!(!s.frames.is_empty());
    assert!(
        s.report.warnings.iter().any(|w| w.contains("jXint1")),
        "{:?}",
        s.report.warnings
    );
}
