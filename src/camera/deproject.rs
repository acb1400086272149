//! Deprojection of depth pixels to 3-D points (the paper's eq. 2) and projection back.
//!
//! Pixel (u, v) names the pixel centre, so x = (u − cx)·z / fx, y = (v − cy)·z / fy.

use super::{DepthFrame, Intrinsics};
use crate::math::{Iso3, Pt3};

/// A point projected into the image: continuous pixel coordinates and depth along z.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pixel {
    /// Column, pixel centres at integers.
    pub u: f32,
    /// Row, pixel centres at integers.
    pub v: f32,
    /// Depth along the optical axis, metres.
    pub z: f32,
}

impl Pixel {
    /// The nearest integer pixel if it lies inside the image.
    pub fn nearest(&self, k: &Intrinsics) -> Option<(u32, u32)> {
        let (u, v) = (self.u.round(), self.v.round());
        (u >= 0.0 && v >= 0.0 && u < k.width as f32 && v < k.height as f32)
            .then_some((u as u32, v as u32))
    }
}

/// Eq. 2: the camera-frame point of pixel (u, v) at depth z.
pub fn pixel_to_camera(k: &Intrinsics, u: f32, v: f32, z: f32) -> Pt3 {
    Pt3::new((u - k.cx) * z / k.fx, (v - k.cy) * z / k.fy, z)
}

/// Projects a camera-frame point; `None` when it is not in front of the camera.
pub fn camera_to_pixel(k: &Intrinsics, p: &Pt3) -> Option<Pixel> {
    (p.z > 0.0).then(|| Pixel {
        u: k.fx * p.x / p.z + k.cx,
        v: k.fy * p.y / p.z + k.cy,
        z: p.z,
    })
}

/// Projects a world point into a camera at `t_world_cam`.
pub fn world_to_pixel(k: &Intrinsics, t_world_cam: &Iso3, p_world: &Pt3) -> Option<Pixel> {
    camera_to_pixel(k, &t_world_cam.inverse_transform_point(p_world))
}

/// An organised point cloud: one optional point per pixel, row-major.
#[derive(Clone, Debug)]
pub struct OrganizedCloud {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// Point per pixel, `None` where the depth image has no return.
    pub points: Vec<Option<Pt3>>,
}

impl OrganizedCloud {
    /// The point at pixel (u, v).
    pub fn get(&self, u: u32, v: u32) -> Option<Pt3> {
        self.points[v as usize * self.width as usize + u as usize]
    }

    /// The points with a return, in pixel order.
    pub fn valid(&self) -> impl Iterator<Item = Pt3> + '_ {
        self.points.iter().flatten().copied()
    }

    /// Number of points with a return.
    pub fn count(&self) -> usize {
        self.points.iter().filter(|p| p.is_some()).count()
    }

    /// The same cloud with every point mapped by `t` (e.g. `T_world_cam`).
    pub fn transformed(&self, t: &Iso3) -> OrganizedCloud {
        OrganizedCloud {
            width: self.width,
            height: self.height,
            points: self.points.iter().map(|p| p.map(|p| t * p)).collect(),
        }
    }
}

/// The frame's organised cloud in the camera frame (eq. 2).
pub fn deproject(frame: &DepthFrame) -> OrganizedCloud {
    let k = &frame.intrinsics;
    let w = k.width as usize;
    let points = frame
        .depth
        .iter()
        .enumerate()
        .map(|(i, &z)| {
            (z > 0.0 && z.is_finite())
                .then(|| pixel_to_camera(k, (i % w) as f32, (i / w) as f32, z))
        })
        .collect();
    OrganizedCloud {
        width: k.width,
        height: k.height,
        points,
    }
}

/// The frame's organised cloud in the world frame (eq. 2, then `T_world_cam`).
pub fn deproject_world(frame: &DepthFrame) -> OrganizedCloud {
    deproject(frame).transformed(&frame.t_world_cam)
}

/// The world-frame points of the pixels with a return.
pub fn world_points(frame: &DepthFrame) -> Vec<Pt3> {
    deproject_world(frame).valid().collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Vec3;
    use crate::rng::Rng;

    fn frame() -> DepthFrame {
        let k = Intrinsics::default();
        let mut rng = Rng::new(4);
        let depth = (0..k.pixels())
            .map(|i| if i % 7 == 0 { 0.0 } else { rng.range(0.2, 1.5) })
            .collect();
        let t_world_cam = Iso3::new(Vec3::new(0.3, -0.1, 0.6), Vec3::new(2.5, 0.2, -0.4));
        DepthFrame {
            intrinsics: k,
            depth,
            t_world_cam,
            timestamp: 0.0,
            joints: vec![],
        }
    }

    #[test]
    fn project_deproject_round_trip() {
        let f = frame();
        let k = f.intrinsics;
        let cloud = deproject_world(&f);
        assert_eq!(cloud.count(), f.depth.iter().filter(|&&z| z > 0.0).count());
        for v in (0..k.height).step_by(13) {
            for u in (0..k.width).step_by(11) {
                let Some(p) = cloud.get(u, v) else { continue };
                let px = world_to_pixel(&k, &f.t_world_cam, &p).unwrap();
                assert_eq!(px.nearest(&k), Some((u, v)));
                assert!(
                    (px.u - u as f32).abs() < 1e-2 && (px.v - v as f32).abs() < 1e-2,
                    "{px:?} vs {u},{v}"
                );
                let z = f.depth[(v * k.width + u) as usize];
                assert!((px.z - z).abs() < 1e-4);
                let back = f.t_world_cam * pixel_to_camera(&k, px.u, px.v, px.z);
                assert!((back - p).norm() < 1e-4, "{}", (back - p).norm());
            }
        }
    }

    #[test]
    fn world_points_to_pixels_and_back() {
        let k = Intrinsics::default();
        let t = Iso3::new(Vec3::new(0.1, 0.2, 0.5), Vec3::new(3.0, 0.0, 0.3));
        let mut rng = Rng::new(8);
        for _ in 0..1000 {
            let pc = pixel_to_camera(
                &k,
                rng.range(0.0, 640.0),
                rng.range(0.0, 480.0),
                rng.range(0.1, 2.0),
            );
            let pw = t * pc;
            let px = world_to_pixel(&k, &t, &pw).unwrap();
            let back = t * pixel_to_camera(&k, px.u, px.v, px.z);
            assert!((back - pw).norm() < 1e-4);
        }
        assert!(camera_to_pixel(&k, &Pt3::new(0.0, 0.0, -1.0)).is_none());
    }

    #[test]
    fn principal_point_is_optical_axis() {
        let k = Intrinsics::default();
        let p = pixel_to_camera(&k, k.cx, k.cy, 0.7);
        assert_eq!((p.x, p.y, p.z), (0.0, 0.0, 0.7));
    }
}
