//! The approach geometry: how the hand comes to a grasp and leaves with it. The planner checks
//! exactly this path and the executor drives it, so both take the one struct.

use super::gripper::GripperGeometry;
use crate::math::Iso3;
use serde::{Deserialize, Serialize};

/// Pre-grasp distance, opening margin, descent waypoint and lift of every grasp attempt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Approach {
    /// Pre-grasp distance back along the approach axis (m).
    pub pregrasp: f32,
    /// Extra opening beyond the width measured between the fingers (m).
    pub open_margin: f32,
    /// The hand first goes to a waypoint above the pre-grasp pose, this high above the grasp
    /// (m), when that is higher than the pre-grasp pose, and descends to it in a straight line
    /// (so the joint-space move does not sweep low over the neighbours). 0 turns it off.
    pub approach_height: f32,
    /// Lift height (m).
    pub lift: f32,
}

impl Default for Approach {
    fn default() -> Self {
        Approach {
            pregrasp: 0.10,
            open_margin: 0.016,
            approach_height: 0.15,
            lift: 0.10,
        }
    }
}

impl Approach {
    /// The opening the fingers take before the approach for a grasp of `width`.
    pub fn opening(&self, width: f32, gripper: &GripperGeometry) -> f32 {
        (width + self.open_margin).min(gripper.max_opening)
    }

    /// The pre-grasp pose: `grasp` moved back `pregrasp` along its approach axis.
    pub fn pre_grasp(&self, grasp: &Iso3, gripper: &GripperGeometry) -> Iso3 {
        gripper.retreat(grasp, self.pregrasp)
    }

    /// The waypoint above the pre-grasp pose `pre` (same orientation, `approach_height` above
    /// the grasp), when that is more than 1 cm higher than `pre`.
    pub fn waypoint(&self, grasp: &Iso3, pre: &Iso3) -> Option<Iso3> {
        let z = grasp.translation.vector.z + self.approach_height;
        (self.approach_height > 0.0 && z > pre.translation.vector.z + 0.01).then(|| {
            let mut wp = *pre;
            wp.translation.vector.z = z;
            wp
        })
    }

    /// Checks that every distance is finite and not negative; the error names the field.
    pub fn check(&self) -> std::result::Result<(), String> {
        for (name, v) in [
            ("pregrasp", self.pregrasp),
            ("open_margin", self.open_margin),
            ("approach_height", self.approach_height),
            ("lift", self.lift),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("approach.{name} must be a distance ≥ 0 m, got {v}"));
            }
        }
        Ok(())
    }
}
