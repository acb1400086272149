//! Training speed: one step of batch 32 (forward, backward, Adam) and a whole epoch through
//! `learn::train` (batches prepared, steps, validation) for PointNet at the CPU preset and the
//! paper's width, on synthetic crops of 1024 points.
//!
//! `cargo bench --bench train` (all), `cargo bench --bench train -- step` (steps only).

use std::time::Duration;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ssgrasp::learn::{self, synthetic, Arch, ModelSpec, Net, TrainOptions, NUM_POINTS};

/// The widths measured.
const PRESETS: [&str; 2] = ["cpu", "paper"];

fn step(c: &mut Criterion) {
    learn::tune_allocator();
    let data = synthetic::grasp_crops(32, NUM_POINTS, 4, 1);
    let mut g = c.benchmark_group("train_step_b32");
    g.sample_size(10).measurement_time(Duration::from_secs(10));
    g.throughput(Throughput::Elements(32));
    for preset in PRESETS {
        let spec = ModelSpec::preset(Arch::PointNet, preset, false).unwrap();
        let dev = learn::cpu().autodiff();
        let mut net = Some(Net::new(&spec, 0, &dev));
        let mut optim = AdamConfig::new().init();
        g.bench_function(format!("pointnet_{preset}"), |b| {
            b.iter(|| {
                let x = learn::featurize(&spec, &data.points, None, &dev).unwrap();
                let n = net.take().unwrap();
                let loss = burn::tensor::activation::log_softmax(n.forward(x), 1)
                    .sum()
                    .neg();
                let grads = GradientsParams::from_grads(loss.backward(), &n);
                net = Some(optim.step(1e-4, n, grads));
            })
        });
        let _ = net.map(|n| n.valid());
    }
    g.finish();
}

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

criterion_group!(benches, step, epoch);
criterion_main!(benches);
