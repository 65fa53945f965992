//! The spatiotemporal skeleton (paper §5.2, Table 6): for one person over the whole sequence,
//! minimise E = E_I + E_L + E_S + E_M over the joints K and the mean limb lengths L̄ — robust
//! (Cauchy) reprojection residuals over σ_I, limb lengths against L̄ over σ_L, left/right limb
//! symmetry over σ_S, and constant velocity (first differences over σ_M·Δt).
//!
//! Levenberg–Marquardt on the sparse normal equations JᵀWJ + λ·diag, factorised by faer's sparse
//! Cholesky: the Jacobian is block-banded in time (a residual touches at most four joints and one
//! limb length), so the normal matrix has a fixed sparsity pattern whose symbolic analysis (AMD
//! ordering) is done once per person and reused by every iteration. The robust term uses IRLS
//! weights ρ'(r²) (Gauss–Newton for the robust cost, as Ceres and scipy do without the second-order
//! correction), and steps are accepted on the true robust cost.

use super::Track3d;
use crate::geometry::project_with_jacobian;
use crate::scene::{Camera, Layout};
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Llt, SymbolicLlt};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat};
use faer::{Mat, Side};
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
    /// Stop when an accepted step lowers the cost by less than this fraction.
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
            tolerance: 1e-4,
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

/// A residual row: up to four joint variables (3 columns each) and one limb length.
struct Row {
    joints: [(usize, [f64; 3]); 4],
    n_joints: usize,
    /// Each joint enters through this one coordinate only (the velocity rows).
    axis: Option<usize>,
    limb: Option<(usize, f64)>,
    /// The residual, in its σ units.
    value: f64,
    /// The keypoint's confidence (image rows), else 1.
    weight: f64,
    /// Image rows carry the Cauchy ρ; the prior rows are plain squares.
    robust: bool,
}

impl Row {
    /// This row's share of E: confidence · c² ln(1 + r²/c²) for image rows, r² for the priors.
    fn cost(&self, c: f64) -> f64 {
        if self.robust {
            self.weight * c * c * (self.value * self.value / (c * c)).ln_1p()
        } else {
            self.weight * self.value * self.value
        }
    }
    /// The IRLS weight ρ'(r²) · confidence.
    fn irls(&self, c: f64) -> f64 {
        if self.robust {
            self.weight / (1.0 + self.value * self.value / (c * c))
        } else {
            self.weight
        }
    }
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

/// The normal matrix's fixed pattern (upper triangle), where each row's products land, and the
/// symbolic Cholesky factorisation of that pattern.
struct Normal {
    pattern: SymbolicSparseColMat<usize>,
    symbolic: SymbolicLlt<usize>,
    /// For each row, for each entry pair (a, b) with column(a) ≤ column(b): its slot in the values.
    slots: Vec<u32>,
    diagonal: Vec<usize>,
}

impl Normal {
    fn new(rows: &[Row], nv: usize, dim: usize) -> Option<Normal> {
        let mut pairs: Vec<(u32, u32)> = (0..dim as u32).map(|i| (i, i)).collect(); // (column, row)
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
        pairs.sort_unstable();
        pairs.dedup();
        let mut col_ptr = vec![0usize; dim + 1];
        for &(c, _) in &pairs {
            col_ptr[c as usize + 1] += 1;
        }
        for i in 0..dim {
            col_ptr[i + 1] += col_ptr[i];
        }
        let row_idx: Vec<usize> = pairs.iter().map(|&(_, r)| r as usize).collect();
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
        let diagonal = (0..dim).map(|i| find(i, i)).collect();
        let pattern = SymbolicSparseColMat::new_checked(dim, dim, col_ptr, None, row_idx);
        let symbolic = SymbolicLlt::try_new(pattern.as_ref(), Side::Upper).ok()?;
        Some(Normal { pattern, symbolic, slots, diagonal })
    }

