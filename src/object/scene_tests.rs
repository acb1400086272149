//! Tests of the object library, scene files and arrangement.

use super::arrange::*;
use super::library::*;
use super::scene::*;
use super::spec::*;
use crate::math::*;
use crate::rng::Rng;
use nalgebra::Vector2;
use rapier3d::parry::query::intersection_test;
use std::f32::consts::TAU;
use std::path::{Path, PathBuf};

fn scenes_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes")
}

fn library() -> &'static ObjectLibrary {
    static LIB: std::sync::OnceLock<ObjectLibrary> = std::sync::OnceLock::new();
    LIB.get_or_init(|| ObjectLibrary::load(scenes_dir().join("objects.toml")).unwrap())
}

fn scene(name: &str) -> SceneSpec {
    let spec = SceneSpec::from_toml_str(
        &std::fs::read_to_string(scenes_dir().join(name)).unwrap(),
        scenes_dir().join(name),
    )
    .unwrap();
    spec.check_names(library()).unwrap();
    spec
}

fn temp_file(name: &str, text: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("ssgrasp_scene_test_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn library_matches_the_paper() {
    let lib = library();
    assert_eq!(lib.len(), 18);
    for split in [Split::Data, Split::Test] {
        let objs = lib.with_split(split);
        assert_eq!(objs.len(), 9, "{split}");
        for cat in [Category::Fruit, Category::Box, Category::Column] {
            assert_eq!(
                objs.iter().filter(|o| o.category() == cat).count(),
                3,
                "{split} {cat}"
            );
        }
    }
    for o in lib.objects() {
        let w = o.shape.clampable_width();
        assert!(
            (MIN_CLAMP_WIDTH..=MAX_CLAMP_WIDTH).contains(&w),
            "{}: clampable width {w}",
            o.name()
        );
        assert!(
            o.mass > 0.005 && o.mass < 0.5,
            "{}: mass {}",
            o.name(),
            o.mass
        );
        assert!(o.collider_density().is_finite() && o.collider_density() > 0.0);
        let v = o.shape.volume();
        assert!(
            v > 0.0 && v <= o.shape.collider_volume() * 1.001,
            "{}: volume {v}",
            o.name()
        );
    }
    let fruit_balls = lib
        .objects()
        .iter()
        .filter(|o| {
            o.category() == Category::Fruit && matches!(o.spec.shape, ShapeSpec::Ball { .. })
        })
        .count();
    assert!(fruit_balls < 6);
    assert!(lib.objects().iter().any(|o| o.shape.is_compound()));
}

#[test]
fn rest_orientations_are_stable() {
    // Resting upright, the centre of mass lies over the support polygon (the mesh points
    // within 0.5 mm of the lowest one).
    for o in library().objects() {
        let com = o.shape.shared_shape().mass_properties(1.0).local_com;
        let com = o.rest * Vec3::new(com.x, com.y, com.z);
        let pts: Vec<Vec3> = o
            .shape
            .mesh()
            .vertices
            .iter()
            .map(|v| o.rest * Vec3::from(*v))
            .collect();
        let low = pts.iter().map(|p| p.z).fold(f32::INFINITY, f32::min);
        let contact: Vec<&Vec3> = pts.iter().filter(|p| p.z < low + 5e-4).collect();
        for k in 0..64 {
            let a = TAU * k as f32 / 64.0;
            let d = Vector2::new(a.cos(), a.sin());
            let reach = contact
                .iter()
                .map(|p| d.dot(&p.xy()))
                .fold(f32::NEG_INFINITY, f32::max);
            assert!(
                reach >= d.dot(&com.xy()) - 1e-3,
                "{}: centre of mass outside the support",
                o.name()
            );
        }
        if o.name() == "carambola" {
            // On two ridges, not balanced on one.
            let span = |f: fn(&Vec3) -> f32| {
                let v: Vec<f32> = contact.iter().map(|p| f(p)).collect();
                v.iter().cloned().fold(f32::NEG_INFINITY, f32::max)
                    - v.iter().cloned().fold(f32::INFINITY, f32::min)
            };
            assert!(
                span(|p| p.x) > 0.02, // across the axis (y); along it the taper curves
                "carambola rests on one ridge"
            );
        }
    }
}

#[test]
fn meshes_enclose_the_collision_shapes() {
    // The surface mesh's volume matches a Monte Carlo estimate of the union of the pieces.
    let lib = library();
    let mut rng = Rng::new(5);
    for o in lib.objects() {
        let (lo, hi) = o.shape.aabb(&Iso3::identity());
        let n = 20_000;
        let inside = (0..n)
            .filter(|_| {
                let p = Pt3::new(
                    rng.range(lo.x, hi.x),
                    rng.range(lo.y, hi.y),
                    rng.range(lo.z, hi.z),
                );
                o.shape.contains(&Iso3::identity(), &p)
            })
            .count();
        let mc = inside as f32 / n as f32 * (hi - lo).product();
        let v = o.shape.volume();
        assert!(
            (v - mc).abs() / mc < 0.03,
            "{}: mesh volume {v}, Monte Carlo {mc}",
            o.name()
        );
    }
}

#[test]
fn every_scene_loads_and_arranges_deterministically() {
    for name in [
        "single.toml",
        "pile.toml",
        "packed.toml",
        "vgn_pile.toml",
        "vgn_packed.toml",
    ] {
        let (spec, lib) = (scene(name), library());
        let a = arrange(&spec, lib, spec.seed).unwrap();
        let b = arrange(&spec, lib, spec.seed).unwrap();
        let c = arrange(&spec, lib, spec.seed + 1).unwrap();
        assert!(!a.is_empty());
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(x.id, y.id);
            assert_eq!(x.name(), y.name());
            assert_eq!(x.pose, y.pose, "{name}: same seed, different pose");
        }
        let same = a.len() == c.len()
            && a.iter()
                .zip(&c)
                .all(|(x, y)| x.name() == y.name() && x.pose == y.pose);
        assert!(!same, "{name}: a different seed gave the same arrangement");
        let mut ids: Vec<u32> = a.iter().map(|p| p.id).collect();
        ids.dedup();
        assert_eq!(ids.len(), a.len());
        for p in &a {
            assert!(
                spec.table.on_table(&p.pose),
                "{name}: {} starts off the table",
                p.name()
            );
            let (lo, _) = p.object.shape.aabb(&p.pose);
            assert!(
                lo.z >= spec.table.top_z - 1e-5,
                "{name}: {} starts below the table top",
                p.name()
            );
        }
        // VGN's modes are drawn one by one into the world (dropped in turn, or a try that
        // overlaps is dropped there), so only the others place disjoint objects here.
        if !name.starts_with("vgn_") {
            assert_no_overlap(&a, name);
        }
    }
}

