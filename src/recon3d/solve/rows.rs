//! The prior terms' residual rows (E_M, E_L with the rigid pairs, E_S): what they touch and their
//! values at the current estimate, rebuilt at every trial step.

use super::{Problem, SolveParams};
use nalgebra::Vector3;

const Z: (usize, [f64; 3]) = (0, [0.0; 3]);

/// A residual row of the priors E_M, E_L and E_S: up to four joint variables (3 columns each) and
/// one limb length. (The image term E_I and the anchors E_P touch one joint each: they are added to
/// the joint's 3×3 block directly, without rows.)
pub(super) struct Row {
    pub(super) joints: [(usize, [f64; 3]); 4],
    pub(super) n_joints: usize,
    /// Each joint enters through this one coordinate only (the velocity rows).
    pub(super) axis: Option<usize>,
    pub(super) limb: Option<(usize, f64)>,
    /// The residual, in its σ units.
    pub(super) value: f64,
}

impl Row {
    /// (scalar column, ∂r/∂column) — the same list, in the same order, at every estimate.
    pub(super) fn entries(&self, n_joint_vars: usize, out: &mut Vec<(usize, f64)>) {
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

impl Problem<'_> {
    /// The prior rows E_M, E_L, E_S at the current estimate, into `rows` (cleared; its allocation is
    /// reused: the solve evaluates them at every trial step, tens of thousands of rows each time).
    pub(super) fn prior_rows_into(&self, p: &SolveParams, rows: &mut Vec<Row>) {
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
}
