//! Robust Continuous Clustering (Shah & Koltun, PNAS 2017), as their reference implementation
//! defines it: a mutual-kNN graph plus the minimum spanning tree of the kNN graph (so it stays
//! connected), edge weights w_pq = mean degree / √(deg_p·deg_q), the Geman–McClure penalty with
//! line processes l_pq = (μ / (μ + ‖u_p − u_q‖²))², μ from 3·max edge² halved every 4 iterations
//! until it falls below δ (the mean of the shortest 1 % of squared edges), λ = ‖X‖₂ / λ_max(L), and
//! each step a sparse linear solve (I + λ L(w·l)) U = X — here a sparse Cholesky factor (faer's
//! AMD ordering and symbolic analysis once, its numeric factorisation per step) with the
//! triangular solves on column panels of the right-hand sides, in elimination order throughout;
//! Jacobi-preconditioned conjugate gradients as the fallback. Clusters are the connected components of the edges whose
//! representatives ended closer than √δ.

pub use super::knn::knn;
use super::wide::wide_fn;
use crate::io::npy::Matrix;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::matmul::matmul;
use faer::sparse::linalg::{amd, cholesky::simplicial};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Accum, Mat, Par};
use rayon::prelude::*;

#[derive(Debug, Clone, serde::Serialize)]
pub struct RccParams {
    pub k: usize,
    pub max_iterations: usize,
    pub cg_tolerance: f64,
    pub cg_max_iterations: usize,
    /// δ given instead of the reference's rule (the mean of the shortest 1 % of squared edges),
    /// for graphs whose shortest edges join near-duplicates (consecutive frames of one tracklet).
    pub delta: Option<f64>,
}

impl Default for RccParams {
    fn default() -> Self {
        RccParams { k: 10, max_iterations: 100, cg_tolerance: 1e-5, cg_max_iterations: 200, delta: None }
    }
}

#[derive(Debug, Clone)]
pub struct RccResult {
    pub labels: Vec<usize>,
    pub clusters: usize,
    pub iterations: usize,
    pub edges: usize,
    /// Wall time (s) of the kNN graph (0 when the graph was given) and of the iterations.
    pub graph_s: f64,
    pub iterations_s: f64,
    /// The representatives U, row-major n × d in the input's row order.
    pub representatives: Vec<f64>,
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

/// The step by conjugate gradients from `u` (row-major `x`), when the direct solve is not possible.
fn cg_step(
    weighted: &[(usize, usize, f64)],
    graph: &[(usize, usize, f64)],
    x: &[f64],
    u: &Panels,
    p: &RccParams,
) -> Step {
    let n = u.0.first().map_or(0, |p| p.len());
    let d = x.len() / n.max(1);
    let old = u.to_rows(n, d);
    let mut next = old.clone();
    solve(weighted, n, d, x, &mut next, p);
    let change = next.iter().zip(&old).map(|(a, b)| (a - b).powi(2)).sum();
    let u = Panels::from_rows(&next, n, d);
    Step { r2: u.edge_sq_dists(graph), u, change }
}

/// (I + L) U = X by sparse Cholesky on a graph already in elimination order (`elimination_order`):
/// faer's simplicial symbolic analysis of the pattern once, faer's numeric factorisation per
/// iteration (the weights change), and the two triangular solves done here, panel by panel of
/// eight columns (`Panels`), in parallel over the panels: each update of a row is one vector of
/// eight, and a panel's 20 000 rows stay in cache through a sweep (faer's column-by-column solves
/// of 256 columns were most of an iteration; row-major sweeps over all 256 columns were
/// memory-bound).
struct Direct {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: simplicial::SymbolicSimplicialCholesky<usize>,
    /// Slot of each edge's off-diagonal entry and of each node's diagonal, in the permuted pattern.
    edge_slot: Vec<usize>,
    diag_slot: Vec<usize>,
}

/// The upper-triangular pattern (diagonal included) of the graph's Laplacian, and the slots of the
/// edges and of the diagonal.
fn upper_pattern(graph: &[(usize, usize, f64)], n: usize) -> (SymbolicSparseColMat<usize>, Vec<usize>, Vec<usize>) {
    let at = |a: usize, b: usize| (a.max(b), a.min(b)); // (column, row)
    let mut pairs: Vec<(usize, usize)> = (0..n).map(|i| (i, i)).collect();
    pairs.extend(graph.iter().map(|&(a, b, _)| at(a, b)));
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
    let find = |(col, row): (usize, usize)| {
        col_ptr[col] + row_idx[col_ptr[col]..col_ptr[col + 1]].binary_search(&row).expect("in the pattern")
    };
    let edge_slot = graph.iter().map(|&(a, b, _)| find(at(a, b))).collect();
    let diag_slot = (0..n).map(|i| find((i, i))).collect();
    (SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx), edge_slot, diag_slot)
}

