//! The safety layer's checks as pure functions: each takes the [`SafetyLimits`] (and the robot
//! model where it needs kinematics) with a command's values and returns `Ok` or the refusal:
//! [`Error::Limit`] naming the joint or axis and the limit, [`Error::Unreachable`] where no joint
//! solution exists, or [`Error::Hardware`] for a bad reading. [`super::safety::Safe`] runs them
//! before and after each call to the adapter it wraps (see its module docs for what is checked).

use super::limits::{SafetyLimits, WorkspaceBox};
use super::JointState;
use crate::error::{Error, Result};
use crate::math::{line_poses, Iso3, Vec3};
use crate::robot::{ArmQ, IkOptions, RobotModel};

/// Depth of the halving in the workspace path check (pieces down to 1/4096 of the path).
const PATH_DEPTH: u32 = 12;
/// Initial pieces of a joint path are cut so their tcp displacement bound is at most this (m).
const PATH_PIECE_M: f32 = 0.02;
/// Waypoint spacing of the linear-move check: 5 mm of translation or 0.05 rad of rotation.
pub(crate) const LINE_STEP_M: f32 = 0.005;
pub(crate) const LINE_STEP_RAD: f32 = 0.05;

fn limit(joint: impl Into<String>, msg: impl Into<String>) -> Error {
    Error::Limit {
        joint: joint.into(),
        msg: msg.into(),
    }
}

/// Refuses a motion command while the layer is stopped (`stopped` holds why).
pub fn check_running(stopped: Option<&str>) -> Result<()> {
    match stopped {
        Some(why) => Err(limit(
            "watchdog",
            format!("the safety layer is stopped ({why}); check the arm, then call reset()"),
        )),
        None => Ok(()),
    }
}

/// Refuses a pose with a non-finite or non-unit component; `what` names it (e.g. `tcp`).
pub fn check_pose(t: &Iso3, what: &str) -> Result<()> {
    let p = &t.translation.vector;
    let q = &t.rotation.coords;
    if let Some(i) = p.iter().position(|v| !v.is_finite()) {
        return Err(limit(
            format!("{what}.{}", ["x", "y", "z"][i]),
            format!("target {what} position has {}", p[i]),
        ));
    }
    if q.iter().any(|v| !v.is_finite()) || (q.norm() - 1.0).abs() > 1e-3 {
        return Err(limit(
            format!("{what}.rotation"),
            format!(
                "target {what} rotation {:?} is not a unit quaternion",
                q.as_slice()
            ),
        ));
    }
    Ok(())
}

/// Refuses a move timeout (named `what`) that is not positive or exceeds `max_timeout_s`.
pub fn check_timeout(l: &SafetyLimits, timeout: f64, what: &str) -> Result<()> {
    let max = l.max_timeout_s;
    if !(timeout.is_finite() && timeout > 0.0 && timeout <= max) {
        return Err(limit(
            what,
            format!("{what} {timeout} s must be a positive number of at most {max} s"),
        ));
    }
    Ok(())
}

/// Refuses a joint target without exactly one value per arm joint of `l`.
pub fn check_joint_count(l: &SafetyLimits, target: &[f32]) -> Result<()> {
    let n = l.joint_names.len();
    if target.len() != n {
        return Err(limit(
            "joint target",
            format!("{} values for {n} arm joints", target.len()),
        ));
    }
    Ok(())
}

/// Refuses a target `v` for arm joint `i` that is not a number or lies outside its position
/// limits.
pub fn check_joint_target(l: &SafetyLimits, i: usize, v: f32) -> Result<()> {
    let name = &l.joint_names[i];
    if !v.is_finite() {
        return Err(limit(name, format!("target {v} is not a number")));
    }
    if v < l.lower[i] || v > l.upper[i] {
        return Err(limit(
            name,
            format!(
                "target {v:.4} rad outside the position limits [{:.4}, {:.4}] rad",
                l.lower[i], l.upper[i]
            ),
        ));
    }
    Ok(())
}

