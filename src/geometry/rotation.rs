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
    let rot = nalgebra::Rotation3::from_matrix(m);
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
    fn quarter_turn_about_z() {
        let m = rodrigues_to_matrix(Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2));
        let x = m * Vector3::new(1.0, 0.0, 0.0);
        assert!((x - Vector3::new(0.0, 1.0, 0.0)).norm() < 1e-12);
    }
}
