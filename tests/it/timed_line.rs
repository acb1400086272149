//! Straight lines timed to the safety layer's joint speed limits: a line the layer refuses at
//! its nominal speed goes through in slower pieces, a line it accepts stays one piece, and a
//! line no speed keeps within the limits is refused before the arm moves.

use ssgrasp::hardware::moves::{plan_line, timed_line, MIN_LINE_SPEED};
use ssgrasp::hardware::safety::SafetyConfig;
use ssgrasp::hardware::{LineLimits, Robot};
use ssgrasp::math::Iso3;
use ssgrasp::robot::RobotModel;
use ssgrasp::sim::sim_robot::{SimRobot, SimRobotConfig};
use ssgrasp::sim::world::{PhysicsParams, World};
use ssgrasp::Error;

fn arm(velocity_scale: f32) -> ssgrasp::hardware::safety::Safe<SimRobot> {
    let mut w = World::new(PhysicsParams::default());
    w.add_table(0.0, [0.5, 0.0], [0.6, 0.8], 0.05, 0.5);
    let sim = SimRobot::new(w, RobotModel::default_arm(), SimRobotConfig::default()).unwrap();
    let safety = SafetyConfig {
        velocity_scale,
        ..SafetyConfig::default()
    };
    ssgrasp::sim::cell::behind_safety(sim, &safety).unwrap()
}

#[test]
fn a_line_too_fast_for_the_joints_goes_slower_in_pieces() {
    let model = RobotModel::default_arm();
    // 15 cm down and 10 cm sideways at 0.2 m/s, with the joints held to 5 % of their URDF speed.
    let mut robot = arm(0.05);
    let start = robot.tcp_pose().unwrap();
    let goal = Iso3::translation(0.0, 0.1, -0.15) * start;
    let e = robot.move_linear(&goal, 0.2, 15.0).unwrap_err();
    assert!(matches!(e, Error::Limit { .. }), "{e}");
    let refused = robot.stats().refused;
    let q0 = robot.joint_state().unwrap().positions;
    let limits = robot.line_limits().unwrap();
    let pieces = plan_line(&model, &q0, &goal, 0.2, Some(&limits), None, 15.0).unwrap();
    assert!(
        pieces
            .iter()
            .all(|p| p.speed < 0.2 && p.speed >= MIN_LINE_SPEED),
        "{pieces:?}"
    );
    assert_eq!(pieces.last().unwrap().end, goal);
    timed_line(&mut robot, &model, &goal, 0.2, 15.0, None).unwrap();
    assert_eq!(robot.stats().refused, refused, "{:?}", robot.stats());
    let end = robot.tcp_pose().unwrap();
    let dp = (end.translation.vector - goal.translation.vector).norm();
    assert!(dp < 3e-3, "the line ended {dp} m from its target");
    // Without stated limits, or with room to spare, the line is one piece at its speed.
    let q = robot.joint_state().unwrap().positions;
    let back = Iso3::translation(0.0, -0.05, 0.05) * end;
    let with = |v: f32| LineLimits {
        joint_speeds: [v; 7].into(),
        tcp_angular_speed: 1.0,
    };
    for limits in [None, Some(&with(10.0))] {
        let p = plan_line(&model, &q, &back, 0.1, limits, None, 15.0).unwrap();
        assert_eq!(p.len(), 1, "{p:?}");
        assert_eq!((p[0].end, p[0].speed), (back, 0.1));
    }
    // Limits no tcp speed above the slowest meets: refused before anything moves.
    let e = plan_line(&model, &q, &back, 0.1, Some(&with(1e-4)), None, 15.0).unwrap_err();
    assert!(
        matches!(&e, Error::Unreachable(m) if m.contains("cannot keep") && m.contains("joint")),
        "{e}"
    );
}
