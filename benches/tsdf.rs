//! TSDF fusion, surface extraction and acc_Match on the peers' tabletop (shared/peers/scene.py):
//! a 0.8 m table box plus 10 primitives of 2–8 cm, 640×480 at fx = fy = 540, 30 views on a
//! 0.5 m hemisphere, a dense volume over the 0.4 m workspace cube at 2 and 4 mm. Frames are
//! masked to the cube (+ 4 voxels at 4 mm), as bench_tsdf.py does for Open3D; compare with
//! bench_tsdf.py (VoxelBlockGrid) and bench_nn.py (scipy cKDTree).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::deproject::world_points;
use ssgrasp::camera::{DepthFrame, Intrinsics, RenderScene};
use ssgrasp::math::{Iso3, Pt3, Vec3};
use ssgrasp::recon::{acc_match, CloudIndex, TsdfConfig, TsdfVolume};
use ssgrasp::rng::Rng;
use std::f32::consts::{FRAC_PI_2, PI};
use std::hint::black_box;

/// The workspace cube of scene.py: 0.4 m, origin (−0.2, −0.2, −0.05).
const CUBE_ORIGIN: [f32; 3] = [-0.2, -0.2, -0.05];
const CUBE_SIZE: f32 = 0.4;

/// The table and 10 primitives, drawn like scene.py's `object_meshes` (own seeded generator).
fn peer_scene() -> RenderScene {
    let mut rng = Rng::new(7);
    let mut shapes = vec![(
        Iso3::translation(0.0, 0.0, -0.02),
        SharedShape::cuboid(0.4, 0.4, 0.02),
        0,
    )];
    let mut centres: Vec<(f32, f32)> = Vec::new();
    for i in 0..10 {
        let size = rng.range(0.02, 0.08);
        // (shape, rotation before the yaw, height of the centre above the table)
        let (shape, base, z) = match i % 4 {
            0 => {
                let d = [
                    rng.range(0.02, 0.08),
                    rng.range(0.02, 0.08),
                    rng.range(0.02, 0.08).min(size),
                ];
                (
                    SharedShape::cuboid(d[0] / 2.0, d[1] / 2.0, d[2] / 2.0),
                    UnitQuaternion::identity(),
                    d[2] / 2.0,
                )
            }
            1 => (
                SharedShape::ball(size / 2.0),
                UnitQuaternion::identity(),
                size / 2.0,
            ),
            2 => {
                let r = rng.range(0.01, 0.03);
                let upright = UnitQuaternion::from_axis_angle(&Vec3::x_axis(), FRAC_PI_2);
                (SharedShape::cylinder(size / 2.0, r), upright, size / 2.0)
            }
            _ => {
                let r = rng.range(0.01, 0.03);
                (
                    SharedShape::cylinder(size / 2.0, r),
                    UnitQuaternion::identity(),
                    r,
                )
            }
        };
        let yaw = UnitQuaternion::from_axis_angle(&Vec3::z_axis(), rng.range(0.0, PI));
        let mut xy = (0.0, 0.0);
        for _ in 0..200 {
            xy = (rng.range(-0.12, 0.12), rng.range(-0.12, 0.12));
            if centres
                .iter()
                .all(|c| ((xy.0 - c.0).powi(2) + (xy.1 - c.1).powi(2)).sqrt() > 0.06)
            {
                break;
            }
        }
        centres.push(xy);
        let pose = Iso3::from_parts(Vec3::new(xy.0, xy.1, z).into(), yaw * base);
        shapes.push((pose, shape, i + 1));
    }
    RenderScene::from_shapes(shapes).expect("peer scene")
}

/// scene.py's `hemisphere_views`: T_world_cam of n views around (0, 0, 0.05) at 0.5 m.
fn hemisphere_views(n: usize) -> Vec<Iso3> {
    let target = Vec3::new(0.0, 0.0, 0.05);
    (0..n)
        .map(|i| {
            let az = 2.0 * PI * i as f32 * 0.618034;
            let el = (25.0 + 50.0 * (i as f32 + 0.5) / n as f32).to_radians();
            let eye = target + 0.5 * Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let z = (target - eye).normalize();
            let x = z.cross(&Vec3::z()).normalize();
            let y = z.cross(&x);
            let r = Rotation3::from_matrix_unchecked(Matrix3::from_columns(&[x, y, z]));
            Iso3::from_parts(eye.into(), UnitQuaternion::from_rotation_matrix(&r))
        })
        .collect()
}

