//! One offset per camera from pairwise ones, robustly: the assignment that the most pairwise
//! evidence agrees with (RANSAC over spanning trees of the camera graph: each tree fixes every
//! offset, the pairs within a tolerance of it are its inliers), then weighted least squares over
//! those inliers. A camera is *verified* when cycles of inlier pairs tie it to the root all the way
//! — two independent routes give it the same offset within the tolerance; a camera behind a single
//! pair (a bridge of the graph) has nothing to check that pair against.

use nalgebra::{DMatrix, DVector};

/// A measured o_b − o_a.
#[derive(Debug, Clone, Copy)]
pub struct PairOffset {
    pub a: usize,
    pub b: usize,
    pub offset: f64,
    /// Least-squares weight: 1 / variance (frames⁻²).
    pub weight: f64,
    /// 0..1: how much this pair alone is to be believed (from the clarity of its peak).
    pub reliability: f64,
    /// How much evidence the offset rests on — calibrated pairs: their peak's consistent frames
    /// above chance; uncalibrated ones: their weight. Between assignments that equally many pairs
    /// agree with, the one on more evidence wins.
    pub evidence: f64,
}

#[derive(Debug, Clone)]
pub struct Solved {
    /// Relative to the root camera (`None`: not connected to it by agreeing pairs).
    pub offsets: Vec<Option<f64>>,
    /// 0..1 per camera.
    pub confidence: Vec<f64>,
    /// On a cycle of inlier pairs (see the module's comment).
    pub verified: Vec<bool>,
    pub inliers: Vec<(usize, usize)>,
    /// The camera the offsets are relative to (the first of the best-supported component).
    pub root: Option<usize>,
}

/// Maximum spanning forest under the given edge order (Kruskal); returns the chosen edges.
fn spanning_forest(n: usize, order: &[usize], pairs: &[PairOffset]) -> Vec<usize> {
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(p: &mut [usize], x: usize) -> usize {
        let mut r = x;
        while p[r] != r {
            r = p[r];
        }
        let mut y = x;
        while p[y] != r {
            let next = p[y];
            p[y] = r;
            y = next;
        }
        r
    }
    let mut chosen = Vec::new();
    for &e in order {
        let (ra, rb) = (find(&mut parent, pairs[e].a), find(&mut parent, pairs[e].b));
        if ra != rb {
            parent[ra] = rb;
            chosen.push(e);
        }
    }
    chosen
}

/// Offsets implied by a forest, each component relative to its lowest camera.
fn offsets_of_forest(n: usize, edges: &[usize], pairs: &[PairOffset]) -> Vec<Option<f64>> {
    let mut o: Vec<Option<f64>> = vec![None; n];
    for start in 0..n {
        if o[start].is_some() {
            continue;
        }
        o[start] = Some(0.0);
        let mut changed = true;
        while changed {
            changed = false;
            for &e in edges {
                let p = &pairs[e];
                match (o[p.a], o[p.b]) {
                    (Some(x), None) => {
                        o[p.b] = Some(x + p.offset);
                        changed = true;
                    }
                    (None, Some(y)) => {
                        o[p.a] = Some(y - p.offset);
                        changed = true;
                    }
                    _ => {}
                }
            }
        }
        // (a camera with no edge stays at 0 on its own: harmless, it has no inliers)
    }
    o
}

/// Cameras connected to `root` through `edges`.
fn reach(n: usize, edges: &[(usize, usize)], root: usize) -> Vec<bool> {
    let mut seen = vec![false; n];
    seen[root] = true;
    let mut changed = true;
    while changed {
        changed = false;
        for &(a, b) in edges {
            if seen[a] != seen[b] {
                seen[a] = true;
                seen[b] = true;
                changed = true;
            }
        }
    }
    seen
}

