//! Tests of object shapes and meshes.

use super::piece::*;
use super::shape::*;
use super::spec::*;
use crate::math::*;
use rapier3d::parry::query::PointQuery;
use std::f32::consts::*;

fn shape(s: ShapeSpec) -> ObjectShape {
    ObjectShape::new(&s).unwrap()
}

#[test]
fn cuboid_and_ball_mesh_volumes() {
    let c = shape(ShapeSpec::Cuboid {
        size: [0.1, 0.05, 0.02],
    });
    assert!(
        (c.mesh().volume() - 1e-4).abs() < 1e-9,
        "{}",
        c.mesh().volume()
    );
    let r = 0.03;
    let b = shape(ShapeSpec::Ball { radius: r });
    let exact = 4.0 / 3.0 * PI * r * r * r;
    let rel = (b.mesh().volume() - exact).abs() / exact;
    assert!(rel < 0.02, "ball volume off by {rel}");
    assert!((b.clampable_width() - 0.06).abs() < 1e-6);
}

#[test]
fn primitive_volumes_match_parry() {
    for s in [
        ShapeSpec::Cylinder {
            radius: 0.02,
            height: 0.1,
        },
        ShapeSpec::Capsule {
            radius: 0.015,
            length: 0.08,
        },
        ShapeSpec::Ellipsoid {
            radii: [0.035, 0.026, 0.024],
        },
        ShapeSpec::BallHull {
            balls: vec![[0.0, 0.0, 0.0, 0.029], [0.0, 0.0, 0.045, 0.017]],
        },
    ] {
        let o = shape(s.clone());
        let rel = (o.volume() - o.collider_volume()).abs() / o.collider_volume();
        assert!(
            rel < 0.02,
            "{s:?}: mesh {} parry {}",
            o.volume(),
            o.collider_volume()
        );
    }
}

#[test]
fn compound_meshes_are_closed_unions() {
    let star = shape(ShapeSpec::StarPrism {
        points: 5,
        outer_radius: 0.028,
        inner_radius: 0.017,
        length: 0.085,
        taper: 0.6,
    });
    let torus = shape(ShapeSpec::Torus {
        major_radius: 0.022,
        minor_radius: 0.007,
    });
    for o in [&star, &torus] {
        let rel = (o.volume() - o.collider_volume()).abs() / o.collider_volume();
        assert!(
            rel < 1e-3,
            "mesh {} pieces {}",
            o.volume(),
            o.collider_volume()
        );
    }
    let exact = 2.0 * PI * PI * 0.022 * 0.007f32.powi(2);
    assert!((torus.volume() - exact).abs() / exact < 0.06);
    assert!(
        (torus.clampable_width() - 0.014).abs() < 1e-4,
        "{}",
        torus.clampable_width()
    );
    // Overlapping parts: the volume lies between the largest part and the sum of the parts.
    let bottle = shape(ShapeSpec::Compound {
        parts: vec![
            PartSpec {
                shape: ShapeSpec::Cylinder {
                    radius: 0.018,
                    height: 0.06,
                },
                position: [0.0, 0.0, 0.0],
                rpy_deg: [0.0; 3],
            },
            PartSpec {
                shape: ShapeSpec::Cylinder {
                    radius: 0.02,
                    height: 0.02,
                },
                position: [0.0, 0.0, 0.035],
                rpy_deg: [0.0; 3],
            },
        ],
    });
    let sum = bottle.collider_volume();
    let overlap = PI * 0.018f32.powi(2) * 0.005;
    let exact = sum - overlap;
    assert!(
        (bottle.volume() - exact).abs() / exact < 0.01,
        "{} vs {}",
        bottle.volume(),
        exact
    );
}

#[test]
fn surface_query_primitives() {
    let c = shape(ShapeSpec::Cuboid {
        size: [0.1, 0.06, 0.04],
    });
    let pose = Iso3::new(Vec3::new(0.5, 0.0, 0.02), Vec3::new(0.0, 0.0, 0.3));
    let q = c.surface_query(&pose, &(pose * Pt3::new(0.0, 0.0, 0.01)));
    assert!((q.distance + 0.01).abs() < 1e-6);
    assert!((q.normal - pose.rotation * Vec3::z()).norm() < 1e-5);
    let q = c.surface_query(&pose, &(pose * Pt3::new(0.07, 0.0, 0.0)));
    assert!((q.distance - 0.02).abs() < 1e-6);
    assert!((q.closest - pose * Pt3::new(0.05, 0.0, 0.0)).norm() < 1e-6);
    let cyl = shape(ShapeSpec::Cylinder {
        radius: 0.02,
        height: 0.1,
    });
    let q = cyl.local_surface_query(&Pt3::new(0.0, 0.0, 0.06));
    assert!((q.distance - 0.01).abs() < 1e-6 && (q.normal - Vec3::z()).norm() < 1e-6);
    let q = cyl.local_surface_query(&Pt3::new(0.0, 0.015, 0.0));
    assert!((q.distance + 0.005).abs() < 1e-6 && (q.normal - Vec3::y()).norm() < 1e-6);
    let e = shape(ShapeSpec::Ellipsoid {
        radii: [0.03, 0.02, 0.01],
    });
    let q = e.local_surface_query(&Pt3::new(0.0, 0.0, 0.004));
    assert!(
        (q.distance + 0.006).abs() < 1e-4 && q.normal.z > 0.99,
        "{q:?}"
    );
}

#[test]
fn surface_query_compound_matches_mesh() {
    let star = shape(ShapeSpec::StarPrism {
        points: 5,
        outer_radius: 0.028,
        inner_radius: 0.017,
        length: 0.085,
        taper: 0.6,
    });
    let mesh = star.surface.as_ref().unwrap();
    let mut rng = crate::rng::Rng::new(3);
    for _ in 0..400 {
        let p = Pt3::new(
            rng.range(-0.035, 0.035),
            rng.range(-0.035, 0.035),
            rng.range(-0.05, 0.05),
        );
        let q = star.local_surface_query(&p);
        let proj = mesh.project_local_point(pv(&p.coords), false);
        let dm = (nv(proj.point) - p.coords).norm();
        assert!(
            (q.distance.abs() - dm).abs() < 2e-5,
            "at {p:?}: {} vs mesh {dm}",
            q.distance
        );
        assert_eq!(q.distance < 0.0, star.contains(&Iso3::identity(), &p));
        assert!((q.normal.norm() - 1.0).abs() < 1e-4);
        // The closest point lies on the surface.
        let back = star.local_surface_query(&q.closest);
        assert!(back.distance.abs() < 1e-4, "at {p:?}: {q:?}, back {back:?}");
    }
}

#[test]
fn writers() {
    let c = shape(ShapeSpec::Cuboid {
        size: [0.1, 0.05, 0.02],
    });
    let obj = c.mesh().to_obj_string();
    assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), 8);
    assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 12);
    let ply = c.mesh().to_ply_bytes();
    let header_end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
    assert_eq!(ply.len() - header_end, 8 * 24 + 12 * 13);
}

#[test]
fn bad_fields_are_named() {
    let e = ObjectShape::new(&ShapeSpec::Cylinder {
        radius: -1.0,
        height: 0.1,
    })
    .unwrap_err();
    assert!(e.contains("shape.radius"), "{e}");
    let e = ObjectShape::new(&ShapeSpec::Compound {
        parts: vec![PartSpec {
            shape: ShapeSpec::Ball { radius: 0.0 },
            position: [0.0; 3],
            rpy_deg: [0.0; 3],
        }],
    })
    .unwrap_err();
    assert!(e.contains("shape.parts[0].radius"), "{e}");
}