/// Zeroes the pixels whose world point lies outside the cube grown by `margin` (scene.py's
/// `mask_to_cube`).
fn mask_to_cube(frame: &mut DepthFrame, margin: f32) {
    let k = frame.intrinsics;
    let w = k.width as usize;
    let (lo, hi) = (
        Vec3::from(CUBE_ORIGIN) - Vec3::repeat(margin),
        Vec3::from(CUBE_ORIGIN) + Vec3::repeat(CUBE_SIZE + margin),
    );
    for (i, z) in frame.depth.iter_mut().enumerate() {
        if *z <= 0.0 {
            continue;
        }
        let pc =
            ssgrasp::camera::deproject::pixel_to_camera(&k, (i % w) as f32, (i / w) as f32, *z);
        let p = (frame.t_world_cam * pc).coords;
        if (0..3).any(|d| p[d] < lo[d] || p[d] > hi[d]) {
            *z = 0.0;
        }
    }
}

fn frames() -> Vec<DepthFrame> {
    let k = Intrinsics::default();
    let scene = peer_scene().with_threads(2);
    hemisphere_views(30)
        .into_iter()
        .map(|t| {
            let mut f = scene
                .render(&k, &t, 1.0)
                .unwrap()
                .into_frame(t, 0.0, vec![]);
            mask_to_cube(&mut f, 4.0 * 0.004);
            f
        })
        .collect()
}

fn volume(voxel: f32, threads: usize) -> TsdfVolume {
    TsdfVolume::new(TsdfConfig {
        origin: CUBE_ORIGIN,
        size: [CUBE_SIZE; 3],
        voxel,
        threads,
        ..Default::default()
    })
    .unwrap()
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let valid = frames[0].depth.iter().filter(|&&z| z > 0.0).count();
    for voxel in [0.004f32, 0.002] {
        let s = volume(voxel, 1).integrate(&frames[0]).unwrap();
        eprintln!(
            "view 0: {valid} masked pixels with depth; {} mm: {} blocks of 8³, {} voxels updated",
            voxel * 1e3,
            s.blocks,
            s.voxels_updated
        );
    }
    let mut g = c.benchmark_group("tsdf 640x480 peer scene");
    g.sample_size(20);
    for voxel in [0.004f32, 0.002] {
        for threads in [1, 2] {
            let mut vol = volume(voxel, threads);
            let mut i = 0;
            g.bench_function(
                format!(
                    "integrate one frame, {} mm, {threads} thread(s)",
                    voxel * 1e3
                ),
                |b| {
                    b.iter(|| {
                        i = (i + 1) % frames.len();
                        black_box(vol.integrate(&frames[i]).unwrap())
                    })
                },
            );
        }
        let mut vol = volume(voxel, 2);
        for f in &frames {
            vol.integrate(f).unwrap();
        }
        for threads in [1, 2] {
            let mut v = vol.clone();
            v.set_threads(threads);
            let n = v.extract_points(0.1).len();
            g.bench_function(
                format!(
                    "extract points ({n}), {} mm, {threads} thread(s)",
                    voxel * 1e3
                ),
                |b| b.iter(|| black_box(v.extract_points(0.1))),
            );
        }
        let m = vol.extract_mesh(0.1);
        g.bench_function(
            format!(
                "extract mesh ({} triangles), {} mm, 1 thread",
                m.triangles.len(),
                voxel * 1e3
            ),
            |b| b.iter(|| black_box(vol.extract_mesh(0.1))),
        );
    }
    g.finish();

    // acc_Match: 50k queries from view 0 against 200k points of the fused views' surface.
    let mut rng = Rng::new(0);
    let mut all: Vec<Pt3> = frames.iter().flat_map(world_points).collect();
    rng.shuffle(&mut all);
    all.truncate(200_000);
    let mut view = world_points(&frames[0]);
    rng.shuffle(&mut view);
    view.truncate(50_000);
    let mut g = c.benchmark_group("acc_Match 50k queries vs 200k points");
    g.sample_size(20);
    g.bench_function("k-d tree build (200k)", |b| {
        b.iter_batched(
            || all.clone(),
            |p| black_box(CloudIndex::new(&p).unwrap()),
            BatchSize::LargeInput,
        )
    });
    let index = CloudIndex::new(&all).unwrap();
    let radii = [0.001, 0.002, 0.003];
    let a = acc_match(&view, &index, &radii, 1);
    eprintln!("acc_Match view 0 vs 200k: {:?}", a.values());
    for threads in [1, 2] {
        g.bench_function(format!("50k queries, 3 radii, {threads} thread(s)"), |b| {
            b.iter(|| black_box(acc_match(&view, &index, &radii, threads)))
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
