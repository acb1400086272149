//! The view stage: a depth frame → world points with normals inside the workspace (and a
//! margin of obstacles around it), the robot's own hand dropped, the table plane.

use super::config::PlannerConfig;
use super::hand::*;
use crate::camera::DepthFrame;
use crate::grasp::cloud::world_aabb;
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
    let cap = view.points.len();
    let (mut pts, mut nrm, mut inside) = (
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
        Vec::with_capacity(cap),
    );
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
    // The world box around the hand: a point outside it (by more than f32 rounding of the
    // transform, ~1 µm at these distances; 1 mm is kept) is outside every hand box, so only
    // the few points near the hand are transformed and tested.
    let (mut lo, mut hi) = (Vec3::repeat(f32::MAX), Vec3::repeat(f32::MIN));
    for b in &boxes {
        let (a, z) = world_aabb(tcp, b);
        lo = lo.inf(&a);
        hi = hi.sup(&z);
    }
    let (lo, hi) = (lo.add_scalar(-1e-3), hi.add_scalar(1e-3));
    let inv = tcp.inverse();
    let near_hand = |p: &Pt3| {
        p.x >= lo.x && p.y >= lo.y && p.z >= lo.z && p.x <= hi.x && p.y <= hi.y && p.z <= hi.z && {
            let q = inv * p;
            boxes.iter().any(|b| b.contains(&q))
        }
    };
    let (mut pts, mut nrm, mut inside) = (pts, nrm, inside);
    // One entry per point, as the zip of the three always gave.
    let len = pts.len().min(nrm.len()).min(inside.len());
    pts.truncate(len);
    nrm.truncate(len);
    inside.truncate(len);
    let Some(first) = pts.iter().position(near_hand) else {
        return (pts, nrm, inside);
    };
    let mut kept = first;
    for i in first + 1..pts.len() {
        if !near_hand(&pts[i]) {
            pts[kept] = pts[i];
            nrm[kept] = nrm[i];
            inside[kept] = inside[i];
            kept += 1;
        }
    }
    pts.truncate(kept);
    nrm.truncate(kept);
    inside.truncate(kept);
    (pts, nrm, inside)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn self_filter_drops_exactly_the_points_in_the_hand_boxes() {
        let model = RobotModel::default_arm();
        let g = GripperGeometry::default();
        let q = vec![0.3; model.dof()];
        let tcp = model.tcp_pose(&q).unwrap();
        let margin = 0.01;
        let mut boxes = hand_boxes(&model, &g, g.max_opening, 0.0);
        boxes.push(g.closing_region(g.max_opening));
        for b in boxes.iter_mut() {
            b.min -= Vec3::repeat(margin);
            b.max += Vec3::repeat(margin);
        }
        // Points around the hand, half of them on (or a rounding step off) a box face.
        let mut rng = Rng::new(7);
        let mut pts = vec![];
        for k in 0..20_000 {
            let b = &boxes[k % boxes.len()];
            let mut l = Pt3::new(
                rng.range(b.min.x - 0.05, b.max.x + 0.05),
                rng.range(b.min.y - 0.05, b.max.y + 0.05),
                rng.range(b.min.z - 0.05, b.max.z + 0.05),
            );
            if k % 2 == 0 {
                let ax = k / 2 % 3;
                l[ax] = if k % 4 == 0 {
                    b.min[ax]
                } else {
                    b.max[ax].next_up()
                };
            }
            pts.push(tcp * l);
        }
        pts.push(Pt3::new(5.0, 5.0, 5.0));
        let inv = tcp.inverse();
        let want: Vec<usize> = (0..pts.len())
            .filter(|&i| !boxes.iter().any(|b| b.contains(&(inv * pts[i]))))
            .collect();
        let nrm: Vec<Vec3> = (0..pts.len())
            .map(|i| Vec3::new(i as f32, 0.0, 1.0))
            .collect();
        let inside: Vec<bool> = (0..pts.len()).map(|i| i % 3 == 0).collect();
        let (p, n, ins) = self_filter(pts.clone(), nrm, inside, &model, &g, &tcp, margin);
        assert!(
            want.len() > 1000 && want.len() < pts.len() - 1000,
            "{}",
            want.len()
        );
        assert_eq!(p, want.iter().map(|&i| pts[i]).collect::<Vec<_>>());
        assert_eq!(n.iter().map(|v| v.x as usize).collect::<Vec<_>>(), want);
        assert_eq!(ins, want.iter().map(|&i| i % 3 == 0).collect::<Vec<_>>());
    }
}
