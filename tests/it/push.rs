//! A push chosen from the objects' points moves them (depth difference before/after).

use ssgrasp::collect::push::{depth_change, execute_push, plan_push, PushConfig};
use ssgrasp::hardware::Robot;
use ssgrasp::math::Pt3;
use ssgrasp::rng::Rng;
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::{SimRobotConfig, SimTruth};
use ssgrasp::sim::world::PhysicsParams;

#[test]
fn push_changes_the_pile() {
    let (spec, lib) = load_scene("pile").unwrap();
    let mut cell = Cell::build(
        spec,
        &lib,
        3,
        PhysicsParams::default(),
        SimRobotConfig::default(),
    )
    .unwrap();
    let objects: Vec<Vec<Pt3>> = cell
        .sim()
        .object_poses()
        .iter()
        .map(|(id, pose)| {
            let p = cell.placed.iter().find(|p| p.id == *id).unwrap();
            p.object
                .shape
                .mesh()
                .vertices
                .iter()
                .map(|v| pose * Pt3::from(*v))
                .collect()
        })
        .collect();
    let cfg = PushConfig::default();
    let push = plan_push(&objects, 0.0, [0.5, 0.0], &cfg, &mut Rng::new(1)).unwrap();
    let before = cell.robot.capture().unwrap();
    let poses0 = cell.sim().object_poses();
    let fl = cell.sim().gripper.finger_length;
    let model = cell.robot.model().clone();
    execute_push(&mut cell.robot, &model, &push, fl, &cfg).unwrap();
    ssgrasp::hardware::moves::go_home(&mut cell.robot, 10.0).unwrap();
    cell.robot.wait(0.5).unwrap();
    let after = cell.robot.capture().unwrap();
    let moved = cell
        .sim()
        .object_poses()
        .iter()
        .zip(&poses0)
        .map(|((_, a), (_, b))| (a.translation.vector - b.translation.vector).norm())
        .fold(0.0f32, f32::max);
    let change = depth_change(&before, &after, cfg.change_threshold);
    assert!(moved > 0.01, "no object moved more than 1 cm (max {moved})");
    assert!(change > cfg.change_fraction, "depth change {change}");
}
