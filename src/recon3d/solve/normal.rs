//! The normal matrix JᵀWJ + λ·diag of one person's solve: its fixed sparsity pattern, the slots
//! each term's products land in, the AMD order and the symbolic factorisation computed once, and the
//! damped solve by faer's supernodal Cholesky.

use super::rows::Row;
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side};

/// The normal matrix's fixed pattern (upper triangle), where each prior row's products land, each
/// joint's 3×3 block, and the symbolic Cholesky factorisation of that pattern. It depends only on
/// the variables and on which prior terms are on, so one person's solves share it (the re-solve
/// after outliers are removed too: observations and anchors touch only the joints' own blocks).
pub(super) struct Normal {
    pub(super) pattern: SymbolicSparseColMat<usize>,
    /// The symbolic factorisation of P·H·Pᵀ (P the AMD ordering of `pattern`), analysed in that
    /// order: the values are gathered into it directly (`permuted_slot`), so no factorisation has
    /// to permute the matrix again.
    symbolic: SymbolicCholesky<usize>,
    permuted: SymbolicSparseColMat<usize>,
    /// For each slot of `pattern`'s values, its slot in `permuted`'s (lower triangle) values.
    permuted_slot: Vec<u32>,
    /// (forward, inverse) AMD permutation: new index i is the old variable `forward[i]`.
    forward: Vec<usize>,
    /// The factor's values and the factorisation's scratch, reused by every step.
    factor: Vec<f64>,
    scratch: MemBuffer,
    /// For each prior row, for each entry pair (a, b) with column(a) ≤ column(b): its slot in the values.
    slots: Vec<u32>,
    /// For each joint variable: the slots of its block's upper triangle (xx, xy, xz, yy, yz, zz).
    blocks: Vec<[u32; 6]>,
    diagonal: Vec<usize>,
    /// The prior rows and dimension it was built for.
    pub(super) shape: (usize, usize),
}

/// The (a, b) coordinate pairs of a joint's upper 3×3 block, in `Normal::blocks` order.
const BLOCK: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

