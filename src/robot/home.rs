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
pub(super) const NOMINAL_HOME: ArmQ = [0.0, 0.446, 0.0, -1.737, 0.0, 0.959, 0.0];

/// The home tcp pose: at [`HOME_TCP_POSITION`], approach straight down (−z), closing axis +y.
pub fn home_tcp_pose() -> Iso3 {
    let [x, y, z] = HOME_TCP_POSITION;
    Iso3::from_parts(
        nalgebra::Translation3::new(x, y, z),
        frame_from_xy(&-Vec3::z(), &Vec3::y()),
    )
}

/// Solves the home configuration of `model`: IK from `seed`, else from restarts; `None` when
/// the home pose is out of reach.
pub(super) fn solve_home(model: &RobotModel, seed: &ArmQ) -> Option<ArmQ> {
    let nominal = model.clamp(seed);
    let tight = IkOptions {
        position_tolerance: 1e-5,
        rotation_tolerance: 1e-5,
        restarts: 0,
        ..IkOptions::default()
    };
    model
        .ik(&home_tcp_pose(), &nominal, &tight)
        .or_else(|_| model.ik(&home_tcp_pose(), &nominal, &IkOptions::default()))
        .ok()
}
