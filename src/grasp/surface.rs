//! Points and exact outward normals sampled on known surfaces: analytic spheres, boxes and
//! cylinders (tests, benchmarks) and the library's object shapes (the true geometry of a
//! simulated scene, for measuring label quality).

use crate::math::{Iso3, Pt3, Vec3};
use crate::object::ObjectShape;
use crate::rng::Rng;
use std::f32::consts::{PI, TAU};

/// A sampled surface: points and their outward unit normals, index for index.
pub type SurfaceSamples = (Vec<Pt3>, Vec<Vec3>);

/// About `4πr²/spacing²` points on a sphere (Fibonacci lattice), normals radial.
pub fn sample_sphere(centre: &Pt3, radius: f32, spacing: f32) -> SurfaceSamples {
    let n = ((4.0 * PI * radius * radius) / (spacing * spacing))
        .ceil()
        .max(8.0) as usize;
    let golden = PI * (3.0 - 5f32.sqrt());
    let mut pts = Vec::with_capacity(n);
    let mut ns = Vec::with_capacity(n);
    for i in 0..n {
        let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
        let r = (1.0 - z * z).max(0.0).sqrt();
        let th = golden * i as f32;
        let d = Vec3::new(r * th.cos(), r * th.sin(), z);
        pts.push(centre + d * radius);
        ns.push(d);
    }
    (pts, ns)
}

/// A grid of spacing `spacing` on each face of a box of half extents `half` at `pose`.
pub fn sample_box(pose: &Iso3, half: &Vec3, spacing: f32) -> SurfaceSamples {
    let (mut pts, mut ns) = (Vec::new(), Vec::new());
    for ax in 0..3 {
        let (u, v) = ((ax + 1) % 3, (ax + 2) % 3);
        let nu = ((2.0 * half[u] / spacing).round() as usize).max(1);
        let nv = ((2.0 * half[v] / spacing).round() as usize).max(1);
        for sign in [-1.0f32, 1.0] {
            for i in 0..nu {
                for j in 0..nv {
                    let mut p = Vec3::zeros();
                    p[ax] = sign * half[ax];
                    p[u] = -half[u] + 2.0 * half[u] * (i as f32 + 0.5) / nu as f32;
                    p[v] = -half[v] + 2.0 * half[v] * (j as f32 + 0.5) / nv as f32;
                    let mut n = Vec3::zeros();
                    n[ax] = sign;
                    pts.push(pose * Pt3::from(p));
                    ns.push(pose.rotation * n);
                }
            }
        }
    }
    (pts, ns)
}

/// The side and both caps of a cylinder (axis z of `pose`, centred) at about `spacing`.
pub fn sample_cylinder(pose: &Iso3, radius: f32, half_height: f32, spacing: f32) -> SurfaceSamples {
    let (mut pts, mut ns) = (Vec::new(), Vec::new());
    let mut push = |p: Vec3, n: Vec3| {
        pts.push(pose * Pt3::from(p));
        ns.push(pose.rotation * n);
    };
    let around = ((TAU * radius / spacing).round() as usize).max(8);
    let along = ((2.0 * half_height / spacing).round() as usize).max(1);
    for i in 0..around {
        let a = TAU * (i as f32 + 0.5) / around as f32;
        let d = Vec3::new(a.cos(), a.sin(), 0.0);
        for j in 0..along {
            let z = -half_height + 2.0 * half_height * (j as f32 + 0.5) / along as f32;
            push(d * radius + Vec3::z() * z, d);
        }
    }
    let rings = ((radius / spacing).round() as usize).max(1);
    for sign in [-1.0f32, 1.0] {
        for k in 0..rings {
            let r = radius * (k as f32 + 0.5) / rings as f32;
            let m = ((TAU * r / spacing).round() as usize).max(4);
            for i in 0..m {
                let a = TAU * (i as f32 + 0.5) / m as f32;
                push(
                    Vec3::new(r * a.cos(), r * a.sin(), sign * half_height),
                    Vec3::z() * sign,
                );
            }
        }
    }
    (pts, ns)
}

/// About `area/spacing²` points on an object's true surface at `pose`: uniform on the surface
/// mesh, then moved to the closest point of the true surface, with its exact normal.
pub fn sample_object(
    shape: &ObjectShape,
    pose: &Iso3,
    spacing: f32,
    rng: &mut Rng,
) -> SurfaceSamples {
    let mesh = shape.mesh();
    let v = |i: u32| Vec3::from(mesh.vertices[i as usize]);
    let areas: Vec<f32> = mesh
        .triangles
        .iter()
        .map(|t| 0.5 * (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0]))).norm())
        .collect();
    let total: f32 = areas.iter().sum();
    let n = (total / (spacing * spacing)).ceil() as usize;
    let mut cdf = Vec::with_capacity(areas.len());
    let mut acc = 0.0f64;
    for a in &areas {
        acc += *a as f64;
        cdf.push(acc);
    }
    let (mut pts, mut ns) = (Vec::with_capacity(n), Vec::with_capacity(n));
    for _ in 0..n {
        let x = rng.f64() * acc;
        let ti = cdf.partition_point(|&c| c < x).min(cdf.len() - 1);
        let t = mesh.triangles[ti];
        let (mut a, mut b) = (rng.f32(), rng.f32());
        if a + b > 1.0 {
            a = 1.0 - a;
            b = 1.0 - b;
        }
        let p = v(t[0]) + (v(t[1]) - v(t[0])) * a + (v(t[2]) - v(t[0])) * b;
        let q = shape.local_surface_query(&Pt3::from(p));
        pts.push(pose * q.closest);
        ns.push(pose.rotation * q.normal);
    }
    (pts, ns)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn samples_lie_on_their_surfaces() {
        let (p, n) = sample_sphere(&Pt3::new(0.1, 0.0, 0.0), 0.03, 0.002);
        assert!(p.len() > 2000);
        for (p, n) in p.iter().zip(&n) {
            assert!(((p - Pt3::new(0.1, 0.0, 0.0)).norm() - 0.03).abs() < 1e-6);
            assert!((n.norm() - 1.0).abs() < 1e-5);
        }
        let pose = Iso3::new(Vec3::new(0.0, 0.0, 0.1), Vec3::new(0.3, 0.2, 0.1));
        let (p, n) = sample_box(&pose, &Vec3::new(0.02, 0.03, 0.01), 0.002);
        for (p, n) in p.iter().zip(&n) {
            let l = pose.inverse_transform_point(p);
            let ln = pose.inverse_transform_vector(n);
            let i = ln.iamax();
            assert!((l[i].abs() - [0.02, 0.03, 0.01][i]).abs() < 1e-5);
            assert!(l[i] * ln[i] > 0.0);
        }
        let (p, n) = sample_cylinder(&pose, 0.02, 0.04, 0.002);
        for (p, n) in p.iter().zip(&n) {
            let l = pose.inverse_transform_point(p);
            let ln = pose.inverse_transform_vector(n);
            if ln.z.abs() > 0.5 {
                assert!((l.z.abs() - 0.04).abs() < 1e-5);
            } else {
                assert!(((l.x * l.x + l.y * l.y).sqrt() - 0.02).abs() < 1e-5);
            }
        }
    }
}
