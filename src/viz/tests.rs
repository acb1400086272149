use super::*;
use crate::camera::Intrinsics;
use crate::math::frame_from_xy;

fn tmp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ssgrasp_viz_{}_{name}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// An axis-aligned box mesh with 4 vertices per face, so vertex normals are flat.
fn box_mesh(half: [f32; 3]) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut v, mut t) = (Vec::new(), Vec::new());
    for axis in 0..3 {
        for sign in [-1.0f32, 1.0] {
            let (u, w) = ((axis + 1) % 3, (axis + 2) % 3);
            let base = v.len() as u32;
            for (a, b) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let mut p = [0.0; 3];
                p[axis] = sign * half[axis];
                p[u] = a * half[u];
                p[w] = b * half[w];
                v.push(p);
            }
            if sign > 0.0 {
                t.extend([[base, base + 1, base + 2], [base, base + 2, base + 3]]);
            } else {
                t.extend([[base, base + 2, base + 1], [base, base + 3, base + 2]]);
            }
        }
    }
    (v, t)
}

/// A closed cylinder along z centred at the origin (smooth sides, flat caps).
fn cylinder_mesh(r: f32, h: f32, n: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut v, mut t) = (Vec::new(), Vec::new());
    let ring = |z: f32, v: &mut Vec<[f32; 3]>| {
        for i in 0..n {
            let a = i as f32 / n as f32 * std::f32::consts::TAU;
            v.push([r * a.cos(), r * a.sin(), z]);
        }
    };
    ring(-h / 2.0, &mut v);
    ring(h / 2.0, &mut v);
    for i in 0..n {
        let j = (i + 1) % n;
        t.extend([[i, j, n + j], [i, n + j, n + i]]);
    }
    for (z, flip) in [(-h / 2.0, true), (h / 2.0, false)] {
        let c = v.len() as u32;
        v.push([0.0, 0.0, z]);
        ring(z, &mut v);
        for i in 0..n {
            let (a, b) = (c + 1 + i, c + 1 + (i + 1) % n);
            t.push(if flip { [c, b, a] } else { [c, a, b] });
        }
    }
    (v, t)
}

/// A UV sphere centred at the origin.
fn sphere_mesh(r: f32, rings: u32, segs: u32) -> (Vec<[f32; 3]>, Vec<[u32; 3]>) {
    let (mut v, mut t) = (Vec::new(), Vec::new());
    for i in 0..=rings {
        let th = i as f32 / rings as f32 * std::f32::consts::PI;
        for j in 0..segs {
            let ph = j as f32 / segs as f32 * std::f32::consts::TAU;
            v.push([
                r * th.sin() * ph.cos(),
                r * th.sin() * ph.sin(),
                r * th.cos(),
            ]);
        }
    }
    for i in 0..rings {
        for j in 0..segs {
            let (a, b) = (i * segs + j, i * segs + (j + 1) % segs);
            let (c, d) = (a + segs, b + segs);
            t.extend([[a, c, d], [a, d, b]]);
        }
    }
    (v, t)
}

fn moved(mesh: &(Vec<[f32; 3]>, Vec<[u32; 3]>), pose: &Iso3) -> Vec<[f32; 3]> {
    mesh.0.iter().map(|p| pt(&(pose * Pt3::from(*p)))).collect()
}

/// Ray-casts triangles (world coordinates) into a depth image (z along the optical axis).
fn render_depth(k: &Intrinsics, t_world_cam: &Iso3, tris: &[[Vec3; 3]]) -> Vec<f32> {
    let o = t_world_cam.translation.vector;
    let mut depth = vec![0.0; k.pixels()];
    for (i, d) in depth.iter_mut().enumerate() {
        let (u, v) = ((i as u32 % k.width) as f32, (i as u32 / k.width) as f32);
        let ray_cam = Vec3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0);
        let dir = t_world_cam.rotation * ray_cam;
        let mut best = f32::INFINITY;
        for [a, b, c] in tris {
            // Möller–Trumbore.
            let (e1, e2) = (b - a, c - a);
            let p = dir.cross(&e2);
            let det = e1.dot(&p);
            if det.abs() < 1e-12 {
                continue;
            }
            let s = o - a;
            let bu = s.dot(&p) / det;
            let q = s.cross(&e1);
            let bv = dir.dot(&q) / det;
            let t = e2.dot(&q) / det;
            if bu >= 0.0 && bv >= 0.0 && bu + bv <= 1.0 && t > 0.0 && t < best {
                best = t;
            }
        }
        if best.is_finite() {
            *d = best; // ray_cam has z = 1, so t is the optical-axis depth
        }
    }
    depth
}

