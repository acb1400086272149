//! The sim-only judge of the paper's criterion, strictly: the target rose with the hand by at
//! least [`LIFT_FRACTION`] of the lift, clear of the table, and stayed so, held by real
//! (force-carrying, not speculative) contact of both fingers in every 0.1 s of the hold; and the
//! robot touched no other object. The attempt runs through the safety layer like any other motion.

use crate::error::Error;
use crate::hardware::safety::Safe;
use crate::hardware::Robot;
use crate::robot::{Approach, GripperGeometry};
use crate::sim::sim_robot::{SimRobot, SimTruth};
use crate::trial::executor::{execute, ExecConfig, Grasp, Phase};
use crate::viz::Recorder;
use serde::{Deserialize, Serialize};

/// Why an attempt failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// The planner found no feasible grasp (the paper's ✗).
    NoGrasp,
    /// No joint solution within limits for the pre-grasp, approach or lift.
    Unreachable,
    /// The hand hit an object before the fingers closed.
    CollisionOnApproach,
    /// Nothing ended up between the fingers, or it never left the table.
    Slipped,
    /// The object was lifted but lost during the hold.
    DroppedInHold,
    /// The arm or gripper touched an object other than the target.
    TouchedOther,
    /// A motion timed out or the simulator failed.
    MotionError,
    /// The safety layer refused a command (it was not sent); the message is in the detail.
    Refused,
}

/// The judge's verdict on one attempt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Verdict {
    /// Success by the paper's criterion.
    pub success: bool,
    /// The first failure, if any.
    pub failure: Option<Failure>,
    /// The object grasped (between both fingers after closing), if any.
    pub target: Option<u32>,
    /// Other objects the robot touched during the attempt.
    pub touched_others: Vec<u32>,
    /// Width the fingers closed to (m).
    pub closed_width: Option<f32>,
    /// Free-text detail (error messages).
    pub detail: String,
    /// VGN's weaker test, where it was judged: after the lift the fingers still touch an
    /// object and are open by more than [`VGN_MIN_OPENING`] of their travel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub weak: Option<bool>,
}

/// Fraction of the commanded lift the target must rise by (from where it was when the fingers
/// closed) after the lift and at every slice of the hold.
pub const LIFT_FRACTION: f32 = 0.8;

/// Fraction of the opening the fingers must still be apart by for VGN's weaker test.
pub const VGN_MIN_OPENING: f32 = 0.1;

/// What the judge knows of an attempt and how strictly it is driven: `weak` also judges VGN's
/// weaker test, so a collision on the way in (which VGN's clutter removal allows) does not
/// stop the attempt before the lift; it still fails the paper's criterion.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct JudgeOptions {
    /// The object the planner aimed at, when known (contacts with it on approach are then not
    /// "other objects").
    pub intended: Option<u32>,
    /// Also judge VGN's weaker test after the lift.
    pub weak: bool,
}

/// The failure an executor error stands for when no phase check named one.
pub fn failure_of(e: &Error) -> Failure {
    match e {
        Error::Unreachable(_) => Failure::Unreachable,
        Error::Limit { .. } => Failure::Refused,
        _ => Failure::MotionError,
    }
}

