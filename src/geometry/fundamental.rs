//! The fundamental matrix from point correspondences, for cameras without calibration: Hartley's
//! normalised 8-point algorithm, inside RANSAC, refined by iteratively reweighted least squares whose
//! weights turn the algebraic error into the Sampson error (a fixed point of the reweighting
//! minimises Σ Sampson²).

use super::epipolar::sampson_distance;
use nalgebra::{DMatrix, Matrix3, Vector2, Vector3, SVD};

/// Similarity that moves points to their centroid and scales their mean distance to √2.
fn normaliser(pts: &[Vector2<f64>]) -> Matrix3<f64> {
    let n = pts.len().max(1) as f64;
    let c = pts.iter().sum::<Vector2<f64>>() / n;
    let d = pts.iter().map(|p| (p - c).norm()).sum::<f64>() / n;
    let s = if d > 1e-12 { std::f64::consts::SQRT_2 / d } else { 1.0 };
    Matrix3::new(s, 0.0, -s * c.x, 0.0, s, -s * c.y, 0.0, 0.0, 1.0)
}

/// Weighted normalised 8-point: F with x_bᵀ F x_a = 0, rank 2, unit norm. Needs ≥ 8 pairs.
pub fn eight_point(a: &[Vector2<f64>], b: &[Vector2<f64>], w: Option<&[f64]>) -> Option<Matrix3<f64>> {
    let n = a.len();
    if n < 8 || b.len() != n {
        return None;
    }
    let (ta, tb) = (normaliser(a), normaliser(b));
    let mut m = DMatrix::<f64>::zeros(n, 9);
    for i in 0..n {
        let p = ta * Vector3::new(a[i].x, a[i].y, 1.0);
        let q = tb * Vector3::new(b[i].x, b[i].y, 1.0);
        let wi = w.map_or(1.0, |w| w[i]);
        let row = [q.x * p.x, q.x * p.y, q.x, q.y * p.x, q.y * p.y, q.y, p.x, p.y, 1.0];
        for (k, v) in row.iter().enumerate() {
            m[(i, k)] = wi * v;
        }
    }
    // f = the right singular vector of the smallest singular value (via the 9×9 normal matrix)
    let mtm = m.transpose() * &m;
    let eig = mtm.symmetric_eigen();
    let (imin, _) = eig.eigenvalues.iter().enumerate().min_by(|x, y| x.1.total_cmp(y.1))?;
    let f = eig.eigenvectors.column(imin);
    let fm = Matrix3::new(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8]);
    // rank 2: zero the smallest singular value
    let svd = SVD::new(fm, true, true);
    let (u, vt) = (svd.u?, svd.v_t?);
    let mut s = svd.singular_values;
    let k = (0..3).min_by(|&i, &j| s[i].total_cmp(&s[j]))?;
    s[k] = 0.0;
    let f2 = u * Matrix3::from_diagonal(&s) * vt;
    let f = tb.transpose() * f2 * ta;
    let n = f.norm();
    (n > 1e-15 && f.iter().all(|v| v.is_finite())).then(|| f / n)
}

/// Iteratively reweighted 8-point on the given (inlier) correspondences, minimising Sampson error.
pub fn refine_sampson(f0: &Matrix3<f64>, a: &[Vector2<f64>], b: &[Vector2<f64>], iterations: usize) -> Matrix3<f64> {
    let mut f = *f0;
    let cost = |f: &Matrix3<f64>| a.iter().zip(b).map(|(p, q)| sampson_distance(f, *p, *q).powi(2)).sum::<f64>();
    let mut best = cost(&f);
    for _ in 0..iterations {
        let w: Vec<f64> = a
            .iter()
            .zip(b)
            .map(|(p, q)| {
                let fa = f * Vector3::new(p.x, p.y, 1.0);
                let fb = f.transpose() * Vector3::new(q.x, q.y, 1.0);
                1.0 / (fa.x * fa.x + fa.y * fa.y + fb.x * fb.x + fb.y * fb.y).max(1e-18).sqrt()
            })
            .collect();
        let Some(next) = eight_point(a, b, Some(&w)) else { break };
        let c = cost(&next);
        if c >= best * (1.0 - 1e-9) {
            break;
        }
        best = c;
        f = next;
    }
    f
}

