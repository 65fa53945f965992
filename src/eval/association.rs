//! Association metrics: adjusted Rand index (Hubert & Arabie 1985) and Hungarian clustering accuracy.

use super::hungarian::max_weight_assignment;
use std::collections::HashMap;

fn choose2(n: u64) -> f64 {
    (n * n.saturating_sub(1)) as f64 / 2.0
}

/// ARI of two labelings of the same items (labels are arbitrary integers).
pub fn adjusted_rand_index(a: &[i64], b: &[i64]) -> f64 {
    assert_eq!(a.len(), b.len());
    let n = a.len() as u64;
    if n < 2 {
        return 1.0;
    }
    let mut cells: HashMap<(i64, i64), u64> = HashMap::new();
    let (mut ra, mut rb): (HashMap<i64, u64>, HashMap<i64, u64>) = (HashMap::new(), HashMap::new());
    for (x, y) in a.iter().zip(b) {
        *cells.entry((*x, *y)).or_default() += 1;
        *ra.entry(*x).or_default() += 1;
        *rb.entry(*y).or_default() += 1;
    }
    let index: f64 = cells.values().map(|&c| choose2(c)).sum();
    let sa: f64 = ra.values().map(|&c| choose2(c)).sum();
    let sb: f64 = rb.values().map(|&c| choose2(c)).sum();
    let expected = sa * sb / choose2(n);
    let max = 0.5 * (sa + sb);
    if (max - expected).abs() < 1e-12 {
        return 1.0; // both trivial partitions
    }
    (index - expected) / (max - expected)
}

