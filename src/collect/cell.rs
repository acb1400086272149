//! What differs between collecting in the simulator and on a real arm, as a small trait the one
//! collection loop ([`super::run::run_loop`]) drives: readying the scene for an arrangement
//! (rebuilding or replaying it, or asking the operator), the truth a simulator knows, going
//! home around a push, and what follows a push.

use super::log::Log;
use super::records::{Progress, PushRecord};
use crate::error::{Error, Result};
use crate::grasp::cloud::Cloud;
use crate::hardware::Robot;
use crate::math::Iso3;
use crate::object::PlacedObject;
use crate::rng::Rng;
use crate::robot::RobotModel;

/// The simulator's truth about one arrangement.
pub struct CellTruth<'a> {
    /// Id, pose and object of everything on the table.
    pub on_table: Vec<(u32, Iso3, &'a PlacedObject)>,
    /// Height of the table top.
    pub table_z: f32,
    /// The true object and table surfaces, sampled.
    pub cloud: Cloud,
}

/// Where pushes are planned and with which fingers.
pub struct PushFrame {
    /// Height of the table top (m).
    pub table_z: f32,
    /// Centre of the workspace on the table (xy, m): pushes aim inside it.
    pub center: [f32; 2],
    /// Finger length of the gripper that pushes (m).
    pub finger_length: f32,
}

/// The loop's running state, which a cell replaying pushes also writes to.
pub struct LoopState {
    /// The dataset's log.
    pub(crate) log: Log,
    /// Progress of this process.
    pub progress: Progress,
}

/// One cell the collection loop runs in: a simulated scene or a real arm with its operator.
pub trait CollectCell {
    /// The arm (behind the safety layer on a real cell).
    fn robot(&mut self) -> &mut dyn Robot;
    /// The arm's kinematic model.
    fn model(&self) -> &RobotModel;
    /// The first arrangement this process does, when the dataset holds `done` scenes.
    fn first(&self, done: u64) -> u64;
    /// Readies the scene for arrangement `k`; false when the operator quit.
    fn prepare(&mut self, k: u64, state: &mut LoopState) -> Result<bool>;
    /// Episode and push index of arrangement `k`, and its name in the manifest.
    fn place(&self, k: u64) -> (u64, u64, String);
    /// The true scene (objects sampled with `seed`), where the cell knows it.
    fn truth(&self, seed: u64) -> Result<Option<CellTruth<'_>>>;
    /// Whether a push follows arrangement `k`.
    fn push_follows(&self, k: u64) -> bool;
    /// The seed of the push planned after arrangement `k`.
    fn push_rng(&self, k: u64) -> Rng;
    /// Where pushes are planned, given the fitted table height.
    fn push_frame(&self, fitted_z: f32) -> PushFrame;
    /// Whether this process logs the push after arrangement `k` (its shard's arrangement).
    fn logs_push(&self, k: u64) -> bool;
    /// Brings the arm home with the gripper open.
    fn go_home(&mut self) -> Result<()>;
    /// Removes the objects that left the table; their ids.
    fn clear_fallen(&mut self) -> Result<Vec<u32>>;
    /// A push attempt failed with `e`: whether to try the next candidate.
    fn push_failed(&mut self, attempt: usize, e: &Error) -> Result<bool>;
    /// After arrangement `k` and its push (if one was made); false when the operator quit.
    fn after(&mut self, k: u64, push: Option<&PushRecord>) -> Result<bool>;
    /// The arrangement after `k`.
    fn next(&self, k: u64) -> u64;
}
