//! The simulated cell: scenes, the rapier world and `SimRobot`.

pub mod scene;
pub mod shapes;
