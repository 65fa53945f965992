//! The spatiotemporal skeleton (paper §5.2, Table 6): for one person over the whole sequence,
//! minimise E = E_I + E_L + E_S + E_M over the joints K and the mean limb lengths L̄ — robust
//! (Cauchy) reprojection residuals over σ_I, limb lengths against L̄ over σ_L, left/right limb
//! symmetry over σ_S, and constant velocity (first differences over σ_M·Δt). Levenberg–Marquardt on
//! the normal equations, solved matrix-free by block-Jacobi preconditioned conjugate gradients: the
//! Jacobian is block-banded in time (a residual touches at most two joints and one limb length), so
//! no dense matrix of the sequence is ever formed.

use super::Track3d;
use crate::geometry::project;
use crate::scene::{Camera, Layout};
use nalgebra::{Vector2, Vector3};
use std::collections::BTreeMap;

const Z: (usize, [f64; 3]) = (0, [0.0; 3]);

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
    pub iterations: usize,
    /// A joint unseen for longer than this (frames) stays missing rather than being invented.
    pub max_gap: i64,
}

impl Default for SolveParams {
    fn default() -> Self {
        SolveParams {
            sigma_image: 4.0,
            sigma_limb: 0.01,
            sigma_symmetry: 0.02,
            sigma_motion: 1.0,
            robust: 3.0,
            iterations: 15,
            max_gap: 10,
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
    limb: Option<(usize, f64)>,
    value: f64,
    weight: f64,
}

/// The person's unknowns: which (frame, joint) has a variable, its index.
pub struct Problem<'a> {
    pub layout: Layout,
    pub vars: BTreeMap<(i64, usize), usize>,
    pub x: Vec<Vector3<f64>>,
    pub lengths: Vec<f64>,
    pub observations: Vec<Observation<'a>>,
    pub fps: f64,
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
        let spec = layout.spec();
        let lengths = spec
            .limbs
            .iter()
            .map(|&(a, b)| {
                let mut l: Vec<f64> = init.values().filter_map(|v| Some((v[a]? - v[b]?).norm())).collect();
                l.sort_by(f64::total_cmp);
                l.get(l.len() / 2).copied().unwrap_or(0.3)
            })
            .collect();
        Problem { layout, vars, x, lengths, observations: Vec::new(), fps }
    }

