//! Mesh files, URDF objects, V-HACD and its cache, mesh library entries and folders. Every
//! test writes its own small files into a fresh temporary folder.

use super::*;
use crate::math::{Iso3, Pt3};
use crate::object::library::{ObjectLibrary, Split};
use crate::object::mesh_object::PiecesFrom;
use crate::object::scene::SceneSpec;
use crate::object::vhacd::{Cached, VhacdSettings};
use std::path::PathBuf;

/// A fresh, empty folder for one test.
pub(crate) fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp-mesh-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// An axis-aligned box [lo, hi] as OBJ text (quads, outward), optionally as group `o name`.
pub(crate) fn box_obj(lo: [f32; 3], hi: [f32; 3], first: usize, name: Option<&str>) -> String {
    let mut s = name.map(|n| format!("o {n}\n")).unwrap_or_default();
    for i in 0..8 {
        let c = |k: usize| if i >> k & 1 == 0 { lo[k] } else { hi[k] };
        s += &format!("v {} {} {}\n", c(0), c(1), c(2));
    }
    for q in [
        [0, 2, 6, 4],
        [1, 5, 7, 3],
        [0, 4, 5, 1],
        [2, 3, 7, 6],
        [0, 1, 3, 2],
        [4, 6, 7, 5],
    ] {
        s += &format!(
            "f {} {} {} {}\n",
            q[0] + first + 1,
            q[1] + first + 1,
            q[2] + first + 1,
            q[3] + first + 1
        );
    }
    s
}

/// A cube of edge `e` centred on the origin as triangles (outward).
fn cube_triangles(e: f32) -> Vec<[[f32; 3]; 3]> {
    let f = parse_obj(box_obj([-e / 2.0; 3], [e / 2.0; 3], 0, None).as_bytes()).unwrap();
    let f = finish(f).unwrap();
    let v = |k: u32| f.mesh.vertices[k as usize];
    f.mesh.triangles.iter().map(|t| t.map(v)).collect()
}

pub(crate) fn binary_stl(tris: &[[[f32; 3]; 3]]) -> Vec<u8> {
    let mut b = vec![0u8; 80];
    b.extend_from_slice(&(tris.len() as u32).to_le_bytes());
    for t in tris {
        b.extend_from_slice(&[0u8; 12]);
        for p in t {
            for c in p {
                b.extend_from_slice(&c.to_le_bytes());
            }
        }
        b.extend_from_slice(&[0, 0]);
    }
    b
}

fn ascii_stl(tris: &[[[f32; 3]; 3]]) -> String {
    let mut s = String::from("solid cube\n");
    for t in tris {
        s += "  facet normal 0 0 0\n    outer loop\n";
        for p in t {
            s += &format!("      vertex {} {} {}\n", p[0], p[1], p[2]);
        }
        s += "    endloop\n  endfacet\n";
    }
    s + "endsolid cube\n"
}

/// An L-shaped (non-convex) single-group solid: two boxes welded along a face.
fn l_shape_obj() -> String {
    let v = [
        [0.0, 0.0, 0.0],
        [0.06, 0.0, 0.0],
        [0.06, 0.02, 0.0],
        [0.02, 0.02, 0.0],
        [0.02, 0.06, 0.0],
        [0.0, 0.06, 0.0],
    ];
    let mut s = String::new();
    for z in [0.0, 0.03] {
        for p in v {
            s += &format!("v {} {} {}\n", p[0], p[1], p[2] + z);
        }
    }
    // Bottom (z = 0, facing down) and top polygons, then the side quads.
    s += "f 1 6 5 4 3 2\nf 7 8 9 10 11 12\n";
    for i in 0..6 {
        let j = (i + 1) % 6;
        s += &format!("f {} {} {} {}\n", i + 1, j + 1, j + 7, i + 7);
    }
    s
}

fn lib_with(dir: &std::path::Path, body: &str) -> crate::error::Result<ObjectLibrary> {
    let p = dir.join("lib.toml");
    let cache = dir.join("cache");
    std::fs::write(&p, format!("[vhacd]\ncache_dir = {:?}\n{body}", cache)).unwrap();
    ObjectLibrary::load(&p)
}

