//! Bundle adjustment: every camera's pose, focal length, principal point and two radial
//! distortion terms, and every point, refined together by Levenberg–Marquardt on the reprojection
//! error with a Cauchy loss (wrong matches and swapped limbs are outliers, not noise). The points
//! are eliminated by the Schur complement (Triggs et al., "Bundle Adjustment — A Modern
//! Synthesis", §6.1): the reduced system has only the cameras' parameters, so tens of thousands
//! of points cost a few dense 3×3 inverses each.

use crate::geometry::rodrigues_to_matrix;
use nalgebra::{DMatrix, DVector, Matrix3, SMatrix, SVector, Vector2, Vector3};
use rayon::prelude::*;
use std::ops::AddAssign;

/// Parameters per camera: rotation update (3), translation (3), focal length, radial distortion
/// k1, k2. The principal point is held where it was guessed (the image centre): it trades
/// against the camera's tilt and pan almost exactly, so the data hardly say where it is and
/// the smallest systematic error in the keypoints moves it tens of pixels (COLMAP does not refine
/// it by default for the same reason).
pub const CAM_PARAMS: usize = 9;

/// The points' positions (`None`: not triangulated, or dropped).
pub type Positions = Vec<Option<Vector3<f64>>>;

/// One camera as the self-calibration models it: square pixels, no skew, radial distortion.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CamModel {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    pub f: f64,
    pub c: Vector2<f64>,
    pub k: [f64; 2],
}

impl CamModel {
    /// Pixel of a world point, `None` behind the camera.
    pub fn project(&self, x: &Vector3<f64>) -> Option<Vector2<f64>> {
        let xc = self.r * x + self.t;
        if xc.z <= 1e-9 {
            return None;
        }
        let n = Vector2::new(xc.x / xc.z, xc.y / xc.z);
        let r2 = n.norm_squared();
        let radial = 1.0 + r2 * (self.k[0] + r2 * self.k[1]);
        Some(self.c + self.f * radial * n)
    }

    /// Undistorted normalised coordinates of a pixel (the distortion inverted by fixed-point
    /// iteration, as OpenCV's `undistortPoints`).
    pub fn normalise(&self, px: &Vector2<f64>) -> Vector2<f64> {
        let d = (px - self.c) / self.f;
        let mut n = d;
        for _ in 0..10 {
            let r2 = n.norm_squared();
            n = d / (1.0 + r2 * (self.k[0] + r2 * self.k[1]));
        }
        n
    }

    pub fn centre(&self) -> Vector3<f64> {
        -(self.r.transpose() * self.t)
    }

    /// The model with its parameters moved by `d` (the rotation as a left-multiplied update).
    fn moved(&self, d: &SVector<f64, CAM_PARAMS>) -> CamModel {
        CamModel {
            r: rodrigues_to_matrix(Vector3::new(d[0], d[1], d[2])) * self.r,
            t: self.t + Vector3::new(d[3], d[4], d[5]),
            f: self.f + d[6],
            c: self.c,
            k: [self.k[0] + d[7], self.k[1] + d[8]],
        }
    }
}

/// What may move, and the priors that keep weakly observed intrinsics where the guess put them.
#[derive(Debug, Clone)]
pub struct Freedom {
    /// Per camera: its pose is held (the first camera fixes the gauge).
    pub pose_fixed: Vec<bool>,
    /// Per camera: placed and adjusted (else held entirely).
    pub active: Vec<bool>,
    /// Focal length and distortion refined (else held).
    pub intrinsics: bool,
    /// Standard deviation of the distortion prior around zero.
    pub distortion_sigma: f64,
    pub iterations: usize,
}

/// One observation: camera, point, pixel.
#[derive(Debug, Clone, Copy)]
pub struct Obs {
    pub cam: usize,
    pub point: usize,
    pub px: Vector2<f64>,
}

/// The outcome: the final robust scale of the residuals (px) and the cost history.
#[derive(Debug, Clone)]
pub struct Fit {
    pub sigma_px: f64,
    pub iterations: usize,
}