/// Offsets relative to `root` by the routes' votes: each camera where the most routes from the root
/// — its direct pair and every route through one other camera — agree within `tolerance` (the
/// mean of those), then each camera again where the most of its pairs to the placed cameras agree.
/// Wrong pairs scatter; right ones meet.
fn votes_from(n: usize, root: usize, pairs: &[PairOffset], tolerance: f64) -> Vec<Option<f64>> {
    // o_b − o_a for every measured pair, both ways
    let mut d: Vec<Vec<Option<f64>>> = vec![vec![None; n]; n];
    for p in pairs {
        d[p.a][p.b] = Some(p.offset);
        d[p.b][p.a] = Some(-p.offset);
    }
    let meeting = |votes: &[f64]| -> Option<f64> {
        let mut best: (usize, f64) = (0, 0.0);
        for &v in votes {
            let near: Vec<f64> = votes.iter().copied().filter(|w| (w - v).abs() <= tolerance).collect();
            if near.len() > best.0 {
                best = (near.len(), near.iter().sum::<f64>() / near.len() as f64);
            }
        }
        (best.0 > 0).then_some(best.1)
    };
    let mut o: Vec<Option<f64>> = (0..n)
        .map(|c| {
            if c == root {
                return Some(0.0);
            }
            let votes: Vec<f64> = std::iter::once(d[root][c])
                .chain((0..n).filter(|&k| k != root && k != c).map(|k| Some(d[root][k]? + d[k][c]?)))
                .flatten()
                .collect();
            meeting(&votes)
        })
        .collect();
    for c in (0..n).filter(|&c| c != root) {
        let votes: Vec<f64> = (0..n).filter(|&k| k != c).filter_map(|k| Some(o[k]? + d[k][c]?)).collect();
        if let Some(v) = meeting(&votes) {
            o[c] = Some(v);
        }
    }
    o
}

