//! Maximum-weight assignment on a rectangular matrix (Kuhn–Munkres with potentials, O(n²m)).

/// For a `rows × cols` weight matrix, the column assigned to each row (`None` when rows > cols and the
/// row is left out), maximising the total weight.
pub fn max_weight_assignment(w: &[Vec<f64>]) -> Vec<Option<usize>> {
    let n = w.len();
    let m = w.first().map_or(0, Vec::len);
    if n == 0 || m == 0 {
        return vec![None; n];
    }
    // square cost matrix (minimisation) of size k, padded with zeros
    let k = n.max(m);
    let big = w.iter().flatten().fold(0.0f64, |a, &b| a.max(b));
    let cost = |i: usize, j: usize| if i < n && j < m { big - w[i][j] } else { big };
    // classic e-maxx Hungarian, 1-based with a virtual column 0
    let inf = f64::INFINITY;
    let (mut u, mut v) = (vec![0.0; k + 1], vec![0.0; k + 1]);
    let (mut p, mut way) = (vec![0usize; k + 1], vec![0usize; k + 1]);
    for i in 1..=k {
        p[0] = i;
        let mut j0 = 0;
        let mut minv = vec![inf; k + 1];
        let mut used = vec![false; k + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = inf;
            let mut j1 = 0;
            for j in 1..=k {
                if !used[j] {
                    let cur = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if cur < minv[j] {
                        minv[j] = cur;
                        way[j] = j0;
                    }
                    if minv[j] < delta {
                        delta = minv[j];
                        j1 = j;
                    }
                }
            }
            for j in 0..=k {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![None; n];
    for j in 1..=k {
        let i = p[j];
        if i >= 1 && i <= n && j <= m {
            out[i - 1] = Some(j - 1);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn brute(w: &[Vec<f64>]) -> f64 {
        // all injections rows → cols for small sizes
        fn rec(w: &[Vec<f64>], i: usize, used: &mut Vec<bool>) -> f64 {
            if i == w.len() {
                return 0.0;
            }
            let mut best = rec(w, i + 1, used); // row left out
            for j in 0..w[0].len() {
                if !used[j] {
                    used[j] = true;
                    best = best.max(w[i][j] + rec(w, i + 1, used));
                    used[j] = false;
                }
            }
            best
        }
        rec(w, 0, &mut vec![false; w[0].len()])
    }

    #[test]
    fn matches_brute_force() {
        let mut rng = crate::synth::Rng::new(4);
        for (n, m) in [(3, 3), (4, 2), (2, 5), (5, 5), (6, 4)] {
            let w: Vec<Vec<f64>> = (0..n).map(|_| (0..m).map(|_| rng.below(10) as f64).collect()).collect();
            let a = max_weight_assignment(&w);
            let total: f64 = a.iter().enumerate().filter_map(|(i, j)| j.map(|j| w[i][j])).sum();
            assert_eq!(total, brute(&w), "{w:?} {a:?}");
            let mut cols: Vec<usize> = a.iter().flatten().copied().collect();
            cols.sort();
            cols.dedup();
            assert_eq!(cols.len(), a.iter().flatten().count(), "a column used twice");
        }
    }
}
