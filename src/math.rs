//! Geometry types of the crate's public API and conversions at the file and rapier boundaries.

use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Rigid transform; `T_a_b` maps coordinates in frame b to frame a.
pub type Iso3 = Isometry3<f32>;
/// A 3-vector in metres or a direction.
pub type Vec3 = Vector3<f32>;
/// A point in metres.
pub type Pt3 = Point3<f32>;

/// Row-major 4×4 homogeneous matrix of a rigid transform, as written in JSON files.
pub fn iso_to_rows(t: &Iso3) -> [[f32; 4]; 4] {
    let m = t.to_homogeneous();
    let mut out = [[0.0; 4]; 4];
    for (r, row) in out.iter_mut().enumerate() {
        for (c, v) in row.iter_mut().enumerate() {
            *v = m[(r, c)];
        }
    }
    out
}

/// Parses a row-major 4×4 matrix into a rigid transform, rejecting NaN, non-orthonormal
/// rotations, reflections and a bottom row other than `0 0 0 1`.
pub fn iso_from_rows(rows: &[[f32; 4]; 4]) -> Result<Iso3, String> {
    if rows.iter().flatten().any(|v| !v.is_finite()) {
        return Err("matrix has a NaN or infinite entry".into());
    }
    let bottom = rows[3];
    if bottom[0].abs() > 1e-5
        || bottom[1].abs() > 1e-5
        || bottom[2].abs() > 1e-5
        || (bottom[3] - 1.0).abs() > 1e-5
    {
        return Err(format!("bottom row is {bottom:?}, expected [0, 0, 0, 1]"));
    }
    let r = Matrix3::from_fn(|i, j| rows[i][j]);
    let err = (r.transpose() * r - Matrix3::identity()).abs().max();
    if err > 1e-3 {
        return Err(format!(
            "rotation part is not orthonormal (|RᵀR − I| = {err:.2e})"
        ));
    }
    let det = r.determinant();
    if det < 0.0 {
        return Err(format!("rotation part is a reflection (det = {det:.3})"));
    }
    let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let t = Translation3::new(rows[0][3], rows[1][3], rows[2][3]);
    Ok(Isometry3::from_parts(t, rot))
}

/// A rotation whose columns are the given frame axes (x, y and z = x × y), orthonormalised.
pub fn frame_from_xy(x: &Vec3, y: &Vec3) -> UnitQuaternion<f32> {
    let x = x.normalize();
    let y = (y - x * x.dot(y)).normalize();
    let z = x.cross(&y);
    UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(Matrix3::from_columns(
        &[x, y, z],
    )))
}

/// A unit vector orthogonal to `v`.
pub fn any_orthogonal(v: &Vec3) -> Vec3 {
    let a = if v.x.abs() < 0.9 {
        Vec3::x()
    } else {
        Vec3::y()
    };
    v.cross(&a).normalize()
}

/// Angle between two rotations in radians.
pub fn rotation_angle(a: &UnitQuaternion<f32>, b: &UnitQuaternion<f32>) -> f32 {
    a.angle_to(b)
}

/// The poses along a straight tcp line from `start` to `goal` (positions interpolated,
/// rotations slerped), at most `lin_step` m and `ang_step` rad apart, each with its fraction of
/// the way; `start` itself is left out and the last pose is `goal` (fraction 1).
pub fn line_poses(start: &Iso3, goal: &Iso3, lin_step: f32, ang_step: f32) -> Vec<(f32, Iso3)> {
    let dist = (goal.translation.vector - start.translation.vector).norm();
    let ang = start.rotation.angle_to(&goal.rotation);
    let steps = ((dist / lin_step).max(ang / ang_step).ceil() as usize).max(1);
    (1..=steps)
        .map(|k| {
            let s = k as f32 / steps as f32;
            let p = start.translation.vector.lerp(&goal.translation.vector, s);
            (
                s,
                Iso3::from_parts(p.into(), start.rotation.slerp(&goal.rotation, s)),
            )
        })
        .collect()
}

/// Converts to rapier's pose type (glam) at the physics boundary.
pub fn to_pose(t: &Iso3) -> rapier3d::math::Pose {
    (*t).into()
}

/// Converts from rapier's pose type (glam) at the physics boundary.
pub fn from_pose(p: &rapier3d::math::Pose) -> Iso3 {
    (*p).into()
}

/// Converts a vector to rapier's glam vector.
pub fn to_gvec(v: &Vec3) -> rapier3d::math::Vector {
    rapier3d::math::Vector::new(v.x, v.y, v.z)
}

/// Converts a rapier glam vector to ours.
pub fn from_gvec(v: rapier3d::math::Vector) -> Vec3 {
    Vec3::new(v.x, v.y, v.z)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_round_trip() {
        let t = Iso3::new(Vec3::new(0.1, -0.2, 0.3), Vec3::new(0.3, 0.5, -0.7));
        let back = iso_from_rows(&iso_to_rows(&t)).unwrap();
        assert!((back.translation.vector - t.translation.vector).norm() < 1e-6);
        assert!(back.rotation.angle_to(&t.rotation) < 1e-5);
    }

    #[test]
    fn rejects_non_rigid() {
        let mut m = iso_to_rows(&Iso3::identity());
        m[0][0] = 2.0;
        assert!(iso_from_rows(&m).unwrap_err().contains("orthonormal"));
        let mut m = iso_to_rows(&Iso3::identity());
        m[0][0] = -1.0;
        assert!(iso_from_rows(&m).unwrap_err().contains("reflection"));
        let mut m = iso_to_rows(&Iso3::identity());
        m[1][3] = f32::NAN;
        assert!(iso_from_rows(&m).unwrap_err().contains("NaN"));
    }

    #[test]
    fn frame_axes() {
        let q = frame_from_xy(&Vec3::new(0.0, 0.0, -1.0), &Vec3::new(0.0, 1.0, 0.0));
        let z = q * Vec3::z();
        assert!((z - Vec3::new(1.0, 0.0, 0.0)).norm() < 1e-6);
    }

    #[test]
    fn line_poses_end_at_the_goal_in_bounded_steps() {
        let a = Iso3::translation(0.5, 0.0, 0.3);
        let b = Iso3::from_parts(
            Vec3::new(0.5, 0.1, 0.2).into(),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3),
        );
        let line = line_poses(&a, &b, 0.005, 0.05);
        // 0.141 m in 5 mm steps (29) outnumbers 0.3 rad in 0.05 rad steps (6).
        assert_eq!(line.len(), 29);
        assert_eq!(line.last().unwrap().0, 1.0);
        assert!((line.last().unwrap().1.translation.vector - b.translation.vector).norm() < 1e-6);
        let mut prev = a;
        for (_, p) in &line {
            let d = (p.translation.vector - prev.translation.vector).norm();
            assert!(d <= 0.005 + 1e-6 && p.rotation.angle_to(&prev.rotation) <= 0.05 + 1e-6);
            prev = *p;
        }
        // A null move is one step: the goal.
        assert_eq!(line_poses(&a, &a, 0.005, 0.05).len(), 1);
    }
}
