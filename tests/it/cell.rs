//! Integration tests of the simulated cell: the grip, the settled pile, motion errors and the
//! `scene` command end to end.

use rapier3d::parry::shape::SharedShape;
use ssgrasp::error::Error;
use ssgrasp::hardware::Robot;
use ssgrasp::math::{frame_from_xy, Iso3, Vec3};
use ssgrasp::robot::RobotModel;
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig, SimTruth};
use ssgrasp::sim::world::{PhysicsParams, World};

/// A top-down grasp frame at `p`: approach −z, closing along world y.
fn top_down(p: Vec3) -> Iso3 {
    Iso3::from_parts(
        p.into(),
        frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &Vec3::new(0.0, 1.0, 0.0)),
    )
}

fn box_robot(mu: f32) -> SimRobot {
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, mu);
    // 4 cm cube, 50 g.
    w.add_object(
        1,
        "cube",
        SharedShape::cuboid(0.02, 0.02, 0.02),
        &Iso3::translation(0.5, 0.0, 0.02),
        0.05,
        mu,
    )
    .unwrap();
    w.settle(1.0);
    SimRobot::new(w, RobotModel::default_arm(), SimRobotConfig::default()).unwrap()
}

#[test]
fn held_box_does_not_slip_at_mu_half_and_20n() {
    let mut r = box_robot(0.5);
    let grasp = top_down(Vec3::new(0.5, 0.0, 0.03));
    r.open_gripper(0.07).unwrap();
    r.move_pose(&r.gripper.retreat(&grasp, 0.10), 10.0).unwrap();
    r.move_linear(&grasp, 0.1, 10.0).unwrap();
    let width = r.close_gripper(20.0).unwrap();
    assert!(
        (width - 0.04).abs() < 0.003,
        "closed at {width} m on a 4 cm cube"
    );
    // The squeeze really is the commanded force: contact force finger ↔ cube.
    let f = r.finger_forces(1);
    for fi in &f {
        assert!(
            (fi - 20.0).abs() < 4.0,
            "finger contact force {f:?} N, expected ≈ 20 N"
        );
    }
    let mut lift = grasp;
    lift.translation.vector.z += 0.10;
    r.move_linear(&lift, 0.1, 10.0).unwrap();
    let rel = |r: &mut SimRobot| {
        let tcp = r.true_hand_pose().unwrap();
        let obj = r.object_pose(1).unwrap();
        tcp.inverse() * obj
    };
    let before = rel(&mut r);
    r.wait(2.0).unwrap();
    let after = rel(&mut r);
    let slip = (after.translation.vector - before.translation.vector).norm();
    let obj = r.object_pose(1).unwrap();
    assert!(
        obj.translation.vector.z > 0.09,
        "cube at z = {}",
        obj.translation.vector.z
    );
    assert!(
        slip < 0.002,
        "cube slipped {slip} m relative to the hand during the 2 s hold"
    );
    assert!(!r.touches_table(1));
}

#[test]
fn grip_slips_when_friction_is_too_low() {
    // Same grasp, μ = 0.005: 2·μ·F = 0.2 N < weight 0.49 N, so the cube must slide out.
    let mut r = box_robot(0.005);
    let grasp = top_down(Vec3::new(0.5, 0.0, 0.03));
    r.open_gripper(0.07).unwrap();
    r.move_pose(&r.gripper.retreat(&grasp, 0.10), 10.0).unwrap();
    r.move_linear(&grasp, 0.1, 10.0).unwrap();
    r.close_gripper(20.0).unwrap();
    let mut lift = grasp;
    lift.translation.vector.z += 0.10;
    r.move_linear(&lift, 0.1, 10.0).unwrap();
    r.wait(1.0).unwrap();
    let z = r.object_pose(1).unwrap().translation.vector.z;
    assert!(
        z < 0.05,
        "cube should have stayed on the table at μ = 0.005, z = {z}"
    );
}

#[test]
fn settled_pile_is_at_rest() {
    let (spec, lib) = load_scene("pile").unwrap();
    let seed = spec.seed;
    let mut cell = Cell::build(
        spec,
        &lib,
        seed,
        PhysicsParams::default(),
        SimRobotConfig::default(),
    )
    .unwrap();
    assert!(cell.sim().object_ids().len() + cell.report.fell_off.len() == cell.placed.len());
    assert!(!cell.sim().object_ids().is_empty());
    let before = cell.object_poses();
    cell.robot.wait(1.0).unwrap();
    let after = cell.object_poses();
    for ((id, a), (_, b)) in before.iter().zip(&after) {
        let d = (a.translation.vector - b.translation.vector).norm();
        assert!(d < 0.002, "object {id} moved {d} m in 1 s after settling");
        assert!(
            a.translation.vector.z > -0.01,
            "object {id} below the table"
        );
    }
}

