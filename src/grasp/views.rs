//! Single-view clouds from depth frames (world frame, optional normals from the image
//! neighbourhood) and a merged-views stand-in for the complete cloud while the TSDF
//! reconstruction is not available.

use crate::camera::deproject::OrganizedCloud;
use crate::camera::{deproject, DepthFrame};
use crate::error::Result;
use crate::grasp::cloud::{voxel_downsample, Cloud};
use crate::math::{Pt3, Vec3};
use nalgebra::UnitQuaternion;

/// Largest depth jump (m) between neighbouring pixels still treated as one surface.
const MAX_JUMP: f32 = 0.01;
/// Pixel offset of the normal stencil.
const STENCIL: usize = 1;

/// A frame's points with a return, in pixel order, in the world frame, with what it takes to
/// give any of them a normal from its image neighbourhood.
#[derive(Clone, Debug)]
pub struct ViewPoints {
    /// World positions.
    pub points: Vec<Pt3>,
    /// Depth of each point along the optical axis (m).
    pub depth: Vec<f32>,
    /// Pixel (u, v) of each point.
    pub pixels: Vec<(u32, u32)>,
    cloud: OrganizedCloud,
    rotation: UnitQuaternion<f32>,
}

impl ViewPoints {
    /// The unit normal (world) of point `i`, facing the camera, and whether the whole stencil
    /// around it lies on one surface (all four neighbours within [`MAX_JUMP`] and a proper
    /// normal: the points a planner may sample grasps on). Where the neighbourhood is broken,
    /// the normal comes from the one-sided differences, else it is the view direction.
    pub fn normal(&self, i: usize) -> (Vec3, bool) {
        let (u, v) = self.pixels[i];
        let (u, v) = (u as usize, v as usize);
        let c = &self.cloud;
        let (w, h) = (c.width as usize, c.height as usize);
        let p = c.points[v * w + u].expect("a point has a return");
        let at = |uu: usize, vv: usize| -> Option<Pt3> {
            let q = c.points[vv * w + uu]?;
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
        let n =
            match (pair(l, r), pair(up, down)) {
                (Some(a), Some(b)) => a.cross(&b).try_normalize(1e-12).map(|n| {
                    if n.dot(&p.coords) > 0.0 {
                        -n
                    } else {
                        n
                    }
                }),
                _ => None,
            };
        let smooth = full && n.is_some();
        (
            self.rotation * n.unwrap_or_else(|| -p.coords.normalize()),
            smooth,
        )
    }

    /// Every point's normal, as [`ViewPoints::normal`] gives it.
    pub fn normals(&self) -> Vec<Vec3> {
        (0..self.points.len()).map(|i| self.normal(i).0).collect()
    }
}

/// The one single-view deprojection (the paper's eq. 2): the labeller crops and the planner
/// crops and samples from it, so the classifier sees the same inputs at training and planning
/// time.
pub fn view_points(frame: &DepthFrame) -> ViewPoints {
    let cloud = deproject(frame);
    let w = cloud.width as usize;
    let t = &frame.t_world_cam;
    let n = cloud.count();
    let (mut points, mut depth, mut pixels) = (
        Vec::with_capacity(n),
        Vec::with_capacity(n),
        Vec::with_capacity(n),
    );
    for (k, p) in cloud.points.iter().enumerate() {
        if let Some(p) = p {
            points.push(t * p);
            depth.push(p.z);
            pixels.push(((k % w) as u32, (k / w) as u32));
        }
    }
    ViewPoints {
        points,
        depth,
        pixels,
        cloud,
        rotation: t.rotation,
    }
}

/// A frame's cloud in the world frame (with image-neighbourhood normals if `normals`).
pub fn view_cloud(frame: &DepthFrame, normals: bool) -> Result<Cloud> {
    let v = view_points(frame);
    let n = if normals { v.normals() } else { vec![] };
    Cloud::new(&v.points, &n)
}

/// A stand-in complete cloud: all views' points with their normals, averaged per `voxel`
/// cube. Not a TSDF: no outlier removal; good enough for noise-free simulation.
pub fn merge_views(frames: &[DepthFrame], voxel: f32) -> (Vec<Pt3>, Vec<Vec3>) {
    let (mut pts, mut ns) = (Vec::new(), Vec::new());
    for f in frames {
        let v = view_points(f);
        ns.extend(v.normals());
        pts.extend(v.points);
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
        let v = view_points(&frame);
        let (n, p) = (v.normals(), v.points);
        assert_eq!(p.len(), k.pixels());
        assert!(p.iter().all(|p| p.z.abs() < 1e-5));
        assert!(n.iter().all(|n| (n - Vec3::z()).norm() < 1e-4));
        let (mp, mn) = merge_views(&[frame.clone(), frame], 0.01);
        assert!(mp.len() < p.len() && mn.len() == mp.len());
    }
}
