//! Grasp labelling with known answers: contacts on sampled analytic shapes, the μ ladder,
//! candidates that never penetrate the cloud or the table, crops invariant to a rigid motion.

use ssgrasp::grasp::candidates::hand_collides;
use ssgrasp::grasp::surface::{sample_box, sample_cylinder, sample_sphere};
use ssgrasp::grasp::{CandidateConfig, CandidateSampler, Cloud, Label, Labeller, MuLadder};
use ssgrasp::math::{frame_from_xy, Iso3, Pt3, Vec3};
use ssgrasp::rng::Rng;
use ssgrasp::robot::GripperGeometry;

/// A grasp pose with origin `o`, approach `x` and closing axis `y`.
fn pose(o: Pt3, x: Vec3, y: Vec3) -> Iso3 {
    Iso3::from_parts(o.coords.into(), frame_from_xy(&x, &y))
}

/// The first ladder value strictly above `t` (the score a contact angle atan t must get).
fn first_above(t: f32) -> Option<f32> {
    MuLadder::default()
        .values()
        .iter()
        .rev()
        .copied()
        .find(|&v| v > t)
}

fn cloud(s: &(Vec<Pt3>, Vec<Vec3>)) -> Cloud {
    Cloud::new(&s.0, &s.1).unwrap()
}

#[test]
fn box_across_parallel_faces_closes_at_lowest_mu() {
    let lab = Labeller::default();
    // 4 × 5 × 8 cm box standing on the table at z = 0.
    let bx = sample_box(
        &Iso3::translation(0.5, 0.0, 0.04),
        &Vec3::new(0.02, 0.025, 0.04),
        0.002,
    );
    let c = cloud(&bx);
    let down = -Vec3::z();
    for (closing, width) in [(Vec3::y(), 0.05), (Vec3::x(), 0.04)] {
        let g = pose(Pt3::new(0.5, 0.0, 0.06), down, closing);
        let q = lab.evaluate(&c, &g);
        assert_eq!(q.score, Some(0.3), "{q:?}");
        assert_eq!(q.label, Label::Good);
        assert!((q.width() - width).abs() < 1e-3, "{}", q.width());
        let [c0, c1] = q.contacts.unwrap().contacts;
        // Patch centres: on the faces, centred under the pads.
        let (l0, l1) = (
            g.inverse_transform_point(&c0.point),
            g.inverse_transform_point(&c1.point),
        );
        assert!(
            (l0.y + width * 0.5).abs() < 1e-3 && l0.z.abs() < 1.5e-3,
            "{l0}"
        );
        assert!(
            (l1.y - width * 0.5).abs() < 1e-3 && l1.z.abs() < 1.5e-3,
            "{l1}"
        );
        assert!((c0.normal + closing).norm() < 1e-4 && (c1.normal - closing).norm() < 1e-4);
        assert!(!hand_collides(&c, &g, &lab.gripper, Some(0.0), 0.003));
    }
}

#[test]
fn known_contact_angle_closes_at_first_ladder_value_above_tan() {
    let lab = Labeller::default();
    let mut rng = Rng::new(5);
    for &theta_deg in &[
        5.0f32, 14.0, 19.0, 24.0, 29.0, 33.0, 38.0, 42.0, 46.0, 51.0, 58.0, 63.0, 68.0, 72.0,
    ] {
        let th = theta_deg.to_radians();
        // Two flat patches 4 cm apart across the closing axis whose normals are tilted by θ
        // from the contact line, in a random world placement.
        let world = Iso3::from_parts(
            Vec3::new(
                rng.range(-0.5, 0.5),
                rng.range(-0.5, 0.5),
                rng.range(0.0, 0.5),
            )
            .into(),
            rng.rotation(),
        );
        let (mut pts, mut ns) = (vec![], vec![]);
        for i in 0..21 {
            for k in 0..9 {
                let (x, z) = (-0.02 + 0.002 * i as f32, -0.008 + 0.002 * k as f32);
                pts.push(world * Pt3::new(x, -0.02, z));
                ns.push(world.rotation * Vec3::new(th.sin(), -th.cos(), 0.0));
                pts.push(world * Pt3::new(x, 0.02, z));
                ns.push(world.rotation * Vec3::new(0.0, th.cos(), th.sin()));
            }
        }
        let c = Cloud::new(&pts, &ns).unwrap();
        let q = lab.evaluate(&c, &world);
        assert_eq!(q.score, first_above(th.tan()), "θ = {theta_deg}°");
        let expect = if first_above(th.tan()).is_some_and(|m| m <= 0.45) {
            Label::Good
        } else if first_above(th.tan()).is_none_or(|m| m >= 0.75) {
            Label::Bad
        } else {
            Label::Between
        };
        assert_eq!(q.label, expect, "θ = {theta_deg}°");
    }
}

