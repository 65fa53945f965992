//! Constrained agglomerative merging of a signed graph (a greedy correlation clustering): join the
//! two clusters whose summed edge weight is the largest positive one, unless the join puts two
//! tracklets of one camera at the same time in one person (mutual exclusion); stop when no
//! positive join is left. Greedy merging on signed weights was chosen over RCC here because
//! geometry gives evidence *against* a link as well as for it, which RCC's distances cannot say.

use std::collections::HashMap;

/// What a node may not share a cluster with: its camera and frame span.
#[derive(Debug, Clone, Copy)]
pub struct Span {
    pub camera: usize,
    pub first: usize,
    pub last: usize,
}

impl Span {
    /// The frames a tracklet covers in its camera.
    pub fn of(t: &crate::io::truth_csv::Tracklet) -> Span {
        Span {
            camera: t.camera,
            first: t.members.first().map_or(0, |m| m.0),
            last: t.members.last().map_or(0, |m| m.0),
        }
    }

    /// Same camera, overlapping frames: not one person.
    pub fn overlaps(&self, o: &Span) -> bool {
        self.camera == o.camera && self.first <= o.last && o.first <= self.last
    }
}

fn conflict(a: &[Span], b: &[Span]) -> bool {
    a.iter().any(|x| b.iter().any(|y| x.camera == y.camera && x.first <= y.last && y.first <= x.last))
}

/// Clusters `spans.len()` nodes; `must` pairs are merged first (human links, if allowed), `cannot`
/// pairs never end up together. Returns a cluster label per node.
pub fn merge(
    spans: &[Vec<Span>],
    edges: &HashMap<(usize, usize), f64>,
    must: &[(usize, usize)],
    cannot: &[(usize, usize)],
) -> Vec<usize> {
    let n = spans.len();
    let mut members: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
    let mut span: Vec<Vec<Span>> = spans.to_vec();
    let mut adj: Vec<HashMap<usize, f64>> = vec![HashMap::new(); n];
    for (&(a, b), &w) in edges {
        if a != b {
            *adj[a].entry(b).or_default() += w;
            *adj[b].entry(a).or_default() += w;
        }
    }
    let mut label: Vec<usize> = (0..n).collect();
    let mut forbidden: std::collections::HashSet<(usize, usize)> = std::collections::HashSet::new();
    for &(a, b) in cannot {
        forbidden.insert((a.min(b), a.max(b)));
    }
    let join = |a: usize,
                b: usize,
                members: &mut Vec<Vec<usize>>,
                span: &mut Vec<Vec<Span>>,
                adj: &mut Vec<HashMap<usize, f64>>,
                label: &mut Vec<usize>,
                forbidden: &mut std::collections::HashSet<(usize, usize)>| {
        let mb = std::mem::take(&mut members[b]);
        for &m in &mb {
            label[m] = a;
        }
        members[a].extend(mb);
        let sb = std::mem::take(&mut span[b]);
        span[a].extend(sb);
        let nb = std::mem::take(&mut adj[b]);
        for (k, w) in nb {
            adj[k].remove(&b);
            if k != a {
                *adj[a].entry(k).or_default() += w;
                *adj[k].entry(a).or_default() += w;
            }
        }
        adj[a].remove(&b);
        let moved: Vec<(usize, usize)> = forbidden.iter().filter(|(x, y)| *x == b || *y == b).copied().collect();
        for (x, y) in moved {
            forbidden.remove(&(x, y));
            let other = if x == b { y } else { x };
            if other != a {
                forbidden.insert((a.min(other), a.max(other)));
            }
        }
    };
    for &(a, b) in must {
        let (ra, rb) = (label[a], label[b]);
        if ra != rb && !forbidden.contains(&(ra.min(rb), ra.max(rb))) && !conflict(&span[ra], &span[rb]) {
            let (x, y) = (ra.min(rb), ra.max(rb));
            join(x, y, &mut members, &mut span, &mut adj, &mut label, &mut forbidden);
        }
    }
    loop {
        let mut best: Option<(f64, usize, usize)> = None;
        for (a, row) in adj.iter().enumerate() {
            for (&b, &w) in row {
                // ties broken by the pair, so that the result does not depend on hash order
                let better = |x: &(f64, usize, usize)| w > x.0 || (w == x.0 && (a, b) < (x.1, x.2));
                if a < b && w > 0.0 && best.as_ref().is_none_or(better) && !forbidden.contains(&(a, b)) {
                    best = Some((w, a, b));
                }
            }
        }
        let Some((_, a, b)) = best else { break };
        if conflict(&span[a], &span[b]) {
            forbidden.insert((a, b));
            continue;
        }
        join(a, b, &mut members, &mut span, &mut adj, &mut label, &mut forbidden);
    }
    label
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn merges_positive_keeps_exclusion() {
        // 0 and 1 are one camera at the same time: never together, even though both like 2
        let spans = [
            Span { camera: 0, first: 0, last: 10 },
            Span { camera: 0, first: 5, last: 15 },
            Span { camera: 1, first: 0, last: 15 },
            Span { camera: 2, first: 0, last: 15 },
        ];
        let mut e = HashMap::new();
        e.insert((0, 2), 10.0);
        e.insert((1, 2), 4.0);
        e.insert((2, 3), 6.0);
        e.insert((1, 3), -20.0);
        let spans: Vec<Vec<Span>> = spans.iter().map(|s| vec![*s]).collect();
        let l = merge(&spans, &e, &[], &[]);
        assert_eq!(l[0], l[2]);
        assert_eq!(l[2], l[3]);
        assert_ne!(l[0], l[1]);
    }

    #[test]
    fn cannot_links_hold_and_must_links_join() {
        let spans: Vec<Vec<Span>> = (0..4).map(|c| vec![Span { camera: c, first: 0, last: 1 }]).collect();
        let mut e = HashMap::new();
        e.insert((0, 1), 5.0);
        let l = merge(&spans, &e, &[(2, 3)], &[(0, 1)]);
        assert_ne!(l[0], l[1]);
        assert_eq!(l[2], l[3]);
    }
}
