//! One arrangement of the collection loop (multi-view capture, TSDF fusion, segmentation,
//! force-closure labelling on the complete cloud, single-view crops, one scene written) on the
//! default pile, small configuration: 6 views, 20 grasps, 4 crops per grasp. Labelled samples
//! per minute = samples per arrangement (printed) / the time per iteration.

use criterion::{criterion_group, criterion_main, Criterion};
use ssgrasp::collect::config::{manifest_config, CollectConfig};
use ssgrasp::collect::run::{arrangement, LoopJob};
use ssgrasp::collect::sim_cell::SimCollect;
use ssgrasp::dataset::{DatasetWriter, Manifest};
use ssgrasp::grasp::pipeline::LabelConfig;
use ssgrasp::sim::cell::{load_scene, Cell};
use ssgrasp::sim::sim_robot::SimRobotConfig;
use ssgrasp::sim::world::PhysicsParams;
use ssgrasp::viz::Recorder;

fn one_arrangement(c: &mut Criterion) {
    let (spec, lib) = load_scene("pile").expect("built-in pile");
    let cfg = CollectConfig {
        safety: Default::default(),
        samples: 1_000_000,
        seed: 1,
        views: 6,
        sphere: Default::default(),
        pushes: 0,
        shard: (0, 1),
        recon: Default::default(),
        label: LabelConfig {
            grasps: 20,
            max_views: 4,
            ..Default::default()
        },
        push: Default::default(),
        robot: Default::default(),
        max_arrangements: u64::MAX,
        truth_labels: false,
    };
    let cell = Cell::build(
        spec.clone(),
        &lib,
        1,
        PhysicsParams::default(),
        SimRobotConfig {
            seed: 1,
            ..Default::default()
        },
    )
    .expect("cell");
    let dir = std::env::temp_dir().join(format!("ssgrasp-bench-collect-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let m = Manifest::new(
        cfg.seed,
        0.2,
        cfg.label.crop.points,
        false,
        1024,
        manifest_config(&spec, &cfg).expect("config"),
    );
    let mut writer = DatasetWriter::create(&dir, m).expect("dataset");
    let job = LoopJob::of(&cfg);
    let mut cell = SimCollect::with_cell(&spec, &lib, &cfg, cell, 0);
    let rec = Recorder::disabled();
    let mut k = 0u64;
    let first = arrangement(&mut cell, &job, &mut writer, k, &rec).expect("arrangement");
    let s = &first.record.seconds;
    eprintln!(
        "one arrangement: {} samples ({} frames, {} clusters); stages (s): capture {:.3}, reconstruct {:.3}, acc_Match {:.3}, label+crop {:.3}, truth {:.3}",
        first.record.samples.total(),
        first.record.frames,
        first.record.clusters,
        s.capture,
        s.reconstruct,
        s.acc_match,
        s.label,
        s.truth
    );
    let mut g = c.benchmark_group("collect");
    g.sample_size(10);
    g.bench_function(
        "one arrangement (pile, 6 views, 20 grasps, 4 crops each)",
        |b| {
            b.iter(|| {
                k += 1;
                arrangement(&mut cell, &job, &mut writer, k, &rec).expect("arrangement")
            })
        },
    );
    g.finish();
    let _ = std::fs::remove_dir_all(&dir);
}

criterion_group!(benches, one_arrangement);
criterion_main!(benches);