#[test]
fn sphere_off_centre_closes_at_tan_of_its_tilt() {
    let lab = Labeller::default();
    let g = lab.gripper;
    let h = g.finger_width * 0.5;
    let r = 0.025;
    let grasp = pose(
        Pt3::new(0.4, 0.1, 0.2),
        Vec3::new(0.0, 0.6, -0.8),
        Vec3::x(),
    );
    // Centred: antipodal. Off centre along z beyond the pad's half width: the pads touch the
    // sphere at their edge, where its normal is tilted by α = asin((dz − h) / r).
    let mut cases = vec![(0.0f32, Some(0.3))];
    for t in [0.25f32, 0.35, 0.55, 0.85, 1.15, 1.55] {
        let alpha = t.atan();
        cases.push((h + r * alpha.sin(), first_above(t)));
    }
    for (dz, expect) in cases {
        let centre = grasp * Pt3::new(0.0, 0.0, dz);
        let c = cloud(&sample_sphere(&centre, r, 0.0005));
        let q = lab.evaluate(&c, &grasp);
        assert_eq!(q.score, expect, "dz = {dz}: {q:?}");
    }
}

#[test]
fn cylinder_across_and_along_its_axis() {
    let lab = Labeller::default();
    // Lying on the table, axis along world x: r = 1.5 cm, 6 cm long.
    let pose_c = Iso3::from_parts(
        Vec3::new(0.5, 0.0, 0.015).into(),
        nalgebra::UnitQuaternion::from_axis_angle(&Vec3::y_axis(), std::f32::consts::FRAC_PI_2),
    );
    let c = cloud(&sample_cylinder(&pose_c, 0.015, 0.03, 0.001));
    let across = pose(Pt3::new(0.5, 0.0, 0.03), -Vec3::z(), Vec3::y());
    let q = lab.evaluate(&c, &across);
    assert_eq!(q.score, Some(0.3), "{q:?}");
    assert!((q.width() - 0.03).abs() < 1e-3);
    // Along the axis the pads close on the two flat caps.
    let along = pose(Pt3::new(0.5, 0.0, 0.035), -Vec3::z(), Vec3::x());
    let q = lab.evaluate(&c, &along);
    assert_eq!(q.score, Some(0.3), "{q:?}");
    assert!((q.width() - 0.06).abs() < 1e-3);
    assert!(!hand_collides(&c, &along, &lab.gripper, Some(0.0), 0.003));
    // Tilted 35° about the approach the pads meet the round side off its normal.
    let tilted = pose(
        Pt3::new(0.5, 0.0, 0.03),
        -Vec3::z(),
        Vec3::new(35f32.to_radians().sin(), 35f32.to_radians().cos(), 0.0),
    );
    assert!(lab.evaluate(&c, &tilted).score.is_some());
    // A cylinder longer than the opening cannot be taken along its axis: the fingers collide.
    let long = cloud(&sample_cylinder(&pose_c, 0.015, 0.04, 0.001));
    assert!(hand_collides(&long, &along, &lab.gripper, Some(0.0), 0.003));
    assert!(!hand_collides(
        &long,
        &across,
        &lab.gripper,
        Some(0.0),
        0.003
    ));
}

/// A small scene: box, lying cylinder and sphere on the table top z = 0; analytic inside tests.
struct Scene {
    cloud: Cloud,
    inside: Box<dyn Fn(&Pt3) -> f32>,
}

fn scene(spacing: f32) -> Scene {
    let box_pose = Iso3::new(Vec3::new(0.45, -0.06, 0.03), Vec3::new(0.0, 0.0, 0.5));
    let cyl_pose = Iso3::from_parts(
        Vec3::new(0.52, 0.05, 0.02).into(),
        nalgebra::UnitQuaternion::from_euler_angles(std::f32::consts::FRAC_PI_2, 0.0, 0.3),
    );
    let ball = Pt3::new(0.6, -0.05, 0.025);
    let (mut p, mut n) = sample_box(&box_pose, &Vec3::new(0.02, 0.03, 0.03), spacing);
    let (p2, n2) = sample_cylinder(&cyl_pose, 0.02, 0.045, spacing);
    let (p3, n3) = sample_sphere(&ball, 0.025, spacing);
    p.extend(p2.into_iter().chain(p3));
    n.extend(n2.into_iter().chain(n3));
    // Signed penetration depth into the solids (positive inside).
    let inside = move |q: &Pt3| {
        let l = box_pose.inverse_transform_point(q);
        let db = (0.02 - l.x.abs())
            .min(0.03 - l.y.abs())
            .min(0.03 - l.z.abs());
        let l = cyl_pose.inverse_transform_point(q);
        let dc = (0.02 - (l.x * l.x + l.y * l.y).sqrt()).min(0.045 - l.z.abs());
        let ds = 0.025 - (q - ball).norm();
        db.max(dc).max(ds)
    };
    Scene {
        cloud: Cloud::new(&p, &n).unwrap(),
        inside: Box::new(inside),
    }
}

