//! Grasp trials: the executor (over the `Robot` trait), the sim-only judge, experiments, and
//! operator-judged trials for a cell without simulator truth.

pub mod executor;
pub mod experiment;
pub mod judge;
pub mod operator;

pub use executor::{execute, ExecConfig, Grasp, Phase};
pub use judge::{judge_attempt, Failure, Verdict};
