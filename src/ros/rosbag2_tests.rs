//! metadata.yaml as rosbag2 (yaml-cpp) and rosbags (ruamel) write it, and the files of a bag.

use super::*;

/// As ROS 2 Humble's recorder writes it (list items indented under their key).
const HUMBLE: &str = r#"rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  duration:
    nanoseconds: 5522000000
  message_count: 291
  topics_with_message_count:
    - topic_metadata:
        name: /tf_static
        type: tf2_msgs/msg/TFMessage
        serialization_format: cdr
        offered_qos_profiles: "- history: 3\n  depth: 0\n  reliability: 1"
      message_count: 1
  compression_format: zstd
  compression_mode: FILE
  relative_file_paths:
    - rosbag2_2026_12_01-10_00_00_0.db3.zstd
    - rosbag2_2026_12_01-10_00_00_1.db3.zstd
  files:
    - path: rosbag2_2026_12_01-10_00_00_0.db3.zstd
      message_count: 200
"#;

/// As rosbags writes it (keys sorted, list items at their key's indentation).
const ROSBAGS: &str = r#"rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data: null
  files:
  - duration:
      nanoseconds: 2510000000
    path: messy_db3_0.db3
  relative_file_paths:
  - messy_db3_0.db3
  - 'messy db3_1.db3'
  ros_distro: rosbags
  storage_identifier: sqlite3
  topics_with_message_count:
  - message_count: 118
    topic_metadata:
      name: /tf
      offered_qos_profiles: []
  version: 9
"#;

#[test]
fn metadata_in_both_writers_styles() {
    let p = Path::new("metadata.yaml");
    let m = parse_metadata(HUMBLE, p).unwrap();
    assert_eq!(m.storage_identifier, "sqlite3");
    assert_eq!(
        m.relative_file_paths,
        [
            "rosbag2_2026_12_01-10_00_00_0.db3.zstd",
            "rosbag2_2026_12_01-10_00_00_1.db3.zstd"
        ]
    );
    assert_eq!(m.compression(p).unwrap(), Compression::File);
    let m = parse_metadata(ROSBAGS, p).unwrap();
    assert_eq!(
        m.relative_file_paths,
        ["messy_db3_0.db3", "messy db3_1.db3"]
    );
    assert_eq!(
        (m.compression_mode.as_str(), m.compression_format.as_str()),
        ("", "")
    );
    assert_eq!(m.compression(p).unwrap(), Compression::None);
    // Flow lists, comments, a document marker, an empty mapping.
    let flow = "---\n# recorded\nrosbag2_bagfile_information:\n  storage_identifier: mcap  # jazzy\n  relative_file_paths: [a_0.mcap, \"a_1.mcap\"]\n  compression_mode: message\n  compression_format: zstd\n";
    let m = parse_metadata(flow, p).unwrap();
    assert_eq!(m.storage_identifier, "mcap");
    assert_eq!(m.relative_file_paths, ["a_0.mcap", "a_1.mcap"]);
    assert_eq!(m.compression(p).unwrap(), Compression::Message);
    let empty = parse_metadata("rosbag2_bagfile_information: {}\n", p).unwrap();
    assert_eq!(empty, Metadata::default());
}

#[test]
fn bad_metadata_is_named() {
    let p = Path::new("bag/metadata.yaml");
    let e = |t: &str| parse_metadata(t, p).unwrap_err().to_string();
    assert!(e("version: 5\n").contains("rosbag2_bagfile_information"));
    assert!(e("rosbag2_bagfile_information: [1]\n").contains("inline"));
    assert!(e("rosbag2_bagfile_information:\n  relative_file_paths: a.db3\n").contains("a list"));
    assert!(e("rosbag2_bagfile_information:\n  just words\n").contains("key: value"));
    let m = |mode: &str, fmt: &str| Metadata {
        compression_mode: mode.into(),
        compression_format: fmt.into(),
        ..Metadata::default()
    };
    let c = m("FILE", "lz4").compression(p).unwrap_err().to_string();
    assert!(
        c.contains("bag/metadata.yaml") && c.contains("`lz4`"),
        "{c}"
    );
    let c = m("STORAGE", "zstd").compression(p).unwrap_err().to_string();
    assert!(c.contains("`storage`"), "{c}");
}

#[test]
fn split_files_sort_naturally() {
    let mut v = vec!["b_10.db3", "b_2.db3", "b_1.db3", "a.db3"];
    v.sort_by_key(|n| natural_key(n));
    assert_eq!(v, ["a.db3", "b_1.db3", "b_2.db3", "b_10.db3"]);
    assert!(is_storage_file("x_0.db3.zstd") && is_storage_file("x.mcap"));
    assert!(!is_storage_file("metadata.yaml") && !is_storage_file("x.zstd"));
}