/// Refuses a target `to` for arm joint `i` farther than `max_joint_step` from its measured
/// position `from`.
pub fn check_joint_step(l: &SafetyLimits, i: usize, from: f32, to: f32) -> Result<()> {
    let step = (to - from).abs();
    if step > l.max_joint_step {
        return Err(limit(
            &l.joint_names[i],
            format!(
                "step {step:.4} rad from the measured {from:.4} rad exceeds the maximum step {:.4} rad between commands",
                l.max_joint_step
            ),
        ));
    }
    Ok(())
}

/// Checks a joint target against the measured joints `from`: one value per arm joint, then
/// joint by joint its position limits and its step (the first joint at fault is named).
pub fn check_joint_targets(l: &SafetyLimits, from: &[f32], target: &[f32]) -> Result<()> {
    check_joint_count(l, target)?;
    for i in 0..target.len() {
        check_joint_target(l, i, target[i])?;
        check_joint_step(l, i, from[i], target[i])?;
    }
    Ok(())
}

/// Refuses a rest-to-rest joint move from `from` to `target` that cannot arrive within
/// `timeout` without breaking a velocity or acceleration limit.
pub fn check_move_duration(
    l: &SafetyLimits,
    from: &[f32],
    target: &[f32],
    timeout: f64,
) -> Result<()> {
    let (need, i) = l.min_duration(from, target);
    if (need as f64) > timeout {
        return Err(limit(
            &l.joint_names[i],
            format!(
                "moving {:.4} rad within the {timeout:.3} s timeout breaks the velocity limit {:.4} rad/s or the acceleration limit {:.4} rad/s² (needs at least {need:.3} s)",
                (target[i] - from[i]).abs(),
                l.velocity[i],
                l.acceleration[i]
            ),
        ));
    }
    Ok(())
}

/// Proves the tcp stays in the workspace box `ws` along the joint-space straight path from
/// `from` to `to`; `lever` holds the bounds of [`super::limits::tcp_lever_bounds`].
pub fn check_joint_path(
    model: &RobotModel,
    lever: &ArmQ,
    ws: &WorkspaceBox,
    from: &[f32],
    to: &[f32],
) -> Result<()> {
    let n = lever.len();
    let q_at = |s: f32| -> ArmQ { ArmQ::from_fn(n, |i| from[i] + (to[i] - from[i]) * s) };
    let bound = |s0: f32, s1: f32| -> f32 {
        (0..n)
            .map(|i| lever[i] * ((to[i] - from[i]) * (s1 - s0)).abs())
            .sum()
    };
    let tcp = |s: f32| -> Result<Vec3> {
        let p = model.tcp_pose(&q_at(s))?.translation.vector;
        ws.check(
            &p,
            "tcp",
            &format!(" at {:.0} % of the joint path", s * 100.0),
        )?;
        Ok(p)
    };
    let pieces = (bound(0.0, 1.0) / PATH_PIECE_M).ceil().clamp(1.0, 4096.0) as usize;
    let mut stack: Vec<(f32, f32, Vec3, Vec3, u32)> = Vec::new();
    let mut prev = (0.0, tcp(0.0)?);
    for k in 1..=pieces {
        let s = k as f32 / pieces as f32;
        let p = tcp(s)?;
        stack.push((prev.0, s, prev.1, p, 0));
        prev = (s, p);
    }
    while let Some((s0, s1, p0, p1, depth)) = stack.pop() {
        let (d0, ..) = ws.inside_distance(&p0);
        let (d1, ..) = ws.inside_distance(&p1);
        if d0 + d1 >= bound(s0, s1) {
            continue;
        }
        let sm = 0.5 * (s0 + s1);
        let pm = tcp(sm)?;
        if depth >= PATH_DEPTH {
            let (d, a, upper) = ws.inside_distance(&pm);
            let (axis, side) = (
                ["x", "y", "z"][a],
                if upper { "maximum" } else { "minimum" },
            );
            return Err(limit(
                format!("tcp.{axis}"),
                format!(
                    "the tcp passes within {d:.4} m of the workspace {side} {:.4} m at {:.0} % of the joint path and cannot be proven to stay inside",
                    if upper { ws.max[a] } else { ws.min[a] },
                    sm * 100.0
                ),
            ));
        }
        stack.push((s0, sm, p0, pm, depth + 1));
        stack.push((sm, s1, pm, p1, depth + 1));
    }
    Ok(())
}

