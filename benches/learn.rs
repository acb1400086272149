//! Classifier speed: inference of a batch of 256 crops × 1024 points and one training step of
//! batch 32, for PointNet at the paper's width (the NumPy/OpenBLAS peer,
//! `shared/peers/bench_pointnet_numpy.py`, runs the same forward; ONNX Runtime's,
//! `bench_pointnet_ort.py`, too) and the CPU preset. PointNet runs on the planner's array kernel,
//! and on burn's tensors (`…_burn`) for comparison; `…/kernel_forward` times the kernel alone on
//! already scaled crops (no dedup, no copies: the forward ONNX Runtime's peer times), on the
//! micro-kernel and on its portable fallback (`…_portable`).
//!
//! `cargo bench --bench learn` (all), `cargo bench --bench learn -- infer` (inference only).

use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams};
use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ssgrasp::learn::kernel::PointNetKernel;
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

/// Logits of crops on the array kernel, 16 crops a job taken by `threads` workers in turn.
fn kernel_forward(k: &PointNetKernel, crops: &[&[[f32; 3]]], threads: usize) -> Vec<[f32; 2]> {
    let jobs: Vec<&[&[[f32; 3]]]> = crops.chunks(16).collect();
    let next = AtomicUsize::new(0);
    let work = || {
        let mut out = Vec::new();
        loop {
            let j = next.fetch_add(1, Ordering::Relaxed);
            let Some(c) = jobs.get(j) else {
                return out;
            };
            out.push((j, k.logits(c)));
        }
    };
    let mut parts: Vec<(usize, Vec<[f32; 2]>)> = std::thread::scope(|s| {
        let hs: Vec<_> = (0..threads).map(|_| s.spawn(work)).collect();
        hs.into_iter().flat_map(|h| h.join().unwrap()).collect()
    });
    parts.sort_by_key(|p| p.0);
    parts.into_iter().flat_map(|p| p.1).collect()
}

/// CPU seconds this process has used, all threads (Linux's `/proc/self/stat`, 100 ticks/s).
fn cpu_seconds() -> Option<f64> {
    let s = std::fs::read_to_string("/proc/self/stat").ok()?;
    let f: Vec<&str> = s[s.rfind(')')? + 1..].split_whitespace().collect();
    let tick = |i: usize| f.get(i)?.parse::<f64>().ok();
    Some((tick(11)? + tick(12)?) / 100.0)
}

/// Prints the kernel's GFLOP/s over a few forwards: per wall second, and per CPU second this
/// process got (the measure less disturbed by other jobs on the cores).
fn report_flops(name: &str, k: &PointNetKernel, crops: &[&[[f32; 3]]], threads: usize) {
    let flops = k.flops(crops.len(), crops[0].len());
    let reps = (40e9 / flops).ceil() as usize;
    let (t, c) = (std::time::Instant::now(), cpu_seconds());
    for _ in 0..reps {
        std::hint::black_box(kernel_forward(k, crops, threads));
    }
    let wall = t.elapsed().as_secs_f64();
    let cpu = cpu_seconds().zip(c).map_or(f64::NAN, |(b, a)| b - a);
    let g = flops * reps as f64 / 1e9;
    eprintln!(
        "{name}: {:.2} GFLOP a forward, {reps} forwards: {:.1} ms each, {:.1} GFLOP/s wall, \
         {:.1} GFLOP per CPU second ({threads} threads)",
        flops / 1e9,
        wall * 1e3 / reps as f64,
        g / wall,
        g / cpu
    );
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
            let Net::PointNet(p) = &net else {
                unreachable!("a PointNet")
            };
            let fast = p.folded().kernel();
            let slow = fast.portable();
            let scaled: Vec<[f32; 3]> = data
                .points
                .iter()
                .map(|q| q.map(|v| v * spec.input_scale))
                .collect();
            let crops: Vec<&[[f32; 3]]> = scaled.chunks_exact(NUM_POINTS).collect();
            let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
            let distinct: usize = crops.iter().map(|c| learn::infer::distinct(c).len()).sum();
            eprintln!(
                "{arch}_{preset}: {distinct} distinct points of {}",
                scaled.len()
            );
            for (k, name) in [
                (&fast, "kernel_forward"),
                (&slow, "kernel_forward_portable"),
            ] {
                report_flops(&format!("{arch}_{preset}/{name}"), k, &crops, threads);
                g.bench_function(format!("{arch}_{preset}/{name}"), |b| {
                    b.iter(|| kernel_forward(k, &crops, threads))
                });
            }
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
