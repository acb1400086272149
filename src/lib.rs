//! ssgrasp: a harness for self-supervised 6-DOF grasp learning (Peng et al.), with a rapier
//! world standing in for the robot cell.

pub mod camera;
pub mod error;
pub mod grasp;
pub mod hardware;
pub mod math;
pub mod rng;
pub mod robot;
pub mod sim;

pub use error::{Error, Result};