/// An elimination order that keeps the Cholesky factor of the graph's Laplacian sparse (faer's
/// AMD): `position[i]` is node i's place in it. The identity when the ordering fails.
fn elimination_order(graph: &[(usize, usize, f64)], n: usize) -> Vec<usize> {
    let identity: Vec<usize> = (0..n).collect();
    let (pattern, _, _) = upper_pattern(graph, n);
    let (mut perm, mut perm_inv) = (vec![0usize; n], vec![0usize; n]);
    let Ok(mut mem) = MemBuffer::try_new(amd::order_scratch::<usize>(n, pattern.row_idx().len())) else {
        return identity;
    };
    match amd::order(&mut perm, &mut perm_inv, pattern.as_ref(), amd::Control::default(), MemStack::new(&mut mem)) {
        // perm[k] is the k-th node eliminated: node i goes to position perm_inv[i]
        Ok(_) => perm_inv,
        Err(_) => identity,
    }
}

impl Direct {
    fn new(graph: &[(usize, usize, f64)], n: usize) -> Option<Direct> {
        let (pattern, edge_slot, diag_slot) = upper_pattern(graph, n);
        let nnz = pattern.row_idx().len();
        let mut etree = vec![0isize; n];
        let mut counts = vec![0usize; n];
        let mut mem = MemBuffer::try_new(simplicial::prefactorize_symbolic_cholesky_scratch::<usize>(n, nnz)).ok()?;
        let tree = simplicial::prefactorize_symbolic_cholesky(
            &mut etree,
            &mut counts,
            pattern.as_ref(),
            MemStack::new(&mut mem),
        );
        let mut mem =
            MemBuffer::try_new(simplicial::factorize_simplicial_symbolic_cholesky_scratch::<usize>(n)).ok()?;
        let symbolic = simplicial::factorize_simplicial_symbolic_cholesky(
            pattern.as_ref(),
            tree,
            &counts,
            MemStack::new(&mut mem),
        )
        .ok()?;
        Some(Direct { pattern, symbolic, edge_slot, diag_slot })
    }

    /// The step from `u` to the solution of (I + L) U' = X, L from `weighted` (the graph's edges
    /// in their order, each with λ·w·l); None when the factorisation fails.
    fn solve(
        &self,
        weighted: &[(usize, usize, f64)],
        graph: &[(usize, usize, f64)],
        x: &Panels,
        u: &Panels,
    ) -> Option<Step> {
        let n = self.diag_slot.len();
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
        let a = SparseColMatRef::new(self.pattern.as_ref(), &vals);
        let mut l_vals = vec![0.0; self.symbolic.len_val()];
        let mut mem = MemBuffer::try_new(simplicial::factorize_simplicial_numeric_llt_scratch::<usize, f64>(n)).ok()?;
        let factored = simplicial::factorize_simplicial_numeric_llt(
            &mut l_vals,
            a,
            Default::default(),
            &self.symbolic,
            MemStack::new(&mut mem),
        );
        factored.ok()?;
        let factor = self.symbolic.factor();
        let lower = Lower { col_ptr: factor.col_ptr(), row_idx: factor.row_idx(), vals: &l_vals };
        let solved: Vec<(Vec<[f64; PANEL]>, Vec<f64>, f64)> =
            x.0.par_iter()
                .zip(&u.0)
                .map(|(xp, up)| {
                    let mut y = xp.clone();
                    lower.solve_llt(&mut y);
                    let change = y.iter().zip(up).map(|(a, b)| sq_dist(a, b)).sum();
                    let r2 = edge_sq_dists(&y, graph);
                    (y, r2, change)
                })
                .collect();
        let step = Step::sum(solved);
        step.change.is_finite().then_some(step)
    }
}

