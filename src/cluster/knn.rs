//! Exact k nearest neighbours (squared Euclidean) for RCC's graph and t-SNE's affinities.
//!
//! Float32 matrix products rank the candidates (‖x_j‖² − 2 x_i·x_j; ‖x_i‖² is common to all j),
//! sixteen at a time, so that sixteen none of which beats a query's current k-th cost one vector
//! compare; the chosen neighbours' distances are then computed exactly in float64. Larger sets
//! are first split into groups (a few Lloyd steps from √n evenly spaced seeds), and a query
//! skips every group that cannot hold anything nearer than its current k-th, by the triangle
//! inequality ‖q − x‖ ≥ ‖q − c‖ − r for a group of centre c and radius r: the result is the
//! same as comparing all pairs, at a fraction of the products when the data have structure.

use super::wide::wide_fn;
use crate::io::npy::Matrix;
use faer::linalg::matmul::matmul;
use faer::{Accum, Mat, MatRef, Par};
use rayon::prelude::*;

/// The k nearest neighbours of every row (ascending squared distance, ties by index).
pub fn knn(x: &Matrix, k: usize) -> Vec<Vec<(usize, f64)>> {
    if x.rows < 4 * GROUPED_FROM {
        knn_all_pairs(x, k)
    } else {
        knn_grouped(x, k)
    }
}

/// Below 4× this many rows, all pairs are compared (grouping would not pay).
const GROUPED_FROM: usize = 1024;

/// `chosen[i]`: candidate rows of row i; returns them with exact float64 squared distances,
/// sorted by distance then index.
fn exact_sorted(x: &Matrix, chosen: Vec<Vec<usize>>) -> Vec<Vec<(usize, f64)>> {
    chosen
        .into_par_iter()
        .enumerate()
        .map(|(i, js)| {
            let xi = x.row(i);
            let mut exact: Vec<(usize, f64)> = js.into_iter().map(|j| (j, sq_dist(xi, x.row(j)))).collect();
            exact.sort_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
            exact
        })
        .collect()
}

/// Rows split into groups, each stored contiguously and padded to whole LANES (zero rows with
/// +∞ norms, which never rank).
struct Groups {
    /// Row-major, the groups one after the other.
    data: Vec<f32>,
    norms: Vec<f32>,
    /// Original row of each stored row (usize::MAX for padding).
    origin: Vec<usize>,
    /// Stored rows start..end of each group (end − start a multiple of LANES).
    range: Vec<(usize, usize)>,
    /// Each group's real rows, for queries.
    count: Vec<usize>,
    centres: Vec<Vec<f32>>,
    /// Radius (over-estimated by the rounding margin).
    radius: Vec<f64>,
    /// Float32 squared distance of every stored row to every centre.
    to_centre: Mat<f32>,
}

/// ‖a − b‖² in float64.
fn sq_dist(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(p, q)| (*p as f64 - *q as f64).powi(2)).sum()
}

/// Squared distance of every row to every centre (n × C) by one float32 product.
fn centre_sq_dists(x: MatRef<'_, f32>, norms: &[f32], centres: &[Vec<f32>]) -> Mat<f32> {
    let (n, d, c) = (x.nrows(), x.ncols(), centres.len());
    let cm = Mat::<f32>::from_fn(d, c, |j, g| centres[g][j]);
    let cn: Vec<f32> = centres.iter().map(|c| c.iter().map(|v| v * v).sum()).collect();
    let mut dots = Mat::<f32>::zeros(n, c);
    matmul(dots.as_mut(), Accum::Replace, x, cm.as_ref(), 1.0f32, Par::rayon(0));
    Mat::from_fn(n, c, |i, g| norms[i] + cn[g] - 2.0 * dots[(i, g)])
}

/// The nearest centre of every row.
fn assign(to_centre: &Mat<f32>) -> Vec<usize> {
    (0..to_centre.nrows())
        .into_par_iter()
        .map(|i| {
            (0..to_centre.ncols())
                .min_by(|&a, &b| to_centre[(i, a)].total_cmp(&to_centre[(i, b)]).then(a.cmp(&b)))
                .expect("a centre")
        })
        .collect()
}