fn assert_no_overlap(objs: &[PlacedObject], what: &str) {
    for (i, a) in objs.iter().enumerate() {
        for b in &objs[i + 1..] {
            let hit = intersection_test(
                &a.pose.into(),
                &*a.object.shape.shared_shape(),
                &b.pose.into(),
                &*b.object.shape.shared_shape(),
            )
            .unwrap();
            assert!(
                !hit.intersecting,
                "{what}: {} and {} overlap",
                a.name(),
                b.name()
            );
        }
    }
}

#[test]
fn packed_footprints_are_disjoint_and_upright() {
    let (spec, lib) = (scene("packed.toml"), library());
    let Arrangement::Packed {
        gap, center, size, ..
    } = spec.arrangement.clone()
    else {
        panic!("packed.toml is not packed")
    };
    for seed in 0..20 {
        let objs = arrange(&spec, lib, seed).unwrap();
        let circles: Vec<(Vector2<f32>, f32)> = objs
            .iter()
            .map(|p| {
                let rot = p.pose.rotation;
                let (c, r) = footprint(&p.object, &rot);
                (
                    Vector2::new(p.pose.translation.x, p.pose.translation.y) + c,
                    r,
                )
            })
            .collect();
        for (i, (c, r)) in circles.iter().enumerate() {
            for k in 0..2 {
                assert!(
                    (c[k] - center[k]).abs() + r <= size[k] * 0.5 + 1e-4,
                    "seed {seed}: outside the region"
                );
            }
            for (d, s) in &circles[i + 1..] {
                assert!(
                    (c - d).norm() >= r + s + gap - 1e-4,
                    "seed {seed}: footprints overlap"
                );
            }
        }
        for p in &objs {
            let up = p.pose.rotation * (p.object.rest.inverse() * Vec3::z());
            assert!(up.z > 0.9999, "seed {seed}: {} is not upright", p.name());
        }
        assert_no_overlap(&objs, "packed");
    }
}

