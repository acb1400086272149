//! Forward kinematics: link poses, the tcp and camera poses (eq. 1) and the tcp Jacobian.

use nalgebra::SMatrix;

use super::chain::{to32, to64, Q64};
use super::model::*;
use crate::error::{Error, Result};
use crate::math::Iso3;

/// Geometric Jacobian of a frame: rows 0–2 linear velocity of its origin, rows 3–5 angular
/// velocity, both in the world frame; one column per arm joint (for a 6-DOF arm the seventh
/// column is zero).
pub type Jacobian = SMatrix<f32, 6, MAX_DOF>;

/// Checks an arm configuration's length (`n` arm joints, or `n + 2` with the fingers) and
/// values and widens it to f64 (zeros past `n`).
pub(super) fn arm_q64(q: &[f32], n: usize) -> Result<Q64> {
    if q.len() != n && q.len() != n + 2 {
        return Err(Error::invalid(
            "joint positions",
            format!(
                "expected {n} arm joints (or {} with the fingers), got {}",
                n + 2,
                q.len()
            ),
        ));
    }
    if let Some(i) = q.iter().position(|v| !v.is_finite()) {
        return Err(Error::invalid(
            "joint positions",
            format!("value {i} is {}", q[i]),
        ));
    }
    Ok(std::array::from_fn(
        |i| if i < n { q[i] as f64 } else { 0.0 },
    ))
}

impl RobotModel {
    /// `T_world_hand` (the flange frame) for arm joints `q` (one per arm joint; with the two
    /// fingers' values after them accepted, fingers ignored).
    pub fn hand_pose(&self, q: &[f32]) -> Result<Iso3> {
        let q = arm_q64(q, self.dof())?;
        Ok(to32(&(self.chain.fk_link7(&q) * self.chain.t_link7_hand)))
    }

    /// `T_world_tcp`: the grasp frame at full opening.
    pub fn tcp_pose(&self, q: &[f32]) -> Result<Iso3> {
        Ok(self.hand_pose(q)? * self.t_hand_tcp)
    }

    /// `T_world_cam = T_world_hand · T_hand_cam` (the paper's eq. 1): the camera optical frame.
    pub fn camera_pose(&self, q: &[f32]) -> Result<Iso3> {
        Ok(self.hand_pose(q)? * self.t_hand_cam)
    }

    /// Geometric Jacobian of the tcp frame (see [`Jacobian`]).
    pub fn tcp_jacobian(&self, q: &[f32]) -> Result<Jacobian> {
        self.frame_jacobian(q, &self.t_hand_tcp)
    }

    /// Geometric Jacobian of any frame fixed to the hand, given as `T_hand_frame`.
    pub fn frame_jacobian(&self, q: &[f32], t_hand_frame: &Iso3) -> Result<Jacobian> {
        let q = arm_q64(q, self.dof())?;
        let tool = self.chain.t_link7_hand * to64(t_hand_frame);
        Ok(self.chain.fk(&q, &tool).jacobian().cast::<f32>())
    }

    /// Every joint's position for `q`: arm joints from `q[..n]`, fingers from `q[n..n + 2]` when
    /// given, else fully open (the right finger follows its `<mimic>`); fixed joints 0.
    pub fn joint_positions(&self, q: &[f32]) -> Result<Vec<f32>> {
        let n = self.dof();
        arm_q64(q, n)?;
        let mut pos = vec![0.0; self.joints.len()];
        for (k, &j) in self.arm.iter().enumerate() {
            pos[j] = q[k];
        }
        let [l, r] = self.fingers;
        if q.len() == n + 2 {
            pos[l] = q[n];
            pos[r] = q[n + 1];
        } else {
            [pos[l], pos[r]] = self.open_finger_positions();
        }
        Ok(pos)
    }

    /// `T_world_link` of every link, in the order of [`RobotModel::links`]; `q` as in
    /// [`RobotModel::joint_positions`].
    pub fn link_poses(&self, q: &[f32]) -> Result<Vec<Iso3>> {
        let pos = self.joint_positions(q)?;
        let mut poses = vec![Iso3::identity(); self.links.len()];
        for i in 1..self.links.len() {
            let ji = self.links[i]
                .parent_joint
                .expect("only the root has no parent");
            let j = &self.joints[ji];
            let p = self.links[..i]
                .iter()
                .position(|l| l.name == j.parent)
                .expect("parents come first");
            poses[i] = poses[p] * j.transform(pos[ji]);
        }
        Ok(poses)
    }

    /// `T_world_link` of one link by name; `q` as in [`RobotModel::joint_positions`].
    pub fn link_pose(&self, q: &[f32], name: &str) -> Result<Iso3> {
        let i = self
            .links
            .iter()
            .position(|l| l.name == name)
            .ok_or_else(|| {
                Error::invalid(
                    "link name",
                    format!("`{name}` is not a link of {} ({})", self.name, self.source),
                )
            })?;
        Ok(self.link_poses(q)?[i])
    }
}