impl Groups {
    fn new(x: &Matrix) -> Groups {
        let (n, d) = (x.rows, x.cols);
        let xm = MatRef::from_row_major_slice(&x.data, n, d);
        let norms: Vec<f32> = (0..n).into_par_iter().map(|i| x.row(i).iter().map(|v| v * v).sum()).collect();
        let count = ((n as f64).sqrt().ceil() as usize).clamp(1, n);
        let mut centres: Vec<Vec<f32>> = (0..count).map(|g| x.row(g * n / count).to_vec()).collect();
        let mut owner = assign(&centre_sq_dists(xm, &norms, &centres));
        for _ in 0..LLOYD_STEPS {
            let mut sum = vec![vec![0f64; d]; centres.len()];
            let mut size = vec![0usize; centres.len()];
            for (i, &g) in owner.iter().enumerate() {
                size[g] += 1;
                sum[g].iter_mut().zip(x.row(i)).for_each(|(s, v)| *s += *v as f64);
            }
            centres = sum
                .into_iter()
                .zip(&size)
                .filter(|(_, &m)| m > 0)
                .map(|(s, &m)| s.into_iter().map(|v| (v / m as f64) as f32).collect())
                .collect();
            owner = assign(&centre_sq_dists(xm, &norms, &centres));
        }
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); centres.len()];
        for (i, &g) in owner.iter().enumerate() {
            members[g].push(i);
        }
        let keep: Vec<usize> = (0..centres.len()).filter(|&g| !members[g].is_empty()).collect();
        let (mut data, mut stored_norms, mut origin, mut range) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let (mut sizes, mut kept_centres, mut radius) = (Vec::new(), Vec::new(), Vec::new());
        for &g in &keep {
            let start = origin.len();
            for &i in &members[g] {
                data.extend_from_slice(x.row(i));
                stored_norms.push(norms[i]);
                origin.push(i);
            }
            while (origin.len() - start) % LANES != 0 {
                data.extend(std::iter::repeat_n(0.0, d));
                stored_norms.push(f32::INFINITY);
                origin.push(usize::MAX);
            }
            range.push((start, origin.len()));
            sizes.push(members[g].len());
            let r2 = members[g].iter().map(|&i| sq_dist(x.row(i), &centres[g])).fold(0.0, f64::max);
            radius.push(r2.sqrt() * (1.0 + 1e-6) + 1e-6);
            kept_centres.push(centres[g].clone());
        }
        let to_centre =
            centre_sq_dists(MatRef::from_row_major_slice(&data, origin.len(), d), &stored_norms, &kept_centres);
        Groups { data, norms: stored_norms, origin, range, count: sizes, centres: kept_centres, radius, to_centre }
    }
}

/// Lloyd steps of the grouping (the bounds hold for any grouping; better groups prune more).
const LLOYD_STEPS: usize = 3;

/// Exact kNN over groups: each group's queries visit the groups by the distance between their
/// centres, their own first, and skip a group when no query of theirs could find anything nearer
/// in it than its current k-th.
fn knn_grouped(x: &Matrix, k: usize) -> Vec<Vec<(usize, f64)>> {
    let d = x.cols;
    let groups = Groups::new(x);
    let stored = groups.origin.len();
    let all = MatRef::from_row_major_slice(&groups.data, stored, d);
    let max_norm = groups.norms.iter().filter(|v| v.is_finite()).map(|v| *v as f64).fold(0.0, f64::max);
    let centre_norms: Vec<f64> = groups.centres.iter().map(|c| c.iter().map(|v| (*v as f64).powi(2)).sum()).collect();
    let count = groups.range.len();
    let chosen: Vec<Vec<(usize, Vec<usize>)>> = (0..count)
        .into_par_iter()
        .map(|g| {
            let (q0, _) = groups.range[g];
            let m = groups.count[g];
            let queries = all.subrows(q0, m);
            let mut order: Vec<usize> = (0..count).collect();
            let cg = &groups.centres[g];
            let between: Vec<f64> = groups.centres.iter().map(|c| sq_dist(c, cg)).collect();
            order.sort_by(|&a, &b| (a != g).cmp(&(b != g)).then(between[a].total_cmp(&between[b])).then(a.cmp(&b)));
            let mut tops: Vec<Nearest> = (0..m).map(|_| Nearest::new(k)).collect();
            let mut dots = Mat::<f32>::zeros(0, 0);
            for h in order {
                let (c0, c1) = groups.range[h];
                let needed = (0..m).any(|r| {
                    let top = &tops[r];
                    if top.best.len() < k {
                        return true;
                    }
                    let qn = groups.norms[q0 + r] as f64;
                    // the k-th's squared distance, from its float32 score, rounded up
                    let kth = top.worst as f64 + qn + 1e-4 * (qn + max_norm);
                    // ‖q − c‖² from float32 products, rounded down
                    let to_c = groups.to_centre[(q0 + r, h)] as f64 - 1e-4 * (qn + centre_norms[h]);
                    let lower = (to_c.max(0.0).sqrt() - groups.radius[h]).max(0.0);
                    lower * lower <= kth
                });
                if !needed {
                    continue;
                }
                dots.resize_with(c1 - c0, m, |_, _| 0.0);
                matmul(dots.as_mut(), Accum::Replace, all.subrows(c0, c1 - c0), queries.transpose(), 1.0f32, Par::Seq);
                for (r, top) in tops.iter_mut().enumerate() {
                    scan_candidates(top, dots.col_as_slice(r), &groups.norms[c0..c1], c0, q0 + r);
                }
            }
            tops.into_iter()
                .enumerate()
                .map(|(r, t)| (groups.origin[q0 + r], t.best.into_iter().map(|e| groups.origin[e.0]).collect()))
                .collect()
        })
        .collect();
    let mut per_row = vec![Vec::new(); x.rows];
    for (i, js) in chosen.into_iter().flatten() {
        per_row[i] = js;
    }
    exact_sorted(x, per_row)
}