#[test]
fn packing_too_many_is_a_clear_error() {
    let lib_path = scenes_dir().join("objects.toml");
    let text = format!(
        "seed = 1\nlibrary = {:?}\n[table]\ncenter = [0.5, 0.0]\nsize = [0.6, 0.8]\n\
         [objects]\nnames = [\"napkin_pack\", \"napkin_pack\", \"napkin_pack\", \"napkin_pack\", \"napkin_pack\"]\n\
         [arrangement]\nmode = \"packed\"\ncenter = [0.5, 0.0]\nsize = [0.15, 0.15]\nmax_tries = 50\n",
        lib_path.to_str().unwrap()
    );
    let p = temp_file("crowded.toml", &text);
    let spec = SceneSpec::from_toml_str(&text, &p).unwrap();
    let e = arrange(&spec, library(), 1).unwrap_err().to_string();
    assert!(
        e.contains("crowded.toml") && e.contains("napkin_pack") && e.contains("could not place"),
        "{e}"
    );
}

#[test]
fn errors_name_file_and_key() {
    let lib_path = scenes_dir().join("objects.toml");
    let good = std::fs::read_to_string(&lib_path).unwrap();
    // Unknown key in the library.
    let bad = good.replacen("friction = ", "colour = \"red\"\nfriction = ", 1);
    let p = temp_file("objects_bad_key.toml", &bad);
    let e = ObjectLibrary::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("objects_bad_key.toml") && e.contains("colour"),
        "{e}"
    );
    // Unknown key inside a shape table.
    let bad = good.replacen(
        "type = \"star_prism\"",
        "type = \"star_prism\"\nsharpness = 2",
        1,
    );
    let p = temp_file("objects_bad_shape.toml", &bad);
    let e = ObjectLibrary::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("objects_bad_shape.toml") && e.contains("sharpness"),
        "{e}"
    );
    // Malformed TOML.
    let p = temp_file(
        "objects_malformed.toml",
        "[[object]]\nname = \"kiwi\ncategory = ",
    );
    let e = ObjectLibrary::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("objects_malformed.toml") && e.contains("line"),
        "{e}"
    );

    let lib = lib_path.to_str().unwrap();
    let scene = |objects: &str, extra: &str| {
        format!(
            "seed = 3\nlibrary = {lib:?}\n{extra}[table]\ncenter = [0.5, 0.0]\nsize = [0.6, 0.8]\n\
             [objects]\n{objects}\n[arrangement]\nmode = \"pile\"\ncenter = [0.5, 0.0]\nsize = [0.1, 0.1]\n"
        )
    };
    // The base scene is fine.
    let p = temp_file("scene_ok.toml", &scene("names = [\"kiwi\", \"pear\"]", ""));
    SceneSpec::load(&p).unwrap();
    // Unknown object.
    let p = temp_file(
        "scene_unknown_object.toml",
        &scene("names = [\"kiwi\", \"durian\"]", ""),
    );
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_unknown_object.toml") && e.contains("durian"),
        "{e}"
    );
    // Unknown key.
    let p = temp_file(
        "scene_unknown_key.toml",
        &scene("names = [\"kiwi\"]", "gravity = 9.8\n"),
    );
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_unknown_key.toml") && e.contains("gravity"),
        "{e}"
    );
    let p = temp_file(
        "scene_unknown_table_key.toml",
        &scene("names = [\"kiwi\"]", "").replace("[table]\n", "[table]\nheight = 0.7\n"),
    );
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_unknown_table_key.toml") && e.contains("height"),
        "{e}"
    );
    let p = temp_file(
        "scene_unknown_mode_key.toml",
        &scene("names = [\"kiwi\"]", "")
            .replace("mode = \"pile\"\n", "mode = \"pile\"\nwobble = 1\n"),
    );
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_unknown_mode_key.toml") && e.contains("wobble"),
        "{e}"
    );
    // Malformed TOML.
    let p = temp_file("scene_malformed.toml", "seed = [1,\n");
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(e.contains("scene_malformed.toml"), "{e}");
    // Bad value: a field name in the message.
    let p = temp_file(
        "scene_bad_region.toml",
        &scene("names = [\"kiwi\"]", "").replace("size = [0.1, 0.1]", "size = [2.0, 0.1]"),
    );
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_bad_region.toml") && e.contains("arrangement.size"),
        "{e}"
    );
    // Too many to draw.
    let p = temp_file("scene_draw.toml", &scene("draw = 10\nsplit = \"test\"", ""));
    let e = SceneSpec::load(&p).unwrap_err().to_string();
    assert!(
        e.contains("scene_draw.toml") && e.contains("objects.draw"),
        "{e}"
    );
}

