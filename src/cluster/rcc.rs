//! Robust Continuous Clustering (Shah & Koltun, PNAS 2017), as their reference implementation
//! defines it: a mutual-kNN graph plus the minimum spanning tree of the kNN graph (so it stays
//! connected), edge weights w_pq = mean degree / √(deg_p·deg_q), the Geman–McClure penalty with
//! line processes l_pq = (μ / (μ + ‖u_p − u_q‖²))², μ from 3·max edge² halved every 4 iterations
//! until it falls below δ (the mean of the shortest 1 % of squared edges), λ = ‖X‖₂ / λ_max(L), and
//! each step a sparse linear solve (I + λ L(w·l)) U = X — here faer's sparse Cholesky (the graph's
//! pattern analysed once, all columns solved at once), with Jacobi-preconditioned conjugate
//! gradients as the fallback. Clusters are the connected components of the edges whose
//! representatives ended closer than √δ.

use crate::io::npy::Matrix;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

#[derive(Debug, Clone, serde::Serialize)]
pub struct RccParams {
    pub k: usize,
    pub max_iterations: usize,
    pub cg_tolerance: f64,
    pub cg_max_iterations: usize,
}

impl Default for RccParams {
    fn default() -> Self {
        RccParams { k: 10, max_iterations: 100, cg_tolerance: 1e-5, cg_max_iterations: 200 }
    }
}

#[derive(Debug, Clone)]
pub struct RccResult {
    pub labels: Vec<usize>,
    pub clusters: usize,
    pub iterations: usize,
    pub edges: usize,
}

/// The k nearest neighbours (squared Euclidean) of every row, by blocked matrix products (float32
/// products, as the data are float32; distances assembled in float64).
pub fn knn(x: &Matrix, k: usize) -> Vec<Vec<(usize, f64)>> {
    let (n, d) = (x.rows, x.cols);
    let xm = Mat::<f32>::from_fn(n, d, |i, j| x.data[i * d + j]);
    let norms: Vec<f64> = (0..n).map(|i| x.row(i).iter().map(|v| (*v as f64) * (*v as f64)).sum()).collect();
    let block = 1024;
    let mut out = Vec::with_capacity(n);
    for start in (0..n).step_by(block) {
        let rows = block.min(n - start);
        let a = xm.subrows(start, rows);
        // n × rows, so that one query's products are one contiguous column
        let mut g = Mat::<f32>::zeros(n, rows);
        matmul(g.as_mut(), Accum::Replace, xm.as_ref(), a.transpose(), 1.0f32, Par::rayon(0));
        let part: Vec<Vec<(usize, f64)>> = (0..rows)
            .into_par_iter()
            .map(|r| {
                let i = start + r;
                let dots = g.col_as_slice(r);
                let mut best: Vec<(usize, f64)> = Vec::with_capacity(k + 1);
                for j in 0..n {
                    if j == i {
                        continue;
                    }
                    let dist = (norms[i] + norms[j] - 2.0 * dots[j] as f64).max(0.0);
                    if best.len() < k || dist < best[best.len() - 1].1 {
                        let at = best.partition_point(|e| e.1 <= dist);
                        best.insert(at, (j, dist));
                        best.truncate(k);
                    }
                }
                best
            })
            .collect();
        out.extend(part);
    }
    out
}

fn find(parent: &mut [usize], mut i: usize) -> usize {
    while parent[i] != i {
        parent[i] = parent[parent[i]];
        i = parent[i];
    }
    i
}

/// Mutual-kNN edges ∪ the minimum spanning tree (forest) of the kNN graph, as (p, q, ‖x_p − x_q‖²).
pub fn rcc_graph(neighbours: &[Vec<(usize, f64)>]) -> Vec<(usize, usize, f64)> {
    let n = neighbours.len();
    let is_nb = |i: usize, j: usize| neighbours[i].iter().any(|e| e.0 == j);
    let mut all: Vec<(usize, usize, f64)> = Vec::new();
    for (i, nb) in neighbours.iter().enumerate() {
        for &(j, d) in nb {
            all.push((i.min(j), i.max(j), d));
        }
    }
    all.sort_by_key(|e| (e.0, e.1));
    all.dedup_by(|a, b| a.0 == b.0 && a.1 == b.1);
    let mut edges: Vec<(usize, usize, f64)> =
        all.iter().copied().filter(|&(i, j, _)| is_nb(i, j) && is_nb(j, i)).collect();
    // Kruskal on the kNN graph
    let mut by_len = all.clone();
    by_len.sort_by(|a, b| a.2.total_cmp(&b.2));
    let mut parent: Vec<usize> = (0..n).collect();
    for (i, j, d) in by_len {
        let (ri, rj) = (find(&mut parent, i), find(&mut parent, j));
        if ri != rj {
            parent[ri] = rj;
            if !(is_nb(i, j) && is_nb(j, i)) {
                edges.push((i, j, d));
            }
        }
    }
    edges
}