/// ‖a − b‖² of two rows of a panel.
fn sq_dist(a: &[f64; PANEL], b: &[f64; PANEL]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum()
}

/// ‖u_p − u_q‖² over one panel's columns, for every edge.
fn edge_sq_dists(y: &[[f64; PANEL]], graph: &[(usize, usize, f64)]) -> Vec<f64> {
    graph.iter().map(|&(a, b, _)| sq_dist(&y[a], &y[b])).collect()
}

/// A row-major n × d matrix kept as panels of PANEL columns, each its own contiguous n × PANEL
/// block (zeros past column d), so that one panel's rows stay in cache through a whole
/// triangular sweep (256 columns of 20 000 rows do not) and the edge lengths need no gather.
#[derive(Clone)]
struct Panels(Vec<Vec<[f64; PANEL]>>);

impl Panels {
    fn from_rows(x: &[f64], n: usize, d: usize) -> Panels {
        Panels(
            (0..d.div_ceil(PANEL))
                .into_par_iter()
                .map(|p| {
                    let c0 = p * PANEL;
                    (0..n).map(|i| std::array::from_fn(|c| if c0 + c < d { x[i * d + c0 + c] } else { 0.0 })).collect()
                })
                .collect(),
        )
    }

    fn to_rows(&self, n: usize, d: usize) -> Vec<f64> {
        let mut rows = vec![0.0; n * d];
        rows.par_chunks_mut(d).enumerate().for_each(|(i, row)| {
            for (chunk, panel) in row.chunks_mut(PANEL).zip(&self.0) {
                chunk.copy_from_slice(&panel[i][..chunk.len()]);
            }
        });
        rows
    }

    /// ‖u_p − u_q‖² of every edge.
    fn edge_sq_dists(&self, graph: &[(usize, usize, f64)]) -> Vec<f64> {
        let parts: Vec<Vec<f64>> = self.0.par_iter().map(|y| edge_sq_dists(y, graph)).collect();
        sum_columns(parts, graph.len())
    }
}

fn sum_columns(parts: Vec<Vec<f64>>, len: usize) -> Vec<f64> {
    let mut total = vec![0.0; len];
    for part in parts {
        total.iter_mut().zip(part).for_each(|(t, v)| *t += v);
    }
    total
}

/// One RCC step: the new representatives, the squared length of every edge between them, and
/// ‖U_new − U_old‖²_F.
struct Step {
    u: Panels,
    r2: Vec<f64>,
    change: f64,
}

impl Step {
    /// From per-panel results.
    fn sum(parts: Vec<(Vec<[f64; PANEL]>, Vec<f64>, f64)>) -> Step {
        let len = parts.first().map_or(0, |p| p.1.len());
        let change = parts.iter().map(|p| p.2).sum();
        let (panels, r2): (Vec<_>, Vec<_>) = parts.into_iter().map(|p| (p.0, p.1)).unzip();
        Step { u: Panels(panels), r2: sum_columns(r2, len), change }
    }
}

/// Columns per panel of the triangular solves: one 64-byte cache line of float64 per row.
const PANEL: usize = 8;

/// A sparse lower-triangular Cholesky factor, column-compressed, each column's diagonal first.
struct Lower<'a> {
    col_ptr: &'a [usize],
    row_idx: &'a [usize],
    vals: &'a [f64],
}

