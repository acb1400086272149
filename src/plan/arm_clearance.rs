//! The arm's clearance from the view: the links between the base and the hand (upper arm,
//! elbow, forearm, wrist) checked against the observed points at each configuration of a path.
//! The hand itself (fingers, palm, camera, flange and the last arm link) is checked by the
//! planner's hand boxes.

use crate::grasp::Cloud;
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::GraspBox;
use crate::robot::{RobotModel, Shape};

/// One collision primitive of an arm link.
#[derive(Clone, Debug)]
struct LinkShape {
    /// Index of the link in [`RobotModel::links`].
    link: usize,
    /// `T_link_shape`.
    origin: Iso3,
    /// The primitive.
    shape: Shape,
}

/// The collision primitives of the arm links the hand boxes do not cover.
#[derive(Clone, Debug)]
pub struct ArmShapes {
    shapes: Vec<LinkShape>,
    names: Vec<String>,
}

impl ArmShapes {
    /// The primitives of every arm joint's child link except the last (it carries the hand).
    pub fn new(model: &RobotModel) -> Self {
        let last = model.last_arm_link().to_string();
        let mut shapes = vec![];
        for j in model.arm_joints() {
            if j.child == last {
                continue;
            }
            let Some(i) = model.links().iter().position(|l| l.name == j.child) else {
                continue;
            };
            for p in &model.links()[i].collisions {
                shapes.push(LinkShape {
                    link: i,
                    origin: p.origin,
                    shape: p.shape.clone(),
                });
            }
        }
        let names = model.links().iter().map(|l| l.name.clone()).collect();
        ArmShapes { shapes, names }
    }

    /// Number of primitives checked.
    pub fn len(&self) -> usize {
        self.shapes.len()
    }

    /// Whether there is nothing to check.
    pub fn is_empty(&self) -> bool {
        self.shapes.is_empty()
    }

    /// The first link (by name) whose primitive, grown by `margin`, holds at least `min_points`
    /// points of `cloud` at the arm configuration `q`; `None` when every link is clear.
    pub fn hit(
        &self,
        model: &RobotModel,
        q: &[f32],
        cloud: &Cloud,
        margin: f32,
        min_points: usize,
    ) -> Option<&str> {
        let poses = model.link_poses(q).ok()?;
        for s in &self.shapes {
            let pose = poses[s.link] * s.origin;
            if count_inside(cloud, &pose, &s.shape, margin) >= min_points.max(1) {
                return Some(&self.names[s.link]);
            }
        }
        None
    }
}

