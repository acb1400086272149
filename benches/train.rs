//! Training speed: a whole epoch through `learn::train` (batches prepared, steps, validation)
//! for PointNet at the CPU preset and the paper's width, on synthetic crops of 1024 points. One
//! step of batch 32 is `benches/learn.rs`'s `train_step_b32`.
//!
//! `cargo bench --bench train`.

use std::time::Duration;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ssgrasp::learn::{self, synthetic, Arch, ModelSpec, TrainOptions, NUM_POINTS};

/// The widths measured.
const PRESETS: [&str; 2] = ["cpu", "paper"];

fn epoch(c: &mut Criterion) {
    learn::tune_allocator();
    let train = synthetic::grasp_crops(256, NUM_POINTS, 8, 2);
    let val = synthetic::grasp_crops(32, NUM_POINTS, 2, 3);
    let mut g = c.benchmark_group("train_epoch_256");
    g.sample_size(10).measurement_time(Duration::from_secs(20));
    g.throughput(Throughput::Elements(train.len() as u64));
    for preset in PRESETS {
        let spec = ModelSpec::preset(Arch::PointNet, preset, false).unwrap();
        let opts = TrainOptions {
            epochs: 1,
            seed: 1,
            ..TrainOptions::default()
        };
        g.bench_function(format!("pointnet_{preset}"), |b| {
            b.iter(|| learn::train(&spec, &train, &val, &opts, None, false, &mut |_| {}).unwrap())
        });
    }
    g.finish();
}

criterion_group!(benches, epoch);
criterion_main!(benches);
