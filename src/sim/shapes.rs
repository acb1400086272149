//! Object shapes: parry shapes, mass properties and triangle-mesh export.
//!
//! Every shape is built from convex *pieces* (balls, cuboids, cylinders, capsules, convex
//! polyhedra), each with a pose in the object frame. One piece at the origin is used as the
//! collision shape directly; otherwise the pieces form a parry compound. The object's true
//! surface is the boundary of the union of the pieces: [`ObjectShape::mesh`] is that surface as
//! a triangle mesh (internal faces between pieces removed) and
//! [`ObjectShape::surface_query`] its signed distance and outward normal.
//!
//! Object frame: z up in the object's stable resting orientation unless the object says
//! otherwise; cylinders, capsules, star prisms and tori have their axis along z and are centred
//! on the origin.

use crate::error::{write_atomic, Result};
use crate::math::{Iso3, Pt3, Vec3};
use nalgebra::{Translation3, UnitQuaternion};
use parry::math::Vector as PVec;
use parry::query::PointQuery;
use parry::shape::{SharedShape, TriMesh};
use rapier3d::parry;
use serde::{Deserialize, Serialize};
use std::f32::consts::{FRAC_PI_2, PI, TAU};
use std::path::Path;

/// Segments around the axis of tessellated round pieces (balls, cylinders, capsules).
const SEGMENTS: usize = 48;
/// Latitude rings of a tessellated half sphere.
const HALF_RINGS: usize = 12;
/// Distance (m) a surface point is pushed outward to test whether another piece covers it.
const COVER_EPS: f32 = 1e-5;
/// Largest subdivision depth for mesh triangles that are partly covered by another piece.
const MAX_REFINE: u32 = 8;
/// Partly covered mesh triangles are split until their edges are shorter than this (m).
const MIN_EDGE: f32 = 1e-3;

/// A shape as written in the object library: a table tagged by `type`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum ShapeSpec {
    /// A sphere of `radius` centred on the origin.
    Ball {
        /// Radius in metres.
        radius: f32,
    },
    /// A box of full edge lengths `size` (x, y, z) centred on the origin.
    Cuboid {
        /// Full edge lengths in metres.
        size: [f32; 3],
    },
    /// A cylinder with its axis along z, centred on the origin.
    Cylinder {
        /// Radius in metres.
        radius: f32,
        /// Full height along z in metres.
        height: f32,
    },
    /// A capsule with its axis along z, centred on the origin.
    Capsule {
        /// Radius in metres.
        radius: f32,
        /// Full length tip to tip along z in metres (at least 2 × radius).
        length: f32,
    },
    /// An ellipsoid (semi-axes along x, y, z), as the convex hull of points sampled on it.
    Ellipsoid {
        /// Semi-axes in metres.
        radii: [f32; 3],
    },
    /// The convex hull of the given points (object frame, metres).
    ConvexHull {
        /// At least four non-coplanar points.
        points: Vec<[f32; 3]>,
    },
    /// The convex hull of several spheres, each `[x, y, z, radius]` (e.g. a pear).
    BallHull {
        /// Spheres as `[x, y, z, radius]` in metres.
        balls: Vec<[f32; 4]>,
    },
    /// A star-shaped prism along z (e.g. a carambola), a compound of one convex kite per point.
    StarPrism {
        /// Number of star points (3 to 12).
        points: u32,
        /// Radius of the star's tips in the middle cross-section.
        outer_radius: f32,
        /// Radius of the valleys between tips in the middle cross-section.
        inner_radius: f32,
        /// Full length along z.
        length: f32,
        /// Scale of the end cross-sections relative to the middle (parabolic profile); 1 = prism.
        #[serde(default = "one")]
        taper: f32,
    },
    /// A torus around the z axis (e.g. a coiled cable), a compound of convex tube segments.
    Torus {
        /// Distance from the axis to the tube's centre line.
        major_radius: f32,
        /// Radius of the tube.
        minor_radius: f32,
    },
    /// A union of other shapes, each placed in the object frame.
    Compound {
        /// The parts; they may overlap.
        parts: Vec<PartSpec>,
    },
}

fn one() -> f32 {
    1.0
}