/// y = (I + λ L) x for the weighted Laplacian given as edge list (p, q, weight).
fn apply(edges: &[(usize, usize, f64)], diag: &[f64], x: &[f64], d: usize, y: &mut [f64]) {
    y.par_chunks_mut(d).enumerate().for_each(|(i, row)| {
        for c in 0..d {
            row[c] = diag[i] * x[i * d + c];
        }
    });
    // off-diagonal: −λw between p and q (sequential scatter; edges are few per node)
    for &(p, q, w) in edges {
        for c in 0..d {
            y[p * d + c] -= w * x[q * d + c];
            y[q * d + c] -= w * x[p * d + c];
        }
    }
}

/// Solves (I + L) U = X (L given by `edges` with λ folded into the weights) by Jacobi PCG per column.
fn solve(edges: &[(usize, usize, f64)], n: usize, d: usize, x: &[f64], u: &mut [f64], p: &RccParams) {
    let mut diag = vec![1.0; n];
    for &(a, b, w) in edges {
        diag[a] += w;
        diag[b] += w;
    }
    let mut ax = vec![0.0; n * d];
    apply(edges, &diag, u, d, &mut ax);
    let mut r: Vec<f64> = x.iter().zip(&ax).map(|(a, b)| a - b).collect();
    let mut z: Vec<f64> = r.iter().enumerate().map(|(k, v)| v / diag[k / d]).collect();
    let mut dir = z.clone();
    let col_dot = |a: &[f64], b: &[f64]| -> Vec<f64> {
        let mut s = vec![0.0; d];
        for (k, (x, y)) in a.iter().zip(b).enumerate() {
            s[k % d] += x * y;
        }
        s
    };
    let mut rz = col_dot(&r, &z);
    let b_norm: Vec<f64> = col_dot(x, x).iter().map(|v| v.sqrt().max(1e-30)).collect();
    let mut q = vec![0.0; n * d];
    for _ in 0..p.cg_max_iterations {
        let res = col_dot(&r, &r);
        if res.iter().zip(&b_norm).all(|(r, b)| r.sqrt() / b < p.cg_tolerance) {
            break;
        }
        apply(edges, &diag, &dir, d, &mut q);
        let pq = col_dot(&dir, &q);
        let alpha: Vec<f64> = rz.iter().zip(&pq).map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 }).collect();
        for k in 0..n * d {
            u[k] += alpha[k % d] * dir[k];
            r[k] -= alpha[k % d] * q[k];
        }
        for k in 0..n * d {
            z[k] = r[k] / diag[k / d];
        }
        let rz_new = col_dot(&r, &z);
        let beta: Vec<f64> = rz_new.iter().zip(&rz).map(|(a, b)| if *b > 0.0 { a / b } else { 0.0 }).collect();
        for k in 0..n * d {
            dir[k] = z[k] + beta[k % d] * dir[k];
        }
        rz = rz_new;
    }
}

/// (I + L) U = X by sparse Cholesky (faer): the graph's pattern and its ordering analysed once,
/// a numeric factorisation per iteration (the weights change), all columns solved at once.
struct Direct {
    pattern: faer::sparse::SymbolicSparseColMat<usize>,
    symbolic: faer::sparse::linalg::solvers::SymbolicLlt<usize>,
    /// Slot of each edge's off-diagonal entry and of each node's diagonal.
    edge_slot: Vec<usize>,
    diag_slot: Vec<usize>,
}

