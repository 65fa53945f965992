//! Barnes-Hut t-SNE (van der Maaten, "Accelerating t-SNE using Tree-Based Algorithms", JMLR 2014):
//! sparse input similarities over the 3·perplexity nearest neighbours, repulsion through a
//! quadtree, gradient descent with momentum and per-parameter gains, early exaggeration. The
//! schedule follows openTSNE's defaults (PCA initialisation scaled to σ = 1e-4, 250 iterations at
//! exaggeration 12 with momentum 0.5, then 500 at momentum 0.8, learning rate max(200, N/12)).
//! The gradient runs in parallel over points (rayon).

mod affinities;
mod quadtree;

pub use affinities::{joint, SparseP};
pub use quadtree::QuadTree;

use crate::io::npy::Matrix;
use crate::job::{Cancelled, Job};
use rayon::prelude::*;

#[derive(Debug, Clone, serde::Serialize)]
pub struct TsneParams {
    pub perplexity: f64,
    pub theta: f64,
    pub early_exaggeration: f64,
    pub exaggeration_iterations: usize,
    pub iterations: usize,
    /// `None`: max(200, N / early_exaggeration).
    pub learning_rate: Option<f64>,
    pub seed: u64,
}

impl Default for TsneParams {
    fn default() -> Self {
        TsneParams {
            perplexity: 30.0,
            theta: 0.5,
            early_exaggeration: 12.0,
            exaggeration_iterations: 250,
            iterations: 500,
            learning_rate: None,
            seed: 1,
        }
    }
}

