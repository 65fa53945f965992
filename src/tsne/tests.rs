use super::*;
use std::sync::atomic::AtomicBool;
use std::sync::Arc;

fn job() -> Job {
    Job::new(Arc::new(AtomicBool::new(false)), Arc::new(|_, _: &str| {}))
}

/// `clusters` Gaussian blobs (σ = 1) in `d` dimensions with centres ~10σ apart.
pub fn blobs(clusters: usize, per: usize, d: usize, seed: u64) -> (Matrix, Vec<usize>) {
    let mut rng = crate::adapt::mining::Rng::new(seed);
    let mut gauss = || {
        // Box–Muller
        let (u, v) = (rng.unit().max(1e-12), rng.unit());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    };
    let centres: Vec<Vec<f64>> =
        (0..clusters).map(|_| (0..d).map(|_| 10.0 * gauss() / (2.0f64).sqrt()).collect()).collect();
    let mut data = Vec::new();
    let mut labels = Vec::new();
    for (c, centre) in centres.iter().enumerate() {
        for _ in 0..per {
            data.extend(centre.iter().map(|m| (m + gauss()) as f32));
            labels.push(c);
        }
    }
    (Matrix { rows: clusters * per, cols: d, data }, labels)
}

fn sq(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).powi(2)).sum()
}

/// Trustworthiness (Venna & Kaski 2001): 1 − 2/(nk(2n−3k−1)) Σ_i Σ_{j ∈ U_k(i)} (r(i,j) − k),
/// U_k(i) = the embedding's k nearest neighbours of i that are not among its k nearest in the input.
fn trustworthiness(x: &Matrix, y: &[[f64; 2]], k: usize) -> f64 {
    let n = x.rows;
    let rows: Vec<Vec<f64>> =
        (0..n).map(|i| x.data[i * x.cols..(i + 1) * x.cols].iter().map(|v| *v as f64).collect()).collect();
    let mut total = 0.0;
    for i in 0..n {
        let mut input: Vec<(f64, usize)> = (0..n).filter(|&j| j != i).map(|j| (sq(&rows[i], &rows[j]), j)).collect();
        input.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut rank = vec![0usize; n];
        for (r, &(_, j)) in input.iter().enumerate() {
            rank[j] = r + 1;
        }
        let mut emb: Vec<(f64, usize)> = (0..n).filter(|&j| j != i).map(|j| (sq(&y[i], &y[j]), j)).collect();
        emb.sort_by(|a, b| a.0.total_cmp(&b.0));
        for &(_, j) in emb.iter().take(k) {
            if rank[j] > k {
                total += (rank[j] - k) as f64;
            }
        }
    }
    1.0 - 2.0 / (n as f64 * k as f64 * (2.0 * n as f64 - 3.0 * k as f64 - 1.0)) * total
}

#[test]
fn well_separated_clusters_stay_separated() {
    let (x, labels) = blobs(5, 120, 32, 3);
    let e = tsne(&x, &TsneParams::default(), &job()).unwrap();
    assert!(e.kl.is_finite() && e.kl > 0.0 && e.kl < 3.0, "KL {}", e.kl);
    // every point's 10 nearest neighbours in the embedding are from its own cluster
    let n = x.rows;
    let mut same = 0;
    for i in 0..n {
        let mut d: Vec<(f64, usize)> =
            (0..n).filter(|&j| j != i).map(|j| (sq(&e.points[i], &e.points[j]), j)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0));
        same += d.iter().take(10).filter(|(_, j)| labels[*j] == labels[i]).count();
    }
    let preserved = same as f64 / (10 * n) as f64;
    assert!(preserved > 0.99, "10-NN from the same cluster: {preserved:.3}");
    // clusters are apart: each centroid is farther from every other than its points' spread
    let centroid = |c: usize| {
        let pts: Vec<&[f64; 2]> = e.points.iter().zip(&labels).filter(|(_, l)| **l == c).map(|(p, _)| p).collect();
        let m = [
            pts.iter().map(|p| p[0]).sum::<f64>() / pts.len() as f64,
            pts.iter().map(|p| p[1]).sum::<f64>() / pts.len() as f64,
        ];
        let spread = (pts.iter().map(|p| sq(&p[..], &m)).sum::<f64>() / pts.len() as f64).sqrt();
        (m, spread)
    };
    for a in 0..5 {
        for b in 0..a {
            let ((ma, sa), (mb, sb)) = (centroid(a), centroid(b));
            assert!(sq(&ma, &mb).sqrt() > 2.0 * (sa + sb), "clusters {a} and {b} touch");
        }
    }
    let t = trustworthiness(&x, &e.points, 10);
    assert!(t > 0.95, "trustworthiness {t:.3}");
}

#[test]
fn the_same_seed_gives_the_same_embedding_and_bad_input_is_refused() {
    let (x, _) = blobs(3, 40, 8, 9);
    let p = TsneParams { iterations: 100, exaggeration_iterations: 50, perplexity: 10.0, ..Default::default() };
    let a = tsne(&x, &p, &job()).unwrap();
    let b = tsne(&x, &p, &job()).unwrap();
    assert_eq!(a.points, b.points);
    let small = Matrix { rows: 20, cols: 8, data: x.data[..160].to_vec() };
    assert!(matches!(tsne(&small, &p, &job()), Err(TsneError::TooFewPoints { .. })));
    let mut nan = x.clone();
    nan.data[8 * 7 + 3] = f32::NAN;
    assert!(matches!(tsne(&nan, &p, &job()), Err(TsneError::NotFinite { row: 7 })));
    let cancelled = Job::new(Arc::new(AtomicBool::new(true)), Arc::new(|_, _: &str| {}));
    assert!(matches!(tsne(&x, &p, &cancelled), Err(TsneError::Cancelled(_))));
}