/// Checks a joint move from the measured `from` to `target` within `timeout`: the target's
/// positions and steps, the timeout, the velocity and acceleration limits, and the workspace
/// along the path (`lever` as for [`check_joint_path`]).
pub fn check_joint_move(
    l: &SafetyLimits,
    model: &RobotModel,
    lever: &ArmQ,
    from: &[f32],
    target: &[f32],
    timeout: f64,
) -> Result<()> {
    check_joint_targets(l, from, target)?;
    check_timeout(l, timeout, "timeout")?;
    check_move_duration(l, from, target, timeout)?;
    check_joint_path(model, lever, &l.workspace, from, target)
}

/// Refuses a tcp pose `t_world_tcp` outside the workspace box; `context` ends the message.
pub fn check_tcp_in_workspace(ws: &WorkspaceBox, t_world_tcp: &Iso3, context: &str) -> Result<()> {
    ws.check(&t_world_tcp.translation.vector, "tcp", context)
}

/// Refuses a linear move's tcp `speed` that is not positive or exceeds `max_tcp_speed`.
pub fn check_linear_speed(l: &SafetyLimits, speed: f32) -> Result<()> {
    if !(speed.is_finite() && speed > 0.0 && speed <= l.max_tcp_speed) {
        return Err(limit(
            "tcp speed",
            format!(
                "speed {speed} m/s must be a positive number of at most {} m/s",
                l.max_tcp_speed
            ),
        ));
    }
    Ok(())
}

/// Checks the joints `next` of a linear move's waypoint at fraction `s` of the line, reached
/// from the previous waypoint `prev` in `dt` seconds at tcp `speed`: position limits, velocity
/// limits, and the step from the measured joints `from`.
pub fn check_line_waypoint(
    l: &SafetyLimits,
    from: &[f32],
    prev: &ArmQ,
    next: &ArmQ,
    s: f32,
    dt: f32,
    speed: f32,
) -> Result<()> {
    for i in 0..next.len() {
        let name = &l.joint_names[i];
        if next[i] < l.lower[i] || next[i] > l.upper[i] {
            return Err(limit(
                name,
                format!(
                    "{:.4} rad at {:.0} % of the line is outside the position limits [{:.4}, {:.4}] rad",
                    next[i], s * 100.0, l.lower[i], l.upper[i]
                ),
            ));
        }
        let v = (next[i] - prev[i]).abs() / dt;
        if v > l.velocity[i] {
            return Err(limit(
                name,
                format!(
                    "{v:.4} rad/s near {:.0} % of the line at {speed} m/s exceeds the velocity limit {:.4} rad/s",
                    s * 100.0, l.velocity[i]
                ),
            ));
        }
        let step = (next[i] - from[i]).abs();
        if step > l.max_joint_step {
            return Err(limit(
                name,
                format!(
                    "the line moves it {step:.4} rad from the measured {:.4} rad, more than the maximum step {:.4} rad",
                    from[i], l.max_joint_step
                ),
            ));
        }
    }
    Ok(())
}

/// Plans and checks a linear tcp move from the measured joints `from` to `target` at `speed`
/// (IK with `ik`, without restarts, every 5 mm / 0.05 rad); returns the joint waypoints.
pub fn check_linear_move(
    l: &SafetyLimits,
    model: &RobotModel,
    ik: &IkOptions,
    from: &[f32],
    target: &Iso3,
    speed: f32,
    timeout: f64,
) -> Result<Vec<ArmQ>> {
    check_pose(target, "tcp")?;
    check_linear_speed(l, speed)?;
    check_timeout(l, timeout, "timeout")?;
    let ws = &l.workspace;
    check_tcp_in_workspace(ws, target, " at the end of the line")?;
    let start = model.tcp_pose(from)?;
    check_tcp_in_workspace(ws, &start, " at the start of the line")?;
    let dist = (target.translation.vector - start.translation.vector).norm();
    let ang = start.rotation.angle_to(&target.rotation);
    let line = line_poses(&start, target, LINE_STEP_M, LINE_STEP_RAD);
    let steps = line.len();
    let dt = (dist / steps as f32 / speed).max(ang / steps as f32 / l.max_tcp_angular_speed);
    let local = IkOptions {
        restarts: 0,
        ..ik.clone()
    };
    let mut q = ArmQ::from_slice(from)
        .filter(|q| q.len() == model.dof())
        .ok_or_else(|| {
            Error::Hardware(format!(
                "{} measured joints for {} arm joints",
                from.len(),
                model.dof()
            ))
        })?;
    let mut path = Vec::with_capacity(steps);
    for (s, pose) in line {
        let next = model.ik(&pose, &q, &local).map_err(|e| {
            Error::Unreachable(format!(
                "straight line blocked at {:.0} % of the way: {e}",
                s * 100.0
            ))
        })?;
        check_line_waypoint(l, from, &q, &next, s, dt, speed)?;
        q = next;
        path.push(q);
    }
    Ok(path)
}

