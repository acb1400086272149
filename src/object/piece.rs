//! Convex pieces: the primitives every object shape is built from, their signed distance and
//! tessellation, and the pieces of each [`ShapeSpec`].

use super::spec::{rotation_from_rpy_deg, ShapeSpec};
use crate::math::{Iso3, Vec3};
use nalgebra::{Translation3, UnitQuaternion};
use parry::math::Vector as PVec;
use parry::shape::SharedShape;
use rapier3d::parry;
use std::f32::consts::{FRAC_PI_2, PI, TAU};

/// Segments around the axis of tessellated round pieces (balls, cylinders, capsules).
pub(super) const SEGMENTS: usize = 48;
/// Latitude rings of a tessellated half sphere.
pub(super) const HALF_RINGS: usize = 12;

/// The primitive geometry of one convex piece in its own frame (axes along y, as parry's).
#[derive(Clone, Debug)]
pub(super) enum PieceKind {
    Ball {
        r: f32,
    },
    Cuboid {
        h: Vec3,
    },
    Cylinder {
        r: f32,
        hh: f32,
    },
    Capsule {
        r: f32,
        hh: f32,
    },
    Convex {
        planes: Vec<(Vec3, f32)>,
        verts: Vec<Vec3>,
        tris: Vec<[u32; 3]>,
    },
}

/// One convex piece: geometry, pose in the object frame, parry shape in the piece frame.
#[derive(Clone)]
pub(super) struct Piece {
    pub(super) pose: Iso3,
    pub(super) kind: PieceKind,
    pub(super) shape: SharedShape,
}

pub(super) fn pv(v: &Vec3) -> PVec {
    PVec::new(v.x, v.y, v.z)
}

pub(super) fn nv(v: PVec) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

pub(super) fn radial(x: f32, z: f32) -> (f32, Vec3) {
    let l = (x * x + z * z).sqrt();
    if l > 1e-12 {
        (l, Vec3::new(x / l, 0.0, z / l))
    } else {
        (l, Vec3::x())
    }
}

/// The collider of convex pieces: the piece itself when there is one at the object's origin,
/// else their compound.
pub fn collider_of(pieces: &[Piece]) -> SharedShape {
    if pieces.len() == 1 && pieces[0].pose == Iso3::identity() {
        return pieces[0].shape.clone();
    }
    SharedShape::compound(
        pieces
            .iter()
            .map(|p| (p.pose.into(), p.shape.clone()))
            .collect(),
    )
}

impl Piece {
    pub(super) fn new(pose: Iso3, kind: PieceKind) -> std::result::Result<Self, String> {
        let shape = match &kind {
            PieceKind::Ball { r } => SharedShape::ball(*r),
            PieceKind::Cuboid { h } => SharedShape::cuboid(h.x, h.y, h.z),
            PieceKind::Cylinder { r, hh } => SharedShape::cylinder(*hh, *r),
            PieceKind::Capsule { r, hh } => SharedShape::capsule_y(*hh, *r),
            PieceKind::Convex { verts, .. } => {
                let pts: Vec<PVec> = verts.iter().map(pv).collect();
                SharedShape::convex_hull(&pts)
                    .ok_or("convex hull of the points failed (degenerate input?)")?
            }
        };
        Ok(Piece { pose, kind, shape })
    }

