//! Tests of the single-view planner's stages.

use super::super::config::*;
use super::super::hand::*;
use super::super::view::*;
use super::*;
use crate::camera::Intrinsics;
use crate::grasp::{CandidateConfig, Cloud};
use crate::math::frame_from_xy;
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::GraspBox;
use crate::robot::{Approach, GripperGeometry};

fn planner() -> SingleViewPlanner<GeometricScorer> {
    SingleViewPlanner::new(
        PlannerConfig::default(),
        Approach::default(),
        GripperGeometry::default(),
        GeometricScorer::default(),
    )
}

/// A square grid of points (1 mm apart, side `side`) at height `z` around (x, y), normals up.
fn patch(x: f32, y: f32, z: f32, side: f32) -> (Vec<Pt3>, Vec<Vec3>) {
    let n = (side / 0.001).round() as i32;
    let mut pts = vec![];
    for i in 0..=n {
        for j in 0..=n {
            let (u, v) = (i as f32 * 0.001 - side / 2.0, j as f32 * 0.001 - side / 2.0);
            pts.push(Pt3::new(x + u, y + v, z));
        }
    }
    let nrm = vec![Vec3::z(); pts.len()];
    (pts, nrm)
}

#[test]
fn fingertips_reach_at_most_finger_reach_past_the_deepest_seen_point() {
    let p = planner();
    let reach = p.config.finger_reach;
    // The top face of a block, 5 cm up; a top-down grasp whose fingertips go 4.5 cm lower.
    let (pts, nrm) = patch(0.5, 0.0, 0.05, 0.03);
    let cloud = Cloud::new(&pts, &nrm).unwrap();
    let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
    let deep = Iso3::from_parts(Vec3::new(0.5, 0.004, 0.03).into(), down);
    let (pose, width) = p.centre(&cloud, &deep);
    let tip = pose * Pt3::new(p.gripper.finger_length * 0.5, 0.0, 0.0);
    assert!(
        (tip.z - (0.05 - reach)).abs() < 1e-4,
        "fingertips at {}",
        tip.z
    );
    // Centred on the patch along the closing axis, opened to its width.
    assert!(pose.translation.vector.y.abs() < 1e-4);
    assert!((width - 0.03).abs() < 1e-4, "width {width}");
    // A grasp that already stops within reach keeps its depth.
    let shallow = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.07).into(), down);
    let (pose, _) = p.centre(&cloud, &shallow);
    assert!((pose.translation.vector.z - 0.07).abs() < 1e-6);
}

#[test]
fn a_gap_between_two_objects_is_a_valley_and_one_top_is_not() {
    let p = planner();
    let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
    // Two block tops 4 cm up, 2 cm wide each, 2 cm apart along y (the closing axis).
    let (mut pts, mut nrm) = patch(0.5, -0.02, 0.04, 0.02);
    let (p2, n2) = patch(0.5, 0.02, 0.04, 0.02);
    pts.extend(p2);
    nrm.extend(n2);
    let two = Cloud::new(&pts, &nrm).unwrap();
    let straddle = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down);
    let (pose, width) = p.centre(&two, &straddle);
    assert!((width - 0.06).abs() < 1e-3, "width {width}");
    // Nothing is seen in the gap: it dips to the bottom of the closing region.
    let dip = p.valley(&two, &pose, width);
    assert!(dip > p.config.max_valley, "dip {dip}");
    // One block's top, and a ridge (a hump), do not dip.
    let (one, _) = patch(0.5, 0.0, 0.04, 0.03);
    let ridge: Vec<Pt3> = one
        .iter()
        .map(|q| Pt3::new(q.x, q.y, q.z + 0.01 - (q.y / 0.015).powi(2) * 0.01))
        .collect();
    for cloud_pts in [one, ridge] {
        let c = Cloud::new(&cloud_pts, &vec![Vec3::z(); cloud_pts.len()]).unwrap();
        let (pose, width) = p.centre(&c, &straddle);
        let dip = p.valley(&c, &pose, width);
        assert!(dip < 1e-6, "dip {dip}");
    }
}

