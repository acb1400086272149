//! Inverse kinematics of the 6- or 7-DOF chain within joint limits: Levenberg–Marquardt damped
//! least squares on the 6-D pose error, an active set for joints held at a limit, and seeded
//! random restarts within the limits; a 7-DOF arm's redundancy pulls its joints towards
//! mid-range in the Jacobian's null space (a 6-DOF arm has no null space: no pull). The answer
//! is definite: a solution within tolerance and limits, or `Error::Unreachable` with the best
//! residual reached.

use nalgebra::{SMatrix, Vector6};

use super::chain::{pose_error, to64, Iso64, Q64};
use super::kinematics::arm_q64;
use super::model::*;
use crate::error::{Error, Result};
use crate::math::Iso3;
use crate::rng::Rng;

/// Options of the IK solver.
#[derive(Clone, Debug, PartialEq)]
pub struct IkOptions {
    /// Largest accepted position error of the target frame's origin in metres.
    pub position_tolerance: f32,
    /// Largest accepted orientation error in radians.
    pub rotation_tolerance: f32,
    /// Iterations per attempt.
    pub max_iterations: usize,
    /// Attempts from random configurations after the one from the caller's seed.
    pub restarts: usize,
    /// Seed of the random restarts (same seed and inputs give the same answer).
    pub seed: u64,
    /// Gain of the null-space pull towards mid-range (0 turns it off; a 6-DOF arm has none).
    pub null_space_gain: f32,
}

impl Default for IkOptions {
    /// 1 mm, 0.5°, 100 iterations, 30 restarts.
    fn default() -> Self {
        IkOptions {
            position_tolerance: 1e-3,
            rotation_tolerance: 0.5f32.to_radians(),
            max_iterations: 100,
            restarts: 30,
            seed: 0,
            null_space_gain: 0.05,
        }
    }
}

/// A converged IK solution with its residual.
#[derive(Clone, Debug, PartialEq)]
pub struct IkSolution {
    /// Arm joint positions, within limits.
    pub q: ArmQ,
    /// Position error of the target frame's origin in metres.
    pub position_error: f32,
    /// Orientation error in radians.
    pub rotation_error: f32,
    /// Attempts used (1 = converged from the caller's seed).
    pub attempts: usize,
    /// Iterations over all attempts.
    pub iterations: usize,
}

/// Result of one attempt.
struct Attempt {
    q: Q64,
    pos_err: f64,
    rot_err: f64,
    iterations: usize,
}

impl RobotModel {
    /// Joint positions that put the tcp (grasp frame) at `t_world_tcp`, starting from `seed`.
    pub fn ik(&self, t_world_tcp: &Iso3, seed: &[f32], opts: &IkOptions) -> Result<ArmQ> {
        Ok(self
            .ik_solution(t_world_tcp, &self.t_hand_tcp, "tcp", seed, opts)?
            .q)
    }

    /// Joint positions that put the camera optical frame at `t_world_cam`.
    pub fn ik_camera(&self, t_world_cam: &Iso3, seed: &[f32], opts: &IkOptions) -> Result<ArmQ> {
        Ok(self
            .ik_solution(t_world_cam, &self.t_hand_cam, "camera", seed, opts)?
            .q)
    }

    /// Joint positions that put a frame fixed to the hand (`T_hand_frame`) at `t_world_frame`.
    pub fn ik_frame(
        &self,
        t_world_frame: &Iso3,
        t_hand_frame: &Iso3,
        seed: &[f32],
        opts: &IkOptions,
    ) -> Result<ArmQ> {
        Ok(self
            .ik_solution(t_world_frame, t_hand_frame, "frame", seed, opts)?
            .q)
    }

