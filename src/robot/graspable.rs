//! Whether a library object can be grasped at all by the gripper: a part narrower than the
//! opening, a weight the grip holds (2 μ F ≥ margin · m g) and one the arm can hold up (its
//! joints' URDF efforts, beyond the arm's own weight, at the home pose).

use super::gripper::GripperGeometry;
use super::model::{JointKind, RobotModel};
use crate::error::Result;
use crate::object::{LibraryObject, ObjectLibrary};

/// Standard gravity (m/s²).
const G: f32 = 9.81;
/// Factor the friction force of the grip must exceed the weight by.
pub const GRIP_MARGIN: f32 = 1.5;
/// Largest friction coefficient of a finger contact (the fingers' own μ, combined by min).
pub const FINGER_FRICTION: f32 = 1.0;

/// The heaviest load (kg) at the tcp that every arm joint holds at `q` against gravity within
/// its URDF effort, after the torque the arm's own links need (static, no acceleration).
pub fn arm_payload(model: &RobotModel, q: &[f32]) -> Result<f32> {
    let poses = model.link_poses(q)?;
    let links = model.links();
    let tcp = model.tcp_pose(q)?.translation.vector;
    let down = crate::math::Vec3::new(0.0, 0.0, -G);
    // Whether link `l` hangs below (is moved by) the joint whose child is link `c`.
    let below = |mut l: usize, c: usize| loop {
        if l == c {
            return true;
        }
        let Some(j) = links[l].parent_joint else {
            return false;
        };
        let parent = &model.joints()[j].parent;
        l = links
            .iter()
            .position(|k| &k.name == parent)
            .expect("parent link");
    };
    let mut payload = f32::INFINITY;
    for j in model.arm_joints() {
        if j.kind != JointKind::Revolute {
            continue;
        }
        let c = links
            .iter()
            .position(|l| l.name == j.child)
            .expect("child link");
        let p = poses[c].translation.vector;
        let axis = poses[c].rotation * j.axis;
        let mut own = 0.0;
        for (l, link) in links.iter().enumerate() {
            if let (Some(i), true) = (link.inertial, below(l, c)) {
                let com = (poses[l] * i.com).translation.vector;
                own += (com - p).cross(&(down * i.mass)).dot(&axis);
            }
        }
        let per_kg = (tcp - p).cross(&down).dot(&axis).abs();
        let spare = j.limits.effort - own.abs();
        if per_kg > 1e-6 {
            payload = payload.min(spare.max(0.0) / per_kg);
        }
    }
    Ok(payload)
}

/// Why `obj` cannot be grasped with `gripper` closing with `grip_force` newtons by an arm that
/// holds up `payload` kg (see [`arm_payload`]), or `None`.
pub fn ungraspable_reason(
    obj: &LibraryObject,
    gripper: &GripperGeometry,
    grip_force: f32,
    payload: f32,
) -> Option<String> {
    let mut why = Vec::new();
    let part = obj.shape.narrowest_part_width();
    if part >= gripper.max_opening {
        why.push(format!(
            "its narrowest part is {:.1} mm wide, the gripper opens {:.1} mm",
            part * 1e3,
            gripper.max_opening * 1e3
        ));
    }
    let mu = obj.friction().min(FINGER_FRICTION);
    let hold = 2.0 * mu * grip_force;
    let weight = obj.mass * G;
    if hold < GRIP_MARGIN * weight {
        why.push(format!(
            "it weighs {:.2} kg ({weight:.1} N): a {grip_force:.0} N grip at μ {mu:.2} holds \
             {hold:.1} N, below {GRIP_MARGIN} × its weight",
            obj.mass
        ));
    }
    if GRIP_MARGIN * obj.mass > payload {
        why.push(format!(
            "it weighs {:.2} kg: the arm holds up {payload:.2} kg at its home pose by its \
             joints' URDF efforts, below {GRIP_MARGIN} × that",
            obj.mass
        ));
    }
    (!why.is_empty()).then(|| why.join("; "))
}

/// One warning line per ungraspable object of `lib`, in library order (`payload`: see
/// [`arm_payload`]).
pub fn graspability_warnings(
    lib: &ObjectLibrary,
    gripper: &GripperGeometry,
    grip_force: f32,
    payload: f32,
) -> Vec<String> {
    lib.objects()
        .iter()
        .filter_map(|o| {
            ungraspable_reason(o, gripper, grip_force, payload)
                .map(|why| format!("object '{}' cannot be grasped: {why}", o.name()))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lib(entries: &str) -> ObjectLibrary {
        ObjectLibrary::from_toml_str(entries, "mem.toml").unwrap()
    }

    #[test]
    fn wide_and_heavy_objects_are_reported_with_their_reason() {
        let l = lib(r#"
            [[object]]
            name = "ok"
            split = "data"
            mass = 0.1
            shape = { type = "cuboid", size = [0.04, 0.05, 0.1] }
            [[object]]
            name = "wide"
            split = "data"
            mass = 0.1
            shape = { type = "ball", radius = 0.05 }
            [[object]]
            name = "heavy"
            split = "data"
            mass = 3.0
            friction = 1.0
            shape = { type = "cuboid", size = [0.04, 0.05, 0.1] }
        "#);
        let g = GripperGeometry::default();
        let w = graspability_warnings(&l, &g, 20.0, f32::INFINITY);
        assert_eq!(w.len(), 2, "{w:?}");
        assert!(
            w[0].contains("'wide'") && w[0].contains("100.0 mm"),
            "{}",
            w[0]
        );
        assert!(
            w[1].contains("'heavy'") && w[1].contains("3.00 kg"),
            "{}",
            w[1]
        );
        // 2 · 1.0 · 20 N = 40 N ≥ 1.5 · 2.0 kg · g = 29.4 N: a 2 kg box is held.
        let ok = lib(r#"
            [[object]]
            name = "two_kg"
            split = "data"
            mass = 2.0
            friction = 1.0
            shape = { type = "cuboid", size = [0.04, 0.05, 0.1] }
        "#);
        assert!(graspability_warnings(&ok, &g, 20.0, f32::INFINITY).is_empty());
        assert_eq!(graspability_warnings(&ok, &g, 9.0, f32::INFINITY).len(), 1);
        // An arm that holds up 2.5 kg lifts the 2 kg box only without the 1.5 margin.
        let w = graspability_warnings(&ok, &g, 20.0, 2.5);
        assert!(w.len() == 1 && w[0].contains("holds up 2.50 kg"), "{w:?}");
    }

    #[test]
    fn the_arm_payload_follows_its_weakest_joint() {
        let m = RobotModel::default_arm();
        let home = m.home();
        let p = arm_payload(&m, &home).unwrap();
        // The wrist joints (40 N·m) bound it; the arm lifts a few kg, not tonnes.
        assert!(p.is_finite() && p > 1.0 && p < 200.0, "payload {p} kg");
        // Held out straight, the shoulder carries the whole arm: less payload than at home.
        let mut out = home;
        out[1] = std::f32::consts::FRAC_PI_2;
        out[3] = 0.0;
        let q = arm_payload(&m, &out).unwrap();
        assert!(q < p, "outstretched {q} kg vs home {p} kg");
    }
}
