//! [`SimTruth`]: the only door to simulator truth (object poses, contacts), used to judge
//! trials and to measure data quality, never to make labels.

use crate::math::Iso3;
use crate::sim::sim_robot::SimRobot;

/// Privileged simulator truth: object poses and contacts. Used only to judge trials and to
/// measure data quality, never to make labels.
pub trait SimTruth {
    /// World pose of every object in the scene, by id.
    fn object_poses(&self) -> Vec<(u32, Iso3)>;
    /// Ids of objects the robot (any arm link or finger) touches now.
    fn objects_touching_robot(&self) -> Vec<u32>;
    /// Ids of objects touching the fingers now.
    fn objects_touching_fingers(&self) -> Vec<u32>;
    /// Whether object `id` touches the table now.
    fn touches_table(&self, id: u32) -> bool;
    /// Removes an object from the scene (after a successful grasp).
    fn remove_object(&mut self, id: u32) -> bool;
    /// Simulated time (s).
    fn time(&self) -> f64;
    /// Height of the table top (m).
    fn table_top(&self) -> f32;
    /// World pose of object `id`, if it is in the scene.
    fn object_pose(&self, id: u32) -> Option<Iso3>;
    /// Ids of the objects touching each finger now (−y finger first).
    fn objects_touching_each_finger(&self) -> [Vec<u32>; 2];
    /// Contact force (N) between each finger and object `id` now (−y finger first).
    fn finger_forces(&self, id: u32) -> [f32; 2];
    /// Ids of the objects each finger really touches now (no speculative contacts; −y finger
    /// first).
    fn objects_held_by_each_finger(&self) -> [Vec<u32>; 2];
    /// Whether object `id` really rests on the table now (no speculative contacts).
    fn rests_on_table(&self, id: u32) -> bool;
}

impl SimTruth for SimRobot {
    fn object_poses(&self) -> Vec<(u32, Iso3)> {
        self.world
            .objects
            .iter()
            .filter_map(|o| self.world.object_pose(o.id).map(|p| (o.id, p)))
            .collect()
    }

    fn objects_touching_robot(&self) -> Vec<u32> {
        let cols: Vec<_> = self
            .world
            .arm
            .iter()
            .flat_map(|a| a.link_colliders.iter().skip(1).flatten().copied())
            .collect();
        self.world.objects_touching(&cols)
    }

    fn objects_touching_fingers(&self) -> Vec<u32> {
        let cols: Vec<_> = self
            .world
            .arm
            .iter()
            .flat_map(|a| a.link_colliders.iter().rev().take(2).flatten().copied())
            .collect();
        self.world.objects_touching(&cols)
    }

    fn touches_table(&self, id: u32) -> bool {
        self.world.objects_on_table().contains(&id)
    }

    fn remove_object(&mut self, id: u32) -> bool {
        self.world.remove_object(id)
    }

    fn time(&self) -> f64 {
        self.world.time
    }

    fn table_top(&self) -> f32 {
        self.world.table_top
    }

    fn object_pose(&self, id: u32) -> Option<Iso3> {
        self.world.object_pose(id)
    }

    fn objects_touching_each_finger(&self) -> [Vec<u32>; 2] {
        let Some(arm) = &self.world.arm else {
            return [vec![], vec![]];
        };
        let n = arm.link_colliders.len();
        [
            self.world.objects_touching(&arm.link_colliders[n - 2]),
            self.world.objects_touching(&arm.link_colliders[n - 1]),
        ]
    }

    fn objects_held_by_each_finger(&self) -> [Vec<u32>; 2] {
        let Some(arm) = &self.world.arm else {
            return [vec![], vec![]];
        };
        let n = arm.link_colliders.len();
        [
            self.world.objects_in_contact(&arm.link_colliders[n - 2]),
            self.world.objects_in_contact(&arm.link_colliders[n - 1]),
        ]
    }

    fn rests_on_table(&self, id: u32) -> bool {
        self.world.on_table_contact(id)
    }

    fn finger_forces(&self, id: u32) -> [f32; 2] {
        let (Some(arm), Some(obj)) = (
            &self.world.arm,
            self.world.objects.iter().find(|o| o.id == id),
        ) else {
            return [0.0; 2];
        };
        let n = arm.link_colliders.len();
        [n - 2, n - 1].map(|i| {
            arm.link_colliders[i]
                .iter()
                .map(|c| self.world.contact_force(*c, obj.collider))
                .sum()
        })
    }
}