    /// A convex polyhedron piece from points (hull computed here).
    pub(super) fn convex(pose: Iso3, points: &[Vec3]) -> std::result::Result<Self, String> {
        if points.len() < 4 {
            return Err(format!(
                "a convex hull needs at least 4 points, got {}",
                points.len()
            ));
        }
        let pts: Vec<PVec> = points.iter().map(pv).collect();
        let (hv, ht) = parry::transformation::try_convex_hull(&pts)
            .map_err(|e| format!("convex hull failed: {e:?}"))?;
        let verts: Vec<Vec3> = hv.into_iter().map(nv).collect();
        if verts.len() < 4 || ht.len() < 4 {
            return Err("the points are coplanar: their convex hull has no volume".into());
        }
        let center = verts.iter().fold(Vec3::zeros(), |a, v| a + v) / verts.len() as f32;
        let mut tris = Vec::with_capacity(ht.len());
        let mut planes = Vec::with_capacity(ht.len());
        for t in ht {
            let (a, b, c) = (
                verts[t[0] as usize],
                verts[t[1] as usize],
                verts[t[2] as usize],
            );
            let n = (b - a).cross(&(c - a));
            let len = n.norm();
            if len < 1e-14 {
                continue;
            }
            let mut n = n / len;
            let mut t = t;
            if n.dot(&((a + b + c) / 3.0 - center)) < 0.0 {
                n = -n;
                t.swap(1, 2);
            }
            planes.push((n, n.dot(&a)));
            tris.push(t);
        }
        let vol: f32 = tris
            .iter()
            .map(|t| {
                verts[t[0] as usize].dot(&verts[t[1] as usize].cross(&verts[t[2] as usize])) / 6.0
            })
            .sum();
        if vol < 1e-12 {
            return Err("the points' convex hull has no volume".into());
        }
        Piece::new(
            pose,
            PieceKind::Convex {
                planes,
                verts,
                tris,
            },
        )
    }

    /// Signed distance and outward normal in the piece frame.
    pub(super) fn local_sdf(&self, p: &Vec3) -> (f32, Vec3) {
        match &self.kind {
            PieceKind::Ball { r } => {
                let l = p.norm();
                let n = if l > 1e-12 { p / l } else { Vec3::z() };
                (l - r, n)
            }
            PieceKind::Cuboid { h } => {
                let q = p.abs() - h;
                let sign = Vec3::new(p.x.signum(), p.y.signum(), p.z.signum());
                let out = q.map(|v| v.max(0.0));
                let lo = out.norm();
                if lo > 0.0 {
                    (lo, out.component_mul(&sign) / lo)
                } else {
                    let i = q.imax();
                    let mut n = Vec3::zeros();
                    n[i] = sign[i];
                    (q[i], n)
                }
            }
            PieceKind::Cylinder { r, hh } => {
                let (l, rad) = radial(p.x, p.z);
                let (dr, dy) = (l - r, p.y.abs() - hh);
                let ny = Vec3::new(0.0, p.y.signum(), 0.0);
                if dr > 0.0 && dy > 0.0 {
                    let d = (dr * dr + dy * dy).sqrt();
                    (d, (rad * dr + ny * dy) / d)
                } else if dr > dy {
                    (dr, rad)
                } else {
                    (dy, ny)
                }
            }
            PieceKind::Capsule { r, hh } => {
                let c = Vec3::new(0.0, p.y.clamp(-hh, *hh), 0.0);
                let v = p - c;
                let l = v.norm();
                let n = if l > 1e-12 { v / l } else { radial(p.x, p.z).1 };
                (l - r, n)
            }
            PieceKind::Convex {
                planes,
                verts,
                tris,
            } => {
                let (mut best, mut bn) = (f32::NEG_INFINITY, Vec3::z());
                for (n, d) in planes {
                    let s = n.dot(p) - d;
                    if s > best {
                        best = s;
                        bn = *n;
                    }
                }
                if best <= 0.0 {
                    return (best, bn);
                }
                // Outside: the closest point lies on a face that faces the point. (Exact; parry
                // 0.31's GJK point projection was seen to miss by millimetres here.)
                let mut q = p - bn * best;
                let mut d2 = f32::INFINITY;
                for (t, (n, d)) in tris.iter().zip(planes) {
                    if n.dot(p) - d < -1e-6 {
                        continue;
                    }
                    let c = closest_on_triangle(
                        p,
                        &verts[t[0] as usize],
                        &verts[t[1] as usize],
                        &verts[t[2] as usize],
                    );
                    let e = (p - c).norm_squared();
                    if e < d2 {
                        d2 = e;
                        q = c;
                    }
                }
                let d = (p - q).norm();
                if d > 1e-7 {
                    (d, (p - q) / d)
                } else {
                    (best, bn)
                }
            }
        }
    }

