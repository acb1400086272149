//! Ray-cast depth rendering of the peers' tabletop (shared/peers/scene.py): a 0.8 m table box
//! plus 10 primitives of 2–8 cm, 640×480 at fx = fy = 540, 30 views on a 0.5 m hemisphere.
//! Each iteration renders the next view; compare with bench_raycast.py (Open3D / Embree).
//! The mesh scene replaces each primitive by a 4,900-triangle mesh of it (a UV sphere
//! projected onto its surface), built as a mesh object and ray cast through the mesh's BVH;
//! `SSGRASP_BENCH_MESH_OBJ=FILE` writes those meshes (world frame) for the Open3D peer.

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use rapier3d::parry::math::Vector as PVec;
use rapier3d::parry::query::Ray;
use rapier3d::parry::shape::SharedShape;
use ssgrasp::camera::{Intrinsics, NoiseModel, RenderScene, NO_HIT};
use ssgrasp::math::{Iso3, Vec3};
use ssgrasp::object::{ObjectShape, ShapeSpec, TriMeshData};
use ssgrasp::rng::Rng;
use std::f32::consts::{FRAC_PI_2, PI};
use std::hint::black_box;

/// The table and 10 primitives, drawn like scene.py's `object_meshes` (own seeded generator).
fn peer_scene() -> RenderScene {
    RenderScene::from_shapes(peer_shapes()).expect("peer scene")
}

/// Rings (and segments) of the UV sphere each mesh is projected from: 2·50·49 = 4,900 triangles.
const MESH_RES: usize = 50;

/// A closed mesh of a convex `shape` (the origin inside): a UV sphere's vertices moved along
/// their direction onto its surface.
fn mesh_of(shape: &SharedShape) -> TriMeshData {
    let n = MESH_RES;
    let mut m = TriMeshData::default();
    let onto = |d: Vec3| {
        let ray = Ray::new(PVec::ZERO, PVec::new(d.x, d.y, d.z));
        let t = shape
            .cast_local_ray(&ray, 1.0, false)
            .expect("origin inside");
        let p = d * t;
        [p.x, p.y, p.z]
    };
    m.vertices.push(onto(-Vec3::z()));
    for i in 1..n {
        let th = PI * i as f32 / n as f32;
        for j in 0..n {
            let ph = 2.0 * PI * j as f32 / n as f32;
            m.vertices.push(onto(Vec3::new(
                th.sin() * ph.cos(),
                th.sin() * ph.sin(),
                -th.cos(),
            )));
        }
    }
    m.vertices.push(onto(Vec3::z()));
    let ring = |i: usize, j: usize| (1 + (i - 1) * n + j % n) as u32;
    let top = (m.vertices.len() - 1) as u32;
    for j in 0..n {
        m.triangles.push([0, ring(1, j + 1), ring(1, j)]);
        m.triangles.push([top, ring(n - 1, j), ring(n - 1, j + 1)]);
        for i in 1..n - 1 {
            m.triangles
                .push([ring(i, j), ring(i, j + 1), ring(i + 1, j + 1)]);
            m.triangles
                .push([ring(i, j), ring(i + 1, j + 1), ring(i + 1, j)]);
        }
    }
    if m.volume() < 0.0 {
        m.triangles.iter_mut().for_each(|t| t.swap(1, 2));
    }
    m
}

/// The peer scene with every primitive replaced by a mesh object of it (same poses).
fn mesh_scene() -> (RenderScene, usize) {
    let mut tris = 0;
    let mut obj = String::new();
    let mut base = 0;
    let shapes: Vec<_> = peer_shapes()
        .into_iter()
        .map(|(pose, shape, id)| {
            if id == 0 {
                return (pose, shape, id);
            }
            let mesh = mesh_of(&shape);
            tris += mesh.triangles.len();
            let w = mesh.transformed(&pose);
            for v in &w.vertices {
                obj += &format!("v {} {} {}\n", v[0], v[1], v[2]);
            }
            for t in &w.triangles {
                obj += &format!(
                    "f {} {} {}\n",
                    t[0] + base + 1,
                    t[1] + base + 1,
                    t[2] + base + 1
                );
            }
            base += w.vertices.len() as u32;
            let hull = vec![mesh.vertices.clone()];
            let spec = ShapeSpec::Mesh {
                file: format!("bench_{id}.obj").into(),
                collision: None,
                scale: 1.0,
            };
            let object = ObjectShape::from_mesh(&spec, mesh, &hull).expect("mesh object");
            (pose, object.render_shape(), id)
        })
        .collect();
    if let Some(path) = std::env::var_os("SSGRASP_BENCH_MESH_OBJ") {
        std::fs::write(&path, obj).expect("write the mesh scene");
        eprintln!("wrote the mesh scene's objects to {path:?}");
    }
    (RenderScene::from_shapes(shapes).expect("mesh scene"), tris)
}

/// The peer scene's table and primitives as `(T_world_shape, shape, id)`.
fn peer_shapes() -> Vec<(Iso3, SharedShape, u32)> {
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
    shapes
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
    let (mesh, tris) = mesh_scene();
    let m0 = mesh.render(&k, &views[0], 3.0).unwrap();
    let same = m0.id.iter().zip(&img.id).filter(|(a, b)| a == b).count();
    eprintln!(
        "mesh scene: {tris} object triangles; view 0 pixel ids agree with the primitives' on {same} of {}",
        k.pixels()
    );
    for threads in [1, 2] {
        let scene = mesh_scene().0.with_threads(threads);
        let mut i = 0;
        group.bench_function(format!("mesh scene, {threads} thread(s)"), |b| {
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
