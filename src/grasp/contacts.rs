//! Closing the two fingers along the closing axis onto a cloud: the first contact of each
//! finger and its surface normal, then the force-closure score and label of the grasp.
//!
//! In the grasp frame the −y finger moves towards +y and the +y finger towards −y, sweeping the
//! closing region at full opening. A finger's first contact is the cloud point of the closing
//! region with the smallest (largest) y. Because a finger pad is flat and a cloud is noisy, the
//! contact *point* is the centroid of the patch of points within `patch` metres of that
//! extreme (two parallel faces give their patch centres, not two arbitrary points of each
//! face). The contact *normal* comes from the normals near the extreme point, each first turned
//! to face its finger (only a surface facing the finger can touch it): by default the one
//! closest to the pad's normal among the closing-region points within `normal_radius`
//! ([`ContactNormal::PadAligned`]; see there why), or their plain mean
//! ([`ContactNormal::Mean`]). On the default pile scene the pad-aligned rule raised the
//! agreement of reconstruction and true-geometry labels from ~97 % to ~99 % (kept grasps:
//! ~85 % to ~92 %), because sharp true edges and rounded reconstructed ones no longer differ.

use crate::grasp::closure::{Contact, Label, MuLadder, Thresholds};
use crate::grasp::cloud::Cloud;
use crate::math::{Iso3, Pt3, Vec3};
use crate::robot::gripper::GripperGeometry;
use serde::{Deserialize, Serialize};

/// Settings of the finger closing.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ContactConfig {
    /// Depth in metres (along the closing axis) of the contact patch behind the first point.
    pub patch: f32,
    /// Radius in metres of the neighbourhood of the first point whose normals give the
    /// contact normal.
    pub normal_radius: f32,
    /// How the neighbourhood's normals make the contact normal.
    pub normal: ContactNormal,
    /// Fewest cloud points in the closing region for the fingers to close on something.
    pub min_points: usize,
}

impl Default for ContactConfig {
    /// A 2 mm patch, normals within 3 mm; at least 3 points.
    fn default() -> Self {
        ContactConfig {
            patch: 0.002,
            normal_radius: 0.003,
            normal: ContactNormal::PadAligned,
            min_points: 3,
        }
    }
}

/// How a finger's contact normal is taken from the cloud normals near its first point.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactNormal {
    /// Of the normals of the closing-region points within `normal_radius` of the first point,
    /// the one closest to the pad's normal. A flat pad touches a convex object where the pad's
    /// normal lies in the object's normal cone, so at a sharp edge it meets the face that
    /// faces it, not an average of the two faces (which a rounded reconstruction and the
    /// sharp true shape would disagree on); where the object runs past the pad's rim the
    /// normals inside the pad are all tilted and the least tilted one is the rim contact's.
    PadAligned,
    /// The mean of the normals of all cloud points within `normal_radius` of the first point.
    Mean,
}

/// The two first contacts of a closing grasp (world frame), −y finger first.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FingerContacts {
    /// Contact of the −y finger, then of the +y finger.
    pub contacts: [Contact; 2],
    /// Distance between the finger pads at contact (metres): the grasp's width.
    pub width: f32,
    /// Cloud points in the closing region.
    pub points: usize,
}