impl Normal {
    pub(super) fn new(rows: &[Row], nv: usize, dim: usize) -> Option<Normal> {
        let mut pairs: Vec<(u32, u32)> = (0..dim as u32).map(|i| (i, i)).collect(); // (column, row)
        for v in 0..nv {
            pairs.extend(BLOCK.iter().map(|&(a, b)| ((3 * v + b) as u32, (3 * v + a) as u32)));
        }
        let mut e = Vec::new();
        for r in rows {
            r.entries(nv, &mut e);
            for a in &e {
                for b in &e {
                    if a.0 <= b.0 {
                        pairs.push((b.0 as u32, a.0 as u32));
                    }
                }
            }
        }
        let (col_ptr, row_idx, _) = by_column(dim, &pairs, true);
        let pattern = SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx);
        let (col_ptr, row_idx) = (pattern.col_ptr(), pattern.row_idx());
        let find = |row: usize, col: usize| -> usize {
            let range = col_ptr[col]..col_ptr[col + 1];
            range.start + row_idx[range].binary_search(&row).expect("in the pattern")
        };
        let mut slots = Vec::new();
        for r in rows {
            r.entries(nv, &mut e);
            for a in &e {
                for b in &e {
                    if a.0 <= b.0 {
                        slots.push(find(a.0, b.0) as u32);
                    }
                }
            }
        }
        let blocks = (0..nv).map(|v| BLOCK.map(|(a, b)| find(3 * v + a, 3 * v + b) as u32)).collect();
        let diagonal = (0..dim).map(|i| find(i, i)).collect();
        // the fill-reducing order (AMD) once; new index i is the old variable forward[i]
        let (mut forward, mut inverse) = (vec![0usize; dim], vec![0usize; dim]);
        let mut amd_scratch = MemBuffer::new(amd::order_scratch::<usize>(dim, row_idx.len()));
        amd::order(&mut forward, &mut inverse, pattern.as_ref(), Default::default(), MemStack::new(&mut amd_scratch))
            .ok()?;
        // P·H·Pᵀ: its lower triangle holds the values (the supernodal factorisation's own side, so
        // nothing is copied), its upper one is what faer analyses an unpermuted pattern as
        let mut lower = Vec::with_capacity(row_idx.len()); // (column, row)
        for c in 0..dim {
            for &r in &row_idx[col_ptr[c]..col_ptr[c + 1]] {
                let (a, b) = (inverse[r] as u32, inverse[c] as u32);
                lower.push((a.min(b), a.max(b)));
            }
        }
        let (lower_ptr, lower_rows, permuted_slot) = by_column(dim, &lower, false);
        let upper: Vec<(u32, u32)> = lower.iter().map(|&(c, r)| (r, c)).collect();
        let (upper_ptr, upper_rows, _) = by_column(dim, &upper, false);
        let permuted = SymbolicSparseColMat::new_checked(dim, dim, lower_ptr, None, lower_rows);
        let upper = SymbolicSparseColMat::new_checked(dim, dim, upper_ptr, None, upper_rows);
        // supernodal always: faer's own choice for this pattern picks the simplicial kind on some
        // people, ~1.6× slower here
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: SupernodalThreshold::FORCE_SUPERNODAL,
            ..Default::default()
        };
        let symbolic =
            factorize_symbolic_cholesky(upper.as_ref(), Side::Upper, SymmetricOrdering::Identity, params).ok()?;
        let factor = vec![0.0; symbolic.len_val()];
        // enough for either parallelism the solve may use
        let scratch = MemBuffer::new(StackReq::any_of(&[Par::Seq, Par::rayon(0)].map(|par| {
            StackReq::any_of(&[
                symbolic.factorize_numeric_llt_scratch::<f64>(par, Default::default()),
                symbolic.solve_in_place_scratch::<f64>(1, par),
            ])
        })));
        Some(Normal {
            pattern,
            symbolic,
            permuted,
            permuted_slot,
            forward,
            factor,
            scratch,
            slots,
            blocks,
            diagonal,
            shape: (rows.len(), dim),
        })
    }

    /// Adds the prior rows' JᵀJ (upper triangle values) and Jᵀr.
    pub(super) fn add_rows(&self, rows: &[Row], nv: usize, h: &mut [f64], g: &mut [f64]) {
        let mut e = Vec::new();
        let mut slot = self.slots.iter();
        for r in rows {
            r.entries(nv, &mut e);
            for a in &e {
                g[a.0] += a.1 * r.value;
                for b in &e {
                    if a.0 <= b.0 {
                        h[*slot.next().expect("one slot per pair") as usize] += a.1 * b.1;
                    }
                }
            }
        }
    }

    /// Adds w·dᵀd and w·r·d of one residual that touches joint `v` only (d: ∂r/∂x_v).
    pub(super) fn add_joint(&self, v: usize, d: [f64; 3], r: f64, w: f64, h: &mut [f64], g: &mut [f64]) {
        for k in 0..3 {
            g[3 * v + k] += w * d[k] * r;
        }
        for (&slot, &(a, b)) in self.blocks[v].iter().zip(&BLOCK) {
            h[slot as usize] += w * d[a] * d[b];
        }
    }

    /// Solves (H + λD) δ = −g, D = diag(H) (Marquardt's scaling); also returns δᵀDδ. `None` when
    /// the damped matrix is not positive definite.
    pub(super) fn solve(&mut self, h: &[f64], g: &[f64], damping: f64, par: Par) -> Option<(Vec<f64>, f64)> {
        let scale = self.diagonal.iter().map(|&i| h[i]).fold(0.0, f64::max).max(1e-12);
        // with a floor for variables the rows barely touch
        let d: Vec<f64> = self.diagonal.iter().map(|&i| h[i].max(1e-9 * scale)).collect();
        let mut vals = vec![0.0; h.len()];
        for (&to, &x) in self.permuted_slot.iter().zip(h) {
            vals[to as usize] = x;
        }
        for (&i, d) in self.diagonal.iter().zip(&d) {
            vals[self.permuted_slot[i] as usize] += damping * d;
        }
        let mat = SparseColMatRef::new(self.permuted.as_ref(), &vals);
        let stack = MemStack::new(&mut self.scratch);
        let llt = self
            .symbolic
            .factorize_numeric_llt(
                &mut self.factor,
                mat,
                Side::Lower,
                LltRegularization::default(),
                par,
                stack,
                Default::default(),
            )
            .ok()?;
        let mut rhs = Mat::from_fn(g.len(), 1, |i, _| -g[self.forward[i]]);
        llt.solve_in_place_with_conj(Conj::No, rhs.as_mut(), par, stack);
        let mut delta = vec![0.0; g.len()];
        for (i, &old) in self.forward.iter().enumerate() {
            delta[old] = rhs[(i, 0)];
        }
        let d_delta = delta.iter().zip(&d).map(|(x, d)| d * x * x).sum();
        delta.iter().all(|d| d.is_finite()).then_some((delta, d_delta))
    }
}

/// A compressed-column pattern from (column, row) pairs: column pointers, rows sorted within each
/// column (repeats merged when `dedup`), and each pair's position in `row_idx` (without `dedup`).
/// Columns are bucketed by counting, so only each column's few rows are sorted.
fn by_column(dim: usize, pairs: &[(u32, u32)], dedup: bool) -> (Vec<usize>, Vec<usize>, Vec<u32>) {
    let mut start = vec![0usize; dim + 1];
    for &(c, _) in pairs {
        start[c as usize + 1] += 1;
    }
    for i in 0..dim {
        start[i + 1] += start[i];
    }
    let mut next = start.clone();
    let mut bucket = vec![(0u32, 0u32); pairs.len()]; // (row, pair index)
    for (k, &(c, r)) in pairs.iter().enumerate() {
        bucket[next[c as usize]] = (r, k as u32);
        next[c as usize] += 1;
    }
    let mut col_ptr = vec![0usize; dim + 1];
    let mut row_idx = Vec::with_capacity(pairs.len());
    let mut position = vec![0u32; if dedup { 0 } else { pairs.len() }];
    for c in 0..dim {
        let column = &mut bucket[start[c]..start[c + 1]];
        column.sort_unstable();
        for (i, &(r, k)) in column.iter().enumerate() {
            if dedup && i > 0 && column[i - 1].0 == r {
                continue;
            }
            if !dedup {
                position[k as usize] = row_idx.len() as u32;
            }
            row_idx.push(r as usize);
        }
        col_ptr[c + 1] = row_idx.len();
    }
    (col_ptr, row_idx, position)
}