/// The exact k nearest neighbours of every row by brute force, blocked float32 matrix products
/// (the data are float32) over each pair of row blocks once: a block of queries against itself
/// and every later row, whose products serve the later rows too (the Gram matrix is symmetric:
/// half the flops of all-against-all). Candidates rank by ‖x_j‖² − 2 x_i·x_j (‖x_i‖² is common),
/// sixteen at a time, so that sixteen none of which beats the current k-th cost one vector
/// compare; the chosen neighbours' distances are then computed exactly in float64.
fn knn_all_pairs(x: &Matrix, k: usize) -> Vec<Vec<(usize, f64)>> {
    let (n, d) = (x.rows, x.cols);
    let xm = faer::MatRef::from_row_major_slice(&x.data, n, d);
    // padded to whole chunks with +∞ norms, which never rank
    let padded = n.div_ceil(LANES) * LANES;
    let mut norms: Vec<f32> = (0..n).into_par_iter().map(|i| x.row(i).iter().map(|v| v * v).sum()).collect();
    norms.resize(padded, f32::INFINITY);
    let block = 1024.min(n); // a multiple of LANES (or all of n)
    let mut g = Mat::<f32>::zeros(padded, block);
    let mut tops: Vec<Nearest> = (0..n).map(|_| Nearest::new(k)).collect();
    for start in (0..n).step_by(block) {
        let (rows, later) = (block.min(n - start), n - start);
        // later × rows: candidates start.. (rows) against the block's queries (columns), so that one
        // query's products are one contiguous column
        matmul(
            g.as_mut().submatrix_mut(0, 0, later, rows),
            Accum::Replace,
            xm.subrows(start, later),
            xm.subrows(start, rows).transpose(),
            1.0f32,
            Par::rayon(0),
        );
        let (g, norms) = (&g, &norms[start..]);
        let (mine, after) = tops[start..].split_at_mut(rows);
        // the block's queries against all candidates from `start` on
        mine.par_iter_mut().enumerate().for_each(|(r, top)| {
            let column = &g.col_as_slice(r)[..later.div_ceil(LANES) * LANES];
            scan_candidates(top, column, norms, start, start + r)
        });
        // later queries against the block's rows as candidates, in spans that stream the columns
        after.par_chunks_mut(SPAN).enumerate().for_each(|(c, span)| {
            let at = rows + c * SPAN;
            scan_queries(span, g, at, rows, norms, start)
        });
    }
    exact_sorted(x, tops.into_iter().map(|t| t.best.into_iter().map(|e| e.0).collect()).collect())
}

/// Candidates compared per vector step in the kNN scans.
const LANES: usize = 16;

/// The k best candidates of one query so far (ascending score, ties in the order seen).
struct Nearest {
    k: usize,
    best: Vec<(usize, f32)>,
    worst: f32,
}

impl Nearest {
    fn new(k: usize) -> Nearest {
        Nearest { k, best: Vec::with_capacity(k + 1), worst: f32::INFINITY }
    }

    fn offer(&mut self, j: usize, v: f32) {
        let at = self.best.partition_point(|e| e.1 <= v);
        self.best.insert(at, (j, v));
        self.best.truncate(self.k);
        if self.best.len() == self.k {
            self.worst = self.best[self.k - 1].1;
        }
    }

    /// `dots[c]` = x_q · x_{first + c}, `norms[c]` = ‖x_{first + c}‖² (both padded to LANES).
    #[inline(always)]
    fn scan(&mut self, dots: &[f32], norms: &[f32], first: usize, query: usize) {
        for (c, (dc, nc)) in dots.chunks_exact(LANES).zip(norms.chunks_exact(LANES)).enumerate() {
            let lane: [f32; LANES] = std::array::from_fn(|o| nc[o] - 2.0 * dc[o]);
            if lane.iter().fold(false, |hit, v| hit | (*v < self.worst)) {
                for (o, &v) in lane.iter().enumerate() {
                    let j = first + c * LANES + o;
                    if v < self.worst && j != query {
                        self.offer(j, v);
                    }
                }
            }
        }
    }
}