/// Executes `grasp` on the simulated robot (behind its safety layer) and judges it, logging
/// the arm's and objects' poses to `rec` at the end of each phase.
pub fn judge_attempt(
    robot: &mut Safe<SimRobot>,
    grasp: &Grasp,
    gripper: &GripperGeometry,
    cfg: &ExecConfig,
    approach: &Approach,
    options: JudgeOptions,
    rec: &Recorder,
) -> Verdict {
    let intended = options.intended;
    robot.inner_mut().reset_touches();
    let mut target: Option<u32> = None;
    let mut failure: Option<Failure> = None;
    let mut approach_touch: Vec<u32> = vec![];
    let mut reached: Option<Phase> = None;
    let mut notes: Vec<String> = vec![];
    let mut weak: Option<bool> = None;
    // A failure found at closing that the weak test lets go on to the lift.
    let mut deferred: Option<String> = None;
    let start_poses = robot.inner().object_poses();
    // The target's height and the tcp's when the fingers closed.
    let mut z_closed: Option<(f32, f32)> = None;
    // The target's pose in the tcp frame when the fingers closed.
    let mut in_hand: Option<crate::math::Iso3> = None;
    let need_rise = LIFT_FRACTION * approach.lift;
    let moved = |r: &SimRobot, since: &[(u32, crate::math::Iso3)]| -> Vec<(u32, f32)> {
        r.object_poses()
            .into_iter()
            .filter_map(|(id, p)| {
                let (_, p0) = since.iter().find(|(i, _)| *i == id)?;
                let d = (p.translation.vector - p0.translation.vector).norm();
                (d > 0.005).then_some((id, d))
            })
            .collect()
    };
    let mut pre_poses = start_poses.clone();
    let mut observe = |phase: Phase, safe: &mut Safe<SimRobot>| -> crate::Result<()> {
        reached = Some(phase);
        let tcp = safe.tcp_pose();
        // Real contact of both fingers at some step of the phase (the hold: of each 0.1 s).
        let [h0, h1] = safe.inner_mut().take_held();
        let held_by_both: Vec<u32> = h0.into_iter().filter(|id| h1.contains(id)).collect();
        let r: &SimRobot = safe.inner();
        if rec.is_enabled() {
            rec.set_time(r.time());
            crate::sim::record::log_poses(rec, r)?;
            if phase != Phase::Holding {
                rec.text(crate::viz::paths::LOG, &format!("phase {phase:?}"))?;
            }
        }
        match phase {
            Phase::PreGrasp => {
                // Touches on the way to the pre-grasp pose count as approach collisions.
                approach_touch.extend(r.touched());
                let m = moved(r, &start_poses);
                if !m.is_empty() {
                    notes.push(format!(
                        "moved on the way to pre-grasp: {} (touched by the robot: {:?})",
                        fmt_moved(&m),
                        r.touched()
                    ));
                }
                pre_poses = r.object_poses();
            }
            Phase::Approached => {
                if let Ok(tcp) = &tcp {
                    let d = tcp.translation.vector - grasp.pose.translation.vector;
                    notes.push(format!("tcp error at grasp {:.1} mm", d.norm() * 1e3));
                }
                let m = moved(r, &pre_poses);
                if !m.is_empty() {
                    notes.push(format!("pushed on approach: {}", fmt_moved(&m)));
                }
                let near = r
                    .object_poses()
                    .into_iter()
                    .map(|(id, p)| {
                        let d = grasp.pose.inverse() * crate::math::Pt3::from(p.translation.vector);
                        (id, d)
                    })
                    .min_by(|a, b| a.1.coords.norm().total_cmp(&b.1.coords.norm()));
                if let Some((id, d)) = near {
                    notes.push(format!(
                        "nearest object {id} centre in grasp frame ({:.0}, {:.0}, {:.0}) mm",
                        d.x * 1e3,
                        d.y * 1e3,
                        d.z * 1e3
                    ));
                }
                approach_touch.extend(r.touched());
                approach_touch.sort_unstable();
                approach_touch.dedup();
                // With a known target, touching anything else on the way in is a collision.
                if intended.is_some() && approach_touch.iter().any(|id| Some(*id) != intended) {
                    failure.get_or_insert(Failure::CollisionOnApproach);
                    return Err(Error::Hardware("collision on approach".into()));
                }
            }
            Phase::Closed => {
                let between = both_fingers(r);
                let [f0, f1] = per_finger(r);
                notes.push(format!(
                    "closed; finger 0 touches {f0:?}, finger 1 touches {f1:?}"
                ));
                target = intended
                    .filter(|t| between.contains(t))
                    .or(between.first().copied());
                if let (Some(t), Ok(tcp)) = (target, &tcp) {
                    z_closed = r
                        .object_pose(t)
                        .map(|p| (p.translation.vector.z, tcp.translation.vector.z));
                    in_hand = r.object_pose(t).map(|p| tcp.inverse() * p);
                    if let Some(g) = grip_note(r, t, tcp) {
                        notes.push(g);
                    }
                }
                let (f, why) = match target {
                    // Closing on nothing after knocking objects on the way in is the
                    // collision's fault, not a slip.
                    None if !approach_touch.is_empty() => (
                        Failure::CollisionOnApproach,
                        format!(
                            "nothing between the fingers after touching {approach_touch:?} on \
                             the way in"
                        ),
                    ),
                    None => (Failure::Slipped, "nothing between the fingers".into()),
                    // Brushing the object that ends up grasped is fine; any other one is not.
                    Some(t) if approach_touch.iter().any(|id| *id != t) => {
                        (Failure::CollisionOnApproach, "collision on approach".into())
                    }
                    Some(_) => return Ok(()),
                };
                failure.get_or_insert(f);
                if !options.weak {
                    return Err(Error::Hardware(why));
                }
                deferred = Some(why);
            }
            // The last slice of the hold was checked as it ended.
            Phase::Held => {}
            Phase::Lifted | Phase::Holding => {
                if phase == Phase::Lifted && options.weak {
                    let [f0, f1] = per_finger(r);
                    let width = safe.gripper_width().unwrap_or(0.0);
                    let open = width > VGN_MIN_OPENING * gripper.max_opening;
                    weak = Some(open && !(f0.is_empty() && f1.is_empty()));
                    notes.push(format!(
                        "VGN's test after the lift: fingers touch {f0:?} / {f1:?}, open {:.1} mm",
                        width * 1e3
                    ));
                }
                if let Some(why) = deferred.take() {
                    return Err(Error::Hardware(why));
                }
                let r: &SimRobot = safe.inner();
                let t = target.expect("set at close");
                let (z0, tcp0) = z_closed.unwrap_or((f32::NAN, f32::NAN));
                let rise = r
                    .object_pose(t)
                    .map_or(f32::NAN, |p| p.translation.vector.z - z0);
                let on_table = r.rests_on_table(t);
                let held = held_by_both.contains(&t);
                if phase == Phase::Lifted {
                    if let (Some(h0), Ok(tcp), Some(p)) = (in_hand, &tcp, r.object_pose(t)) {
                        notes.push(turn_note(&h0, &(tcp.inverse() * p)));
                    }
                    let hand = tcp
                        .as_ref()
                        .map_or(f32::NAN, |p| p.translation.vector.z - tcp0);
                    notes.push(format!(
                        "after lift: target rose {:.0} mm (hand {:.0} mm, needed {:.0} mm), on \
                         table {on_table}, held by both fingers {held}",
                        rise * 1e3,
                        hand * 1e3,
                        need_rise * 1e3
                    ));
                }
                // NaN (a vanished target) fails too.
                let lifted = rise >= need_rise && !on_table && held;
                if !lifted {
                    if phase == Phase::Lifted {
                        failure.get_or_insert(Failure::Slipped);
                        return Err(Error::Hardware(
                            "object not lifted with the hand, held by both fingers".into(),
                        ));
                    }
                    failure.get_or_insert(Failure::DroppedInHold);
                    notes.push(format!(
                        "lost during the hold: rose {:.0} mm, on table {on_table}, held {held}",
                        rise * 1e3
                    ));
                    return Err(Error::Hardware("object lost during the hold".into()));
                }
            }
        }
        Ok(())
    };
    let model = robot.model().clone();
    let result = execute(robot, &model, grasp, gripper, cfg, approach, &mut observe);
    let (closed_width, detail) = match result {
        Ok(w) => (Some(w), notes.join("; ")),
        Err(e) => {
            if failure.is_none() {
                let before_close = matches!(reached, None | Some(Phase::PreGrasp));
                let hit = robot
                    .inner()
                    .touched()
                    .into_iter()
                    .any(|id| Some(id) != intended);
                failure = Some(match failure_of(&e) {
                    Failure::MotionError if before_close && hit => Failure::CollisionOnApproach,
                    f => f,
                });
            }
            notes.insert(0, e.to_string());
            (None, notes.join("; "))
        }
    };
    let keep = target.or(intended);
    let touched_others: Vec<u32> = robot
        .inner()
        .touched()
        .into_iter()
        .filter(|id| Some(*id) != keep)
        .collect();
    if failure.is_none() && !touched_others.is_empty() {
        failure = Some(Failure::TouchedOther);
    }
    Verdict {
        success: failure.is_none(),
        failure,
        target,
        touched_others,
        closed_width,
        detail,
        weak,
    }
}

