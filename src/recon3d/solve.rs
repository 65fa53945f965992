//! The spatiotemporal skeleton (paper §5.2, Table 6): for one person over the whole sequence,
//! minimise E = E_I + E_L + E_S + E_M over the joints K and the mean limb lengths L̄ — robust
//! (Cauchy) reprojection residuals over σ_I, limb lengths against L̄ over σ_L, left/right limb
//! symmetry over σ_S, and constant velocity (first differences over σ_M·Δt). E_L also holds the
//! layout's rigid pairs (torso widths and diagonals, the head) at this person's own measured
//! distances, each over its measured spread: with them a torso one camera sees has one depth.
//!
//! Levenberg–Marquardt on the sparse normal equations JᵀWJ + λ·diag, factorised by faer's sparse
//! Cholesky: the Jacobian is block-banded in time (a residual touches at most four joints and one
//! limb length), so the normal matrix has a fixed sparsity pattern whose symbolic analysis (AMD
//! ordering) is done once per person and reused by every iteration and by the re-solve after
//! outliers are removed. The values are gathered straight into the AMD-permuted matrix and the
//! factor's storage is kept, so a step permutes and allocates nothing. The robust term uses IRLS
//! weights ρ'(r²) (Gauss–Newton for the robust cost, as Ceres and scipy do without the
//! second-order correction), and steps are accepted on the true robust cost, evaluated without
//! Jacobians. A factorisation is the expensive part, so the solve stops when the quadratic model
//! promises less than the tolerance, and a step that overshoots is first shortened along its own
//! direction (the minimum of the parabola through the two costs and the slope) before the damping
//! is raised and the matrix factorised again.

use super::Track3d;
use crate::geometry::project_with_jacobian;
use crate::scene::{Camera, Layout};
use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Conj, Mat, Par, Side};
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;

const Z: (usize, [f64; 3]) = (0, [0.0; 3]);
/// The residual (in σ_I) standing for a projection behind the camera: the largest robust cost, no slope.
const BEHIND: f64 = 1e3;

#[derive(Debug, Clone, serde::Serialize)]
pub struct SolveParams {
    /// 2D detection noise (px).
    pub sigma_image: f64,
    /// Bone-length variation (m).
    pub sigma_limb: f64,
    /// Left/right difference (m).
    pub sigma_symmetry: f64,
    /// Speed variation (m/s).
    pub sigma_motion: f64,
    /// Cauchy scale of the reprojection residual (in σ_I units).
    pub robust: f64,
    /// Most Levenberg–Marquardt iterations.
    pub iterations: usize,
    /// Stop when an accepted step lowers the cost by less than this fraction (or the quadratic
    /// model promises less). 10⁻³: the late steps of the IRLS tail move joints by fractions of a
    /// millimetre at the median; on a tuning matrix (seed 4242) PCP and MPJPE came out the same as
    /// at 10⁻⁴ (99.28 vs 99.23 %, 23.3 mm both) with about half the factorisations.
    pub tolerance: f64,
    /// A joint unseen for longer than this (frames) stays missing rather than being invented (the
    /// per-frame baseline's interpolation; the complete solve bridges `max_gap_s` instead).
    pub max_gap: i64,
    /// Complete skeletons: every joint of every frame of a person's presence, gaps in their detections
    /// of up to `max_gap_s` bridged; joints that fewer than two views see are held by the priors.
    pub complete: bool,
    /// The longest gap in a person's detections (s) that the complete solve bridges.
    pub max_gap_s: f64,
    /// How far (m) a joint that fewer than two views see may move from its first guess (E_P: a weak
    /// prior that keeps such a joint where its neighbours in time and in the body put it, along the
    /// directions that the rays and the other terms leave free).
    pub sigma_prior: f64,
}

impl SolveParams {
    /// The paper's per-frame baseline (Table 7): image evidence and left/right symmetry within each
    /// frame, no temporal term, no person-wide limb lengths, no gap filling.
    pub fn per_frame(&self) -> SolveParams {
        SolveParams {
            sigma_limb: f64::INFINITY,
            sigma_motion: f64::INFINITY,
            max_gap: 0,
            complete: false,
            ..self.clone()
        }
    }
}

impl Default for SolveParams {
    fn default() -> Self {
        SolveParams {
            sigma_image: 4.0,
            sigma_limb: 0.01,
            sigma_symmetry: 0.02,
            sigma_motion: 1.0,
            robust: 3.0,
            iterations: 50,
            tolerance: 1e-3,
            max_gap: 10,
            complete: true,
            max_gap_s: 1.0,
            sigma_prior: 0.3,
        }
    }
}

