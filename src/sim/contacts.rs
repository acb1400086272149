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
