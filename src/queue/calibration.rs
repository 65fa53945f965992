//! From a decision's evidence to an estimated chance of being wrong. The evidence is a few
//! log-likelihood-like features (see `Decision::evidence`), sums over correlated frames that are
//! too sure of themselves by factors the data must say: per kind of decision, p(wrong) =
//! 1 / (1 + e^(w·x + b)) — logistic regression, Platt's (1999) scaling with more than one feature —
//! with w and b fitted by maximum likelihood on decisions whose truth is known: `troupe bench
//! --review --fit` prints them from tuning scenes (seeds apart from the ones the reliability table
//! is measured on). The reliability table checks the result: among decisions given p, the
//! observed error rate.

use serde::Serialize;

/// Features of the evidence: [position and continuity margin, multi-view margin, ln(1 + detections)].
pub const FEATURES: usize = 3;
pub type Features = [f64; FEATURES];

/// Features beyond this are "certain" either way (clipped in the fit and in use).
const CLIP: f64 = 50.0;

/// p(wrong) = 1 / (1 + e^(w·x + b)).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Model {
    pub w: Features,
    pub b: f64,
}

impl Model {
    fn z(&self, x: &Features) -> f64 {
        self.w.iter().zip(x).map(|(w, x)| w * x.clamp(-CLIP, CLIP)).sum::<f64>() + self.b
    }

    pub fn p_wrong(&self, x: &Features) -> f64 {
        1.0 / (1.0 + self.z(x).clamp(-40.0, 40.0).exp())
    }
}

/// Fitted by `troupe bench --review 8 --seed 4242 --answers 0 --fit` (tuning seeds 4242000–7; a
/// pair's size left out of its fit, see the bench;
/// the reliability table in BENCHMARKS.md "The review queue" is measured on other seeds). Sync's
/// confidence is its own calibration (BENCHMARKS.md "Synchronisation"): used as it is.
pub const MEMBER: Model = Model { w: [0.0643, 0.0563, -0.5231], b: 2.1181 };
pub const UNASSIGNED: Model = Model { w: [0.1459, 0.1632, -2.0815], b: 1.2706 };
pub const REENTRY: Model = Model { w: [1.1726, 0.0, 0.1559], b: -0.3538 };
pub const PAIR: Model = Model { w: [0.0699, 0.6900, 0.0], b: -1.8754 };
pub const CONFLICT: Model = Model { w: [0.0, 0.0, -0.9201], b: 2.5062 };
pub const SYNC: Model = Model { w: [1.0, 0.0, 0.0], b: 0.0 };

/// Maximum-likelihood parameters for (features, the pipeline was wrong) samples: Newton's method
/// on the logistic loss with a halving line search, a small ridge keeping it finite when the
/// samples separate (and a feature that is always 0 at 0).
pub fn fit(samples: &[(Features, bool)]) -> Option<Model> {
    use nalgebra::{SMatrix, SVector};
    const P: usize = FEATURES + 1;
    if samples.len() < 10 || samples.iter().all(|s| s.1) || samples.iter().all(|s| !s.1) {
        return None;
    }
    let data: Vec<(SVector<f64, P>, f64)> = samples
        .iter()
        .map(|(x, wrong)| {
            let mut v = SVector::<f64, P>::from_element(1.0);
            for i in 0..FEATURES {
                v[i] = x[i].clamp(-CLIP, CLIP);
            }
            (v, if *wrong { 0.0 } else { 1.0 })
        })
        .collect();
    let ridge = 1e-3 * (data.len() as f64 / 1000.0).max(1.0);
    // model: p(right) = σ(θ·v); the loss is the negative log-likelihood plus the ridge
    let loss = |t: &SVector<f64, P>| -> f64 {
        let mut l = 0.5 * ridge * t.norm_squared();
        for (v, y) in &data {
            let z = t.dot(v);
            let s = if *y > 0.5 { -z } else { z };
            l += if s > 0.0 { s + (-s).exp().ln_1p() } else { s.exp().ln_1p() };
        }
        l
    };
    let mut theta = SVector::<f64, P>::zeros();
    let mut current = loss(&theta);
    for _ in 0..200 {
        let mut g = theta * ridge;
        let mut h = SMatrix::<f64, P, P>::identity() * ridge;
        for (v, y) in &data {
            let p = 1.0 / (1.0 + (-theta.dot(v)).exp());
            g += v * (p - y);
            h += v * v.transpose() * (p * (1.0 - p)).max(1e-12);
        }
        let Some(step) = h.lu().solve(&g) else { break };
        let mut scale = 1.0;
        let mut improved = false;
        while scale > 1e-6 {
            let next = theta - step * scale;
            let l = loss(&next);
            if l <= current {
                (theta, current, improved) = (next, l, true);
                break;
            }
            scale *= 0.5;
        }
        if !improved || (step * scale).norm() < 1e-10 {
            break;
        }
    }
    let mut w = [0.0; FEATURES];
    w.copy_from_slice(&theta.as_slice()[..FEATURES]);
    theta.iter().all(|v| v.is_finite()).then_some(Model { w, b: theta[FEATURES] })
}

/// One row of a reliability table: decisions whose estimated p(wrong) fell in [from, to).
#[derive(Debug, Clone, Serialize)]
pub struct Bin {
    pub from: f64,
    pub to: f64,
    pub decisions: usize,
    /// Their mean estimated p(wrong), and the share that was wrong.
    pub estimated: f64,
    pub observed: f64,
}

/// (estimated p(wrong), was wrong) samples binned at `edges` (ascending, from 0 to 1).
pub fn reliability(samples: &[(f64, bool)], edges: &[f64]) -> Vec<Bin> {
    edges
        .windows(2)
        .map(|w| {
            let last = w[1] >= 1.0;
            let inside: Vec<&(f64, bool)> =
                samples.iter().filter(|(p, _)| *p >= w[0] && (*p < w[1] || last && *p <= 1.0)).collect();
            let n = inside.len();
            Bin {
                from: w[0],
                to: w[1],
                decisions: n,
                estimated: inside.iter().map(|s| s.0).sum::<f64>() / n.max(1) as f64,
                observed: inside.iter().filter(|s| s.1).count() as f64 / n.max(1) as f64,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fit_recovers_the_weights_that_made_the_samples() {
        // p(wrong) from the first feature (w = 0.5) and the third (w = -0.3), b = 1; the second is noise
        let truth = Model { w: [0.5, 0.0, -0.3], b: 1.0 };
        let mut samples = Vec::new();
        let mut state = 12345u64;
        let mut uniform = || {
            state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..6000 {
            let x = [uniform() * 12.0 - 6.0, uniform() * 10.0 - 5.0, uniform() * 8.0];
            let wrong = uniform() < truth.p_wrong(&x);
            samples.push((x, wrong));
        }
        let f = fit(&samples).unwrap();
        assert!((f.w[0] - 0.5).abs() < 0.08 && f.w[1].abs() < 0.08 && (f.w[2] + 0.3).abs() < 0.08, "{f:?}");
        assert!((f.b - 1.0).abs() < 0.25, "{f:?}");
        // and its table is calibrated on those samples
        let scored: Vec<(f64, bool)> = samples.iter().map(|(x, w)| (f.p_wrong(x), *w)).collect();
        for b in reliability(&scored, &[0.0, 0.2, 0.5, 0.8, 1.0]).iter().filter(|b| b.decisions > 200) {
            assert!((b.estimated - b.observed).abs() < 0.06, "{b:?}");
        }
        assert!(fit(&[([1.0, 0.0, 0.0], false); 20]).is_none(), "all right: nothing to fit");
    }
}
