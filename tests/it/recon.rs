//! Reconstruction through the public API: synthetic shapes rendered from several views, fused
//! into a TSDF volume and extracted again; acc_Match; the RANSAC table plane; capture files.

use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::{DepthFrame, Intrinsics, RenderScene};
use ssgrasp::math::{Iso3, Pt3, Vec3};
use ssgrasp::recon::views::ViewSphere;
use ssgrasp::recon::{acc_match, CloudIndex, PointCloud, TsdfConfig, TsdfVolume};

/// A 320×240 camera (same field of view as the default 640×480 one).
fn camera() -> Intrinsics {
    Intrinsics {
        width: 320,
        height: 240,
        fx: 270.0,
        fy: 270.0,
        cx: 159.5,
        cy: 119.5,
    }
}

/// Renders `shape` at `pose` from `n` views all around `centre` (below the equator too).
fn render_views(shape: SharedShape, pose: Iso3, centre: Vec3, n: usize) -> Vec<DepthFrame> {
    let scene = RenderScene::from_shapes([(pose, shape, 1)])
        .unwrap()
        .with_threads(2);
    let sphere = ViewSphere {
        center: centre.into(),
        radius: 0.35,
        elevation_deg: [-70.0, 75.0],
        azimuth_deg: [0.0, 360.0],
    };
    sphere
        .views(n)
        .into_iter()
        .map(|t| {
            scene
                .render(&camera(), &t, 1.0)
                .unwrap()
                .into_frame(t, 0.0, vec![])
        })
        .collect()
}

/// Fuses `frames` into a 12 cm cube around `centre` and extracts the surface points.
fn fuse(frames: &[DepthFrame], centre: Vec3, voxel: f32) -> (TsdfVolume, PointCloud) {
    let half = 0.06;
    let mut vol = TsdfVolume::new(TsdfConfig {
        origin: (centre - Vec3::repeat(half)).into(),
        size: [2.0 * half; 3],
        voxel,
        ..Default::default()
    })
    .unwrap();
    for f in frames {
        vol.integrate(f).unwrap();
    }
    let cloud = vol.extract_points(ssgrasp::recon::ReconstructConfig::default().min_weight);
    (vol, cloud)
}

