//! The first guess that bundle adjustment refines: the two views that see the most points
//! together from their essential matrix, then every other camera in turn by its pose from the
//! points already triangulated (PnP).

use super::bundle::CamModel;
use crate::geometry::ransac_fundamental;
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3, Vector4};

/// The relative pose of camera b to camera a (a at the identity) from normalised correspondences:
/// E by RANSAC on the normalised points, projected onto the essential matrices, and of its four
/// decompositions the one that puts the most points in front of both cameras (H&Z §9.6.2).
/// `threshold`: the inlier distance in normalised units.
pub fn relative_pose(
    na: &[Vector2<f64>],
    nb: &[Vector2<f64>],
    threshold: f64,
) -> Option<(Matrix3<f64>, Vector3<f64>, Vec<bool>)> {
    let (f, inliers) = ransac_fundamental(na, nb, threshold, 1000, 0x05e1_fca1)?;
    let svd = f.svd(true, true);
    let (mut u, mut v_t) = (svd.u?, svd.v_t?);
    if u.determinant() < 0.0 {
        u = -u;
    }
    if v_t.determinant() < 0.0 {
        v_t = -v_t;
    }
    let w = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0);
    let t = u.column(2).into_owned();
    let candidates = [(u * w * v_t, t), (u * w * v_t, -t), (u * w.transpose() * v_t, t), (u * w.transpose() * v_t, -t)];
    let identity = (Matrix3::identity(), Vector3::zeros());
    let (r, t) = candidates.into_iter().max_by_key(|(r, t)| {
        na.iter()
            .zip(nb)
            .zip(&inliers)
            .filter(|(_, &keep)| keep)
            .filter(|((a, b), _)| {
                triangulate(&[(identity.0, identity.1, **a), (*r, *t, **b)])
                    .is_some_and(|x| x.z > 0.0 && (r * x + t).z > 0.0)
            })
            .count()
    })?;
    Some((r, t, inliers))
}