    /// The full IK answer for a frame fixed to the hand; `label` names the frame in errors.
    pub fn ik_solution(
        &self,
        t_world_frame: &Iso3,
        t_hand_frame: &Iso3,
        label: &str,
        seed: &[f32],
        opts: &IkOptions,
    ) -> Result<IkSolution> {
        let n = self.dof();
        let q0 = arm_q64(seed, n)?;
        if !(opts.position_tolerance > 0.0 && opts.rotation_tolerance > 0.0) {
            return Err(Error::invalid("IK options", "tolerances must be positive"));
        }
        let target = to64(t_world_frame);
        if !target
            .translation
            .vector
            .iter()
            .chain(target.rotation.coords.iter())
            .all(|v| v.is_finite())
        {
            return Err(Error::invalid("IK target", "pose has a non-finite value"));
        }
        let tool = self.chain.t_link7_hand * to64(t_hand_frame);
        let (pt, rt) = (
            opts.position_tolerance as f64,
            opts.rotation_tolerance as f64,
        );
        let p = t_world_frame.translation.vector;
        let describe = |pos: f64, rot: f64, attempts: usize| {
            format!(
                "{label} pose at ({:.3}, {:.3}, {:.3}) m: best residual {:.1} mm / {:.2}° after {attempts} attempts (tolerance {:.1} mm / {:.2}°)",
                p.x,
                p.y,
                p.z,
                pos * 1e3,
                rot.to_degrees(),
                pt * 1e3,
                rt.to_degrees()
            )
        };

        // Quick rejection: beyond the chain's reach from the first joint.
        let base = self.chain.pre[0].translation.vector;
        let dist = (target.translation.vector - base).norm();
        let reach = self.chain.reach_bound(&tool);
        if dist > reach + pt {
            return Err(Error::Unreachable(format!(
                "{} (the target is {dist:.3} m from the first joint, reach at most {reach:.3} m)",
                describe(dist - reach, 0.0, 0)
            )));
        }

        let mut rng = Rng::new(opts.seed);
        let (lo, hi) = (self.chain.lower, self.chain.upper);
        let mut best: Option<Attempt> = None;
        let mut iterations = 0;
        for attempt in 0..=opts.restarts {
            let start = if attempt == 0 {
                q0
            } else {
                std::array::from_fn(|i| {
                    if i >= n {
                        return 0.0;
                    }
                    let m = 0.05 * (hi[i] - lo[i]);
                    lo[i] + m + (hi[i] - lo[i] - 2.0 * m) * rng.f64()
                })
            };
            let a = self.ik_attempt(&target, &tool, start, opts);
            iterations += a.iterations;
            if a.pos_err <= pt && a.rot_err <= rt {
                return Ok(IkSolution {
                    q: ArmQ::from_fn(n, |i| a.q[i] as f32),
                    position_error: a.pos_err as f32,
                    rotation_error: a.rot_err as f32,
                    attempts: attempt + 1,
                    iterations,
                });
            }
            let better = match &best {
                None => true,
                Some(b) => a.pos_err / pt + a.rot_err / rt < b.pos_err / pt + b.rot_err / rt,
            };
            if better {
                best = Some(a);
            }
        }
        let b = best.expect("at least one attempt");
        Err(Error::Unreachable(describe(
            b.pos_err,
            b.rot_err,
            opts.restarts + 1,
        )))
    }

