//! The arm's serial chain in f64, folded to one `fixed · rotation` step per arm joint (6 or 7,
//! in arrays of [`MAX_DOF`]): the fast path used by tcp forward kinematics, the Jacobian and IK.

use nalgebra::{Isometry3, SMatrix, Translation3, UnitQuaternion, Vector3, Vector6};

use super::arm_q::MAX_DOF;

/// f64 rigid transform.
pub(super) type Iso64 = Isometry3<f64>;
/// The 6×7 geometric Jacobian in f64 (rows: linear velocity, angular velocity; world frame);
/// columns past the chain's joint count are zero.
pub(super) type Jac64 = SMatrix<f64, 6, MAX_DOF>;
/// Joint values in f64 (entries past the chain's joint count are zero).
pub(super) type Q64 = [f64; MAX_DOF];

/// Serial chain: `T_world_link7 = Π pre[i] · Rot(axis[i], q[i])`.
#[derive(Clone, Debug)]
pub(super) struct Chain {
    /// Number of arm joints (6 or 7); the arrays hold zeros (identity) past it.
    pub n: usize,
    /// Fixed transform before joint i (fixed joints folded into the joint's origin).
    pub pre: [Iso64; MAX_DOF],
    /// Unit joint axes in each joint's frame.
    pub axis: [Vector3<f64>; MAX_DOF],
    /// Lower position limits.
    pub lower: Q64,
    /// Upper position limits.
    pub upper: Q64,
    /// `T_link7_hand`.
    pub t_link7_hand: Iso64,
}

/// A tool frame's pose and the frames of the joints that move it.
pub(super) struct ChainFk {
    /// `T_world_tool`.
    pub tool: Iso64,
    /// World position of each joint's frame origin.
    pub joint_pos: [Vector3<f64>; MAX_DOF],
    /// World direction of each joint's axis.
    pub joint_axis: [Vector3<f64>; MAX_DOF],
    /// Number of arm joints.
    pub n: usize,
}

impl Chain {
    /// Pose of `tool` (given in the link7 frame) and the joint frames, for positions `q`.
    pub fn fk(&self, q: &Q64, t_link7_tool: &Iso64) -> ChainFk {
        let mut t = Iso64::identity();
        let mut joint_pos = [Vector3::zeros(); MAX_DOF];
        let mut joint_axis = [Vector3::zeros(); MAX_DOF];
        for i in 0..self.n {
            t *= self.pre[i];
            joint_pos[i] = t.translation.vector;
            joint_axis[i] = t.rotation * self.axis[i];
            let r = UnitQuaternion::from_scaled_axis(self.axis[i] * q[i]);
            t *= Iso64::from_parts(Translation3::identity(), r);
        }
        ChainFk {
            tool: t * t_link7_tool,
            joint_pos,
            joint_axis,
            n: self.n,
        }
    }

    /// Pose of the last arm link.
    pub fn fk_link7(&self, q: &Q64) -> Iso64 {
        self.fk(q, &Iso64::identity()).tool
    }

    /// An upper bound on the distance from the first joint's origin to `tool`.
    pub fn reach_bound(&self, t_link7_tool: &Iso64) -> f64 {
        self.pre[1..self.n]
            .iter()
            .map(|p| p.translation.vector.norm())
            .sum::<f64>()
            + t_link7_tool.translation.vector.norm()
    }
}

impl ChainFk {
    /// Geometric Jacobian of the tool frame's origin and orientation.
    pub fn jacobian(&self) -> Jac64 {
        let p = self.tool.translation.vector;
        let mut j = Jac64::zeros();
        for i in 0..self.n {
            let a = self.joint_axis[i];
            let lin = a.cross(&(p - self.joint_pos[i]));
            j.fixed_view_mut::<3, 1>(0, i).copy_from(&lin);
            j.fixed_view_mut::<3, 1>(3, i).copy_from(&a);
        }
        j
    }
}

/// Pose error `target ⊖ current`: position difference and rotation vector (world frame) that
/// takes `current` onto `target`.
pub(super) fn pose_error(target: &Iso64, current: &Iso64) -> Vector6<f64> {
    let dp = target.translation.vector - current.translation.vector;
    let dq = target.rotation * current.rotation.inverse();
    let (mut w, mut v) = (dq.scalar(), dq.imag());
    if w < 0.0 {
        w = -w;
        v = -v;
    }
    let n = v.norm();
    let dr = if n < 1e-12 {
        v * 2.0
    } else {
        v * (2.0 * n.atan2(w) / n)
    };
    Vector6::new(dp.x, dp.y, dp.z, dr.x, dr.y, dr.z)
}

/// Converts an f32 transform to f64.
pub(super) fn to64(t: &crate::math::Iso3) -> Iso64 {
    t.cast::<f64>()
}

/// Converts an f64 transform to f32.
pub(super) fn to32(t: &Iso64) -> crate::math::Iso3 {
    t.cast::<f32>()
}
