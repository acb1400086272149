//! Single-view clouds from depth frames (world frame, optional normals from the image
//! neighbourhood) and a merged-views stand-in for the complete cloud while the TSDF
//! reconstruction is not available.

use crate::camera::{deproject, DepthFrame};
use crate::error::Result;
use crate::grasp::cloud::{voxel_downsample, Cloud};
use crate::math::{Pt3, Vec3};

/// Largest depth jump (m) between neighbouring pixels still treated as one surface.
const MAX_JUMP: f32 = 0.01;
/// Pixel offset of the normal stencil.
const STENCIL: usize = 1;

/// A frame's points with a return, in pixel order: world positions, and with normals also
/// per point a unit normal facing the camera, the depth along the optical axis, and whether
/// the whole stencil around it lies on one surface.
#[derive(Clone, Debug, Default)]
pub struct ViewPoints {
    /// World positions.
    pub points: Vec<Pt3>,
    /// Unit normals (world) facing the camera; where the neighbourhood is broken, from the
    /// one-sided differences, else the view direction.
    pub normals: Vec<Vec3>,
    /// Depth along the optical axis (m).
    pub depth: Vec<f32>,
    /// All four stencil neighbours present within [`MAX_JUMP`] and a proper normal: the
    /// points a planner may sample grasps on.
    pub smooth: Vec<bool>,
}

/// The one single-view deprojection (the paper's eq. 2) with image-neighbourhood normals: the
/// labeller crops and the planner crops and samples from it, so the classifier sees the same
/// inputs at training and planning time.
pub fn view_points(frame: &DepthFrame, normals: bool) -> ViewPoints {
    let cloud = deproject(frame);
    let (w, h) = (cloud.width as usize, cloud.height as usize);
    let t = &frame.t_world_cam;
    let mut out = ViewPoints {
        points: Vec::with_capacity(cloud.count()),
        ..ViewPoints::default()
    };
    for v in 0..h {
        for u in 0..w {
            let Some(p) = cloud.points[v * w + u] else {
                continue;
            };
            out.points.push(t * p);
            if !normals {
                continue;
            }
            let at = |uu: usize, vv: usize| -> Option<Pt3> {
                let q = cloud.points[vv * w + uu]?;
                ((q.z - p.z).abs() <= MAX_JUMP).then_some(q)
            };
            let s = STENCIL;
            let (l, r) = (
                (u >= s).then(|| at(u - s, v)).flatten(),
                (u + s < w).then(|| at(u + s, v)).flatten(),
            );
            let (up, down) = (
                (v >= s).then(|| at(u, v - s)).flatten(),
                (v + s < h).then(|| at(u, v + s)).flatten(),
            );
            let pair = |a: Option<Pt3>, b: Option<Pt3>| match (a, b) {
                (Some(a), Some(b)) => Some(b - a),
                (Some(a), None) => Some(p - a),
                (None, Some(b)) => Some(b - p),
                _ => None,
            };
            let full = l.is_some() && r.is_some() && up.is_some() && down.is_some();
            let towards_cam = -p.coords.normalize();
            let n = match (pair(l, r), pair(up, down)) {
                (Some(a), Some(b)) => a.cross(&b).try_normalize(1e-12).map(|n| {
                    if n.dot(&p.coords) > 0.0 {
                        -n
                    } else {
                        n
                    }
                }),
                _ => None,
            };
            out.smooth.push(full && n.is_some());
            out.normals.push(t.rotation * n.unwrap_or(towards_cam));
            out.depth.push(p.z);
        }
    }
    out
}

/// A frame's cloud in the world frame (with image-neighbourhood normals if `normals`).
pub fn view_cloud(frame: &DepthFrame, normals: bool) -> Result<Cloud> {
    let v = view_points(frame, normals);
    Cloud::new(&v.points, &v.normals)
}

/// A stand-in complete cloud: all views' points with their normals, averaged per `voxel`
/// cube. Not a TSDF: no outlier removal; good enough for noise-free simulation.
pub fn merge_views(frames: &[DepthFrame], voxel: f32) -> (Vec<Pt3>, Vec<Vec3>) {
    let (mut pts, mut ns) = (Vec::new(), Vec::new());
    for f in frames {
        let v = view_points(f, true);
        pts.extend(v.points);
        ns.extend(v.normals);
    }
    voxel_downsample(&pts, &ns, voxel)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::camera::Intrinsics;
    use crate::math::Iso3;

    #[test]
    fn plane_normals_face_the_camera() {
        let k = Intrinsics {
            width: 64,
            height: 48,
            fx: 60.0,
            fy: 60.0,
            cx: 31.5,
            cy: 23.5,
        };
        // Camera 0.5 m above the table looking straight down (optical z = world −z).
        let t = Iso3::new(
            Vec3::new(0.0, 0.0, 0.5),
            Vec3::new(std::f32::consts::PI, 0.0, 0.0),
        );
        let frame = DepthFrame {
            intrinsics: k,
            depth: vec![0.5; k.pixels()],
            t_world_cam: t,
            timestamp: 0.0,
            joints: vec![],
        };
        let v = view_points(&frame, true);
        let (p, n) = (v.points, v.normals);
        assert_eq!(p.len(), k.pixels());
        assert!(p.iter().all(|p| p.z.abs() < 1e-5));
        assert!(n.iter().all(|n| (n - Vec3::z()).norm() < 1e-4));
        let (mp, mn) = merge_views(&[frame.clone(), frame], 0.01);
        assert!(mp.len() < p.len() && mn.len() == mp.len());
    }
}
