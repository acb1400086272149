//! Ray–shape intersection kernels in a shape's local frame: analytic fast paths for cuboids,
//! balls, cylinders and convex polyhedra, parry's `cast_local_ray_and_get_normal` for
//! everything else.
//!
//! The ray direction is not normalised (it is the camera ray `(x, y, 1)` rotated into the
//! shape frame), so a time of impact is a depth along the optical axis. The analytic kernels
//! assume the ray origin lies outside the shape; [`Kernel::for_shape`] falls back to parry
//! where it does not.

use crate::math::Vec3;
use rapier3d::parry::math::Vector;
use rapier3d::parry::query::Ray;
use rapier3d::parry::shape::{ConvexPolyhedron, Shape, TypedShape};

/// One hit: depth along the optical axis and |cos| between the surface normal and the ray.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Hit {
    pub t: f32,
    pub cos: f32,
}

/// How one shape is intersected.
#[derive(Clone, Copy)]
pub(crate) enum Kernel<'a> {
    /// Axis-aligned box centred at the origin with these half extents; `faces[..n]` are the
    /// faces turned towards the ray origin as (axis, plane coordinate).
    Cuboid {
        half: Vec3,
        faces: [(usize, f32); 3],
        n: usize,
    },
    /// Ball centred at the origin, radius squared.
    Ball { r2: f32, r: f32 },
    /// Cylinder along the local y axis.
    Cylinder { half_height: f32, r: f32 },
    /// Convex polyhedron: the ray clipped by every face plane (parry's GJK ray cast lands up
    /// to a millimetre off a finely faceted hull).
    Convex(&'a ConvexPolyhedron),
    /// Anything else: parry's own ray cast (solid = false).
    Generic(&'a dyn Shape),
}

impl<'a> Kernel<'a> {
    /// Picks the kernel for `shape` seen from the local point `origin`.
    pub fn for_shape(shape: &'a dyn Shape, origin: &Vec3, fast: bool) -> Kernel<'a> {
        let kernel = match shape.as_typed_shape() {
            _ if !fast => return Kernel::Generic(shape),
            TypedShape::Cuboid(c) => {
                let half = Vec3::new(c.half_extents.x, c.half_extents.y, c.half_extents.z);
                let mut faces = [(0, 0.0); 3];
                let mut n = 0;
                for i in 0..3 {
                    if origin[i].abs() > half[i] {
                        faces[n] = (i, half[i].copysign(origin[i]));
                        n += 1;
                    }
                }
                Kernel::Cuboid { half, faces, n }
            }
            TypedShape::Ball(b) => Kernel::Ball {
                r2: b.radius * b.radius,
                r: b.radius,
            },
            TypedShape::Cylinder(c) => Kernel::Cylinder {
                half_height: c.half_height,
                r: c.radius,
            },
            TypedShape::ConvexPolyhedron(c) => Kernel::Convex(c),
            _ => return Kernel::Generic(shape),
        };
        if shape.contains_local_point(Vector::new(origin.x, origin.y, origin.z)) {
            Kernel::Generic(shape)
        } else {
            kernel
        }
    }

    /// First hit of the ray `o + t d` with `0 < t < t_max`, if any.
    #[inline]
    pub fn cast(&self, o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
        match *self {
            Kernel::Cuboid {
                ref half,
                ref faces,
                n,
            } => cuboid(half, &faces[..n], o, d, t_max),
            Kernel::Ball { r2, r } => ball(r2, r, o, d, t_max),
            Kernel::Cylinder { half_height, r } => cylinder(half_height, r, o, d, t_max),
            Kernel::Convex(c) => convex(c, o, d, t_max),
            Kernel::Generic(shape) => generic(shape, o, d, t_max),
        }
    }
}

/// Box seen from outside: a ray can only enter through a face turned towards its origin,
/// and crossing such a face's plane within the face is the entry point.
#[inline]
fn cuboid(h: &Vec3, faces: &[(usize, f32)], o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
    for &(i, plane) in faces {
        let (j, k) = ((i + 1) % 3, (i + 2) % 3);
        let t = (plane - o[i]) / d[i];
        if t > 0.0
            && t < t_max
            && (o[j] + t * d[j]).abs() <= h[j]
            && (o[k] + t * d[k]).abs() <= h[k]
        {
            return Some(Hit {
                t,
                cos: d[i].abs() / d.norm(),
            });
        }
    }
    None
}

/// Ball at the origin, using the cancellation-free form of the near root.
#[inline]
fn ball(r2: f32, r: f32, o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
    let b = o.dot(d);
    if b >= 0.0 {
        return None; // moving away from the centre while outside
    }
    let a = d.norm_squared();
    let c = o.norm_squared() - r2;
    let disc = b * b - a * c;
    if disc < 0.0 {
        return None;
    }
    let t = c / (-b + disc.sqrt());
    if !(t > 0.0 && t < t_max) {
        return None;
    }
    let p = o + d * t;
    Some(Hit {
        t,
        cos: (p.dot(d) / (r * d.norm())).abs().min(1.0),
    })
}

/// Cylinder along y: the side (if the origin is outside the infinite cylinder) and the cap
/// facing the origin.
#[inline]
fn cylinder(hh: f32, r: f32, o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
    let mut best: Option<Hit> = None;
    let mut t_best = t_max;
    let a = d.x * d.x + d.z * d.z;
    let b = o.x * d.x + o.z * d.z;
    let c = o.x * o.x + o.z * o.z - r * r;
    if c > 0.0 && b < 0.0 && a > 0.0 {
        let disc = b * b - a * c;
        if disc >= 0.0 {
            let t = c / (-b + disc.sqrt());
            let y = o.y + t * d.y;
            if t > 0.0 && t < t_best && y.abs() <= hh {
                let (px, pz) = (o.x + t * d.x, o.z + t * d.z);
                let cos = ((px * d.x + pz * d.z) / (r * d.norm())).abs().min(1.0);
                t_best = t;
                best = Some(Hit { t, cos });
            }
        }
    }
    let cap = if o.y > hh && d.y < 0.0 {
        Some(hh)
    } else if o.y < -hh && d.y > 0.0 {
        Some(-hh)
    } else {
        None
    };
    if let Some(yc) = cap {
        let t = (yc - o.y) / d.y;
        let (px, pz) = (o.x + t * d.x, o.z + t * d.z);
        if t > 0.0 && t < t_best && px * px + pz * pz <= r * r {
            best = Some(Hit {
                t,
                cos: d.y.abs() / d.norm(),
            });
        }
    }
    best
}

/// Convex polyhedron seen from outside: the entry is the last plane the ray enters through,
/// if that comes before the first plane it leaves through.
#[inline]
fn convex(c: &ConvexPolyhedron, o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
    let (pts, adj) = (c.points(), c.vertices_adj_to_face());
    let (mut t_in, mut t_out) = (f32::NEG_INFINITY, t_max);
    let mut n_in = Vec3::zeros();
    for f in c.faces() {
        let n = Vec3::new(f.normal.x, f.normal.y, f.normal.z);
        let p = pts[adj[f.first_vertex_or_edge as usize] as usize];
        let num = n.dot(&(Vec3::new(p.x, p.y, p.z) - o));
        let den = n.dot(d);
        if den < 0.0 {
            let t = num / den;
            if t > t_in {
                t_in = t;
                n_in = n;
            }
        } else if den > 0.0 {
            t_out = t_out.min(num / den);
        } else if num < 0.0 {
            return None;
        }
        if t_in > t_out {
            return None;
        }
    }
    if !(t_in > 0.0 && t_in < t_max) {
        return None;
    }
    let cos = (n_in.dot(d) / d.norm()).abs().min(1.0);
    Some(Hit { t: t_in, cos })
}

/// parry's ray cast; the normal comes back in the local frame.
#[inline]
fn generic(shape: &dyn Shape, o: &Vec3, d: &Vec3, t_max: f32) -> Option<Hit> {
    let ray = Ray::new(Vector::new(o.x, o.y, o.z), Vector::new(d.x, d.y, d.z));
    let hit = shape.cast_local_ray_and_get_normal(&ray, t_max, false)?;
    let t = hit.time_of_impact;
    if !(t > 0.0 && t < t_max) {
        return None;
    }
    let n = Vec3::new(hit.normal.x, hit.normal.y, hit.normal.z);
    let nn = n.norm();
    let cos = if nn > 0.0 {
        (n.dot(d) / (nn * d.norm())).abs().min(1.0)
    } else {
        0.0
    };
    Some(Hit { t, cos })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;
    use rapier3d::parry::shape::SharedShape;

    /// The convex kernel's hits lie on the hull (largest signed plane distance ≈ 0) with the
    /// point just before them outside, and its misses never pass through the inside.
    #[test]
    fn convex_kernel_is_exact() {
        let mut rng = Rng::new(5);
        let pts: Vec<Vector> = (0..300)
            .map(|_| {
                let v = Vector::new(rng.normal(), rng.normal(), rng.normal()).normalize();
                Vector::new(0.03 * v.x, 0.02 * v.y, 0.025 * v.z)
            })
            .collect();
        let hull = ConvexPolyhedron::from_convex_hull(&pts).expect("hull");
        let inside = |p: Vec3| -> f32 {
            let (pp, adj) = (hull.points(), hull.vertices_adj_to_face());
            hull.faces()
                .iter()
                .map(|f| {
                    let q = pp[adj[f.first_vertex_or_edge as usize] as usize];
                    Vec3::new(f.normal.x, f.normal.y, f.normal.z)
                        .dot(&(p - Vec3::new(q.x, q.y, q.z)))
                })
                .fold(f32::NEG_INFINITY, f32::max)
        };
        let mut hits = 0;
        for _ in 0..3000 {
            let o = Vec3::new(rng.range(-0.3, 0.3), rng.range(-0.3, 0.3), 0.2);
            let target = Vec3::new(
                rng.range(-0.04, 0.04),
                rng.range(-0.04, 0.04),
                rng.range(-0.04, 0.04),
            );
            let d = (target - o) * rng.range(0.5, 3.0);
            let k = Kernel::for_shape(&hull, &o, true);
            assert!(matches!(k, Kernel::Convex(_)));
            match k.cast(&o, &d, 10.0) {
                Some(h) => {
                    hits += 1;
                    let p = o + d * h.t;
                    assert!(
                        inside(p).abs() < 1e-5,
                        "hit {p:?} off the hull by {}",
                        inside(p)
                    );
                    assert!(
                        inside(o + d * (h.t - 1e-4 / d.norm())) > 0.0,
                        "not the first hit"
                    );
                    assert!(h.cos > 0.0 && h.cos <= 1.0);
                }
                None => {
                    for i in 0..400 {
                        let p = o + d * (i as f32 / 200.0);
                        assert!(inside(p) > -1e-5, "missed {p:?}, which is inside");
                    }
                }
            }
        }
        assert!(hits > 300, "only {hits} hits");
    }

    /// The analytic kernels' hits lie on the surface with nothing of the shape just before
    /// them, their misses pass outside the shape, and for cuboids and balls they agree with
    /// parry. parry 0.31's cylinder is a GJK ray cast whose hits can lie up to ~1 cm off the
    /// surface, so cylinders are only checked against the geometry.
    #[test]
    fn fast_paths_are_exact() {
        let shapes = [
            SharedShape::cuboid(0.03, 0.05, 0.02),
            SharedShape::ball(0.04),
            SharedShape::cylinder(0.04, 0.02),
        ];
        let mut rng = Rng::new(3);
        let at = |p: Vec3| Vector::new(p.x, p.y, p.z);
        for shape in &shapes {
            let name = shape.shape_type();
            let cyl = shape.as_cylinder();
            let mut hits = 0;
            for _ in 0..4000 {
                let o = Vec3::new(
                    rng.range(-0.3, 0.3),
                    rng.range(-0.3, 0.3),
                    rng.range(-0.3, 0.3),
                );
                let target = Vec3::new(
                    rng.range(-0.06, 0.06),
                    rng.range(-0.06, 0.06),
                    rng.range(-0.06, 0.06),
                );
                let d = (target - o) * rng.range(0.5, 3.0);
                let fast = Kernel::for_shape(&**shape, &o, true);
                if matches!(fast, Kernel::Generic(_)) {
                    continue;
                }
                let a = fast.cast(&o, &d, 10.0);
                let Some(a) = a else {
                    // A miss: no sample along the ray lies inside (beyond 0.2 mm of the surface).
                    for i in 0..400 {
                        let p = o + d * (i as f32 / 200.0);
                        let proj = shape.project_local_point(at(p), false);
                        let depth =
                            (Vec3::new(proj.point.x, proj.point.y, proj.point.z) - p).norm();
                        assert!(
                            !(proj.is_inside && depth > 2e-4),
                            "{name:?}: missed {p:?}, {depth} m inside"
                        );
                    }
                    continue;
                };
                hits += 1;
                let p = o + d * a.t;
                let proj = shape.project_local_point(at(p), false);
                let off = (Vec3::new(proj.point.x, proj.point.y, proj.point.z) - p).norm();
                assert!(off < 1e-5, "{name:?}: hit {p:?} is {off} m off the surface");
                assert!(
                    !shape.contains_local_point(at(o + d * (a.t - 1e-4 / d.norm()))),
                    "{name:?}: not the first hit"
                );
                if let Some(c) = cyl {
                    let n = if (p.y.abs() - c.half_height).abs() < 1e-6 {
                        Vec3::y()
                    } else {
                        Vec3::new(p.x, 0.0, p.z).normalize()
                    };
                    assert!(
                        (n.dot(&d).abs() / d.norm() - a.cos).abs() < 1e-4,
                        "{name:?}: cos {}",
                        a.cos
                    );
                    continue;
                }
                match Kernel::Generic(&**shape).cast(&o, &d, 10.0) {
                    Some(b) => {
                        assert!(
                            (a.t - b.t).abs() * d.norm() < 2e-5,
                            "{name:?}: t {} vs parry {}",
                            a.t,
                            b.t
                        );
                        assert!(
                            (a.cos - b.cos).abs() < 2e-3,
                            "{name:?}: cos {} vs parry {}",
                            a.cos,
                            b.cos
                        );
                    }
                    None => assert!(
                        a.cos < 0.05 || near_edge(shape, &p),
                        "{name:?}: parry misses {a:?}"
                    ),
                }
            }
            assert!(hits > 500, "only {hits} hits");
        }
    }

    fn near_edge(shape: &SharedShape, p: &Vec3) -> bool {
        let aabb = shape.compute_local_aabb();
        let close = (0..3)
            .filter(|&i| (p[i] - aabb.mins[i]).abs() < 1e-4 || (p[i] - aabb.maxs[i]).abs() < 1e-4)
            .count();
        close >= 2
    }

    #[test]
    fn inside_origin_falls_back_to_parry() {
        let s = SharedShape::cuboid(1.0, 1.0, 1.0);
        let k = Kernel::for_shape(&*s, &Vec3::zeros(), true);
        assert!(matches!(k, Kernel::Generic(_)));
        let hit = k
            .cast(&Vec3::zeros(), &Vec3::new(0.0, 0.0, 1.0), 10.0)
            .unwrap();
        assert!((hit.t - 1.0).abs() < 1e-6);
    }
}
