//! Entity paths of the scene, so every module logs into the same tree.

/// Root of the 3D scene (z up).
pub const WORLD: &str = "world";
/// The table top.
pub const TABLE: &str = "world/table";
/// Parent of the objects (`world/objects/03`, see [`object`]).
pub const OBJECTS: &str = "world/objects";
/// Parent of the arm's links (`world/robot/link4`, see [`link`]).
pub const ROBOT: &str = "world/robot";
/// The wrist depth camera (pose, frustum; the depth image is its child `depth`).
pub const CAMERA: &str = "world/camera";
/// A fused or single-view point cloud.
pub const CLOUD: &str = "world/cloud";
/// Parent of grasp visualisations (`world/grasps/candidates`, `world/grasps/chosen`).
pub const GRASPS: &str = "world/grasps";
/// Grasp candidates, coloured by score.
pub const CANDIDATES: &str = "world/grasps/candidates";
/// The grasp chosen for execution.
pub const CHOSEN: &str = "world/grasps/chosen";
/// Parent of time-series plots (`plots/loss`, `plots/success_rate`).
pub const PLOTS: &str = "plots";
/// Text log of events.
pub const LOG: &str = "log";

/// `world/objects/NN` for object `i` (two digits, so they sort).
pub fn object(i: usize) -> String {
    format!("{OBJECTS}/{i:02}")
}

/// `world/robot/linkN` for link `i` of the arm.
pub fn link(i: usize) -> String {
    format!("{ROBOT}/link{i}")
}

/// `plots/NAME` for a time series.
pub fn plot(name: &str) -> String {
    format!("{PLOTS}/{name}")
}
