//! Logging the simulated cell to a rerun recording: table, objects, arm links, camera frames.

use crate::camera::deproject::world_points;
use crate::camera::DepthFrame;
use crate::error::Result;
use crate::math::{from_gvec, from_pose};
use crate::object::PlacedObject;
use crate::object::TriMeshData;
use crate::sim::sim_robot::SimRobot;
use crate::viz::{paths, pts, Recorder};
use rapier3d::parry::shape::{SharedShape, TypedShape};

/// A triangle mesh of a primitive collision shape (robot links and the table), in its own frame.
pub fn primitive_mesh(shape: &SharedShape) -> Option<TriMeshData> {
    let (v, t) = match shape.as_typed_shape() {
        TypedShape::Cuboid(c) => c.to_trimesh(),
        TypedShape::Cylinder(c) => c.to_trimesh(24),
        TypedShape::Ball(b) => b.to_trimesh(16, 12),
        TypedShape::Capsule(c) => c.to_trimesh(16, 8),
        _ => return None,
    };
    Some(TriMeshData {
        vertices: v.into_iter().map(|p| from_gvec(p).into()).collect(),
        triangles: t,
    })
}

/// Logs the static parts (table, object and link meshes) and the current poses.
pub fn log_cell(rec: &Recorder, robot: &SimRobot, placed: &[PlacedObject]) -> Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    let w = &robot.world;
    if let Some(t) = w.table {
        let c = &w.phys.colliders[t];
        if let Some(m) = primitive_mesh(c.shared_shape()) {
            rec.transform(paths::TABLE, &from_pose(c.position()))?;
            rec.mesh(paths::TABLE, &m.vertices, &m.triangles, [150, 120, 90, 255])?;
        }
    }
    for (i, o) in w.objects.iter().enumerate() {
        if let Some(p) = placed.iter().find(|p| p.id == o.id) {
            let m = p.object.shape.mesh();
            rec.mesh(
                &format!("{}/mesh", paths::object(o.id as usize)),
                &m.vertices,
                &m.triangles,
                crate::viz::palette(i),
            )?;
        }
    }
    if let Some(arm) = &w.arm {
        for (li, cols) in arm.link_colliders.iter().enumerate() {
            for (k, h) in cols.iter().enumerate() {
                let c = &w.phys.colliders[*h];
                if let (Some(m), Some(rel)) =
                    (primitive_mesh(c.shared_shape()), c.position_wrt_parent())
                {
                    let path = format!("{}/shape{k}", paths::link(li));
                    rec.transform(&path, &from_pose(rel))?;
                    rec.mesh(&path, &m.vertices, &m.triangles, [200, 200, 210, 255])?;
                }
            }
        }
    }
    log_poses(rec, robot)
}

/// Logs the current (true) poses of the objects and the arm links at the recorder's time.
pub fn log_poses(rec: &Recorder, robot: &SimRobot) -> Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    let w = &robot.world;
    for o in &w.objects {
        if let Some(p) = w.object_pose(o.id) {
            rec.transform(&paths::object(o.id as usize), &p)?;
        }
    }
    if let Some(arm) = &w.arm {
        for (li, b) in arm.links.iter().enumerate() {
            rec.transform(&paths::link(li), &from_pose(w.phys.bodies[*b].position()))?;
        }
    }
    Ok(())
}

/// Logs a depth frame: the camera frustum and depth image, and its world-frame point cloud.
pub fn log_frame(rec: &Recorder, frame: &DepthFrame) -> Result<()> {
    if !rec.is_enabled() {
        return Ok(());
    }
    rec.pinhole_depth(paths::CAMERA, frame)?;
    let cloud = world_points(frame);
    rec.points(paths::CLOUD, &pts(&cloud), &[[80, 160, 255, 255]], 0.002)
}
