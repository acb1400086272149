//! Soft-finger contact: torsional friction of the finger pads about the contact normal.
//! rapier's contacts are points: a pad touching a vertex or a thin edge of a convex piece is one
//! point, about which a gripped object turns freely (and multibody contacts get no twist
//! friction at all). A real pad is a compliant patch whose friction resists that turn up to
//! `γ·N` (the soft-finger model: γ ≈ 0.6·μ·patch radius). Each finger pressing on an object
//! gets a joint between the two that only carries a velocity motor about the contact normal,
//! its torque capped at `γ·N` with the normal force of the last step: Coulomb friction about
//! the normal, solved by rapier with the contacts.

use super::contacts::TOUCH_FORCE;
use super::world::World;
use crate::math::{from_gvec, from_pose, to_pose, Iso3, Vec3};
use rapier3d::prelude::*;

/// The default torsional friction coefficient of the pads (m): μ = 1 over a patch of about
/// 5 mm radius (γ ≈ 0.6·μ·a).
pub const FINGER_TORSION: f32 = 0.003;

/// The torsion joints in force: (finger body, object body, joint).
#[derive(Clone, Debug, Default)]
pub struct SoftPads {
    joints: Vec<(RigidBodyHandle, RigidBodyHandle, ImpulseJointHandle)>,
}

/// Damping of the torsion motor (acceleration-based, 1/s): large enough that a pad below its
/// torque cap holds the relative turn still, as static friction does (at 1000/s a gripped ball
/// still crept at 0.7 rad/s under 0.06 N·m).
const TORSION_DAMPING: f32 = 1.0e6;

