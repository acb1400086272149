//! The ready pose: the gripper pointing straight down over the workspace.

use super::ik::IkOptions;
use super::model::{ArmQ, RobotModel};
use crate::math::{frame_from_xy, Iso3, Vec3};

/// Where the home pose puts the tcp, in metres in the world frame: high enough that the wrist
/// camera (0.43 m over the table) sees the table from x 0.30 to 0.70 m and y ±0.29 m, the
/// planner's whole default workspace box (from 0.3 m up it saw x 0.36–0.67 only, and objects
/// pushed to the box's edges left the view).
pub const HOME_TCP_POSITION: [f32; 3] = [0.465, 0.0, 0.4];

/// A nominal home for the default arm (elbow up, q1 = q3 = q5 = q7 = 0), refined by IK.
pub(super) const NOMINAL_HOME: [f32; 7] = [0.0, 0.446, 0.0, -1.737, 0.0, 0.959, 0.0];

/// The home tcp pose: at [`HOME_TCP_POSITION`], approach straight down (−z), closing axis +y.
pub fn home_tcp_pose() -> Iso3 {
    let [x, y, z] = HOME_TCP_POSITION;
    Iso3::from_parts(
        nalgebra::Translation3::new(x, y, z),
        frame_from_xy(&-Vec3::z(), &Vec3::y()),
    )
}

/// Solves the home configuration of `model`: IK from `seed`, else from restarts, for the home
/// pose and for it turned by π about the approach (the same for a parallel gripper), keeping the
/// solution farther from the joint limits; `None` when neither is in reach.
pub(super) fn solve_home(model: &RobotModel, seed: &ArmQ) -> Option<ArmQ> {
    let nominal = model.clamp(seed);
    let tight = IkOptions {
        position_tolerance: 1e-5,
        rotation_tolerance: 1e-5,
        restarts: 0,
        ..IkOptions::default()
    };
    let solve = |pose: &Iso3| {
        model
            .ik(pose, &nominal, &tight)
            .or_else(|_| model.ik(pose, &nominal, &IkOptions::default()))
            .ok()
    };
    let home = home_tcp_pose();
    let turned = home * Iso3::rotation(Vec3::x() * std::f32::consts::PI);
    // Squared distance from mid-range in units of each joint's half range.
    let (lo, hi) = (model.lower(), model.upper());
    let spread = |q: &ArmQ| -> f32 {
        (0..q.len())
            .map(|i| {
                let h = 0.5 * (hi[i] - lo[i]);
                ((q[i] - 0.5 * (hi[i] + lo[i])) / h).powi(2)
            })
            .sum()
    };
    match (solve(&home), solve(&turned)) {
        (Some(a), Some(b)) if spread(&b) < spread(&a) => Some(b),
        (Some(a), _) => Some(a),
        (None, b) => b,
    }
}
