//! Nguyen's two-contact force-closure test, the paper's μ ladder and the good/bad labels
//! (paper §3.2, eq. 3; §5.2, eq. 5).
//!
//! With contacts p₁, p₂, outward unit normals n₁, n₂ and v̂ = (p₂ − p₁)/‖p₂ − p₁‖:
//! α₁ = acos(n₁·(−v̂)), α₂ = acos(n₂·v̂), β = atan μ; the grasp is in force closure iff
//! α₁ < β and α₂ < β. The score of a grasp is the smallest μ of the ladder (3.0 down to 0.3)
//! that still closes; a grasp that does not close at the largest μ is a *marked negative*.

use crate::error::{Error, Result};
use crate::math::{Pt3, Vec3};
use serde::{Deserialize, Serialize};

/// The μ ladder of the paper (§5.2), largest first.
pub const PAPER_LADDER: [f32; 15] = [
    3.0, 2.0, 1.7, 1.4, 1.3, 1.2, 1.1, 1.0, 0.9, 0.8, 0.7, 0.6, 0.5, 0.4, 0.3,
];

/// The `mu` stored for a grasp that does not close at the ladder's largest μ.
pub const NOT_CLOSED_MU: f32 = f32::INFINITY;

/// One finger contact: a surface point and the surface's outward unit normal there.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Contact {
    /// Contact point (world or any common frame).
    pub point: Pt3,
    /// Outward unit surface normal at the point.
    pub normal: Vec3,
}

/// The contact angles (α₁, α₂) in radians; `None` when the two points coincide.
pub fn contact_angles(c1: &Contact, c2: &Contact) -> Option<(f32, f32)> {
    let d = c2.point - c1.point;
    let len = d.norm();
    if len.is_nan() || len <= 1e-9 {
        return None;
    }
    let v = d / len;
    let a1 = c1.normal.dot(&-v).clamp(-1.0, 1.0).acos();
    let a2 = c2.normal.dot(&v).clamp(-1.0, 1.0).acos();
    Some((a1, a2))
}

/// Nguyen's test: whether the contact line lies strictly inside both friction cones at `mu`.
pub fn force_closure(c1: &Contact, c2: &Contact, mu: f32) -> bool {
    let beta = mu.atan();
    contact_angles(c1, c2).is_some_and(|(a1, a2)| a1 < beta && a2 < beta)
}

/// The smallest friction coefficient that closes in the continuum, tan(max(α₁, α₂))
/// (infinite at 90° or more, or for coinciding points).
pub fn critical_mu(c1: &Contact, c2: &Contact) -> f32 {
    match contact_angles(c1, c2) {
        Some((a1, a2)) if a1.max(a2) < std::f32::consts::FRAC_PI_2 => a1.max(a2).tan(),
        _ => f32::INFINITY,
    }
}

/// A descending list of friction coefficients tried from the largest down (the paper's
/// `list_μ`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f32>", into = "Vec<f32>")]
pub struct MuLadder {
    values: Vec<f32>,
    betas: Vec<f32>,
}

impl Default for MuLadder {
    /// The paper's ladder 3.0, 2.0, 1.7, …, 0.4, 0.3.
    fn default() -> Self {
        MuLadder::new(PAPER_LADDER.to_vec()).expect("the paper's ladder is valid")
    }
}

impl TryFrom<Vec<f32>> for MuLadder {
    type Error = Error;
    fn try_from(v: Vec<f32>) -> Result<Self> {
        MuLadder::new(v)
    }
}

impl From<MuLadder> for Vec<f32> {
    fn from(l: MuLadder) -> Vec<f32> {
        l.values
    }
}

