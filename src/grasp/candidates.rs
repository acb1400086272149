//! GPD-style 6-DOF grasp candidates on a cloud with normals.
//!
//! For a sampled surface point p the neighbourhood's normals give a local frame (normal n,
//! binormal b, curvature axis a: the eigenvectors of Σ nᵢnᵢᵀ, largest to smallest). Hands are
//! tried at `rotations` angles φ about a (approach x = −(cos φ n + sin φ b), closing axis
//! y = a × x, z = a), at `lateral_steps` finger placements along y, and each is pushed along
//! the approach as deep as it goes without any cloud point inside a finger or the palm and
//! with the whole hand (and its pre-grasp retreat) above the table. Of the collision-free
//! placements with enough points between the fingers, the middle one of the longest run is
//! kept (as GPD does), plus `approach_steps − 1` shallower copies `approach_step` apart.
//!
//! Grasp frame: origin at the centre of the closing region, x approach, y closing, z = x × y;
//! the hand is open to [`GripperGeometry::max_opening`].

use crate::error::{Error, Result};
use crate::grasp::cloud::Cloud;
use crate::grasp::scan::{blocking, count_in, Rel, Turned};
use crate::math::{any_orthogonal, Iso3, Pt3, Vec3};
use crate::rng::Rng;
use crate::robot::gripper::{GraspBox, GripperGeometry};
use nalgebra::{Matrix3, Rotation3, SymmetricEigen, UnitQuaternion};
use serde::{Deserialize, Serialize};

/// Settings of the candidate sampler (GPD's defaults where it has one).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct CandidateConfig {
    /// Radius (m) of the neighbourhood whose normals give the local frame.
    pub neighbour_radius: f32,
    /// Hand orientations about the curvature axis, spread over (−90°, 90°).
    pub rotations: usize,
    /// Finger placements along the closing axis, spread over the opening.
    pub lateral_steps: usize,
    /// Approach depths kept per orientation: the deepest and this many − 1 shallower ones.
    pub approach_steps: usize,
    /// Distance (m) between kept approach depths.
    pub approach_step: f32,
    /// The sample point stays at least this far (m) inside the fingertip and palm lines.
    pub depth_margin: f32,
    /// Fewest cloud points between the fingers.
    pub min_points_between: usize,
    /// Lowest height (m) of any part of the hand above the table top.
    pub table_clearance: f32,
    /// The pre-grasp pose this far (m) back along the approach must clear the table too.
    pub retreat: f32,
}

impl Default for CandidateConfig {
    /// 1 cm neighbourhoods, 8 orientations, 10 finger placements, one depth per orientation,
    /// 10 points between the fingers, 3 mm table clearance, 5 cm retreat.
    fn default() -> Self {
        CandidateConfig {
            neighbour_radius: 0.01,
            rotations: 8,
            lateral_steps: 10,
            approach_steps: 1,
            approach_step: 0.01,
            depth_margin: 0.005,
            min_points_between: 10,
            table_clearance: 0.003,
            retreat: 0.05,
        }
    }
}

impl CandidateConfig {
    /// Checks counts ≥ 1 and lengths non-negative.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(Error::invalid("candidate config", m));
        if self.rotations == 0 || self.lateral_steps == 0 || self.approach_steps == 0 {
            return bad("rotations, lateral_steps and approach_steps must be at least 1".into());
        }
        for (name, v) in [
            ("neighbour_radius", self.neighbour_radius),
            ("approach_step", self.approach_step),
            ("depth_margin", self.depth_margin),
            ("table_clearance", self.table_clearance),
            ("retreat", self.retreat),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} = {v} must be a non-negative number"));
            }
        }
        if self.neighbour_radius <= 0.0 {
            return bad("neighbour_radius must be positive".into());
        }
        Ok(())
    }
}

/// A collision-free hand (open to the maximum) with points between its fingers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Candidate {
    /// Grasp pose `T_world_grasp`.
    pub pose: Iso3,
    /// The sampled surface point it was built around.
    pub sample: Pt3,
    /// Cloud points between the fingers.
    pub points_between: u32,
}

/// The local frame at a surface point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalFrame {
    /// Outward surface normal (dominant normal of the neighbourhood).
    pub normal: Vec3,
    /// a × n.
    pub binormal: Vec3,
    /// Axis of least normal variation (a cylinder's axis).
    pub axis: Vec3,
}

/// Counts of what the sampler did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct CandidateStats {
    /// Surface points sampled.
    pub samples: u64,
    /// Hands tried (orientation × finger placement).
    pub hands: u64,
    /// Of those, collision-free with enough points between the fingers.
    pub feasible: u64,
    /// Candidates returned.
    pub candidates: u64,
}