#[test]
fn obj_cube_parses_to_a_closed_outward_mesh() {
    let f =
        finish(parse_obj(box_obj([0.0; 3], [0.1, 0.2, 0.3], 0, None).as_bytes()).unwrap()).unwrap();
    assert_eq!(f.mesh.vertices.len(), 8);
    assert_eq!(f.mesh.triangles.len(), 12);
    assert_eq!(f.groups.len(), 1);
    assert!(
        (f.mesh.volume() - 0.006).abs() < 1e-8,
        "{}",
        f.mesh.volume()
    );
    // Inside out (every face reversed): turned outward, same volume.
    let rev: String = box_obj([0.0; 3], [0.1, 0.2, 0.3], 0, None)
        .lines()
        .map(|l| match l.strip_prefix("f ") {
            Some(r) => format!("f {}\n", r.split(' ').rev().collect::<Vec<_>>().join(" ")),
            None => format!("{l}\n"),
        })
        .collect();
    let r = finish(parse_obj(rev.as_bytes()).unwrap()).unwrap();
    assert!((r.mesh.volume() - 0.006).abs() < 1e-8);
}

#[test]
fn stl_binary_and_ascii_weld_to_the_obj_cube() {
    let tris = cube_triangles(0.05);
    let b = finish(parse_stl(&binary_stl(&tris)).unwrap()).unwrap();
    let a = finish(parse_stl(ascii_stl(&tris).as_bytes()).unwrap()).unwrap();
    assert_eq!(b.mesh.vertices.len(), 8);
    assert_eq!(b.mesh.triangles.len(), 12);
    assert_eq!(a.mesh, b.mesh);
    assert!((b.mesh.volume() - 0.05f32.powi(3)).abs() < 1e-9);
}

#[test]
fn obj_groups_are_kept_in_order() {
    let text = box_obj([0.0; 3], [0.02; 3], 0, Some("convex_0"))
        + &box_obj([0.02, 0.0, 0.0], [0.05, 0.02, 0.02], 8, Some("convex_1"));
    let f = finish(parse_obj(text.as_bytes()).unwrap()).unwrap();
    assert_eq!(f.groups.len(), 2);
    assert_eq!(f.groups[0].name, "convex_0");
    assert_eq!(f.groups[1].triangles, 12..24);
    assert_eq!(f.group_points(1).len(), 8);
}

#[test]
fn bad_mesh_files_are_errors_naming_file_and_line() {
    let d = temp("bad");
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        (
            "nan.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 nan 0\n".to_vec(),
            "line 3",
        ),
        ("inf.obj", b"v 0 0 inf\n".to_vec(), "line 1"),
        ("short.obj", b"v 0 0\n".to_vec(), "line 1"),
        ("text.obj", b"v 0 zero 0\n".to_vec(), "not a number"),
        (
            "face.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 4\n".to_vec(),
            "line 4",
        ),
        (
            "zero.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n".to_vec(),
            "line 4",
        ),
        (
            "flat.obj",
            b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\nf 1 3 2\n".to_vec(),
            "no volume",
        ),
        ("empty.obj", Vec::new(), "no triangles"),
        ("latin1.obj", vec![b'v', b' ', 0xff, b'\n'], "UTF-8"),
        (
            "count.stl",
            {
                let mut b = binary_stl(&cube_triangles(0.05));
                b.truncate(b.len() - 7);
                b
            },
            "header says 12",
        ),
        (
            "nan.stl",
            {
                let mut t = cube_triangles(0.05);
                t[3][1][2] = f32::NAN;
                binary_stl(&t)
            },
            "triangle 3",
        ),
        (
            "odd.stl",
            b"solid x\nvertex 0 0 0\nvertex 1 0 0\nendsolid\n".to_vec(),
            "whole number",
        ),
        ("junk.stl", b"hello".to_vec(), "neither"),
        ("mesh.ply", b"ply\n".to_vec(), "unknown mesh format"),
    ];
    for (name, bytes, want) in cases {
        let p = d.join(name);
        std::fs::write(&p, bytes).unwrap();
        let e = read_mesh(&p).expect_err(name).to_string();
        assert!(e.contains(name) && e.contains(want), "{name}: {e}");
    }
    let e = read_mesh(&d.join("missing.obj")).unwrap_err().to_string();
    assert!(e.contains("missing.obj"), "{e}");
}