impl MuLadder {
    /// A ladder from values that are positive, finite and strictly decreasing.
    pub fn new(values: Vec<f32>) -> Result<Self> {
        if values.is_empty() {
            return Err(Error::invalid("μ ladder", "no values"));
        }
        for (i, &v) in values.iter().enumerate() {
            if !(v.is_finite() && v > 0.0) {
                return Err(Error::invalid(
                    "μ ladder",
                    format!("value [{i}] = {v} must be a positive number"),
                ));
            }
            if i > 0 && v >= values[i - 1] {
                return Err(Error::invalid(
                    "μ ladder",
                    format!(
                        "values must decrease: [{i}] = {v} follows {}",
                        values[i - 1]
                    ),
                ));
            }
        }
        let betas = values.iter().map(|m| m.atan()).collect();
        Ok(MuLadder { values, betas })
    }

    /// The coefficients, largest first.
    pub fn values(&self) -> &[f32] {
        &self.values
    }

    /// The largest coefficient (where the sweep starts).
    pub fn max(&self) -> f32 {
        self.values[0]
    }

    /// The paper's sweep: start at the largest μ and step down while the grasp still closes;
    /// the last μ that closes is the score, `None` if it does not close at the largest.
    pub fn score(&self, c1: &Contact, c2: &Contact) -> Option<f32> {
        let (a1, a2) = contact_angles(c1, c2)?;
        self.score_angle(a1.max(a2))
    }

    /// The score for a largest contact angle `alpha` (radians).
    pub fn score_angle(&self, alpha: f32) -> Option<f32> {
        let mut best = None;
        for (&mu, &beta) in self.values.iter().zip(&self.betas) {
            if alpha < beta {
                best = Some(mu);
            } else {
                break;
            }
        }
        best
    }
}

/// The class of a scored grasp.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Label {
    /// μ ≤ the good threshold: label 1.
    Good,
    /// μ ≥ the bad threshold, or not closed at the largest μ: label 0.
    Bad,
    /// Between the thresholds: left out of the dataset.
    Between,
}

impl Label {
    /// The dataset's `label` byte (1 good, 0 bad); `None` for grasps left out.
    pub fn as_u8(self) -> Option<u8> {
        match self {
            Label::Good => Some(1),
            Label::Bad => Some(0),
            Label::Between => None,
        }
    }
}

/// Label thresholds on the score (the paper's th_good = 0.45, th_bad = 0.75).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Thresholds {
    /// Scores at or below are good.
    pub good: f32,
    /// Scores at or above (and grasps that never close) are bad.
    pub bad: f32,
}

impl Default for Thresholds {
    /// th_good = 0.45, th_bad = 0.75.
    fn default() -> Self {
        Thresholds {
            good: 0.45,
            bad: 0.75,
        }
    }
}

impl Thresholds {
    /// Checks good < bad and both positive.
    pub fn validate(&self) -> Result<()> {
        if !(self.good > 0.0 && self.good < self.bad && self.bad.is_finite()) {
            return Err(Error::invalid(
                "label thresholds",
                format!(
                    "need 0 < good < bad, got good = {} and bad = {}",
                    self.good, self.bad
                ),
            ));
        }
        Ok(())
    }

    /// The label of a score (`None` = not closed at the largest μ, a marked negative).
    pub fn label(&self, score: Option<f32>) -> Label {
        match score {
            None => Label::Bad,
            Some(mu) if mu <= self.good => Label::Good,
            Some(mu) if mu >= self.bad => Label::Bad,
            Some(_) => Label::Between,
        }
    }
}

