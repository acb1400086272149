//! Single-view planning, image to chosen grasp (`GraspPlanner::plan`: cloud, table, candidates,
//! scores, ranking, IK and collision checks), on the frame the trial plans from: the built-in
//! pile (seed 1), settled, seen from the arm's home pose. PointNet (CPU preset, weights of a
//! seeded initialisation: the time does not depend on what the weights learnt) and the
//! geometric baseline. One plan's stages are printed first.
//!
//! `cargo bench --bench plan`

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion};
use ssgrasp::hardware::Robot;
use ssgrasp::learn::{self, file::save_model, Arch, ModelSpec, Net};
use ssgrasp::plan::learned::planner_named;
use ssgrasp::plan::PlannerConfig;
use ssgrasp::robot::Approach;
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::SimRobotConfig;
use ssgrasp::sim::world::PhysicsParams;

fn plan(c: &mut Criterion) {
    // As the command line does: each plan's buffers reuse the last one's memory.
    ssgrasp::memory::keep_freed_memory();
    let (spec, lib) = load_scene("pile").expect("built-in pile");
    let robot = SimRobotConfig {
        seed: 1,
        ..Default::default()
    };
    let mut cell = Cell::build(spec, &lib, 1, PhysicsParams::default(), robot).expect("cell");
    let frame = cell.robot.capture().expect("capture");
    let q = cell.robot.joint_state().expect("joint state").positions;
    let model = cell.robot.model().clone();
    let dir = std::env::temp_dir().join(format!("ssgrasp-bench-plan-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let file = dir.join("pointnet_cpu.bpk");
    let spec = ModelSpec::preset(Arch::PointNet, "cpu", false).expect("preset");
    let net = Net::new(&spec, 1, &learn::cpu());
    save_model(&file, &spec, &net, serde_json::json!({})).expect("model file");
    let mut g = c.benchmark_group("plan");
    g.sample_size(20)
        .warm_up_time(Duration::from_secs(2))
        .measurement_time(Duration::from_secs(20));
    for name in [file.to_string_lossy().into_owned(), "geometric".into()] {
        let mut p = planner_named(
            &name,
            PlannerConfig::default(),
            Approach::default(),
            model.gripper(),
        )
        .expect("planner");
        let first = p.plan(&frame, &model, &q).expect("plan");
        let stages: Vec<String> = first
            .stages
            .iter()
            .map(|(s, t)| format!("{s} {t:.4}"))
            .collect();
        let label = if name == "geometric" {
            "geometric"
        } else {
            "pointnet_cpu"
        };
        eprintln!(
            "{label}: PT {:.4} s ({}); {} ranked, chosen {:?}",
            first.pt_s,
            stages.join(", "),
            first.ranked.len(),
            first.chosen
        );
        g.bench_function(format!("{label} (pile seed 1, home view)"), |b| {
            b.iter(|| p.plan(&frame, &model, &q).expect("plan"))
        });
    }
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, plan);
criterion_main!(benches);
