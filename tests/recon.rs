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
    for (cx, cy, s) in [(0.45f32, 0.05f32, 0.03f32), (0.6, -0.1, 0.04), (0.4, -0.12, 0.025)] {
        for _ in 0..3000 {
            let (a, b) = (rng.range(-s, s), rng.range(0.0, 2.0 * s));
            let p = match rng.below(3) {
                0 => Pt3::new(cx + a, cy + rng.range(-s, s), 0.02 + 2.0 * s),
                1 => Pt3::new(cx + s, cy + a, 0.02 + b),
                _ => Pt3::new(cx + a, cy - s, 0.02 + b),
            };
            cloud.points.push(p + Vec3::new(0.0, 0.0, 0.001 * rng.normal()));
        }
    }
    for _ in 0..2000 {
        cloud.points.push(Pt3::new(rng.range(0.3, 0.7), rng.range(-0.2, 0.2), rng.range(-0.1, 0.2)));
    }
    let seg = segment(&cloud, &SegmentConfig { min_cluster_points: 500, ..Default::default() }).unwrap();
    let angle = seg.plane.normal.angle(&truth).to_degrees();
    let height = seg.plane.distance(&centre).abs();
    assert!(angle < 0.5, "plane off by {angle}°");
    assert!(height < 0.001, "plane {height} m from the table centre");
    assert_eq!(seg.objects.len(), 3, "{:?}", seg.objects.iter().map(Vec::len).collect::<Vec<_>>());
}
