//! Grasp trials: the executor (over the `Robot` trait), the sim-only judge, and experiments.

pub mod executor;
pub mod experiment;
pub mod judge;

pub use executor::{execute, ExecConfig, Grasp, Phase};
pub use judge::{judge_attempt, Failure, Verdict};