#[test]
fn corrupted_mesh_files_never_panic() {
    let obj = box_obj([0.0; 3], [0.02; 3], 0, Some("a"));
    let stl = binary_stl(&cube_triangles(0.05));
    for m in crate::rng::mutate::mutants(obj.as_bytes(), &[], 7, 300) {
        let _ = parse_obj(&m).and_then(finish);
    }
    for m in crate::rng::mutate::mutants(&stl, &[(80, 4)], 8, 300) {
        let _ = parse_stl(&m).and_then(finish);
    }
}

#[test]
fn a_two_group_obj_yields_two_convex_pieces_and_its_surface() {
    let d = temp("groups");
    let text = box_obj([0.0; 3], [0.02, 0.02, 0.04], 0, Some("convex_0"))
        + &box_obj([0.02, 0.0, 0.0], [0.05, 0.02, 0.02], 8, Some("convex_1"));
    std::fs::write(d.join("two.obj"), text).unwrap();
    let lib = lib_with(
        &d,
        "[[object]]\nname = \"two\"\nsplit = \"data\"\nmass = 0.1\n\
         shape = { type = \"mesh\", file = \"two.obj\" }\n",
    )
    .unwrap();
    let o = lib.get("two").unwrap();
    assert_eq!(o.pieces_from, Some(PiecesFrom::Groups));
    assert_eq!(o.shape.piece_count(), 2);
    assert!(o.shape.is_mesh());
    assert!((o.shape.collider_volume() - (0.02 * 0.02 * 0.04 + 0.03 * 0.02 * 0.02)).abs() < 1e-9);
    assert_eq!(o.mass, 0.1);
    assert_eq!(o.friction(), 0.5);
    // The narrowest part is the 2 cm bar.
    assert!((o.shape.narrowest_part_width() - 0.02).abs() < 1e-4);
    // Surface queries come from the mesh.
    let q = o.shape.local_surface_query(&Pt3::new(0.01, 0.01, 0.03));
    assert!((q.distance + 0.01).abs() < 1e-6, "{q:?}");
    let q = o.shape.local_surface_query(&Pt3::new(0.01, 0.01, 0.05));
    assert!(
        (q.distance - 0.01).abs() < 1e-6 && (q.normal.z - 1.0).abs() < 1e-6,
        "{q:?}"
    );
    assert!(o
        .shape
        .contains(&Iso3::identity(), &Pt3::new(0.04, 0.01, 0.01)));
    assert!(!o
        .shape
        .contains(&Iso3::identity(), &Pt3::new(0.04, 0.01, 0.03)));
}

#[test]
fn a_convex_single_mesh_is_its_own_hull() {
    let d = temp("hull");
    std::fs::write(d.join("c.stl"), binary_stl(&cube_triangles(0.04))).unwrap();
    let lib = lib_with(
        &d,
        "[[object]]\nname = \"c\"\nsplit = \"test\"\ndensity = 1000\n\
         shape = { type = \"mesh\", file = \"c.stl\", scale = 0.5 }\n",
    )
    .unwrap();
    let o = lib.get("c").unwrap();
    assert_eq!(o.pieces_from, Some(PiecesFrom::Hull));
    assert!((o.shape.volume() - 0.02f32.powi(3)).abs() < 1e-10);
    assert!((o.mass - 1000.0 * 0.02f32.powi(3)).abs() < 1e-7);
    assert!((o.shape.clampable_width() - 0.02).abs() < 1e-5);
    assert!(!d.join("cache").exists(), "no V-HACD for a convex mesh");
}

