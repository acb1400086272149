//! The parallel two-finger gripper's geometry: the single source used by sampling, collision
//! checks, closing-region crops, the URDF check and the simulator.
//!
//! Grasp frame (GPD / PointNetGPD): origin at the centre of the closing region, x = approach
//! (into the object), y = closing axis (finger motion), z = x × y.

use crate::math::{Iso3, Pt3};
use serde::{Deserialize, Serialize};

/// Widest opening (m) a gripper of this harness may have; a URDF that opens wider is refused.
pub const MAX_PLAUSIBLE_OPENING: f32 = 0.3;

/// Dimensions of the gripper in metres, expressed in the grasp frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GripperGeometry {
    /// Largest distance between the inner finger faces (the paper: ≈ 7 cm).
    pub max_opening: f32,
    /// Finger length along the approach axis x.
    pub finger_length: f32,
    /// Finger extent along z (the finger pad's width).
    pub finger_width: f32,
    /// Finger thickness along the closing axis y.
    pub finger_thickness: f32,
    /// Palm thickness along x, behind the finger roots.
    pub palm_depth: f32,
    /// Palm extent along z.
    pub palm_width: f32,
}

impl Default for GripperGeometry {
    /// The gripper of `robots/ssgrasp_arm.urdf`.
    fn default() -> Self {
        GripperGeometry {
            max_opening: 0.07,
            finger_length: 0.05,
            finger_width: 0.02,
            finger_thickness: 0.01,
            palm_depth: 0.02,
            palm_width: 0.04,
        }
    }
}

/// An axis-aligned box in the grasp frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspBox {
    /// Lower corner.
    pub min: Pt3,
    /// Upper corner.
    pub max: Pt3,
}

impl GraspBox {
    /// Whether a grasp-frame point lies inside.
    pub fn contains(&self, p: &Pt3) -> bool {
        p.x >= self.min.x
            && p.x <= self.max.x
            && p.y >= self.min.y
            && p.y <= self.max.y
            && p.z >= self.min.z
            && p.z <= self.max.z
    }
    /// Centre of the box.
    pub fn center(&self) -> Pt3 {
        nalgebra::center(&self.min, &self.max)
    }
    /// Half extents.
    pub fn half_extents(&self) -> crate::math::Vec3 {
        (self.max - self.min) * 0.5
    }
}

impl GripperGeometry {
    /// The dimensions by name, in the order of the fields.
    pub fn dims(&self) -> [(&'static str, f32); 6] {
        [
            ("max_opening", self.max_opening),
            ("finger_length", self.finger_length),
            ("finger_width", self.finger_width),
            ("finger_thickness", self.finger_thickness),
            ("palm_depth", self.palm_depth),
            ("palm_width", self.palm_width),
        ]
    }

    /// The first of the first `n` dimensions (in [`GripperGeometry::dims`] order) in which
    /// `self` and `other` differ by more than `tol` (NaN always differs): name, ours, theirs.
    pub fn first_difference(
        &self,
        other: &Self,
        n: usize,
        tol: f32,
    ) -> Option<(&'static str, f32, f32)> {
        self.dims()
            .into_iter()
            .zip(other.dims())
            .take(n)
            .find(|((_, a), (_, b))| {
                let within = (a - b).abs() <= tol;
                !within
            })
            .map(|((name, a), (_, b))| (name, a, b))
    }

    /// The closing region for an opening `width`: between the inner finger faces, fingertip to palm.
    pub fn closing_region(&self, width: f32) -> GraspBox {
        let (l, w, h) = (
            self.finger_length * 0.5,
            width * 0.5,
            self.finger_width * 0.5,
        );
        GraspBox {
            min: Pt3::new(-l, -w, -h),
            max: Pt3::new(l, w, h),
        }
    }

    /// The two finger boxes (−y finger first) at opening `width`.
    pub fn fingers(&self, width: f32) -> [GraspBox; 2] {
        let (l, w, t, h) = (
            self.finger_length * 0.5,
            width * 0.5,
            self.finger_thickness,
            self.finger_width * 0.5,
        );
        [
            GraspBox {
                min: Pt3::new(-l, -w - t, -h),
                max: Pt3::new(l, -w, h),
            },
            GraspBox {
                min: Pt3::new(-l, w, -h),
                max: Pt3::new(l, w + t, h),
            },
        ]
    }

    /// The gripper's own boxes at `opening`: the two fingers, then the palm.
    pub fn boxes(&self, opening: f32) -> [GraspBox; 3] {
        let [f0, f1] = self.fingers(opening);
        [f0, f1, self.palm()]
    }

    /// The palm box behind the finger roots, spanning both fingers at maximum opening.
    pub fn palm(&self) -> GraspBox {
        let l = self.finger_length * 0.5;
        let w = self.max_opening * 0.5 + self.finger_thickness;
        let h = self.palm_width * 0.5;
        GraspBox {
            min: Pt3::new(-l - self.palm_depth, -w, -h),
            max: Pt3::new(-l, w, h),
        }
    }

    /// Distance from the grasp-frame origin back along −x to the palm's rear face, i.e. where the
    /// wrist flange sits.
    pub fn origin_to_palm_back(&self) -> f32 {
        self.finger_length * 0.5 + self.palm_depth
    }

    /// A pose back along the approach axis by `distance` (pre-grasp).
    pub fn retreat(&self, grasp: &Iso3, distance: f32) -> Iso3 {
        let back = grasp.rotation * crate::math::Vec3::new(-distance, 0.0, 0.0);
        Iso3::from_parts((grasp.translation.vector + back).into(), grasp.rotation)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn boxes_are_disjoint_and_ordered() {
        let g = GripperGeometry::default();
        let c = g.closing_region(g.max_opening);
        let [f0, f1] = g.fingers(g.max_opening);
        assert!((c.max.y - c.min.y - 0.07).abs() < 1e-6);
        assert!(f0.max.y <= c.min.y + 1e-7 && f1.min.y >= c.max.y - 1e-7);
        assert!(g.palm().max.x <= c.min.x + 1e-7);
        assert!(c.contains(&Pt3::origin()));
        assert!(!c.contains(&Pt3::new(0.0, 0.036, 0.0)));
    }
}