    /// A cheap lower bound of the signed distance in the object frame (exact for the round
    /// pieces and cuboids, the farthest face plane for polyhedra).
    pub(super) fn sdf_bound(&self, p: &Vec3) -> f32 {
        match &self.kind {
            PieceKind::Convex { planes, .. } => {
                let local = self
                    .pose
                    .inverse_transform_vector(&(p - self.pose.translation.vector));
                planes
                    .iter()
                    .map(|(n, d)| n.dot(&local) - d)
                    .fold(f32::NEG_INFINITY, f32::max)
            }
            _ => self.sdf(p).0,
        }
    }

    /// Signed distance and outward normal in the object frame.
    pub(super) fn sdf(&self, p: &Vec3) -> (f32, Vec3) {
        let local = self
            .pose
            .inverse_transform_vector(&(p - self.pose.translation.vector));
        let (d, n) = self.local_sdf(&local);
        (d, self.pose.rotation * n)
    }

    /// Triangles in the piece frame (outward) and the largest distance between the mesh and
    /// the true surface.
    pub(super) fn local_mesh(&self) -> (Vec<Vec3>, Vec<[u32; 3]>, f32) {
        let sag = |r: f32| r * (1.0 - (PI / SEGMENTS as f32).cos());
        match &self.kind {
            PieceKind::Ball { r } => {
                let prof: Vec<(f32, f32)> = (0..=2 * HALF_RINGS)
                    .map(|i| {
                        let t = PI * i as f32 / (2 * HALF_RINGS) as f32;
                        (r * t.sin(), -r * t.cos())
                    })
                    .collect();
                let (v, t) = lathe(&prof);
                (v, t, sag(*r))
            }
            PieceKind::Cuboid { h } => {
                let v: Vec<Vec3> = (0..8)
                    .map(|i| {
                        Vec3::new(
                            if i & 1 == 0 { -h.x } else { h.x },
                            if i & 2 == 0 { -h.y } else { h.y },
                            if i & 4 == 0 { -h.z } else { h.z },
                        )
                    })
                    .collect();
                let quads = [
                    [0, 2, 6, 4],
                    [1, 5, 7, 3],
                    [0, 4, 5, 1],
                    [2, 3, 7, 6],
                    [0, 1, 3, 2],
                    [4, 6, 7, 5],
                ];
                let mut t = Vec::new();
                for q in quads {
                    t.push([q[0], q[1], q[2]]);
                    t.push([q[0], q[2], q[3]]);
                }
                let t = orient_outward(&v, t, &Vec3::zeros());
                (v, t, 0.0)
            }
            PieceKind::Cylinder { r, hh } => {
                let prof = [(0.0, -hh), (*r, -hh), (*r, *hh), (0.0, *hh)];
                let (v, t) = lathe(&prof);
                (v, t, sag(*r))
            }
            PieceKind::Capsule { r, hh } => {
                let mut prof = Vec::new();
                for i in 0..=HALF_RINGS {
                    let t = FRAC_PI_2 * i as f32 / HALF_RINGS as f32;
                    prof.push((r * t.sin(), -hh - r * t.cos()));
                }
                for i in 0..=HALF_RINGS {
                    let t = FRAC_PI_2 * i as f32 / HALF_RINGS as f32;
                    prof.push((r * t.cos(), hh + r * t.sin()));
                }
                let (v, t) = lathe(&prof);
                (v, t, sag(*r))
            }
            PieceKind::Convex { verts, tris, .. } => (verts.clone(), tris.clone(), 0.0),
        }
    }

    pub(super) fn volume(&self) -> f32 {
        self.shape.mass_properties(1.0).mass()
    }
}

