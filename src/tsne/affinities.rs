//! Input similarities of t-SNE: each point's Gaussian over its 3·perplexity nearest neighbours,
//! its width found by bisection so the entropy matches the perplexity, then symmetrised
//! (P = (P_{j|i} + P_{i|j}) / 2N), stored as sparse rows (van der Maaten 2014, §2–3).

use rayon::prelude::*;

/// A sparse symmetric matrix by rows.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseP {
    /// Row i is `cols[start[i]..start[i + 1]]` with `vals` alike.
    pub start: Vec<usize>,
    pub cols: Vec<u32>,
    pub vals: Vec<f64>,
}

impl SparseP {
    pub fn row(&self, i: usize) -> impl Iterator<Item = (usize, f64)> + '_ {
        (self.start[i]..self.start[i + 1]).map(move |k| (self.cols[k] as usize, self.vals[k]))
    }
}

/// The conditional P_{.|i} over `neighbours` (squared distances) with perplexity `u`.
pub fn conditional(neighbours: &[(usize, f64)], u: f64) -> Vec<f64> {
    let target = u.ln();
    let d: Vec<f64> = neighbours.iter().map(|n| n.1).collect();
    // distances relative to the nearest keep exp() in range; it cancels in the normalisation
    let d0 = d.iter().cloned().fold(f64::INFINITY, f64::min);
    let (mut lo, mut hi, mut beta) = (0.0f64, f64::INFINITY, 1.0f64);
    let mut p = vec![0.0; d.len()];
    for _ in 0..200 {
        let mut sum = 0.0;
        for (pj, &dj) in p.iter_mut().zip(&d) {
            *pj = (-(dj - d0) * beta).exp();
            sum += *pj;
        }
        let sum = sum.max(f64::MIN_POSITIVE);
        // H = log Σ + β Σ p d / Σ  (natural log)
        let h = sum.ln() + beta * p.iter().zip(&d).map(|(pj, dj)| pj * (dj - d0)).sum::<f64>() / sum;
        for pj in p.iter_mut() {
            *pj /= sum;
        }
        if (h - target).abs() < 1e-5 {
            break;
        }
        if h > target {
            lo = beta;
            beta = if hi.is_finite() { (beta + hi) / 2.0 } else { beta * 2.0 };
        } else {
            hi = beta;
            beta = (beta + lo) / 2.0;
        }
    }
    p
}

/// P from every point's neighbours.
pub fn joint(neighbours: &[Vec<(usize, f64)>], perplexity: f64) -> SparseP {
    let n = neighbours.len();
    let rows: Vec<Vec<f64>> = neighbours.par_iter().map(|nb| conditional(nb, perplexity)).collect();
    let mut triplets: Vec<(u32, u32, f64)> = Vec::with_capacity(2 * n * neighbours.first().map_or(0, Vec::len));
    for (i, (nb, p)) in neighbours.iter().zip(&rows).enumerate() {
        for (&(j, _), &v) in nb.iter().zip(p) {
            triplets.push((i as u32, j as u32, v));
            triplets.push((j as u32, i as u32, v));
        }
    }
    triplets.par_sort_unstable_by_key(|t| (t.0, t.1));
    let mut start = vec![0usize; n + 1];
    let mut cols = Vec::with_capacity(triplets.len());
    let mut vals: Vec<f64> = Vec::with_capacity(triplets.len());
    let scale = 1.0 / (2.0 * n as f64);
    let mut k = 0;
    while k < triplets.len() {
        let (i, j) = (triplets[k].0, triplets[k].1);
        let mut v = 0.0;
        while k < triplets.len() && triplets[k].0 == i && triplets[k].1 == j {
            v += triplets[k].2;
            k += 1;
        }
        cols.push(j);
        vals.push(v * scale);
        start[i as usize + 1] = cols.len();
    }
    for i in 1..=n {
        start[i] = start[i].max(start[i - 1]);
    }
    SparseP { start, cols, vals }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bisection_reaches_the_perplexity() {
        let nb: Vec<(usize, f64)> = (0..90).map(|j| (j, (j as f64 * 0.37).powi(2) + 1.0)).collect();
        let p = conditional(&nb, 30.0);
        let h: f64 = -p.iter().filter(|x| **x > 0.0).map(|x| x * x.ln()).sum::<f64>();
        assert!((h.exp() - 30.0).abs() < 0.01, "perplexity {}", h.exp());
        assert!((p.iter().sum::<f64>() - 1.0).abs() < 1e-9);
        assert!(p.windows(2).all(|w| w[0] >= w[1]), "nearer neighbours weigh more");
    }

    #[test]
    fn the_joint_is_symmetric_and_sums_to_one() {
        let nb = vec![vec![(1, 1.0), (2, 4.0)], vec![(0, 1.0), (2, 1.0)], vec![(1, 1.0), (0, 4.0)]];
        let p = joint(&nb, 1.5);
        let at = |i: usize, j: usize| p.row(i).find(|e| e.0 == j).map_or(0.0, |e| e.1);
        let total: f64 = (0..3).map(|i| p.row(i).map(|e| e.1).sum::<f64>()).sum();
        assert!((total - 1.0).abs() < 1e-12);
        for i in 0..3 {
            for j in 0..3 {
                assert!((at(i, j) - at(j, i)).abs() < 1e-15);
            }
        }
    }
}