/// Refines `cams` and `points` in place. `by_point[j]` lists the observations of point j
/// (indices into `obs`); points without observations, or with `None`, are left alone.
pub fn adjust(
    cams: &mut [CamModel],
    points: &mut [Option<Vector3<f64>>],
    obs: &[Obs],
    by_point: &[Vec<usize>],
    free: &Freedom,
) -> Fit {
    let n = cams.len();
    let dim = n * CAM_PARAMS;
    let mut lambda = 1e-3;
    let mut sigma = robust_sigma(cams, points, obs);
    let mut done = 0;
    for _ in 0..free.iterations {
        done += 1;
        // the Cauchy scale follows the residuals (2.5 σ): measured, not set
        let c = (2.5 * sigma).max(0.5);
        let cost0 = cost(cams, points, obs, c) + prior_cost(cams, free);
        let sys = normal_equations(cams, points, obs, by_point, free, c);
        let mut improved = false;
        for _ in 0..8 {
            let Some((dc, dp)) = solve(&sys, lambda, dim) else {
                lambda *= 10.0;
                continue;
            };
            let trial: Vec<CamModel> = (0..n)
                .map(|i| {
                    let d =
                        SVector::<f64, CAM_PARAMS>::from_iterator(dc.rows(i * CAM_PARAMS, CAM_PARAMS).iter().copied());
                    cams[i].moved(&d)
                })
                .collect();
            let moved: Vec<Option<Vector3<f64>>> =
                points.iter().zip(&dp).map(|(p, d)| p.map(|x| x + d.unwrap_or_default())).collect();
            let cost1 = cost(&trial, &moved, obs, c) + prior_cost(&trial, free);
            if cost1.is_finite() && cost1 < cost0 {
                cams.copy_from_slice(&trial);
                points.copy_from_slice(&moved);
                lambda = (lambda / 3.0).max(1e-9);
                // stop once a step gains less than a millionth
                improved = cost1 < cost0 * (1.0 - 1e-6);
                break;
            }
            lambda *= 10.0;
        }
        sigma = robust_sigma(cams, points, obs);
        if !improved {
            break;
        }
    }
    Fit { sigma_px: sigma, iterations: done }
}

/// 1.4826 × the median reprojection error (px) of the observations of triangulated points.
pub fn robust_sigma(cams: &[CamModel], points: &[Option<Vector3<f64>>], obs: &[Obs]) -> f64 {
    let mut e: Vec<f64> = obs
        .iter()
        .filter_map(|o| {
            let x = points[o.point]?;
            Some(cams[o.cam].project(&x).map_or(1e3, |p| (p - o.px).norm()))
        })
        .collect();
    if e.is_empty() {
        return 1.0;
    }
    let mid = e.len() / 2;
    let (_, m, _) = e.select_nth_unstable_by(mid, f64::total_cmp);
    1.4826 * *m
}

/// Σ Cauchy ρ(e) = c²/2 · ln(1 + (e/c)²) over the observations; a point behind its camera costs
/// as much as a 1 000 px error.
fn cost(cams: &[CamModel], points: &[Option<Vector3<f64>>], obs: &[Obs], c: f64) -> f64 {
    obs.par_iter()
        .filter_map(|o| {
            let x = points[o.point]?;
            let e2 = cams[o.cam].project(&x).map_or(1e6, |p| (p - o.px).norm_squared());
            Some(0.5 * c * c * (1.0 + e2 / (c * c)).ln())
        })
        .sum()
}

fn prior_cost(cams: &[CamModel], free: &Freedom) -> f64 {
    if !free.intrinsics {
        return 0.0;
    }
    cams.iter()
        .zip(&free.active)
        .filter(|(_, active)| **active)
        .map(|(m, _)| 0.5 * (m.k[0] * m.k[0] + m.k[1] * m.k[1]) / (free.distortion_sigma * free.distortion_sigma))
        .sum()
}

type CamBlock = SMatrix<f64, CAM_PARAMS, CAM_PARAMS>;
type CamPoint = SMatrix<f64, CAM_PARAMS, 3>;
type PointBlock = (Matrix3<f64>, Vector3<f64>, Vec<(usize, CamPoint)>);

/// The Gauss–Newton system of the robustly weighted problem, by blocks.
struct System {
    u: Vec<CamBlock>,
    g_c: Vec<SVector<f64, CAM_PARAMS>>,
    /// Per point: V, g_p, and (camera, W) per observation.
    points: Vec<Option<PointBlock>>,
}

/// Which camera parameters move (the others have zero Jacobian columns and a unit diagonal).
fn free_mask(free: &Freedom, cam: usize) -> [bool; CAM_PARAMS] {
    let mut m = [free.active[cam]; CAM_PARAMS];
    if free.pose_fixed[cam] {
        m[..6].fill(false);
    }
    if !free.intrinsics {
        m[6..].fill(false);
    }
    m
}

