//! Where an arm can point its gripper straight down: a grid over a box of the table, each point
//! tried at several yaws by IK within the joint limits.

use super::ik::IkOptions;
use super::model::RobotModel;
use crate::math::{frame_from_xy, Iso3, Vec3};

/// Yaws tried at each point (radians about the world z; the gripper is symmetric under π).
const YAWS: usize = 8;

/// Which grid points of a box an arm reaches with the gripper pointing straight down.
#[derive(Clone, Debug, PartialEq)]
pub struct TopDownReach {
    /// Grid x coordinates (m).
    pub xs: Vec<f32>,
    /// Grid y coordinates (m).
    pub ys: Vec<f32>,
    /// Height of the tcp (m).
    pub z: f32,
    /// `reached[j][i]`: point (`xs[i]`, `ys[j]`) is reached at some yaw.
    pub reached: Vec<Vec<bool>>,
}

impl TopDownReach {
    /// Fraction of the grid points reached.
    pub fn fraction(&self) -> f32 {
        let n = self.xs.len() * self.ys.len();
        let k = self.reached.iter().flatten().filter(|r| **r).count();
        k as f32 / n.max(1) as f32
    }

    /// The smallest x reached in any row, if any.
    pub fn min_x(&self) -> Option<f32> {
        self.reached
            .iter()
            .flat_map(|row| {
                row.iter()
                    .zip(&self.xs)
                    .filter(|(r, _)| **r)
                    .map(|(_, x)| *x)
            })
            .reduce(f32::min)
    }
}

/// The points of the grid over `[lo, hi]` (xy, m) with spacing `step` that `model` reaches with
/// the tcp at height `z` and the approach axis pointing straight down.
pub fn top_down_reach(
    model: &RobotModel,
    lo: [f32; 2],
    hi: [f32; 2],
    z: f32,
    step: f32,
) -> TopDownReach {
    let axis = |a: f32, b: f32| {
        let n = ((b - a) / step).floor().max(0.0) as usize + 1;
        (0..n).map(|k| a + k as f32 * step).collect::<Vec<_>>()
    };
    let (xs, ys) = (axis(lo[0], hi[0]), axis(lo[1], hi[1]));
    let opts = IkOptions {
        restarts: 10,
        ..IkOptions::default()
    };
    let reached = ys
        .iter()
        .map(|&y| {
            xs.iter()
                .map(|&x| {
                    (0..YAWS).any(|k| {
                        let yaw = std::f32::consts::PI * k as f32 / YAWS as f32;
                        let closing = Vec3::new(-yaw.sin(), yaw.cos(), 0.0);
                        let pose = Iso3::from_parts(
                            nalgebra::Translation3::new(x, y, z),
                            frame_from_xy(&-Vec3::z(), &closing),
                        );
                        model.ik(&pose, &model.home(), &opts).is_ok()
                    })
                })
                .collect()
        })
        .collect();
    TopDownReach { xs, ys, z, reached }
}