impl Direct {
    fn new(graph: &[(usize, usize, f64)], n: usize) -> Option<Direct> {
        let mut pairs: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect(); // (column, row), upper
        pairs.extend(graph.iter().map(|&(a, b, _)| (a.max(b), a.min(b))));
        pairs.sort_unstable();
        pairs.dedup();
        let mut col_ptr = vec![0usize; n + 1];
        for &(c, _) in &pairs {
            col_ptr[c + 1] += 1;
        }
        for i in 0..n {
            col_ptr[i + 1] += col_ptr[i];
        }
        let row_idx: Vec<usize> = pairs.iter().map(|p| p.1).collect();
        let find = |row: usize, col: usize| {
            col_ptr[col] + row_idx[col_ptr[col]..col_ptr[col + 1]].binary_search(&row).expect("in the pattern")
        };
        let edge_slot = graph.iter().map(|&(a, b, _)| find(a.min(b), a.max(b))).collect();
        let diag_slot = (0..n).map(|i| find(i, i)).collect();
        let pattern = faer::sparse::SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx);
        let symbolic = faer::sparse::linalg::solvers::SymbolicLlt::try_new(pattern.as_ref(), faer::Side::Upper).ok()?;
        Some(Direct { pattern, symbolic, edge_slot, diag_slot })
    }

    /// `weighted`: the graph's edges in their order, each with λ·w·l. False when the factorisation fails.
    fn solve(&self, weighted: &[(usize, usize, f64)], n: usize, d: usize, x: &[f64], u: &mut [f64]) -> bool {
        use faer::linalg::solvers::Solve;
        let mut vals = vec![0.0; self.pattern.row_idx().len()];
        for &s in &self.diag_slot {
            vals[s] = 1.0;
        }
        // −w off the diagonal, the degree term Σ w at both ends
        for (&slot, &(a, b, w)) in self.edge_slot.iter().zip(weighted) {
            vals[slot] -= w;
            vals[self.diag_slot[a]] += w;
            vals[self.diag_slot[b]] += w;
        }
        let mat = faer::sparse::SparseColMatRef::new(self.pattern.as_ref(), &vals);
        let Ok(llt) =
            faer::sparse::linalg::solvers::Llt::try_new_with_symbolic(self.symbolic.clone(), mat, faer::Side::Upper)
        else {
            return false;
        };
        let mut rhs = Mat::<f64>::from_fn(n, d, |i, j| x[i * d + j]);
        llt.solve_in_place(rhs.as_mut());
        for i in 0..n {
            for j in 0..d {
                u[i * d + j] = rhs[(i, j)];
            }
        }
        u.iter().all(|v| v.is_finite())
    }
}

/// Largest eigenvalue of the weighted Laplacian (power iteration).
fn laplacian_max_eigen(edges: &[(usize, usize, f64)], n: usize) -> f64 {
    let mut v: Vec<f64> = (0..n).map(|i| ((i * 7919 % 104729) as f64 / 104729.0) - 0.5).collect();
    let mut lambda = 0.0;
    for _ in 0..60 {
        let mut y = vec![0.0; n];
        for &(p, q, w) in edges {
            let diff = v[p] - v[q];
            y[p] += w * diff;
            y[q] -= w * diff;
        }
        let norm = y.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm < 1e-30 {
            return 0.0;
        }
        lambda = norm / v.iter().map(|a| a * a).sum::<f64>().sqrt();
        v = y.into_iter().map(|a| a / norm).collect();
    }
    lambda
}

/// Spectral norm of X (power iteration on XᵀX).
fn spectral_norm(x: &Matrix) -> f64 {
    let (n, d) = (x.rows, x.cols);
    let mut v = vec![1.0 / (d as f64).sqrt(); d];
    let mut s = 0.0;
    for _ in 0..40 {
        let xv: Vec<f64> = (0..n).map(|i| (0..d).map(|j| x.data[i * d + j] as f64 * v[j]).sum()).collect();
        let mut w = vec![0.0; d];
        for i in 0..n {
            for j in 0..d {
                w[j] += x.data[i * d + j] as f64 * xv[i];
            }
        }
        let norm = w.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm < 1e-30 {
            return 0.0;
        }
        s = norm.sqrt();
        v = w.into_iter().map(|a| a / norm).collect();
    }
    s
}

pub fn rcc(x: &Matrix, p: &RccParams) -> RccResult {
    let n = x.rows;
    let graph = rcc_graph(&knn(x, p.k.min(n.saturating_sub(1)).max(1)));
    rcc_on_graph(x, &graph, p)
}