impl CandidateStats {
    /// Adds another tally.
    pub fn add(&mut self, o: &CandidateStats) {
        self.samples += o.samples;
        self.hands += o.hands;
        self.feasible += o.feasible;
        self.candidates += o.candidates;
    }
}

/// Samples candidates on one cloud (collision checks against it and an optional table plane).
#[derive(Clone, Debug)]
pub struct CandidateSampler<'a> {
    cloud: &'a Cloud,
    gripper: GripperGeometry,
    cfg: CandidateConfig,
    table_z: Option<f32>,
    threads: usize,
}

/// Lowest world z offset of the boxes' corners under rotation columns x, y, z.
fn lowest_corner(boxes: &[GraspBox], x: &Vec3, y: &Vec3, z: &Vec3) -> f32 {
    boxes
        .iter()
        .map(|b| {
            let r = [x.z, y.z, z.z];
            (0..3)
                .map(|i| (b.min[i] * r[i]).min(b.max[i] * r[i]))
                .sum::<f32>()
        })
        .fold(f32::INFINITY, f32::min)
}

/// Whether the hand at `pose` (open to the maximum) has a cloud point inside a finger or the
/// palm, or reaches below `table_z + clearance`.
pub fn hand_collides(
    cloud: &Cloud,
    pose: &Iso3,
    gripper: &GripperGeometry,
    table_z: Option<f32>,
    clearance: f32,
) -> bool {
    let boxes = gripper.boxes(gripper.max_opening);
    if let Some(tz) = table_z {
        let r = pose.rotation.to_rotation_matrix();
        let m = r.matrix();
        let low = lowest_corner(
            &boxes,
            &m.column(0).into(),
            &m.column(1).into(),
            &m.column(2).into(),
        );
        if pose.translation.vector.z + low < tz + clearance - 1e-6 {
            return true;
        }
    }
    boxes.iter().any(|b| cloud.any_in_box(pose, b))
}

/// A rotation with the given orthonormal columns.
fn rotation(x: &Vec3, y: &Vec3, z: &Vec3) -> UnitQuaternion<f32> {
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[*x, *y, *z],
    )))
}

impl<'a> CandidateSampler<'a> {
    /// A sampler on `cloud` (which must carry normals) with the table top at `table_z`, if any.
    pub fn new(
        cloud: &'a Cloud,
        gripper: GripperGeometry,
        cfg: CandidateConfig,
        table_z: Option<f32>,
    ) -> Result<Self> {
        cfg.validate()?;
        if !cloud.has_normals() {
            return Err(Error::invalid(
                "candidate sampler",
                "the cloud has no normals",
            ));
        }
        Ok(CandidateSampler {
            cloud,
            gripper,
            cfg,
            table_z,
            threads: crate::par::cores(),
        })
    }

    /// Threads [`CandidateSampler::sample`] runs on (default: the available cores); the
    /// candidates do not depend on it.
    pub fn with_threads(mut self, threads: usize) -> Self {
        self.threads = threads.max(1);
        self
    }

    /// The settings.
    pub fn config(&self) -> &CandidateConfig {
        &self.cfg
    }

    /// The local frame at `p` with outward normal `n`, from the normals within the
    /// neighbourhood radius (the point's own normal alone if it has fewer than 3 neighbours).
    pub fn local_frame(&self, p: &Pt3, n: &Vec3) -> LocalFrame {
        let normals = self.cloud.normals();
        let mut m = Matrix3::zeros();
        let mut k = 0;
        self.cloud
            .visit_radius(p, self.cfg.neighbour_radius, |i, _| {
                let v = normals[i];
                m += v * v.transpose();
                k += 1;
            });
        let n0 = n.try_normalize(1e-9).unwrap_or(Vec3::z());
        let (normal, axis) = if k < 3 {
            (n0, any_orthogonal(&n0))
        } else {
            let e = SymmetricEigen::new(m);
            let mut normal: Vec3 = e.eigenvectors.column(e.eigenvalues.imax()).into();
            if normal.dot(&n0) < 0.0 {
                normal = -normal;
            }
            let imin = e.eigenvalues.imin();
            let axis: Vec3 = e.eigenvectors.column(imin).into();
            let axis = (axis - normal * normal.dot(&axis))
                .try_normalize(1e-6)
                .unwrap_or_else(|| any_orthogonal(&normal));
            (normal, axis)
        };
        LocalFrame {
            normal,
            binormal: axis.cross(&normal),
            axis,
        }
    }

