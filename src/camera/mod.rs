//! The depth camera: intrinsics, depth frames, ray-cast rendering, noise and deprojection (eq. 2).

pub mod capture_io;
pub mod deproject;
pub mod noise;
mod ray_mesh;
mod ray_shapes;
pub mod raycast;

pub use capture_io::{CaptureWriter, Captures};
pub use deproject::{deproject, deproject_world, world_to_pixel, OrganizedCloud, Pixel};
pub use noise::NoiseModel;
pub use raycast::{DepthImage, RenderScene, NO_HIT};

use crate::math::Iso3;
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics of a depth camera (optical frame: x right, y down, z forward).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width in pixels.
    pub width: u32,
    /// Image height in pixels.
    pub height: u32,
    /// Focal length along x in pixels.
    pub fx: f32,
    /// Focal length along y in pixels.
    pub fy: f32,
    /// Principal point x in pixels.
    pub cx: f32,
    /// Principal point y in pixels.
    pub cy: f32,
}

impl Default for Intrinsics {
    /// A D435-like 640×480 depth stream (fx = fy = 540, as the peers' benchmark scene).
    fn default() -> Self {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 540.0,
            fy: 540.0,
            cx: 319.5,
            cy: 239.5,
        }
    }
}

impl Intrinsics {
    /// Number of pixels.
    pub fn pixels(&self) -> usize {
        self.width as usize * self.height as usize
    }

    /// Checks the values are usable (positive size and focal lengths, finite centre).
    pub fn validate(&self) -> Result<(), String> {
        if self.width == 0 || self.height == 0 {
            return Err(format!(
                "image size {}×{} is empty",
                self.width, self.height
            ));
        }
        for (name, v) in [("fx", self.fx), ("fy", self.fy)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} = {v} must be a positive number"));
            }
        }
        for (name, v) in [("cx", self.cx), ("cy", self.cy)] {
            if !v.is_finite() {
                return Err(format!("{name} = {v} must be finite"));
            }
        }
        Ok(())
    }
}

/// One depth image with the camera pose it was taken from.
#[derive(Clone, Debug)]
pub struct DepthFrame {
    /// Camera intrinsics.
    pub intrinsics: Intrinsics,
    /// Depth in metres along the optical z axis, row-major, 0 = no return.
    pub depth: Vec<f32>,
    /// Camera pose in the world (robot base) frame, from FK × hand-eye (eq. 1).
    pub t_world_cam: Iso3,
    /// Capture time in seconds (simulation time for `SimRobot`).
    pub timestamp: f64,
    /// Arm joint positions at capture, radians.
    pub joints: Vec<f32>,
}