fn fmt_moved(m: &[(u32, f32)]) -> String {
    m.iter()
        .map(|(id, d)| format!("{id} by {:.0} mm", d * 1e3))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Objects each finger really touches now (−y finger first).
fn per_finger(r: &SimRobot) -> [Vec<u32>; 2] {
    r.objects_held_by_each_finger()
}

/// Objects both fingers really touch now.
fn both_fingers(r: &SimRobot) -> Vec<u32> {
    let [a, b] = r.objects_held_by_each_finger();
    a.into_iter().filter(|id| b.contains(id)).collect()
}

/// The grip on `t` as it closed: each finger's force-carrying contact points, their force and
/// spread, the target's mass and its centre of mass in the tcp frame (x approach, y closing).
fn grip_note(r: &SimRobot, t: u32, tcp: &crate::math::Iso3) -> Option<String> {
    let (fingers, mass, com) = r.grip_contacts(t)?;
    let c = tcp.inverse() * crate::math::Pt3::from(com);
    let f = fingers.map(|f| format!("{} pts {:.1} N {:.0} mm", f.points, f.force, f.spread * 1e3));
    Some(format!(
        "grip: finger 0 {} / finger 1 {}, mass {mass:.3} kg, centre of mass in the tcp frame \
         ({:.0}, {:.0}, {:.0}) mm",
        f[0],
        f[1],
        c.x * 1e3,
        c.y * 1e3,
        c.z * 1e3
    ))
}

/// How the target moved in the hand between two of its poses in the tcp frame: the angle it
/// turned, about which tcp axis, and how far its origin slid.
fn turn_note(before: &crate::math::Iso3, after: &crate::math::Iso3) -> String {
    let d = after.rotation * before.rotation.inverse();
    let angle = d.angle();
    let axis = d
        .axis()
        .map_or(crate::math::Vec3::zeros(), |a| a.into_inner());
    let slid = (after.translation.vector - before.translation.vector).norm();
    format!(
        "in the hand: turned {:.0} deg about ({:.2}, {:.2}, {:.2}), slid {:.0} mm",
        angle.to_degrees(),
        axis.x,
        axis.y,
        axis.z,
        slid * 1e3
    )
}
