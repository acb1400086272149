//! Grasp refinement on the view: centring between the fingers, the fingers' clearance, the
//! valley between two objects, the memory of failed grasps, the unseen finger volume.

use super::hand::*;
use super::scorer::*;
use super::single_view::SingleViewPlanner;
use crate::camera::DepthFrame;
use crate::grasp::Cloud;
use crate::math::{Iso3, Vec3};
use crate::robot::gripper::GraspBox;

impl<S: Scorer> SingleViewPlanner<S> {
    /// Centres the grasp on the points between the fingers: shifts it along the closing axis to
    /// the middle of their extent (the fingers close symmetrically), and back along the approach
    /// so the fingertips reach at most `finger_reach` past the deepest of those points (what
    /// lies further down is unseen). Returns the pose and the extent as the width to open to
    /// (before the margin).
    pub fn centre(&self, above: &Cloud, pose: &Iso3) -> (Iso3, f32) {
        let region = self.gripper.closing_region(self.gripper.max_opening);
        let mut deep = f32::NEG_INFINITY;
        above.visit_box(pose, &region, |_, q| deep = deep.max(q.x));
        if deep == f32::NEG_INFINITY {
            return (*pose, self.gripper.max_opening);
        }
        let back = (region.max.x - deep - self.config.finger_reach).max(0.0);
        let pose = pose * Iso3::translation(-back, 0.0, 0.0);
        let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
        above.visit_box(&pose, &region, |_, q| {
            lo = lo.min(q.y);
            hi = hi.max(q.y);
        });
        let shifted = pose * Iso3::translation(0.0, 0.5 * (lo + hi), 0.0);
        (shifted, (hi - lo).max(0.002))
    }

    /// How far (m) the fingers at the grasp (planned opening) are from the view's points
    /// around them, up to `clearance_cap`: the distance to the nearest points outside each
    /// finger (the `collision_points`-th nearest, as the collision check counts), not those
    /// between the fingers.
    pub fn finger_clearance(&self, above: &Cloud, pose: &Iso3, width: f32) -> f32 {
        let cfg = &self.config;
        let cap = cfg.clearance_cap.max(0.0);
        let opening = self.approach.opening(width, &self.gripper);
        let k = cfg.collision_points.max(1);
        let mut dist: Vec<f32> = vec![];
        for (i, f) in self.gripper.fingers(opening).iter().enumerate() {
            let mut grown = GraspBox {
                min: f.min - Vec3::repeat(cap),
                max: f.max + Vec3::repeat(cap),
            };
            // The inner face looks at the object: what lies between the fingers is the grasp.
            if i == 0 {
                grown.max.y = f.max.y;
            } else {
                grown.min.y = f.min.y;
            }
            above.visit_box(pose, &grown, |_, q| {
                let d = (f.min - q).sup(&(q - f.max)).sup(&Vec3::zeros());
                dist.push(d.norm());
            });
        }
        if dist.len() < k {
            return cap;
        }
        dist.select_nth_unstable_by(k - 1, f32::total_cmp);
        dist[k - 1].min(cap)
    }

    /// The distance (m) to a grasp that failed on this scene and is like the one at `pose`:
    /// centre within `failed_radius`, closing axis within `failed_angle`.
    pub fn like_failed(&self, pose: &Iso3) -> Option<f32> {
        let cos = self.config.failed_angle.to_radians().cos();
        let y = pose.rotation * Vec3::y();
        self.failed
            .iter()
            .filter(|f| (f.rotation * Vec3::y()).dot(&y).abs() >= cos)
            .map(|f| (f.translation.vector - pose.translation.vector).norm())
            .filter(|d| *d <= self.config.failed_radius)
            .min_by(f32::total_cmp)
    }

    /// The larger unseen fraction of the two fingers at the grasp (planned opening), when it
    /// exceeds `max_unseen`.
    pub fn unseen_finger(
        &self,
        frame: &DepthFrame,
        pose: &Iso3,
        width: f32,
        table_z: Option<f32>,
    ) -> Option<f32> {
        if self.config.max_unseen >= 1.0 {
            return None; // off: no fraction exceeds 1
        }
        let opening = self.approach.opening(width, &self.gripper);
        let worst = self
            .gripper
            .fingers(opening)
            .iter()
            .map(|b| unseen_fraction(frame, pose, b, table_z))
            .fold(0.0, f32::max);
        (worst > self.config.max_unseen).then_some(worst)
    }

    /// How far (m) the surface seen between the fingers dips between two higher parts across
    /// the closing axis: 0 over one convex object, about the gap's depth where the fingers
    /// would close on two objects side by side (4 mm bins; a bin with no point counts as the
    /// closing region's bottom).
    pub fn valley(&self, above: &Cloud, pose: &Iso3, width: f32) -> f32 {
        let region = self.gripper.closing_region(width);
        let bin = 0.004f32;
        let n = ((width / bin).ceil() as usize).max(1);
        let mut top = vec![region.max.x; n];
        above.visit_box(pose, &region, |_, q| {
            let b = (((q.y - region.min.y) / bin).max(0.0) as usize).min(n - 1);
            top[b] = top[b].min(q.x);
        });
        // Height of each bin above the region's bottom, and the highest bin on either side.
        let h: Vec<f32> = top.iter().map(|t| region.max.x - t).collect();
        let (mut left, mut right) = (vec![0.0f32; n], vec![0.0f32; n]);
        for i in 1..n {
            left[i] = left[i - 1].max(h[i - 1]);
        }
        for i in (0..n - 1).rev() {
            right[i] = right[i + 1].max(h[i + 1]);
        }
        (0..n)
            .map(|i| (left[i].min(right[i]) - h[i]).max(0.0))
            .fold(0.0, f32::max)
    }
}
