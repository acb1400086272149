//! Whether a library object can be grasped at all by the gripper: a part narrower than the
//! opening and a weight the grip holds (2 μ F ≥ margin · m g).

use super::gripper::GripperGeometry;
use crate::object::{LibraryObject, ObjectLibrary};

/// Standard gravity (m/s²).
const G: f32 = 9.81;
/// Factor the friction force of the grip must exceed the weight by.
pub const GRIP_MARGIN: f32 = 1.5;
/// Largest friction coefficient of a finger contact (the fingers' own μ, combined by min).
pub const FINGER_FRICTION: f32 = 1.0;

/// Why `obj` cannot be grasped with `gripper` closing with `grip_force` newtons, or `None`.
pub fn ungraspable_reason(
    obj: &LibraryObject,
    gripper: &GripperGeometry,
    grip_force: f32,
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
    (!why.is_empty()).then(|| why.join("; "))
}

/// One warning line per ungraspable object of `lib`, in library order.
pub fn graspability_warnings(
    lib: &ObjectLibrary,
    gripper: &GripperGeometry,
    grip_force: f32,
) -> Vec<String> {
    lib.objects()
        .iter()
        .filter_map(|o| {
            ungraspable_reason(o, gripper, grip_force)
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
        let w = graspability_warnings(&l, &g, 20.0);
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
        assert!(graspability_warnings(&ok, &g, 20.0).is_empty());
        assert_eq!(graspability_warnings(&ok, &g, 9.0).len(), 1);
    }
}