#[test]
fn finger_clearance_is_the_gap_to_a_neighbour_outside_a_finger() {
    let p = planner();
    let cap = p.config.clearance_cap;
    let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
    // A block's top, 3 cm across and 4 cm up; a top-down grasp closing along y.
    let (mut pts, mut nrm) = patch(0.5, 0.0, 0.04, 0.03);
    let alone = Cloud::new(&pts, &nrm).unwrap();
    let (pose, width) = p.centre(
        &alone,
        &Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down),
    );
    assert!((width - 0.03).abs() < 1e-3, "width {width}");
    // Nothing but the block itself, between the fingers: as clear as it counts.
    assert_eq!(p.finger_clearance(&alone, &pose, width), cap);
    // A neighbour's side 5 mm beyond the +y finger's outer face.
    let outer = (width + p.approach.open_margin) / 2.0 + p.gripper.finger_thickness;
    for i in 0..=20 {
        for j in 0..=50 {
            pts.push(Pt3::new(
                0.49 + i as f32 * 0.001,
                outer + 0.005,
                j as f32 * 0.001,
            ));
            nrm.push(-Vec3::y());
        }
    }
    let near = Cloud::new(&pts, &nrm).unwrap();
    let c = p.finger_clearance(&near, &pose, width);
    assert!((c - 0.005).abs() < 5e-4, "clearance {c}");
}

#[test]
fn space_behind_a_seen_surface_is_unseen_and_open_space_is_seen() {
    // A camera 0.5 m above the table looking straight down, over a 4 × 4 cm block 5 cm high
    // at (0.5, 0): the depth image of what it sees.
    let k = Intrinsics::default();
    let t_world_cam = Iso3::from_parts(
        Vec3::new(0.5, 0.0, 0.5).into(),
        frame_from_xy(&Vec3::x(), &-Vec3::y()),
    );
    let mut depth = vec![0.5f32; k.pixels()];
    for v in 0..k.height {
        for u in 0..k.width {
            let (x, y) = ((u as f32 - k.cx) / k.fx, (v as f32 - k.cy) / k.fy);
            let top = t_world_cam * Pt3::new(x * 0.45, y * 0.45, 0.45);
            if (top.x - 0.5).abs() < 0.02 && top.y.abs() < 0.02 {
                depth[(v * k.width + u) as usize] = 0.45;
            }
        }
    }
    let frame = DepthFrame {
        intrinsics: k,
        depth,
        t_world_cam,
        timestamp: 0.0,
        joints: vec![],
    };
    let world_box = |y0: f32, y1: f32| GraspBox {
        min: Pt3::new(0.49, y0, 0.01),
        max: Pt3::new(0.51, y1, 0.04),
    };
    let id = Iso3::identity();
    // Beside the block the camera sees the table through the box: all seen.
    assert_eq!(
        unseen_fraction(&frame, &id, &world_box(0.03, 0.04), Some(0.0)),
        0.0
    );
    // Under the block's top: all unseen.
    assert_eq!(
        unseen_fraction(&frame, &id, &world_box(-0.01, 0.01), Some(0.0)),
        1.0
    );
    // Half under it.
    let half = unseen_fraction(&frame, &id, &world_box(0.01, 0.03), Some(0.0));
    assert!((half - 0.5).abs() < 1e-6, "{half}");
    // Below the table top: not counted at all.
    let sunk = GraspBox {
        min: Pt3::new(0.49, -0.01, -0.03),
        max: Pt3::new(0.51, 0.01, 0.0),
    };
    assert_eq!(unseen_fraction(&frame, &id, &sunk, Some(0.0)), 0.0);
}