/// The point of triangle `abc` closest to `p` (Ericson, Real-Time Collision Detection 5.1.5).
pub(super) fn closest_on_triangle(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> Vec3 {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(&ap), ac.dot(&ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return *a;
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(&bp), ac.dot(&bp));
    if d3 >= 0.0 && d4 <= d3 {
        return *b;
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        return a + ab * (d1 / (d1 - d3));
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(&cp), ac.dot(&cp));
    if d6 >= 0.0 && d5 <= d6 {
        return *c;
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        return a + ac * (d2 / (d2 - d6));
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        return b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)));
    }
    let denom = 1.0 / (va + vb + vc);
    a + ab * (vb * denom) + ac * (vc * denom)
}

/// Surface of revolution about y from a profile of (radius, y) points, bottom to top; points
/// with radius 0 become poles.
pub(super) fn lathe(profile: &[(f32, f32)]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let mut verts = Vec::new();
    let mut rings: Vec<Vec<u32>> = Vec::new();
    for &(r, y) in profile {
        if r.abs() < 1e-9 {
            verts.push(Vec3::new(0.0, y, 0.0));
            rings.push(vec![(verts.len() - 1) as u32]);
        } else {
            let start = verts.len() as u32;
            for s in 0..SEGMENTS {
                let a = TAU * s as f32 / SEGMENTS as f32;
                verts.push(Vec3::new(r * a.cos(), y, r * a.sin()));
            }
            rings.push((start..start + SEGMENTS as u32).collect());
        }
    }
    let mut tris = Vec::new();
    for w in rings.windows(2) {
        let (a, b) = (&w[0], &w[1]);
        match (a.len(), b.len()) {
            (1, 1) => {}
            (1, _) => (0..SEGMENTS).for_each(|s| tris.push([a[0], b[s], b[(s + 1) % SEGMENTS]])),
            (_, 1) => (0..SEGMENTS).for_each(|s| tris.push([a[s], a[(s + 1) % SEGMENTS], b[0]])),
            _ => {
                for s in 0..SEGMENTS {
                    let s1 = (s + 1) % SEGMENTS;
                    tris.push([a[s], a[s1], b[s1]]);
                    tris.push([a[s], b[s1], b[s]]);
                }
            }
        }
    }
    let tris = orient_outward(&verts, tris, &Vec3::zeros());
    (verts, tris)
}

/// Orients triangles of a convex surface so their normals point away from `center`.
pub(super) fn orient_outward(v: &[Vec3], tris: Vec<[u32; 3]>, center: &Vec3) -> Vec<[u32; 3]> {
    tris.into_iter()
        .filter_map(|mut t| {
            let (a, b, c) = (v[t[0] as usize], v[t[1] as usize], v[t[2] as usize]);
            let n = (b - a).cross(&(c - a));
            if n.norm() < 1e-14 {
                return None;
            }
            if n.dot(&((a + b + c) / 3.0 - center)) < 0.0 {
                t.swap(1, 2);
            }
            Some(t)
        })
        .collect()
}

pub(super) fn iso(position: [f32; 3], rot: UnitQuaternion<f32>) -> Iso3 {
    Iso3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        rot,
    )
}

/// Points on an ellipsoid (UV sampling, including the axis end points).
pub(super) fn ellipsoid_points(radii: [f32; 3], rings: usize, segments: usize) -> Vec<Vec3> {
    let mut pts = vec![
        Vec3::new(0.0, 0.0, -radii[2]),
        Vec3::new(0.0, 0.0, radii[2]),
    ];
    for i in 1..rings {
        let t = PI * i as f32 / rings as f32;
        for s in 0..segments {
            let a = TAU * s as f32 / segments as f32;
            pts.push(Vec3::new(
                radii[0] * t.sin() * a.cos(),
                radii[1] * t.sin() * a.sin(),
                -radii[2] * t.cos(),
            ));
        }
    }
    pts
}

pub(super) fn positive(what: &str, v: f32) -> std::result::Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "{what} must be a positive number of metres, got {v}"
        ))
    }
}

pub(super) fn finite3(what: &str, v: &[f32]) -> std::result::Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} has a NaN or infinite entry: {v:?}"))
    }
}

