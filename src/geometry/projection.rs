//! The OpenCV camera model: pinhole with radial-tangential (`k1 k2 p1 p2 k3`) or fisheye
//! (`k1..k4`, `cv::fisheye`) distortion, and its iterative inverse.

use crate::scene::{Camera, Distortion, Pose};
use nalgebra::{Vector2, Vector3};

/// Applies lens distortion to a normalised image point (z = 1 plane).
pub fn distort(d: &Distortion, p: Vector2<f64>) -> Vector2<f64> {
    let [k1, k2, a, b, k3] = d.coeffs;
    let (x, y) = (p.x, p.y);
    if d.fisheye {
        // cv::fisheye: θd = θ (1 + k1 θ² + k2 θ⁴ + k3 θ⁶ + k4 θ⁸), with (k1, k2, k3, k4) = coeffs[0..4]
        let (k3f, k4f) = (a, b);
        let r = (x * x + y * y).sqrt();
        if r < 1e-15 {
            return p;
        }
        let th = r.atan();
        let t2 = th * th;
        let thd = th * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3f + t2 * k4f))));
        return p * (thd / r);
    }
    let (p1, p2) = (a, b);
    let r2 = x * x + y * y;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    Vector2::new(
        x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
        y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
    )
}

/// Inverts [`distort`] by Newton iterations (numerical Jacobian), starting from the distorted point.
pub fn undistort(d: &Distortion, pd: Vector2<f64>) -> Vector2<f64> {
    if d.is_zero() {
        return pd;
    }
    let mut p = pd;
    for _ in 0..30 {
        let f = distort(d, p) - pd;
        if f.norm() < 1e-14 {
            break;
        }
        let h = 1e-7;
        let jx = (distort(d, p + Vector2::new(h, 0.0)) - distort(d, p)) / h;
        let jy = (distort(d, p + Vector2::new(0.0, h)) - distort(d, p)) / h;
        let j = nalgebra::Matrix2::from_columns(&[jx, jy]);
        match j.try_inverse() {
            Some(ji) => p -= ji * f,
            None => break,
        }
    }
    p
}

/// Projects a world point through a pose and the camera's intrinsics/distortion.
/// `None` when the point is behind the camera.
pub fn project_pose(cam: &Camera, pose: &Pose, x: Vector3<f64>) -> Option<Vector2<f64>> {
    let xc = pose.r * x + pose.t;
    if xc.z <= 1e-9 {
        return None;
    }
    let n = distort(&cam.distortion, Vector2::new(xc.x / xc.z, xc.y / xc.z));
    let k = &cam.k;
    Some(Vector2::new(k[(0, 0)] * n.x + k[(0, 1)] * n.y + k[(0, 2)], k[(1, 1)] * n.y + k[(1, 2)]))
}

/// Projects a world point into a camera at one of its frames (moving cameras use that frame's pose).
pub fn project(cam: &Camera, frame: usize, x: Vector3<f64>) -> Option<Vector2<f64>> {
    project_pose(cam, cam.pose(frame), x)
}

/// Pixel → undistorted normalised image coordinates.
pub fn undistort_pixel(cam: &Camera, px: Vector2<f64>) -> Vector2<f64> {
    let k = &cam.k;
    let y = (px.y - k[(1, 2)]) / k[(1, 1)];
    let x = (px.x - k[(0, 2)] - k[(0, 1)] * y) / k[(0, 0)];
    undistort(&cam.distortion, Vector2::new(x, y))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn undistort_inverts_distort() {
        let models = [
            Distortion { coeffs: [-0.3, 0.1, 0.001, -0.002, 0.03], fisheye: false },
            Distortion { coeffs: [-0.046, 0.14, 0.0006, 0.0007, 0.0], fisheye: false },
            Distortion { coeffs: [0.05, -0.01, 0.002, -0.001, 0.0], fisheye: true },
        ];
        for d in models {
            for p in [Vector2::new(0.3, -0.2), Vector2::new(-0.5, 0.4), Vector2::new(0.0, 0.0)] {
                let back = undistort(&d, distort(&d, p));
                assert!((back - p).norm() < 1e-10, "{d:?} {p:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn known_radial_value() {
        // x = 0.5, y = 0: r² = 0.25, radial = 1 + 0.1·0.25 = 1.025
        let d = Distortion { coeffs: [0.1, 0.0, 0.0, 0.0, 0.0], fisheye: false };
        let p = distort(&d, Vector2::new(0.5, 0.0));
        assert!((p.x - 0.5125).abs() < 1e-15 && p.y == 0.0);
    }
}