#[test]
fn vhacd_cache_hit_gives_identical_pieces_and_corrupt_files_are_recomputed() {
    let d = temp("vhacd");
    let f = finish(parse_obj(l_shape_obj().as_bytes()).unwrap()).unwrap();
    assert!((f.mesh.volume() - (0.06 * 0.02 + 0.02 * 0.04) * 0.03).abs() < 1e-8);
    let s = VhacdSettings {
        resolution: 32,
        cache_dir: Some(d.join("cache")),
        ..Default::default()
    };
    let (h1, c1) = s.decompose(&f.mesh).unwrap();
    assert_eq!(c1, Cached::Computed);
    assert!(
        h1.len() >= 2,
        "an L needs at least two convex parts, got {}",
        h1.len()
    );
    let file = d.join("cache").join(format!("{}.hulls", s.key(&f.mesh)));
    assert!(crate::object::vhacd::cache_file_ok(&file));
    let (h2, c2) = s.decompose(&f.mesh).unwrap();
    assert_eq!(c2, Cached::Hit);
    assert_eq!(h1, h2);
    // Other parameters: another key.
    let s2 = VhacdSettings {
        concavity: 0.05,
        ..s.clone()
    };
    assert_ne!(s.key(&f.mesh), s2.key(&f.mesh));
    // A corrupt cache file (a flipped byte, a truncation) is recomputed and rewritten.
    for cut in [true, false] {
        let mut b = std::fs::read(&file).unwrap();
        if cut {
            b.truncate(b.len() / 2);
        } else {
            b[20] ^= 0x40;
        }
        std::fs::write(&file, b).unwrap();
        let (h3, c3) = s.decompose(&f.mesh).unwrap();
        assert_eq!(c3, Cached::Replaced);
        assert_eq!(h3, h1);
        assert!(crate::object::vhacd::cache_file_ok(&file));
    }
    // Through the library: the second load reads the cache.
    std::fs::write(d.join("l.obj"), l_shape_obj()).unwrap();
    let body = "[[object]]\nname = \"l\"\nsplit = \"data\"\nmass = 0.05\n\
                shape = { type = \"mesh\", file = \"l.obj\" }\n";
    let a = lib_with(&d, body).unwrap();
    let b = lib_with(&d, body).unwrap();
    let (a, b) = (a.get("l").unwrap(), b.get("l").unwrap());
    assert_eq!(a.pieces_from, Some(PiecesFrom::Vhacd(Cached::Computed)));
    assert_eq!(b.pieces_from, Some(PiecesFrom::Vhacd(Cached::Hit)));
    assert_eq!(a.shape.piece_count(), b.shape.piece_count());
    assert_eq!(a.shape.collider_volume(), b.shape.collider_volume());
}

/// Writes a VGN-style URDF object `name` with a visual and a two-group collision mesh.
pub(crate) fn write_urdf_object(dir: &std::path::Path, name: &str, mass: f32, scale: &str) {
    let vis = box_obj([-0.01, -0.02, -0.03], [0.01, 0.02, 0.03], 0, None);
    let col = box_obj(
        [-0.01, -0.02, -0.03],
        [0.01, 0.0, 0.03],
        0,
        Some("convex_0"),
    ) + &box_obj([-0.01, 0.0, -0.03], [0.01, 0.02, 0.03], 8, Some("convex_1"));
    std::fs::write(dir.join(format!("{name}_visual.obj")), vis).unwrap();
    std::fs::write(dir.join(format!("{name}_collision.obj")), col).unwrap();
    let urdf = format!(
        r#"<?xml version="1.0"?>
<robot name="{name}">
  <link name="base_link">
    <contact><lateral_friction value="0.8"/><rolling_friction value="0.0"/></contact>
    <inertial><mass value="{mass}"/><inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial>
    <visual><geometry><mesh filename="{name}_visual.obj" {scale}/></geometry></visual>
    <collision><geometry><mesh filename="{name}_collision.obj" {scale}/></geometry></collision>
  </link>
</robot>
"#
    );
    std::fs::write(dir.join(format!("{name}.urdf")), urdf).unwrap();
}