    /// Candidates around the surface point `p` (outward normal `n`), appended to `out`.
    pub fn candidates_at(
        &self,
        p: &Pt3,
        n: &Vec3,
        out: &mut Vec<Candidate>,
        stats: &mut CandidateStats,
    ) {
        stats.samples += 1;
        let cfg = &self.cfg;
        let g = &self.gripper;
        let fr = self.local_frame(p, n);
        let boxes = g.boxes(g.max_opening);
        let region = g.closing_region(g.max_opening);
        let s_max = region.max.x - cfg.depth_margin;
        let s_min = region.min.x + cfg.depth_margin;
        if s_min > s_max {
            return;
        }
        let w = g.max_opening;
        let lat = cfg.lateral_steps;
        let ts: Vec<f32> = (0..lat)
            .map(|j| -0.5 * w + w * (j as f32 + 0.5) / lat as f32)
            .collect();
        let (t_lo, t_hi) = (ts[0], ts[lat - 1]);
        // Reach of the hand around p over all placements: |z| ≤ hz, in-plane radius ≤ rxy.
        let hz = boxes
            .iter()
            .map(|b| b.min.z.abs().max(b.max.z.abs()))
            .fold(0.0, f32::max);
        let (mut rx, mut ry) = (0.0f32, 0.0f32);
        for b in &boxes {
            rx = rx.max((b.min.x - s_max).abs()).max((b.max.x - s_min).abs());
            ry = ry.max((b.min.y - t_hi).abs()).max((b.max.y - t_lo).abs());
        }
        let rxy = (rx * rx + ry * ry).sqrt();
        let hand_y = boxes
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), b| {
                (lo.min(b.min.y), hi.max(b.max.y))
            });
        let hand_x = boxes
            .iter()
            .fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), b| {
                (lo.min(b.min.x), hi.max(b.max.x))
            });
        let x_band = (hand_x.0 - s_max, hand_x.1 - s_min);
        let y_band = (hand_y.0 - t_hi, hand_y.1 - t_lo);
        let a = fr.axis;
        let ext = Vec3::from_fn(|i, _| rxy * (1.0 - a[i] * a[i]).max(0.0).sqrt() + hz * a[i].abs());
        let floor = self
            .table_z
            .map_or(f32::NEG_INFINITY, |z| z + cfg.table_clearance);
        // Neighbourhood in (u, v, w) = (d·n, d·b, d·a), d = q − p.
        let mut nb = Rel::default();
        // Nothing below the floor counts, so its grid cells (the table's) are not visited.
        let mut lo = p - ext;
        lo.z = lo.z.max(floor);
        self.cloud.visit_aabb(&lo, &(p + ext), |_, q| {
            if q.z < floor {
                return;
            }
            let d = q - p;
            let wz = d.dot(&a);
            if wz.abs() > hz {
                return;
            }
            let (u, v) = (d.dot(&fr.normal), d.dot(&fr.binormal));
            if u * u + v * v <= rxy * rxy {
                nb.push([u, v, wz]);
            }
        });
        let mut rel = Turned::default();
        let mut feasible: Vec<Option<(f32, u32)>> = vec![None; lat];
        let nrot = cfg.rotations;
        for k in 0..nrot {
            let phi = -std::f32::consts::FRAC_PI_2
                + std::f32::consts::PI * (k as f32 + 0.5) / nrot as f32;
            let (sp, cp) = phi.sin_cos();
            let x = -(fr.normal * cp + fr.binormal * sp);
            let y = a.cross(&x);
            // Only points that some placement and depth can put inside the hand.
            rel.turn_from(&nb, cp, sp, x_band, y_band);
            let low = lowest_corner(&boxes, &x, &y, &a);
            for (j, &t) in ts.iter().enumerate() {
                stats.hands += 1;
                feasible[j] = self.deepest(&rel, &boxes, &region, p, &x, &y, low, t, s_min, s_max);
                if feasible[j].is_some() {
                    stats.feasible += 1;
                }
            }
            // The middle placement of the longest run of feasible ones.
            let Some((start, len)) = longest_run(&feasible) else {
                continue;
            };
            let j = start + (len - 1) / 2;
            let (s0, hi_lim) = (
                feasible[j].unwrap().0,
                self.upper_limit(p, &x, &y, low, ts[j], s_max),
            );
            let rot = rotation(&x, &y, &a);
            for step in 0..cfg.approach_steps {
                let s = s0 + step as f32 * cfg.approach_step;
                if s > hi_lim + 1e-6 {
                    break;
                }
                let between = count_in(&rel, &region, s, ts[j]);
                if between < cfg.min_points_between as u32 {
                    continue;
                }
                let origin = p - x * s - y * ts[j];
                out.push(Candidate {
                    pose: Iso3::from_parts(origin.coords.into(), rot),
                    sample: *p,
                    points_between: between,
                });
                stats.candidates += 1;
            }
        }
    }

    /// The shallowest allowed depth s at placement t (table and retreat), capped at `s_max`.
    #[allow(clippy::too_many_arguments)]
    fn upper_limit(&self, p: &Pt3, x: &Vec3, y: &Vec3, low: f32, t: f32, s_max: f32) -> f32 {
        match self.table_z {
            Some(tz) if x.z > 0.0 => {
                let k = p.z - t * y.z + low - (tz + self.cfg.table_clearance);
                s_max.min(k / x.z - self.cfg.retreat)
            }
            _ => s_max,
        }
    }

    /// The deepest collision-free depth s at placement t and the points between the fingers
    /// there, or `None`.
    #[allow(clippy::too_many_arguments)]
    fn deepest(
        &self,
        rel: &Turned,
        boxes: &[GraspBox; 3],
        region: &GraspBox,
        p: &Pt3,
        x: &Vec3,
        y: &Vec3,
        low: f32,
        t: f32,
        s_min: f32,
        s_max: f32,
    ) -> Option<(f32, u32)> {
        // Table: hand corners z(s) = p.z − s·x.z − t·y.z + low ≥ table + clearance, also at the
        // retreat pose (s + retreat).
        let mut lo_lim = s_min;
        let hi_lim = self.upper_limit(p, x, y, low, t, s_max);
        if let Some(tz) = self.table_z {
            let k = p.z - t * y.z + low - (tz + self.cfg.table_clearance);
            if x.z < 0.0 {
                lo_lim = lo_lim.max(k / x.z);
            } else if x.z == 0.0 && k < 0.0 {
                return None;
            }
        }
        if lo_lim > hi_lim {
            return None;
        }
        // The deepest depth up to hi_lim that no point blocks.
        let block = blocking(rel, boxes, t, hi_lim)?;
        let s = lo_lim.max(block + 1e-4);
        if s > hi_lim {
            return None;
        }
        let between = count_in(rel, region, s, t);
        (between >= self.cfg.min_points_between as u32).then_some((s, between))
    }

    /// `count` candidates' worth of sampling: surface points drawn (with replacement) from
    /// `points`/`normals` by `rng`, candidates built around each, in the order drawn (the same
    /// on any number of threads).
    pub fn sample(
        &self,
        points: &[Pt3],
        normals: &[Vec3],
        count: usize,
        rng: &mut Rng,
    ) -> (Vec<Candidate>, CandidateStats) {
        let mut out = Vec::new();
        let mut stats = CandidateStats::default();
        if points.is_empty() || normals.len() != points.len() {
            return (out, stats);
        }
        let picks: Vec<usize> = (0..count).map(|_| rng.below(points.len())).collect();
        // Samples claimed a few at a time, so a slow (or descheduled) thread holds up little.
        let parts = crate::par::map(&picks, self.threads, 4, |&i| {
            let (mut c, mut st) = (Vec::new(), CandidateStats::default());
            self.candidates_at(&points[i], &normals[i], &mut c, &mut st);
            (c, st)
        });
        for (c, st) in parts {
            out.extend(c);
            stats.add(&st);
        }
        (out, stats)
    }
}