/// One keypoint seen: joint variable, camera, camera frame, pixel, confidence.
pub struct Observation<'a> {
    pub var: usize,
    pub camera: &'a Camera,
    pub frame: usize,
    pub pixel: Vector2<f64>,
    pub weight: f64,
}

/// A residual row of the priors E_M, E_L and E_S: up to four joint variables (3 columns each) and
/// one limb length. (The image term E_I and the anchors E_P touch one joint each: they are added to
/// the joint's 3×3 block directly, without rows.)
struct Row {
    joints: [(usize, [f64; 3]); 4],
    n_joints: usize,
    /// Each joint enters through this one coordinate only (the velocity rows).
    axis: Option<usize>,
    limb: Option<(usize, f64)>,
    /// The residual, in its σ units.
    value: f64,
}

impl Row {
    /// (scalar column, ∂r/∂column) — the same list, in the same order, at every estimate.
    fn entries(&self, n_joint_vars: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        for &(v, d) in &self.joints[..self.n_joints] {
            match self.axis {
                Some(k) => out.push((3 * v + k, d[k])),
                None => out.extend((0..3).map(|k| (3 * v + k, d[k]))),
            }
        }
        if let Some((q, s)) = self.limb {
            out.push((3 * n_joint_vars + q, s));
        }
    }
}

/// The robust share of E of one image coordinate's residual r (in σ_I): confidence · c² ln(1 + r²/c²).
fn cauchy(weight: f64, r: f64, c: f64) -> f64 {
    weight * c * c * (r * r / (c * c)).ln_1p()
}

/// The normal matrix's fixed pattern (upper triangle), where each prior row's products land, each
/// joint's 3×3 block, and the symbolic Cholesky factorisation of that pattern. It depends only on
/// the variables and on which prior terms are on, so one person's solves share it (the re-solve
/// after outliers are removed too: observations and anchors touch only the joints' own blocks).
struct Normal {
    pattern: SymbolicSparseColMat<usize>,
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
    shape: (usize, usize),
}

/// The (a, b) coordinate pairs of a joint's upper 3×3 block, in `Normal::blocks` order.
const BLOCK: [(usize, usize); 6] = [(0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2)];

