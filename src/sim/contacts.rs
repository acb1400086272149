//! Contact queries on the [`World`]: which colliders touch (speculative contacts included, as the
//! judge's "touched another object" counts them) and which really press on each other.

use super::world::World;
use rapier3d::prelude::ColliderHandle;

/// Smallest contact force (N) of a real contact, for judging: a resting 10 g object presses on
/// the table with 0.1 N; speculative contacts carry none.
pub const TOUCH_FORCE: f32 = 0.01;

impl World {
    /// Whether two colliders are in contact now (an active contact point in the narrow phase).
    pub fn touching(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.phys
            .narrow_phase
            .contact_pair(a, b)
            .is_some_and(|p| p.has_any_active_contact())
    }

    /// Whether two colliders really touch: their contact carried force over the last step
    /// (at least [`TOUCH_FORCE`]); rapier also keeps speculative contacts, up to its prediction
    /// distance (2 mm) apart, which carry none.
    pub fn in_contact(&self, a: ColliderHandle, b: ColliderHandle) -> bool {
        self.contact_force(a, b) >= TOUCH_FORCE
    }

    /// Ids of objects really touching any of the given colliders (see [`World::in_contact`]).
    pub fn objects_in_contact(&self, colliders: &[ColliderHandle]) -> Vec<u32> {
        self.objects
            .iter()
            .filter(|o| colliders.iter().any(|c| self.in_contact(*c, o.collider)))
            .map(|o| o.id)
            .collect()
    }

    /// Whether object `id` really touches the table.
    pub fn on_table_contact(&self, id: u32) -> bool {
        let (Some(t), Some(o)) = (self.table, self.objects.iter().find(|o| o.id == id)) else {
            return false;
        };
        self.in_contact(t, o.collider)
    }

    /// Magnitude of the contact force between two colliders over the last step (N).
    pub fn contact_force(&self, a: ColliderHandle, b: ColliderHandle) -> f32 {
        self.phys
            .narrow_phase
            .contact_pair(a, b)
            .map(|p| p.total_impulse_magnitude() / self.params.dt)
            .unwrap_or(0.0)
    }

    /// Ids of objects touching any of the given colliders.
    pub fn objects_touching(&self, colliders: &[ColliderHandle]) -> Vec<u32> {
        let mut out: Vec<u32> = self
            .objects
            .iter()
            .filter(|o| colliders.iter().any(|c| self.touching(*c, o.collider)))
            .map(|o| o.id)
            .collect();
        out.dedup();
        out
    }

    /// Ids of objects touching the table.
    pub fn objects_on_table(&self) -> Vec<u32> {
        match self.table {
            Some(t) => self.objects_touching(&[t]),
            None => vec![],
        }
    }
}

/// How a finger touches an object: force-carrying contact points, their force and how far
/// apart they lie on the finger (the size of the contact patch).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FingerContact {
    /// Contact points that carried force over the last step.
    pub points: usize,
    /// Total normal force (N).
    pub force: f32,
    /// Largest distance between two of those points (m).
    pub spread: f32,
}

impl World {
    /// The force-carrying contact of the colliders `finger` with collider `object`.
    pub fn finger_contact(
        &self,
        finger: &[ColliderHandle],
        object: ColliderHandle,
    ) -> FingerContact {
        let mut pts: Vec<crate::math::Pt3> = vec![];
        let mut force = 0.0;
        for &f in finger {
            let Some(pair) = self.phys.narrow_phase.contact_pair(f, object) else {
                continue;
            };
            let finger_first = pair.collider1 == f;
            let pose = crate::math::from_pose(self.phys.colliders[f].position());
            for m in pair.manifolds() {
                for p in &m.points {
                    if p.data.impulse <= 0.0 {
                        continue;
                    }
                    force += p.data.impulse / self.params.dt;
                    let local = if finger_first { p.local_p1 } else { p.local_p2 };
                    pts.push(pose * crate::math::Pt3::from(crate::math::from_gvec(local)));
                }
            }
        }
        let mut spread: f32 = 0.0;
        for (i, a) in pts.iter().enumerate() {
            for b in &pts[i + 1..] {
                spread = spread.max((a - b).norm());
            }
        }
        FingerContact {
            points: pts.len(),
            force,
            spread,
        }
    }

    /// Mass (kg) and world centre of mass of object `id`.
    pub fn object_mass(&self, id: u32) -> Option<(f32, crate::math::Vec3)> {
        let o = self.objects.iter().find(|o| o.id == id)?;
        let b = &self.phys.bodies[o.body];
        Some((b.mass(), crate::math::from_gvec(b.center_of_mass())))
    }
}

impl crate::sim::sim_robot::SimRobot {
    /// Each finger's contact with object `id` (−y finger first), and the object's mass and
    /// world centre of mass.
    pub fn grip_contacts(&self, id: u32) -> Option<([FingerContact; 2], f32, crate::math::Vec3)> {
        let arm = self.world.arm.as_ref()?;
        let obj = self.world.objects.iter().find(|o| o.id == id)?.collider;
        let n = arm.link_colliders.len();
        let (m, com) = self.world.object_mass(id)?;
        Some((
            [n - 2, n - 1].map(|i| self.world.finger_contact(&arm.link_colliders[i], obj)),
            m,
            com,
        ))
    }
}