#[test]
fn motion_errors_are_clear() {
    let mut r = box_robot(0.5);
    let far = top_down(Vec3::new(2.0, 0.0, 0.3));
    match r.move_pose(&far, 5.0) {
        Err(Error::Unreachable(m)) => assert!(!m.is_empty()),
        other => panic!("expected Unreachable, got {other:?}"),
    }
    let mut q = r.joint_state().unwrap().positions;
    q[1] = 3.0;
    match r.move_joints(&q, 5.0) {
        Err(Error::Limit { joint, .. }) => assert_eq!(joint, "joint2"),
        other => panic!("expected a joint limit error, got {other:?}"),
    }
    q[1] = f32::NAN;
    assert!(matches!(r.move_joints(&q, 5.0), Err(Error::Invalid { .. })));
    assert!(matches!(r.close_gripper(500.0), Err(Error::Limit { .. })));
    assert!(matches!(r.open_gripper(0.2), Err(Error::Limit { .. })));
    let nan = Iso3::translation(f32::NAN, 0.0, 0.0);
    let mut w = World::new(PhysicsParams::default());
    assert!(w
        .add_object(9, "bad", SharedShape::ball(0.02), &nan, 0.1, 0.5)
        .is_err());
}

#[test]
fn vgn_scenes_build_as_vgn_makes_them() {
    use rapier3d::parry::query::intersection_test;
    // Pile: the box held the drops together, then went: the objects lie within it and still.
    let (spec, lib) = load_scene("vgn_pile").unwrap();
    let cell = Cell::seeded(spec, &lib, 4, &SimRobotConfig::default()).unwrap();
    assert_eq!(cell.placed.len(), 5);
    let poses = cell.object_poses();
    assert!(poses.len() + cell.report.fell_off.len() == 5);
    assert!(poses.len() >= 4, "{:?}", cell.report.fell_off);
    for (id, p) in &poses {
        let t = p.translation.vector;
        assert!(
            (t.x - 0.5).abs() < 0.2 && t.y.abs() < 0.2 && t.z < 0.13,
            "object {id} at {t:?}: not in the pile"
        );
    }
    // Packed: up to 5 objects, none overlapping another at placement.
    let (spec, lib) = load_scene("vgn_packed").unwrap();
    for seed in [1, 2] {
        let cell = Cell::seeded(spec.clone(), &lib, seed, &SimRobotConfig::default()).unwrap();
        let n = cell.placed.len();
        assert!((1..=5).contains(&n), "{n} objects");
        let ids: Vec<u32> = cell.placed.iter().map(|p| p.id).collect();
        assert_eq!(ids, (1..=n as u32).collect::<Vec<_>>());
        for (i, a) in cell.placed.iter().enumerate() {
            for b in &cell.placed[i + 1..] {
                let hit = intersection_test(
                    &ssgrasp::math::to_pose(&a.pose),
                    a.object.shape.shared_shape().as_ref(),
                    &ssgrasp::math::to_pose(&b.pose),
                    b.object.shape.shared_shape().as_ref(),
                )
                .unwrap()
                .intersecting;
                assert!(!hit, "seed {seed}: {} overlaps {}", a.name(), b.name());
            }
        }
    }
}

#[test]
fn a_box_holds_what_rests_on_it_until_it_is_removed() {
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    let walls = w.add_box_walls([0.5, 0.0], [0.2, 0.2], 0.1, 0.01);
    // A cube standing on the +x wall's top (the wall spans x ∈ [0.6, 0.61]).
    let pose = Iso3::translation(0.605, 0.0, 0.1 + 0.01);
    w.add_object(
        1,
        "cube",
        SharedShape::cuboid(0.01, 0.01, 0.01),
        &pose,
        0.05,
        0.5,
    )
    .unwrap();
    assert!(w.overlaps_objects(
        &SharedShape::ball(0.01),
        &Iso3::translation(0.605, 0.0, 0.115)
    ));
    assert!(!w.overlaps_objects(&SharedShape::ball(0.01), &Iso3::translation(0.5, 0.0, 0.3)));
    w.settle(1.0);
    let z = w.object_pose(1).unwrap().translation.vector.z;
    assert!((z - 0.11).abs() < 0.003, "held on the wall: z {z}");
    w.remove_fixed(walls);
    w.settle(2.0);
    let z = w.object_pose(1).unwrap().translation.vector.z;
    assert!(z < 0.02, "fell to the table once the box went: z {z}");
}
