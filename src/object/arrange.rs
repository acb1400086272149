//! Arrangement: a scene and a seed to initial object poses; settling is the physics world's job.

use super::library::*;
use super::scene::*;
use crate::error::{Error, Result};
use crate::math::{Iso3, Pt3, Vec3};
use crate::rng::Rng;
use nalgebra::{Translation3, UnitQuaternion, Vector2};
use std::f32::consts::TAU;
use std::sync::Arc;

/// How many times a packed arrangement starts over before giving up.
const PACK_RESTARTS: u32 = 20;

/// An object placed in a scene: library object, unique id and initial world pose.
#[derive(Clone, Debug)]
pub struct PlacedObject {
    /// Unique id within the scene, starting at 1 (0 can mean the table or background).
    pub id: u32,
    /// The library object.
    pub object: Arc<LibraryObject>,
    /// Initial pose `T_world_object`.
    pub pose: Iso3,
}

impl PlacedObject {
    /// The object's library name.
    pub fn name(&self) -> &str {
        self.object.name()
    }
}

/// Footprint of a shape under `rot`: centre of its x-y bounds (object-frame offset, rotated)
/// and the radius of a circle about it enclosing the shape.
pub(super) fn footprint(obj: &LibraryObject, rot: &UnitQuaternion<f32>) -> (Vector2<f32>, f32) {
    let pts: Vec<Vector2<f32>> = obj
        .shape
        .mesh()
        .vertices
        .iter()
        .map(|v| {
            let p = rot * Vec3::new(v[0], v[1], v[2]);
            Vector2::new(p.x, p.y)
        })
        .collect();
    let (lo, hi) = pts.iter().fold(
        (
            Vector2::repeat(f32::INFINITY),
            Vector2::repeat(f32::NEG_INFINITY),
        ),
        |(lo, hi), p| (lo.inf(p), hi.sup(p)),
    );
    let c = (lo + hi) * 0.5;
    let r = pts.iter().map(|p| (p - c).norm()).fold(0.0, f32::max) + obj.shape.mesh_tolerance();
    (c, r)
}

/// Lowest z of the shape under `rot` (exact, from parry's bounding box).
fn lowest_z(obj: &LibraryObject, rot: &UnitQuaternion<f32>) -> f32 {
    obj.shape
        .aabb(&Iso3::from_parts(Translation3::identity(), *rot))
        .0
        .z
}

/// A uniform point (x, y) of the rectangle `size` centred at `center`.
fn in_region(rng: &mut Rng, center: [f32; 2], size: [f32; 2]) -> (f32, f32) {
    let x = center[0] + rng.range(-size[0] * 0.5, size[0] * 0.5);
    (x, center[1] + rng.range(-size[1] * 0.5, size[1] * 0.5))
}

fn yaw(a: f32) -> UnitQuaternion<f32> {
    UnitQuaternion::from_axis_angle(&Vec3::z_axis(), a)
}

/// Initial poses for the scene's objects from `seed`: the same seed gives the same poses.
pub fn arrange(spec: &SceneSpec, lib: &ObjectLibrary, seed: u64) -> Result<Vec<PlacedObject>> {
    let mut objects = spec.select(lib, seed)?;
    if let Some([lo, hi]) = spec.scale {
        // Its own stream, so a scene without a scale range arranges as it always did.
        let mut srng = Rng::new(seed).fork(3);
        for o in &mut objects {
            let s = srng.range(lo, hi);
            let scaled = o
                .scaled(s)
                .map_err(|m| Error::parse(&spec.path, format!("object '{}': {m}", o.name())))?;
            *o = Arc::new(scaled);
        }
    }
    let table = spec.table.size[0].min(spec.table.size[1]);
    for o in &objects {
        let (lo, hi) = o.shape.aabb(&Iso3::identity());
        let across = (hi - lo).max();
        if across > table {
            return Err(Error::parse(
                &spec.path,
                format!(
                    "object '{}' (scale {}) is {across:.3} m across, larger than the {table:.3} m table",
                    o.name(),
                    o.scale
                ),
            ));
        }
    }
    let mut rng = Rng::new(seed).fork(2);
    let top = spec.table.top_z;
    let (center, size) = spec.arrangement.region();
    let poses: Vec<Iso3> = match &spec.arrangement {
        Arrangement::Single {
            orientation,
            clearance,
            ..
        } => {
            let obj = &objects[0];
            let rot = match orientation {
                Orientation::Random => rng.rotation(),
                Orientation::Upright => yaw(rng.range(0.0, TAU)) * obj.rest,
            };
            let (c, r) = footprint(obj, &rot);
            let sample = |rng: &mut Rng, k: usize| {
                let half = (size[k] * 0.5 - r).max(0.0);
                center[k] + rng.range(-half, half)
            };
            let (x, y) = (sample(&mut rng, 0), sample(&mut rng, 1));
            let z = top + clearance - lowest_z(obj, &rot);
            vec![Iso3::from_parts(
                Translation3::new(x - c.x, y - c.y, z),
                rot,
            )]
        }
        Arrangement::Pile {
            drop_height, gap, ..
        } => {
            let mut boxes: Vec<(Pt3, Pt3)> = Vec::new();
            let mut poses = Vec::new();
            for obj in &objects {
                let rot = rng.rotation();
                let (lo, hi) = obj
                    .shape
                    .aabb(&Iso3::from_parts(Translation3::identity(), rot));
                let half = (hi - lo) * 0.5;
                let mid = nalgebra::center(&lo, &hi);
                let (cx, cy) = in_region(&mut rng, center, size);
                let mut bottom = top + drop_height;
                for (blo, bhi) in &boxes {
                    let apart_x = cx + half.x + gap <= blo.x || cx - half.x - gap >= bhi.x;
                    let apart_y = cy + half.y + gap <= blo.y || cy - half.y - gap >= bhi.y;
                    if !(apart_x || apart_y) {
                        bottom = bottom.max(bhi.z + gap);
                    }
                }
                let t = Vec3::new(cx - mid.x, cy - mid.y, bottom - lo.z);
                boxes.push((lo + t, hi + t));
                poses.push(Iso3::from_parts(t.into(), rot));
            }
            poses
        }
        Arrangement::Packed {
            gap,
            max_tries,
            clearance,
            ..
        } => pack(spec, &objects, &mut rng, *gap, *max_tries, *clearance)?,
        // The drops themselves (one at a time, into a box) are the physics world's.
        Arrangement::VgnPile { drop_height, .. } => objects
            .iter()
            .map(|_| {
                let rot = rng.rotation();
                let (x, y) = in_region(&mut rng, center, size);
                Iso3::from_parts(Translation3::new(x, y, top + drop_height), rot)
            })
            .collect(),
        // One candidate pose per try; the physics world drops the overlapping ones.
        Arrangement::VgnPacked { clearance, .. } => objects
            .iter()
            .map(|obj| {
                let (x, y) = in_region(&mut rng, center, size);
                let rot = yaw(rng.range(0.0, TAU)) * obj.rest;
                let z = top + clearance - lowest_z(obj, &rot);
                Iso3::from_parts(Translation3::new(x, y, z), rot)
            })
            .collect(),
    };
    Ok(objects
        .into_iter()
        .zip(poses)
        .enumerate()
        .map(|(i, (object, pose))| PlacedObject {
            id: i as u32 + 1,
            object,
            pose,
        })
        .collect())
}