/// RANSAC: minimal 8-point samples drawn deterministically from `seed`, inliers by Sampson distance
/// under `threshold` px, the best model refitted and refined on its inliers. Returns F and the inlier mask.
pub fn ransac_fundamental(
    a: &[Vector2<f64>],
    b: &[Vector2<f64>],
    threshold: f64,
    iterations: usize,
    seed: u64,
) -> Option<(Matrix3<f64>, Vec<bool>)> {
    let n = a.len();
    if n < 8 {
        return None;
    }
    let mut state = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        state
    };
    let mut best: Option<(usize, Matrix3<f64>)> = None;
    for _ in 0..iterations {
        let mut idx: Vec<usize> = Vec::with_capacity(8);
        while idx.len() < 8 {
            let k = (next() % n as u64) as usize;
            if !idx.contains(&k) {
                idx.push(k);
            }
        }
        let (sa, sb): (Vec<_>, Vec<_>) = idx.iter().map(|&k| (a[k], b[k])).unzip();
        let Some(f) = eight_point(&sa, &sb, None) else { continue };
        let count = a.iter().zip(b).filter(|(p, q)| sampson_distance(&f, **p, **q) < threshold).count();
        if best.as_ref().is_none_or(|(c, _)| count > *c) {
            best = Some((count, f));
        }
    }
    let (_, f) = best?;
    let mask: Vec<bool> = a.iter().zip(b).map(|(p, q)| sampson_distance(&f, *p, *q) < threshold).collect();
    let (ia, ib): (Vec<_>, Vec<_>) =
        a.iter().zip(b).zip(&mask).filter(|(_, m)| **m).map(|((p, q), _)| (*p, *q)).unzip();
    let f = eight_point(&ia, &ib, None).map(|f| refine_sampson(&f, &ia, &ib, 10)).unwrap_or(f);
    let mask = a.iter().zip(b).map(|(p, q)| sampson_distance(&f, *p, *q) < threshold).collect();
    Some((f, mask))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{epipolar_distance, fundamental_from_poses};
    use crate::scene::Pose;

    fn look(c: Vector3<f64>) -> Pose {
        crate::geometry::look_at(c, Vector3::new(0.0, 0.0, 1.0), 0.0)
    }

    fn setup(noise: f64, outliers: usize) -> (Matrix3<f64>, Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
        let k = Matrix3::new(800.0, 0.0, 480.0, 0.0, 800.0, 270.0, 0.0, 0.0, 1.0);
        let (pa, pb) = (look(Vector3::new(6.0, 0.0, 1.6)), look(Vector3::new(0.5, 6.5, 1.4)));
        let proj = |p: &Pose, x: Vector3<f64>| {
            let c = k * (p.r * x + p.t);
            Vector2::new(c.x / c.z, c.y / c.z)
        };
        let mut rng = crate::synth::Rng::new(3);
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for _ in 0..200 {
            let x = Vector3::new(rng.range(-2.0, 2.0), rng.range(-2.0, 2.0), rng.range(0.0, 2.0));
            a.push(proj(&pa, x) + Vector2::new(rng.normal(), rng.normal()) * noise);
            b.push(proj(&pb, x) + Vector2::new(rng.normal(), rng.normal()) * noise);
        }
        for i in 0..outliers {
            b[i] = Vector2::new(rng.range(0.0, 960.0), rng.range(0.0, 540.0));
        }
        (fundamental_from_poses(&k, &pa, &k, &pb), a, b)
    }

    #[test]
    fn exact_correspondences_give_the_true_f() {
        let (f_true, a, b) = setup(0.0, 0);
        let f = eight_point(&a, &b, None).unwrap();
        let same = (f - f_true).norm().min((f + f_true).norm());
        assert!(same < 1e-6, "{same}");
        assert!(a.iter().zip(&b).all(|(p, q)| epipolar_distance(&f, *p, *q) < 1e-6));
    }

    #[test]
    fn ransac_survives_outliers_and_refinement_lowers_sampson_error() {
        let (f_true, a, b) = setup(1.0, 50);
        let (f, mask) = ransac_fundamental(&a, &b, 3.0, 300, 7).unwrap();
        let inliers = mask.iter().filter(|m| **m).count();
        assert!(inliers >= 140 && !mask[..50].iter().all(|m| *m), "{inliers}");
        // on the true inliers the estimate is as good as the truth within noise
        let err = |f: &Matrix3<f64>| {
            a[50..].iter().zip(&b[50..]).map(|(p, q)| sampson_distance(f, *p, *q)).sum::<f64>() / 150.0
        };
        assert!(err(&f) < 1.2 * err(&f_true) + 0.05, "{} vs {}", err(&f), err(&f_true));
        let plain = eight_point(&a[50..], &b[50..], None).unwrap();
        let refined = refine_sampson(&plain, &a[50..], &b[50..], 10);
        assert!(err(&refined) <= err(&plain) + 1e-9);
    }
}