impl Normal {
    fn new(rows: &[Row], nv: usize, dim: usize) -> Option<Normal> {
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
        let pattern = SymbolicSparseColMat::new_checked(dim, dim, col_ptr.clone(), None, row_idx.clone());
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
    fn add_rows(&self, rows: &[Row], nv: usize, h: &mut [f64], g: &mut [f64]) {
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
    fn add_joint(&self, v: usize, d: [f64; 3], r: f64, w: f64, h: &mut [f64], g: &mut [f64]) {
        for k in 0..3 {
            g[3 * v + k] += w * d[k] * r;
        }
        for (&slot, &(a, b)) in self.blocks[v].iter().zip(&BLOCK) {
            h[slot as usize] += w * d[a] * d[b];
        }
    }

    /// Solves (H + λD) δ = −g, D = diag(H) (Marquardt's scaling); also returns δᵀDδ. `None` when
    /// the damped matrix is not positive definite.
    fn solve(&mut self, h: &[f64], g: &[f64], damping: f64, par: Par) -> Option<(Vec<f64>, f64)> {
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

/// Each limb's median length over the frames where both its ends were triangulated (0.3 m if never).
fn median_lengths(layout: Layout, init: &Track3d) -> Vec<f64> {
    (0..layout.spec().limbs.len())
        .map(|q| median_length(layout, init.values().map(|v| v.as_slice()), q).unwrap_or(0.3))
        .collect()
}

fn median_length<'v>(
    layout: Layout,
    frames: impl Iterator<Item = &'v [Option<Vector3<f64>>]>,
    q: usize,
) -> Option<f64> {
    let (a, b) = layout.spec().limbs[q];
    let mut l: Vec<f64> = frames.filter_map(|v| Some((v[a]? - v[b]?).norm())).collect();
    l.sort_by(f64::total_cmp);
    l.get(l.len() / 2).copied()
}

/// Each rigid pair's median distance and robust spread (1.4826 × the median absolute deviation)
/// over the frames where both its ends were triangulated; pairs seen in fewer than three are left out.
fn measured_rigid(layout: Layout, init: &Track3d) -> Vec<(usize, usize, f64, f64)> {
    let median = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    layout
        .spec()
        .rigid
        .iter()
        .filter_map(|&(a, b)| {
            let mut d: Vec<f64> = init.values().filter_map(|v| Some((v[a]? - v[b]?).norm())).collect();
            if d.len() < 3 {
                return None;
            }
            let m = median(&mut d);
            let mut dev: Vec<f64> = d.iter().map(|x| (x - m).abs()).collect();
            Some((a, b, m, 1.4826 * median(&mut dev)))
        })
        .collect()
}

type Unknowns = (Vec<Vector3<f64>>, Vec<f64>, Vec<(usize, usize, f64, f64)>);

/// The person's unknowns: which (frame, joint) has a variable, its index.
pub struct Problem<'a> {
    pub layout: Layout,
    pub vars: BTreeMap<(i64, usize), usize>,
    pub x: Vec<Vector3<f64>>,
    pub lengths: Vec<f64>,
    pub observations: Vec<Observation<'a>>,
    pub fps: f64,
    /// E_P: (variable, first guess) for the joints that the per-frame triangulation did not find.
    pub anchors: Vec<(usize, Vector3<f64>)>,
    /// The layout's rigid pairs: (a, b, distance, spread). Both measured over this person's frames
    /// where the two ends were triangulated (pairs measured in fewer than three are left out); E_L
    /// holds them like limbs, the distance an unknown of the solve (started at the median, so that
    /// triangulation noise does not bias it), each over its own measured spread.
    pub rigid: Vec<(usize, usize, f64, f64)>,
    /// The normal matrix's pattern and symbolic factorisation, kept for the next solve.
    normal: Option<Normal>,
    /// `vars` by frame (each joint's variable, if any) and the (t, t + 1) pairs of one joint: the
    /// prior rows are rebuilt at every trial step, and looking them up in `vars` was a tenth of it.
    by_frame: Vec<Vec<Option<usize>>>,
    consecutive: Vec<(usize, usize)>,
    /// Threads for the factorisation: sequential when people are solved in parallel already.
    pub parallelism: Par,
}

impl<'a> Problem<'a> {
    /// Variables where the initial track has the joint, plus gaps of ≤ `max_gap` frames filled
    /// by interpolation; limb lengths initialised to their median.
    pub fn new(layout: Layout, init: &Track3d, fps: f64, max_gap: i64) -> Problem<'a> {
        let mut vars = BTreeMap::new();
        let mut x = Vec::new();
        for j in 0..layout.joint_count() {
            let known: Vec<(i64, Vector3<f64>)> = init.iter().filter_map(|(t, v)| v[j].map(|p| (*t, p))).collect();
            for w in known.windows(2) {
                let ((t0, a), (t1, b)) = (w[0], w[1]);
                vars.insert((t0, j), x.len());
                x.push(a);
                if t1 - t0 > 1 && t1 - t0 <= max_gap {
                    for t in t0 + 1..t1 {
                        let s = (t - t0) as f64 / (t1 - t0) as f64;
                        vars.insert((t, j), x.len());
                        x.push(a + (b - a) * s);
                    }
                }
            }
            if let Some(&(t, p)) = known.last() {
                vars.insert((t, j), x.len());
                x.push(p);
            }
        }
        let lengths = median_lengths(layout, init);
        Problem::with(layout, init, vars, x, lengths, Vec::new(), fps)
    }

    /// A problem with no observations yet; the rigid pairs measured from `init`.
    fn with(
        layout: Layout,
        init: &Track3d,
        vars: BTreeMap<(i64, usize), usize>,
        x: Vec<Vector3<f64>>,
        lengths: Vec<f64>,
        anchors: Vec<(usize, Vector3<f64>)>,
        fps: f64,
    ) -> Problem<'a> {
        let rigid = measured_rigid(layout, init);
        let mut frames: BTreeMap<i64, Vec<Option<usize>>> = BTreeMap::new();
        for (&(t, j), &v) in &vars {
            frames.entry(t).or_insert_with(|| vec![None; layout.joint_count()])[j] = Some(v);
        }
        let consecutive = vars.iter().filter_map(|(&(t, j), &v)| vars.get(&(t + 1, j)).map(|&w| (v, w))).collect();
        Problem {
            layout,
            by_frame: frames.into_values().collect(),
            consecutive,
            vars,
            x,
            lengths,
            observations: Vec::new(),
            fps,
            anchors,
            rigid,
            normal: None,
            parallelism: Par::rayon(0),
        }
    }

