//! Ray-cast depth rendering of the peers' tabletop (shared/peers/scene.py): a 0.8 m table box
//! plus 10 primitives of 2–8 cm, 640×480 at fx = fy = 540, 30 views on a 0.5 m hemisphere.
//! Each iteration renders the next view; compare with bench_raycast.py (Open3D / Embree).

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::{Intrinsics, NoiseModel, RenderScene, NO_HIT};
use ssgrasp::math::{Iso3, Vec3};
use ssgrasp::rng::Rng;
use std::f32::consts::{FRAC_PI_2, PI};
use std::hint::black_box;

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

fn bench(c: &mut Criterion) {
    let k = Intrinsics::default();
    let views = hemisphere_views(30);
    let scene = peer_scene();
    let img = scene.render(&k, &views[0], 3.0).unwrap();
    let hits = img.id.iter().filter(|&&s| s != NO_HIT).count();
    let objects = img.id.iter().filter(|&&s| s != NO_HIT && s != 0).count();
    eprintln!(
        "view 0: {hits} of {} pixels hit, {objects} on objects",
        k.pixels()
    );
    let mut group = c.benchmark_group("raycast 640x480 peer scene");
    for threads in [1, 2] {
        let scene = peer_scene().with_threads(threads);
        let mut i = 0;
        group.bench_function(format!("{threads} thread(s)"), |b| {
            b.iter(|| {
                i = (i + 1) % views.len();
                black_box(scene.render(&k, &views[i], 3.0).unwrap())
            })
        });
    }
    let noise = NoiseModel::d435();
    let mut rng = Rng::new(1);
    group.bench_function("D435 noise on a rendered frame", |b| {
        b.iter_batched_ref(
            || img.clone(),
            |frame| noise.apply(frame, &mut rng),
            criterion::BatchSize::LargeInput,
        )
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
