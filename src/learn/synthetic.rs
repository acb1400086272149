//! Synthetic, label-dependent crops for tests and benchmarks (no simulator needed).
//!
//! Each crop is two partial finger-facing surfaces in the grasp frame (x approach, y closing),
//! one on each side of the closing region. A good grasp has both surfaces nearly
//! perpendicular to the closing axis (tilt 0–12°, as force closure with a low μ wants); a bad
//! grasp has at least one strongly tilted surface (25–50°). Width, coverage, offsets and noise
//! vary, so a classifier has to look at the surface orientation.

use super::samples::Samples;
use crate::rng::Rng;

/// Half extents of the synthetic closing region (x, y, z) in metres.
const HALF: [f32; 3] = [0.025, 0.035, 0.01];

/// `n` crops of `num_points` points, labels alternating good/bad, spread over `scenes` scene
/// ids, with outward normals; the same seed gives the same crops.
pub fn grasp_crops(n: usize, num_points: usize, scenes: u32, seed: u64) -> Samples {
    let root = Rng::new(seed);
    let mut points = Vec::with_capacity(n * num_points);
    let mut normals = Vec::with_capacity(n * num_points);
    let mut labels = Vec::with_capacity(n);
    let mut scene_ids = Vec::with_capacity(n);
    for i in 0..n {
        let mut rng = root.fork(i as u64);
        let good = i % 2 == 0;
        labels.push(good as u8);
        scene_ids.push((rng.below(scenes.max(1) as usize)) as u32);
        let deg = std::f32::consts::PI / 180.0;
        let mut tilt = [rng.range(0.0, 12.0) * deg, rng.range(0.0, 12.0) * deg];
        if !good {
            let k = rng.below(2);
            tilt[k] = rng.range(25.0, 50.0) * deg;
            if rng.f32() < 0.3 {
                tilt[1 - k] = rng.range(25.0, 50.0) * deg;
            }
        }
        let half_width = rng.range(0.008, 0.03);
        // Each face: a plane through (0, ±half_width, dz) whose normal is ±y tilted about z
        // (and a little about x), covering a random part of the closing region.
        let faces: Vec<Face> = (0..2)
            .map(|side| {
                let s = if side == 0 { -1.0 } else { 1.0 };
                let a = tilt[side] * if rng.f32() < 0.5 { 1.0 } else { -1.0 };
                let b = rng.range(-5.0, 5.0) * deg;
                // Outward normal of the object surface points toward the finger on that side.
                let n = [-a.sin() * s, s * a.cos() * b.cos(), a.cos() * b.sin()];
                Face {
                    origin: [rng.range(-0.003, 0.003), s * half_width, 0.0],
                    normal: n,
                    x_range: {
                        let lo = rng.range(-HALF[0], 0.0);
                        let hi = rng.range(lo + 0.015, HALF[0] + 0.01).min(HALF[0]);
                        (lo, hi)
                    },
                }
            })
            .collect();
        let share = rng.range(0.35, 0.65);
        for _ in 0..num_points {
            let f = &faces[if rng.f32() < share { 0 } else { 1 }];
            let x = rng.range(f.x_range.0, f.x_range.1);
            let z = rng.range(-HALF[2], HALF[2]);
            // Solve the plane equation n·(p − o) = 0 for y.
            let ny = if f.normal[1].abs() < 1e-3 {
                1e-3
            } else {
                f.normal[1]
            };
            let y = f.origin[1]
                - (f.normal[0] * (x - f.origin[0]) + f.normal[2] * (z - f.origin[2])) / ny;
            let noise = 0.0005;
            points.push([
                x + noise * rng.normal(),
                (y + noise * rng.normal()).clamp(-HALF[1], HALF[1]),
                z + noise * rng.normal(),
            ]);
            normals.push(f.normal);
        }
    }
    Samples {
        num_points,
        points,
        labels,
        scenes: scene_ids,
        normals: Some(normals),
    }
}

struct Face {
    origin: [f32; 3],
    normal: [f32; 3],
    x_range: (f32, f32),
}