    /// Variables for every joint of every frame of `guess` (frame → one first guess per joint);
    /// the joints that `init` (the per-frame triangulation) lacks are anchored to their guess (E_P).
    pub fn complete(layout: Layout, init: &Track3d, guess: &BTreeMap<i64, Vec<Vector3<f64>>>, fps: f64) -> Problem<'a> {
        let (mut vars, mut x, mut anchors) = (BTreeMap::new(), Vec::new(), Vec::new());
        for (&t, joints) in guess {
            for (j, g) in joints.iter().enumerate() {
                vars.insert((t, j), x.len());
                match init.get(&t).and_then(|v| v[j]) {
                    Some(p) => x.push(p),
                    None => {
                        anchors.push((x.len(), *g));
                        x.push(*g);
                    }
                }
            }
        }
        // a limb never triangulated starts at its length in the guess (which the body template placed)
        let guessed: Vec<Vec<Option<Vector3<f64>>>> =
            guess.values().map(|v| v.iter().map(|p| Some(*p)).collect()).collect();
        let lengths = (0..layout.spec().limbs.len())
            .map(|q| {
                median_length(layout, init.values().map(|v| v.as_slice()), q)
                    .or_else(|| median_length(layout, guessed.iter().map(|v| v.as_slice()), q))
                    .unwrap_or(0.3)
            })
            .collect();
        Problem::with(layout, init, vars, x, lengths, anchors, fps)
    }

    /// The prior rows E_M, E_L, E_S at the current estimate, into `rows` (cleared; its allocation is
    /// reused: the solve evaluates them at every trial step, tens of thousands of rows each time).
    fn prior_rows_into(&self, p: &SolveParams, rows: &mut Vec<Row>) {
        let spec = self.layout.spec();
        rows.clear();
        // E_M: constant velocity between consecutive frames (an infinite σ_M turns it off)
        for &(v, w) in self.consecutive.iter().filter(|_| p.sigma_motion.is_finite()) {
            let s = 1.0 / (p.sigma_motion / self.fps);
            let diff = (self.x[w] - self.x[v]) * s;
            for k in 0..3 {
                rows.push(Row {
                    joints: [(v, [-s; 3]), (w, [s; 3]), Z, Z],
                    n_joints: 2,
                    axis: Some(k),
                    limb: None,
                    value: diff[k],
                });
            }
        }
        // E_L and E_S per frame
        for frame in &self.by_frame {
            // two joints of this frame: their variables, the unit vector from b to a and the distance
            let pair = |a: usize, b: usize| -> Option<(usize, usize, Vector3<f64>, f64)> {
                let (va, vb) = (frame[a]?, frame[b]?);
                let d = self.x[va] - self.x[vb];
                let n = d.norm().max(1e-9);
                Some((va, vb, d / n, n))
            };
            let limb = |q: usize| pair(spec.limbs[q].0, spec.limbs[q].1);
            // r = (d̄ − |xa − xb|)/σ, d̄ the unknown in column `col`
            let distance_row =
                |(va, vb, u, n): (usize, usize, Vector3<f64>, f64), target: f64, s: f64, col: usize| Row {
                    joints: [(va, [-u.x * s, -u.y * s, -u.z * s]), (vb, [u.x * s, u.y * s, u.z * s]), Z, Z],
                    n_joints: 2,
                    axis: None,
                    limb: Some((col, s)),
                    value: (target - n) * s,
                };
            // (an infinite σ_L turns E_L off: the per-frame baseline has no person-wide lengths)
            for q in (0..spec.limbs.len()).filter(|_| p.sigma_limb.is_finite()) {
                if let Some(d) = limb(q) {
                    rows.push(distance_row(d, self.lengths[q], 1.0 / p.sigma_limb, q));
                }
            }
            // the rigid pairs: r = (d̄ − |xa − xb|)/σ, d̄ an unknown like L̄, σ this person's measured
            // spread (at least σ_L)
            let first_rigid = self.lengths.len();
            for (k, &(a, b, length, spread)) in self.rigid.iter().enumerate().filter(|_| p.sigma_limb.is_finite()) {
                if let Some(d) = pair(a, b) {
                    rows.push(distance_row(d, length, 1.0 / spread.max(p.sigma_limb), first_rigid + k));
                }
            }
            for &(l, r) in &spec.mirror_limbs {
                if let (Some((la, lb, lu, ln)), Some((ra, rb, ru, rn))) = (limb(l), limb(r)) {
                    let s = 1.0 / p.sigma_symmetry;
                    // r = (|l| − |r|)/σ_S touches the four joints of the two limbs
                    rows.push(Row {
                        joints: [
                            (la, [lu.x * s, lu.y * s, lu.z * s]),
                            (lb, [-lu.x * s, -lu.y * s, -lu.z * s]),
                            (ra, [-ru.x * s, -ru.y * s, -ru.z * s]),
                            (rb, [ru.x * s, ru.y * s, ru.z * s]),
                        ],
                        n_joints: 4,
                        axis: None,
                        limb: None,
                        value: (ln - rn) * s,
                    });
                }
            }
        }
    }

    /// E at the current estimate, the prior rows left in `rows` (for the linearisation, when the
    /// estimate is kept). Trial steps need only this: the image term is projected without Jacobians.
    fn cost_into(&self, p: &SolveParams, rows: &mut Vec<Row>) -> f64 {
        self.prior_rows_into(p, rows);
        let c = p.robust;
        let mut e: f64 = rows.iter().map(|r| r.value * r.value).sum();
        // E_P: the weak prior of the joints without a triangulation
        if p.sigma_prior.is_finite() {
            e += self.anchors.iter().map(|(v, g)| (self.x[*v] - g).norm_squared()).sum::<f64>() / p.sigma_prior.powi(2);
        }
        // E_I: reprojection, robust per image coordinate
        for o in &self.observations {
            e += match crate::geometry::project(o.camera, o.frame, self.x[o.var]) {
                Some(px) => {
                    let r = (px - o.pixel) / p.sigma_image;
                    cauchy(o.weight, r.x, c) + cauchy(o.weight, r.y, c)
                }
                None => 2.0 * cauchy(o.weight, BEHIND, c),
            };
        }
        e
    }

    /// JᵀWJ (the normal pattern's values) and JᵀWr at the current estimate, `rows` being its prior
    /// rows. The robust term uses IRLS weights ρ'(r²).
    fn linearize(&self, p: &SolveParams, normal: &Normal, rows: &[Row]) -> (Vec<f64>, Vec<f64>) {
        let (nv, dim) = self.dims();
        let mut h = vec![0.0; normal.pattern.row_idx().len()];
        let mut g = vec![0.0; dim];
        normal.add_rows(rows, nv, &mut h, &mut g);
        if p.sigma_prior.is_finite() {
            let s = 1.0 / p.sigma_prior;
            for &(v, guess) in &self.anchors {
                for k in 0..3 {
                    let mut d = [0.0; 3];
                    d[k] = s;
                    normal.add_joint(v, d, (self.x[v][k] - guess[k]) * s, 1.0, &mut h, &mut g);
                }
            }
        }
        let c2 = p.robust * p.robust;
        for o in &self.observations {
            // behind the camera: the largest cost and no slope (nothing to add)
            let Some((px, j)) = project_with_jacobian(o.camera, o.frame, self.x[o.var]) else { continue };
            let r = (px - o.pixel) / p.sigma_image;
            for c in 0..2 {
                let d = [j[(c, 0)] / p.sigma_image, j[(c, 1)] / p.sigma_image, j[(c, 2)] / p.sigma_image];
                let w = o.weight / (1.0 + r[c] * r[c] / c2);
                normal.add_joint(o.var, d, r[c], w, &mut h, &mut g);
            }
        }
        (h, g)
    }

    fn dims(&self) -> (usize, usize) {
        (self.x.len(), 3 * self.x.len() + self.lengths.len() + self.rigid.len())
    }

    /// This problem's normal pattern: the one kept from the last solve while it fits, else built.
    fn normal_for(&mut self, rows: &[Row]) -> Option<Normal> {
        let (nv, dim) = self.dims();
        match self.normal.take() {
            Some(n) if n.shape == (rows.len(), dim) => Some(n),
            _ => Normal::new(rows, nv, dim),
        }
    }

    /// ∇E over [joints…, limb lengths…] (for tests of the Jacobian).
    pub fn gradient(&mut self, p: &SolveParams) -> Vec<f64> {
        let mut rows = Vec::new();
        self.cost_into(p, &mut rows);
        let Some(normal) = self.normal_for(&rows) else { return vec![0.0; self.dims().1] };
        let (_, g) = self.linearize(p, &normal, &rows);
        self.normal = Some(normal);
        // E = Σ w r²: ∇E = 2 Jᵀ W r (for the robust rows with W = ρ'(r²))
        g.into_iter().map(|x| 2.0 * x).collect()
    }

    /// E at the current estimate (the robust cost itself).
    pub fn energy(&self, p: &SolveParams) -> f64 {
        self.cost_into(p, &mut Vec::new())
    }

    /// Every unknown's value (joints, limb lengths, rigid distances), to go back to after a step.
    fn unknowns(&self) -> Unknowns {
        (self.x.clone(), self.lengths.clone(), self.rigid.clone())
    }

    fn set_unknowns(&mut self, (x, lengths, rigid): Unknowns) {
        (self.x, self.lengths, self.rigid) = (x, lengths, rigid);
    }

    /// x += α·δ.
    fn step(&mut self, delta: &[f64], alpha: f64) {
        let nv = self.x.len();
        for v in 0..nv {
            self.x[v] += Vector3::new(delta[3 * v], delta[3 * v + 1], delta[3 * v + 2]) * alpha;
        }
        for (l, x) in self.lengths.iter_mut().enumerate() {
            *x += alpha * delta[3 * nv + l];
        }
        let first_rigid = 3 * nv + self.lengths.len();
        for (k, r) in self.rigid.iter_mut().enumerate() {
            r.2 += alpha * delta[first_rigid + k];
        }
    }

    /// Levenberg–Marquardt; returns the energy after each accepted step.
    pub fn solve(&mut self, p: &SolveParams) -> Vec<f64> {
        let (_, dim) = self.dims();
        let mut rows = Vec::new();
        let mut trial = Vec::new();
        let mut history = vec![self.cost_into(p, &mut rows)];
        if dim == 0 {
            return history;
        }
        let Some(mut normal) = self.normal_for(&rows) else { return history };
        let mut damping = 1e-4;
        'outer: for _ in 0..p.iterations {
            let (h, g) = self.linearize(p, &normal, &rows);
            let last = *history.last().expect("not empty");
            loop {
                if damping > 1e10 {
                    break 'outer;
                }
                let Some((delta, d_delta)) = normal.solve(&h, &g, damping, self.parallelism) else {
                    damping *= 10.0;
                    continue;
                };
                // the quadratic model's decrease: E ≈ E₀ + 2gᵀδ + δᵀHδ with (H + λD)δ = −g gives
                // E₀ − E(δ) = −gᵀδ + λ·δᵀDδ. Below the tolerance no step can be worth its factorisation.
                let g_delta: f64 = g.iter().zip(&delta).map(|(a, b)| a * b).sum();
                if -g_delta + damping * d_delta < p.tolerance * last {
                    break 'outer;
                }
                let before = self.unknowns();
                self.step(&delta, 1.0);
                let e = self.cost_into(p, &mut trial);
                if e < last {
                    std::mem::swap(&mut rows, &mut trial);
                    history.push(e);
                    damping = (damping * 0.3).max(1e-12);
                    if (last - e) / last.max(1e-300) < p.tolerance {
                        break 'outer;
                    }
                    break;
                }
                // Too far: before a new factorisation, the minimum of the parabola through E(0),
                // E'(0) = 2gᵀδ and E(1) along the same direction (a backtracking line search step).
                self.set_unknowns(before.clone());
                let (slope, curvature) = (2.0 * g_delta, e - last - 2.0 * g_delta);
                if slope < 0.0 && curvature > 0.0 && curvature.is_finite() {
                    let alpha = (-slope / (2.0 * curvature)).clamp(0.1, 0.5);
                    self.step(&delta, alpha);
                    let e = self.cost_into(p, &mut trial);
                    if e < last {
                        std::mem::swap(&mut rows, &mut trial);
                        history.push(e);
                        if (last - e) / last.max(1e-300) < p.tolerance {
                            break 'outer;
                        }
                        break;
                    }
                    self.set_unknowns(before);
                }
                damping *= 10.0;
            }
        }
        self.normal = Some(normal);
        history
    }

    pub fn track(&self) -> Track3d {
        let mut t = Track3d::new();
        for (&(f, j), &v) in &self.vars {
            t.entry(f).or_insert_with(|| vec![None; self.layout.joint_count()])[j] = Some(self.x[v]);
        }
        t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::project;
    use crate::scene::{Distortion, Extrinsics};
    use nalgebra::Matrix3;

    fn cams() -> Vec<Camera> {
        (0..4)
            .map(|i| {
                let a = i as f64 * std::f64::consts::FRAC_PI_2 + 0.3;
                let c = Vector3::new(5.0 * a.cos(), 5.0 * a.sin(), 1.6);
                Camera {
                    name: format!("c{i}"),
                    width: 960,
                    height: 540,
                    fps: Some(30.0),
                    k: Matrix3::new(700.0, 0.0, 480.0, 0.0, 700.0, 270.0, 0.0, 0.0, 1.0),
                    distortion: Distortion { coeffs: [-0.05, 0.01, 0.0, 0.0, 0.0], fisheye: false },
                    extrinsics: Extrinsics::Static(crate::geometry::look_at(c, Vector3::new(0.0, 0.0, 1.0), 0.0)),
                    calibrated: true,
                }
            })
            .collect()
    }

    /// A symmetric standing COCO-18 skeleton (constant limb lengths, equal left and right).
    fn skeleton(shift: Vector3<f64>) -> Vec<Vector3<f64>> {
        let b = crate::synth::Body {
            height: 1.75,
            thigh: 0.43,
            shin: 0.43,
            upper_arm: 0.3,
            forearm: 0.27,
            shoulder_half: 0.18,
            hip_half: 0.1,
            girth: 0.16,
        };
        let s = crate::synth::PoseState { x: shift.x, y: shift.y, heading: 0.4, speed: 0.0, phase: 0.0 };
        crate::synth::pose_joints(&b, &s).for_layout(Layout::Coco18)
    }

    fn problem<'a>(
        cams: &'a [Camera],
        frames: i64,
        noise: f64,
        init_error: f64,
    ) -> (Problem<'a>, Vec<Vec<Vector3<f64>>>) {
        let mut rng = crate::synth::Rng::new(5);
        let truth: Vec<Vec<Vector3<f64>>> = (0..frames).map(|_| skeleton(Vector3::zeros())).collect();
        let mut init = Track3d::new();
        for (t, joints) in truth.iter().enumerate() {
            init.insert(
                t as i64,
                joints
                    .iter()
                    .map(|x| Some(x + Vector3::new(rng.normal(), rng.normal(), rng.normal()) * init_error))
                    .collect(),
            );
        }
        let mut p = Problem::new(Layout::Coco18, &init, 30.0, 10);
        for (t, joints) in truth.iter().enumerate() {
            for (j, x) in joints.iter().enumerate() {
                for c in cams {
                    let px = project(c, 0, *x).unwrap() + Vector2::new(rng.normal(), rng.normal()) * noise;
                    p.observations.push(Observation {
                        var: p.vars[&(t as i64, j)],
                        camera: c,
                        frame: 0,
                        pixel: px,
                        weight: 1.0,
                    });
                }
            }
        }
        (p, truth)
    }

    #[test]
    fn recovers_a_known_skeleton_from_exact_projections() {
        let cams = cams();
        let (mut p, truth) = problem(&cams, 5, 0.0, 0.03);
        let history = p.solve(&SolveParams { iterations: 50, ..Default::default() });
        assert!(history.windows(2).all(|w| w[1] <= w[0]), "energy never rises: {history:?}");
        let track = p.track();
        let err = track
            .iter()
            .flat_map(|(t, v)| v.iter().zip(&truth[*t as usize]).map(|(a, b)| (a.unwrap() - b).norm()))
            .fold(0.0, f64::max);
        assert!(err < 1e-6, "max joint error {err}");
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let cams = cams();
        let (mut p, _) = problem(&cams, 4, 2.0, 0.05);
        // E is the robust cost itself, so its finite differences check the IRLS-weighted gradient too
        let sp = SolveParams::default();
        let g = p.gradient(&sp);
        let h = 1e-6;
        for &i in &[0usize, 7, 31, 100, 3 * p.x.len() + 2] {
            let bump = |p: &mut Problem, d: f64| {
                if i < 3 * p.x.len() {
                    p.x[i / 3][i % 3] += d;
                } else {
                    p.lengths[i - 3 * p.x.len()] += d;
                }
            };
            bump(&mut p, h);
            let up = p.energy(&sp);
            bump(&mut p, -2.0 * h);
            let down = p.energy(&sp);
            bump(&mut p, h);
            let fd = (up - down) / (2.0 * h);
            assert!((fd - g[i]).abs() <= 1e-3 * fd.abs().max(1.0), "parameter {i}: analytic {} vs numeric {fd}", g[i]);
        }
    }

    #[test]
    fn one_camera_for_a_stretch_does_not_blow_up() {
        let cams = cams();
        let (mut p, truth) = problem(&cams, 30, 2.0, 0.02);
        // frames 10–19 are seen by the first camera only
        let first: *const Camera = &cams[0];
        let keep: std::collections::HashSet<usize> =
            p.vars.iter().filter(|((t, _), _)| (10..20).contains(t)).map(|(_, v)| *v).collect();
        p.observations.retain(|o| !keep.contains(&o.var) || std::ptr::eq(o.camera, first));
        p.solve(&SolveParams::default());
        let track = p.track();
        let spec = Layout::Coco18.spec();
        for t in 10..20 {
            let v = &track[&t];
            for (j, x) in v.iter().enumerate() {
                assert!((x.unwrap() - truth[t as usize][j]).norm() < 0.25, "frame {t} joint {j} far off");
            }
            for (q, &(a, b)) in spec.limbs.iter().enumerate() {
                let l = (v[a].unwrap() - v[b].unwrap()).norm();
                assert!((l - p.lengths[q]).abs() < 0.03, "frame {t} limb {q}: {l} vs {}", p.lengths[q]);
            }
        }
    }

    #[test]
    fn a_torso_seen_by_one_camera_keeps_its_measured_shape() {
        let cams = cams();
        let (mut p, truth) = problem(&cams, 12, 1.0, 0.0);
        let j = |n: &str| Layout::Coco18.joint_index(n).unwrap();
        let (ls, rs, lh, rh) = (j("LShoulder"), j("RShoulder"), j("LHip"), j("RHip"));
        // the rigid pairs are this person's own measured distances
        let width = (truth[0][ls] - truth[0][rs]).norm();
        let measured = p.rigid.iter().find(|r| (r.0, r.1) == (ls, rs)).expect("shoulder width measured");
        assert!((measured.2 - width).abs() < 0.01, "shoulder width {} vs {width}", measured.2);
        // frames 4–7: one camera sees the person, and the right shoulder and hip start 25 cm off
        // along that camera's ray (a wrong depth, which the one view cannot see and a limb's length
        // from the neck allows); no motion term to pull them back from the frames around
        let first: *const Camera = &cams[0];
        let stretch: std::collections::HashSet<usize> =
            p.vars.iter().filter(|((t, _), _)| (4..8).contains(t)).map(|(_, v)| *v).collect();
        p.observations.retain(|o| !stretch.contains(&o.var) || std::ptr::eq(o.camera, first));
        let centre = cams[0].pose(0).centre();
        for t in 4..8 {
            for k in [rs, rh] {
                let v = p.vars[&(t, k)];
                let ray = (p.x[v] - centre).normalize();
                p.x[v] -= ray * 0.25;
            }
        }
        p.solve(&SolveParams { sigma_motion: f64::INFINITY, ..Default::default() });
        let track = p.track();
        for t in 4..8usize {
            let (v, want) = (&track[&(t as i64)], &truth[t]);
            for (a, b) in [(ls, rs), (lh, rh), (ls, rh), (rs, lh)] {
                let (got, true_d) = ((v[a].unwrap() - v[b].unwrap()).norm(), (want[a] - want[b]).norm());
                assert!((got - true_d).abs() < 0.02, "frame {t}: joints {a}–{b} {got:.3} m apart, truly {true_d:.3}");
            }
        }
    }

    #[test]
    fn limb_and_motion_terms_steady_noisy_skeletons() {
        let cams = cams();
        let (mut p, truth) = problem(&cams, 30, 3.0, 0.0);
        // per-frame least squares alone: only the image term
        let image_only = SolveParams { sigma_limb: 1e6, sigma_symmetry: 1e6, sigma_motion: 1e6, ..Default::default() };
        let (mut q, _) = problem(&cams, 30, 3.0, 0.0);
        q.solve(&image_only);
        p.solve(&SolveParams::default());
        let jitter = |tr: &Track3d| -> f64 {
            let spec = Layout::Coco18.spec();
            let mut dev = 0.0;
            for &(a, b) in &spec.limbs {
                let l: Vec<f64> = tr.values().map(|v| (v[a].unwrap() - v[b].unwrap()).norm()).collect();
                let m = l.iter().sum::<f64>() / l.len() as f64;
                dev += (l.iter().map(|x| (x - m).powi(2)).sum::<f64>() / l.len() as f64).sqrt();
            }
            dev / spec.limbs.len() as f64
        };
        let (with, without) = (jitter(&p.track()), jitter(&q.track()));
        assert!(with < 0.5 * without, "bone jitter {with} with the priors vs {without} without");
        let err = |tr: &Track3d| {
            tr.iter()
                .flat_map(|(t, v)| v.iter().zip(&truth[*t as usize]).map(|(a, b)| (a.unwrap() - b).norm()))
                .sum::<f64>()
        };
        assert!(err(&p.track()) < err(&q.track()));
    }
}
