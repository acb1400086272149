//! Mesh objects end to end: the depth camera ray-casts their surface mesh exactly, an STL and
//! an OBJ of one cube render alike, truth samples lie on the mesh, and a mesh object falls
//! and rests on the table in the simulated cell. Every file is written by the test.

use ssgrasp::camera::{Intrinsics, RenderScene, NO_HIT};
use ssgrasp::grasp::surface::sample_object;
use ssgrasp::math::{Iso3, Pt3, Vec3};
use ssgrasp::object::ObjectLibrary;
use ssgrasp::rng::Rng;
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::{SimRobotConfig, SimTruth};
use ssgrasp::sim::world::PhysicsParams;
use std::path::{Path, PathBuf};

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-it-mesh-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// Corners and outward triangles of a box [lo, hi].
fn box_tris(lo: [f32; 3], hi: [f32; 3]) -> (Vec<[f32; 3]>, Vec<[usize; 3]>) {
    let v = (0..8)
        .map(|i| [0, 1, 2].map(|k| if i >> k & 1 == 0 { lo[k] } else { hi[k] }))
        .collect();
    let mut t = Vec::new();
    for q in [
        [0, 2, 6, 4],
        [1, 5, 7, 3],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 6, 7, 5],
    ] {
        t.push([q[0], q[1], q[2]]);
        t.push([q[0], q[2], q[3]]);
    }
    (v, t)
}

fn write_obj(path: &Path, lo: [f32; 3], hi: [f32; 3]) {
    let (v, t) = box_tris(lo, hi);
    let mut s = String::from("# a box\n");
    for p in &v {
        s += &format!("v {} {} {}\n", p[0], p[1], p[2]);
    }
    for f in &t {
        s += &format!("f {} {} {}\n", f[0] + 1, f[1] + 1, f[2] + 1);
    }
    std::fs::write(path, s).unwrap();
}