fn look_at(eye: Vec3, target: Vec3) -> Iso3 {
    let fwd = (target - eye).normalize();
    let right = fwd.cross(&Vec3::z()).normalize();
    let down = fwd.cross(&right);
    let rot = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        right, down, fwd,
    ]));
    Iso3::from_parts(
        eye.into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// Writes a small but complete scene: table, three objects, an arm, a depth frame with its
/// cloud, normals, an approach path, grasp candidates by score and the chosen grasp.
fn write_sample(rec: &Recorder) -> Result<()> {
    let gripper = GripperGeometry::default();
    rec.set_time(0.0);
    rec.set_step("frame", 0);

    // Table: top at z = 0, in front of the robot base.
    let table = box_mesh([0.3, 0.4, 0.02]);
    let table_pose = Iso3::translation(0.55, 0.0, -0.02);
    rec.transform(paths::TABLE, &table_pose)?;
    rec.mesh(paths::TABLE, &table.0, &table.1, [170, 140, 110, 255])?;

    let objects = [
        (
            sphere_mesh(0.035, 16, 24),
            Iso3::translation(0.5, -0.12, 0.035),
        ),
        (
            box_mesh([0.02, 0.03, 0.05]),
            Iso3::new(Vec3::new(0.5, 0.1, 0.05), Vec3::new(0.0, 0.0, 0.4)),
        ),
        (
            cylinder_mesh(0.025, 0.12, 32),
            Iso3::translation(0.62, 0.0, 0.06),
        ),
    ];
    let mut world_tris = Vec::new();
    for (i, (mesh, pose)) in objects.iter().enumerate() {
        rec.transform(&paths::object(i), pose)?;
        rec.mesh(&paths::object(i), &mesh.0, &mesh.1, palette(i))?;
        let w = moved(mesh, pose);
        world_tris.extend(mesh.1.iter().map(|t| t.map(|j| Vec3::from(w[j as usize]))));
    }
    let w = moved(&table, &table_pose);
    world_tris.extend(table.1.iter().map(|t| t.map(|j| Vec3::from(w[j as usize]))));

    // A crude arm: a chain of links as boxes along a bent line, camera near the wrist.
    let joints = [
        Vec3::new(0.0, 0.0, 0.0),
        Vec3::new(0.0, 0.0, 0.3),
        Vec3::new(0.1, 0.0, 0.5),
        Vec3::new(0.2, 0.0, 0.55),
    ];
    for (i, seg) in joints.windows(2).enumerate() {
        let (a, b) = (seg[0], seg[1]);
        let axis = b - a;
        let rot = nalgebra::UnitQuaternion::rotation_between(&Vec3::z(), &axis).unwrap_or_default();
        let pose = Iso3::from_parts(((a + b) * 0.5).into(), rot);
        let link = box_mesh([0.03, 0.03, axis.norm() * 0.5]);
        rec.transform(&paths::link(i + 1), &pose)?;
        rec.mesh(&paths::link(i + 1), &link.0, &link.1, [200, 200, 210, 255])?;
    }

    // Depth frame from a camera above the objects looking down at the table.
    let k = Intrinsics {
        width: 320,
        height: 240,
        fx: 270.0,
        fy: 270.0,
        cx: 159.5,
        cy: 119.5,
    };
    let t_world_cam = look_at(Vec3::new(0.25, 0.0, 0.5), Vec3::new(0.56, 0.0, 0.0));
    let depth = render_depth(&k, &t_world_cam, &world_tris);
    let frame = DepthFrame {
        intrinsics: k,
        depth,
        t_world_cam,
        timestamp: 0.0,
        joints: vec![],
    };
    rec.pinhole_depth(paths::CAMERA, &frame)?;

    // Deprojected cloud (eq. 2), coloured by height.
    let mut cloud = Vec::new();
    let mut colours = Vec::new();
    for (i, &d) in frame.depth.iter().enumerate().step_by(3) {
        if d > 0.0 {
            let (u, v) = ((i as u32 % k.width) as f32, (i as u32 / k.width) as f32);
            let p = t_world_cam * Pt3::new((u - k.cx) / k.fx * d, (v - k.cy) / k.fy * d, d);
            cloud.push(pt(&p));
            colours.push(score_colour(p.z / 0.12));
        }
    }
    rec.points(paths::CLOUD, &cloud, &colours, 0.0015)?;

    // Normals of the sphere's top, an approach path, candidates and the chosen grasp.
    let origins: Vec<[f32; 3]> = (0..8)
        .map(|i| {
            let a = i as f32 / 8.0 * std::f32::consts::TAU;
            [0.5 + 0.03 * a.cos(), -0.12 + 0.03 * a.sin(), 0.053]
        })
        .collect();
    let normals: Vec<[f32; 3]> = origins
        .iter()
        .map(|o| vec(&((Vec3::from(*o) - Vec3::new(0.5, -0.12, 0.035)).normalize() * 0.03)))
        .collect();
    rec.arrows("world/normals", &origins, &normals, [255, 255, 255, 255])?;

    let mut poses = Vec::new();
    let mut scores = Vec::new();
    for i in 0..12 {
        let a = i as f32 / 12.0 * std::f32::consts::PI;
        let approach = Vec3::new(0.3 * a.cos(), 0.3 * a.sin(), -1.0);
        let closing = Vec3::new(-a.sin(), a.cos(), 0.0);
        let rot = frame_from_xy(&approach, &closing);
        poses.push(Iso3::from_parts(Vec3::new(0.62, 0.0, 0.09).into(), rot));
        scores.push(i as f32 / 11.0);
    }
    let cand_colours: Vec<[u8; 4]> = scores.iter().map(|&s| score_colour(s)).collect();
    rec.grasps(paths::CANDIDATES, &poses, &[0.06], &gripper, &cand_colours)?;

    let chosen = Iso3::from_parts(
        Vec3::new(0.5, 0.1, 0.08).into(),
        frame_from_xy(
            &Vec3::new(0.0, 0.0, -1.0),
            &Vec3::new(0.4f32.cos(), 0.4f32.sin(), 0.0),
        ),
    );
    rec.grasp(paths::CHOSEN, &chosen, 0.05, &gripper, [0, 200, 255, 255])?;
    let pre = gripper.retreat(&chosen, 0.1);
    rec.line_strips(
        "world/grasps/approach",
        &[vec![
            vec(&joints[3]),
            vec(&pre.translation.vector),
            vec(&chosen.translation.vector),
        ]],
        [0, 200, 255, 255],
    )?;
    rec.boxes(
        "world/markers",
        &[[0.75, 0.25, 0.01], [0.75, -0.25, 0.01]],
        &[[0.02, 0.02, 0.01]; 2],
        Some(&[nalgebra::UnitQuaternion::from_euler_angles(0.0, 0.0, 0.5); 2]),
        &[[255, 255, 255, 255]],
        &["marker A", "marker B"],
    )?;

    for step in 0..5 {
        rec.set_time(step as f64 * 0.5);
        rec.set_step("attempt", step);
        rec.scalar(&paths::plot("success_rate"), step as f64 / 5.0)?;
        rec.text(paths::LOG, &format!("attempt {step}: done"))?;
    }
    Ok(())
}

#[test]
fn disabled_recorder_does_nothing() {
    let rec = Recorder::disabled();
    assert!(!rec.is_enabled());
    assert!(rec.path().is_none());
    assert_eq!(format!("{rec:?}"), "Recorder(disabled)");
    // Even inconsistent input is ignored: nothing is looked at.
    rec.set_time(1.0);
    rec.set_step("frame", 3);
    rec.points("world/cloud", &[[0.0; 3]], &[[0; 4]; 5], 0.01)
        .unwrap();
    rec.mesh("world/x", &[], &[[0, 1, 2]], [0; 4]).unwrap();
    rec.grasp(
        "world/g",
        &Iso3::identity(),
        0.05,
        &GripperGeometry::default(),
        [0; 4],
    )
    .unwrap();
    write_sample(&rec).unwrap();
    rec.finish().unwrap();
    assert!(!Recorder::default().is_enabled());
}

#[test]
fn normals_point_out_of_a_box() {
    let (v, t) = box_mesh([0.1, 0.2, 0.3]);
    let n = vertex_normals(&v, &t);
    for (p, n) in v.iter().zip(&n) {
        let (p, n) = (Vec3::from(*p), Vec3::from(*n));
        assert!((n.norm() - 1.0).abs() < 1e-5);
        // Flat faces: the normal is one axis, pointing outward.
        assert!(n.dot(&p) > 0.0 && n.abs().max() > 0.999, "{p:?} {n:?}");
    }
    assert_eq!(vertex_normals(&[[0.0; 3]], &[]), vec![[0.0, 0.0, 1.0]]);
}

#[test]
fn gripper_boxes_follow_the_pose() {
    let g = GripperGeometry::default();
    let pose = Iso3::from_parts(
        Vec3::new(0.5, 0.0, 0.2).into(),
        frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &Vec3::new(0.0, 1.0, 0.0)),
    );
    let [f0, f1, palm] = gripper_boxes(&pose, 0.04, &g);
    // Top-down: fingers straddle y = 0 by half the width plus half a finger, palm above them.
    assert!((f0.0[1] + 0.02 + g.finger_thickness / 2.0).abs() < 1e-6);
    assert!((f1.0[1] - 0.02 - g.finger_thickness / 2.0).abs() < 1e-6);
    assert!((f0.0[2] - 0.2).abs() < 1e-6);
    assert!((palm.0[2] - (0.2 + g.finger_length / 2.0 + g.palm_depth / 2.0)).abs() < 1e-6);
    assert_eq!(
        f0.1,
        [
            g.finger_length / 2.0,
            g.finger_thickness / 2.0,
            g.finger_width / 2.0
        ]
    );
}