/// Linear triangulation from normalised coordinates and world→camera poses (H&Z §12.2).
pub fn triangulate(views: &[(Matrix3<f64>, Vector3<f64>, Vector2<f64>)]) -> Option<Vector3<f64>> {
    if views.len() < 2 {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(2 * views.len(), 4);
    for (i, (r, t, n)) in views.iter().enumerate() {
        let p = |row: usize| Vector4::new(r[(row, 0)], r[(row, 1)], r[(row, 2)], t[row]);
        let (p0, p1, p2) = (p(0), p(1), p(2));
        a.row_mut(2 * i).copy_from(&(n.x * p2 - p0).transpose());
        a.row_mut(2 * i + 1).copy_from(&(n.y * p2 - p1).transpose());
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (smallest, _) = svd.singular_values.argmin();
    let h = v_t.row(smallest);
    if h[3].abs() < 1e-12 {
        return None;
    }
    let x = Vector3::new(h[0] / h[3], h[1] / h[3], h[2] / h[3]);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// A camera's pose from 2D–3D correspondences in normalised coordinates: RANSAC over six-point
/// DLT solutions of [R | t] (the 3×3 part projected onto a rotation, H&Z §7.1), the best refitted
/// on its inliers. `threshold` in normalised units.
pub fn pose_from_points(
    world: &[Vector3<f64>],
    normalised: &[Vector2<f64>],
    threshold: f64,
    seed: u64,
) -> Option<(Matrix3<f64>, Vector3<f64>, Vec<bool>)> {
    let n = world.len();
    if n < 6 {
        return None;
    }
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let inliers = |r: &Matrix3<f64>, t: &Vector3<f64>| -> Vec<bool> {
        world
            .iter()
            .zip(normalised)
            .map(|(x, m)| {
                let c = r * x + t;
                c.z > 0.0 && (Vector2::new(c.x / c.z, c.y / c.z) - m).norm() < threshold
            })
            .collect()
    };
    let mut best: Option<(usize, Matrix3<f64>, Vector3<f64>)> = None;
    for _ in 0..500 {
        let mut pick: Vec<usize> = Vec::with_capacity(6);
        while pick.len() < 6 {
            let i = (next() % n as u64) as usize;
            if !pick.contains(&i) {
                pick.push(i);
            }
        }
        let Some((r, t)) = dlt_pose(&pick.iter().map(|&i| (world[i], normalised[i])).collect::<Vec<_>>()) else {
            continue;
        };
        let count = inliers(&r, &t).iter().filter(|&&b| b).count();
        if best.as_ref().is_none_or(|b| count > b.0) {
            best = Some((count, r, t));
        }
    }
    let (_, r, t) = best?;
    let mask = inliers(&r, &t);
    let chosen: Vec<_> = (0..n).filter(|&i| mask[i]).map(|i| (world[i], normalised[i])).collect();
    let (r, t) = dlt_pose(&chosen).unwrap_or((r, t));
    let mask = inliers(&r, &t);
    Some((r, t, mask))
}

/// [R | t] from ≥ 6 normalised 2D–3D pairs by the DLT, scaled and projected onto SO(3).
fn dlt_pose(pairs: &[(Vector3<f64>, Vector2<f64>)]) -> Option<(Matrix3<f64>, Vector3<f64>)> {
    // centre and scale the world points for conditioning (undone on t below)
    let mean = pairs.iter().fold(Vector3::zeros(), |s, p| s + p.0) / pairs.len() as f64;
    let spread = pairs.iter().map(|p| (p.0 - mean).norm()).sum::<f64>() / pairs.len() as f64;
    if spread <= 0.0 {
        return None;
    }
    let mut a = DMatrix::<f64>::zeros(2 * pairs.len().max(6), 12);
    for (i, (x, m)) in pairs.iter().enumerate() {
        let x = (x - mean) / spread;
        let xh = [x.x, x.y, x.z, 1.0];
        for q in 0..4 {
            a[(2 * i, q)] = xh[q];
            a[(2 * i, 8 + q)] = -m.x * xh[q];
            a[(2 * i + 1, 4 + q)] = xh[q];
            a[(2 * i + 1, 8 + q)] = -m.y * xh[q];
        }
    }
    let svd = a.svd(false, true);
    let v_t = svd.v_t?;
    let (smallest, _) = svd.singular_values.argmin();
    let p = v_t.row(smallest);
    let m = Matrix3::new(p[0], p[1], p[2], p[4], p[5], p[6], p[8], p[9], p[10]);
    let mut t = Vector3::new(p[3], p[7], p[11]);
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let s = svd.singular_values.mean();
    if s <= 0.0 {
        return None;
    }
    let mut r = u * v_t;
    t /= s;
    if r.determinant() < 0.0 {
        r = -r;
        t = -t;
    }
    // the DLT's overall sign is settled by det(R) above; a pose with most points behind the
    // camera is no solution
    let front = pairs.iter().filter(|(x, _)| (r * ((x - mean) / spread) + t).z > 0.0).count();
    if 2 * front < pairs.len() {
        return None;
    }
    // undo the conditioning: x_n = (x − mean)/spread, so R x_n + t = (R x − R mean)/spread + t
    let t_world = spread * t - r * mean;
    Some((r, t_world))
}

/// A camera model from a pose and the intrinsic guess.
pub fn model(r: Matrix3<f64>, t: Vector3<f64>, f: f64, c: Vector2<f64>) -> CamModel {
    CamModel { r, t, f, c, k: [0.0, 0.0] }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::look_at;

    fn points() -> Vec<Vector3<f64>> {
        (0..80)
            .map(|i| {
                let u = i as f64;
                Vector3::new((u * 0.37).sin() * 2.0, (u * 0.71).cos() * 2.0, 0.1 + (u * 0.13).sin().abs() * 1.7)
            })
            .collect()
    }

    fn norm(r: &Matrix3<f64>, t: &Vector3<f64>, x: &Vector3<f64>) -> Vector2<f64> {
        let c = r * x + t;
        Vector2::new(c.x / c.z, c.y / c.z)
    }

    #[test]
    fn pnp_recovers_a_pose_despite_outliers() {
        let pose = look_at(Vector3::new(5.0, -3.0, 1.6), Vector3::new(0.0, 0.0, 1.0), 0.02);
        let world = points();
        let mut seen: Vec<Vector2<f64>> = world.iter().map(|x| norm(&pose.r, &pose.t, x)).collect();
        for s in seen.iter_mut().step_by(9) {
            *s += Vector2::new(0.2, -0.1);
        }
        let (r, t, inliers) = pose_from_points(&world, &seen, 0.004, 1).expect("a pose");
        assert!((r - pose.r).norm() < 1e-6 && (t - pose.t).norm() < 1e-6, "{r} {t}");
        assert_eq!(inliers.iter().filter(|b| !**b).count(), 9);
    }

    #[test]
    fn the_relative_pose_puts_the_points_in_front_with_the_true_rotation() {
        let a = look_at(Vector3::new(5.0, 0.0, 1.6), Vector3::new(0.0, 0.0, 1.0), 0.0);
        let b = look_at(Vector3::new(0.0, 5.0, 1.5), Vector3::new(0.0, 0.0, 1.0), 0.01);
        let world = points();
        let na: Vec<_> = world.iter().map(|x| norm(&a.r, &a.t, x)).collect();
        let nb: Vec<_> = world.iter().map(|x| norm(&b.r, &b.t, x)).collect();
        let (r, t, _) = relative_pose(&na, &nb, 1e-3).expect("a pose");
        let r_true = b.r * a.r.transpose();
        let t_true = b.t - r_true * a.t;
        assert!((r - r_true).norm() < 1e-6, "{r} vs {r_true}");
        assert!((t.normalize() - t_true.normalize()).norm() < 1e-6);
    }
}