/// `n` evenly spread unit directions.
fn fibonacci_sphere(n: usize) -> Vec<Vec3> {
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f32;
            Vec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// Signed distance to a box of half extents `h` centred at the origin.
fn box_sdf(p: &Vec3, h: &Vec3) -> f32 {
    let q = p.abs() - h;
    q.sup(&Vec3::zeros()).norm() + q.max().min(0.0)
}

#[test]
fn sphere_from_eight_views_within_one_voxel() {
    let (c, r, voxel) = (Vec3::new(0.4, 0.1, 0.05), 0.03, 0.002);
    let frames = render_views(SharedShape::ball(r), Iso3::translation(c.x, c.y, c.z), c, 8);
    let (_, cloud) = fuse(&frames, c, voxel);
    assert!(cloud.len() > 2000, "{} points", cloud.len());
    let mut worst = 0f32;
    for (p, n) in cloud.points.iter().zip(&cloud.normals) {
        let d = p.coords - c;
        worst = worst.max((d.norm() - r).abs());
        assert!(n.dot(&d.normalize()) > 0.9, "normal {n} at {p} not outward");
    }
    assert!(worst < voxel, "worst distance {worst} m");
    // Every part of the sphere that the views saw is covered: sample the true surface.
    let index = CloudIndex::new(&cloud.points).unwrap();
    let dirs = fibonacci_sphere(500);
    let covered = dirs
        .iter()
        .filter(|d| index.nearest(&Pt3::from(c + *d * r)).unwrap().1 < voxel)
        .count();
    assert!(
        covered as f32 >= 0.97 * dirs.len() as f32,
        "{covered} of 500 covered"
    );
}

#[test]
fn box_from_ten_views_within_one_voxel() {
    let c = Vec3::new(0.5, -0.1, 0.04);
    let h = Vec3::new(0.03, 0.02, 0.015);
    let pose = Iso3::new(c, Vec3::new(0.3, -0.2, 0.7));
    let frames = render_views(SharedShape::cuboid(h.x, h.y, h.z), pose, c, 10);
    let (_, cloud) = fuse(&frames, c, 0.002);
    assert!(cloud.len() > 1500, "{} points", cloud.len());
    let mut worst = 0f32;
    for p in &cloud.points {
        let local = pose.inverse_transform_point(p).coords;
        worst = worst.max(box_sdf(&local, &h).abs());
    }
    assert!(worst < 0.002, "worst distance {worst} m");
}

#[test]
fn acc_match_of_a_fused_cloud_against_itself_and_a_shifted_copy() {
    let c = Vec3::new(0.4, 0.0, 0.05);
    let frames = render_views(
        SharedShape::ball(0.03),
        Iso3::translation(c.x, c.y, c.z),
        c,
        8,
    );
    let (_, cloud) = fuse(&frames, c, 0.002);
    let index = CloudIndex::new(&cloud.points).unwrap();
    let radii = [0.001, 0.002, 0.003, 0.004, 0.005];
    let own = acc_match(&cloud.points, &index, &radii, 2);
    assert_eq!(own.values(), vec![Some(1.0); 5]);
    let mut last = 1.0;
    for shift in [0.0025f32, 0.005, 0.01] {
        let moved: Vec<Pt3> = cloud
            .points
            .iter()
            .map(|p| p + Vec3::new(shift, 0.0, 0.0))
            .collect();
        let a = acc_match(&moved, &index, &radii, 2).value(1).unwrap();
        assert!(a < last, "shift {shift}: {a} should fall below {last}");
        last = a;
    }
    assert!(last < 0.3, "a 1 cm shift still matches {last}");
}

#[test]
fn ransac_plane_of_a_noisy_table_with_objects() {
    use ssgrasp::recon::{segment, SegmentConfig};
    use ssgrasp::rng::Rng;
    let mut rng = Rng::new(11);
    // A table tilted by 0.3° about x, top 2 cm above the origin; 1 mm Gaussian noise.
    let tilt = 0.3f32.to_radians();
    let truth = Vec3::new(0.0, -tilt.sin(), tilt.cos());
    let centre = Pt3::new(0.5, 0.0, 0.02);
    let (u, v) = (Vec3::x(), truth.cross(&Vec3::x()));
    let mut cloud = PointCloud::default();
    for _ in 0..40_000 {
        let p = centre + u * rng.range(-0.2, 0.2) + v * rng.range(-0.2, 0.2);
        cloud.points.push(p + truth * (0.001 * rng.normal()));
    }
    // Three boxes (their tops and sides) standing on it, and scattered outliers.
    for (cx, cy, s) in [
        (0.45f32, 0.05f32, 0.03f32),
        (0.6, -0.1, 0.04),
        (0.4, -0.12, 0.025),
    ] {
        for _ in 0..3000 {
            let (a, b) = (rng.range(-s, s), rng.range(0.0, 2.0 * s));
            let p = match rng.below(3) {
                0 => Pt3::new(cx + a, cy + rng.range(-s, s), 0.02 + 2.0 * s),
                1 => Pt3::new(cx + s, cy + a, 0.02 + b),
                _ => Pt3::new(cx + a, cy - s, 0.02 + b),
            };
            cloud
                .points
                .push(p + Vec3::new(0.0, 0.0, 0.001 * rng.normal()));
        }
    }
    for _ in 0..2000 {
        cloud.points.push(Pt3::new(
            rng.range(0.3, 0.7),
            rng.range(-0.2, 0.2),
            rng.range(-0.1, 0.2),
        ));
    }
    let seg = segment(
        &cloud,
        &SegmentConfig {
            min_cluster_points: 500,
            ..Default::default()
        },
    )
    .unwrap();
    let angle = seg.plane.normal.angle(&truth).to_degrees();
    let height = seg.plane.distance(&centre).abs();
    assert!(angle < 0.5, "plane off by {angle}°");
    assert!(height < 0.001, "plane {height} m from the table centre");
    assert_eq!(
        seg.objects.len(),
        3,
        "{:?}",
        seg.objects.iter().map(Vec::len).collect::<Vec<_>>()
    );
}

/// A table with a box and a ball rendered from 8 views of the default view sphere, written as a
/// capture directory with `truth.json` and meshes (what `ssgrasp scene` writes).
fn synthetic_capture(dir: &std::path::Path) {
    use ssgrasp::math::iso_to_rows;
    use ssgrasp::object::{ObjectShape, ShapeSpec};
    let _ = std::fs::remove_dir_all(dir);
    std::fs::create_dir_all(dir.join("meshes")).unwrap();
    let box_pose = Iso3::new(Vec3::new(0.5, 0.03, 0.015), Vec3::new(0.0, 0.0, 0.4));
    let ball_pose = Iso3::translation(0.46, -0.05, 0.025);
    let scene = RenderScene::from_shapes([
        (
            Iso3::translation(0.5, 0.0, -0.025),
            SharedShape::cuboid(0.3, 0.3, 0.025),
            0,
        ),
        (box_pose, SharedShape::cuboid(0.03, 0.02, 0.015), 1),
        (ball_pose, SharedShape::ball(0.025), 2),
    ])
    .unwrap()
    .with_threads(2);
    let frames: Vec<DepthFrame> = ViewSphere::default()
        .views(8)
        .into_iter()
        .map(|t| {
            scene
                .render(&camera(), &t, 1.0)
                .unwrap()
                .into_frame(t, 0.0, vec![])
        })
        .collect();
    ssgrasp::camera::capture_io::write_captures(dir, &frames).unwrap();
    let mut objects = vec![];
    for (id, name, spec, pose) in [
        (
            1,
            "box",
            ShapeSpec::Cuboid {
                size: [0.06, 0.04, 0.03],
            },
            box_pose,
        ),
        (2, "ball", ShapeSpec::Ball { radius: 0.025 }, ball_pose),
    ] {
        let mesh = format!("meshes/{id:02}_{name}.obj");
        ObjectShape::new(&spec)
            .unwrap()
            .mesh()
            .write_obj(&dir.join(&mesh))
            .unwrap();
        objects.push(serde_json::json!({
            "id": id, "name": name, "T_world_object": iso_to_rows(&pose), "mesh": mesh
        }));
    }
    let truth = serde_json::json!({
        "scene": "synthetic",
        "table": {"top_z": 0.0, "center": [0.5, 0.0], "size": [0.6, 0.6], "thickness": 0.05},
        "objects": objects,
    });
    std::fs::write(dir.join("truth.json"), truth.to_string()).unwrap();
}

fn args(
    captures: &std::path::Path,
    out: &std::path::Path,
) -> ssgrasp::cli::reconstruct::ReconstructArgs {
    ssgrasp::cli::reconstruct::ReconstructArgs {
        captures: captures.to_path_buf(),
        out: out.to_path_buf(),
        rerun: None,
        config: None,
        voxel: Some(0.003),
        trunc_voxels: None,
        origin: Some(vec![0.38, -0.12, -0.02]),
        size: Some(vec![0.24, 0.24, 0.1]),
        radii: None,
        threads: Some(2),
        mesh: true,
        no_truth: false,
        overwrite: false,
    }
}

fn tmp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("ssgrasp-recon-{}-{name}", std::process::id()))
}