/// Points of `cloud` inside `shape` placed at `pose`, grown by `margin`.
fn count_inside(cloud: &Cloud, pose: &Iso3, shape: &Shape, margin: f32) -> usize {
    // Half extents of the bounding box, and the squared radius of the round part: about the
    // z axis for a cylinder, about the centre for a sphere.
    let (centre, h, axis_r2, ball_r2) = match shape {
        Shape::Box { half_extents } => (Vec3::zeros(), half_extents.add_scalar(margin), None, None),
        Shape::Cylinder {
            radius,
            half_length,
        } => {
            let r = radius + margin;
            (
                Vec3::zeros(),
                Vec3::new(r, r, half_length + margin),
                Some(r * r),
                None,
            )
        }
        Shape::Sphere { radius } => {
            let r = radius + margin;
            (Vec3::zeros(), Vec3::repeat(r), None, Some(r * r))
        }
        // A mesh piece counts as its bounding box (conservative).
        Shape::Convex { .. } => {
            let (c, h) = shape.local_box();
            (c, h.add_scalar(margin), None, None)
        }
    };
    let pose = pose * Iso3::translation(centre.x, centre.y, centre.z);
    let bx = GraspBox {
        min: Pt3::from(-h),
        max: Pt3::from(h),
    };
    let mut n = 0;
    cloud.visit_box(&pose, &bx, |_, p| {
        let in_axis = axis_r2.is_none_or(|r2| p.x * p.x + p.y * p.y <= r2);
        let in_ball = ball_r2.is_none_or(|r2| p.coords.norm_squared() <= r2);
        if in_axis && in_ball {
            n += 1;
        }
    });
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_point_on_the_forearm_is_a_hit_and_points_elsewhere_are_not() {
        let model = RobotModel::default_arm();
        let arm = ArmShapes::new(&model);
        assert!(!arm.is_empty());
        let q = model.home();
        let poses = model.link_poses(&q).unwrap();
        // A few points at the centre of every checked primitive: each one is found.
        for s in &arm.shapes {
            let c = poses[s.link] * s.origin * Pt3::origin();
            let pts: Vec<Pt3> = (0..3).map(|k| c + Vec3::x() * (k as f32 * 1e-4)).collect();
            let nrm = vec![Vec3::z(); pts.len()];
            let cloud = Cloud::new(&pts, &nrm).unwrap();
            assert_eq!(
                arm.hit(&model, &q, &cloud, 0.0, 2),
                Some(arm.names[s.link].as_str())
            );
            // One point is below the threshold of two.
            let one = Cloud::new(&pts[..1], &nrm[..1]).unwrap();
            assert_eq!(arm.hit(&model, &q, &one, 0.0, 2), None);
        }
        // Points on the table far in front of the arm touch nothing.
        let pts: Vec<Pt3> = (0..50)
            .map(|k| Pt3::new(0.5 + 0.002 * k as f32, 0.0, 0.01))
            .collect();
        let nrm = vec![Vec3::z(); pts.len()];
        let cloud = Cloud::new(&pts, &nrm).unwrap();
        assert_eq!(arm.hit(&model, &q, &cloud, 0.005, 2), None);
    }

    /// Points in a 3×3×3 block (1 cm apart) around `c`.
    fn block(c: Pt3) -> Vec<Pt3> {
        let mut v = vec![];
        for i in -1..=1 {
            for j in -1..=1 {
                for k in -1..=1 {
                    v.push(c + Vec3::new(i as f32, j as f32, k as f32) * 0.01);
                }
            }
        }
        v
    }

    #[test]
    fn the_planner_refuses_a_grasp_whose_arm_passes_through_the_view() {
        use crate::math::frame_from_xy;
        use crate::plan::{GeometricScorer, PlannerConfig, SingleViewPlanner};
        use crate::robot::IkOptions;
        let model = RobotModel::default_arm();
        let gripper = model.gripper();
        let planner = SingleViewPlanner::new(
            PlannerConfig::default(),
            crate::robot::Approach::default(),
            gripper,
            GeometricScorer::default(),
        );
        let grasp = Iso3::from_parts(
            Vec3::new(0.5, 0.0, 0.03).into(),
            frame_from_xy(&-Vec3::z(), &Vec3::y()),
        );
        let home = model.home();
        // The object between the fingers only: feasible.
        let object: Vec<Pt3> = block(Pt3::new(0.5, 0.0, 0.03))
            .into_iter()
            .map(|p| Pt3::new(p.x, p.y * 0.5, p.z))
            .collect();
        let cloud = |pts: &[Pt3]| Cloud::new(pts, &vec![Vec3::z(); pts.len()]).unwrap();
        let ok = planner.feasible(&model, &cloud(&object), &grasp, 0.01, &home, Some(0.0));
        assert_eq!(ok, Ok(()));
        // The same, plus points where the elbow and forearm are at the grasp: refused, naming
        // the arm (the hand boxes are nowhere near them).
        let q = model.ik(&grasp, &home, &IkOptions::default()).unwrap();
        let poses = model.link_poses(&q).unwrap();
        let arm = ArmShapes::new(&model);
        let far = arm
            .shapes
            .iter()
            .map(|s| poses[s.link] * s.origin * Pt3::origin())
            .filter(|c| c.z > 0.25)
            .min_by(|a, b| a.z.total_cmp(&b.z))
            .expect("an arm link above the hand");
        let mut pts = object.clone();
        pts.extend(block(far));
        let why = planner
            .feasible(&model, &cloud(&pts), &grasp, 0.01, &home, Some(0.0))
            .unwrap_err();
        assert!(why.starts_with("the arm ("), "{why}");
    }
}
