//! Grasp trials: the executor (over the `Robot` trait), the two protocols written once over a
//! cell, the simulated cell judged from truth, and the operator-judged real cell.

pub mod executor;
pub mod judge;
pub mod operator;
pub mod protocol;
pub mod results;
pub mod seeds;
pub mod sim_cell;

pub use executor::{execute, ExecConfig, Grasp, Phase};
pub use judge::{judge_attempt, Failure, JudgeOptions, Verdict};
pub use protocol::{run_trial, Mode, Protocol, TrialCell, TrialRun};
pub use results::{results_markdown, write_results, Attempt, Results};
