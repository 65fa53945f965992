//! Linear (DLT) triangulation over any number of views, weighted by keypoint confidence.

use super::projection::{project_pose, undistort_pixel};
use crate::scene::{Camera, Pose};
use nalgebra::{Matrix4, Vector2, Vector3, Vector4};

/// One observation of a point: the camera, its pose at that instant, the pixel and a weight.
#[derive(Debug, Clone, Copy)]
pub struct View<'a> {
    pub camera: &'a Camera,
    pub pose: &'a Pose,
    pub pixel: Vector2<f64>,
    pub weight: f64,
}

/// Triangulates by the homogeneous DLT on undistorted normalised coordinates, each view's two rows
/// scaled by its weight. `None` with fewer than two usable views or a point behind a camera.
pub fn triangulate_dlt(views: &[View]) -> Option<Vector3<f64>> {
    let usable: Vec<(Vector2<f64>, &View)> =
        views.iter().filter(|v| v.weight > 0.0).map(|v| (undistort_pixel(v.camera, v.pixel), v)).collect();
    dlt_normalised(&usable)
}

/// The DLT of views whose pixels are already undistorted and normalised (RANSAC undistorts each
/// view once, not once per pair it is in).
fn dlt_normalised(usable: &[(Vector2<f64>, &View)]) -> Option<Vector3<f64>> {
    if usable.len() < 2 {
        return None;
    }
    // AᵀA accumulated row by row (A: two rows per view, P = [R | t] in normalised coordinates)
    let mut ata = Matrix4::<f64>::zeros();
    for (n, v) in usable {
        let p = |r: usize, c: usize| if c < 3 { v.pose.r[(r, c)] } else { v.pose.t[r] };
        for (coord, r) in [(n.x, 0), (n.y, 1)] {
            let row = Vector4::from_fn(|c, _| v.weight * (coord * p(2, c) - p(r, c)));
            ata += row * row.transpose();
        }
    }
    // null vector of A = eigenvector of AᵀA with the smallest eigenvalue
    let h = smallest_eigenvector(&ata)?;
    if h[3].abs() < 1e-12 {
        return None;
    }
    let x = Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
    let in_front = usable.iter().all(|(_, v)| (v.pose.r * x + v.pose.t).z > 0.0);
    (in_front && x.iter().all(|c| c.is_finite())).then_some(x)
}

/// The unit eigenvector of a symmetric positive semi-definite 4×4 matrix with the smallest
/// eigenvalue, by inverse iteration from (0, 0, 0, 1) — a point not at infinity has a component
/// there — until it stops changing; a full eigendecomposition where that does not converge. (The
/// triangulation's hot path: RANSAC solves this for every pair of views of every joint.)
fn smallest_eigenvector(m: &Matrix4<f64>) -> Option<Vector4<f64>> {
    let shift = 1e-15 * m.trace().abs().max(1e-300);
    if let Some(chol) = (m + Matrix4::identity() * shift).cholesky() {
        let mut v = Vector4::new(0.0, 0.0, 0.0, 1.0);
        for _ in 0..30 {
            let mut next = chol.solve(&v);
            let norm = next.norm();
            if !(norm.is_finite() && norm > 0.0) {
                break;
            }
            next /= norm;
            if next.dot(&v) < 0.0 {
                next = -next;
            }
            let change = (next - v).norm();
            v = next;
            if change < 1e-14 {
                return Some(v);
            }
        }
    }
    let eig = m.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    Some(eig.eigenvectors.column(imin).into_owned())
}

/// The paper's per-frame RANSAC triangulation: every pair of views proposes a point, the one that
/// most views reproject within `threshold` px of (ties: the lower total error) wins, and the point is
/// re-triangulated from those inliers. Returns the point and which views are inliers. Two views of
/// one camera (a detector's duplicate of a person) never make a pair, and a point needs inliers in
/// two cameras: their rays leave from one centre and say nothing of depth.
pub fn triangulate_ransac(views: &[View], threshold: f64) -> Option<(Vector3<f64>, Vec<bool>)> {
    let usable: Vec<usize> = (0..views.len()).filter(|&i| views[i].weight > 0.0).collect();
    if usable.len() < 2 {
        return None;
    }
    let score = |x: Vector3<f64>| -> (usize, f64, Vec<bool>) {
        let errs = reprojection_errors(x, views);
        let mask: Vec<bool> =
            errs.iter().zip(views).map(|(e, v)| v.weight > 0.0 && e.is_some_and(|e| e < threshold)).collect();
        let total = errs.iter().zip(&mask).filter(|(_, m)| **m).map(|(e, _)| e.unwrap_or(0.0)).sum();
        (mask.iter().filter(|m| **m).count(), total, mask)
    };
    // each usable view undistorted once (views without weight are never in a pair or an inlier)
    let normalised: Vec<Vector2<f64>> = views
        .iter()
        .map(|v| if v.weight > 0.0 { undistort_pixel(v.camera, v.pixel) } else { Vector2::zeros() })
        .collect();
    let mut best: Option<(usize, f64, Vec<bool>)> = None;
    for (k, &i) in usable.iter().enumerate() {
        for &j in &usable[k + 1..] {
            if std::ptr::eq(views[i].camera, views[j].camera) {
                continue;
            }
            let Some(x) = dlt_normalised(&[(normalised[i], &views[i]), (normalised[j], &views[j])]) else { continue };
            let s = score(x);
            if best.as_ref().is_none_or(|b| s.0 > b.0 || (s.0 == b.0 && s.1 < b.1)) {
                best = Some(s);
            }
        }
    }
    let (_, _, mask) = best?;
    let cameras = |mask: &[bool]| {
        let mut c: Vec<*const Camera> =
            views.iter().zip(mask).filter(|(_, m)| **m).map(|(v, _)| v.camera as *const Camera).collect();
        c.sort_unstable();
        c.dedup();
        c.len()
    };
    if cameras(&mask) < 2 {
        return None;
    }
    let inliers: Vec<(Vector2<f64>, &View)> =
        (0..views.len()).filter(|&i| mask[i]).map(|i| (normalised[i], &views[i])).collect();
    let x = dlt_normalised(&inliers)?;
    let (_, _, mask) = score(x);
    (cameras(&mask) >= 2).then_some((x, mask))
}

