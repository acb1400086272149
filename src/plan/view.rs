//! The view stage: a depth frame → world points with normals inside the workspace (and a
//! margin of obstacles around it), the robot's own hand dropped, the table plane.

use super::config::PlannerConfig;
use super::hand::*;
use crate::camera::DepthFrame;
use crate::grasp::views::{view_points, ViewPoints};
use crate::math::{Iso3, Pt3, Vec3};
use crate::recon::segment::{PlaneFit, Tilt};
use crate::robot::{GripperGeometry, RobotModel};

/// Points (world) and normals of a frame within the depth range and workspace box; normals from
/// the organised neighbours, facing the camera.
pub fn preprocess(frame: &DepthFrame, cfg: &PlannerConfig) -> (Vec<Pt3>, Vec<Vec3>) {
    let (pts, nrm, inside) = preprocess_wide(frame, cfg);
    pts.into_iter()
        .zip(nrm)
        .zip(inside)
        .filter(|(_, i)| *i)
        .map(|(pn, _)| pn)
        .unzip()
}

/// [`preprocess`] over the workspace box grown by `obstacle_margin` in x and y, with a flag per
/// point: inside the workspace box itself.
pub fn preprocess_wide(
    frame: &DepthFrame,
    cfg: &PlannerConfig,
) -> (Vec<Pt3>, Vec<Vec3>, Vec<bool>) {
    select(&view_points(frame), cfg)
}

/// The points of `view` with proper normals within the depth range and the workspace box
/// grown by `obstacle_margin`, with a flag per point: inside the workspace box itself.
pub fn select(view: &ViewPoints, cfg: &PlannerConfig) -> (Vec<Pt3>, Vec<Vec3>, Vec<bool>) {
    let (ws_lo, ws_hi) = (Pt3::from(cfg.workspace[0]), Pt3::from(cfg.workspace[1]));
    let grow = Vec3::new(cfg.obstacle_margin, cfg.obstacle_margin, 0.0);
    let (lo, hi) = (ws_lo - grow, ws_hi + grow);
    let (mut pts, mut nrm, mut inside) = (vec![], vec![], vec![]);
    for (i, pw) in view.points.iter().enumerate() {
        let z = view.depth[i];
        if z < cfg.depth_range[0] || z > cfg.depth_range[1] {
            continue;
        }
        if pw.x < lo.x || pw.y < lo.y || pw.z < lo.z || pw.x > hi.x || pw.y > hi.y || pw.z > hi.z {
            continue;
        }
        let (n, smooth) = view.normal(i);
        if !smooth {
            continue;
        }
        pts.push(*pw);
        nrm.push(n);
        inside.push(pw.x >= ws_lo.x && pw.y >= ws_lo.y && pw.x <= ws_hi.x && pw.y <= ws_hi.y);
    }
    (pts, nrm, inside)
}

/// The planner's table fit: hypotheses drawn from 4000 scored points, normals within acos 0.9
/// of +z, inliers strictly within `ransac_threshold`, no refinement.
pub fn table_fit(cfg: &PlannerConfig) -> PlaneFit {
    PlaneFit {
        iterations: cfg.ransac_iterations,
        // Strictly within the threshold: at most the float just below it.
        inlier_distance: cfg.ransac_threshold.next_down(),
        score_sample: 4000,
        draw_from_sample: true,
        distinct: false,
        up: Vec3::z(),
        tilt: Some(Tilt::MinCos(0.9)),
        refine: false,
    }
}

/// Drops points within `margin` of the robot's own hand (fingers at full opening, palm,
/// wrist) at the tcp pose `tcp`.
pub fn self_filter(
    pts: Vec<Pt3>,
    nrm: Vec<Vec3>,
    inside: Vec<bool>,
    model: &RobotModel,
    gripper: &GripperGeometry,
    tcp: &Iso3,
    margin: f32,
) -> (Vec<Pt3>, Vec<Vec3>, Vec<bool>) {
    let mut boxes = hand_boxes(model, gripper, gripper.max_opening, 0.0);
    boxes.push(gripper.closing_region(gripper.max_opening));
    for b in boxes.iter_mut() {
        b.min -= Vec3::repeat(margin);
        b.max += Vec3::repeat(margin);
    }
    let inv = tcp.inverse();
    let (mut out_p, mut out_n, mut out_i) = (vec![], vec![], vec![]);
    for ((p, n), i) in pts.into_iter().zip(nrm).zip(inside) {
        let q = inv * p;
        if !boxes.iter().any(|b| b.contains(&q)) {
            out_p.push(p);
            out_n.push(n);
            out_i.push(i);
        }
    }
    (out_p, out_n, out_i)
}