impl ShapeSpec {
    /// The convex pieces of this shape, posed in its frame; errors name the offending field.
    pub(super) fn pieces(&self) -> std::result::Result<Vec<Piece>, String> {
        let up = UnitQuaternion::from_axis_angle(&Vec3::x_axis(), FRAC_PI_2); // piece y → object z
        Ok(match self {
            ShapeSpec::Ball { radius } => {
                positive("shape.radius", *radius)?;
                vec![Piece::new(
                    Iso3::identity(),
                    PieceKind::Ball { r: *radius },
                )?]
            }
            ShapeSpec::Cuboid { size } => {
                for (i, s) in size.iter().enumerate() {
                    positive(&format!("shape.size[{i}]"), *s)?;
                }
                let h = Vec3::new(size[0], size[1], size[2]) * 0.5;
                vec![Piece::new(Iso3::identity(), PieceKind::Cuboid { h })?]
            }
            ShapeSpec::Cylinder { radius, height } => {
                positive("shape.radius", *radius)?;
                positive("shape.height", *height)?;
                let pose = Iso3::from_parts(Translation3::identity(), up);
                vec![Piece::new(
                    pose,
                    PieceKind::Cylinder {
                        r: *radius,
                        hh: height * 0.5,
                    },
                )?]
            }
            ShapeSpec::Capsule { radius, length } => {
                positive("shape.radius", *radius)?;
                positive("shape.length", *length)?;
                if *length < 2.0 * radius {
                    return Err(format!(
                        "shape.length ({length}) must be at least 2 × shape.radius ({radius})"
                    ));
                }
                let pose = Iso3::from_parts(Translation3::identity(), up);
                vec![Piece::new(
                    pose,
                    PieceKind::Capsule {
                        r: *radius,
                        hh: length * 0.5 - radius,
                    },
                )?]
            }
            ShapeSpec::Ellipsoid { radii } => {
                for (i, r) in radii.iter().enumerate() {
                    positive(&format!("shape.radii[{i}]"), *r)?;
                }
                vec![Piece::convex(
                    Iso3::identity(),
                    &ellipsoid_points(*radii, 14, 28),
                )?]
            }
            ShapeSpec::ConvexHull { points } => {
                for (i, p) in points.iter().enumerate() {
                    finite3(&format!("shape.points[{i}]"), p)?;
                }
                let pts: Vec<Vec3> = points.iter().map(|p| Vec3::new(p[0], p[1], p[2])).collect();
                vec![Piece::convex(Iso3::identity(), &pts)
                    .map_err(|e| format!("shape.points: {e}"))?]
            }
            ShapeSpec::BallHull { balls } => {
                if balls.is_empty() {
                    return Err("shape.balls must list at least one [x, y, z, radius]".into());
                }
                let mut pts = Vec::new();
                for (i, b) in balls.iter().enumerate() {
                    finite3(&format!("shape.balls[{i}]"), b)?;
                    positive(&format!("shape.balls[{i}] radius"), b[3])?;
                    let c = Vec3::new(b[0], b[1], b[2]);
                    pts.extend(
                        ellipsoid_points([b[3]; 3], 14, 28)
                            .into_iter()
                            .map(|p| p + c),
                    );
                }
                vec![Piece::convex(Iso3::identity(), &pts)?]
            }
            ShapeSpec::StarPrism {
                points,
                outer_radius,
                inner_radius,
                length,
                taper,
            } => {
                if !(3..=12).contains(points) {
                    return Err(format!("shape.points must be 3 to 12, got {points}"));
                }
                positive("shape.outer_radius", *outer_radius)?;
                positive("shape.inner_radius", *inner_radius)?;
                positive("shape.length", *length)?;
                if inner_radius >= outer_radius {
                    return Err(format!("shape.inner_radius ({inner_radius}) must be below shape.outer_radius ({outer_radius})"));
                }
                if !(taper.is_finite() && *taper > 0.0 && *taper <= 1.0) {
                    return Err(format!("shape.taper must be in (0, 1], got {taper}"));
                }
                star_pieces(
                    *points as usize,
                    *outer_radius,
                    *inner_radius,
                    *length,
                    *taper,
                )?
            }
            ShapeSpec::Torus {
                major_radius,
                minor_radius,
            } => {
                positive("shape.major_radius", *major_radius)?;
                positive("shape.minor_radius", *minor_radius)?;
                if minor_radius >= major_radius {
                    return Err(format!(
                        "shape.minor_radius ({minor_radius}) must be below shape.major_radius ({major_radius})"
                    ));
                }
                torus_pieces(*major_radius, *minor_radius, 24, 16)?
            }
            ShapeSpec::Mesh { .. } | ShapeSpec::Urdf { .. } => {
                return Err("shape.type: a mesh or URDF object cannot be a compound part".into())
            }
            ShapeSpec::Compound { parts } => {
                if parts.is_empty() {
                    return Err("shape.parts must list at least one part".into());
                }
                let mut out = Vec::new();
                for (i, part) in parts.iter().enumerate() {
                    finite3(&format!("shape.parts[{i}].position"), &part.position)?;
                    finite3(&format!("shape.parts[{i}].rpy_deg"), &part.rpy_deg)?;
                    let t = iso(part.position, rotation_from_rpy_deg(part.rpy_deg));
                    let sub = part
                        .shape
                        .pieces()
                        .map_err(|e| match e.strip_prefix("shape.") {
                            Some(rest) => format!("shape.parts[{i}].{rest}"),
                            None => format!("shape.parts[{i}]: {e}"),
                        })?;
                    out.extend(sub.into_iter().map(|mut p| {
                        p.pose = t * p.pose;
                        p
                    }));
                }
                out
            }
        })
    }
}

