//! The grasped object's lever: how far the centre of what the view shows of it lies from the
//! grip axis, across gravity. Gravity turns an object held off its centre of mass about the
//! line between the pads with a torque of m·g times this distance, which the pads' friction
//! must carry.

use crate::grasp::Cloud;
use crate::math::{Iso3, Pt3, Vec3};
use crate::recon::segment::euclidean_clusters;
use crate::robot::gripper::GraspBox;

/// The view's points above the table grouped into objects (chains of points with gaps of at
/// most a tolerance), with each object's centroid.
pub struct Objects {
    label: Vec<u32>,
    centroid: Vec<Pt3>,
}

impl Objects {
    /// Groups the points of `above` whose gaps are at most `gap` (m)
    /// ([`euclidean_clusters`]); objects are numbered by their first point.
    pub fn group(above: &Cloud, gap: f32) -> Objects {
        let points = above.points();
        // The cloud's points are finite, so the index builds; were it not to, no object means
        // no lever.
        let mut clusters = euclidean_clusters(points, gap, 1).unwrap_or_default();
        clusters.sort_by_key(|c| c[0]);
        let mut label = vec![u32::MAX; points.len()];
        let centroid = clusters
            .iter()
            .enumerate()
            .map(|(id, members)| {
                let mut sum = Vec3::zeros();
                for &i in members {
                    label[i] = id as u32;
                    sum += points[i].coords;
                }
                Pt3::from(sum / members.len() as f32)
            })
            .collect();
        Objects { label, centroid }
    }

    /// The number of objects.
    pub fn len(&self) -> usize {
        self.centroid.len()
    }

    /// Whether no point was grouped.
    pub fn is_empty(&self) -> bool {
        self.centroid.is_empty()
    }

    /// The lever (m) of the grasp at `pose` closing over `region`: the horizontal distance,
    /// across the closing axis, from the grasp centre to the centroid of the object most of
    /// the region's points belong to; 0 when the region holds no point.
    pub fn lever(&self, above: &Cloud, pose: &Iso3, region: &GraspBox) -> f32 {
        let mut votes: Vec<(u32, u32)> = Vec::new();
        above.visit_box(pose, region, |i, _| {
            let l = self.label[i];
            match votes.iter_mut().find(|(id, _)| *id == l) {
                Some(v) => v.1 += 1,
                None => votes.push((l, 1)),
            }
        });
        let Some(&(id, _)) = votes
            .iter()
            .filter(|(id, _)| *id != u32::MAX)
            .max_by_key(|(id, n)| (*n, u32::MAX - *id))
        else {
            return 0.0;
        };
        let axis = pose.rotation * Vec3::y();
        let r = self.centroid[id as usize] - Pt3::from(pose.translation.vector);
        axis.cross(&r).z.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::Iso3;

    fn cloud(points: Vec<Pt3>) -> Cloud {
        let normals = vec![Vec3::z(); points.len()];
        Cloud::new(&points, &normals).unwrap()
    }

    /// A flat bar of points along x from `x0` to `x1` at height z, 2 mm apart.
    fn bar(x0: f32, x1: f32, y: f32) -> Vec<Pt3> {
        let n = ((x1 - x0) / 0.002).round() as usize;
        (0..=n)
            .map(|i| Pt3::new(x0 + i as f32 * 0.002, y, 0.02))
            .collect()
    }

    #[test]
    fn separate_objects_are_grouped_apart() {
        let mut pts = bar(0.0, 0.1, 0.0);
        pts.extend(bar(0.0, 0.1, 0.05));
        let objects = Objects::group(&cloud(pts), 0.004);
        assert_eq!(objects.len(), 2);
    }

    #[test]
    fn the_lever_is_the_distance_across_the_grip_axis_to_the_centroid() {
        // One bar along x, centroid at x = 0.05; a top-down grasp closing along world y at
        // x = 0.01 has a lever of 0.04 m; one closing along x has none.
        let pts = bar(0.0, 0.1, 0.0);
        let above = cloud(pts);
        let objects = Objects::group(&above, 0.004);
        let region = GraspBox {
            min: Pt3::new(-0.02, -0.04, -0.01),
            max: Pt3::new(0.02, 0.04, 0.01),
        };
        // Grasp frame: x (approach) down, y (closing) along world y.
        let down_y = Iso3::from_parts(
            Pt3::new(0.01, 0.0, 0.02).coords.into(),
            crate::math::frame_from_xy(&-Vec3::z(), &Vec3::y()),
        );
        let lever = objects.lever(&above, &down_y, &region);
        assert!((lever - 0.04).abs() < 1e-4, "lever {lever}");
        // Closing along world x: the centroid lies on the axis.
        let down_x = Iso3::from_parts(
            Pt3::new(0.01, 0.0, 0.02).coords.into(),
            crate::math::frame_from_xy(&-Vec3::z(), &Vec3::x()),
        );
        let lever = objects.lever(&above, &down_x, &region);
        assert!(lever < 1e-4, "lever {lever}");
        // Over empty space: no object, no lever.
        let away = Iso3::translation(1.0, 1.0, 1.0) * down_y;
        assert_eq!(objects.lever(&above, &away, &region), 0.0);
    }
}
