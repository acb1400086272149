//! Seeded robustness tests of the files the reconstruction reads: PLY clouds, OBJ meshes and
//! `truth.json` (≥ 10^4 mutated inputs each: truncations, bit flips, sizes and counts set to
//! 0, 2^31, 2^32−1, 2^64−1): every read is Ok or an error naming the file, none panics.

use super::cloud::PointCloud;
use super::ply::{cloud_to_ply_bytes, read_cloud};
use super::truth::read_obj;
use super::truth_file::{ObjectRecord, TableRecord, TruthFile};
use crate::math::{Iso3, Pt3, Vec3};
use crate::rng::mutate::{mutants, put};
use crate::rng::mutate_text::{self, exercise, through_file as via_file};
use std::path::PathBuf;

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-fuzz-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A binary PLY with an element of index lists (`uint` counts) before its 12 vertices, and the
/// offsets of those counts.
fn ply_with_lists() -> (Vec<u8>, Vec<(usize, usize)>) {
    let mut b = b"ply\nformat binary_little_endian 1.0\ncomment fuzz\nelement face 3\n\
        property list uint int vertex_indices\nelement vertex 12\nproperty float x\n\
        property float y\nproperty float z\nproperty float nx\nproperty float ny\n\
        property float nz\nend_header\n"
        .to_vec();
    let mut fields = vec![];
    for f in 0..3u32 {
        fields.push((b.len(), 4));
        b.extend_from_slice(&3u32.to_le_bytes());
        for k in 0..3 {
            b.extend_from_slice(&(f + k).to_le_bytes());
        }
    }
    for i in 0..12 {
        for v in [i as f32 * 0.01, 0.5, -0.25, 0.0, 0.0, 1.0] {
            b.extend_from_slice(&v.to_le_bytes());
        }
    }
    (b, fields)
}

#[test]
fn mutated_ply_clouds_are_errors_naming_the_file() {
    let d = dir("ply");
    let path = d.join("complete.ply");
    let cloud = PointCloud {
        points: (0..16)
            .map(|i| Pt3::new(i as f32 * 0.01, 0.2, 0.3))
            .collect(),
        normals: vec![Vec3::z(); 16],
    };
    let plain = cloud_to_ply_bytes(&cloud, "fuzz");
    let (lists, fields) = ply_with_lists();
    let ascii = b"ply\nformat ascii 1.0\nelement edge 2\nproperty list uchar int v\n\
        element vertex 3\nproperty float x\nproperty float y\nproperty float z\nend_header\n\
        2 0 1\n2 1 2\n0 0 0\n1 0 0\n0 1 0\n"
        .to_vec();
    std::fs::write(&path, &lists).unwrap();
    assert_eq!(read_cloud(&path).unwrap().points.len(), 12);
    let mut read = via_file(&path, read_cloud);
    let mut total = 0;
    // The header's counts are text: each replaced by the sizes and worse.
    for (k, valid) in [&plain, &lists, &ascii].into_iter().enumerate() {
        let header = valid.windows(10).position(|w| w == b"end_header").unwrap();
        let inputs = mutate_text::mutants(&valid[..header], 61 + k as u64, 1_000).map(|mut h| {
            h.extend_from_slice(&valid[header..]);
            h
        });
        total += exercise("ply header", "complete.ply", inputs, &mut read).0;
    }
    // The bodies: list counts and random words set to the sizes, truncations, bit flips.
    for (k, (valid, fields)) in [(&plain, vec![]), (&lists, fields), (&ascii, vec![])]
        .into_iter()
        .enumerate()
    {
        let n = if k == 1 { 5_000 } else { 1_500 };
        total += exercise(
            "ply",
            "complete.ply",
            mutants(valid, &fields, 67 + k as u64, n),
            &mut read,
        )
        .0;
    }
    assert!(total >= 10_000, "{total}");
    // The reported kinds: a vertex count of 2^64−1 and a list count of 2^32−1.
    let huge = String::from_utf8_lossy(&lists).replace("vertex 12", "vertex 18446744073709551615");
    let e = read(huge.as_bytes()).unwrap();
    assert!(e.contains("truncated"), "{e}");
    let mut b = lists.clone();
    put(&mut b, fields_of_first_list(&lists), 4, u32::MAX as u64);
    let e = read(&b).unwrap();
    assert!(e.contains("truncated") && e.contains("face 0"), "{e}");
    std::fs::remove_dir_all(&d).ok();
}

fn fields_of_first_list(b: &[u8]) -> usize {
    b.windows(11).position(|w| w == b"end_header\n").unwrap() + 11
}

#[test]
fn mutated_obj_meshes_are_errors_naming_the_file() {
    let d = dir("obj");
    let path = d.join("mesh.obj");
    let mut valid = String::from("# fuzz\no convex_0\n");
    for i in 0..8 {
        valid += &format!("v {} {} {}\nvn 0 0 1\n", i % 2, (i / 2) % 2, i / 4);
    }
    valid += "f 1/1/1 2/2/2 4/4/4 3/3/3\nf 5 6 8\nf -1 -2 -3\nf 1 5 6 2\n";
    std::fs::write(&path, &valid).unwrap();
    assert_eq!(read_obj(&path).unwrap().1.len(), 6);
    let mut read = via_file(&path, read_obj);
    let (n, _) = exercise(
        "obj",
        "mesh.obj",
        mutate_text::mutants(valid.as_bytes(), 71, 10_000),
        &mut read,
    );
    assert!(n >= 10_000);
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn mutated_truth_files_are_errors_naming_the_file() {
    let d = dir("truth");
    let path = d.join("truth.json");
    let t = TruthFile {
        scene: "pile".into(),
        seed: 3,
        table: TableRecord {
            center: [0.5, 0.0],
            size: [0.6, 0.8],
            thickness: 0.05,
            top_z: 0.0,
        },
        objects: (0..3)
            .map(|i| ObjectRecord {
                id: i,
                name: format!("o{i}"),
                pose: Iso3::translation(0.5, 0.1 * i as f32, 0.02),
                mesh: format!("meshes/o{i}.obj"),
                ..ObjectRecord::default()
            })
            .collect(),
        views_planned: 6,
        ..TruthFile::default()
    };
    t.write(&path).unwrap();
    let valid = std::fs::read(&path).unwrap();
    assert_eq!(TruthFile::read(&path).unwrap(), t);
    let mut read = via_file(&path, TruthFile::read);
    let (n, _) = exercise(
        "truth.json",
        "truth.json",
        mutate_text::mutants(&valid, 73, 10_000),
        &mut read,
    );
    assert!(n >= 10_000);
    std::fs::remove_dir_all(&d).ok();
}