/// Start and length of the first longest run of `Some`s.
fn longest_run<T>(v: &[Option<T>]) -> Option<(usize, usize)> {
    let mut best: Option<(usize, usize)> = None;
    let mut j = 0;
    while j < v.len() {
        if v[j].is_none() {
            j += 1;
            continue;
        }
        let s = j;
        while j < v.len() && v[j].is_some() {
            j += 1;
        }
        if best.is_none_or(|b| j - s > b.1) {
            best = Some((s, j - s));
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grasp::surface::{sample_box, sample_cylinder};

    #[test]
    fn the_candidates_do_not_depend_on_the_thread_count() {
        let (mut p, mut n) = sample_box(
            &Iso3::translation(0.0, 0.0, 0.03),
            &Vec3::new(0.02, 0.03, 0.03),
            0.003,
        );
        let (cp, cn) = sample_cylinder(&Iso3::translation(0.08, 0.02, 0.04), 0.02, 0.04, 0.003);
        p.extend(cp);
        n.extend(cn);
        let cloud = Cloud::new(&p, &n).unwrap();
        let g = GripperGeometry::default();
        let sampler = CandidateSampler::new(&cloud, g, CandidateConfig::default(), Some(0.0))
            .unwrap()
            .with_threads(1);
        let mut rng = Rng::new(7);
        let (one, stats) = sampler.sample(&p, &n, 60, &mut rng);
        assert!(one.len() > 30, "{stats:?}");
        assert_eq!(stats.samples, 60);
        let after = rng.next_u64();
        for threads in [2, 3, 8] {
            let mut rng = Rng::new(7);
            let got = sampler
                .clone()
                .with_threads(threads)
                .sample(&p, &n, 60, &mut rng);
            assert_eq!(got, (one.clone(), stats), "{threads} threads");
            assert_eq!(rng.next_u64(), after, "the same draws on {threads} threads");
        }
    }
}