#[test]
fn candidates_never_penetrate_the_cloud_or_the_table() {
    let sc = scene(0.002);
    let g = GripperGeometry::default();
    let cfg = CandidateConfig {
        approach_steps: 2,
        ..Default::default()
    };
    let sampler = CandidateSampler::new(&sc.cloud, g, cfg, Some(0.0)).unwrap();
    let mut rng = Rng::new(11);
    let (cands, stats) = sampler.sample(sc.cloud.points(), sc.cloud.normals(), 150, &mut rng);
    assert!(cands.len() > 300, "{stats:?}");
    let lab = Labeller::default();
    let (mut good, mut bad) = (0, 0);
    let boxes = {
        let [f0, f1] = g.fingers(g.max_opening);
        [f0, f1, g.palm()]
    };
    for c in &cands {
        assert!(!hand_collides(&sc.cloud, &c.pose, &g, Some(0.0), 0.003));
        // No part of the hand inside a solid by more than the cloud spacing, or below the table.
        for b in &boxes {
            for i in 0..=6 {
                for j in 0..=6 {
                    for k in 0..=4 {
                        let f = Vec3::new(i as f32 / 6.0, j as f32 / 6.0, k as f32 / 4.0);
                        let local = b.min + (b.max - b.min).component_mul(&f);
                        let w = c.pose * local;
                        assert!(w.z >= 0.003 - 1e-5, "hand below the table: {w}");
                        assert!((sc.inside)(&w) < 0.002, "hand inside a solid at {w}");
                    }
                }
            }
        }
        // The sample point lies between the fingers.
        assert!(g
            .closing_region(g.max_opening)
            .contains(&c.pose.inverse_transform_point(&c.sample)));
        match lab.evaluate(&sc.cloud, &c.pose).label {
            Label::Good => good += 1,
            Label::Bad => bad += 1,
            Label::Between => {}
        }
    }
    assert!(
        good > 20 && bad > 20,
        "good {good}, bad {bad} of {}",
        cands.len()
    );
    // Same seed, same candidates.
    let (again, _) = sampler.sample(
        sc.cloud.points(),
        sc.cloud.normals(),
        150,
        &mut Rng::new(11),
    );
    assert_eq!(again, cands);
}