/// Closes the fingers of the gripper at `pose` (opened to its maximum) onto `cloud`; `None`
/// when the closing region holds fewer than `min_points` points or the cloud has no normals.
pub fn close_fingers(
    cloud: &Cloud,
    pose: &Iso3,
    gripper: &GripperGeometry,
    cfg: &ContactConfig,
) -> Option<FingerContacts> {
    if !cloud.has_normals() {
        return None;
    }
    let region = gripper.closing_region(gripper.max_opening);
    let mut inside: Vec<(u32, Pt3)> = Vec::with_capacity(256);
    let (mut lo, mut hi) = (f32::INFINITY, f32::NEG_INFINITY);
    let (mut ilo, mut ihi) = (0usize, 0usize);
    cloud.visit_box(pose, &region, |i, q| {
        if q.y < lo || (q.y == lo && i < ilo) {
            lo = q.y;
            ilo = i;
        }
        if q.y > hi || (q.y == hi && i < ihi) {
            hi = q.y;
            ihi = i;
        }
        inside.push((i as u32, *q));
    });
    if inside.len() < cfg.min_points.max(1) {
        return None;
    }
    let y_axis = pose.rotation * Vec3::y();
    let (mut c0, mut k0, mut c1, mut k1) = (Vec3::zeros(), 0u32, Vec3::zeros(), 0u32);
    for (_, q) in &inside {
        if q.y <= lo + cfg.patch {
            c0 += q.coords;
            k0 += 1;
        }
        if q.y >= hi - cfg.patch {
            c1 += q.coords;
            k1 += 1;
        }
    }
    let normals = cloud.normals();
    let (q0, q1) = (
        inside.iter().find(|e| e.0 as usize == ilo).map(|e| e.1),
        inside.iter().find(|e| e.0 as usize == ihi).map(|e| e.1),
    );
    let r2 = cfg.normal_radius * cfg.normal_radius;
    // The contact normal of the finger facing `facing` whose first point is `first`.
    let normal_at = |i: usize, first: Option<Pt3>, facing: Vec3| -> Vec3 {
        let turn = |n: Vec3| if n.dot(&facing) < 0.0 { -n } else { n };
        match cfg.normal {
            ContactNormal::Mean => {
                let mut sum = Vec3::zeros();
                cloud.visit_radius(&cloud.points()[i], cfg.normal_radius, |j, _| {
                    sum += turn(normals[j]);
                });
                sum.try_normalize(1e-9).unwrap_or(facing)
            }
            ContactNormal::PadAligned => {
                let first = first.expect("the first point is inside");
                let mut best = (f32::NEG_INFINITY, facing);
                for (j, q) in &inside {
                    if (q - first).norm_squared() <= r2 {
                        let n = turn(normals[*j as usize]);
                        let d = n.dot(&facing);
                        if d > best.0 {
                            best = (d, n);
                        }
                    }
                }
                best.1
            }
        }
    };
    let contact = |c: Vec3, k: u32, i: usize, first: Option<Pt3>, facing: Vec3| Contact {
        point: pose * Pt3::from(c / k as f32),
        normal: normal_at(i, first, facing),
    };
    Some(FingerContacts {
        contacts: [
            contact(c0, k0, ilo, q0, -y_axis),
            contact(c1, k1, ihi, q1, y_axis),
        ],
        width: hi - lo,
        points: inside.len(),
    })
}

/// A grasp's force-closure evaluation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GraspQuality {
    /// Smallest ladder μ that closes; `None` = not closed at the largest (a marked negative),
    /// or nothing between the fingers.
    pub score: Option<f32>,
    /// Good, bad or between the thresholds.
    pub label: Label,
    /// The contacts, when the fingers closed on something.
    pub contacts: Option<FingerContacts>,
}

impl GraspQuality {
    /// Width between the finger pads at contact (0 without contacts).
    pub fn width(&self) -> f32 {
        self.contacts.map_or(0.0, |c| c.width)
    }
}

/// Everything that turns a grasp pose and a cloud into a label.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Labeller {
    /// The gripper.
    pub gripper: GripperGeometry,
    /// The μ ladder.
    pub ladder: MuLadder,
    /// Good / bad thresholds.
    pub thresholds: Thresholds,
    /// Finger closing settings.
    pub contact: ContactConfig,
}

impl Labeller {
    /// Contacts, μ sweep and label of the grasp at `pose` on `cloud`.
    pub fn evaluate(&self, cloud: &Cloud, pose: &Iso3) -> GraspQuality {
        let contacts = close_fingers(cloud, pose, &self.gripper, &self.contact);
        let score = contacts.and_then(|c| self.ladder.score(&c.contacts[0], &c.contacts[1]));
        GraspQuality {
            score,
            label: self.thresholds.label(score),
            contacts,
        }
    }
}