/// Pixel reprojection error of a point in each view (`None` where it falls behind the camera).
pub fn reprojection_errors(x: Vector3<f64>, views: &[View]) -> Vec<Option<f64>> {
    views.iter().map(|v| project_pose(v.camera, v.pose, x).map(|p| (p - v.pixel).norm())).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Distortion, Extrinsics};
    use nalgebra::Matrix3;

    fn ring_camera(i: usize, n: usize) -> Camera {
        let a = i as f64 / n as f64 * std::f64::consts::TAU;
        let centre = Vector3::new(5.0 * a.cos(), 5.0 * a.sin(), 1.6);
        Camera {
            name: format!("cam{i}"),
            width: 1920,
            height: 1080,
            fps: Some(30.0),
            k: Matrix3::new(1000.0, 0.0, 960.0, 0.0, 1000.0, 540.0, 0.0, 0.0, 1.0),
            distortion: Distortion { coeffs: [-0.1, 0.02, 0.001, 0.0, 0.0], fisheye: false },
            extrinsics: Extrinsics::Static(crate::geometry::look_at(centre, Vector3::zeros(), 0.0)),
            calibrated: true,
        }
    }

    #[test]
    fn the_smallest_eigenvector_matches_a_full_decomposition() {
        let mut rng = crate::synth::Rng::new(7);
        let mut random = || Vector4::new(rng.normal(), rng.normal(), rng.normal(), rng.normal());
        for case in 0..200 {
            // AᵀA of 4–12 rows orthogonal to a point x (its null vector), some with noise
            let x = (random() + Vector4::new(0.0, 0.0, 2.0, 1.0)).normalize();
            let mut m = Matrix4::zeros();
            for _ in 0..(4 + case % 9) {
                let mut row = random();
                row -= x * row.dot(&x);
                row += random() * (1e-3 * (case % 4) as f64);
                m += row * row.transpose();
            }
            let got = smallest_eigenvector(&m).expect("a vector");
            let eig = m.symmetric_eigen();
            let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|a, b| a.1.total_cmp(b.1)).unwrap();
            let want = eig.eigenvectors.column(imin).into_owned();
            assert!((got - want).norm().min((got + want).norm()) < 1e-8, "case {case}: {got} vs {want}");
        }
    }

    #[test]
    fn exact_projections_triangulate_exactly() {
        let cams: Vec<Camera> = (0..4).map(|i| ring_camera(i, 4)).collect();
        let x = Vector3::new(0.3, -0.4, 1.2);
        let views: Vec<View> = cams
            .iter()
            .map(|c| View { camera: c, pose: c.pose(0), pixel: project_pose(c, c.pose(0), x).unwrap(), weight: 1.0 })
            .collect();
        let y = triangulate_dlt(&views).unwrap();
        assert!((y - x).norm() < 1e-9, "{y:?}");
        assert!(reprojection_errors(y, &views).iter().all(|e| e.unwrap() < 1e-6));
    }

    #[test]
    fn ransac_drops_a_wrong_view_and_noise_stays_small() {
        let cams: Vec<Camera> = (0..5).map(|i| ring_camera(i, 5)).collect();
        let x = Vector3::new(0.2, 0.1, 1.0);
        let mut views: Vec<View> = cams
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let p = project_pose(c, c.pose(0), x).unwrap()
                    + Vector2::new(0.7 * (k as f64 - 2.0), -0.5 * (k as f64 - 2.0));
                View { camera: c, pose: c.pose(0), pixel: p, weight: 1.0 }
            })
            .collect();
        views[3].pixel += Vector2::new(120.0, -80.0); // another person's keypoint
        let plain = triangulate_dlt(&views).unwrap();
        let (y, mask) = triangulate_ransac(&views, 8.0).unwrap();
        assert_eq!(mask, vec![true, true, true, false, true]);
        assert!((y - x).norm() < 0.01 && (plain - x).norm() > (y - x).norm(), "{y:?} {plain:?}");
    }

    #[test]
    fn one_view_is_not_enough() {
        let c = ring_camera(0, 4);
        let v = View { camera: &c, pose: c.pose(0), pixel: Vector2::new(900.0, 500.0), weight: 1.0 };
        assert!(triangulate_dlt(&[v]).is_none());
    }
}