/// The stored `mu` of a score: the ladder value, or [`NOT_CLOSED_MU`] (+∞) for a marked
/// negative.
pub fn stored_mu(score: Option<f32>) -> f32 {
    score.unwrap_or(NOT_CLOSED_MU)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pair(theta1: f32, theta2: f32) -> (Contact, Contact) {
        // Contact line along +y; normals tilted from it by θ about z (and x for the second).
        let c1 = Contact {
            point: Pt3::new(0.0, -0.02, 0.0),
            normal: Vec3::new(theta1.sin(), -theta1.cos(), 0.0),
        };
        let c2 = Contact {
            point: Pt3::new(0.0, 0.02, 0.0),
            normal: Vec3::new(0.0, theta2.cos(), theta2.sin()),
        };
        (c1, c2)
    }

    #[test]
    fn antipodal_closes_at_the_lowest_mu() {
        let (a, b) = pair(0.0, 0.0);
        assert_eq!(MuLadder::default().score(&a, &b), Some(0.3));
        assert!(force_closure(&a, &b, 0.01));
        assert_eq!(critical_mu(&a, &b), 0.0);
        assert_eq!(Thresholds::default().label(Some(0.3)), Label::Good);
    }

    #[test]
    fn angle_closes_at_first_ladder_value_at_or_above_tan() {
        let ladder = MuLadder::default();
        for i in 1..200 {
            let theta = i as f32 * 0.0035; // up to ~40°, past atan 0.3 … atan 0.8
            let t = theta.tan();
            // Skip angles whose tangent sits within float error of a ladder value.
            if ladder.values().iter().any(|v| (v - t).abs() < 1e-4) {
                continue;
            }
            let expect = ladder.values().iter().rev().copied().find(|&v| v > t);
            for (t1, t2) in [(theta, 0.0), (0.0, theta), (theta, theta * 0.5)] {
                let (a, b) = pair(t1, t2);
                assert_eq!(ladder.score(&a, &b), expect, "θ = {theta}, tan θ = {t}");
                assert!((critical_mu(&a, &b) - t).abs() < 1e-4);
            }
        }
        // A cone just wider than 3.0 does not close: a marked negative, labelled bad.
        let (a, b) = pair(3.05f32.atan(), 0.0);
        assert_eq!(ladder.score(&a, &b), None);
        assert_eq!(Thresholds::default().label(None), Label::Bad);
        assert!(stored_mu(None).is_infinite());
        // Normals pointing the wrong way never close.
        let (a, b) = pair(std::f32::consts::PI, 0.0);
        assert!(!force_closure(&a, &b, 100.0));
        assert!(critical_mu(&a, &b).is_infinite());
    }

    #[test]
    fn strict_inequality_at_a_ladder_value() {
        // α = atan 0.5 exactly closes at 0.6, not at 0.5 (α < β is strict).
        let l = MuLadder::default();
        assert_eq!(l.score_angle(0.5f32.atan()), Some(0.6));
        assert_eq!(l.score_angle(0.5f32.atan() - 1e-4), Some(0.5));
    }

    #[test]
    fn labels_follow_the_thresholds() {
        let th = Thresholds::default();
        let l = MuLadder::default();
        let labels: Vec<Label> = l.values().iter().map(|&m| th.label(Some(m))).collect();
        let good = labels.iter().filter(|&&x| x == Label::Good).count();
        let between = labels.iter().filter(|&&x| x == Label::Between).count();
        assert_eq!(
            (good, between),
            (2, 3),
            "0.4, 0.3 good; 0.7, 0.6, 0.5 left out"
        );
        assert_eq!(Label::Good.as_u8(), Some(1));
        assert_eq!(Label::Bad.as_u8(), Some(0));
        assert_eq!(Label::Between.as_u8(), None);
        assert!(Thresholds {
            good: 0.8,
            bad: 0.7
        }
        .validate()
        .is_err());
    }

    #[test]
    fn coincident_points_do_not_close() {
        let c = Contact {
            point: Pt3::origin(),
            normal: Vec3::y(),
        };
        assert_eq!(MuLadder::default().score(&c, &c), None);
    }

    #[test]
    fn ladder_validation() {
        assert!(MuLadder::new(vec![]).is_err());
        assert!(MuLadder::new(vec![1.0, 1.0]).is_err());
        assert!(MuLadder::new(vec![1.0, -0.1]).is_err());
        let l: MuLadder = serde_json::from_str("[2.0, 1.0, 0.5]").unwrap();
        assert_eq!(l.values(), &[2.0, 1.0, 0.5]);
        assert!(serde_json::from_str::<MuLadder>("[0.5, 1.0]").is_err());
        assert_eq!(serde_json::to_string(&l).unwrap(), "[2.0,1.0,0.5]");
    }
}