#[test]
fn colours_and_paths() {
    assert_eq!(score_colour(0.0), [255, 0, 40, 255]);
    assert_eq!(score_colour(1.0), [0, 220, 40, 255]);
    assert_eq!(score_colour(f32::NAN), score_colour(-3.0));
    assert_ne!(palette(0), palette(1));
    assert_eq!(palette(10), palette(0));
    assert_eq!(paths::object(3), "world/objects/03");
    assert_eq!(paths::link(4), "world/robot/link4");
}

#[cfg(not(feature = "rerun"))]
#[test]
fn to_file_without_rerun_is_an_error() {
    let err = Recorder::to_file(tmp_dir("off").join("x.rrd"))
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("without the `rerun` cargo feature") && err.contains("x.rrd"),
        "{err}"
    );
}

#[cfg(feature = "rerun")]
#[test]
fn writes_a_recording() {
    let dir = tmp_dir("write");
    let file = dir.join("sub").join("sample.rrd");
    let rec = Recorder::to_file(&file).unwrap();
    assert!(rec.is_enabled());
    assert_eq!(rec.path(), Some(file.as_path()));
    write_sample(&rec).unwrap();
    rec.finish().unwrap();
    let len = std::fs::metadata(&file).unwrap().len();
    assert!(len > 20_000, "{} is only {len} bytes", file.display());
    std::fs::remove_dir_all(&dir).ok();
}

