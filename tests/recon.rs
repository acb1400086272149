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

fn fuse(frames: &[DepthFrame], centre: Vec3, voxel: f32) -> (TsdfVolume, PointCloud) {
    fuse_with(frames, centre, voxel, TsdfConfig::default())
}

fn fuse_with(frames: &[DepthFrame], centre: Vec3, voxel: f32, base: TsdfConfig) -> (TsdfVolume, PointCloud) {
    let half = 0.06;
    let mut vol = TsdfVolume::new(TsdfConfig {
        origin: (centre - Vec3::repeat(half)).into(),
        size: [2.0 * half; 3],
        voxel,
        ..base
    })
    .unwrap();
    for f in frames {
        vol.integrate(f).unwrap();
    }
    let mw: f32 = std::env::var("MW").ok().and_then(|v| v.parse().ok()).unwrap_or(1.0);
    let cloud = vol.extract_points(mw);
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
    assert!(covered as f32 >= 0.97 * dirs.len() as f32, "{covered} of 500 covered");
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
    let frames = render_views(SharedShape::ball(0.03), Iso3::translation(c.x, c.y, c.z), c, 8);
    let (_, cloud) = fuse(&frames, c, 0.002);
    let index = CloudIndex::new(&cloud.points).unwrap();
    let radii = [0.001, 0.002, 0.003, 0.004, 0.005];
    let own = acc_match(&cloud.points, &index, &radii, 2);
    assert_eq!(own.values(), vec![Some(1.0); 5]);
    let mut last = 1.0;
    for shift in [0.001f32, 0.003, 0.01] {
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
fn debug_stats() {
    let stats = |mut e: Vec<f32>| {
        e.sort_by(f32::total_cmp);
        let n = e.len();
        format!("n {n} median {:.5} p95 {:.5} p99 {:.5} max {:.5} >2mm {}", e[n / 2], e[n * 95 / 100], e[n * 99 / 100], e[n - 1], e.iter().filter(|x| **x > 0.002).count())
    };
    let (c, r) = (Vec3::new(0.4, 0.1, 0.05), 0.03);
    let sf = render_views(SharedShape::ball(r), Iso3::translation(c.x, c.y, c.z), c, 8);
    let bc = Vec3::new(0.5, -0.1, 0.04);
    let h = Vec3::new(0.03, 0.02, 0.015);
    let pose = Iso3::new(bc, Vec3::new(0.3, -0.2, 0.7));
    let bf = render_views(SharedShape::cuboid(h.x, h.y, h.z), pose, bc, 10);
    for behind in [4.0, 2.0, 1.5, 1.0] {
        for angle in [false, true] {
            let cfg = TsdfConfig { behind_voxels: behind, angle_weighting: angle, ..Default::default() };
            let (_, cloud) = fuse_with(&sf, c, 0.002, cfg.clone());
            let e: Vec<f32> = cloud.points.iter().map(|p| ((p.coords - c).norm() - r).abs()).collect();
            let badn = cloud.points.iter().zip(&cloud.normals).filter(|(p, n)| n.dot(&(p.coords - c).normalize()) < 0.9).count();
            let index = CloudIndex::new(&cloud.points).unwrap();
            let dirs = fibonacci_sphere(2000);
            let cov = dirs.iter().filter(|d| index.nearest(&Pt3::from(c + *d * r)).unwrap().1 < 0.002).count();
            eprintln!("behind {behind} angle {angle}: sphere {} bad normals {badn} cover {cov}", stats(e));
            let (_, cloud) = fuse_with(&bf, bc, 0.002, cfg);
            let e: Vec<f32> = cloud.points.iter().map(|p| box_sdf(&pose.inverse_transform_point(p).coords, &h).abs()).collect();
            eprintln!("behind {behind} angle {angle}: box {}", stats(e));
        }
    }
}
