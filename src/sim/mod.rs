//! The simulated cell: scenes, the rapier world and `SimRobot`.

pub mod arm_build;
pub mod scene;
pub mod shapes;
pub mod world;