#[test]
fn reconstruct_command_writes_clouds_and_report() {
    use ssgrasp::cli::{accuracy, reconstruct};
    use ssgrasp::recon::ply::read_cloud;
    let (caps, out) = (tmp("caps"), tmp("out"));
    synthetic_capture(&caps);
    let _ = std::fs::remove_dir_all(&out);
    reconstruct::run(&args(&caps, &out)).unwrap();
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["frames_used"], 8);
    assert!(report["seconds"].as_f64().unwrap() > 0.0);
    let acc = report["acc_match"]["0.005"].as_f64().unwrap();
    assert!(acc > 0.95, "acc_Match(5 mm) {acc}");
    let p95 = report["accuracy_m"]["p95"].as_f64().unwrap();
    assert!(p95 < 0.003, "accuracy p95 {p95}");
    let completeness = report["completeness"].as_f64().unwrap();
    assert!(completeness > 0.9, "completeness {completeness}");
    let objects = report["objects"].as_array().unwrap();
    assert_eq!(objects.len(), 2, "{objects:?}");
    for o in objects {
        assert_eq!(o["truth"]["truth_ids"].as_array().unwrap().len(), 1, "{o}");
    }
    let complete = read_cloud(&out.join("complete.ply")).unwrap();
    assert!(
        complete.has_normals() && complete.len() == report["points"].as_u64().unwrap() as usize
    );
    let first = read_cloud(&out.join("objects/00.ply")).unwrap();
    assert!(first.has_normals() && first.len() > 100);
    assert!(read_cloud(&out.join("mesh.ply")).unwrap().len() > 100);
    // An object cloud is a subset of the complete cloud: acc_Match 1 at any radius.
    accuracy::run(&accuracy::AccuracyArgs {
        single: out.join("objects/00.ply"),
        complete: out.join("complete.ply"),
        radius: vec![0.001],
        threads: 2,
        json: true,
    })
    .unwrap();
    let index = CloudIndex::new(&complete.points).unwrap();
    assert_eq!(
        acc_match(&first.points, &index, &[1e-6], 1).values(),
        vec![Some(1.0)]
    );
    // A second run refuses to overwrite, unless asked.
    let e = reconstruct::run(&args(&caps, &out))
        .unwrap_err()
        .to_string();
    assert!(e.contains("--overwrite"), "{e}");
    reconstruct::run(&reconstruct::ReconstructArgs {
        overwrite: true,
        ..args(&caps, &out)
    })
    .unwrap();
    std::fs::remove_dir_all(&caps).unwrap();
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn reconstruct_command_explains_bad_input() {
    use ssgrasp::cli::reconstruct::run;
    let caps = tmp("bad");
    let out = tmp("bad-out");
    let fails = |edit: &dyn Fn(&mut serde_json::Value), remove: Option<&str>| -> String {
        synthetic_capture(&caps);
        let jp = caps.join("camera.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&jp).unwrap()).unwrap();
        edit(&mut v);
        std::fs::write(&jp, v.to_string()).unwrap();
        if let Some(f) = remove {
            std::fs::remove_file(caps.join(f)).unwrap();
        }
        let e = run(&args(&caps, &out)).unwrap_err().to_string();
        assert!(!out.exists(), "a failed run leaves no output");
        e
    };
    let e = fails(&|_| {}, Some("depth_000003.png"));
    assert!(
        e.contains("frames[3].file") && e.contains("depth_000003.png"),
        "{e}"
    );
    let e = fails(&|v| v["frames"][1]["T_world_cam"][0][1] = 0.5.into(), None);
    assert!(
        e.contains("frames[1].T_world_cam") && e.contains("orthonormal"),
        "{e}"
    );
    let e = fails(&|v| v["depth_scale"] = 1.0.into(), None);
    assert!(
        e.contains("depth unit looks wrong") && e.contains("depth_scale 1000"),
        "{e}"
    );
    let e = fails(&|v| v["frames"] = serde_json::json!([]), None);
    assert!(e.contains("no frames"), "{e}");
    synthetic_capture(&caps);
    let far = ssgrasp::cli::reconstruct::ReconstructArgs {
        origin: Some(vec![2.0, 2.0, 2.0]),
        ..args(&caps, &out)
    };
    let e = run(&far).unwrap_err().to_string();
    assert!(
        e.contains("none of the 8 frames has depth inside the volume"),
        "{e}"
    );
    let bad = ssgrasp::cli::reconstruct::ReconstructArgs {
        voxel: Some(-1.0),
        ..args(&caps, &out)
    };
    assert!(run(&bad).unwrap_err().to_string().contains("voxel"));
    std::fs::remove_dir_all(&caps).unwrap();
}