/// Upright objects with random yaw and non-overlapping footprint circles inside the region.
fn pack(
    spec: &SceneSpec,
    objects: &[Arc<LibraryObject>],
    rng: &mut Rng,
    gap: f32,
    max_tries: u32,
    clearance: f32,
) -> Result<Vec<Iso3>> {
    let (center, size) = spec.arrangement.region();
    let what = || format!("packed arrangement of {}", spec.path.display());
    let prints: Vec<(Vector2<f32>, f32)> = objects.iter().map(|o| footprint(o, &o.rest)).collect();
    for (o, (_, r)) in objects.iter().zip(&prints) {
        if 2.0 * r > size[0].min(size[1]) {
            return Err(Error::invalid(
                what(),
                format!(
                    "'{}' has a footprint {:.3} m across, wider than the {:.3} × {:.3} m region",
                    o.name(),
                    2.0 * r,
                    size[0],
                    size[1]
                ),
            ));
        }
    }
    // Largest first: it is the hardest to fit.
    let mut order: Vec<usize> = (0..objects.len()).collect();
    order.sort_by(|&a, &b| prints[b].1.total_cmp(&prints[a].1));
    let mut worst = (0usize, 0usize);
    for _ in 0..PACK_RESTARTS {
        let mut placed: Vec<(usize, Vector2<f32>, f32, f32)> = Vec::new(); // index, centre, radius, yaw
        for (n, &i) in order.iter().enumerate() {
            let r = prints[i].1;
            let mut found = None;
            for _ in 0..max_tries {
                let x = center[0] + rng.range(-(size[0] * 0.5 - r), size[0] * 0.5 - r);
                let y = center[1] + rng.range(-(size[1] * 0.5 - r), size[1] * 0.5 - r);
                let p = Vector2::new(x, y);
                if placed
                    .iter()
                    .all(|(_, q, rq, _)| (p - q).norm() >= r + rq + gap)
                {
                    found = Some(p);
                    break;
                }
            }
            match found {
                Some(p) => placed.push((i, p, r, rng.range(0.0, TAU))),
                None => {
                    if n > worst.0 {
                        worst = (n, i);
                    }
                    break;
                }
            }
        }
        if placed.len() == objects.len() {
            let mut poses = vec![Iso3::identity(); objects.len()];
            for (i, p, _, a) in placed {
                let obj = &objects[i];
                let rot = yaw(a) * obj.rest;
                let c = yaw(a) * Vec3::new(prints[i].0.x, prints[i].0.y, 0.0);
                let z = spec.table.top_z + clearance - lowest_z(obj, &rot);
                poses[i] = Iso3::from_parts(Translation3::new(p.x - c.x, p.y - c.y, z), rot);
            }
            return Ok(poses);
        }
    }
    Err(Error::invalid(
        what(),
        format!(
            "could not place '{}' ({} of {} objects) without overlap in the {:.3} × {:.3} m region \
             (gap {gap} m) after {PACK_RESTARTS} restarts of {max_tries} tries each; use a larger \
             region, a smaller gap or fewer objects",
            objects[worst.1].name(),
            worst.0 + 1,
            objects.len(),
            size[0],
            size[1]
        ),
    ))
}