impl World {
    /// Before a step: a torsion joint for each finger that pressed on an object over the last
    /// step, its cap `finger_torsion · N`; joints of pairs no longer pressing are removed.
    pub(super) fn update_pads(&mut self) {
        let gamma = self.params.finger_torsion;
        if gamma <= 0.0 {
            return;
        }
        let Some(arm) = &self.arm else {
            return;
        };
        let n = arm.links.len();
        if n < 3 {
            return;
        }
        let dt = self.params.dt;
        // (finger body, object body, normal force, world normal) of each pressing pair.
        let mut pressing: Vec<(RigidBodyHandle, RigidBodyHandle, f32, Vec3)> = vec![];
        for li in [n - 2, n - 1] {
            for o in &self.objects {
                let mut force = 0.0;
                let mut normal = Vec3::zeros();
                for &c in &arm.link_colliders[li] {
                    let Some(pair) = self.phys.narrow_phase.contact_pair(c, o.collider) else {
                        continue;
                    };
                    let sign = if pair.collider1 == c { 1.0 } else { -1.0 };
                    for m in pair.manifolds() {
                        let imp: f32 = m.points.iter().map(|p| p.data.impulse.max(0.0)).sum();
                        force += imp / dt;
                        normal += from_gvec(m.data.normal) * (sign * imp);
                    }
                }
                if force >= TOUCH_FORCE && normal.norm() > 0.0 {
                    pressing.push((arm.links[li], o.body, force, normal.normalize()));
                }
            }
        }
        let mut kept = vec![];
        for (f, o, h) in std::mem::take(&mut self.pads.joints) {
            let now = pressing.iter().position(|p| p.0 == f && p.1 == o);
            match (now, self.phys.impulse_joints.get_mut(h, false)) {
                (Some(i), Some(j)) => {
                    j.data
                        .set_motor_max_force(JointAxis::AngX, gamma * pressing[i].2);
                    pressing.swap_remove(i);
                    kept.push((f, o, h));
                }
                (None, Some(_)) => {
                    self.phys.impulse_joints.remove(h, false);
                }
                // Removed with its object.
                (_, None) => {}
            }
        }
        for (f, o, force, normal) in pressing {
            let t_f = from_pose(self.phys.bodies[f].position());
            let t_o = from_pose(self.phys.bodies[o].position());
            let axis = t_f.rotation.inverse() * normal;
            let rot = nalgebra::UnitQuaternion::rotation_between(&Vec3::x(), &axis).unwrap_or_else(
                || nalgebra::UnitQuaternion::from_axis_angle(&Vec3::z_axis(), std::f32::consts::PI),
            );
            let frame1 = Iso3::from_parts(nalgebra::Translation3::identity(), rot);
            let frame2 = t_o.inverse() * t_f * frame1;
            let mut data = GenericJointBuilder::new(JointAxesMask::empty())
                .local_frame1(to_pose(&frame1))
                .local_frame2(to_pose(&frame2))
                .contacts_enabled(true)
                .build();
            data.set_motor_model(JointAxis::AngX, MotorModel::AccelerationBased);
            data.set_motor_velocity(JointAxis::AngX, 0.0, TORSION_DAMPING);
            data.set_motor_max_force(JointAxis::AngX, gamma * force);
            let h = self.phys.impulse_joints.insert(f, o, data, true);
            kept.push((f, o, h));
        }
        self.pads.joints = kept;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::world::{JointBuild, JointKind, LinkBuild, PhysicsParams};
    use rapier3d::parry::shape::SharedShape;

    /// How far (degrees) a ball squeezed between two finger pads, its centre of mass 3 cm off
    /// the grip axis, turns about that axis in 1 s under gravity.
    fn turn_in_grip(torsion: f32) -> f32 {
        let mut w = World::new(PhysicsParams {
            finger_torsion: torsion,
            ..PhysicsParams::default()
        });
        let pad = LinkBuild {
            name: "pad".into(),
            inertials: vec![(0.05, Iso3::identity(), nalgebra::Matrix3::identity() * 1e-5)],
            shapes: vec![(Iso3::identity(), SharedShape::cuboid(0.025, 0.005, 0.01))],
        };
        let base = LinkBuild {
            name: "base".into(),
            inertials: vec![],
            shapes: vec![],
        };
        let finger = |y: f32, axis: f32| JointBuild {
            parent: 0,
            origin: Iso3::translation(0.0, y, 0.0),
            axis: Vec3::new(0.0, axis, 0.0),
            kind: JointKind::Prismatic,
            limits: [-0.05, 0.05],
            max_effort: 20.0,
        };
        w.add_articulation(
            &Iso3::identity(),
            &[base, pad.clone(), pad],
            &[finger(-0.03, 1.0), finger(0.03, -1.0)],
        )
        .unwrap();
        w.add_object(
            1,
            "ball",
            SharedShape::ball(0.02),
            &Iso3::identity(),
            0.2,
            1.0,
        )
        .unwrap();
        let col = w.objects[0].collider;
        w.phys.colliders[col].set_mass_properties(MassProperties::new(
            rapier3d::math::Vector::new(0.03, 0.0, 0.0),
            0.2,
            rapier3d::math::Vector::splat(3e-5),
        ));
        for i in 0..2 {
            w.set_joint_target(i, 0.02, Some(20.0)).unwrap();
        }
        for _ in 0..240 {
            w.step();
        }
        let q = w.object_pose(1).unwrap().rotation;
        q.angle().to_degrees()
    }

    #[test]
    fn pads_resist_turning_about_the_grip_axis() {
        let free = turn_in_grip(0.0);
        let soft = turn_in_grip(0.003);
        let weak = turn_in_grip(0.0005);
        // 0.2 kg at 3 cm: 0.059 N·m of gravity against 2 × 0.003 m × 20 N = 0.12 N·m, and
        // against 0.02 N·m (the cap holds: the pads slip).
        assert!(free > 30.0, "point contacts: turned {free:.1}°");
        assert!(soft < 5.0, "soft pads: turned {soft:.1}°");
        assert!(
            weak > 30.0,
            "pads below the gravity torque: turned {weak:.1}°"
        );
    }
}
