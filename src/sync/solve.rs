//! One offset per camera from pairwise ones: weighted least squares over the camera graph with the
//! first reachable camera fixed, dropping the worst pair while any residual breaks cycle
//! consistency by more than a tolerance.

use nalgebra::{DMatrix, DVector};

/// A measured o_b − o_a.
#[derive(Debug, Clone, Copy)]
pub struct PairOffset {
    pub a: usize,
    pub b: usize,
    pub offset: f64,
    pub weight: f64,
}

#[derive(Debug, Clone)]
pub struct Solved {
    /// Relative to camera 0 (`None`: not connected to camera 0 by reliable pairs).
    pub offsets: Vec<Option<f64>>,
    /// 0..1 per camera.
    pub confidence: Vec<f64>,
    pub inliers: Vec<(usize, usize)>,
}

fn component(n: usize, pairs: &[PairOffset], root: usize) -> Vec<bool> {
    let mut seen = vec![false; n];
    seen[root] = true;
    let mut changed = true;
    while changed {
        changed = false;
        for p in pairs {
            if seen[p.a] != seen[p.b] {
                seen[p.a] = true;
                seen[p.b] = true;
                changed = true;
            }
        }
    }
    seen
}

pub fn solve_offsets(n: usize, pairs: &[PairOffset], tolerance: f64) -> Solved {
    let mut used: Vec<PairOffset> = pairs.to_vec();
    loop {
        let reach = component(n, &used, 0);
        let vars: Vec<usize> = (1..n).filter(|&c| reach[c]).collect();
        let col = |c: usize| vars.iter().position(|&v| v == c);
        let eqs: Vec<&PairOffset> = used.iter().filter(|p| reach[p.a] && reach[p.b]).collect();
        let mut offsets = vec![None; n];
        offsets[0] = Some(0.0);
        if !vars.is_empty() {
            let mut a = DMatrix::<f64>::zeros(eqs.len(), vars.len());
            let mut rhs = DVector::<f64>::zeros(eqs.len());
            for (r, p) in eqs.iter().enumerate() {
                let w = p.weight.sqrt();
                if let Some(j) = col(p.b) {
                    a[(r, j)] += w;
                }
                if let Some(i) = col(p.a) {
                    a[(r, i)] -= w;
                }
                rhs[r] = w * p.offset;
            }
            let ata = a.transpose() * &a;
            let atb = a.transpose() * &rhs;
            let x = ata.cholesky().map(|c| c.solve(&atb)).unwrap_or_else(|| DVector::zeros(vars.len()));
            for (j, &c) in vars.iter().enumerate() {
                offsets[c] = Some(x[j]);
            }
        }
        let residual = |p: &PairOffset| (offsets[p.b].unwrap_or(0.0) - offsets[p.a].unwrap_or(0.0) - p.offset).abs();
        let worst = eqs.iter().enumerate().max_by(|x, y| residual(x.1).total_cmp(&residual(y.1)));
        match worst {
            Some((_, w)) if residual(w) > tolerance => {
                let (wa, wb) = (w.a, w.b);
                used.retain(|p| !(p.a == wa && p.b == wb));
            }
            _ => {
                let confidence = (0..n)
                    .map(|c| {
                        if offsets[c].is_none() {
                            return 0.0;
                        }
                        if c == 0 && eqs.is_empty() {
                            return if n == 1 { 1.0 } else { 0.0 };
                        }
                        // independent supporting pairs: 1 − Π(1 − c_ij), c_ij from each pair's weight
                        1.0 - eqs
                            .iter()
                            .filter(|p| p.a == c || p.b == c)
                            .map(|p| 1.0 - (p.weight / 4.0).min(0.95))
                            .product::<f64>()
                    })
                    .collect();
                return Solved { offsets, confidence, inliers: eqs.iter().map(|p| (p.a, p.b)).collect() };
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrong_pair_is_rejected_by_the_cycles() {
        let truth = [0.0, 12.0, -7.0, 30.0];
        let mut pairs = Vec::new();
        for a in 0..4 {
            for b in (a + 1)..4 {
                pairs.push(PairOffset { a, b, offset: truth[b] - truth[a], weight: 4.0 });
            }
        }
        pairs[2].offset += 25.0; // (0, 3) is wrong
        let s = solve_offsets(4, &pairs, 1.0);
        for c in 0..4 {
            assert!((s.offsets[c].unwrap() - truth[c]).abs() < 1e-9, "{:?}", s.offsets);
        }
        assert!(!s.inliers.contains(&(0, 3)));
    }

    #[test]
    fn an_unconnected_camera_stays_unknown() {
        let pairs = [PairOffset { a: 0, b: 1, offset: 3.0, weight: 1.0 }];
        let s = solve_offsets(3, &pairs, 1.0);
        assert_eq!(s.offsets[2], None);
        assert_eq!(s.confidence[2], 0.0);
        assert_eq!(s.offsets[1], Some(3.0));
    }
}