    /// JᵀWJ (upper triangle values) and the gradient JᵀWr at the rows' estimate.
    fn assemble(&self, rows: &[Row], nv: usize, dim: usize, c: f64) -> (Vec<f64>, Vec<f64>) {
        let mut h = vec![0.0; self.pattern.row_idx().len()];
        let mut g = vec![0.0; dim];
        let mut e = Vec::new();
        let mut slot = self.slots.iter();
        for r in rows {
            let w = r.irls(c);
            r.entries(nv, &mut e);
            for a in &e {
                g[a.0] += w * a.1 * r.value;
                for b in &e {
                    if a.0 <= b.0 {
                        h[*slot.next().expect("one slot per pair") as usize] += w * a.1 * b.1;
                    }
                }
            }
        }
        (h, g)
    }

    /// Solves (H + λ·diag(H)) δ = −g; `None` when the damped matrix is not positive definite.
    fn solve(&self, h: &[f64], g: &[f64], damping: f64) -> Option<Vec<f64>> {
        let mut vals = h.to_vec();
        let scale = self.diagonal.iter().map(|&i| h[i]).fold(0.0, f64::max).max(1e-12);
        for &i in &self.diagonal {
            // Marquardt's scaling, with a floor for variables the rows barely touch
            vals[i] += damping * h[i].max(1e-9 * scale);
        }
        let mat = SparseColMatRef::new(self.pattern.as_ref(), &vals);
        let llt = Llt::try_new_with_symbolic(self.symbolic.clone(), mat, Side::Upper).ok()?;
        let mut rhs = Mat::from_fn(g.len(), 1, |i, _| -g[i]);
        llt.solve_in_place(rhs.as_mut());
        let delta: Vec<f64> = (0..g.len()).map(|i| rhs[(i, 0)]).collect();
        delta.iter().all(|d| d.is_finite()).then_some(delta)
    }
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
        Problem { layout, vars, x, lengths, observations: Vec::new(), fps, anchors: Vec::new() }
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
        Problem { layout, vars, x, lengths, observations: Vec::new(), fps, anchors }
    }

    fn rows(&self, p: &SolveParams) -> Vec<Row> {
        let mut rows = Vec::new();
        self.rows_into(p, &mut rows);
        rows
    }

