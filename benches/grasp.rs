//! Grasp labelling throughput on one core, on a synthetic tabletop (a 0.4 m table patch and
//! five objects sampled every 2 mm with exact normals, ~100k points, like a TSDF cloud):
//!
//! - `candidates`: GPD-style candidate sampling, per surface point sampled (each gives up to
//!   8 hands; the candidates per second are printed once, on one thread and on all), and the
//!   planner's batch of 150 surface points on all cores;
//! - `label`: force-closure labelling of one candidate (finger closing on the cloud + μ
//!   ladder), the goal being ≥ 20,000 grasps/s;
//! - `crop`: one closing-region crop of a 640×480-like single view, resampled to 1024 points;
//! - `group into objects`: the planner's lever term groups the objects' points, once a plan.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use ssgrasp::grasp::crop::{crop, CropConfig};
use ssgrasp::grasp::surface::{sample_box, sample_cylinder, sample_sphere};
use ssgrasp::grasp::{Candidate, CandidateConfig, CandidateSampler, Cloud, Labeller};
use ssgrasp::math::{Iso3, Pt3, Vec3};
use ssgrasp::plan::Objects;
use ssgrasp::rng::Rng;
use ssgrasp::robot::GripperGeometry;
use std::hint::black_box;

fn scene() -> (Vec<Pt3>, Vec<Vec3>, usize) {
    let s = 0.002;
    let (mut p, mut n) = (Vec::new(), Vec::new());
    let mut add = |(a, b): (Vec<Pt3>, Vec<Vec3>)| {
        p.extend(a);
        n.extend(b);
    };
    add(sample_box(
        &Iso3::new(Vec3::new(0.45, -0.08, 0.03), Vec3::new(0.0, 0.0, 0.5)),
        &Vec3::new(0.02, 0.03, 0.03),
        s,
    ));
    add(sample_box(
        &Iso3::new(Vec3::new(0.58, 0.08, 0.015), Vec3::new(0.0, 0.0, -0.3)),
        &Vec3::new(0.05, 0.025, 0.015),
        s,
    ));
    add(sample_cylinder(
        &Iso3::new(
            Vec3::new(0.5, 0.06, 0.02),
            Vec3::new(std::f32::consts::FRAC_PI_2, 0.0, 0.0),
        ),
        0.02,
        0.045,
        s,
    ));
    add(sample_cylinder(
        &Iso3::translation(0.42, 0.05, 0.05),
        0.015,
        0.05,
        s,
    ));
    add(sample_sphere(&Pt3::new(0.6, -0.06, 0.025), 0.025, s));
    let objects = p.len();
    // The table patch (only its points above the clearance matter to the sampler).
    for i in 0..200 {
        for j in 0..200 {
            p.push(Pt3::new(0.3 + s * i as f32, -0.2 + s * j as f32, 0.0));
            n.push(Vec3::z());
        }
    }
    (p, n, objects)
}

fn bench(c: &mut Criterion) {
    let (p, n, objects) = scene();
    let cloud = Cloud::new(&p, &n).unwrap();
    let g = GripperGeometry::default();
    let sampler = CandidateSampler::new(&cloud, g, CandidateConfig::default(), Some(0.0)).unwrap();
    let (op, on) = (&p[..objects], &n[..objects]);

    // Candidates per second, once, for the record: on one thread and on all cores.
    let mut cands = Vec::new();
    for threads in [1, 0] {
        let sampler = match threads {
            0 => sampler.clone(),
            n => sampler.clone().with_threads(n),
        };
        let t = std::time::Instant::now();
        let (cs, stats) = sampler.sample(op, on, 2000, &mut Rng::new(1));
        let dt = t.elapsed().as_secs_f64();
        eprintln!(
            "grasp bench ({}): {} points; {} surface points → {} candidates in {dt:.3} s: {:.0} candidates/s, {:.0} samples/s",
            if threads == 1 { "1 thread" } else { "all threads" },
            p.len(),
            stats.samples,
            cs.len(),
            cs.len() as f64 / dt,
            stats.samples as f64 / dt
        );
        cands = cs;
    }

    let mut group = c.benchmark_group("grasp");
    group.throughput(Throughput::Elements(1));
    let mut rng = Rng::new(2);
    group.bench_function("candidates (per surface point)", |b| {
        let mut out: Vec<Candidate> = Vec::new();
        let mut st = Default::default();
        b.iter(|| {
            out.clear();
            let i = rng.below(op.len());
            sampler.candidates_at(&op[i], &on[i], &mut out, &mut st);
            black_box(out.len())
        })
    });

    // The planner's batch: 150 surface points on all cores.
    let mut seed = 0;
    group.throughput(Throughput::Elements(150));
    group.bench_function("candidates (150 surface points, all threads)", |b| {
        b.iter(|| {
            seed += 1;
            black_box(sampler.sample(op, on, 150, &mut Rng::new(seed)).0.len())
        })
    });
    group.throughput(Throughput::Elements(1));

    let lab = Labeller::default();
    let mut k = 0;
    group.bench_function("label (contacts + mu ladder)", |b| {
        b.iter(|| {
            k = (k + 1) % cands.len();
            black_box(lab.evaluate(&cloud, &cands[k].pose).score)
        })
    });

    // A single view: the front half of the objects (normal facing the camera) at ~1 mm.
    let cam = Pt3::new(0.5, -0.5, 0.5);
    let view: Vec<Pt3> = p
        .iter()
        .zip(&n)
        .filter(|(q, nn)| nn.dot(&(cam - *q)) > 0.0)
        .map(|(q, _)| *q)
        .collect();
    let view = Cloud::new(&view, &[]).unwrap();
    let cfg = CropConfig::default();
    let mut rng = Rng::new(3);
    group.bench_function("crop (1024 points)", |b| {
        b.iter(|| {
            k = (k + 1) % cands.len();
            black_box(crop(&view, &cands[k].pose, &g, &cfg, &mut rng).map(|c| c.found))
        })
    });

    // The planner's lever term: the objects' points grouped into objects, once a plan.
    let above = Cloud::new(op, on).unwrap();
    group.bench_function("group into objects (lever)", |b| {
        b.iter(|| black_box(Objects::group(&above, 0.004).len()))
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
