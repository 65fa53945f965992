use nalgebra::{Matrix3, Vector3};

/// Rodrigues vector (axis × angle, radians) → rotation matrix, as `cv::Rodrigues`.
pub fn rodrigues_to_matrix(r: Vector3<f64>) -> Matrix3<f64> {
    let theta = r.norm();
    if theta < 1e-12 {
        // first order: I + [r]x
        return Matrix3::identity() + skew(r);
    }
    let k = r / theta;
    let kx = skew(k);
    Matrix3::identity() + kx * theta.sin() + kx * kx * (1.0 - theta.cos())
}

/// The rotation of a Rodrigues vector read from a file, or why it is not one: the angle (the
/// vector's norm) must be finite and at most 4π — beyond that `sin`/`cos` of the angle lose all
/// precision, and a norm that overflows turns the matrix into NaN (found by fuzzing).
pub fn rodrigues_checked(r: Vector3<f64>) -> Result<Matrix3<f64>, String> {
    // the norm scaled by the largest component cannot overflow
    let largest = r.amax();
    let angle = if largest > 0.0 { largest * (r / largest).norm() } else { 0.0 };
    if !(angle.is_finite() && angle <= 4.0 * std::f64::consts::PI) {
        return Err(format!(
            "rotation [{}, {}, {}] is not a Rodrigues vector (its norm, the angle in radians, must be at most 4π)",
            r.x, r.y, r.z
        ));
    }
    Ok(rodrigues_to_matrix(r))
}

/// A camera's pose looking from `centre` at `target` (world z up: image x to the right, image y
/// down), rolled by `roll` radians about its viewing axis.
pub fn look_at(centre: Vector3<f64>, target: Vector3<f64>, roll: f64) -> crate::scene::Pose {
    let fwd = (target - centre).normalize();
    let right = fwd.cross(&Vector3::z()).normalize();
    let down = fwd.cross(&right);
    let r0 = Matrix3::from_rows(&[right.transpose(), down.transpose(), fwd.transpose()]);
    let r = rodrigues_to_matrix(Vector3::new(0.0, 0.0, roll)) * r0;
    crate::scene::Pose { r, t: -(r * centre) }
}

/// Rotation matrix → Rodrigues vector, robust near 0 and π.
pub fn matrix_to_rodrigues(m: &Matrix3<f64>) -> Vector3<f64> {
    // `from_matrix` iterates until it converges, which a non-finite or far-from-orthonormal input
    // never does (a fuzzed calibration hung here): bound the iterations
    if m.iter().any(|v| !v.is_finite()) {
        return Vector3::from_element(f64::NAN);
    }
    let rot = nalgebra::Rotation3::from_matrix_eps(m, 1e-15, 200, nalgebra::Rotation3::identity());
    rot.scaled_axis()
}

fn skew(v: Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip() {
        for r in
            [Vector3::new(0.1, -0.2, 0.3), Vector3::new(1.2, -1.1, 1.1), Vector3::new(0.0, 3.1, 0.0), Vector3::zeros()]
        {
            let m = rodrigues_to_matrix(r);
            assert!((m * m.transpose() - Matrix3::identity()).norm() < 1e-12);
            assert!((m.determinant() - 1.0).abs() < 1e-12);
            let back = matrix_to_rodrigues(&m);
            assert!((rodrigues_to_matrix(back) - m).norm() < 1e-9, "{r:?} -> {back:?}");
        }
    }

    #[test]
    fn a_matrix_that_is_no_rotation_returns_instead_of_iterating_forever() {
        // found by fuzzing a calibration: a NaN rotation hung the writer in `Rotation3::from_matrix`
        assert!(matrix_to_rodrigues(&Matrix3::from_element(f64::NAN)).iter().all(|v| v.is_nan()));
        let skewed = Matrix3::new(1e200, 3.0, -1.0, 0.0, 1e-300, 2.0, 5.0, 1.0, 0.0);
        assert!(matrix_to_rodrigues(&skewed).iter().all(|v| v.is_finite()));
        assert!(rodrigues_checked(Vector3::new(1.6e155, -0.4, 0.4)).unwrap_err().contains("at most 4π"));
        assert!(rodrigues_checked(Vector3::new(0.1, 3.0, -2.0)).is_ok());
    }

    #[test]
    fn quarter_turn_about_z() {
        let m = rodrigues_to_matrix(Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let x = m * Vector3::new(1.0, 0.0, 0.0);
        assert!((x - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }
}
