//! Classifier speed: inference of a batch of 256 crops × 1024 points and one training step of
//! batch 32, for PointNet at the paper's width (the NumPy/OpenBLAS peer,
//! `shared/peers/bench_pointnet_numpy.py`, runs the same forward; ONNX Runtime's,
//! `bench_pointnet_ort.py`, too) and the CPU preset. PointNet runs on the planner's array kernel,
//! and on burn's tensors (`…_burn`) for comparison.
//!
//! `cargo bench --bench learn` (all), `cargo bench --bench learn -- infer` (inference only).

use std::time::Duration;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ssgrasp::learn::{self, synthetic, Arch, Classifier, ModelSpec, Net, Samples, NUM_POINTS};

/// Crops whose first `keep` points are repeated up to 1024, like the crop resampler does for a
/// closing region with fewer points.
fn upsampled(s: &Samples, keep: usize) -> Samples {
    let mut out = s.clone();
    let n = s.num_points;
    for i in 0..s.len() {
        for k in keep..n {
            out.points[i * n + k] = s.points[i * n + (k * 7919) % keep];
        }
    }
    out
}

/// The networks measured: PointNet at the paper's width and the three CPU presets.
const MODELS: [(Arch, &str); 4] = [
    (Arch::PointNet, "paper"),
    (Arch::PointNet, "cpu"),
    (Arch::PointNet2, "cpu"),
    (Arch::Gpd, "cpu"),
];

fn infer(c: &mut Criterion) {
    learn::tune_allocator();
    let data = synthetic::grasp_crops(256, NUM_POINTS, 8, 1);
    let repeats = upsampled(&data, 300);
    let mut g = c.benchmark_group("infer_256x1024");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(20))
        .throughput(Throughput::Elements(256));
    for (arch, preset) in MODELS {
        let spec = ModelSpec::preset(arch, preset, false).unwrap();
        let net = Net::new(&spec, 0, &learn::cpu());
        let all = Classifier::new(&spec, &net);
        let one = Classifier::new(&spec, &net).with_threads(1);
        g.bench_function(format!("{arch}_{preset}/all_threads"), |b| {
            b.iter(|| all.score_samples(&data).unwrap())
        });
        if arch == Arch::PointNet {
            let on_burn = Classifier::new(&spec, &net).with_kernel(false);
            g.bench_function(format!("{arch}_{preset}/all_threads_burn"), |b| {
                b.iter(|| on_burn.score_samples(&data).unwrap())
            });
            g.bench_function(format!("{arch}_{preset}/1_thread"), |b| {
                b.iter(|| one.score_samples(&data).unwrap())
            });
            g.bench_function(format!("{arch}_{preset}/all_threads_300_distinct"), |b| {
                b.iter(|| all.score_samples(&repeats).unwrap())
            });
        }
    }
    g.finish();
}

fn train_step(c: &mut Criterion) {
    learn::tune_allocator();
    let data = synthetic::grasp_crops(32, NUM_POINTS, 2, 1);
    let mut g = c.benchmark_group("train_step_b32");
    g.sample_size(10)
        .warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(20));
    for (arch, preset) in MODELS {
        let spec = ModelSpec::preset(arch, preset, false).unwrap();
        let dev = learn::cpu().autodiff();
        let mut net = Some(Net::new(&spec, 0, &dev));
        let mut optim = AdamConfig::new().init();
        let normals = data.normals.as_deref();
        g.bench_function(format!("{arch}_{preset}"), |b| {
            b.iter(|| {
                let x = learn::featurize(&spec, &data.points, normals, &dev).unwrap();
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

criterion_group!(benches, infer, train_step);
criterion_main!(benches);