#[derive(Debug, Clone)]
pub struct Embedding {
    pub points: Vec<[f64; 2]>,
    /// KL(P‖Q) at the end (Z from the Barnes-Hut sums).
    pub kl: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum TsneError {
    #[error("t-SNE needs at least {needed} points for perplexity {perplexity} (3·perplexity + 1); got {got}")]
    TooFewPoints { needed: usize, got: usize, perplexity: f64 },
    #[error("row {row} has a value that is not finite")]
    NotFinite { row: usize },
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
}

/// Embeds the rows of `x` in 2-D.
pub fn tsne(x: &Matrix, p: &TsneParams, job: &Job) -> Result<Embedding, TsneError> {
    let n = x.rows;
    let k = (3.0 * p.perplexity).ceil() as usize;
    if n < k + 1 || p.perplexity < 1.0 {
        return Err(TsneError::TooFewPoints { needed: k + 1, got: n, perplexity: p.perplexity });
    }
    if let Some(i) = x.data.iter().position(|v| !v.is_finite()) {
        return Err(TsneError::NotFinite { row: i / x.cols.max(1) });
    }
    job.progress(0.0, "nearest neighbours");
    let neighbours = crate::cluster::rcc::knn(x, k);
    job.check()?;
    job.progress(0.1, "similarities");
    let pm = joint(&neighbours, p.perplexity);
    let mut y = pca_init(x, p.seed);
    let lr = p.learning_rate.unwrap_or((n as f64 / p.early_exaggeration).max(200.0));
    let mut update = vec![[0.0f64; 2]; n];
    let mut gains = vec![[1.0f64; 2]; n];
    let total = p.exaggeration_iterations + p.iterations;
    for it in 0..total {
        let early = it < p.exaggeration_iterations;
        let (exaggeration, momentum) = if early { (p.early_exaggeration, 0.5) } else { (1.0, 0.8) };
        let grad = gradient(&pm, &y, p.theta, exaggeration);
        for i in 0..n {
            for d in 0..2 {
                let g = grad[i][d];
                gains[i][d] = if (g > 0.0) != (update[i][d] > 0.0) { gains[i][d] + 0.2 } else { gains[i][d] * 0.8 };
                gains[i][d] = gains[i][d].max(0.01);
                update[i][d] = momentum * update[i][d] - lr * gains[i][d] * g;
                y[i][d] += update[i][d];
            }
        }
        centre(&mut y);
        if it % 10 == 0 {
            job.check()?;
            job.progress(0.1 + 0.9 * it as f64 / total as f64, if early { "early exaggeration" } else { "optimising" });
        }
    }
    let kl = kl_divergence(&pm, &y, p.theta);
    job.progress(1.0, "done");
    Ok(Embedding { points: y, kl })
}

/// dC/dy_i = 4 (α Σ_j p_ij q_ij Z (y_i − y_j) − Σ_j q_ij² Z (y_i − y_j) / Z).
fn gradient(pm: &SparseP, y: &[[f64; 2]], theta: f64, exaggeration: f64) -> Vec<[f64; 2]> {
    let tree = QuadTree::build(y);
    let rep: Vec<([f64; 2], f64)> = (0..y.len()).into_par_iter().map(|i| tree.repulsion(i, theta)).collect();
    let z: f64 = rep.iter().map(|r| r.1).sum::<f64>().max(f64::MIN_POSITIVE);
    (0..y.len())
        .into_par_iter()
        .map(|i| {
            let mut a = [0.0; 2];
            for (j, pij) in pm.row(i) {
                let (dx, dy) = (y[i][0] - y[j][0], y[i][1] - y[j][1]);
                let q = 1.0 / (1.0 + dx * dx + dy * dy);
                a[0] += pij * q * dx;
                a[1] += pij * q * dy;
            }
            let (f, _) = rep[i];
            [4.0 * (exaggeration * a[0] - f[0] / z), 4.0 * (exaggeration * a[1] - f[1] / z)]
        })
        .collect()
}

/// KL(P‖Q) = Σ p log(p / q), q_ij = (1 + d²)⁻¹ / Z.
pub fn kl_divergence(pm: &SparseP, y: &[[f64; 2]], theta: f64) -> f64 {
    let tree = QuadTree::build(y);
    let z: f64 = (0..y.len()).into_par_iter().map(|i| tree.repulsion(i, theta).1).sum::<f64>();
    (0..y.len())
        .into_par_iter()
        .map(|i| {
            pm.row(i)
                .filter(|e| e.1 > 0.0)
                .map(|(j, pij)| {
                    let (dx, dy) = (y[i][0] - y[j][0], y[i][1] - y[j][1]);
                    let q = 1.0 / (1.0 + dx * dx + dy * dy) / z;
                    pij * (pij / q.max(f64::MIN_POSITIVE)).ln()
                })
                .sum::<f64>()
        })
        .sum()
}

fn centre(y: &mut [[f64; 2]]) {
    let n = y.len().max(1) as f64;
    let m = [y.iter().map(|p| p[0]).sum::<f64>() / n, y.iter().map(|p| p[1]).sum::<f64>() / n];
    for p in y {
        p[0] -= m[0];
        p[1] -= m[1];
    }
}

/// The first two principal components, scaled so that the first has σ = 1e-4 (openTSNE's
/// initialisation: global structure from the data, not from chance). Power iteration on the
/// covariance, from a seeded start.
fn pca_init(x: &Matrix, seed: u64) -> Vec<[f64; 2]> {
    let (n, d) = (x.rows, x.cols);
    let mean: Vec<f64> = (0..d).map(|j| (0..n).map(|i| x.data[i * d + j] as f64).sum::<f64>() / n as f64).collect();
    // covariance, d×d
    let cov: Vec<f64> = (0..d)
        .into_par_iter()
        .flat_map_iter(|a| {
            let mean = &mean;
            (0..d).map(move |b| {
                (0..n).map(|i| (x.data[i * d + a] as f64 - mean[a]) * (x.data[i * d + b] as f64 - mean[b])).sum::<f64>()
                    / n as f64
            })
        })
        .collect();
    let mut rng = crate::adapt::mining::Rng::new(seed);
    let mut comps: Vec<Vec<f64>> = Vec::new();
    for _ in 0..2 {
        let mut v: Vec<f64> = (0..d).map(|_| rng.unit() - 0.5).collect();
        for _ in 0..200 {
            let mut w: Vec<f64> = (0..d).map(|a| (0..d).map(|b| cov[a * d + b] * v[b]).sum()).collect();
            for c in &comps {
                let dot: f64 = w.iter().zip(c).map(|(p, q)| p * q).sum();
                w.iter_mut().zip(c).for_each(|(p, q)| *p -= dot * q);
            }
            let norm = w.iter().map(|p| p * p).sum::<f64>().sqrt();
            if norm < 1e-300 {
                break;
            }
            v = w.into_iter().map(|p| p / norm).collect();
        }
        comps.push(v);
    }
    let mut y: Vec<[f64; 2]> = (0..n)
        .map(|i| {
            let row = |c: &Vec<f64>| (0..d).map(|j| (x.data[i * d + j] as f64 - mean[j]) * c[j]).sum::<f64>();
            [row(&comps[0]), row(&comps[1])]
        })
        .collect();
    let sd = (y.iter().map(|p| p[0] * p[0]).sum::<f64>() / n as f64).sqrt();
    let s = if sd > 0.0 { 1e-4 / sd } else { 1.0 };
    for p in &mut y {
        p[0] *= s;
        p[1] *= s;
    }
    y
}

#[cfg(test)]
mod tests;