pub fn solve_offsets(n: usize, pairs: &[PairOffset], tolerance: f64) -> Solved {
    let residual = |o: &[Option<f64>], p: &PairOffset| match (o[p.a], o[p.b]) {
        (Some(x), Some(y)) => (y - x - p.offset).abs(),
        _ => f64::INFINITY,
    };
    // RANSAC over spanning forests: the one of the most reliable pairs first, then forests of
    // randomly perturbed reliabilities (xorshift, fixed seed: the same input gives the same answer)
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let mut best: (f64, Vec<usize>) = (-1.0, Vec::new());
    let total_weight = pairs.iter().map(|p| p.weight).sum::<f64>() + 1.0;
    let total_evidence = pairs.iter().map(|p| p.evidence).sum::<f64>() + 1.0;
    let mut consider = |o: &[Option<f64>]| {
        let inliers: Vec<usize> = (0..pairs.len()).filter(|&e| residual(o, &pairs[e]) <= tolerance).collect();
        // agreement is counted in pairs (each an independent measurement), their evidence only
        // breaking ties: one strong pair must not outvote several that agree with each other
        let support = inliers.len() as f64 + inliers.iter().map(|&e| pairs[e].evidence).sum::<f64>() / total_evidence;
        if support > best.0 {
            best = (support, inliers);
        }
    };
    let tries = if pairs.is_empty() { 0 } else { 300 };
    for k in 0..tries {
        let keys: Vec<f64> =
            pairs.iter().map(|p| if k == 0 { p.reliability } else { p.reliability * (0.05 + next()) }).collect();
        let mut order: Vec<usize> = (0..pairs.len()).collect();
        order.sort_by(|&x, &y| keys[y].total_cmp(&keys[x]));
        let forest = spanning_forest(n, &order, pairs);
        consider(&offsets_of_forest(n, &forest, pairs));
    }
    // a random tree is all inliers with probability (inlier share)^(cameras − 1): hopeless with
    // many cameras and half the pairs wrong (a 60-person crowd, 12 cameras). The votes of paths
    // are not: from each root, every camera where most direct and two-pair routes meet
    for root in 0..n {
        consider(&votes_from(n, root, pairs, tolerance));
    }
    // the root: the first camera of the largest group that cycles tie together (2-edge-connected
    // in the inlier graph), else of the best-supported component
    let inlier_edges: Vec<(usize, usize)> = best.1.iter().map(|&e| (pairs[e].a, pairs[e].b)).collect();
    let tied = non_bridges(n, &inlier_edges);
    let mut root = (0..n)
        .filter(|&c| tied.iter().any(|e| e.0 == c || e.1 == c))
        .max_by_key(|&c| (reach(n, &tied, c).iter().filter(|x| **x).count(), std::cmp::Reverse(c)));
    let mut root_support = 0.0;
    for c in 0..n {
        if root.is_some() {
            break;
        }
        let r = reach(n, &inlier_edges, c);
        let mine: Vec<usize> = best.1.iter().copied().filter(|&e| r[pairs[e].a]).collect();
        let support = mine.len() as f64 + mine.iter().map(|&e| pairs[e].weight).sum::<f64>() / total_weight;
        if support > root_support && !mine.is_empty() {
            root_support = support;
            root = Some(c);
        }
    }
    let Some(root) = root else {
        if n == 1 {
            return Solved {
                offsets: vec![Some(0.0)],
                confidence: vec![1.0],
                verified: vec![true],
                inliers: Vec::new(),
                root: Some(0),
            };
        }
        return Solved {
            offsets: vec![None; n],
            confidence: vec![0.0; n],
            verified: vec![false; n],
            inliers: Vec::new(),
            root: None,
        };
    };
    let mut used: Vec<PairOffset> = best.1.iter().map(|&e| pairs[e]).collect();
    let offsets = loop {
        let edges: Vec<(usize, usize)> = used.iter().map(|p| (p.a, p.b)).collect();
        let inside = reach(n, &edges, root);
        used.retain(|p| inside[p.a] && inside[p.b]);
        let (o, _) = least_squares(n, &used, root, &inside);
        // the least-squares solution can push a tree inlier past the tolerance: drop the worst
        match used.iter().enumerate().max_by(|x, y| residual(&o, x.1).total_cmp(&residual(&o, y.1))) {
            Some((k, p)) if residual(&o, p) > tolerance => {
                used.remove(k);
            }
            _ => break o,
        }
    };
    let edges: Vec<(usize, usize)> = used.iter().map(|p| (p.a, p.b)).collect();
    let inside = reach(n, &edges, root);
    let (_, unscaled) = least_squares(n, &used, root, &inside);
    // the offsets' standard errors: the weights are the pairs' inverse variances; where the
    // residuals around cycles say the pairs scatter more than that (χ² over the degrees of
    // freedom above 1), the variances are scaled up by it
    let dof = used.len() as f64 - (inside.iter().filter(|x| **x).count() as f64 - 1.0);
    let chi2: f64 = used.iter().map(|p| p.weight * residual(&offsets, p).powi(2)).sum();
    let sigma0_sq = if dof >= 1.0 { (chi2 / dof).max(1.0) } else { 1.0 };
    // an edge is on a cycle when its ends stay connected without it
    // verified: tied to the root by cycles all the way — a single pair (a bridge) on the way
    // means that nothing checks the offset across it, however well the cameras beyond it agree
    // among themselves
    let tied = non_bridges(n, &edges);
    let verified = reach(n, &tied, root);
    // beyond a bridge, the offset is as believable as the weakest bridge on the best way there
    let mut via = vec![0.0f64; n];
    for c in 0..n {
        if verified[c] {
            via[c] = 1.0;
        }
    }
    for _ in 0..n {
        for p in &used {
            let r = if tied.contains(&(p.a, p.b)) { 1.0 } else { p.reliability };
            via[p.b] = via[p.b].max(via[p.a].min(r));
            via[p.a] = via[p.a].max(via[p.b].min(r));
        }
    }
    let confidence = (0..n)
        .map(|c| {
            if offsets[c].is_none() {
                return 0.0;
            }
            let doubt: f64 = used.iter().filter(|p| p.a == c || p.b == c).map(|p| 1.0 - p.reliability).product();
            // the cycle's agreement is a second, independent measurement of each of its pairs
            let right = if verified[c] { 1.0 - doubt * doubt } else { via[c].min(1.0 - doubt) };
            // and, if right, the chance that it is within a frame: P(|N(0, σ²)| ≤ 1)
            let sigma = (sigma0_sq * unscaled[c]).sqrt();
            let within = if sigma > 0.0 { erf(1.0 / (sigma * std::f64::consts::SQRT_2)) } else { 1.0 };
            right * within
        })
        .collect();
    Solved { offsets, confidence, verified, inliers: edges, root: Some(root) }
}