#[cfg(feature = "rerun")]
#[test]
fn bad_input_and_bad_paths_are_errors() {
    let dir = tmp_dir("bad");
    let file = dir.join("bad.rrd");
    let rec = Recorder::to_file(&file).unwrap();
    let e = rec
        .points("world/cloud", &[[0.0; 3]; 3], &[[0; 4]; 2], 0.01)
        .unwrap_err()
        .to_string();
    assert!(e.contains("world/cloud") && e.contains("2 colours"), "{e}");
    let e = rec
        .mesh("world/m", &[[0.0; 3]; 3], &[[0, 1, 3]], [0; 4])
        .unwrap_err()
        .to_string();
    assert!(e.contains("triangle 0"), "{e}");
    let e = rec
        .boxes("world/b", &[[0.0; 3]], &[], None, &[], &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("half sizes"), "{e}");
    let mut frame = DepthFrame {
        intrinsics: Intrinsics::default(),
        depth: vec![0.5; 10],
        t_world_cam: Iso3::identity(),
        timestamp: 0.0,
        joints: vec![],
    };
    let e = rec
        .pinhole_depth("world/camera", &frame)
        .unwrap_err()
        .to_string();
    assert!(e.contains("10 depth values"), "{e}");
    frame.intrinsics.fx = 0.0;
    assert!(rec.pinhole_depth("world/camera", &frame).is_err());
    rec.finish().unwrap();

    // A file where a folder cannot be made: the error names the file.
    let blocker = dir.join("not_a_dir");
    std::fs::write(&blocker, b"x").unwrap();
    let e = Recorder::to_file(blocker.join("r.rrd"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("not_a_dir"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

/// Writes the sample scene for looking at in the viewer:
/// `SSGRASP_VIZ_SAMPLE=/tmp/viz_sample.rrd cargo test --release --lib viz::tests::sample_recording -- --ignored`.
#[cfg(feature = "rerun")]
#[test]
#[ignore]
fn sample_recording() {
    let file = std::env::var_os("SSGRASP_VIZ_SAMPLE")
        .map_or_else(|| PathBuf::from("target/viz_sample.rrd"), PathBuf::from);
    let rec = Recorder::to_file(&file).unwrap();
    write_sample(&rec).unwrap();
    rec.finish().unwrap();
    eprintln!("wrote {}", file.display());
}