    fn rows(&self, p: &SolveParams) -> Vec<Row> {
        let spec = self.layout.spec();
        let mut rows = Vec::new();
        // E_I: reprojection, Jacobian by central differences (distortion included), Cauchy IRLS weight
        for o in &self.observations {
            let x = self.x[o.var];
            let Some(px) = project(o.camera, o.frame, x) else { continue };
            let e = (px - o.pixel) / p.sigma_image;
            let r2 = e.norm_squared() / (p.robust * p.robust);
            let robust = 1.0 / (1.0 + r2);
            let h = 1e-5;
            let mut d = [[0.0f64; 3]; 2];
            for k in 0..3 {
                let mut dx = Vector3::zeros();
                dx[k] = h;
                let (Some(a), Some(b)) = (project(o.camera, o.frame, x + dx), project(o.camera, o.frame, x - dx))
                else {
                    continue;
                };
                let g = (a - b) / (2.0 * h * p.sigma_image);
                d[0][k] = g.x;
                d[1][k] = g.y;
            }
            for c in 0..2 {
                rows.push(Row {
                    joints: [(o.var, d[c]), Z, Z, Z],
                    n_joints: 1,
                    limb: None,
                    value: e[c],
                    weight: o.weight * robust,
                });
            }
        }
        for (&(t, j), &v) in &self.vars {
            // E_M: constant velocity between consecutive frames
            if let Some(&w) = self.vars.get(&(t + 1, j)) {
                let s = 1.0 / (p.sigma_motion / self.fps);
                let diff = (self.x[w] - self.x[v]) * s;
                for k in 0..3 {
                    let mut a = [0.0; 3];
                    a[k] = -s;
                    let mut b = [0.0; 3];
                    b[k] = s;
                    rows.push(Row {
                        joints: [(v, a), (w, b), Z, Z],
                        n_joints: 2,
                        limb: None,
                        value: diff[k],
                        weight: 1.0,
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
            for q in 0..spec.limbs.len() {
                if let Some((va, vb, u, n)) = limb(q) {
                    let s = 1.0 / p.sigma_limb;
                    // r = (L̄ − |xa − xb|)/σ
                    rows.push(Row {
                        joints: [(va, [-u.x * s, -u.y * s, -u.z * s]), (vb, [u.x * s, u.y * s, u.z * s]), Z, Z],
                        n_joints: 2,
                        limb: Some((q, s)),
                        value: (self.lengths[q] - n) * s,
                        weight: 1.0,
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
                        limb: None,
                        value: (ln - rn) * s,
                        weight: 1.0,
                    });
                }
            }
        }
        rows
    }

    /// ∇E = 2 JᵀW r over [joints…, limb lengths…] (for tests of the Jacobian).
    pub fn gradient(&self, p: &SolveParams) -> Vec<f64> {
        let nv = self.x.len();
        let mut g = vec![0.0; 3 * nv + self.lengths.len()];
        for r in self.rows(p) {
            for &(v, d) in &r.joints[..r.n_joints] {
                for k in 0..3 {
                    g[3 * v + k] += 2.0 * r.weight * d[k] * r.value;
                }
            }
            if let Some((q, s)) = r.limb {
                g[3 * nv + q] += 2.0 * r.weight * s * r.value;
            }
        }
        g
    }

    /// E at the current estimate (with the robust weights fixed as IRLS uses them).
    pub fn energy(&self, p: &SolveParams) -> f64 {
        self.rows(p).iter().map(|r| r.weight * r.value * r.value).sum()
    }

    /// Levenberg–Marquardt; returns the energy after each accepted step.
    pub fn solve(&mut self, p: &SolveParams) -> Vec<f64> {
        let nv = self.x.len();
        let nl = self.lengths.len();
        let dim = 3 * nv + nl;
        let mut damping = 1e-3;
        let mut history = vec![self.energy(p)];
        for _ in 0..p.iterations {
            let rows = self.rows(p);
            // gradient g = Jᵀ W r and the block-Jacobi diagonal of JᵀWJ
            let mut g = vec![0.0; dim];
            let mut diag = vec![0.0; dim];
            for r in &rows {
                for &(v, d) in &r.joints[..r.n_joints] {
                    for k in 0..3 {
                        g[3 * v + k] += r.weight * d[k] * r.value;
                        diag[3 * v + k] += r.weight * d[k] * d[k];
                    }
                }
                if let Some((q, s)) = r.limb {
                    g[3 * nv + q] += r.weight * s * r.value;
                    diag[3 * nv + q] += r.weight * s * s;
                }
            }
            let jv = |v: &[f64], r: &Row| -> f64 {
                let mut s = 0.0;
                for &(var, d) in &r.joints[..r.n_joints] {
                    s += d[0] * v[3 * var] + d[1] * v[3 * var + 1] + d[2] * v[3 * var + 2];
                }
                if let Some((q, sc)) = r.limb {
                    s += sc * v[3 * nv + q];
                }
                s
            };
            let hv = |v: &[f64], out: &mut [f64]| {
                out.iter_mut().zip(v).zip(&diag).for_each(|((o, x), d)| *o = damping * d.max(1e-12) * x);
                for r in &rows {
                    let a = r.weight * jv(v, r);
                    for &(var, d) in &r.joints[..r.n_joints] {
                        for k in 0..3 {
                            out[3 * var + k] += d[k] * a;
                        }
                    }
                    if let Some((q, sc)) = r.limb {
                        out[3 * nv + q] += sc * a;
                    }
                }
            };
            // solve (JᵀWJ + λ diag) δ = −g by Jacobi-preconditioned CG
            let pre: Vec<f64> = diag.iter().map(|d| 1.0 / (d * (1.0 + damping)).max(1e-12)).collect();
            let mut delta = vec![0.0; dim];
            let mut res: Vec<f64> = g.iter().map(|x| -x).collect();
            let mut z: Vec<f64> = res.iter().zip(&pre).map(|(a, b)| a * b).collect();
            let mut dir = z.clone();
            let mut rz: f64 = res.iter().zip(&z).map(|(a, b)| a * b).sum();
            let g_norm = g.iter().map(|x| x * x).sum::<f64>().sqrt();
            let mut q = vec![0.0; dim];
            for _ in 0..300 {
                if res.iter().map(|x| x * x).sum::<f64>().sqrt() < 1e-6 * g_norm.max(1e-30) {
                    break;
                }
                hv(&dir, &mut q);
                let pq: f64 = dir.iter().zip(&q).map(|(a, b)| a * b).sum();
                if pq <= 0.0 {
                    break;
                }
                let alpha = rz / pq;
                for i in 0..dim {
                    delta[i] += alpha * dir[i];
                    res[i] -= alpha * q[i];
                }
                for i in 0..dim {
                    z[i] = res[i] * pre[i];
                }
                let rz_new: f64 = res.iter().zip(&z).map(|(a, b)| a * b).sum();
                let beta = rz_new / rz;
                for i in 0..dim {
                    dir[i] = z[i] + beta * dir[i];
                }
                rz = rz_new;
            }
            let before = (self.x.clone(), self.lengths.clone());
            for v in 0..nv {
                self.x[v] += Vector3::new(delta[3 * v], delta[3 * v + 1], delta[3 * v + 2]);
            }
            for l in 0..nl {
                self.lengths[l] += delta[3 * nv + l];
            }
            let e = self.energy(p);
            let last = *history.last().expect("not empty");
            if e < last {
                history.push(e);
                damping = (damping * 0.3).max(1e-9);
                if (last - e) / last.max(1e-30) < 1e-7 {
                    break;
                }
            } else {
                (self.x, self.lengths) = before;
                damping *= 10.0;
                if damping > 1e8 {
                    break;
                }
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
        assert!(err < 1e-5, "max joint error {err}");
    }

    #[test]
    fn the_jacobian_matches_finite_differences() {
        let cams = cams();
        let (mut p, _) = problem(&cams, 4, 2.0, 0.05);
        // no robust reweighting, so that E is the plain weighted sum of squares the Jacobian differentiates
        let sp = SolveParams { robust: 1e9, ..Default::default() };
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