#[test]
fn a_grasp_like_one_that_failed_is_avoided_until_the_scene_changes() {
    let mut p = planner();
    let down = frame_from_xy(&-Vec3::z(), &Vec3::y());
    let failed = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.03).into(), down);
    assert_eq!(p.like_failed(&failed), None);
    p.grasp_failed(&failed);
    // 1 cm away with the same closing axis: alike.
    let near = Iso3::from_parts(Vec3::new(0.5, 0.01, 0.03).into(), down);
    assert!(p
        .like_failed(&near)
        .is_some_and(|d| (d - 0.01).abs() < 1e-5));
    // Same place, closing axis turned 90°: a different grasp.
    let turned = Iso3::from_parts(
        Vec3::new(0.5, 0.0, 0.03).into(),
        frame_from_xy(&-Vec3::z(), &Vec3::x()),
    );
    assert_eq!(p.like_failed(&turned), None);
    // 3 cm away: a different grasp.
    let far = Iso3::from_parts(Vec3::new(0.53, 0.0, 0.03).into(), down);
    assert_eq!(p.like_failed(&far), None);
    p.new_scene();
    assert_eq!(p.like_failed(&near), None);
}

#[test]
fn the_planner_samples_the_grasp_straight_down_a_flat_top() {
    // A 16 mm thick slab's top face, 4 cm across, on a table at z = 0.
    let (pts, nrm) = patch(0.5, 0.0, 0.016, 0.04);
    let cloud = Cloud::new(&pts, &nrm).unwrap();
    let steepest = |candidates: CandidateConfig| {
        let sampler =
            CandidateSampler::new(&cloud, GripperGeometry::default(), candidates, Some(0.0))
                .unwrap();
        let (cands, _) = sampler.sample(&pts, &nrm, 40, &mut Rng::new(3));
        assert!(!cands.is_empty());
        cands
            .iter()
            .map(|c| (c.pose.rotation * Vec3::x()).z)
            .fold(f32::INFINITY, f32::min)
    };
    // The planner's odd rotation count includes the approach along the normal ...
    let planner = PlannerConfig::default().candidates;
    assert_eq!(planner.rotations % 2, 1);
    assert!(steepest(planner) < -0.9999);
    // ... which an even count misses: its best is 11.25° off, one fingertip 1 cm higher.
    let even = CandidateConfig {
        rotations: 8,
        ..planner
    };
    assert!(steepest(even) > -0.99);
}

/// A camera 0.4 m above the table looking straight down at (0.5, 0, 0), seeing the table.
fn table_frame() -> DepthFrame {
    let intrinsics = Intrinsics::default();
    let (w, h) = (intrinsics.width as usize, intrinsics.height as usize);
    // Optical frame: z forward (down), x right (world −y), y down (world −x).
    let rot = frame_from_xy(&-Vec3::y(), &-Vec3::x());
    let cam = Iso3::from_parts(Vec3::new(0.5, 0.0, 0.4).into(), rot);
    DepthFrame {
        intrinsics,
        depth: vec![0.4; w * h],
        t_world_cam: cam,
        timestamp: 0.0,
        joints: vec![],
    }
}

#[test]
fn points_just_outside_the_workspace_are_kept_as_obstacles() {
    let frame = table_frame();
    let cfg = PlannerConfig {
        workspace: [[0.45, -0.05, -0.02], [0.55, 0.05, 0.3]],
        obstacle_margin: 0.05,
        ..PlannerConfig::default()
    };
    let (pts, _, inside) = preprocess_wide(&frame, &cfg);
    let (ws, _) = preprocess(&frame, &cfg);
    assert!(!pts.is_empty());
    assert_eq!(ws.len(), inside.iter().filter(|i| **i).count());
    for (p, i) in pts.iter().zip(&inside) {
        let in_ws = (0.45..=0.55).contains(&p.x) && (-0.05..=0.05).contains(&p.y);
        assert_eq!(*i, in_ws, "{p:?}");
        assert!(
            p.x >= 0.4 - 1e-4 && p.x <= 0.6 + 1e-4,
            "{p:?} beyond the margin"
        );
    }
    // Both sides of the box's edge are there: inside it and within the margin.
    assert!(pts.iter().any(|p| p.x > 0.57));
    assert!(ws.iter().all(|p| p.x <= 0.55 + 1e-6));
}