/// One part of a [`ShapeSpec::Compound`]: a shape and its pose in the object frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PartSpec {
    /// The part's shape in its own frame.
    pub shape: ShapeSpec,
    /// Position of the part's frame in the object frame (metres).
    #[serde(default)]
    pub position: [f32; 3],
    /// Orientation of the part's frame: roll, pitch, yaw about x, y, z in degrees.
    #[serde(default)]
    pub rpy_deg: [f32; 3],
}

/// A rotation from roll, pitch, yaw in degrees (R = Rz(yaw) · Ry(pitch) · Rx(roll)).
pub fn rotation_from_rpy_deg(rpy: [f32; 3]) -> UnitQuaternion<f32> {
    let r = rpy.map(f32::to_radians);
    UnitQuaternion::from_euler_angles(r[0], r[1], r[2])
}

/// A triangle mesh in some frame: vertices and counter-clockwise (outward) triangles.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TriMeshData {
    /// Vertex positions in metres.
    pub vertices: Vec<[f32; 3]>,
    /// Vertex indices of each triangle, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// The result of a surface query: signed distance, outward normal and closest surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// Signed distance to the surface in metres: negative inside, positive outside.
    pub distance: f32,
    /// Outward unit normal of the surface at `closest`.
    pub normal: Vec3,
    /// The closest point on the surface.
    pub closest: Pt3,
}