#[test]
fn urdf_objects_give_meshes_mass_friction_and_scale() {
    let d = temp("urdf");
    write_urdf_object(&d, "block", 0.2, "scale=\"2 2 2\"");
    let lib = lib_with(
        &d,
        "[[object]]\nname = \"b\"\nsplit = \"data\"\nshape = { type = \"urdf\", file = \"block.urdf\", scale = 0.5 }\n\
         [[object]]\nname = \"b2\"\nsplit = \"data\"\nmass = 0.3\nfriction = 0.4\nshape = { type = \"urdf\", file = \"block.urdf\" }\n",
    )
    .unwrap();
    let b = lib.get("b").unwrap();
    assert_eq!((b.mass, b.friction()), (0.2, 0.8));
    assert_eq!(b.pieces_from, Some(PiecesFrom::Groups));
    assert!(
        (b.shape.volume() - 0.02 * 0.04 * 0.06).abs() < 1e-9,
        "{}",
        b.shape.volume()
    );
    let b2 = lib.get("b2").unwrap();
    assert_eq!((b2.mass, b2.friction()), (0.3, 0.4));
    assert!((b2.shape.volume() - 8.0 * 0.02 * 0.04 * 0.06).abs() < 1e-8);
}

#[test]
fn bad_urdf_objects_are_errors_naming_the_file() {
    let d = temp("badurdf");
    let cases = [
        ("nomesh.urdf", "<robot name=\"x\"><link name=\"l\"><visual><geometry><box size=\"1 1 1\"/></geometry></visual></link></robot>", "no <visual> or <collision> <mesh>"),
        ("nolink.urdf", "<robot name=\"x\"></robot>", "no <link>"),
        ("broken.urdf", "<robot name=\"x\"><link name=\"l\">", "not a valid URDF"),
        ("missing.urdf", "<robot name=\"x\"><link name=\"l\"><visual><geometry><mesh filename=\"gone.obj\"/></geometry></visual></link></robot>", "gone.obj"),
        ("scale.urdf", "<robot name=\"x\"><link name=\"l\"><visual><geometry><mesh filename=\"a.obj\" scale=\"1 0 1\"/></geometry></visual></link></robot>", "scale"),
        ("mu.urdf", "<robot name=\"x\"><link name=\"l\"><contact><lateral_friction value=\"x\"/></contact><visual><geometry><mesh filename=\"a.obj\"/></geometry></visual></link></robot>", "lateral_friction"),
    ];
    for (name, text, want) in cases {
        std::fs::write(d.join(name), text).unwrap();
        let body = format!(
            "[[object]]\nname = \"o\"\nsplit = \"data\"\nmass = 0.1\nshape = {{ type = \"urdf\", file = \"{name}\" }}\n"
        );
        let e = lib_with(&d, &body).expect_err(name).to_string();
        assert!(e.contains(want) && e.contains("object 'o'"), "{name}: {e}");
    }
}