fn normal_equations(
    cams: &[CamModel],
    points: &[Option<Vector3<f64>>],
    obs: &[Obs],
    by_point: &[Vec<usize>],
    free: &Freedom,
    c: f64,
) -> System {
    let n = cams.len();
    let masks: Vec<[bool; CAM_PARAMS]> = (0..n).map(|i| free_mask(free, i)).collect();
    let per_point: Vec<_> = (0..points.len())
        .into_par_iter()
        .map(|j| {
            let x = points[j]?;
            let mut v = Matrix3::zeros();
            let mut g = Vector3::zeros();
            let mut blocks = Vec::with_capacity(by_point[j].len());
            let mut cam_terms = Vec::with_capacity(by_point[j].len());
            for &k in &by_point[j] {
                let o = &obs[k];
                let m = &cams[o.cam];
                let Some(p0) = m.project(&x) else { continue };
                let e = p0 - o.px;
                // IRLS weight of the Cauchy loss
                let w = 1.0 / (1.0 + e.norm_squared() / (c * c));
                let mut jc = SMatrix::<f64, 2, CAM_PARAMS>::zeros();
                for q in 0..CAM_PARAMS {
                    if !masks[o.cam][q] {
                        continue;
                    }
                    let h = if q == 6 { 1e-3 } else { 1e-7 };
                    let mut d = SVector::<f64, CAM_PARAMS>::zeros();
                    d[q] = h;
                    if let Some(p1) = m.moved(&d).project(&x) {
                        jc.set_column(q, &((p1 - p0) / h));
                    }
                }
                let mut jp = SMatrix::<f64, 2, 3>::zeros();
                let hx = 1e-7 * (1.0 + x.norm());
                for q in 0..3 {
                    let mut dx = Vector3::zeros();
                    dx[q] = hx;
                    if let Some(p1) = m.project(&(x + dx)) {
                        jp.set_column(q, &((p1 - p0) / hx));
                    }
                }
                v += w * jp.transpose() * jp;
                g += w * jp.transpose() * e;
                blocks.push((o.cam, w * jc.transpose() * jp));
                cam_terms.push((o.cam, w * jc.transpose() * jc, w * jc.transpose() * e));
            }
            Some(((v, g, blocks), cam_terms))
        })
        .collect();
    let mut u = vec![CamBlock::zeros(); n];
    let mut g_c = vec![SVector::<f64, CAM_PARAMS>::zeros(); n];
    let mut pts = Vec::with_capacity(points.len());
    for p in per_point {
        match p {
            Some((block, terms)) => {
                for (i, uu, gg) in terms {
                    u[i] += uu;
                    g_c[i] += gg;
                }
                pts.push(Some(block));
            }
            None => pts.push(None),
        }
    }
    // the prior on the distortion (near zero)
    if free.intrinsics {
        let sd = free.distortion_sigma;
        for (i, m) in cams.iter().enumerate().filter(|(i, _)| free.active[*i]) {
            for a in 0..2 {
                u[i][(7 + a, 7 + a)] += 1.0 / (sd * sd);
                g_c[i][7 + a] += m.k[a] / (sd * sd);
            }
        }
    }
    for (i, mask) in masks.iter().enumerate() {
        for q in 0..CAM_PARAMS {
            if !mask[q] {
                u[i][(q, q)] = 1.0;
                g_c[i][q] = 0.0;
            }
        }
    }
    System { u, g_c, points: pts }
}