wide_fn!(fn scan_candidates(top: &mut Nearest, dots: &[f32], norms: &[f32], first: usize, query: usize) = Nearest::scan;);

/// Queries per task of the kNN's second scan.
const SPAN: usize = 1024;

/// A span of queries against `candidates` rows first.. in turn: column r of `g` holds candidate
/// r's products with the queries, the span's from row `at` on (padded to LANES); `norms[r]` is its
/// squared norm.
#[inline(always)]
fn scan_span(span: &mut [Nearest], g: &Mat<f32>, at: usize, candidates: usize, norms: &[f32], first: usize) {
    let padded = span.len().div_ceil(LANES) * LANES;
    // the queries' current k-th scores side by side (−∞ in the padding never admits anything)
    let mut worst: Vec<f32> = span.iter().map(|t| t.worst).collect();
    worst.resize(span.len().div_ceil(LANES) * LANES, f32::NEG_INFINITY);
    for r in 0..candidates {
        let norm = norms[r];
        let dots = &g.col_as_slice(r)[at..at + padded];
        for (c, (dc, wc)) in dots.chunks_exact(LANES).zip(worst.chunks_exact_mut(LANES)).enumerate() {
            let lane: [f32; LANES] = std::array::from_fn(|o| norm - 2.0 * dc[o]);
            if lane.iter().zip(wc.iter()).fold(false, |hit, (v, w)| hit | (v < w)) {
                for o in 0..LANES {
                    if lane[o] < wc[o] {
                        let top = &mut span[c * LANES + o];
                        top.offer(first + r, lane[o]);
                        wc[o] = top.worst;
                    }
                }
            }
        }
    }
}

wide_fn!(fn scan_queries(span: &mut [Nearest], g: &Mat<f32>, at: usize, candidates: usize, norms: &[f32], first: usize) = scan_span;);

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(x: &Matrix, i: usize, k: usize) -> Vec<usize> {
        let mut all: Vec<(usize, f64)> =
            (0..x.rows).filter(|&j| j != i).map(|j| (j, sq_dist(x.row(i), x.row(j)))).collect();
        all.sort_by(|a, b| a.1.total_cmp(&b.1));
        all[..k].iter().map(|e| e.0).collect()
    }

    #[test]
    fn all_pairs_matches_brute_force_across_blocks() {
        // more rows than one block (1 024) and not a multiple of the lanes: both scans, the
        // padding and the block boundaries are exercised
        let mut rng = crate::synth::Rng::new(4);
        let (n, d, k) = (2_333, 5, 7);
        let x = Matrix { rows: n, cols: d, data: (0..n * d).map(|_| rng.normal() as f32).collect() };
        let got = knn_all_pairs(&x, k);
        for i in (0..n).step_by(37).chain([0, 1023, 1024, 2047, 2048, n - 1]) {
            let have: Vec<usize> = got[i].iter().map(|e| e.0).collect();
            assert_eq!(have, brute(&x, i, k), "row {i}");
            assert!((got[i][0].1 - sq_dist(x.row(i), x.row(got[i][0].0))).abs() < 1e-12);
        }
    }

    #[test]
    fn grouped_search_is_exact() {
        // blobs of uneven size and spread plus uniform background: some groups prune well, some not
        let mut rng = crate::synth::Rng::new(8);
        let (d, k) = (12, 10);
        let mut data = Vec::new();
        for b in 0..9 {
            let centre: Vec<f64> = (0..d).map(|_| rng.normal() * 4.0).collect();
            for _ in 0..(300 + 150 * b) {
                data.extend(centre.iter().map(|c| (c + rng.normal() * (0.3 + 0.2 * b as f64)) as f32));
            }
        }
        for _ in 0..700 {
            data.extend((0..d).map(|_| (rng.normal() * 6.0) as f32));
        }
        let x = Matrix { rows: data.len() / d, cols: d, data };
        assert!(x.rows >= 4 * GROUPED_FROM, "{} rows take the grouped path", x.rows);
        let (grouped, all) = (knn_grouped(&x, k), knn_all_pairs(&x, k));
        for i in 0..x.rows {
            let (g, a): (Vec<usize>, Vec<usize>) =
                (grouped[i].iter().map(|e| e.0).collect(), all[i].iter().map(|e| e.0).collect());
            assert_eq!(g, a, "row {i}");
        }
        for i in (0..x.rows).step_by(401) {
            assert_eq!(grouped[i].iter().map(|e| e.0).collect::<Vec<_>>(), brute(&x, i, k), "row {i}");
        }
    }
}
