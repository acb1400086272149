//! Importing ROS 2 bags in SQLite storage (`.db3`, Humble's default), written by the
//! independent `rosbags` Python package (`tests/fixtures/make_db3_bags.py`) from the same
//! sessions as the MCAP fixtures of `bag.rs`: they must import to the same captures, matches and
//! reports.
//!
//! Fixtures (regenerate with `python3 tests/fixtures/make_db3_bags.py`; with
//! `SSGRASP_REQUIRE_ROSBAGS=1`, `rosbags_bags_regenerated_import_alike` writes them anew into a
//! temporary folder and imports those):
//! - `session_db3/`: the simulated session in Humble's layout (schema 3, metadata version 5),
//!   uncompressed; `session_db3_zstd_file/` (Jazzy's schema 4, whole file zstd) and
//!   `session_db3_zstd_message/` (each message zstd).
//! - `messy_db3/`: messy.mcap's messages in its storage order, split over two zstd files whose
//!   topics tables number the topics differently.

use super::bag::{fixtures, pose_error};
use ssgrasp::camera::Captures;
use ssgrasp::math::iso_from_rows;
use ssgrasp::robot::RobotModel;
use ssgrasp::ros::bag::{import_bag, read_session, ImportOptions, ImportReport, PoseSource};
use std::path::{Path, PathBuf};
use std::process::Command;