/// RCC on a given graph (p, q, ‖x_p − x_q‖²).
pub fn rcc_on_graph(x: &Matrix, graph: &[(usize, usize, f64)], p: &RccParams) -> RccResult {
    let (n, d) = (x.rows, x.cols);
    let mut degree = vec![0usize; n];
    for &(a, b, _) in graph {
        degree[a] += 1;
        degree[b] += 1;
    }
    let mean_deg = degree.iter().sum::<usize>() as f64 / n.max(1) as f64;
    let w: Vec<f64> =
        graph.iter().map(|&(a, b, _)| mean_deg / ((degree[a] * degree[b]) as f64).sqrt().max(1e-12)).collect();
    let mut sq: Vec<f64> = graph.iter().map(|e| e.2).collect();
    sq.sort_by(f64::total_cmp);
    let m = (sq.len() / 100).max(1).min(sq.len());
    let delta = if sq.is_empty() { 0.0 } else { sq[..m].iter().sum::<f64>() / m as f64 };
    let mut mu = 3.0 * sq.last().copied().unwrap_or(0.0);
    let xi = spectral_norm(x);
    let xs: Vec<f64> = x.data.iter().map(|v| *v as f64).collect();
    let mut u = xs.clone();
    let lambda_of = |l: &[f64]| {
        let wl: Vec<(usize, usize, f64)> =
            graph.iter().zip(w.iter().zip(l)).map(|(e, (w, l))| (e.0, e.1, w * l)).collect();
        xi / laplacian_max_eigen(&wl, n).max(1e-12)
    };
    let mut lambda = lambda_of(&vec![1.0; graph.len()]);
    // a direct solve when the factor fits (kNN graphs are sparse enough), else CG
    let direct = Direct::new(graph, n);
    let mut iterations = 0;
    for it in 0..p.max_iterations {
        iterations = it + 1;
        let l: Vec<f64> = graph
            .iter()
            .map(|&(a, b, _)| {
                let r2: f64 = (0..d).map(|c| (u[a * d + c] - u[b * d + c]).powi(2)).sum();
                (mu / (mu + r2)).powi(2)
            })
            .collect();
        let weighted: Vec<(usize, usize, f64)> =
            graph.iter().zip(w.iter().zip(&l)).map(|(e, (w, l))| (e.0, e.1, lambda * w * l)).collect();
        let before = u.clone();
        if !direct.as_ref().is_some_and(|s| s.solve(&weighted, n, d, &xs, &mut u)) {
            u.clone_from(&before);
            solve(&weighted, n, d, &xs, &mut u, p);
        }
        if it % 4 == 3 && mu >= delta {
            mu /= 2.0;
            lambda = lambda_of(&l);
        }
        let change = u.iter().zip(&before).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt()
            / xs.iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-30);
        if mu < delta && change < 1e-4 {
            break;
        }
    }
    // components of the edges whose representatives met
    let mut parent: Vec<usize> = (0..n).collect();
    for &(a, b, _) in graph {
        let r2: f64 = (0..d).map(|c| (u[a * d + c] - u[b * d + c]).powi(2)).sum();
        if r2 < delta {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            if ra != rb {
                parent[ra] = rb;
            }
        }
    }
    let mut ids = std::collections::HashMap::new();
    let labels: Vec<usize> = (0..n)
        .map(|i| {
            let r = find(&mut parent, i);
            let k = ids.len();
            *ids.entry(r).or_insert(k)
        })
        .collect();
    RccResult { clusters: ids.len(), labels, iterations, edges: graph.len() }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn separated_blobs_are_found_without_knowing_their_number() {
        let mut rng = crate::synth::Rng::new(9);
        let (k, per, d) = (5, 60, 16);
        let centres: Vec<Vec<f64>> = (0..k).map(|_| (0..d).map(|_| rng.normal() * 6.0).collect()).collect();
        let mut data = Vec::new();
        let mut truth = Vec::new();
        for (c, centre) in centres.iter().enumerate() {
            for _ in 0..per {
                data.extend(centre.iter().map(|m| (m + rng.normal() * 0.5) as f32));
                truth.push(c as i64);
            }
        }
        let x = Matrix { rows: k * per, cols: d, data };
        let r = rcc(&x, &RccParams::default());
        let labels: Vec<i64> = r.labels.iter().map(|l| *l as i64).collect();
        let ari = crate::eval::adjusted_rand_index(&labels, &truth);
        assert!(ari > 0.95, "ARI {ari}, {} clusters", r.clusters);
        assert!(r.clusters >= k && r.clusters <= k + 3, "{} clusters", r.clusters);
    }
}