/// Turns a tcp pose target into joint positions (IK with `ik` seeded with the measured `from`)
/// and checks the joint move to them (`lever` as for [`check_joint_path`]).
pub fn plan_pose(
    l: &SafetyLimits,
    model: &RobotModel,
    lever: &ArmQ,
    ik: &IkOptions,
    from: &[f32],
    t_world_tcp: &Iso3,
    timeout: f64,
) -> Result<ArmQ> {
    check_pose(t_world_tcp, "tcp")?;
    check_timeout(l, timeout, "timeout")?;
    check_tcp_in_workspace(&l.workspace, t_world_tcp, " at the target pose")?;
    let q = model.ik(t_world_tcp, from, ik)?;
    check_joint_move(l, model, lever, from, &q, timeout)?;
    Ok(q)
}

/// Refuses a gripper opening `width` outside `[0, max_opening]`.
pub fn check_opening(l: &SafetyLimits, width: f32) -> Result<()> {
    let max = l.max_opening;
    if !(width.is_finite() && (0.0..=max).contains(&width)) {
        return Err(limit(
            "gripper opening",
            format!("opening {width} m outside [0, {max}] m"),
        ));
    }
    Ok(())
}

/// Refuses a grip `force` outside `[min_grip_force, max_grip_force]`.
pub fn check_grip_force(l: &SafetyLimits, force: f32) -> Result<()> {
    let (lo, hi) = (l.min_grip_force, l.max_grip_force);
    if !(force.is_finite() && force >= lo && force <= hi) {
        return Err(limit(
            "grip force",
            format!("grip force {force} N outside [{lo}, {hi}] N"),
        ));
    }
    Ok(())
}

/// Refuses a wait of `seconds` outside `[0, max_timeout_s]`.
pub fn check_wait(l: &SafetyLimits, seconds: f64) -> Result<()> {
    let max = l.max_timeout_s;
    if !(seconds.is_finite() && (0.0..=max).contains(&seconds)) {
        return Err(limit(
            "wait",
            format!("wait {seconds} s must lie in [0, {max}] s"),
        ));
    }
    Ok(())
}

/// Refuses a joint state reading of the wrong size, with a non-finite position, or naming
/// joints other than the arm's (no names is accepted).
pub fn check_joint_state(l: &SafetyLimits, s: &JointState) -> Result<()> {
    let n = l.joint_names.len();
    if s.positions.len() != n {
        return Err(Error::Hardware(format!(
            "joint state has {} positions for {n} arm joints",
            s.positions.len()
        )));
    }
    if let Some(i) = s.positions.iter().position(|v| !v.is_finite()) {
        return Err(Error::Hardware(format!(
            "joint state of {} is {}",
            l.joint_names[i], s.positions[i]
        )));
    }
    if !s.names.is_empty() && s.names != l.joint_names {
        return Err(Error::Hardware(format!(
            "joint state names {:?} differ from the model's {:?}",
            s.names, l.joint_names
        )));
    }
    Ok(())
}

/// Refuses a gripper width reading that is not a number.
pub fn check_width_reading(w: f32) -> Result<()> {
    if !w.is_finite() {
        return Err(Error::Hardware(format!("gripper reported width {w}")));
    }
    Ok(())
}