impl Lower<'_> {
    /// y ← (L Lᵀ)⁻¹ y for one panel, with the widest vector instructions the CPU has.
    fn solve_llt(&self, y: &mut [[f64; PANEL]]) {
        solve_llt_wide(self, y)
    }

    /// Forward L z = y, then backward Lᵀ y = z, one row of PANEL values per update.
    #[inline(always)]
    fn sweeps(&self, y: &mut [[f64; PANEL]]) {
        let n = y.len();
        for j in 0..n {
            let (s, e) = (self.col_ptr[j], self.col_ptr[j + 1]);
            let inv = 1.0 / self.vals[s];
            let yj = y[j].map(|v| v * inv);
            y[j] = yj;
            for k in s + 1..e {
                let (yi, lij) = (&mut y[self.row_idx[k]], self.vals[k]);
                for c in 0..PANEL {
                    yi[c] -= lij * yj[c];
                }
            }
        }
        for j in (0..n).rev() {
            let (s, e) = (self.col_ptr[j], self.col_ptr[j + 1]);
            let mut yj = y[j];
            for k in s + 1..e {
                let (yi, lij) = (&y[self.row_idx[k]], self.vals[k]);
                for c in 0..PANEL {
                    yj[c] -= lij * yi[c];
                }
            }
            let inv = 1.0 / self.vals[s];
            y[j] = yj.map(|v| v * inv);
        }
    }
}

