//! The simulated cell: scenes, the rapier world and `SimRobot`.

pub mod arm_build;
pub mod cell;
pub mod contacts;
pub mod fixed;
pub mod record;
pub mod robot_config;
pub mod sim_robot;
pub mod soft_finger;
pub mod truth;
pub mod world;