    /// One damped least-squares descent from `start`, clamped to the limits.
    fn ik_attempt(&self, target: &Iso64, tool: &Iso64, start: Q64, opts: &IkOptions) -> Attempt {
        let c = &self.chain;
        let (pt, rt) = (
            opts.position_tolerance as f64,
            opts.rotation_tolerance as f64,
        );
        // Orientation weight: one rotation tolerance costs as much as one position tolerance.
        let rho = (pt / rt).clamp(0.02, 0.5);
        let weigh =
            |e: &Vector6<f64>| Vector6::new(e[0], e[1], e[2], rho * e[3], rho * e[4], rho * e[5]);
        let errs = |e: &Vector6<f64>| (e.fixed_rows::<3>(0).norm(), e.fixed_rows::<3>(3).norm());
        let tight = |e: &Vector6<f64>| {
            let (p, r) = errs(e);
            p <= 0.05 * pt && r <= 0.05 * rt
        };
        let mid: Q64 = std::array::from_fn(|i| 0.5 * (c.lower[i] + c.upper[i]));
        let half_range: Q64 = std::array::from_fn(|i| 0.5 * (c.upper[i] - c.lower[i]));
        let k_null = if c.n < MAX_DOF {
            0.0
        } else {
            opts.null_space_gain as f64
        };
        // The chain's joints; entries past a 6-DOF chain's sixth stay out of every step.
        let joints: [bool; MAX_DOF] = std::array::from_fn(|i| i < c.n);

        let mut q: Q64 = std::array::from_fn(|i| start[i].clamp(c.lower[i], c.upper[i]));
        let mut fk = c.fk(&q, tool);
        let mut e = pose_error(target, &fk.tool);
        let mut ew = weigh(&e);
        let mut cost = 0.5 * ew.norm_squared();
        let mut mu = 1.0;
        let mut checkpoint = cost;
        let mut it = 0;
        while it < opts.max_iterations && !tight(&e) {
            it += 1;
            let mut j = fk.jacobian();
            for r in 3..6 {
                for col in 0..MAX_DOF {
                    j[(r, col)] *= rho;
                }
            }
            let lambda = mu * (cost + 1e-6);
            let mut free = joints;
            let mut dq = [0.0; MAX_DOF];
            for _pass in 0..3 {
                let mut jf = j;
                for (col, f) in free.iter().enumerate() {
                    if !f {
                        jf.fixed_view_mut::<6, 1>(0, col).fill(0.0);
                    }
                }
                let a = jf * jf.transpose() + SMatrix::<f64, 6, 6>::identity() * lambda;
                let Some(chol) = a.cholesky() else { break };
                let mut step = jf.transpose() * chol.solve(&ew);
                if k_null > 0.0 {
                    let z = SMatrix::<f64, MAX_DOF, 1>::from_fn(|i, _| {
                        if free[i] {
                            k_null * (mid[i] - q[i]) / half_range[i]
                        } else {
                            0.0
                        }
                    });
                    step += z - jf.transpose() * chol.solve(&(jf * z));
                }
                let mut changed = false;
                for i in 0..MAX_DOF {
                    dq[i] = if free[i] { step[i] } else { 0.0 };
                    let pushing_out =
                        (q[i] <= c.lower[i] && dq[i] < 0.0) || (q[i] >= c.upper[i] && dq[i] > 0.0);
                    if free[i] && pushing_out {
                        free[i] = false;
                        changed = true;
                    }
                }
                if !changed {
                    break;
                }
            }
            let largest = dq.iter().fold(0.0f64, |m, v| m.max(v.abs()));
            if largest > 0.4 {
                dq.iter_mut().for_each(|v| *v *= 0.4 / largest);
            }
            let q_new: Q64 = std::array::from_fn(|i| (q[i] + dq[i]).clamp(c.lower[i], c.upper[i]));
            let fk_new = c.fk(&q_new, tool);
            let e_new = pose_error(target, &fk_new.tool);
            let ew_new = weigh(&e_new);
            let cost_new = 0.5 * ew_new.norm_squared();
            if cost_new < cost {
                (q, fk, e, ew, cost) = (q_new, fk_new, e_new, ew_new, cost_new);
                mu = (mu * 0.25).max(1.0);
            } else {
                mu *= 8.0;
                if mu > 1e7 {
                    break;
                }
            }
            // Abandon a descent that stalls far from the target (a restart does better).
            if it % 15 == 0 {
                let (p, r) = errs(&e);
                if cost > 0.7 * checkpoint && (p > pt || r > rt) {
                    break;
                }
                checkpoint = cost;
            }
        }
        let (pos_err, rot_err) = errs(&e);
        Attempt {
            q,
            pos_err,
            rot_err,
            iterations: it,
        }
    }
}