/// The primitive geometry of one convex piece in its own frame (axes along y, as parry's).
#[derive(Clone, Debug)]
enum PieceKind {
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
struct Piece {
    pose: Iso3,
    kind: PieceKind,
    shape: SharedShape,
}

fn pv(v: &Vec3) -> PVec {
    PVec::new(v.x, v.y, v.z)
}

fn nv(v: PVec) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

fn radial(x: f32, z: f32) -> (f32, Vec3) {
    let l = (x * x + z * z).sqrt();
    if l > 1e-12 {
        (l, Vec3::new(x / l, 0.0, z / l))
    } else {
        (l, Vec3::x())
    }
}

impl Piece {
    fn new(pose: Iso3, kind: PieceKind) -> std::result::Result<Self, String> {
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
    fn convex(pose: Iso3, points: &[Vec3]) -> std::result::Result<Self, String> {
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
    fn local_sdf(&self, p: &Vec3) -> (f32, Vec3) {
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
    fn sdf_bound(&self, p: &Vec3) -> f32 {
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
    fn sdf(&self, p: &Vec3) -> (f32, Vec3) {
        let local = self
            .pose
            .inverse_transform_vector(&(p - self.pose.translation.vector));
        let (d, n) = self.local_sdf(&local);
        (d, self.pose.rotation * n)
    }

    /// Triangles in the piece frame (outward) and the largest distance between the mesh and
    /// the true surface.
    fn local_mesh(&self) -> (Vec<Vec3>, Vec<[u32; 3]>, f32) {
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

    fn volume(&self) -> f32 {
        self.shape.mass_properties(1.0).mass()
    }
}

/// The point of triangle `abc` closest to `p` (Ericson, Real-Time Collision Detection 5.1.5).
fn closest_on_triangle(p: &Vec3, a: &Vec3, b: &Vec3, c: &Vec3) -> Vec3 {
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
fn lathe(profile: &[(f32, f32)]) -> (Vec<Vec3>, Vec<[u32; 3]>) {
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
fn orient_outward(v: &[Vec3], tris: Vec<[u32; 3]>, center: &Vec3) -> Vec<[u32; 3]> {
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

fn iso(position: [f32; 3], rot: UnitQuaternion<f32>) -> Iso3 {
    Iso3::from_parts(
        Translation3::new(position[0], position[1], position[2]),
        rot,
    )
}

/// Points on an ellipsoid (UV sampling, including the axis end points).
fn ellipsoid_points(radii: [f32; 3], rings: usize, segments: usize) -> Vec<Vec3> {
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

fn positive(what: &str, v: f32) -> std::result::Result<(), String> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(format!(
            "{what} must be a positive number of metres, got {v}"
        ))
    }
}

fn finite3(what: &str, v: &[f32]) -> std::result::Result<(), String> {
    if v.iter().all(|x| x.is_finite()) {
        Ok(())
    } else {
        Err(format!("{what} has a NaN or infinite entry: {v:?}"))
    }
}

impl ShapeSpec {
    /// The convex pieces of this shape, posed in its frame; errors name the offending field.
    fn pieces(&self) -> std::result::Result<Vec<Piece>, String> {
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
fn star_pieces(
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
fn torus_pieces(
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

/// An object's built geometry: collision shape, surface mesh and derived measures.
#[derive(Clone)]
pub struct ObjectShape {
    spec: ShapeSpec,
    pieces: Vec<Piece>,
    shape: SharedShape,
    mesh: TriMeshData,
    surface: Option<TriMesh>,
    tess_tol: f32,
    clampable_width: f32,
    bounding_radius: f32,
    volume: f32,
    collider_volume: f32,
}

impl std::fmt::Debug for ObjectShape {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ObjectShape")
            .field("spec", &self.spec)
            .field("pieces", &self.pieces.len())
            .field("triangles", &self.mesh.triangles.len())
            .field("clampable_width", &self.clampable_width)
            .field("volume", &self.volume)
            .finish()
    }
}

impl ObjectShape {
    /// Builds the geometry of a shape; the error names the offending field (`shape.…`).
    pub fn new(spec: &ShapeSpec) -> std::result::Result<Self, String> {
        let pieces = spec.pieces()?;
        let shape = if pieces.len() == 1 && pieces[0].pose == Iso3::identity() {
            pieces[0].shape.clone()
        } else {
            SharedShape::compound(
                pieces
                    .iter()
                    .map(|p| (p.pose.into(), p.shape.clone()))
                    .collect(),
            )
        };
        let local: Vec<_> = pieces.iter().map(Piece::local_mesh).collect();
        let tess_tol = local.iter().map(|m| m.2).fold(0.0f32, f32::max);
        let mut out: (Vec<Vec3>, Vec<[u32; 3]>) = (Vec::new(), Vec::new());
        for (i, (piece, (lv, lt, _))) in pieces.iter().zip(local).enumerate() {
            let pv: Vec<Vec3> = lv
                .iter()
                .map(|v| (piece.pose * Pt3::from(*v)).coords)
                .collect();
            if pieces.len() == 1 {
                out = (pv, lt);
                break;
            }
            for t in lt {
                let tri = [pv[t[0] as usize], pv[t[1] as usize], pv[t[2] as usize]];
                keep_uncovered(&pieces, i, tri, 0, tess_tol, &mut out);
            }
        }
        let mesh = weld(&out.0, &out.1);
        let surface = if pieces.len() > 1 {
            let v: Vec<PVec> = mesh
                .vertices
                .iter()
                .map(|p| PVec::new(p[0], p[1], p[2]))
                .collect();
            Some(
                TriMesh::new(v, mesh.triangles.clone())
                    .map_err(|e| format!("surface mesh: {e:?}"))?,
            )
        } else {
            None
        };
        let all: Vec<Vec3> = mesh
            .vertices
            .iter()
            .map(|p| Vec3::new(p[0], p[1], p[2]))
            .collect();
        let clampable_width = match spec {
            ShapeSpec::Ball { radius } | ShapeSpec::Capsule { radius, .. } => 2.0 * radius,
            ShapeSpec::Cuboid { size } => size.iter().copied().fold(f32::INFINITY, f32::min),
            ShapeSpec::Cylinder { radius, height } => (2.0 * radius).min(*height),
            _ => min_width(&all),
        };
        let bounding_radius = all.iter().map(|v| v.norm()).fold(0.0, f32::max) + tess_tol;
        let volume = mesh.volume();
        let collider_volume = pieces.iter().map(Piece::volume).sum();
        Ok(ObjectShape {
            spec: spec.clone(),
            pieces,
            shape,
            mesh,
            surface,
            tess_tol,
            clampable_width,
            bounding_radius,
            volume,
            collider_volume,
        })
    }

    /// The shape as written in the library.
    pub fn spec(&self) -> &ShapeSpec {
        &self.spec
    }

    /// The collision and ray-cast shape in the object frame (a compound for several pieces).
    pub fn shared_shape(&self) -> SharedShape {
        self.shape.clone()
    }

    /// Whether the collision shape is a compound of several convex pieces.
    pub fn is_compound(&self) -> bool {
        self.pieces.len() > 1 || self.pieces[0].pose != Iso3::identity()
    }

    /// Number of convex pieces.
    pub fn piece_count(&self) -> usize {
        self.pieces.len()
    }

    /// The true surface as a triangle mesh in the object frame.
    pub fn mesh(&self) -> &TriMeshData {
        &self.mesh
    }

    /// Largest distance (m) between the mesh and the true surface (tessellation of round pieces).
    pub fn mesh_tolerance(&self) -> f32 {
        self.tess_tol
    }

    /// The smallest width across the object (m): what the gripper must span to clamp it.
    pub fn clampable_width(&self) -> f32 {
        self.clampable_width
    }

    /// Radius of a sphere about the object-frame origin that encloses the shape (m).
    pub fn bounding_radius(&self) -> f32 {
        self.bounding_radius
    }

    /// Volume enclosed by the surface mesh (m³).
    pub fn volume(&self) -> f32 {
        self.volume
    }

    /// Volume parry assigns to the collision shape (sum over pieces, m³): a collider of density
    /// `m / collider_volume()` gets mass `m` in rapier.
    pub fn collider_volume(&self) -> f32 {
        self.collider_volume
    }

    /// Axis-aligned bounds (min, max corners) of the shape placed at `pose`, in that frame.
    pub fn aabb(&self, pose: &Iso3) -> (Pt3, Pt3) {
        let a = self.shape.compute_aabb(&(*pose).into());
        (
            Pt3::new(a.mins.x, a.mins.y, a.mins.z),
            Pt3::new(a.maxs.x, a.maxs.y, a.maxs.z),
        )
    }

    /// Signed distance, outward normal and closest point of the true surface for a point in
    /// the object frame.
    pub fn local_surface_query(&self, p: &Pt3) -> SurfacePoint {
        let p = p.coords;
        let done = |d: f32, n: Vec3| SurfacePoint {
            distance: d,
            normal: n,
            closest: Pt3::from(p - n * d),
        };
        let sds: Vec<(f32, Vec3)> = self.pieces.iter().map(|pc| pc.sdf(&p)).collect();
        let &(m, nk) = sds
            .iter()
            .min_by(|a, b| a.0.total_cmp(&b.0))
            .expect("a shape has pieces");
        if m >= 0.0 || self.pieces.len() == 1 {
            return done(m, nk);
        }
        // Inside the union: the nearest boundary point of a containing piece counts only where
        // no other piece covers it; the surface mesh covers the rest (it is exact for polyhedra).
        let mut best: Option<(f32, Vec3)> = None;
        for (i, &(d, n)) in sds.iter().enumerate() {
            if d < 0.0
                && best.is_none_or(|b| -d < b.0)
                && !covered(&self.pieces, i, &(p - n * d), &n, 0.0)
            {
                best = Some((-d, n));
            }
        }
        let surface = self
            .surface
            .as_ref()
            .expect("compounds have a surface mesh");
        let q = nv(surface.project_local_point(pv(&p), false).point);
        let dm = (q - p).norm();
        match best {
            Some((db, nb)) if db <= dm + self.tess_tol => done(-db, nb),
            _ if dm > 1e-7 => SurfacePoint {
                distance: -dm,
                normal: (q - p) / dm,
                closest: Pt3::from(q),
            },
            _ => done(m, nk),
        }
    }

    /// Signed distance (negative inside), outward normal and closest point of the true surface
    /// for a world-frame point `p`, with the object at `pose`; results in the world frame.
    pub fn surface_query(&self, pose: &Iso3, p: &Pt3) -> SurfacePoint {
        let local = self.local_surface_query(&pose.inverse_transform_point(p));
        SurfacePoint {
            distance: local.distance,
            normal: pose.rotation * local.normal,
            closest: pose * local.closest,
        }
    }

    /// Whether a world-frame point lies inside the object at `pose`.
    pub fn contains(&self, pose: &Iso3, p: &Pt3) -> bool {
        let l = pose.inverse_transform_point(p).coords;
        self.pieces.iter().any(|pc| pc.sdf(&l).0 < 0.0)
    }
}

/// Whether the surface point `q` of piece `i` (outward normal `n`) is covered by another piece:
/// inside it, or on a coincident surface of an earlier piece (so only one copy is kept).
/// `tol` is the tessellation tolerance: a mesh point may lie that far inside the true surface.
fn covered(pieces: &[Piece], i: usize, q: &Vec3, n: &Vec3, tol: f32) -> bool {
    let push = COVER_EPS + 1.5 * tol;
    let x = q + n * push;
    pieces.iter().enumerate().any(|(j, pc)| {
        if j == i {
            return false;
        }
        let bound = pc.sdf_bound(q);
        if bound > 2.0 * push {
            return false; // far outside: neither inside nor on its surface
        }
        if pc.sdf(&x).0 < 0.0 {
            return true;
        }
        j < i && bound > -push && {
            let (d, nj) = pc.sdf(q);
            d.abs() < push && nj.dot(n) > 0.99
        }
    })
}

/// Appends the parts of triangle `tri` of piece `i` that no other piece covers, splitting
/// triangles whose corners disagree.
fn keep_uncovered(
    pieces: &[Piece],
    i: usize,
    tri: [Vec3; 3],
    depth: u32,
    tol: f32,
    out: &mut (Vec<Vec3>, Vec<[u32; 3]>),
) {
    let n = (tri[1] - tri[0]).cross(&(tri[2] - tri[0]));
    let len = n.norm();
    if len < 1e-16 {
        return;
    }
    let n = n / len;
    let c = (tri[0] + tri[1] + tri[2]) / 3.0;
    let cc = covered(pieces, i, &c, &n, tol);
    // Corners pulled slightly inward, so an edge lying on another piece's edge stays unambiguous.
    let corners = tri.map(|v| covered(pieces, i, &(v + (c - v) * 0.1), &n, tol));
    let longest = (0..3)
        .map(|k| (tri[k] - tri[(k + 1) % 3]).norm())
        .fold(0.0, f32::max);
    if corners.iter().all(|&x| x == cc) || depth >= MAX_REFINE || longest < MIN_EDGE {
        if !cc {
            let base = out.0.len() as u32;
            out.0.extend_from_slice(&tri);
            out.1.push([base, base + 1, base + 2]);
        }
        return;
    }
    let m01 = (tri[0] + tri[1]) * 0.5;
    let m12 = (tri[1] + tri[2]) * 0.5;
    let m20 = (tri[2] + tri[0]) * 0.5;
    for sub in [
        [tri[0], m01, m20],
        [m01, tri[1], m12],
        [m20, m12, tri[2]],
        [m01, m12, m20],
    ] {
        keep_uncovered(pieces, i, sub, depth + 1, tol, out);
    }
}

/// Merges vertices closer than about a micrometre and drops degenerate triangles.
fn weld(verts: &[Vec3], tris: &[[u32; 3]]) -> TriMeshData {
    let mut map = std::collections::HashMap::new();
    let mut out = TriMeshData::default();
    let mut index = |v: &Vec3| -> u32 {
        let key = [v.x, v.y, v.z].map(|c| (c * 1e6).round() as i64);
        *map.entry(key).or_insert_with(|| {
            out.vertices.push([v.x, v.y, v.z]);
            (out.vertices.len() - 1) as u32
        })
    };
    let mut faces = Vec::with_capacity(tris.len());
    for t in tris {
        let f = t.map(|k| index(&verts[k as usize]));
        if f[0] != f[1] && f[1] != f[2] && f[0] != f[2] {
            faces.push(f);
        }
    }
    out.triangles = faces;
    out
}

/// Evenly spread unit directions on a sphere (Fibonacci lattice).
fn fibonacci_directions(n: usize) -> Vec<Vec3> {
    let golden = PI * (3.0 - 5f32.sqrt());
    (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let r = (1.0 - z * z).sqrt();
            let a = golden * i as f32;
            Vec3::new(r * a.cos(), r * a.sin(), z)
        })
        .collect()
}

/// The smallest width of a point set's convex hull over hull face normals and spread directions.
fn min_width(points: &[Vec3]) -> f32 {
    let mut dirs = fibonacci_directions(1500);
    dirs.extend([Vec3::x(), Vec3::y(), Vec3::z()]);
    if let Ok(piece) = Piece::convex(Iso3::identity(), points) {
        if let PieceKind::Convex { planes, .. } = piece.kind {
            dirs.extend(planes.into_iter().map(|(n, _)| n));
        }
    }
    dirs.iter()
        .map(|d| {
            let (lo, hi) = points
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), p| {
                    let s = p.dot(d);
                    (lo.min(s), hi.max(s))
                });
            hi - lo
        })
        .fold(f32::INFINITY, f32::min)
}

impl TriMeshData {
    /// Enclosed volume by the signed-volume (divergence) sum; exact for a closed outward mesh.
    pub fn volume(&self) -> f32 {
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        self.triangles
            .iter()
            .map(|t| v(t[0]).dot(&v(t[1]).cross(&v(t[2]))))
            .sum::<f32>()
            / 6.0
    }

    /// Total surface area (m²).
    pub fn area(&self) -> f32 {
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        self.triangles
            .iter()
            .map(|t| (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0]))).norm() * 0.5)
            .sum()
    }

    /// The mesh with every vertex mapped by `pose` (e.g. object frame → world).
    pub fn transformed(&self, pose: &Iso3) -> TriMeshData {
        let vertices = self
            .vertices
            .iter()
            .map(|v| {
                let p = pose * Pt3::new(v[0], v[1], v[2]);
                [p.x, p.y, p.z]
            })
            .collect();
        TriMeshData {
            vertices,
            triangles: self.triangles.clone(),
        }
    }

    /// Area-weighted unit vertex normals.
    pub fn vertex_normals(&self) -> Vec<[f32; 3]> {
        let mut acc = vec![Vec3::zeros(); self.vertices.len()];
        let v = |i: u32| Vec3::from(self.vertices[i as usize]);
        for t in &self.triangles {
            let n = (v(t[1]) - v(t[0])).cross(&(v(t[2]) - v(t[0])));
            for &k in t {
                acc[k as usize] += n;
            }
        }
        acc.into_iter()
            .map(|n| {
                let n = n.try_normalize(1e-20).unwrap_or(Vec3::z());
                [n.x, n.y, n.z]
            })
            .collect()
    }

    /// The mesh as Wavefront OBJ text (`v` and 1-based `f` lines).
    pub fn to_obj_string(&self) -> String {
        use std::fmt::Write;
        let mut s = String::with_capacity(40 * (self.vertices.len() + self.triangles.len()) + 64);
        let _ = writeln!(
            s,
            "# ssgrasp object mesh: {} vertices, {} triangles",
            self.vertices.len(),
            self.triangles.len()
        );
        for v in &self.vertices {
            let _ = writeln!(s, "v {} {} {}", v[0], v[1], v[2]);
        }
        for t in &self.triangles {
            let _ = writeln!(s, "f {} {} {}", t[0] + 1, t[1] + 1, t[2] + 1);
        }
        s
    }

    /// The mesh as binary little-endian PLY with vertex normals.
    pub fn to_ply_bytes(&self) -> Vec<u8> {
        let header = format!(
            "ply\nformat binary_little_endian 1.0\ncomment ssgrasp object mesh\nelement vertex {}\n\
             property float x\nproperty float y\nproperty float z\n\
             property float nx\nproperty float ny\nproperty float nz\n\
             element face {}\nproperty list uchar int vertex_indices\nend_header\n",
            self.vertices.len(),
            self.triangles.len()
        );
        let mut out =
            Vec::with_capacity(header.len() + 24 * self.vertices.len() + 13 * self.triangles.len());
        out.extend_from_slice(header.as_bytes());
        for (v, n) in self.vertices.iter().zip(self.vertex_normals()) {
            for c in v.iter().chain(n.iter()) {
                out.extend_from_slice(&c.to_le_bytes());
            }
        }
        for t in &self.triangles {
            out.push(3);
            for &k in t {
                out.extend_from_slice(&(k as i32).to_le_bytes());
            }
        }
        out
    }

    /// Writes the mesh as Wavefront OBJ (atomically).
    pub fn write_obj(&self, path: &Path) -> Result<()> {
        write_atomic(path, self.to_obj_string().as_bytes())
    }

    /// Writes the mesh as binary little-endian PLY with vertex normals (atomically).
    pub fn write_ply(&self, path: &Path) -> Result<()> {
        write_atomic(path, &self.to_ply_bytes())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(s: ShapeSpec) -> ObjectShape {
        ObjectShape::new(&s).unwrap()
    }

    #[test]
    fn cuboid_and_ball_mesh_volumes() {
        let c = shape(ShapeSpec::Cuboid {
            size: [0.1, 0.05, 0.02],
        });
        assert!(
            (c.mesh().volume() - 1e-4).abs() < 1e-9,
            "{}",
            c.mesh().volume()
        );
        let r = 0.03;
        let b = shape(ShapeSpec::Ball { radius: r });
        let exact = 4.0 / 3.0 * PI * r * r * r;
        let rel = (b.mesh().volume() - exact).abs() / exact;
        assert!(rel < 0.02, "ball volume off by {rel}");
        assert!((b.clampable_width() - 0.06).abs() < 1e-6);
    }

    #[test]
    fn primitive_volumes_match_parry() {
        for s in [
            ShapeSpec::Cylinder {
                radius: 0.02,
                height: 0.1,
            },
            ShapeSpec::Capsule {
                radius: 0.015,
                length: 0.08,
            },
            ShapeSpec::Ellipsoid {
                radii: [0.035, 0.026, 0.024],
            },
            ShapeSpec::BallHull {
                balls: vec![[0.0, 0.0, 0.0, 0.029], [0.0, 0.0, 0.045, 0.017]],
            },
        ] {
            let o = shape(s.clone());
            let rel = (o.volume() - o.collider_volume()).abs() / o.collider_volume();
            assert!(
                rel < 0.02,
                "{s:?}: mesh {} parry {}",
                o.volume(),
                o.collider_volume()
            );
        }
    }

    #[test]
    fn compound_meshes_are_closed_unions() {
        let star = shape(ShapeSpec::StarPrism {
            points: 5,
            outer_radius: 0.028,
            inner_radius: 0.017,
            length: 0.085,
            taper: 0.6,
        });
        let torus = shape(ShapeSpec::Torus {
            major_radius: 0.022,
            minor_radius: 0.007,
        });
        for o in [&star, &torus] {
            let rel = (o.volume() - o.collider_volume()).abs() / o.collider_volume();
            assert!(
                rel < 1e-3,
                "mesh {} pieces {}",
                o.volume(),
                o.collider_volume()
            );
        }
        let exact = 2.0 * PI * PI * 0.022 * 0.007f32.powi(2);
        assert!((torus.volume() - exact).abs() / exact < 0.06);
        assert!(
            (torus.clampable_width() - 0.014).abs() < 1e-4,
            "{}",
            torus.clampable_width()
        );
        // Overlapping parts: the volume lies between the largest part and the sum of the parts.
        let bottle = shape(ShapeSpec::Compound {
            parts: vec![
                PartSpec {
                    shape: ShapeSpec::Cylinder {
                        radius: 0.018,
                        height: 0.06,
                    },
                    position: [0.0, 0.0, 0.0],
                    rpy_deg: [0.0; 3],
                },
                PartSpec {
                    shape: ShapeSpec::Cylinder {
                        radius: 0.02,
                        height: 0.02,
                    },
                    position: [0.0, 0.0, 0.035],
                    rpy_deg: [0.0; 3],
                },
            ],
        });
        let sum = bottle.collider_volume();
        let overlap = PI * 0.018f32.powi(2) * 0.005;
        let exact = sum - overlap;
        assert!(
            (bottle.volume() - exact).abs() / exact < 0.01,
            "{} vs {}",
            bottle.volume(),
            exact
        );
    }

    #[test]
    fn surface_query_primitives() {
        let c = shape(ShapeSpec::Cuboid {
            size: [0.1, 0.06, 0.04],
        });
        let pose = Iso3::new(Vec3::new(0.5, 0.0, 0.02), Vec3::new(0.0, 0.0, 0.3));
        let q = c.surface_query(&pose, &(pose * Pt3::new(0.0, 0.0, 0.01)));
        assert!((q.distance + 0.01).abs() < 1e-6);
        assert!((q.normal - pose.rotation * Vec3::z()).norm() < 1e-5);
        let q = c.surface_query(&pose, &(pose * Pt3::new(0.07, 0.0, 0.0)));
        assert!((q.distance - 0.02).abs() < 1e-6);
        assert!((q.closest - pose * Pt3::new(0.05, 0.0, 0.0)).norm() < 1e-6);
        let cyl = shape(ShapeSpec::Cylinder {
            radius: 0.02,
            height: 0.1,
        });
        let q = cyl.local_surface_query(&Pt3::new(0.0, 0.0, 0.06));
        assert!((q.distance - 0.01).abs() < 1e-6 && (q.normal - Vec3::z()).norm() < 1e-6);
        let q = cyl.local_surface_query(&Pt3::new(0.0, 0.015, 0.0));
        assert!((q.distance + 0.005).abs() < 1e-6 && (q.normal - Vec3::y()).norm() < 1e-6);
        let e = shape(ShapeSpec::Ellipsoid {
            radii: [0.03, 0.02, 0.01],
        });
        let q = e.local_surface_query(&Pt3::new(0.0, 0.0, 0.004));
        assert!(
            (q.distance + 0.006).abs() < 1e-4 && q.normal.z > 0.99,
            "{q:?}"
        );
    }

    #[test]
    fn surface_query_compound_matches_mesh() {
        let star = shape(ShapeSpec::StarPrism {
            points: 5,
            outer_radius: 0.028,
            inner_radius: 0.017,
            length: 0.085,
            taper: 0.6,
        });
        let mesh = star.surface.as_ref().unwrap();
        let mut rng = crate::rng::Rng::new(3);
        for _ in 0..400 {
            let p = Pt3::new(
                rng.range(-0.035, 0.035),
                rng.range(-0.035, 0.035),
                rng.range(-0.05, 0.05),
            );
            let q = star.local_surface_query(&p);
            let proj = mesh.project_local_point(pv(&p.coords), false);
            let dm = (nv(proj.point) - p.coords).norm();
            assert!(
                (q.distance.abs() - dm).abs() < 2e-5,
                "at {p:?}: {} vs mesh {dm}",
                q.distance
            );
            assert_eq!(q.distance < 0.0, star.contains(&Iso3::identity(), &p));
            assert!((q.normal.norm() - 1.0).abs() < 1e-4);
            // The closest point lies on the surface.
            let back = star.local_surface_query(&q.closest);
            assert!(back.distance.abs() < 1e-4, "at {p:?}: {q:?}, back {back:?}");
        }
    }

    #[test]
    fn writers() {
        let c = shape(ShapeSpec::Cuboid {
            size: [0.1, 0.05, 0.02],
        });
        let obj = c.mesh().to_obj_string();
        assert_eq!(obj.lines().filter(|l| l.starts_with("v ")).count(), 8);
        assert_eq!(obj.lines().filter(|l| l.starts_with("f ")).count(), 12);
        let ply = c.mesh().to_ply_bytes();
        let header_end = ply.windows(11).position(|w| w == b"end_header\n").unwrap() + 11;
        assert_eq!(ply.len() - header_end, 8 * 24 + 12 * 13);
    }

    #[test]
    fn bad_fields_are_named() {
        let e = ObjectShape::new(&ShapeSpec::Cylinder {
            radius: -1.0,
            height: 0.1,
        })
        .unwrap_err();
        assert!(e.contains("shape.radius"), "{e}");
        let e = ObjectShape::new(&ShapeSpec::Compound {
            parts: vec![PartSpec {
                shape: ShapeSpec::Ball { radius: 0.0 },
                position: [0.0; 3],
                rpy_deg: [0.0; 3],
            }],
        })
        .unwrap_err();
        assert!(e.contains("shape.parts[0].radius"), "{e}");
    }
}