wide_fn!(fn solve_llt_wide(l: &Lower<'_>, y: &mut [[f64; PANEL]]) = Lower::sweeps;);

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

/// Spectral norm of X: power iteration on the d × d Gram matrix XᵀX (formed in float32 from the
/// float32 data: ξ only scales λ, and a relative error of 10⁻⁶ in it changes nothing).
fn spectral_norm(x: &Matrix) -> f64 {
    let (n, d) = (x.rows, x.cols);
    let xr = faer::MatRef::from_row_major_slice(&x.data, n, d);
    let mut g32 = Mat::<f32>::zeros(d, d);
    matmul(g32.as_mut(), Accum::Replace, xr.transpose(), xr, 1.0, Par::rayon(0));
    let g: Vec<f64> = (0..d).flat_map(|i| (0..d).map(move |j| (i, j))).map(|(i, j)| g32[(i, j)] as f64).collect();
    let mut v = vec![1.0 / (d as f64).sqrt(); d];
    let mut s = 0.0;
    for _ in 0..100 {
        let w: Vec<f64> = g.chunks_exact(d).map(|row| row.iter().zip(&v).map(|(a, b)| a * b).sum()).collect();
        let norm = w.iter().map(|a| a * a).sum::<f64>().sqrt();
        if norm < 1e-30 {
            return 0.0;
        }
        let previous = std::mem::replace(&mut s, norm.sqrt());
        v = w.into_iter().map(|a| a / norm).collect();
        if (s - previous).abs() <= 1e-12 * s {
            break;
        }
    }
    s
}

/// A given graph for `rcc_on_graph`: float32 E×2 `.npy` of row-index pairs of `x` (integral
/// values), their squared lengths from `x`; duplicates and (q, p) repeats kept once. Errors name
/// the file and the row.
pub fn read_graph(path: &std::path::Path, x: &Matrix) -> Result<Vec<(usize, usize, f64)>, crate::io::FormatError> {
    let g = crate::io::npy::read_npy(path)?;
    let bad = |m: String| crate::io::FormatError::new(path, m);
    if g.cols != 2 {
        return Err(bad(format!("{} columns, expected 2 (row-index pairs)", g.cols)));
    }
    let mut edges = Vec::with_capacity(g.rows);
    for r in 0..g.rows {
        let (a, b) = (g.data[2 * r], g.data[2 * r + 1]);
        let index = |v: f32| (v >= 0.0 && v.fract() == 0.0 && (v as usize) < x.rows).then_some(v as usize);
        let (Some(a), Some(b)) = (index(a), index(b)) else {
            return Err(bad(format!("row {r}: ({a}, {b}) is not a pair of row indices below {}", x.rows)));
        };
        if a == b {
            return Err(bad(format!("row {r}: an edge from row {a} to itself")));
        }
        let d2 = x.row(a).iter().zip(x.row(b)).map(|(p, q)| (*p as f64 - *q as f64).powi(2)).sum();
        edges.push((a.min(b), a.max(b), d2));
    }
    edges.sort_by_key(|e| (e.0, e.1));
    edges.dedup_by_key(|e| (e.0, e.1));
    Ok(edges)
}

pub fn rcc(x: &Matrix, p: &RccParams) -> RccResult {
    let n = x.rows;
    let t = std::time::Instant::now();
    let graph = rcc_graph(&knn(x, p.k.min(n.saturating_sub(1)).max(1)));
    let graph_s = t.elapsed().as_secs_f64();
    RccResult { graph_s, ..rcc_on_graph(x, &graph, p) }
}

/// RCC on a given graph (p, q, ‖x_p − x_q‖²).
pub fn rcc_on_graph(x: &Matrix, graph: &[(usize, usize, f64)], p: &RccParams) -> RccResult {
    let (n, d) = (x.rows, x.cols);
    let started = std::time::Instant::now();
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
    let delta = p.delta.unwrap_or(if sq.is_empty() { 0.0 } else { sq[..m].iter().sum::<f64>() / m as f64 });
    let mut mu = 3.0 * sq.last().copied().unwrap_or(0.0);
    // everything below in elimination order: the factor stays sparse and no step permutes rows
    let position = elimination_order(graph, n);
    let graph: Vec<(usize, usize, f64)> = graph.iter().map(|&(a, b, e)| (position[a], position[b], e)).collect();
    let mut xs = vec![0.0; n * d];
    for (i, &at) in position.iter().enumerate() {
        for (y, v) in xs[at * d..(at + 1) * d].iter_mut().zip(x.row(i)) {
            *y = *v as f64;
        }
    }
    let xi = spectral_norm(x);
    let x_norm = xs.iter().map(|a| a * a).sum::<f64>().sqrt().max(1e-30);
    let x_panels = Panels::from_rows(&xs, n, d);
    let mut u = x_panels.clone();
    let mut r2 = u.edge_sq_dists(&graph);
    let lambda_of = |l: &[f64]| {
        let wl: Vec<(usize, usize, f64)> =
            graph.iter().zip(w.iter().zip(l)).map(|(e, (w, l))| (e.0, e.1, w * l)).collect();
        xi / laplacian_max_eigen(&wl, n).max(1e-12)
    };
    let mut lambda = lambda_of(&vec![1.0; graph.len()]);
    // a direct solve when the factor fits (kNN graphs are sparse enough), else CG
    let direct = Direct::new(&graph, n);
    let mut iterations = 0;
    for it in 0..p.max_iterations {
        iterations = it + 1;
        let l: Vec<f64> = r2.iter().map(|r2| (mu / (mu + r2)).powi(2)).collect();
        let weighted: Vec<(usize, usize, f64)> =
            graph.iter().zip(w.iter().zip(&l)).map(|(e, (w, l))| (e.0, e.1, lambda * w * l)).collect();
        let step = direct
            .as_ref()
            .and_then(|s| s.solve(&weighted, &graph, &x_panels, &u))
            .unwrap_or_else(|| cg_step(&weighted, &graph, &xs, &u, p));
        if it % 4 == 3 && mu >= delta {
            mu /= 2.0;
            lambda = lambda_of(&l);
        }
        let change = step.change.sqrt() / x_norm;
        (u, r2) = (step.u, step.r2);
        if mu < delta && change < 1e-4 {
            break;
        }
    }
    // components of the edges whose representatives met, labelled in the nodes' own order
    let mut parent: Vec<usize> = (0..n).collect();
    for (&(a, b, _), r2) in graph.iter().zip(r2) {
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
            let r = find(&mut parent, position[i]);
            let k = ids.len();
            *ids.entry(r).or_insert(k)
        })
        .collect();
    let ordered = u.to_rows(n, d);
    let mut representatives = vec![0.0; n * d];
    for (i, &at) in position.iter().enumerate() {
        representatives[i * d..(i + 1) * d].copy_from_slice(&ordered[at * d..(at + 1) * d]);
    }
    let iterations_s = started.elapsed().as_secs_f64();
    RccResult {
        clusters: ids.len(),
        labels,
        iterations,
        edges: graph.len(),
        graph_s: 0.0,
        iterations_s,
        representatives,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_given_graph_is_clustered_and_a_bad_one_refused_by_row() {
        // two tight pairs far apart, and a graph that joins all four in a chain
        let x = Matrix { rows: 4, cols: 2, data: vec![0.0, 0.0, 0.1, 0.0, 9.0, 9.0, 9.1, 9.0] };
        let dir = tempfile::tempdir().unwrap();
        let write = |name: &str, pairs: &[f32]| {
            let path = dir.path().join(name);
            let m = Matrix { rows: pairs.len() / 2, cols: 2, data: pairs.to_vec() };
            std::fs::write(&path, crate::io::npy::npy_bytes(&m)).unwrap();
            path
        };
        let graph = read_graph(&write("g.npy", &[0.0, 1.0, 1.0, 2.0, 2.0, 3.0, 1.0, 0.0]), &x).unwrap();
        assert_eq!(graph.len(), 3, "the repeated (1, 0) kept once");
        let r = rcc_on_graph(&x, &graph, &RccParams::default());
        assert_eq!(r.clusters, 2);
        assert!(r.labels[0] == r.labels[1] && r.labels[2] == r.labels[3] && r.labels[0] != r.labels[2]);
        let e = read_graph(&write("bad.npy", &[0.0, 1.0, 2.0, 7.0]), &x).unwrap_err().to_string();
        assert!(e.contains("bad.npy") && e.contains("row 1"), "{e}");
        let e = read_graph(&write("self.npy", &[3.0, 3.0]), &x).unwrap_err().to_string();
        assert!(e.contains("row 0") && e.contains("itself"), "{e}");
    }

    #[test]
    fn the_direct_and_the_conjugate_gradient_steps_agree() {
        let mut rng = crate::synth::Rng::new(2);
        let (n, d) = (400, 11); // d not a multiple of the panel width
        let data: Vec<f32> = (0..n * d).map(|_| rng.normal() as f32).collect();
        let x = Matrix { rows: n, cols: d, data };
        let graph = rcc_graph(&knn(&x, 6));
        let weighted: Vec<(usize, usize, f64)> =
            graph.iter().enumerate().map(|(e, &(a, b, _))| (a, b, 0.2 + (e % 5) as f64 * 0.3)).collect();
        let xs: Vec<f64> = x.data.iter().map(|v| *v as f64).collect();
        let xp = Panels::from_rows(&xs, n, d);
        let u = Panels::from_rows(&xs.iter().map(|v| v * 0.5).collect::<Vec<_>>(), n, d);
        let direct = Direct::new(&graph, n).unwrap().solve(&weighted, &graph, &xp, &u).unwrap();
        let params = RccParams { cg_tolerance: 1e-12, cg_max_iterations: 2000, ..RccParams::default() };
        let cg = cg_step(&weighted, &graph, &xs, &u, &params);
        let (a, b) = (direct.u.to_rows(n, d), cg.u.to_rows(n, d));
        let worst = a.iter().zip(&b).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-8, "largest difference {worst}");
        assert!((direct.change - cg.change).abs() < 1e-6 * cg.change, "{} vs {}", direct.change, cg.change);
        for (p, q) in direct.r2.iter().zip(&cg.r2) {
            assert!((p - q).abs() < 1e-8);
        }
        // and the solution satisfies (I + L) U = X
        let mut ax = vec![0.0; n * d];
        let mut diag = vec![1.0; n];
        for &(p, q, w) in &weighted {
            diag[p] += w;
            diag[q] += w;
        }
        apply(&weighted, &diag, &a, d, &mut ax);
        let residual = ax.iter().zip(&xs).map(|(p, q)| (p - q).abs()).fold(0.0, f64::max);
        assert!(residual < 1e-9, "residual {residual}");
    }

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
