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

/// The projection and its 2×3 Jacobian with respect to the world point (rows: u, v). Analytic for
/// the radial-tangential model; central differences for the fisheye one. `None` behind the camera.
pub fn project_with_jacobian(
    cam: &Camera,
    frame: usize,
    x: Vector3<f64>,
) -> Option<(Vector2<f64>, nalgebra::Matrix2x3<f64>)> {
    let pose = cam.pose(frame);
    let xc = pose.r * x + pose.t;
    if xc.z <= 1e-9 {
        return None;
    }
    let k = &cam.k;
    let d = &cam.distortion;
    if d.fisheye {
        let px = project_pose(cam, pose, x)?;
        let mut j = nalgebra::Matrix2x3::zeros();
        let h = 1e-6;
        for c in 0..3 {
            let mut dx = Vector3::zeros();
            dx[c] = h;
            let (a, b) = (project_pose(cam, pose, x + dx)?, project_pose(cam, pose, x - dx)?);
            j.set_column(c, &((a - b) / (2.0 * h)));
        }
        return Some((px, j));
    }
    let (iz, nx, ny) = (1.0 / xc.z, xc.x / xc.z, xc.y / xc.z);
    let [k1, k2, p1, p2, k3] = d.coeffs;
    let r2 = nx * nx + ny * ny;
    let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    let dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3); // d radial / d r²
    let dx = nx * radial + 2.0 * p1 * nx * ny + p2 * (r2 + 2.0 * nx * nx);
    let dy = ny * radial + p1 * (r2 + 2.0 * ny * ny) + 2.0 * p2 * nx * ny;
    // d(distorted)/d(normalised)
    let dd = nalgebra::Matrix2::new(
        radial + 2.0 * nx * nx * dradial + 2.0 * p1 * ny + 6.0 * p2 * nx,
        2.0 * nx * ny * dradial + 2.0 * p1 * nx + 2.0 * p2 * ny,
        2.0 * nx * ny * dradial + 2.0 * p1 * nx + 2.0 * p2 * ny,
        radial + 2.0 * ny * ny * dradial + 6.0 * p1 * ny + 2.0 * p2 * nx,
    );
    // d(normalised)/d(camera point)
    let dn = nalgebra::Matrix2x3::new(iz, 0.0, -nx * iz, 0.0, iz, -ny * iz);
    let kk = nalgebra::Matrix2::new(k[(0, 0)], k[(0, 1)], 0.0, k[(1, 1)]);
    let px = Vector2::new(k[(0, 0)] * dx + k[(0, 1)] * dy + k[(0, 2)], k[(1, 1)] * dy + k[(1, 2)]);
    Some((px, kk * dd * dn * pose.r))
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
    fn the_projection_jacobian_matches_central_differences() {
        use crate::scene::{Camera, Extrinsics};
        for d in [
            Distortion { coeffs: [-0.3, 0.1, 0.001, -0.002, 0.03], fisheye: false },
            Distortion { coeffs: [0.05, -0.01, 0.002, -0.001, 0.0], fisheye: true },
        ] {
            let cam = Camera {
                name: "c".into(),
                width: 960,
                height: 540,
                fps: None,
                k: nalgebra::Matrix3::new(700.0, 1.5, 480.0, 0.0, 690.0, 270.0, 0.0, 0.0, 1.0),
                distortion: d,
                extrinsics: Extrinsics::Static(crate::geometry::look_at(
                    Vector3::new(4.0, -3.0, 1.7),
                    Vector3::new(0.0, 0.0, 1.0),
                    0.1,
                )),
                calibrated: true,
            };
            for x in [Vector3::new(0.3, 0.2, 1.1), Vector3::new(-1.0, 1.4, 0.1)] {
                let (px, j) = project_with_jacobian(&cam, 0, x).unwrap();
                assert!((px - project(&cam, 0, x).unwrap()).norm() < 1e-12);
                for c in 0..3 {
                    let mut h = Vector3::zeros();
                    h[c] = 1e-6;
                    let fd = (project(&cam, 0, x + h).unwrap() - project(&cam, 0, x - h).unwrap()) / 2e-6;
                    assert!((fd - j.column(c)).norm() < 1e-4 * fd.norm().max(1.0), "{d:?} column {c}: {fd} vs {j}");
                }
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