/// The edges that lie on a cycle (their ends stay connected without them): all but the bridges.
fn non_bridges(n: usize, edges: &[(usize, usize)]) -> Vec<(usize, usize)> {
    (0..edges.len())
        .filter(|&k| {
            let rest: Vec<(usize, usize)> =
                edges.iter().enumerate().filter(|(j, _)| *j != k).map(|(_, e)| *e).collect();
            reach(n, &rest, edges[k].0)[edges[k].1]
        })
        .map(|k| edges[k])
        .collect()
}

/// Weighted least squares over `pairs` with `root` fixed at 0; cameras outside `inside` stay `None`.
/// Also the diagonal of (AᵀWA)⁻¹ per camera (0 for the root and outside): the offsets' variances
/// up to the scale of the weights.
fn least_squares(n: usize, pairs: &[PairOffset], root: usize, inside: &[bool]) -> (Vec<Option<f64>>, Vec<f64>) {
    let vars: Vec<usize> = (0..n).filter(|&c| c != root && inside[c]).collect();
    let col = |c: usize| vars.iter().position(|&v| v == c);
    let mut offsets = vec![None; n];
    let mut variance = vec![0.0; n];
    offsets[root] = Some(0.0);
    if vars.is_empty() {
        return (offsets, variance);
    }
    let mut a = DMatrix::<f64>::zeros(pairs.len(), vars.len());
    let mut rhs = DVector::<f64>::zeros(pairs.len());
    for (r, p) in pairs.iter().enumerate() {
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
    let Some(chol) = ata.cholesky() else { return (offsets, variance) };
    let x = chol.solve(&atb);
    let inverse = chol.inverse();
    for (j, &c) in vars.iter().enumerate() {
        offsets[c] = Some(x[j]);
        variance[c] = inverse[(j, j)];
    }
    (offsets, variance)
}

/// The error function (Abramowitz & Stegun 7.1.26, |error| < 1.5e-7).
fn erf(x: f64) -> f64 {
    let t = 1.0 / (1.0 + 0.327_591_1 * x.abs());
    let y = 1.0
        - (((((1.061_405_429 * t - 1.453_152_027) * t) + 1.421_413_741) * t - 0.284_496_736) * t + 0.254_829_592)
            * t
            * (-x * x).exp();
    y.copysign(x)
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
                pairs.push(PairOffset {
                    a,
                    b,
                    offset: truth[b] - truth[a],
                    weight: 4.0,
                    reliability: 0.5,
                    evidence: 4.0,
                });
            }
        }
        pairs[2].offset += 25.0; // (0, 3) is wrong
        let s = solve_offsets(4, &pairs, 1.0);
        for c in 0..4 {
            assert!((s.offsets[c].unwrap() - truth[c]).abs() < 1e-9, "{:?}", s.offsets);
        }
        assert!(!s.inliers.contains(&(0, 3)));
    }

    /// Twelve cameras, every pair measured, half the pairs wrong by up to 30 frames (a 60-person
    /// crowd's scans): random spanning trees are almost never all right (0.5¹¹), the routes' votes
    /// are — every camera placed within a frame.
    #[test]
    fn twelve_cameras_with_half_the_pairs_wrong_are_placed_right() {
        let mut state = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let truth: Vec<f64> = (0..12).map(|_| (60.0 * next() - 30.0).round()).collect();
        let mut pairs = Vec::new();
        let mut wrong = 0;
        for a in 0..12 {
            for b in (a + 1)..12 {
                let mut offset = truth[b] - truth[a] + 0.6 * next() - 0.3;
                if next() < 0.5 {
                    offset += if next() < 0.5 { -1.0 } else { 1.0 } * (3.0 + 27.0 * next());
                    wrong += 1;
                }
                pairs.push(PairOffset { a, b, offset, weight: 4.0, reliability: 0.5, evidence: 4.0 });
            }
        }
        assert!(wrong >= 25, "{wrong} of 66 pairs wrong");
        let s = solve_offsets(12, &pairs, 1.0);
        let root = s.root.unwrap();
        for c in 0..12 {
            let (found, want) = (s.offsets[c].unwrap(), truth[c] - truth[root]);
            assert!((found - want).abs() <= 1.0, "camera {c}: {found:.2} for {want} ({:?})", s.offsets);
        }
    }

    fn pair(a: usize, b: usize, offset: f64) -> PairOffset {
        PairOffset { a, b, offset, weight: 100.0, reliability: 0.6, evidence: 100.0 }
    }

    #[test]
    fn a_camera_on_one_pair_is_placed_but_not_verified_and_is_less_sure() {
        // 0, 1, 2 form a cycle; 3 hangs on (2, 3) alone
        let pairs = [pair(0, 1, 10.0), pair(1, 2, 5.0), pair(0, 2, 15.2), pair(2, 3, -8.0)];
        let s = solve_offsets(4, &pairs, 1.0);
        assert_eq!(s.verified, vec![true, true, true, false]);
        assert!((s.offsets[3].unwrap() - (s.offsets[2].unwrap() - 8.0)).abs() < 1e-9);
        assert!(s.confidence[3] < s.confidence[1] && s.confidence[3] < s.confidence[2], "{:?}", s.confidence);
    }

    #[test]
    fn cameras_behind_a_single_pair_are_not_verified_however_well_they_agree_among_themselves() {
        // {0, 1, 2} and {3, 4, 5} are each a cycle; one pair (2, 3) joins them
        let mut pairs = vec![pair(0, 1, 1.0), pair(1, 2, 2.0), pair(0, 2, 3.0)];
        pairs.extend([pair(3, 4, 1.0), pair(4, 5, 1.0), pair(3, 5, 2.0), pair(2, 3, 40.0)]);
        let s = solve_offsets(6, &pairs, 1.0);
        assert_eq!(s.verified, vec![true, true, true, false, false, false]);
        for c in 3..6 {
            assert!(s.offsets[c].is_some() && s.confidence[c] <= 0.6 + 1e-9, "{:?}", s.confidence);
        }
    }

    #[test]
    fn the_majority_of_pairs_wins_over_one_heavy_wrong_pair() {
        let truth = [0.0, 20.0, 35.0, -12.0];
        let mut pairs: Vec<PairOffset> =
            [(0, 2), (0, 3), (1, 2), (1, 3), (2, 3)].iter().map(|&(a, b)| pair(a, b, truth[b] - truth[a])).collect();
        pairs.push(PairOffset { a: 0, b: 1, offset: 60.0, weight: 40.0, reliability: 0.9, evidence: 40.0 });
        let s = solve_offsets(4, &pairs, 1.0);
        for c in 0..4 {
            assert!((s.offsets[c].unwrap() - s.offsets[0].unwrap() - truth[c]).abs() < 1e-9, "{:?}", s.offsets);
        }
        assert!(!s.inliers.contains(&(0, 1)));
    }

    #[test]
    fn a_loose_cycle_is_less_sure_than_a_tight_one() {
        let tight = [pair(0, 1, 10.0), pair(1, 2, 5.0), pair(0, 2, 15.05), pair(0, 3, 3.0), pair(1, 3, -7.0)];
        let loose = [pair(0, 1, 10.0), pair(1, 2, 5.0), pair(0, 2, 15.9), pair(0, 3, 3.0), pair(1, 3, -7.9)];
        let (t, l) = (solve_offsets(4, &tight, 1.0), solve_offsets(4, &loose, 1.0));
        assert!(t.verified.iter().all(|v| *v) && l.verified.iter().all(|v| *v));
        for c in 1..4 {
            assert!(l.confidence[c] < t.confidence[c], "loose {:?} tight {:?}", l.confidence, t.confidence);
        }
    }

    #[test]
    fn an_unconnected_camera_stays_unknown() {
        let pairs = [PairOffset { a: 0, b: 1, offset: 3.0, weight: 1.0, reliability: 0.5, evidence: 1.0 }];
        let s = solve_offsets(3, &pairs, 1.0);
        assert_eq!(s.offsets[2], None);
        assert_eq!(s.confidence[2], 0.0);
        assert_eq!(s.offsets[1], Some(3.0));
    }
}