fn write_stl(path: &Path, lo: [f32; 3], hi: [f32; 3]) {
    let (v, t) = box_tris(lo, hi);
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(t.len() as u32).to_le_bytes());
    for f in &t {
        b.extend_from_slice(&[0u8; 12]);
        for &k in f {
            for c in v[k] {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    std::fs::write(path, b).unwrap();
}

fn library(dir: &Path, entries: &[(&str, &str)]) -> ObjectLibrary {
    let mut s = format!("[vhacd]\ncache_dir = {:?}\n", dir.join("cache"));
    for (name, file) in entries {
        s += &format!(
            "[[object]]\nname = \"{name}\"\nsplit = \"data\"\nmass = 0.1\n\
             shape = {{ type = \"mesh\", file = \"{file}\" }}\n"
        );
    }
    std::fs::write(dir.join("lib.toml"), s).unwrap();
    ObjectLibrary::load(dir.join("lib.toml")).unwrap()
}

#[test]
fn a_mesh_cube_renders_at_its_analytic_depth() {
    let d = temp("depth");
    write_obj(&d.join("cube.obj"), [-0.02; 3], [0.02; 3]);
    let lib = library(&d, &[("cube", "cube.obj")]);
    let shape = lib.get("cube").unwrap().shape.render_shape();
    assert!(shape.as_trimesh().is_some(), "the camera sees the mesh");
    let scene = RenderScene::from_shapes([(Iso3::translation(0.0, 0.0, 0.5), shape, 7)]).unwrap();
    let k = Intrinsics::default();
    let img = scene.render(&k, &Iso3::identity(), 2.0).unwrap();
    let mut hits = 0;
    for (i, (&z, &id)) in img.depth.iter().zip(&img.id).enumerate() {
        let (u, v) = ((i % 640) as f32, (i / 640) as f32);
        let (x, y) = ((u - k.cx) / k.fx * 0.48, (v - k.cy) / k.fy * 0.48);
        let inside = x.abs() < 0.0199 && y.abs() < 0.0199;
        let outside = x.abs() > 0.0201 || y.abs() > 0.0201;
        if id == 7 {
            hits += 1;
            assert!(
                (z - 0.48).abs() < 1e-5,
                "pixel ({u}, {v}): depth {z}, want 0.48"
            );
            let want = 1.0 / (1.0 + (x * x + y * y) / 0.2304).sqrt();
            // (On the rim a ray grazes an edge, whose normal is either face's.)
            assert!(
                !inside || (img.cos[i] - want).abs() < 1e-4,
                "({u}, {v}): cos {} want {want}",
                img.cos[i]
            );
            assert!(!outside, "pixel ({u}, {v}) hit outside the front face");
        } else {
            assert_eq!(id, NO_HIT);
            assert!(!inside, "pixel ({u}, {v}) missed the front face");
        }
    }
    // The front face spans 0.04 / 0.48 · 540 = 45 pixels each way.
    assert!((hits - 45 * 45i32).abs() < 2 * 46, "{hits} pixels");
}

#[test]
fn an_stl_and_an_obj_of_one_cube_render_identically() {
    let d = temp("same");
    write_obj(&d.join("a.obj"), [-0.03, -0.02, -0.01], [0.03, 0.02, 0.01]);
    write_stl(&d.join("a.stl"), [-0.03, -0.02, -0.01], [0.03, 0.02, 0.01]);
    let lib = library(&d, &[("obj", "a.obj"), ("stl", "a.stl")]);
    let pose = Iso3::new(Vec3::new(0.01, -0.02, 0.4), Vec3::new(0.4, -0.7, 0.3));
    let render = |name: &str| {
        let s = lib.get(name).unwrap().shape.render_shape();
        RenderScene::from_shapes([(pose, s, 1)])
            .unwrap()
            .render(&Intrinsics::default(), &Iso3::identity(), 2.0)
            .unwrap()
    };
    let (a, b) = (render("obj"), render("stl"));
    assert!(a.id.iter().filter(|&&i| i == 1).count() > 1000);
    assert_eq!(a.depth, b.depth);
    assert_eq!(a.id, b.id);
    // And both match the analytic box (parry's cuboid) to 1e-5 where both hit.
    let c = RenderScene::from_shapes([(
        pose,
        rapier3d::parry::shape::SharedShape::cuboid(0.03, 0.02, 0.01),
        1,
    )])
    .unwrap()
    .render(&Intrinsics::default(), &Iso3::identity(), 2.0)
    .unwrap();
    let mut differ = 0;
    for i in 0..a.depth.len() {
        if a.id[i] == 1 && c.id[i] == 1 {
            assert!((a.depth[i] - c.depth[i]).abs() < 1e-5, "pixel {i}");
        } else if a.id[i] != c.id[i] {
            differ += 1; // only on the silhouette
        }
    }
    assert!(differ < 20, "{differ} silhouette pixels differ");
}

#[test]
fn truth_samples_of_a_mesh_object_lie_on_its_mesh() {
    let d = temp("truth");
    write_obj(&d.join("b.obj"), [-0.01, -0.02, -0.03], [0.01, 0.02, 0.03]);
    let lib = library(&d, &[("b", "b.obj")]);
    let shape = &lib.get("b").unwrap().shape;
    let pose = Iso3::new(Vec3::new(0.5, 0.0, 0.03), Vec3::new(0.0, 0.0, 0.3));
    let (pts, ns) = sample_object(shape, &pose, 0.002, &mut Rng::new(3));
    let area = 2.0 * (0.02 * 0.04 + 0.02 * 0.06 + 0.04 * 0.06);
    assert!(
        pts.len() as f32 >= area / 4e-6 * 0.99,
        "{} samples",
        pts.len()
    );
    for (p, n) in pts.iter().zip(&ns) {
        let l = pose.inverse_transform_point(p);
        let m = [l.x.abs() / 0.01, l.y.abs() / 0.02, l.z.abs() / 0.03];
        let on = m.iter().cloned().fold(0.0, f32::max);
        assert!((on - 1.0).abs() < 1e-4, "{l:?} is not on the box");
        let ln = pose.inverse_transform_vector(n);
        let k = (0..3).max_by(|&a, &b| m[a].total_cmp(&m[b])).unwrap();
        assert!((ln[k].abs() - 1.0).abs() < 1e-4, "normal {ln:?} at {l:?}");
        let q = shape.surface_query(&pose, &Pt3::from(p.coords + n * 0.005));
        assert!((q.distance - 0.005).abs() < 1e-5, "{q:?}");
    }
}

#[test]
fn a_mesh_object_falls_and_rests_on_the_table() {
    let d = temp("rest");
    // An L of two groups (convex pieces as given): 6 × 2 cm and 2 × 4 cm, 3 cm tall.
    let mut s = String::new();
    let mut n = 0;
    for (name, lo, hi) in [
        ("convex_0", [0.0, 0.0, 0.0], [0.06, 0.02, 0.03]),
        ("convex_1", [0.0, 0.02, 0.0], [0.02, 0.06, 0.03]),
    ] {
        let (v, t) = box_tris(lo, hi);
        s += &format!("o {name}\n");
        for p in &v {
            s += &format!("v {} {} {}\n", p[0] - 0.02, p[1] - 0.02, p[2] - 0.015);
        }
        for f in &t {
            s += &format!("f {} {} {}\n", f[0] + 1 + n, f[1] + 1 + n, f[2] + 1 + n);
        }
        n += 8;
    }
    std::fs::write(d.join("l.obj"), s).unwrap();
    library(&d, &[("ell", "l.obj")]);
    std::fs::write(
        d.join("scene.toml"),
        "seed = 4\nlibrary = \"lib.toml\"\n[table]\ncenter = [0.5, 0.0]\nsize = [0.6, 0.8]\n\
         [objects]\nnames = [\"ell\"]\n[arrangement]\nmode = \"single\"\ncenter = [0.5, 0.0]\n\
         size = [0.1, 0.1]\norientation = \"upright\"\nclearance = 0.04\n",
    )
    .unwrap();
    let (spec, lib) = load_scene(d.join("scene.toml").to_str().unwrap()).unwrap();
    assert_eq!(lib.get("ell").unwrap().shape.piece_count(), 2);
    let cell = Cell::build(
        spec,
        &lib,
        4,
        PhysicsParams::default(),
        SimRobotConfig::default(),
    )
    .unwrap();
    assert!(cell.report.fell_off.is_empty());
    let poses = cell.sim().object_poses();
    assert_eq!(poses.len(), 1);
    let (id, pose) = poses[0];
    assert!(cell.sim().touches_table(id));
    // Dropped from 4 cm, it lies flat: centre 1.5 cm above the top, z still up.
    let z = pose.translation.vector.z;
    assert!((z - 0.015).abs() < 0.002, "rests at z = {z}");
    assert!((pose.rotation * Vec3::z()).z > 0.999, "tilted: {pose:?}");
}