/// A fresh temporary path, unique to the call (the tests run in parallel).
fn tmp(name: &str) -> PathBuf {
    static N: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let d = std::env::temp_dir().join(format!("ssgrasp-db3-{}-{n}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// `r` with what differs between storages of one recording (file names, storage, compression)
/// cleared.
fn storage_free(mut r: ImportReport) -> ImportReport {
    r.files.clear();
    r.storage.clear();
    r.compression.clear();
    r.chunks.clear();
    r
}

/// Imports the session bag `bag` as the MCAP session test does, checks it against
/// `sim_session/`, and that its report equals session.mcap's but for the storage.
fn check_session(bag: &Path, storage: &str, compression: &str) {
    let want = Captures::load(fixtures().join("sim_session")).unwrap();
    let model = RobotModel::default_arm();
    for source in [PoseSource::Joints, PoseSource::Tf] {
        let out = tmp(&format!(
            "{}-{source:?}",
            bag.file_name().unwrap().to_string_lossy()
        ));
        let opts = ImportOptions {
            pose_source: source,
            ..ImportOptions::default()
        };
        let r = import_bag(bag, &out, &model, &opts, false).unwrap();
        assert_eq!(
            (r.storage.as_str(), r.compression.as_str()),
            (storage, compression)
        );
        assert!(
            (storage != "sqlite3" || r.chunks.is_empty()) && !r.truncated,
            "{r:?}"
        );
        let mcap = read_session(&fixtures().join("session.mcap"), &model, &opts).unwrap();
        assert_eq!(
            storage_free(r.clone()),
            storage_free(mcap.report),
            "{}",
            bag.display()
        );
        assert_eq!(r.frames, want.frames.len());
        let got = Captures::load(&out).unwrap();
        assert_eq!(got.intrinsics, want.intrinsics);
        assert_eq!(got.frames.len(), want.frames.len());
        for (g, w) in got.frames.iter().zip(&want.frames) {
            let (dp, dr) = pose_error(&g.t_world_cam, &w.t_world_cam);
            assert!(
                dp < 1e-4 && dr < 1e-4,
                "{}: pose off by {dp} m / {dr} rad",
                bag.display()
            );
            assert!((g.timestamp - w.timestamp).abs() < 1e-6);
            assert_eq!(g.depth, w.depth, "{}: depth differs", bag.display());
            if source == PoseSource::Joints {
                for (a, b) in g.joints.iter().zip(&w.joints) {
                    assert!((a - b).abs() < 1e-6);
                }
            }
        }
        std::fs::remove_dir_all(&out).unwrap();
    }
}

#[derive(serde::Deserialize)]
struct Expected {
    tolerance_ms: f64,
    frames: Vec<ExpectedFrame>,
}

#[derive(serde::Deserialize)]
struct ExpectedFrame {
    stamp: f64,
    #[serde(rename = "T_world_cam")]
    t_world_cam: [[f32; 4]; 4],
    joints: Vec<f32>,
    depth_mm_sum: u64,
}

/// Imports the messy bag `bag`: its report must equal messy.mcap's (the same images matched,
/// interpolated, unmatched and rejected, the same messages out of order), and its frames those
/// of `expected` (messy_expected.json's text).
fn check_messy(bag: &Path, expected: &str) {
    let exp: Expected = serde_json::from_str(expected).unwrap();
    let model = RobotModel::default_arm();
    for source in [PoseSource::Joints, PoseSource::Tf] {
        let out = tmp(&format!("messy-{source:?}"));
        let opts = ImportOptions {
            tolerance_s: exp.tolerance_ms * 1e-3,
            pose_source: source,
            ..ImportOptions::default()
        };
        let r = import_bag(bag, &out, &model, &opts, false).unwrap();
        assert_eq!(r.storage, "sqlite3");
        assert_eq!(r.files.len(), 2, "{:?}", r.files);
        let mcap = read_session(&fixtures().join("messy.mcap"), &model, &opts).unwrap();
        assert!(!r.unmatched.is_empty() && !r.rejected.is_empty() && r.frames > 0);
        assert!(
            r.out_of_order.values().sum::<usize>() > 10,
            "{:?}",
            r.out_of_order
        );
        assert_eq!(storage_free(r.clone()), storage_free(mcap.report));
        let got = Captures::load(&out).unwrap();
        assert_eq!(got.frames.len(), exp.frames.len());
        for (g, w) in got.frames.iter().zip(&exp.frames) {
            assert!((g.timestamp - w.stamp).abs() < 1e-6);
            let want = iso_from_rows(&w.t_world_cam).unwrap();
            let (dp, dr) = pose_error(&g.t_world_cam, &want);
            assert!(
                dp < 1e-4 && dr < 1e-4,
                "{source:?}: pose off by {dp} m / {dr} rad"
            );
            if source == PoseSource::Joints {
                for (a, b) in g.joints.iter().zip(&w.joints) {
                    assert!((a - b).abs() < 1e-5);
                }
            }
            let sum: u64 = g.depth.iter().map(|z| (z * 1000.0).round() as u64).sum();
            assert_eq!(sum, w.depth_mm_sum);
        }
        std::fs::remove_dir_all(&out).unwrap();
    }
}

#[test]
fn db3_session_bags_reproduce_the_simulated_captures() {
    check_session(&fixtures().join("session_db3"), "sqlite3", "");
    check_session(
        &fixtures().join("session_db3_zstd_file"),
        "sqlite3",
        "zstd file",
    );
    check_session(
        &fixtures().join("session_db3_zstd_message"),
        "sqlite3",
        "zstd message",
    );
}

#[test]
fn a_whole_file_zstd_mcap_bag() {
    // rosbag2's FILE compression over the MCAP storage (`*.mcap.zstd`).
    let dir = tmp("mcap-zstd").join("bag");
    std::fs::create_dir_all(&dir).unwrap();
    let mcap = std::fs::read(fixtures().join("session.mcap")).unwrap();
    let z =
        ruzstd::encoding::compress_to_vec(&mcap[..], ruzstd::encoding::CompressionLevel::Fastest);
    std::fs::write(dir.join("bag_0.mcap.zstd"), z).unwrap();
    std::fs::write(
        dir.join("metadata.yaml"),
        "rosbag2_bagfile_information:\n  version: 9\n  storage_identifier: mcap\n  relative_file_paths:\n    - bag_0.mcap.zstd\n  compression_format: zstd\n  compression_mode: FILE\n",
    )
    .unwrap();
    check_session(&dir, "mcap", "zstd file");
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn fixtures_have_humbles_and_jazzys_schemas() {
    let version = |f: &str| -> (i64, bool) {
        let c = rusqlite::Connection::open_with_flags(
            fixtures().join(f),
            rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY,
        )
        .unwrap();
        let v = c
            .query_row("SELECT schema_version FROM schema", [], |r| r.get(0))
            .unwrap();
        let hashed = c
            .prepare("SELECT type_description_hash FROM topics")
            .is_ok();
        (v, hashed)
    };
    assert_eq!(version("session_db3/session_db3_0.db3"), (3, false));
    assert_eq!(
        version("session_db3_zstd_message/session_db3_zstd_message.db3"),
        (4, true)
    );
}

#[test]
fn messy_db3_matches_and_reports_like_messy_mcap() {
    let text = std::fs::read_to_string(fixtures().join("messy_expected.json")).unwrap();
    check_messy(&fixtures().join("messy_db3"), &text);
}

#[test]
fn a_db3_file_given_directly() {
    let model = RobotModel::default_arm();
    let opts = ImportOptions::default();
    // Uncompressed, and whole-file zstd (found by its magic, no metadata.yaml).
    for f in [
        "session_db3/session_db3_0.db3",
        "session_db3_zstd_file/session_db3_zstd_file.db3.zstd",
        "session_db3_zstd_message/session_db3_zstd_message.db3",
    ] {
        let s = read_session(&fixtures().join(f), &model, &opts).unwrap();
        assert_eq!(s.frames.len(), 6, "{f}");
        assert_eq!(s.report.storage, "sqlite3");
    }
    // A directory without metadata.yaml: its .db3 files.
    let dir = tmp("nometa");
    std::fs::create_dir_all(&dir).unwrap();
    let src = fixtures().join("session_db3/session_db3_0.db3");
    std::fs::copy(&src, dir.join("bag_0.db3")).unwrap();
    let s = read_session(&dir, &model, &opts).unwrap();
    assert_eq!(s.frames.len(), 6);
    // With an .mcap beside it and nothing saying which is the bag: refused.
    std::fs::copy(fixtures().join("session.mcap"), dir.join("bag.mcap")).unwrap();
    let e = read_session(&dir, &model, &opts).unwrap_err().to_string();
    assert!(e.contains(".mcap and .db3"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A copy of the fixture bag directory `name` in a temporary folder.
fn copy_bag(name: &str, tag: &str) -> PathBuf {
    let dir = tmp(tag).join(name);
    std::fs::create_dir_all(&dir).unwrap();
    for e in std::fs::read_dir(fixtures().join(name)).unwrap() {
        let p = e.unwrap().path();
        std::fs::copy(&p, dir.join(p.file_name().unwrap())).unwrap();
    }
    dir
}

/// Imports `bag` into a fresh output, expecting an error holding every one of `want`; nothing
/// may be written (neither the output nor a partial folder beside it).
fn import_fails(bag: &Path, want: &[&str]) {
    let parent = tmp("failed-out");
    std::fs::create_dir_all(&parent).unwrap();
    let out = parent.join("session");
    let model = RobotModel::default_arm();
    let e = import_bag(bag, &out, &model, &ImportOptions::default(), false)
        .unwrap_err()
        .to_string();
    for w in want {
        assert!(e.contains(w), "`{w}` not in: {e}");
    }
    assert!(!out.exists(), "{} was created", out.display());
    let left: Vec<_> = std::fs::read_dir(&parent)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert!(left.is_empty(), "left beside the output: {left:?}");
    std::fs::remove_dir_all(&parent).unwrap();
}

#[test]
fn truncated_corrupt_and_locked_databases_are_named_and_nothing_is_written() {
    let dir = copy_bag("session_db3", "bad");
    let db = dir.join("session_db3_0.db3");
    let bytes = std::fs::read(&db).unwrap();
    // Cut at a page boundary and mid-page: the header's page count says it is short.
    for cut in [bytes.len() / 4096 / 2 * 4096, bytes.len() * 2 / 3] {
        std::fs::write(&db, &bytes[..cut]).unwrap();
        import_fails(&dir, &["session_db3_0.db3", "truncated"]);
    }
    // Cut inside the header; not a database at all.
    std::fs::write(&db, &bytes[..50]).unwrap();
    import_fails(&dir, &["session_db3_0.db3", "truncated"]);
    std::fs::write(&db, b"rosbag2 was here\n").unwrap();
    import_fails(&dir, &["session_db3_0.db3", "not a SQLite database"]);
    // The messages table's pages overwritten: SQLite finds the database malformed.
    let mut bad = bytes.clone();
    for b in &mut bad[4096 * 3..bytes.len() - 4096] {
        *b = 0x5a;
    }
    std::fs::write(&db, &bad).unwrap();
    import_fails(&dir, &["session_db3_0.db3", "corrupt"]);
    // Locked by a writer that holds it (a recording still running).
    std::fs::write(&db, &bytes).unwrap();
    let writer = rusqlite::Connection::open(&db).unwrap();
    writer.execute_batch("BEGIN EXCLUSIVE").unwrap();
    import_fails(&dir, &["session_db3_0.db3", "locked"]);
    drop(writer);
    // Missing tables, a message of an unknown topic, a listed file that is not there.
    let edit = |sql: &str| {
        std::fs::write(&db, &bytes).unwrap();
        rusqlite::Connection::open(&db)
            .unwrap()
            .execute_batch(sql)
            .unwrap();
    };
    edit("DROP TABLE topics");
    import_fails(&dir, &["session_db3_0.db3", "no `topics` table"]);
    edit("UPDATE messages SET topic_id = 99 WHERE id = 7");
    import_fails(&dir, &["session_db3_0.db3", "message 7", "topic_id 99"]);
    edit("UPDATE messages SET data = 42 WHERE id = 3");
    import_fails(&dir, &["session_db3_0.db3", "message 3"]);
    std::fs::remove_file(&db).unwrap();
    import_fails(
        &dir,
        &["metadata.yaml", "session_db3_0.db3", "not in the directory"],
    );
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

#[test]
fn bad_zstd_is_named_and_nothing_is_written() {
    // A whole-file zstd bag cut short, and one byte flipped inside it.
    let dir = copy_bag("session_db3_zstd_file", "zfile");
    let f = dir.join("session_db3_zstd_file.db3.zstd");
    let bytes = std::fs::read(&f).unwrap();
    std::fs::write(&f, &bytes[..bytes.len() / 2]).unwrap();
    import_fails(&dir, &["session_db3_zstd_file.db3.zstd", "bad zstd file"]);
    let mut flipped = bytes.clone();
    flipped[bytes.len() / 2] ^= 0x5a;
    std::fs::write(&f, &flipped).unwrap();
    let model = RobotModel::default_arm();
    // A flipped byte may still decode (to a corrupt database): either way a named error.
    let e = read_session(&dir, &model, &ImportOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("session_db3_zstd_file.db3.zstd"), "{e}");
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
    // A message blob that is not zstd in a MESSAGE-compressed bag.
    let dir = copy_bag("session_db3_zstd_message", "zmsg");
    let db = dir.join("session_db3_zstd_message.db3");
    rusqlite::Connection::open(&db)
        .unwrap()
        .execute_batch("UPDATE messages SET data = x'28b52ffd0000ffff' WHERE id = 5")
        .unwrap();
    import_fails(
        &dir,
        &[
            "session_db3_zstd_message.db3",
            "message 5",
            "bad zstd message",
        ],
    );
    std::fs::remove_dir_all(dir.parent().unwrap()).unwrap();
}

/// Seeded corruptions of each storage (the database, the whole-file zstd, a MESSAGE-mode
/// database): never a panic, every error names the file.
#[test]
fn corrupted_db3_bags_give_named_errors_never_panics() {
    use ssgrasp::rng::mutate::mutants;
    use ssgrasp::rng::mutate_text::{exercise, through_file};
    let model = RobotModel::default_arm();
    let dir = tmp("fuzz");
    std::fs::create_dir_all(&dir).unwrap();
    // The header's page size, change counter, page count, freelist, schema cookie and format,
    // and version-valid-for.
    let header = [
        (16, 2),
        (24, 4),
        (28, 4),
        (32, 4),
        (36, 4),
        (40, 4),
        (44, 4),
        (92, 4),
    ];
    for (i, (src, name, fields)) in [
        ("session_db3/session_db3_0.db3", "m.db3", &header[..]),
        (
            "session_db3_zstd_file/session_db3_zstd_file.db3.zstd",
            "m.db3.zstd",
            &[][..],
        ),
        (
            "session_db3_zstd_message/session_db3_zstd_message.db3",
            "z.db3",
            &header[..],
        ),
    ]
    .into_iter()
    .enumerate()
    {
        let valid = std::fs::read(fixtures().join(src)).unwrap();
        let path = dir.join(name);
        let read = |p: &Path| read_session(p, &model, &ImportOptions::default());
        let (n, errors) = exercise(
            src,
            name,
            mutants(&valid, fields, 90 + i as u64, 300),
            through_file(&path, read),
        );
        assert!(n == 300 && errors > 0, "{src}: {errors} errors");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn cli_imports_a_db3_directory() {
    use clap::Parser;
    use ssgrasp::cli::import_bag;
    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        a: import_bag::ImportBagArgs,
    }
    let out = tmp("cli");
    let bag = fixtures().join("messy_db3");
    let cli = Cli::try_parse_from([
        "x".to_string(),
        bag.display().to_string(),
        "--out".into(),
        out.display().to_string(),
        "--tolerance-ms".into(),
        "20".into(),
    ])
    .unwrap();
    import_bag::run(&cli.a).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("import_report.json")).unwrap())
            .unwrap();
    assert_eq!(report["storage"], "sqlite3");
    assert_eq!(report["compression"], "zstd file");
    assert_eq!(report["frames"], 7);
    assert_eq!(Captures::load(&out).unwrap().frames.len(), 7);
    std::fs::remove_dir_all(&out).unwrap();
}

/// A Python that imports rosbags and numpy: `SSGRASP_PYTHON`, else `python3` or `python`.
fn python_with_rosbags() -> Option<String> {
    let mut cands: Vec<String> = std::env::var("SSGRASP_PYTHON").into_iter().collect();
    cands.extend(["python3".into(), "python".into()]);
    cands.into_iter().find(|py| {
        Command::new(py)
            .args(["-c", "import rosbags.rosbag2, numpy"])
            .output()
            .is_ok_and(|o| o.status.success())
    })
}

/// The bags written anew by rosbags (whatever version is installed) import as the committed
/// ones do.
#[test]
fn rosbags_bags_regenerated_import_alike() {
    let Some(py) = python_with_rosbags() else {
        // CI sets SSGRASP_REQUIRE_ROSBAGS so the check cannot pass there by being skipped.
        assert!(
            std::env::var_os("SSGRASP_REQUIRE_ROSBAGS").is_none(),
            "SSGRASP_REQUIRE_ROSBAGS is set but no Python imports rosbags and numpy (set SSGRASP_PYTHON)"
        );
        eprintln!("rosbags not installed: skipping the regenerated .db3 bags (pip install rosbags; set SSGRASP_PYTHON)");
        return;
    };
    let dir = tmp("rosbags");
    let o = Command::new(&py)
        .arg(fixtures().join("make_db3_bags.py"))
        .arg("--out")
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "make_db3_bags.py failed: {}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    let text = std::fs::read_to_string(dir.join("messy_expected.json")).unwrap();
    let committed = std::fs::read_to_string(fixtures().join("messy_expected.json")).unwrap();
    let parse = |t: &str| serde_json::from_str::<serde_json::Value>(t).unwrap();
    assert_eq!(parse(&text), parse(&committed), "the messy session changed");
    check_session(&dir.join("session_db3"), "sqlite3", "");
    check_session(&dir.join("session_db3_zstd_file"), "sqlite3", "zstd file");
    check_session(
        &dir.join("session_db3_zstd_message"),
        "sqlite3",
        "zstd message",
    );
    check_session(
        &dir.join("session_mcap_zstd_message"),
        "mcap",
        "zstd message",
    );
    check_messy(&dir.join("messy_db3"), &text);
    std::fs::remove_dir_all(&dir).unwrap();
}