/// Fraction of items in their cluster's matched class under the best one-to-one matching of
/// clusters to classes. Singletons (an unassigned detection is its own cluster) are reduced before
/// the Hungarian step, exactly: a singleton cluster whose class is a singleton too is a pair that
/// any best matching takes; of several singleton clusters in one class at most one can be matched,
/// so one stands for all (and the same for singleton classes in one cluster). Thousands of
/// unassigned detections made the dense problem take minutes.
pub fn clustering_accuracy(pred: &[i64], truth: &[i64]) -> f64 {
    let mut cells: HashMap<(i64, i64), f64> = HashMap::new();
    let (mut np, mut nt): (HashMap<i64, usize>, HashMap<i64, usize>) = (HashMap::new(), HashMap::new());
    for (p, t) in pred.iter().zip(truth) {
        *cells.entry((*p, *t)).or_default() += 1.0;
        *np.entry(*p).or_default() += 1;
        *nt.entry(*t).or_default() += 1;
    }
    let mut matched = 0.0;
    let mut kept: Vec<((i64, i64), f64)> = Vec::new();
    let (mut single_pred_in, mut single_truth_in) =
        (std::collections::HashSet::new(), std::collections::HashSet::new());
    let mut keys: Vec<(i64, i64)> = cells.keys().copied().collect();
    keys.sort_unstable();
    for (p, t) in keys {
        let w = cells[&(p, t)];
        match (np[&p] == 1, nt[&t] == 1) {
            (true, true) => matched += w,
            (true, false) if !single_pred_in.insert(t) => {}
            (false, true) if !single_truth_in.insert(p) => {}
            _ => kept.push(((p, t), w)),
        }
    }
    let mut pi: HashMap<i64, usize> = HashMap::new();
    let mut ti: HashMap<i64, usize> = HashMap::new();
    for ((p, t), _) in &kept {
        let n = pi.len();
        pi.entry(*p).or_insert(n);
        let n = ti.len();
        ti.entry(*t).or_insert(n);
    }
    let mut w = vec![vec![0.0; ti.len()]; pi.len()];
    for ((p, t), c) in &kept {
        w[pi[p]][ti[t]] += c;
    }
    let a = max_weight_assignment(&w);
    matched += a.iter().enumerate().filter_map(|(i, j)| j.map(|j| w[i][j])).sum::<f64>();
    matched / pred.len().max(1) as f64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn singletons_are_reduced_exactly() {
        // brute force over all one-to-one matchings of a small problem with many singletons
        let pred: Vec<i64> = vec![0, 0, 0, 1, 1, -2, -3, -4, -5, 2, -6, -7];
        let truth: Vec<i64> = vec![0, 0, 1, 1, 1, 1, 1, -8, 0, 2, -9, 2];
        let best = {
            let mut ps: Vec<i64> = pred.clone();
            ps.sort();
            ps.dedup();
            let mut ts: Vec<i64> = truth.clone();
            ts.sort();
            ts.dedup();
            let w = |p: i64, t: i64| pred.iter().zip(&truth).filter(|(a, b)| **a == p && **b == t).count();
            // greedy would not be enough in general; exhaustive over classes for each cluster
            fn search(i: usize, ps: &[i64], ts: &[i64], used: &mut Vec<bool>, w: &dyn Fn(i64, i64) -> usize) -> usize {
                if i == ps.len() {
                    return 0;
                }
                let mut best = search(i + 1, ps, ts, used, w);
                for (j, &t) in ts.iter().enumerate() {
                    if !used[j] {
                        used[j] = true;
                        best = best.max(w(ps[i], t) + search(i + 1, ps, ts, used, w));
                        used[j] = false;
                    }
                }
                best
            }
            search(0, &ps, &ts, &mut vec![false; ts.len()], &w)
        };
        let acc = clustering_accuracy(&pred, &truth);
        assert!((acc - best as f64 / pred.len() as f64).abs() < 1e-12, "{acc} vs {best}");
        // and ten thousand unassigned detections take no time
        let n = 10_000;
        let pred: Vec<i64> = (0..n).map(|i| if i % 3 == 0 { i % 7 } else { -i - 2 }).collect();
        let truth: Vec<i64> = (0..n).map(|i| i % 7).collect();
        let acc = clustering_accuracy(&pred, &truth);
        assert!(acc > 0.3 && acc < 0.4, "{acc}");
    }

    #[test]
    fn ari_of_a_relabelled_partition_is_one() {
        let a = [0, 0, 1, 1, 2, 2, 2];
        let b = [5, 5, 9, 9, 1, 1, 1];
        assert!((adjusted_rand_index(&a, &b) - 1.0).abs() < 1e-12);
        assert!((clustering_accuracy(&a, &b) - 1.0).abs() < 1e-12);
    }

    #[test]
    fn ari_of_a_random_partition_is_near_zero() {
        let mut rng = crate::synth::Rng::new(2);
        let a: Vec<i64> = (0..5000).map(|_| rng.below(8) as i64).collect();
        let b: Vec<i64> = (0..5000).map(|_| rng.below(8) as i64).collect();
        assert!(adjusted_rand_index(&a, &b).abs() < 0.01);
    }

    /// A 3×3 contingency table worked by hand (rows: one labeling, columns: the other).
    #[test]
    fn ari_of_a_worked_3x3_contingency_table() {
        let table = [[1, 1, 0], [1, 2, 1], [0, 0, 4]];
        let (mut a, mut b) = (Vec::new(), Vec::new());
        for (i, row) in table.iter().enumerate() {
            for (j, &c) in row.iter().enumerate() {
                for _ in 0..c {
                    a.push(i as i64);
                    b.push(j as i64);
                }
            }
        }
        // index = C(2,2)+C(4,2) = 1 + 6 = 7; rows 2,4,4 → 1+6+6 = 13; cols 2,3,5 → 1+3+10 = 14; C(10,2) = 45
        // expected = 13·14/45 = 4.0444…, max = 13.5 → ARI = (7 − 4.0444)/(13.5 − 4.0444) = 0.31257…
        let ari = adjusted_rand_index(&a, &b);
        assert!((ari - (7.0 - 13.0 * 14.0 / 45.0) / (13.5 - 13.0 * 14.0 / 45.0)).abs() < 1e-12, "{ari}");
        assert!((ari - 0.312573).abs() < 1e-5);
        // accuracy: best matching 0→1 (1) … rows→cols: (0,0)=1,(1,1)=2,(2,2)=4 → 7/10
        assert!((clustering_accuracy(&a, &b) - 0.7).abs() < 1e-12);
    }
}
