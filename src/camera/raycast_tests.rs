//! Tests of the ray-cast renderer against analytic geometry and parry.

use super::*;
use crate::math::Pt3;
use rapier3d::parry::math::{Pose, Vector};

fn k_small() -> Intrinsics {
    Intrinsics {
        width: 200,
        height: 150,
        fx: 170.0,
        fy: 170.0,
        cx: 99.5,
        cy: 74.5,
    }
}

/// Camera ray of pixel (u, v) in the camera frame.
fn ray(k: &Intrinsics, u: u32, v: u32) -> Vec3 {
    Vec3::new((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy, 1.0)
}

/// Face-by-face ray/box intersection in f64 (independent of the slab kernel): depth and the
/// distance of the hit point from the face's border (negative = outside), or `None`.
fn box_by_faces(t_cam_box: &Iso3, half: &Vec3, d_cam: &Vec3) -> Option<(f64, f64)> {
    let inv = t_cam_box.inverse();
    let o = inv.transform_point(&Pt3::origin()).coords.cast::<f64>();
    let d = inv.transform_vector(d_cam).cast::<f64>();
    let h = half.cast::<f64>();
    let mut best: Option<(f64, f64)> = None;
    for i in 0..3 {
        for s in [-1.0, 1.0] {
            if d[i] == 0.0 {
                continue;
            }
            let t = (s * h[i] - o[i]) / d[i];
            if t <= 0.0 || (o[i] - s * h[i]) * s <= 0.0 {
                continue; // behind, or a face turned away from the origin
            }
            let p = o + d * t;
            let margin = (0..3)
                .filter(|&j| j != i)
                .map(|j| h[j] - p[j].abs())
                .fold(f64::INFINITY, f64::min);
            if margin >= -1e-3 && best.is_none_or(|b| t < b.0) {
                best = Some((t, margin));
            }
        }
    }
    best
}

fn camera_pose() -> Iso3 {
    Iso3::new(Vec3::new(0.1, -0.05, -0.2), Vec3::new(0.05, -0.1, 0.02))
}

#[test]
fn plane_at_an_angle_is_exact() {
    let k = Intrinsics::default();
    let t_world_cam = camera_pose();
    let half = Vec3::new(2.0, 2.0, 0.05);
    let t_world_box = Iso3::new(Vec3::new(0.0, 0.1, 1.1), Vec3::new(0.6, 0.35, 0.1));
    let scene =
        RenderScene::from_shapes([(t_world_box, SharedShape::cuboid(half.x, half.y, half.z), 7)])
            .unwrap();
    let img = scene.render(&k, &t_world_cam, 5.0).unwrap();
    let t_cam_box = t_world_cam.inverse() * t_world_box;
    // The face towards the camera: its plane in the camera frame.
    let n_local = if t_cam_box.inverse_transform_point(&Pt3::origin()).z > 0.0 {
        1.0
    } else {
        -1.0
    };
    let q = (t_cam_box * Pt3::new(0.0, 0.0, n_local * half.z))
        .coords
        .cast::<f64>();
    let n = (t_cam_box * Vec3::new(0.0, 0.0, n_local)).cast::<f64>();
    let mut checked = 0;
    for v in 0..k.height {
        for u in 0..k.width {
            let d = ray(&k, u, v).cast::<f64>();
            let t = n.dot(&q) / n.dot(&d);
            let i = img.index(u, v);
            let p = t_cam_box.inverse_transform_point(&(d * t).cast::<f32>().into());
            if t > 0.0 && p.x.abs() < half.x - 1e-3 && p.y.abs() < half.y - 1e-3 && t < 5.0 {
                assert!(
                    (img.depth[i] as f64 - t).abs() < 5e-4,
                    "pixel ({u}, {v}): {} vs {t}",
                    img.depth[i]
                );
                assert!(
                    (img.depth[i] as f64 - t).abs() < 1e-5 * t.max(1.0),
                    "pixel ({u}, {v}): {} vs {t}",
                    img.depth[i]
                );
                assert_eq!(img.id[i], 7);
                let cos = n.dot(&d).abs() / d.norm();
                assert!((img.cos[i] as f64 - cos).abs() < 1e-4);
                checked += 1;
            }
        }
    }
    assert!(
        checked > k.pixels() / 2,
        "only {checked} pixels on the plane"
    );
}

#[test]
fn box_is_exact_with_and_without_fast_paths() {
    let k = k_small();
    let t_world_cam = camera_pose();
    let half = Vec3::new(0.03, 0.045, 0.025);
    let t_world_box = Iso3::new(Vec3::new(0.12, -0.03, 0.22), Vec3::new(0.7, -0.5, 0.3));
    for fast in [true, false] {
        let mut scene = RenderScene::from_shapes([(
            t_world_box,
            SharedShape::cuboid(half.x, half.y, half.z),
            3,
        )])
        .unwrap();
        scene.fast_paths = fast;
        let img = scene.render(&k, &t_world_cam, 5.0).unwrap();
        let t_cam_box = t_world_cam.inverse() * t_world_box;
        let (mut on, mut off) = (0, 0);
        for v in 0..k.height {
            for u in 0..k.width {
                let i = img.index(u, v);
                match box_by_faces(&t_cam_box, &half, &ray(&k, u, v)) {
                    Some((t, m)) if m > 1e-4 => {
                        assert!(
                            (img.depth[i] as f64 - t).abs() < 5e-4,
                            "fast={fast} ({u}, {v}): {} vs {t}",
                            img.depth[i]
                        );
                        assert!(
                            (img.depth[i] as f64 - t).abs() < 2e-5,
                            "fast={fast} ({u}, {v}): {} vs {t}",
                            img.depth[i]
                        );
                        assert_eq!(img.id[i], 3);
                        on += 1;
                    }
                    None => {
                        assert_eq!(img.depth[i], 0.0, "fast={fast} ({u}, {v}) should miss");
                        assert_eq!(img.id[i], NO_HIT);
                        off += 1;
                    }
                    _ => {}
                }
            }
        }
        assert!(on > 1000 && off > 1000, "on {on}, off {off}");
    }
}

/// A few shapes of every kernel on a table, seen from above at an angle.
fn tabletop() -> RenderScene {
    let tilt = |x: f32, y: f32, z: f32, r: Vec3| Iso3::new(Vec3::new(x, y, z), r);
    let parts = vec![
        (Pose::translation(0.0, 0.0, 0.0), SharedShape::ball(0.02)),
        (
            Pose::translation(0.0, 0.0, 0.03),
            SharedShape::cuboid(0.01, 0.01, 0.02),
        ),
    ];
    RenderScene::from_shapes([
        (
            Iso3::translation(0.0, 0.0, -0.02),
            SharedShape::cuboid(0.4, 0.4, 0.02),
            0,
        ),
        (
            tilt(0.05, 0.02, 0.03, Vec3::new(0.0, 0.0, 0.4)),
            SharedShape::cuboid(0.03, 0.02, 0.03),
            1,
        ),
        (
            tilt(-0.06, 0.05, 0.025, Vec3::zeros()),
            SharedShape::ball(0.025),
            2,
        ),
        (
            tilt(0.0, -0.07, 0.04, Vec3::new(1.57, 0.0, 0.0)),
            SharedShape::cylinder(0.04, 0.02),
            3,
        ),
        (
            tilt(-0.08, -0.05, 0.015, Vec3::new(0.0, 0.0, 0.7)),
            SharedShape::cylinder(0.05, 0.015),
            4,
        ),
        (
            tilt(0.09, -0.09, 0.02, Vec3::new(0.3, 0.2, 0.1)),
            SharedShape::capsule_x(0.03, 0.015),
            5,
        ),
        (
            tilt(0.1, 0.1, 0.02, Vec3::zeros()),
            SharedShape::compound(parts),
            6,
        ),
    ])
    .unwrap()
}

fn look_at(eye: Vec3, target: Vec3) -> Iso3 {
    let z = (target - eye).normalize();
    let x = z.cross(&Vec3::z()).normalize();
    let y = z.cross(&x);
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Iso3::from_parts(
        eye.into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Fast and parry paths agree, except on the cylinders (ids 3 and 4): parry 0.31's cylinder
/// ray cast is off by up to ~1 cm (see `ray_shapes`), so their pixels are left out.
#[test]
fn fast_paths_agree_with_parry_on_a_tabletop() {
    let k = Intrinsics::default();
    let cam = look_at(Vec3::new(0.3, -0.25, 0.35), Vec3::new(0.0, 0.0, 0.03));
    let mut scene = tabletop();
    assert_eq!(scene.len(), 8, "the compound is flattened");
    let fast = scene.render(&k, &cam, 2.0).unwrap();
    scene.fast_paths = false;
    let slow = scene.render(&k, &cam, 2.0).unwrap();
    let (mut differ, mut hits) = (0, 0);
    for i in 0..k.pixels() {
        if [3, 4].contains(&fast.id[i]) || [3, 4].contains(&slow.id[i]) {
            continue;
        }
        hits += (fast.id[i] != NO_HIT) as usize;
        if fast.id[i] != slow.id[i] {
            differ += 1;
        } else if fast.id[i] != NO_HIT {
            assert!(
                (fast.depth[i] - slow.depth[i]).abs() < 1e-4,
                "pixel {i}: {} vs {}",
                fast.depth[i],
                slow.depth[i]
            );
            assert!(
                (fast.cos[i] - slow.cos[i]).abs() < 1e-2,
                "pixel {i}: cos {} vs {}",
                fast.cos[i],
                slow.cos[i]
            );
        }
    }
    for id in 0..7 {
        assert!(fast.id.contains(&id), "shape {id} not visible");
    }
    assert!(hits > k.pixels() / 2);
    assert!(differ < hits / 1000, "{differ} pixels differ");
}

#[test]
fn threads_give_identical_images() {
    let k = Intrinsics::default();
    let cam = look_at(Vec3::new(-0.2, 0.3, 0.4), Vec3::new(0.0, 0.0, 0.03));
    let one = tabletop().render(&k, &cam, 2.0).unwrap();
    for threads in [2, 3] {
        let many = tabletop()
            .with_threads(threads)
            .render(&k, &cam, 2.0)
            .unwrap();
        assert_eq!(one.depth, many.depth);
        assert_eq!(one.id, many.id);
        assert_eq!(one.cos, many.cos);
    }
}

#[test]
fn occlusion_range_and_culling() {
    let k = k_small();
    let wall = (
        Iso3::translation(0.0, 0.0, 1.0),
        SharedShape::cuboid(3.0, 3.0, 0.01),
        1,
    );
    let ball = (Iso3::translation(0.0, 0.0, 0.5), SharedShape::ball(0.1), 2);
    let behind = (Iso3::translation(0.0, 0.0, -0.5), SharedShape::ball(0.3), 3);
    let scene = RenderScene::from_shapes([wall, ball, behind]).unwrap();
    let img = scene.render(&k, &Iso3::identity(), 3.0).unwrap();
    let centre = img.index(100, 75);
    assert_eq!(img.id[centre], 2);
    assert!((img.depth[centre] - 0.4).abs() < 1e-3);
    assert!((img.cos[centre] - 1.0).abs() < 1e-3);
    assert_eq!(img.id[img.index(0, 0)], 1);
    assert!((img.depth[img.index(0, 0)] - 0.99).abs() < 1e-5);
    assert!(!img.id.contains(&3) && !img.id.contains(&NO_HIT));
    // Beyond range: no return anywhere behind the ball.
    let img = scene.render(&k, &Iso3::identity(), 0.9).unwrap();
    assert_eq!(img.depth[img.index(0, 0)], 0.0);
    assert_eq!(img.id[img.index(0, 0)], NO_HIT);
    assert_eq!(img.id[centre], 2);
}

#[test]
fn camera_inside_a_box_sees_its_walls() {
    let k = k_small();
    let scene =
        RenderScene::from_shapes([(Iso3::identity(), SharedShape::cuboid(1.0, 1.0, 0.5), 4)])
            .unwrap();
    let img = scene.render(&k, &Iso3::identity(), 3.0).unwrap();
    assert!(img.id.iter().all(|&s| s == 4));
    assert!((img.depth_at(100, 75) - 0.5).abs() < 1e-4);
}

#[test]
fn halfspace_convex_hull_and_trimesh() {
    let k = k_small();
    let cam = look_at(Vec3::new(0.3, 0.1, 0.5), Vec3::zeros());
    let floor = SharedShape::halfspace(Vector::Z);
    let corners: Vec<Vector> = (0..8)
        .map(|c| {
            Vector::new(
                if c & 1 == 0 { -0.05 } else { 0.05 },
                if c & 2 == 0 { -0.04 } else { 0.04 },
                if c & 4 == 0 { 0.0 } else { 0.06 },
            )
        })
        .collect();
    let hull = SharedShape::convex_hull(&corners).unwrap();
    let cuboid = SharedShape::cuboid(0.05, 0.04, 0.03);
    let a = RenderScene::from_shapes([
        (Iso3::identity(), floor.clone(), 1),
        (Iso3::identity(), hull, 2),
    ])
    .unwrap()
    .render(&k, &cam, 3.0)
    .unwrap();
    let b = RenderScene::from_shapes([
        (Iso3::identity(), floor, 1),
        (Iso3::translation(0.0, 0.0, 0.03), cuboid, 2),
    ])
    .unwrap()
    .render(&k, &cam, 3.0)
    .unwrap();
    assert!(!a.id.contains(&NO_HIT));
    let differ = a.id.iter().zip(&b.id).filter(|(x, y)| x != y).count();
    assert!(differ < 20, "{differ}");
    let close = a
        .depth
        .iter()
        .zip(&b.depth)
        .filter(|(x, y)| (*x - *y).abs() < 1e-4)
        .count();
    assert!(close > k.pixels() - 20);
    // The same box as a triangle mesh.
    let (vtx, idx) = SharedShape::cuboid(0.05, 0.04, 0.03)
        .as_cuboid()
        .unwrap()
        .to_trimesh();
    let mesh = SharedShape::trimesh(vtx, idx).unwrap();
    let c = RenderScene::from_shapes([
        (Iso3::identity(), SharedShape::halfspace(Vector::Z), 1),
        (Iso3::translation(0.0, 0.0, 0.03), mesh, 2),
    ])
    .unwrap()
    .render(&k, &cam, 3.0)
    .unwrap();
    let differ = c.id.iter().zip(&b.id).filter(|(x, y)| x != y).count();
    assert!(differ < 20, "{differ}");
}

#[test]
fn unsupported_shapes_and_bad_input_are_errors() {
    let mut scene = RenderScene::new();
    let e = scene
        .add(
            Iso3::identity(),
            SharedShape::segment(Vector::ZERO, Vector::X),
            1,
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("segment"), "{e}");
    let e = scene
        .add(
            Iso3::identity(),
            SharedShape::polyline(vec![Vector::ZERO, Vector::X], None),
            1,
        )
        .unwrap_err()
        .to_string();
    assert!(e.contains("polyline"), "{e}");
    let inner = vec![
        (Pose::IDENTITY, SharedShape::ball(0.1)),
        (
            Pose::IDENTITY,
            SharedShape::segment(Vector::ZERO, Vector::X),
        ),
    ];
    assert!(
        scene
            .add(Iso3::identity(), SharedShape::compound(inner), 1)
            .is_err(),
        "a segment inside a compound"
    );
    assert!(scene.is_empty(), "a failed add adds nothing");
    assert!(scene
        .add(Iso3::identity(), SharedShape::ball(0.1), NO_HIT)
        .is_err());
    assert!(scene
        .add(
            Iso3::translation(f32::NAN, 0.0, 0.0),
            SharedShape::ball(0.1),
            1
        )
        .is_err());
    let k = k_small();
    assert!(scene.render(&k, &Iso3::identity(), 0.0).is_err());
    assert!(scene
        .render(&Intrinsics { fx: 0.0, ..k }, &Iso3::identity(), 1.0)
        .is_err());
}

#[test]
fn colliders_filtered_by_id() {
    use rapier3d::geometry::ColliderBuilder;
    let mut set = ColliderSet::new();
    set.insert(
        ColliderBuilder::ball(0.1)
            .translation(Vector::new(0.0, 0.0, 0.5))
            .user_data(5)
            .build(),
    );
    set.insert(
        ColliderBuilder::cuboid(1.0, 1.0, 0.01)
            .translation(Vector::new(0.0, 0.0, 1.0))
            .user_data(0)
            .build(),
    );
    set.insert(
        ColliderBuilder::cuboid(0.05, 0.05, 0.05)
            .translation(Vector::new(0.0, 0.0, 0.2))
            .sensor(true)
            .user_data(9)
            .build(),
    );
    let mut scene = RenderScene::new();
    scene
        .add_colliders(&set, |_, c| {
            (c.user_data != 0).then_some(c.user_data as u32)
        })
        .unwrap();
    assert_eq!(scene.len(), 1);
    let img = scene.render(&k_small(), &Iso3::identity(), 3.0).unwrap();
    assert_eq!(img.id[img.index(100, 75)], 5);
    assert_eq!(img.id[img.index(0, 0)], NO_HIT);
}