/// The damped step: cameras from the reduced (Schur) system, then each point by back-substitution.
fn solve(sys: &System, lambda: f64, dim: usize) -> Option<(DVector<f64>, Positions)> {
    let damp3 = |v: &Matrix3<f64>| {
        let mut d = *v;
        for a in 0..3 {
            d[(a, a)] = v[(a, a)] * (1.0 + lambda) + 1e-9;
        }
        d.try_inverse()
    };
    let mut s = DMatrix::<f64>::zeros(dim, dim);
    let mut b = DVector::<f64>::zeros(dim);
    for (i, (u, g)) in sys.u.iter().zip(&sys.g_c).enumerate() {
        let mut ud = *u;
        for a in 0..CAM_PARAMS {
            ud[(a, a)] = u[(a, a)] * (1.0 + lambda) + 1e-9;
        }
        s.view_mut((i * CAM_PARAMS, i * CAM_PARAMS), (CAM_PARAMS, CAM_PARAMS)).copy_from(&ud);
        b.rows_mut(i * CAM_PARAMS, CAM_PARAMS).copy_from(&(-g));
    }
    let mut inverses = Vec::with_capacity(sys.points.len());
    for p in &sys.points {
        let Some((v, g, blocks)) = p else {
            inverses.push(None);
            continue;
        };
        let vi = damp3(v)?;
        for (i, wi) in blocks {
            let wv = wi * vi;
            b.rows_mut(i * CAM_PARAMS, CAM_PARAMS).add_assign(&(wv * g));
            for (k, wk) in blocks {
                let block = wv * wk.transpose();
                let mut view = s.view_mut((i * CAM_PARAMS, k * CAM_PARAMS), (CAM_PARAMS, CAM_PARAMS));
                view -= block;
            }
        }
        inverses.push(Some(vi));
    }
    let chol = s.cholesky()?;
    let dc = chol.solve(&b);
    let dp = sys
        .points
        .iter()
        .zip(&inverses)
        .map(|(p, vi)| {
            let (_, g, blocks) = p.as_ref()?;
            let vi = vi.as_ref()?;
            let mut rhs = -g;
            for (i, wi) in blocks {
                let d = SVector::<f64, CAM_PARAMS>::from_iterator(dc.rows(i * CAM_PARAMS, CAM_PARAMS).iter().copied());
                rhs -= wi.transpose() * d;
            }
            Some(vi * rhs)
        })
        .collect();
    Some((dc, dp))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::look_at;

    fn rig() -> Vec<CamModel> {
        (0..4)
            .map(|i| {
                let a = std::f64::consts::TAU * i as f64 / 4.0;
                let pose = look_at(Vector3::new(6.0 * a.cos(), 6.0 * a.sin(), 1.6), Vector3::new(0.0, 0.0, 1.0), 0.0);
                CamModel { r: pose.r, t: pose.t, f: 700.0, c: Vector2::new(480.0, 270.0), k: [-0.03, 0.01] }
            })
            .collect()
    }

    #[test]
    fn perturbed_cameras_and_points_return_to_the_truth() {
        let truth = rig();
        let mut pts = Vec::new();
        for i in 0..300 {
            let u = i as f64;
            pts.push(Vector3::new((u * 0.37).sin() * 2.0, (u * 0.71).cos() * 2.0, 0.1 + (u * 0.13).sin().abs() * 1.7));
        }
        let mut obs = Vec::new();
        let mut by_point = vec![Vec::new(); pts.len()];
        for (j, x) in pts.iter().enumerate() {
            for (i, c) in truth.iter().enumerate() {
                if let Some(px) = c.project(x) {
                    by_point[j].push(obs.len());
                    obs.push(Obs { cam: i, point: j, px });
                }
            }
        }
        // one gross outlier: the Cauchy loss must not let it pull the solution
        obs[7].px += Vector2::new(80.0, -60.0);
        let mut cams = truth.clone();
        for (i, c) in cams.iter_mut().enumerate().skip(1) {
            *c = c.moved(&SVector::<f64, CAM_PARAMS>::from_column_slice(&[
                0.01,
                -0.008,
                0.005,
                0.03,
                -0.02,
                0.04,
                25.0 * i as f64,
                0.02,
                0.0,
            ]));
        }
        let mut points: Vec<Option<Vector3<f64>>> =
            pts.iter().enumerate().map(|(j, x)| Some(x + Vector3::new(0.02, -0.01, 0.015) * (j % 3) as f64)).collect();
        // the gauge: the first camera fixed, and the scale by holding the second camera's centre
        // is not needed for the reprojection to reach zero
        let free = Freedom {
            pose_fixed: vec![true, false, false, false],
            active: vec![true; 4],
            intrinsics: true,
            distortion_sigma: 0.3,
            iterations: 60,
        };
        let fit = adjust(&mut cams, &mut points, &obs, &by_point, &free);
        assert!(fit.sigma_px < 0.05, "residual scale {}", fit.sigma_px);
        for (c, t) in cams.iter().zip(&truth) {
            assert!((c.f - t.f).abs() / t.f < 0.01, "focal {} vs {}", c.f, t.f);
            assert!((c.k[0] - t.k[0]).abs() < 0.005, "k1 {} vs {}", c.k[0], t.k[0]);
        }
    }
}