#[test]
fn a_folder_library_holds_names_out_and_scenes_name_it() {
    let d = temp("folder");
    let objs = d.join("objs");
    std::fs::create_dir_all(&objs).unwrap();
    for (i, n) in ["apple", "boot", "cup", "drill"].iter().enumerate() {
        write_urdf_object(&objs, n, 0.1 + 0.1 * i as f32, "");
    }
    // A bare folder: every object, data split.
    let scene = |lib: &str, extra: &str| {
        format!(
            "seed = 1\nlibrary = \"{lib}\"\n{extra}\n[table]\ncenter = [0.5, 0.0]\nsize = [0.8, 0.8]\n\
             [objects]\ndraw = 2\n[arrangement]\nmode = \"pile\"\ncenter = [0.5, 0.0]\nsize = [0.2, 0.2]\n"
        )
    };
    std::fs::write(d.join("s.toml"), scene("objs", "scale = [0.8, 1.0]")).unwrap();
    let spec = SceneSpec::load(d.join("s.toml")).unwrap();
    assert_eq!(spec.library, d.join("objs"));
    let (spec, lib) = SceneSpec::load_with_library(d.join("s.toml")).unwrap();
    assert_eq!(lib.len(), 4);
    assert!(lib.objects().iter().all(|o| o.split() == Split::Data));
    assert_eq!(lib.get("cup").unwrap().friction(), 0.8);
    // Scales drawn per object within the range, the same for the same seed.
    let a = crate::object::arrange(&spec, &lib, 5).unwrap();
    let b = crate::object::arrange(&spec, &lib, 5).unwrap();
    for (x, y) in a.iter().zip(&b) {
        assert!((0.8..=1.0).contains(&x.object.scale), "{}", x.object.scale);
        assert_eq!(x.object.scale, y.object.scale);
        assert_eq!(x.pose, y.pose);
        let base = lib.get(x.name()).unwrap();
        let s3 = x.object.scale.powi(3);
        assert!((x.object.shape.volume() - base.shape.volume() * s3).abs() < 1e-9);
        assert!((x.object.mass - base.mass * s3).abs() < 1e-6);
    }
    // A library file with a [[folder]]: held out by list and by name hash.
    std::fs::write(
        d.join("lib.toml"),
        "[[folder]]\npath = \"objs\"\ntest = [\"boot\"]\n\
         [[folder]]\npath = \"objs2\"\ntest_fraction = 0.5\n",
    )
    .unwrap();
    let objs2 = d.join("objs2");
    std::fs::create_dir_all(&objs2).unwrap();
    let names: Vec<String> = (0..12).map(|i| format!("o{i}")).collect();
    for n in &names {
        write_urdf_object(&objs2, n, 0.1, "");
    }
    let lib = ObjectLibrary::load(d.join("lib.toml")).unwrap();
    assert_eq!(lib.get("boot").unwrap().split(), Split::Test);
    assert_eq!(lib.get("cup").unwrap().split(), Split::Data);
    for n in &names {
        let want = if crate::object::folder::name_fraction(n) < 0.5 {
            Split::Test
        } else {
            Split::Data
        };
        assert_eq!(lib.get(n).unwrap().split(), want, "{n}");
    }
    let held = names
        .iter()
        .filter(|n| lib.get(n).unwrap().split() == Split::Test)
        .count();
    assert!((2..=10).contains(&held), "{held} of 12 held out");
    // A held-out name that is not in the folder, and a folder without URDFs, are errors.
    std::fs::write(
        d.join("bad.toml"),
        "[[folder]]\npath = \"objs\"\ntest = [\"nope\"]\n",
    )
    .unwrap();
    let e = ObjectLibrary::load(d.join("bad.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml") && e.contains("'nope'"), "{e}");
    std::fs::create_dir_all(d.join("none")).unwrap();
    let e = ObjectLibrary::load(d.join("none")).unwrap_err().to_string();
    assert!(e.contains("no .urdf files"), "{e}");
    // A scale that makes an object larger than the table.
    std::fs::write(d.join("s3.toml"), scene("objs", "scale = [30.0, 40.0]")).unwrap();
    let (spec, lib) = SceneSpec::load_with_library(d.join("s3.toml")).unwrap();
    let e = crate::object::arrange(&spec, &lib, 1)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("s3.toml") && e.contains("larger than the 0.800 m table"),
        "{e}"
    );
    // A bad scale range.
    std::fs::write(d.join("s2.toml"), scene("objs", "scale = [1.0, 0.5]")).unwrap();
    let e = SceneSpec::load(d.join("s2.toml")).unwrap_err().to_string();
    assert!(e.contains("s2.toml") && e.contains("scale"), "{e}");
}

#[test]
fn scaled_primitive_shapes_scale_every_measure() {
    let s = crate::object::ObjectShape::new(&crate::object::ShapeSpec::Cylinder {
        radius: 0.02,
        height: 0.1,
    })
    .unwrap();
    let t = s.scaled(1.5).unwrap();
    assert!((t.volume() - s.volume() * 3.375).abs() < 1e-9);
    assert!((t.clampable_width() - 0.06).abs() < 1e-6);
    let (lo, hi) = t.aabb(&Iso3::identity());
    assert!((hi.z - lo.z - 0.15).abs() < 1e-5);
    let q = t.local_surface_query(&Pt3::new(0.0, 0.0, 0.1));
    assert!((q.distance - 0.025).abs() < 1e-5, "{q:?}");
}
