//! ssgrasp: a harness for self-supervised 6-DOF grasp learning (Peng et al.), with a rapier
//! world standing in for the robot cell.

pub mod camera;
pub mod cli;
pub mod collect;
pub mod dataset;
pub mod error;
pub mod grasp;
pub mod hardware;
pub mod jobs;
pub mod json;
pub mod learn;
pub mod math;
pub mod memory;
pub mod object;
pub mod outputs;
pub mod par;
pub mod plan;
pub mod recon;
pub mod rng;
pub mod robot;
pub mod robot_file;
pub mod ros;
pub mod settings;
pub mod sim;
pub mod trial;
pub mod viz;

pub use error::{Error, Result};