/// A star prism as one convex kite piece per star point, with a parabolic taper profile.
pub(super) fn star_pieces(
    n: usize,
    ro: f32,
    ri: f32,
    len: f32,
    taper: f32,
) -> std::result::Result<Vec<Piece>, String> {
    let levels: Vec<(f32, f32)> = if taper >= 1.0 {
        vec![(-len * 0.5, 1.0), (len * 0.5, 1.0)]
    } else {
        (0..5)
            .map(|i| {
                let u = -1.0 + 0.5 * i as f32;
                (u * len * 0.5, taper + (1.0 - taper) * (1.0 - u * u))
            })
            .collect()
    };
    let step = TAU / n as f32;
    // Valley k lies between tip k and tip k + 1; computed once so neighbours share it exactly.
    let valley = |k: usize, z: f32, s: f32| {
        let a = step * (k % n) as f32 + step * 0.5;
        Vec3::new(ri * s * a.cos(), ri * s * a.sin(), z)
    };
    (0..n)
        .map(|k| {
            let a = step * k as f32;
            let mut pts = Vec::new();
            for &(z, s) in &levels {
                pts.push(Vec3::new(0.0, 0.0, z));
                pts.push(valley(k + n - 1, z, s));
                pts.push(Vec3::new(ro * s * a.cos(), ro * s * a.sin(), z));
                pts.push(valley(k, z, s));
            }
            Piece::convex(Iso3::identity(), &pts)
        })
        .collect()
}

/// A torus as `n` convex segments, each the hull of two polygonal tube cross-sections.
pub(super) fn torus_pieces(
    big: f32,
    small: f32,
    n: usize,
    m: usize,
) -> std::result::Result<Vec<Piece>, String> {
    let section = |k: usize| -> Vec<Vec3> {
        let th = TAU * (k % n) as f32 / n as f32;
        (0..m)
            .map(|j| {
                let ph = TAU * j as f32 / m as f32;
                let rr = big + small * ph.cos();
                Vec3::new(rr * th.cos(), rr * th.sin(), small * ph.sin())
            })
            .collect()
    };
    (0..n)
        .map(|k| {
            let mut pts = section(k);
            pts.extend(section(k + 1));
            Piece::convex(Iso3::identity(), &pts)
        })
        .collect()
}
