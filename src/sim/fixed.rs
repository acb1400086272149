//! The world's fixed bodies besides the arm's base: the table, and the open box VGN drops
//! its piles into (removed once they settle).

use super::world::{World, GROUP_SCENE};
use crate::math::{to_gvec, Vec3};
use rapier3d::prelude::*;

impl World {
    /// Adds the table as a fixed box whose top is at `top` (world z), centred at (cx, cy).
    pub fn add_table(
        &mut self,
        top: f32,
        center: [f32; 2],
        size: [f32; 2],
        thickness: f32,
        friction: f32,
    ) {
        let body = self
            .phys
            .insert_body(RigidBodyBuilder::fixed().translation(to_gvec(&Vec3::new(
                center[0],
                center[1],
                top - thickness * 0.5,
            ))));
        let col = ColliderBuilder::cuboid(size[0] * 0.5, size[1] * 0.5, thickness * 0.5)
            .friction(friction)
            .collision_groups(InteractionGroups::new(
                GROUP_SCENE,
                Group::ALL,
                InteractionTestMode::And,
            ))
            .build();
        self.table = Some(self.phys.insert_collider(col, Some(body)));
        self.table_top = top;
    }

    /// Adds a fixed open box standing on the table: four walls of `height` and `thickness`
    /// around an inside of `inner` (x, y) centred at `center`; returns its body, for
    /// [`World::remove_fixed`].
    pub fn add_box_walls(
        &mut self,
        center: [f32; 2],
        inner: [f32; 2],
        height: f32,
        thickness: f32,
    ) -> RigidBodyHandle {
        let (hx, hy, hz, t) = (
            inner[0] * 0.5,
            inner[1] * 0.5,
            height * 0.5,
            thickness * 0.5,
        );
        let body = self
            .phys
            .insert_body(RigidBodyBuilder::fixed().translation(to_gvec(&Vec3::new(
                center[0],
                center[1],
                self.table_top + hz,
            ))));
        let walls = [
            (Vec3::new(hx + t, 0.0, 0.0), [t, hy + 2.0 * t, hz]),
            (Vec3::new(-hx - t, 0.0, 0.0), [t, hy + 2.0 * t, hz]),
            (Vec3::new(0.0, hy + t, 0.0), [hx, t, hz]),
            (Vec3::new(0.0, -hy - t, 0.0), [hx, t, hz]),
        ];
        for (at, [a, b, c]) in walls {
            let col = ColliderBuilder::cuboid(a, b, c)
                .translation(to_gvec(&at))
                .friction(0.5)
                .collision_groups(InteractionGroups::new(
                    GROUP_SCENE,
                    Group::ALL,
                    InteractionTestMode::And,
                ))
                .build();
            self.phys.insert_collider(col, Some(body));
        }
        body
    }

    /// Removes a fixed body added by [`World::add_box_walls`] and wakes the objects, so
    /// what leaned on it falls.
    pub fn remove_fixed(&mut self, body: RigidBodyHandle) {
        self.phys.remove_body_with_colliders(body, true);
        for o in &self.objects {
            self.phys.bodies[o.body].wake_up(true);
        }
    }
}
