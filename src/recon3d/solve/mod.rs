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
//!
//! Here: the parameters, the person's unknowns ([`Problem`]) and the Levenberg–Marquardt loop;
//! `rows` the prior terms' residual rows, `normal` the normal matrix and its factorisation,
//! `measure` the lengths and distances measured from the per-frame triangulation.

mod measure;
mod normal;
mod rows;

use super::Track3d;
use crate::geometry::project_with_jacobian;
use crate::scene::{Camera, Layout};
use faer::Par;
use measure::{measured_rigid, median_length, median_lengths};
use nalgebra::{Vector2, Vector3};
use normal::Normal;
use rows::Row;
use std::collections::BTreeMap;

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
    /// A person present longer than this (s) is solved in windows of about this length, each
    /// sharing `overlap_s` with the next, the two solutions cross-faded there: one system over an
    /// hour would hold millions of unknowns (and their factor) at once, while E's terms reach only
    /// the next frame and the person's limb lengths, which a minute measures as well as an hour.
    pub window_s: f64,
    /// Longer than `max_gap_s`, so that every gap that is bridged lies whole inside one window.
    pub overlap_s: f64,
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
            window_s: 60.0,
            overlap_s: 4.0,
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

/// The robust share of E of one image coordinate's residual r (in σ_I): confidence · c² ln(1 + r²/c²).
fn cauchy(weight: f64, r: f64, c: f64) -> f64 {
    weight * c * c * (r * r / (c * c)).ln_1p()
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
mod tests;