/// Refuses a captured frame whose camera pose `t_world_cam` has a non-finite component.
pub fn check_camera_pose_reading(t_world_cam: &Iso3) -> Result<()> {
    let t = t_world_cam;
    if t.translation
        .vector
        .iter()
        .chain(t.rotation.coords.iter())
        .any(|v| !v.is_finite())
    {
        return Err(Error::Hardware(
            "captured frame has a NaN camera pose".into(),
        ));
    }
    Ok(())
}

/// Refuses a tcp pose reading with a non-finite or non-unit component.
pub fn check_tcp_reading(t_world_tcp: &Iso3) -> Result<()> {
    check_pose(t_world_tcp, "tcp").map_err(|e| Error::Hardware(format!("inner tcp pose: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hardware::limits::tcp_lever_bounds;

    /// Hand-made limits: every joint in [-1, 1] rad, 1 rad/s, 2 rad/s², steps of 0.5 rad.
    fn limits() -> SafetyLimits {
        SafetyLimits {
            joint_names: (1..=7).map(|i| format!("joint{i}")).collect(),
            lower: [-1.0; 7].into(),
            upper: [1.0; 7].into(),
            velocity: [1.0; 7].into(),
            acceleration: [2.0; 7].into(),
            max_joint_step: 0.5,
            workspace: WorkspaceBox {
                min: [-1.0, -1.0, 0.0],
                max: [1.0, 1.0, 1.0],
            },
            max_tcp_speed: 0.25,
            max_tcp_angular_speed: 1.0,
            min_grip_force: 1.0,
            max_grip_force: 40.0,
            max_opening: 0.08,
            max_timeout_s: 60.0,
            watchdog_margin_s: 2.0,
            gripper_watchdog_s: 5.0,
            watchdog_s: 2.0,
        }
    }

    /// The joint or axis a limit refusal names.
    fn joint_of(r: Result<()>) -> String {
        match r {
            Err(Error::Limit { joint, .. }) => joint,
            other => panic!("expected a limit refusal, got {other:?}"),
        }
    }

    #[test]
    fn joint_targets_name_the_first_joint_at_fault() {
        let l = limits();
        let zero = ArmQ::zeros(7);
        assert!(check_joint_targets(&l, &zero, &zero).is_ok());
        assert_eq!(
            joint_of(check_joint_targets(&l, &zero, &[0.0; 3])),
            "joint target"
        );
        let mut t = zero;
        t[3] = 1.5;
        assert_eq!(joint_of(check_joint_targets(&l, &zero, &t)), "joint4");
        t[2] = f32::NAN;
        assert_eq!(joint_of(check_joint_targets(&l, &zero, &t)), "joint3");
        // Joint 1's step is checked before joint 3's position.
        t[0] = 0.6;
        assert_eq!(joint_of(check_joint_targets(&l, &zero, &t)), "joint1");
        assert!(check_joint_target(&l, 0, 0.6).is_ok());
        assert_eq!(joint_of(check_joint_step(&l, 0, 0.0, 0.6)), "joint1");
        assert!(check_joint_step(&l, 0, 0.5, 0.6).is_ok());
    }

    #[test]
    fn move_duration_follows_the_velocity_and_acceleration_limits() {
        let l = limits();
        let zero = ArmQ::zeros(7);
        let mut t = zero;
        // 0.4 rad never reaches 1 rad/s at 2 rad/s²: 2·√(0.4 / 2) ≈ 0.894 s.
        t[1] = 0.4;
        assert_eq!(joint_of(check_move_duration(&l, &zero, &t, 0.85)), "joint2");
        assert!(check_move_duration(&l, &zero, &t, 0.9).is_ok());
        assert!(check_move_duration(&l, &zero, &zero, 1e-3).is_ok());
    }

    #[test]
    fn scalar_limits() {
        let l = limits();
        assert!(check_timeout(&l, 1.0, "timeout").is_ok());
        for bad in [0.0, -1.0, 61.0, f64::NAN, f64::INFINITY] {
            assert_eq!(joint_of(check_timeout(&l, bad, "timeout")), "timeout");
        }
        assert!(check_linear_speed(&l, 0.1).is_ok());
        for bad in [0.0, 0.3, f32::NAN] {
            assert_eq!(joint_of(check_linear_speed(&l, bad)), "tcp speed");
        }
        assert!(check_opening(&l, 0.0).is_ok());
        assert!(check_opening(&l, 0.08).is_ok());
        for bad in [-0.01, 0.09, f32::NAN] {
            assert_eq!(joint_of(check_opening(&l, bad)), "gripper opening");
        }
        assert!(check_grip_force(&l, 10.0).is_ok());
        for bad in [0.5, 41.0, f32::NAN] {
            assert_eq!(joint_of(check_grip_force(&l, bad)), "grip force");
        }
        assert!(check_wait(&l, 0.0).is_ok());
        for bad in [-1.0, 61.0, f64::NAN] {
            assert_eq!(joint_of(check_wait(&l, bad)), "wait");
        }
        assert!(check_running(None).is_ok());
        assert_eq!(joint_of(check_running(Some("overrun"))), "watchdog");
    }

    #[test]
    fn poses_and_the_workspace_box() {
        let l = limits();
        assert!(check_pose(&Iso3::identity(), "tcp").is_ok());
        let nan = Iso3::translation(f32::NAN, 0.0, 0.0);
        assert_eq!(joint_of(check_pose(&nan, "tcp")), "tcp.x");
        let inside = Iso3::translation(0.5, 0.0, 0.5);
        assert!(check_tcp_in_workspace(&l.workspace, &inside, "").is_ok());
        let below = Iso3::translation(0.5, 0.0, -0.1);
        assert_eq!(
            joint_of(check_tcp_in_workspace(&l.workspace, &below, "")),
            "tcp.z"
        );
        assert!(matches!(check_tcp_reading(&nan), Err(Error::Hardware(_))));
        assert!(matches!(
            check_camera_pose_reading(&nan),
            Err(Error::Hardware(_))
        ));
        assert!(check_camera_pose_reading(&inside).is_ok());
    }

    #[test]
    fn readings() {
        let l = limits();
        let mut s = JointState {
            names: vec![],
            positions: vec![0.0; 7],
            timestamp: 0.0,
        };
        assert!(check_joint_state(&l, &s).is_ok());
        s.names = l.joint_names.clone();
        assert!(check_joint_state(&l, &s).is_ok());
        s.names[0] = "other".into();
        assert!(matches!(check_joint_state(&l, &s), Err(Error::Hardware(_))));
        s.names.clear();
        s.positions[2] = f32::NAN;
        assert!(matches!(check_joint_state(&l, &s), Err(Error::Hardware(_))));
        s.positions = vec![0.0; 6];
        assert!(matches!(check_joint_state(&l, &s), Err(Error::Hardware(_))));
        assert!(check_width_reading(0.05).is_ok());
        assert!(matches!(
            check_width_reading(f32::NAN),
            Err(Error::Hardware(_))
        ));
    }

    #[test]
    fn joint_path_that_leaves_the_box_is_refused() {
        // As in tests/it/safety.rs: swinging joint 1 from −0.75 to 0.75 rad sweeps the tcp through
        // x ≈ 0.5 m while both ends lie at x ≈ 0.37 m, inside a box that ends at x = 0.45 m.
        let model = RobotModel::default_arm();
        let mut l = SafetyLimits::from_model(&model).unwrap();
        l.workspace.max = [0.45, 1.0, 1.0];
        let lever = tcp_lever_bounds(&model);
        let mut a = model.home();
        a[0] = -0.75;
        let mut b = a;
        b[0] = 0.75;
        assert_eq!(
            joint_of(check_joint_path(&model, &lever, &l.workspace, &a, &b)),
            "tcp.x"
        );
        let mut c = a;
        c[0] = -0.5;
        assert!(check_joint_move(&l, &model, &lever, &a, &c, 10.0).is_ok());
        // A move that stays at home passes the default limits.
        let home = model.home();
        let l = SafetyLimits::from_model(&model).unwrap();
        assert!(check_joint_move(&l, &model, &lever, &home, &home, 1.0).is_ok());
    }
}
