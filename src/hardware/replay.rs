//! `ReplayRobot`: a recorded session (a ROS 2 bag) played back behind the [`Robot`] trait, so
//! the capture side of the loops (`capture`, `joint_state`, `tcp_pose`) runs on real data.
//! It cannot move: motion and gripper commands are refused with [`Error::Hardware`].

use super::{JointState, Robot};
use crate::camera::{DepthFrame, Intrinsics};
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::robot::RobotModel;
use crate::ros::bag::{read_session, ImportOptions, Session};
use std::path::Path;

/// Plays the matched frames of a recorded session in time order.
#[derive(Clone, Debug)]
pub struct ReplayRobot {
    model: RobotModel,
    session: Session,
    next: usize,
    joints: Vec<f32>,
    time: f64,
}

impl ReplayRobot {
    /// Plays `session` (from [`read_session`]); `model` gives joint names and FK.
    pub fn new(session: Session, model: RobotModel) -> Self {
        let joints = session
            .frames
            .first()
            .map(|f| f.joints.clone())
            .unwrap_or_default();
        let time = session.frames.first().map(|f| f.timestamp).unwrap_or(0.0);
        ReplayRobot {
            model,
            session,
            next: 0,
            joints,
            time,
        }
    }

    /// Reads the bag at `path` and plays it.
    pub fn open(path: &Path, model: RobotModel, opts: &ImportOptions) -> Result<Self> {
        let session = read_session(path, &model, opts)?;
        Ok(Self::new(session, model))
    }

    /// The session played (with its import report).
    pub fn session(&self) -> &Session {
        &self.session
    }

    /// Frames not yet captured.
    pub fn remaining(&self) -> usize {
        self.session.frames.len() - self.next
    }

    fn cannot(&self, what: &str) -> Error {
        Error::Hardware(format!(
            "the replay adapter plays a recording and cannot {what}"
        ))
    }
}

impl Robot for ReplayRobot {
    fn joint_state(&mut self) -> Result<JointState> {
        if self.joints.is_empty() {
            return Err(Error::Hardware(
                "the recording has no joint states (its poses came from TF)".into(),
            ));
        }
        Ok(JointState {
            names: self.model.arm_joint_names(),
            positions: self.joints.clone(),
            timestamp: self.time,
        })
    }

    fn move_joints(&mut self, _target: &[f32], _timeout: f64) -> Result<()> {
        Err(self.cannot("move the arm"))
    }

    fn move_pose(&mut self, _t: &Iso3, _timeout: f64) -> Result<()> {
        Err(self.cannot("move the arm"))
    }

    fn move_linear(&mut self, _t: &Iso3, _speed: f32, _timeout: f64) -> Result<()> {
        Err(self.cannot("move the arm"))
    }

    fn open_gripper(&mut self, _width: f32) -> Result<()> {
        Err(self.cannot("move the gripper"))
    }

    fn close_gripper(&mut self, _force: f32) -> Result<f32> {
        Err(self.cannot("move the gripper"))
    }

    fn gripper_width(&mut self) -> Result<f32> {
        Ok(self.model.max_opening())
    }

    fn wait(&mut self, seconds: f64) -> Result<()> {
        if seconds.is_finite() && seconds > 0.0 {
            self.time += seconds;
        }
        Ok(())
    }

    fn capture(&mut self) -> Result<DepthFrame> {
        let f = self.session.frames.get(self.next).cloned().ok_or_else(|| {
            Error::Hardware(format!(
                "the recording has no more frames (all {} played)",
                self.session.frames.len()
            ))
        })?;
        self.next += 1;
        if !f.joints.is_empty() {
            self.joints = f.joints.clone();
        }
        self.time = f.timestamp;
        Ok(f)
    }

    fn intrinsics(&self) -> Intrinsics {
        self.session.intrinsics
    }

    fn tcp_pose(&mut self) -> Result<Iso3> {
        let q = self.joint_state()?.positions;
        self.model.tcp_pose(&q)
    }
}
