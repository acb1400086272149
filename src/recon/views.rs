//! View planning: camera poses on a spherical cap around the workspace, looking at its centre.

use crate::math::{Iso3, Vec3};
use nalgebra::{Rotation3, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Where the views go: a spherical cap of `radius` around `center`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ViewSphere {
    /// Point the cameras look at (world, m).
    pub center: [f32; 3],
    /// Camera distance from the centre (m).
    pub radius: f32,
    /// Lowest and highest elevation above the horizontal (degrees).
    pub elevation_deg: [f32; 2],
    /// Azimuth range (degrees, 0 = +x, counter-clockwise seen from above).
    pub azimuth_deg: [f32; 2],
}

impl Default for ViewSphere {
    fn default() -> Self {
        ViewSphere {
            center: [0.5, 0.0, 0.02],
            radius: 0.45,
            elevation_deg: [35.0, 85.0],
            azimuth_deg: [90.0, 270.0],
        }
    }
}

impl ViewSphere {
    /// Checks the cap: a positive radius, elevations within (0, 90]° and ordered, finite values.
    pub fn validate(&self) -> std::result::Result<(), String> {
        let [lo, hi] = self.elevation_deg;
        let [a0, a1] = self.azimuth_deg;
        if !(self.radius.is_finite() && self.radius > 0.0) {
            return Err(format!("views.radius = {} m must be positive", self.radius));
        }
        if !(lo > 0.0 && lo <= hi && hi <= 90.0) {
            return Err(format!(
                "views.elevation_deg = [{lo}, {hi}] must be ordered within (0, 90] degrees"
            ));
        }
        if !(a0.is_finite()
            && a1.is_finite()
            && a0 <= a1
            && self.center.iter().all(|c| c.is_finite()))
        {
            return Err(format!(
                "views.azimuth_deg = [{a0}, {a1}] must be ordered and views.center finite"
            ));
        }
        Ok(())
    }
}

/// A camera pose (optical frame: x right, y down, z forward) at `eye` looking at `target`, with
/// its x axis horizontal (or along world y when looking straight down).
pub fn look_at(eye: &Vec3, target: &Vec3) -> Iso3 {
    let z = (target - eye).normalize();
    let up = Vec3::z();
    let mut x = z.cross(&up);
    if x.norm() < 1e-4 {
        x = Vec3::y().cross(&z);
    }
    let x = x.normalize();
    let y = z.cross(&x);
    let r = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[x, y, z]));
    Iso3::from_parts(
        Translation3::from(*eye),
        UnitQuaternion::from_rotation_matrix(&r),
    )
}

impl ViewSphere {
    /// `n` camera poses spread evenly (Fibonacci lattice) over the cap, each looking at the centre.
    pub fn views(&self, n: usize) -> Vec<Iso3> {
        let c = Vec3::from(self.center);
        let (e0, e1) = (
            self.elevation_deg[0].to_radians(),
            self.elevation_deg[1].to_radians(),
        );
        let (a0, a1) = (
            self.azimuth_deg[0].to_radians(),
            self.azimuth_deg[1].to_radians(),
        );
        let (z0, z1) = (e0.sin(), e1.sin());
        let golden = 0.618_034_f32;
        (0..n)
            .map(|i| {
                let t = (i as f32 + 0.5) / n as f32;
                let zs = z0 + (z1 - z0) * t;
                let el = zs.clamp(-1.0, 1.0).asin();
                let az = a0 + (a1 - a0) * ((i as f32 * golden).fract());
                let eye =
                    c + Vec3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin()) * self.radius;
                look_at(&eye, &c)
            })
            .collect()
    }
}

/// Rolls a camera pose about its optical axis by `angle` radians.
pub fn roll(t_world_cam: &Iso3, angle: f32) -> Iso3 {
    t_world_cam * Iso3::rotation(Vec3::z() * angle)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn views_look_at_centre_from_radius() {
        let s = ViewSphere::default();
        let views = s.views(30);
        assert_eq!(views.len(), 30);
        let c = Vec3::from(s.center);
        for v in &views {
            let eye = v.translation.vector;
            assert!(((eye - c).norm() - s.radius).abs() < 1e-4);
            let fwd = v.rotation * Vec3::z();
            assert!((fwd - (c - eye).normalize()).norm() < 1e-4);
            let x = v.rotation * Vec3::x();
            assert!(x.z.abs() < 1e-4, "camera x axis should be horizontal");
            let el = ((eye - c).z / s.radius).asin().to_degrees();
            assert!((34.9..=85.1).contains(&el), "elevation {el}");
        }
    }
}
