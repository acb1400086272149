//! Physics throughput of the cell: the arm (held at home by its motors) plus 10 primitives
//! dropped on the table at 240 Hz, as the PyBullet peer (`shared/peers/bench_pybullet.py`).

use criterion::{criterion_group, criterion_main, Criterion};
use rapier3d::parry::shape::SharedShape;
use ssgrasp::math::Iso3;
use ssgrasp::rng::Rng;
use ssgrasp::robot::RobotModel;
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig};
use ssgrasp::sim::world::{PhysicsParams, World};

/// Table + 10 primitives of 2–8 cm (boxes, balls, cylinders) stacked beside the arm's home pose.
fn pile_world(seed: u64) -> World {
    let mut rng = Rng::new(seed);
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.8, 0.8], 0.04, 0.5);
    for i in 0..10u32 {
        let shape = match i % 3 {
            0 => SharedShape::cuboid(
                rng.range(0.01, 0.04),
                rng.range(0.01, 0.04),
                rng.range(0.01, 0.04),
            ),
            1 => SharedShape::ball(rng.range(0.01, 0.04)),
            _ => SharedShape::cylinder(rng.range(0.01, 0.04), rng.range(0.01, 0.03)),
        };
        let pose = Iso3::from_parts(
            nalgebra::Translation3::new(
                0.45 + rng.range(-0.03, 0.03),
                -0.25 + rng.range(-0.03, 0.03),
                0.05 + 0.04 * i as f32,
            ),
            rng.rotation(),
        );
        w.add_object(i + 1, "prim", shape, &pose, 0.1, 1.0)
            .expect("object");
    }
    w
}

fn physics(c: &mut Criterion) {
    let mut g = c.benchmark_group("physics");
    g.sample_size(20);
    // The first 240 steps: the pile falls and settles (most contacts).
    g.bench_function("arm+10 objects, first 240 steps (falling pile)", |b| {
        b.iter_batched(
            || {
                SimRobot::new(
                    pile_world(0),
                    RobotModel::default_arm(),
                    SimRobotConfig::default(),
                )
                .expect("robot")
            },
            |mut r| {
                for _ in 0..240 {
                    r.step_physics();
                }
                r
            },
            criterion::BatchSize::LargeInput,
        )
    });
    // Steady state: the resting pile, one step per iteration.
    let mut robot = SimRobot::new(
        pile_world(0),
        RobotModel::default_arm(),
        SimRobotConfig::default(),
    )
    .expect("robot");
    for _ in 0..240 {
        robot.step_physics();
    }
    g.bench_function("arm+10 objects, one step at rest", |b| {
        b.iter(|| robot.step_physics())
    });
    g.finish();
}

criterion_group!(benches, physics);
criterion_main!(benches);
