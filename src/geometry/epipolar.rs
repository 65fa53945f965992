//! Two-view geometry: the fundamental matrix of two calibrated poses, the paper's bidirectional
//! point-to-epipolar-line distance d(·), the Sampson distance, and keypoints in undistorted pixels.

use super::projection::undistort_pixel;
use crate::scene::{Camera, Pose, PoseTrack};
use nalgebra::{Matrix3, Vector2, Vector3};

/// F with x_bᵀ F x_a = 0 for undistorted pixels x_a of camera a and x_b of camera b.
pub fn fundamental_from_poses(ka: &Matrix3<f64>, pa: &Pose, kb: &Matrix3<f64>, pb: &Pose) -> Matrix3<f64> {
    let r = pb.r * pa.r.transpose();
    let t = pb.t - r * pa.t;
    let tx = Matrix3::new(0.0, -t.z, t.y, t.z, 0.0, -t.x, -t.y, t.x, 0.0);
    let ka_inv = ka.try_inverse().unwrap_or_else(Matrix3::identity);
    let kb_inv = kb.try_inverse().unwrap_or_else(Matrix3::identity);
    let f = kb_inv.transpose() * tx * r * ka_inv;
    let n = f.norm();
    if n > 0.0 {
        f / n
    } else {
        f
    }
}

/// Mean of the distances of x_b to the epipolar line of x_a and of x_a to the line of x_b (px).
#[inline]
pub fn epipolar_distance(f: &Matrix3<f64>, xa: Vector2<f64>, xb: Vector2<f64>) -> f64 {
    let a = Vector3::new(xa.x, xa.y, 1.0);
    let b = Vector3::new(xb.x, xb.y, 1.0);
    let la = f * a; // line in b
    let lb = f.transpose() * b; // line in a
    let e = b.dot(&la).abs();
    let na = (la.x * la.x + la.y * la.y).sqrt().max(1e-12);
    let nb = (lb.x * lb.x + lb.y * lb.y).sqrt().max(1e-12);
    0.5 * (e / na + e / nb)
}

/// Sampson (first-order geometric) distance of a correspondence, in px.
pub fn sampson_distance(f: &Matrix3<f64>, xa: Vector2<f64>, xb: Vector2<f64>) -> f64 {
    let a = Vector3::new(xa.x, xa.y, 1.0);
    let b = Vector3::new(xb.x, xb.y, 1.0);
    let fa = f * a;
    let fb = f.transpose() * b;
    let e = b.dot(&fa);
    let den = fa.x * fa.x + fa.y * fa.y + fb.x * fb.x + fb.y * fb.y;
    if den <= 0.0 {
        return f64::INFINITY;
    }
    (e * e / den).sqrt()
}

/// Every keypoint of a camera in undistorted pixels (`None` where not detected or confidence below
/// `min_conf`): `[frame][detection][joint]`.
pub type UndistortedTrack = Vec<Vec<Vec<Option<Vector2<f64>>>>>;

pub fn undistort_track(cam: &Camera, track: &PoseTrack, min_conf: f32) -> UndistortedTrack {
    undistort_frames(cam, track, min_conf, |_| true)
}

/// [`undistort_track`] of the frames `keep` keeps; the others are left without detections.
pub fn undistort_frames(
    cam: &Camera,
    track: &PoseTrack,
    min_conf: f32,
    keep: impl Fn(usize) -> bool,
) -> UndistortedTrack {
    let k = &cam.k;
    track
        .frames
        .iter()
        .enumerate()
        .map(|(f, dets)| {
            if !keep(f) {
                return Vec::new();
            }
            dets.iter()
                .map(|d| {
                    d.keypoints
                        .iter()
                        .map(|kp| {
                            (kp.visible() && kp.c >= min_conf).then(|| {
                                let n = undistort_pixel(cam, Vector2::new(kp.x as f64, kp.y as f64));
                                Vector2::new(k[(0, 0)] * n.x + k[(0, 1)] * n.y + k[(0, 2)], k[(1, 1)] * n.y + k[(1, 2)])
                            })
                        })
                        .collect()
                })
                .collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::project_pose;
    use crate::scene::{Distortion, Extrinsics};

    fn cam(c: Vector3<f64>) -> Camera {
        Camera {
            name: "c".into(),
            width: 1000,
            height: 800,
            fps: None,
            k: Matrix3::new(800.0, 0.0, 500.0, 0.0, 810.0, 400.0, 0.0, 0.0, 1.0),
            distortion: Distortion::none(),
            extrinsics: Extrinsics::Static(crate::geometry::look_at(c, Vector3::zeros(), 0.0)),
            calibrated: true,
        }
    }

    #[test]
    fn true_correspondences_lie_on_epipolar_lines() {
        let (a, b) = (cam(Vector3::new(5.0, 0.0, 1.5)), cam(Vector3::new(0.0, 6.0, 1.2)));
        let f = fundamental_from_poses(&a.k, a.pose(0), &b.k, b.pose(0));
        for x in [Vector3::new(0.1, 0.2, 1.0), Vector3::new(-0.5, 0.4, 0.2), Vector3::new(0.3, -0.7, 1.8)] {
            let (pa, pb) = (project_pose(&a, a.pose(0), x).unwrap(), project_pose(&b, b.pose(0), x).unwrap());
            assert!(epipolar_distance(&f, pa, pb) < 1e-8);
            assert!(sampson_distance(&f, pa, pb) < 1e-8);
            // moving the point in b by 10 px across the line gives about 10 px (in b's half of the mean)
            let off = epipolar_distance(&f, pa, pb + Vector2::new(0.0, 10.0));
            assert!(off > 1.0 && off < 20.0, "{off}");
        }
    }
}