/// CPU time of this thread in seconds (Linux `schedstat`; wall time elsewhere), so the rates
/// below hold on a machine shared with other jobs.
fn cpu_seconds(wall: &std::time::Instant) -> f64 {
    std::fs::read_to_string("/proc/thread-self/schedstat")
        .ok()
        .and_then(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .map_or_else(|| wall.elapsed().as_secs_f64(), |ns| ns * 1e-9)
}

/// Rates on one core (run: `cargo test --release --test grasp -- --ignored --nocapture`);
/// `cargo bench --bench grasp` measures the same with criterion.
#[test]
#[ignore]
fn throughput() {
    let wall = std::time::Instant::now();
    let sc = scene(0.002);
    let mut p = sc.cloud.points().to_vec();
    let mut n = sc.cloud.normals().to_vec();
    let objects = p.len();
    for i in 0..200 {
        for j in 0..200 {
            p.push(Pt3::new(
                0.3 + 0.002 * i as f32,
                -0.2 + 0.002 * j as f32,
                0.0,
            ));
            n.push(Vec3::z());
        }
    }
    let cloud = Cloud::new(&p, &n).unwrap();
    let g = GripperGeometry::default();
    let sampler = CandidateSampler::new(&cloud, g, CandidateConfig::default(), Some(0.0))
        .unwrap()
        .with_threads(1);
    let t = cpu_seconds(&wall);
    let (cands, stats) = sampler.sample(&p[..objects], &n[..objects], 3000, &mut Rng::new(1));
    let dt = cpu_seconds(&wall) - t;
    println!(
        "{} points: {} samples → {} candidates in {dt:.3} s = {:.0} candidates/s ({:.0} samples/s)",
        p.len(),
        stats.samples,
        cands.len(),
        cands.len() as f64 / dt,
        stats.samples as f64 / dt
    );
    let lab = Labeller::default();
    let t = cpu_seconds(&wall);
    let mut closed = 0;
    for _ in 0..5 {
        for c in &cands {
            closed += lab.evaluate(&cloud, &c.pose).score.is_some() as usize;
        }
    }
    let dt = cpu_seconds(&wall) - t;
    println!(
        "labelling: {:.0} grasps/s ({closed} closed)",
        5.0 * cands.len() as f64 / dt
    );
    let view: Vec<Pt3> = p
        .iter()
        .zip(&n)
        .filter(|(q, nn)| nn.dot(&(Pt3::new(0.5, -0.5, 0.5) - *q)) > 0.0)
        .map(|(q, _)| *q)
        .collect();
    let view = Cloud::new(&view, &[]).unwrap();
    let cfg = ssgrasp::grasp::crop::CropConfig::default();
    let mut rng = Rng::new(3);
    let t = cpu_seconds(&wall);
    let mut found = 0;
    for c in &cands {
        found += ssgrasp::grasp::crop::crop(&view, &c.pose, &g, &cfg, &mut rng).is_some() as usize;
    }
    let dt = cpu_seconds(&wall) - t;
    println!(
        "crops: {:.0}/s ({found} of {})",
        cands.len() as f64 / dt,
        cands.len()
    );
}

#[test]
fn crop_of_a_moved_scene_is_the_same_in_the_grasp_frame() {
    use ssgrasp::grasp::crop::{crop, CropConfig};
    // Jittered off the sampling grid, so no point sits exactly on the region's boundary
    // (where float rounding of the two placements could decide differently).
    let sc = scene(0.002);
    let mut r = Rng::new(8);
    let jittered: Vec<Pt3> = sc
        .cloud
        .points()
        .iter()
        .map(|p| {
            p + Vec3::new(
                r.range(-3e-4, 3e-4),
                r.range(-3e-4, 3e-4),
                r.range(-3e-4, 3e-4),
            )
        })
        .collect();
    let sc = Scene {
        cloud: Cloud::new(&jittered, sc.cloud.normals()).unwrap(),
        inside: sc.inside,
    };
    let g = GripperGeometry::default();
    let sampler =
        CandidateSampler::new(&sc.cloud, g, CandidateConfig::default(), Some(0.0)).unwrap();
    let (cands, _) = sampler.sample(sc.cloud.points(), sc.cloud.normals(), 20, &mut Rng::new(4));
    let moved_by = Iso3::new(Vec3::new(0.3, -1.2, 0.7), Vec3::new(0.4, -1.1, 2.0));
    let pts: Vec<Pt3> = sc.cloud.points().iter().map(|p| moved_by * p).collect();
    let ns: Vec<Vec3> = sc
        .cloud
        .normals()
        .iter()
        .map(|n| moved_by.rotation * n)
        .collect();
    let moved = Cloud::new(&pts, &ns).unwrap();
    let (mut compared, mut few) = (0, 0);
    for (k, c) in cands.iter().enumerate() {
        for cfg in [
            CropConfig::default(),
            CropConfig {
                points: 64,
                min_points: 10,
            },
        ] {
            let a = crop(&sc.cloud, &c.pose, &g, &cfg, &mut Rng::new(k as u64));
            let b = crop(
                &moved,
                &(moved_by * c.pose),
                &g,
                &cfg,
                &mut Rng::new(k as u64),
            );
            match (a, b) {
                (Some(a), Some(b)) => {
                    assert_eq!(a.found, b.found);
                    assert_eq!(a.points.len(), cfg.points);
                    for (p, q) in a.points.iter().zip(&b.points) {
                        let d = Vec3::from(*p) - Vec3::from(*q);
                        assert!(d.norm() < 2e-5, "{p:?} vs {q:?}");
                    }
                    for (p, q) in a.normals.unwrap().iter().zip(&b.normals.unwrap()) {
                        assert!((Vec3::from(*p) - Vec3::from(*q)).norm() < 1e-4);
                    }
                    compared += 1;
                }
                (None, None) => few += 1,
                (a, b) => panic!("one crop found points, the other not: {a:?} / {b:?}"),
            }
        }
    }
    assert!(
        compared > 20,
        "{compared} compared, {few} with too few points"
    );
    // Too few points: skipped, not padded from nothing.
    let empty = Cloud::new(&[], &[]).unwrap();
    assert!(crop(
        &empty,
        &cands[0].pose,
        &g,
        &CropConfig::default(),
        &mut Rng::new(0)
    )
    .is_none());
}