    /// The residual rows at the current estimate, into `rows` (cleared; its allocation is reused:
    /// the solve evaluates them at every trial step, tens of thousands of rows each time).
    fn rows_into(&self, p: &SolveParams, rows: &mut Vec<Row>) {
        let spec = self.layout.spec();
        rows.clear();
        // E_P: the weak prior of the joints without a triangulation, per coordinate
        for &(v, g) in self.anchors.iter().filter(|_| p.sigma_prior.is_finite()) {
            let s = 1.0 / p.sigma_prior;
            for k in 0..3 {
                rows.push(Row {
                    joints: [(v, [s; 3]), Z, Z, Z],
                    n_joints: 1,
                    axis: Some(k),
                    limb: None,
                    value: (self.x[v][k] - g[k]) * s,
                    weight: 1.0,
                    robust: false,
                });
            }
        }
        // E_I: reprojection, one robust row per image coordinate
        for o in &self.observations {
            let (e, d) = match project_with_jacobian(o.camera, o.frame, self.x[o.var]) {
                Some((px, j)) => ((px - o.pixel) / p.sigma_image, j / p.sigma_image),
                None => (Vector2::new(BEHIND, BEHIND), nalgebra::Matrix2x3::zeros()),
            };
            for c in 0..2 {
                rows.push(Row {
                    joints: [(o.var, [d[(c, 0)], d[(c, 1)], d[(c, 2)]]), Z, Z, Z],
                    n_joints: 1,
                    axis: None,
                    limb: None,
                    value: e[c],
                    weight: o.weight,
                    robust: true,
                });
            }
        }
        for (&(t, j), &v) in &self.vars {
            // E_M: constant velocity between consecutive frames (an infinite σ_M turns it off)
            if let (true, Some(&w)) = (p.sigma_motion.is_finite(), self.vars.get(&(t + 1, j))) {
                let s = 1.0 / (p.sigma_motion / self.fps);
                let diff = (self.x[w] - self.x[v]) * s;
                for k in 0..3 {
                    rows.push(Row {
                        joints: [(v, [-s; 3]), (w, [s; 3]), Z, Z],
                        n_joints: 2,
                        axis: Some(k),
                        limb: None,
                        value: diff[k],
                        weight: 1.0,
                        robust: false,
                    });
                }
            }
        }
        // E_L and E_S per frame
        let frames: std::collections::BTreeSet<i64> = self.vars.keys().map(|k| k.0).collect();
        for t in frames {
            let limb = |q: usize| -> Option<(usize, usize, Vector3<f64>, f64)> {
                let (a, b) = spec.limbs[q];
                let (&va, &vb) = (self.vars.get(&(t, a))?, self.vars.get(&(t, b))?);
                let d = self.x[va] - self.x[vb];
                let n = d.norm().max(1e-9);
                Some((va, vb, d / n, n))
            };
            // (an infinite σ_L turns E_L off: the per-frame baseline has no person-wide lengths)
            for q in (0..spec.limbs.len()).filter(|_| p.sigma_limb.is_finite()) {
                if let Some((va, vb, u, n)) = limb(q) {
                    let s = 1.0 / p.sigma_limb;
                    // r = (L̄ − |xa − xb|)/σ
                    rows.push(Row {
                        joints: [(va, [-u.x * s, -u.y * s, -u.z * s]), (vb, [u.x * s, u.y * s, u.z * s]), Z, Z],
                        n_joints: 2,
                        axis: None,
                        limb: Some((q, s)),
                        value: (self.lengths[q] - n) * s,
                        weight: 1.0,
                        robust: false,
                    });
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
                        weight: 1.0,
                        robust: false,
                    });
                }
            }
        }
    }

    fn dims(&self) -> (usize, usize) {
        (self.x.len(), 3 * self.x.len() + self.lengths.len())
    }

    /// ∇E over [joints…, limb lengths…] (for tests of the Jacobian).
    pub fn gradient(&self, p: &SolveParams) -> Vec<f64> {
        let (nv, dim) = self.dims();
        let mut g = vec![0.0; dim];
        let mut e = Vec::new();
        for r in self.rows(p) {
            let w = 2.0 * r.irls(p.robust) * r.value;
            r.entries(nv, &mut e);
            for &(c, d) in &e {
                g[c] += w * d;
            }
        }
        g
    }

    /// E at the current estimate (the robust cost itself).
    pub fn energy(&self, p: &SolveParams) -> f64 {
        self.rows(p).iter().map(|r| r.cost(p.robust)).sum()
    }

    fn step(&mut self, delta: &[f64]) {
        let nv = self.x.len();
        for v in 0..nv {
            self.x[v] += Vector3::new(delta[3 * v], delta[3 * v + 1], delta[3 * v + 2]);
        }
        for (l, x) in self.lengths.iter_mut().enumerate() {
            *x += delta[3 * nv + l];
        }
    }

    /// Levenberg–Marquardt; returns the energy after each accepted step.
    pub fn solve(&mut self, p: &SolveParams) -> Vec<f64> {
        let (nv, dim) = self.dims();
        let mut rows = self.rows(p);
        let mut trial = Vec::with_capacity(rows.len());
        let mut history = vec![rows.iter().map(|r| r.cost(p.robust)).sum::<f64>()];
        if dim == 0 {
            return history;
        }
        let Some(normal) = Normal::new(&rows, nv, dim) else { return history };
        let mut damping = 1e-4;
        'outer: for _ in 0..p.iterations {
            let (h, g) = normal.assemble(&rows, nv, dim, p.robust);
            let last = *history.last().expect("not empty");
            loop {
                if damping > 1e10 {
                    break 'outer;
                }
                let Some(delta) = normal.solve(&h, &g, damping) else {
                    damping *= 10.0;
                    continue;
                };
                let before = (self.x.clone(), self.lengths.clone());
                self.step(&delta);
                self.rows_into(p, &mut trial);
                let e: f64 = trial.iter().map(|r| r.cost(p.robust)).sum();
                if e < last {
                    std::mem::swap(&mut rows, &mut trial);
                    history.push(e);
                    damping = (damping * 0.3).max(1e-12);
                    if (last - e) / last.max(1e-300) < p.tolerance {
                        break 'outer;
                    }
                    break;
                }
                (self.x, self.lengths) = before;
                damping *= 10.0;
            }
        }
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
