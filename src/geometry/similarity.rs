//! The similarity (scale, rotation, translation) that best maps one point set onto another in
//! the least-squares sense — Umeyama, "Least-squares estimation of transformation parameters
//! between two point patterns", PAMI 1991 — for comparing a reconstruction known up to a
//! similarity (self-calibration) with the truth.

use nalgebra::{Matrix3, Vector3};

/// `(s, R, t)` minimising Σ |dst − (s R src + t)|²; `None` with fewer than three points or a
/// degenerate (collinear) set.
pub fn similarity_fit(src: &[Vector3<f64>], dst: &[Vector3<f64>]) -> Option<(f64, Matrix3<f64>, Vector3<f64>)> {
    let n = src.len();
    if n < 3 || dst.len() != n {
        return None;
    }
    let ms = src.iter().sum::<Vector3<f64>>() / n as f64;
    let md = dst.iter().sum::<Vector3<f64>>() / n as f64;
    let var_s = src.iter().map(|p| (p - ms).norm_squared()).sum::<f64>() / n as f64;
    let mut cov = Matrix3::zeros();
    for (a, b) in src.iter().zip(dst) {
        cov += (b - md) * (a - ms).transpose();
    }
    cov /= n as f64;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut d = Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let sv = svd.singular_values;
    // the smallest two singular values vanish for collinear points: the rotation is undetermined
    let mut sorted = [sv[0], sv[1], sv[2]];
    sorted.sort_by(|a, b| b.total_cmp(a));
    if var_s <= 0.0 || sorted[1] <= 1e-12 * sorted[0].max(1e-300) {
        return None;
    }
    let r = u * d * v_t;
    let s = (sv[0] * d[(0, 0)] + sv[1] * d[(1, 1)] + sv[2] * d[(2, 2)]) / var_s;
    Some((s, r, md - s * r * ms))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rodrigues_to_matrix;

    #[test]
    fn recovers_a_known_similarity() {
        let r = rodrigues_to_matrix(Vector3::new(0.3, -1.2, 0.4));
        let src: Vec<Vector3<f64>> =
            (0..7).map(|i| Vector3::new(i as f64, (i * i) as f64 * 0.3, (i as f64).sin())).collect();
        let dst: Vec<Vector3<f64>> = src.iter().map(|p| 2.5 * (r * p) + Vector3::new(1.0, -4.0, 0.5)).collect();
        let (s, rr, t) = similarity_fit(&src, &dst).expect("fit");
        assert!((s - 2.5).abs() < 1e-9 && (rr - r).norm() < 1e-9 && (t - Vector3::new(1.0, -4.0, 0.5)).norm() < 1e-9);
        let line: Vec<Vector3<f64>> = (0..5).map(|i| Vector3::new(i as f64, 0.0, 0.0)).collect();
        assert!(similarity_fit(&line, &line).is_none());
    }
}