#[test]
fn table_extent() {
    let t = TableSpec {
        top_z: 0.0,
        center: [0.5, 0.0],
        size: [0.6, 0.8],
        thickness: 0.05,
        friction: 0.5,
    };
    assert!(t.on_table(&Iso3::translation(0.5, 0.1, 0.02)));
    assert!(!t.on_table(&Iso3::translation(0.85, 0.0, 0.02)));
    assert!(!t.on_table(&Iso3::translation(0.5, 0.0, -0.3)));
    assert!((t.pose().translation.z + 0.025).abs() < 1e-7);
}

#[test]
fn vgn_scenes_draw_with_replacement_and_check_their_box() {
    let lib = library();
    let pile = scene("vgn_pile.toml");
    let a = arrange(&pile, lib, 3).unwrap();
    assert_eq!(a.len(), 5);
    for p in &a {
        let t = p.pose.translation.vector;
        assert!((t.x - 0.5).abs() <= 0.05 && t.y.abs() <= 0.05, "{t:?}");
        assert!((t.z - 0.2).abs() < 1e-6, "dropped from 0.2 m: {t:?}");
        assert!(p.object.scale >= 0.8 && p.object.scale <= 1.0);
    }
    // Packed: one candidate per try (12), each upright and 2 mm above the table.
    let packed = scene("vgn_packed.toml");
    let c = arrange(&packed, lib, 3).unwrap();
    assert_eq!(c.len(), 12);
    for p in &c {
        let (lo, _) = p.object.shape.aabb(&p.pose);
        assert!(
            (lo.z - 0.002).abs() < 1e-4,
            "{}: lowest point {}",
            p.name(),
            lo.z
        );
    }
    // With replacement: 12 draws from the 9 test objects repeat some.
    let mut names: Vec<&str> = c.iter().map(|p| p.name()).collect();
    names.sort();
    names.dedup();
    assert!(names.len() < 12);
    let bad = |from: &str, to: &str| {
        let text = std::fs::read_to_string(scenes_dir().join("vgn_pile.toml"))
            .unwrap()
            .replace(from, to);
        SceneSpec::from_toml_str(&text, "bad.toml")
            .unwrap_err()
            .to_string()
    };
    let e = bad("box_size = [0.26, 0.26]", "box_size = [0.05, 0.26]");
    assert!(e.contains("bad.toml") && e.contains("box_size"), "{e}");
    let e = bad("box_size = [0.26, 0.26]", "box_size = [0.26, 0.9]");
    assert!(e.contains("beyond") && e.contains("table"), "{e}");
    let e = bad("drop_settle_s = 1.0", "drop_settle_s = -1.0");
    assert!(e.contains("drop_settle_s"), "{e}");
}
