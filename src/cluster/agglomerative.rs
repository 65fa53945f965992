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

/// The joins still to consider, best first: every positive cluster-pair weight as it was when set.
/// An entry is stale once the pair's weight has changed (a newer entry holds it) or a cluster is
/// gone; `pop` skips those. Ties go to the smaller pair, so that the result does not depend on
/// hash order. (A scan of every pair per join was quadratic on long takes.)
struct Candidates {
    heap: std::collections::BinaryHeap<Candidate>,
}

#[derive(PartialEq)]
struct Candidate {
    w: f64,
    a: usize,
    b: usize,
}

impl Eq for Candidate {}

impl PartialOrd for Candidate {
    fn partial_cmp(&self, other: &Self) -> Option<std::cmp::Ordering> {
        Some(self.cmp(other))
    }
}

impl Ord for Candidate {
    fn cmp(&self, other: &Self) -> std::cmp::Ordering {
        self.w.total_cmp(&other.w).then(other.a.cmp(&self.a)).then(other.b.cmp(&self.b))
    }
}

impl Candidates {
    fn new(adj: &[HashMap<usize, f64>]) -> Candidates {
        let mut c = Candidates { heap: std::collections::BinaryHeap::new() };
        for (a, row) in adj.iter().enumerate() {
            for (&b, &w) in row {
                if a < b {
                    c.set(a, b, w);
                }
            }
        }
        c
    }

    /// The pair's weight is now `w`.
    fn set(&mut self, a: usize, b: usize, w: f64) {
        if w > 0.0 && a != b {
            self.heap.push(Candidate { w, a: a.min(b), b: a.max(b) });
        }
    }

    /// Every weight of cluster `a`'s row, as it is now.
    fn set_row(&mut self, a: usize, row: &HashMap<usize, f64>) {
        for (&b, &w) in row {
            self.set(a, b, w);
        }
    }

    /// The pair of clusters with the largest positive summed weight not yet refused.
    fn best(
        &mut self,
        adj: &[HashMap<usize, f64>],
        forbidden: &std::collections::HashSet<(usize, usize)>,
    ) -> Option<(f64, usize, usize)> {
        while let Some(c) = self.heap.pop() {
            let current = adj[c.a].get(&c.b).copied();
            if current == Some(c.w) && !forbidden.contains(&(c.a, c.b)) {
                return Some((c.w, c.a, c.b));
            }
        }
        None
    }
}

/// Cluster `b` into `a`: its members relabelled, its weights added to `a`'s (and the changed
/// pairs offered to the queue again).
fn absorb(
    a: usize,
    b: usize,
    members: &mut [Vec<usize>],
    label: &mut [usize],
    adj: &mut [HashMap<usize, f64>],
    queue: &mut Candidates,
) {
    let mb = std::mem::take(&mut members[b]);
    for &m in &mb {
        label[m] = a;
    }
    members[a].extend(mb);
    let nb = std::mem::take(&mut adj[b]);
    for (k, w) in nb {
        adj[k].remove(&b);
        if k != a {
            *adj[a].entry(k).or_default() += w;
            *adj[k].entry(a).or_default() += w;
            queue.set(a, k, adj[a][&k]);
        }
    }
    adj[a].remove(&b);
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
    let mut queue = Candidates::new(&adj);
    let join = |a: usize,
                b: usize,
                members: &mut Vec<Vec<usize>>,
                span: &mut Vec<Vec<Span>>,
                adj: &mut Vec<HashMap<usize, f64>>,
                label: &mut Vec<usize>,
                forbidden: &mut std::collections::HashSet<(usize, usize)>,
                queue: &mut Candidates| {
        absorb(a, b, members, label, adj, queue);
        let sb = std::mem::take(&mut span[b]);
        span[a].extend(sb);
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
            join(x, y, &mut members, &mut span, &mut adj, &mut label, &mut forbidden, &mut queue);
        }
    }
    while let Some((_, a, b)) = queue.best(&adj, &forbidden) {
        if conflict(&span[a], &span[b]) {
            forbidden.insert((a, b));
            continue;
        }
        join(a, b, &mut members, &mut span, &mut adj, &mut label, &mut forbidden, &mut queue);
    }
    label
}

/// The same greedy correlation clustering, but a join that mutual exclusion blocks is not simply
/// refused: the shorter tracklet of each conflicting pair is taken out (becomes a cluster of its
/// own again) when that still improves the objective — the summed weight inside clusters: the
/// join gains the weights between what stays of the two, and loses the weights that tied the
/// evicted tracklets to their clusters. A duplicate or a fragment that joined the wrong half of a
/// person early then no longer keeps the two halves apart. `size`: detections per node (the
/// shorter is evicted); `together(x, y)`: whether two nodes whose spans overlap really have
/// detections at the same time (a tracker that bridges a gap makes spans overlap that do not);
/// nodes in `must`/`cannot` are never evicted, and `must` pairs join whatever mutual exclusion says.
/// `apart`: node pairs that conflict like one camera's two people at once (other evidence says
/// they are two people) — unlike a human's cannot-link, they can be evicted, the first of the pair
/// rather than the shorter.
pub fn merge_evicting(
    spans: &[Span],
    size: &[usize],
    together: &dyn Fn(usize, usize) -> bool,
    edges: &HashMap<(usize, usize), f64>,
    must: &[(usize, usize)],
    cannot: &[(usize, usize)],
    apart: &[(usize, usize)],
) -> Vec<usize> {
    use std::collections::HashSet;
    let n = spans.len();
    let mut node_adj: Vec<Vec<(usize, f64)>> = vec![Vec::new(); n];
    for (&(a, b), &w) in edges {
        if a != b {
            node_adj[a].push((b, w));
            node_adj[b].push((a, w));
        }
    }
    let mut apart_by_evidence: HashMap<usize, Vec<usize>> = HashMap::new();
    for &(x, y) in apart {
        apart_by_evidence.entry(x).or_default().push(y);
        apart_by_evidence.entry(y).or_default().push(x);
    }
    let evict_first: HashSet<(usize, usize)> = apart.iter().copied().collect();
    let apart: HashSet<(usize, usize)> = cannot.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    let protected: HashSet<usize> = must.iter().chain(cannot).flat_map(|&(a, b)| [a, b]).collect();
    let mut label: Vec<usize> = (0..n).collect();
    let mut members: Vec<Vec<usize>> = (0..n).map(|i| vec![i]).collect();
    // cluster adjacency: summed node weights, rebuilt for the clusters an eviction touches
    let adjacency = |c: usize, members: &[Vec<usize>], label: &[usize]| -> HashMap<usize, f64> {
        let mut row: HashMap<usize, f64> = HashMap::new();
        for &m in &members[c] {
            for &(o, w) in &node_adj[m] {
                if label[o] != c {
                    *row.entry(label[o]).or_default() += w;
                }
            }
        }
        row
    };
    let mut adj: Vec<HashMap<usize, f64>> = (0..n).map(|c| adjacency(c, &members, &label)).collect();
    // a human's cannot-links by node (checking every pair of two clusters was quadratic)
    let mut apart_of: HashMap<usize, Vec<usize>> = HashMap::new();
    for &(x, y) in &apart {
        apart_of.entry(x).or_default().push(y);
        apart_of.entry(y).or_default().push(x);
    }
    let blocked_by_human = |a: &[usize], b: usize, label: &[usize]| {
        a.iter().any(|x| apart_of.get(x).is_some_and(|os| os.iter().any(|&o| label[o] == b)))
    };
    // the pairs of a × b at once in one camera, in a's then b's order: a sweep over the spans
    // by camera and start (every pair would be quadratic in the clusters' sizes)
    let conflicts = |a: &[usize], b: &[usize]| -> Vec<(usize, usize)> {
        let mut events: Vec<(usize, usize, bool, usize)> = a
            .iter()
            .enumerate()
            .map(|(i, &x)| (spans[x].camera, spans[x].first, false, i))
            .chain(b.iter().enumerate().map(|(j, &y)| (spans[y].camera, spans[y].first, true, j)))
            .collect();
        events.sort_unstable();
        let mut out: Vec<(usize, usize)> = Vec::new();
        let mut open: [Vec<usize>; 2] = [Vec::new(), Vec::new()];
        let mut camera = usize::MAX;
        for &(c, first, from_b, k) in &events {
            if c != camera {
                camera = c;
                open = [Vec::new(), Vec::new()];
            }
            let theirs = if from_b { a } else { b };
            let side = from_b as usize;
            open[1 - side].retain(|&o| spans[theirs[o]].last >= first);
            for &o in &open[1 - side] {
                let (i, j) = if from_b { (o, k) } else { (k, o) };
                if together(a[i], b[j]) {
                    out.push((i, j));
                }
            }
            open[side].push(k);
        }
        if !apart_by_evidence.is_empty() {
            let in_b: HashMap<usize, usize> = b.iter().enumerate().map(|(j, &y)| (y, j)).collect();
            for (i, x) in a.iter().enumerate() {
                for y in apart_by_evidence.get(x).into_iter().flatten() {
                    if let Some(&j) = in_b.get(y) {
                        out.push((i, j));
                    }
                }
            }
        }
        out.sort_unstable();
        out.dedup();
        out.into_iter().map(|(i, j)| (a[i], b[j])).collect()
    };
    let weight_to = |x: usize, group: &HashSet<usize>| -> f64 {
        node_adj[x].iter().filter(|(o, _)| group.contains(o)).map(|(_, w)| w).sum()
    };
    let mut forbidden: HashSet<(usize, usize)> = HashSet::new();
    // times each node was evicted: an evicted node is a new cluster, which no forbidden pair
    // covers, so two clusters could take it from each other for ever (an `apart` eviction costs
    // nothing); a node is evicted at most this often, and a merge that would evict it again is not made
    const MAX_EVICTIONS: u8 = 2;
    let mut evicted_times: Vec<u8> = vec![0; n];
    let mut queue = Candidates::new(&adj);
    let join = |a: usize,
                b: usize,
                members: &mut Vec<Vec<usize>>,
                label: &mut Vec<usize>,
                adj: &mut Vec<HashMap<usize, f64>>,
                queue: &mut Candidates| {
        absorb(a, b, members, label, adj, queue);
    };
    // a human's link joins even where one camera would then see the person twice: the human
    // decision stands, and the review queue asks which of the two detections is someone else
    for &(a, b) in must {
        let (ra, rb) = (label[a], label[b]);
        if ra != rb && !blocked_by_human(&members[ra], rb, &label) {
            join(ra.min(rb), ra.max(rb), &mut members, &mut label, &mut adj, &mut queue);
        }
    }
    while let Some((w, a, b)) = queue.best(&adj, &forbidden) {
        if blocked_by_human(&members[a], b, &label) {
            forbidden.insert((a, b));
            continue;
        }
        let clash = conflicts(&members[a], &members[b]);
        if clash.is_empty() {
            join(a, b, &mut members, &mut label, &mut adj, &mut queue);
            continue;
        }
        // the shorter of each conflicting pair goes (never a node a human constrained)
        let mut evict: HashSet<usize> = HashSet::new();
        // evicted as the first of an `apart` pair: the evidence says it is not this person, so
        // its ties here are no loss
        let mut disowned: HashSet<usize> = HashSet::new();
        let mut possible = true;
        for &(x, y) in &clash {
            if evict.contains(&x) || evict.contains(&y) {
                continue;
            }
            let (px, py) = (protected.contains(&x), protected.contains(&y));
            let shorter = if evict_first.contains(&(x, y)) {
                x
            } else if evict_first.contains(&(y, x)) {
                y
            } else if size[x] < size[y] || (size[x] == size[y] && x > y) {
                x
            } else {
                y
            };
            let out = match (px, py) {
                (true, true) => {
                    possible = false;
                    break;
                }
                (true, false) => y,
                (false, true) => x,
                _ => shorter,
            };
            if evict_first.contains(&(out, if out == x { y } else { x })) {
                disowned.insert(out);
            }
            evict.insert(out);
        }
        if !possible || evict.iter().any(|&e| evicted_times[e] >= MAX_EVICTIONS) {
            forbidden.insert((a, b));
            continue;
        }
        let keep = |c: usize| -> HashSet<usize> { members[c].iter().copied().filter(|m| !evict.contains(m)).collect() };
        let (ka, kb) = (keep(a), keep(b));
        let still = possible && {
            let kept_a: Vec<usize> = ka.iter().copied().collect();
            let kept_b: Vec<usize> = kb.iter().copied().collect();
            conflicts(&kept_a, &kept_b).is_empty()
        };
        let gain: f64 = ka.iter().map(|&x| weight_to(x, &kb)).sum();
        // what the evicted lose: their ties to what stays of their cluster, and to each other
        // (each pair of evicted tracklets of one cluster counted once)
        let mut ev: Vec<usize> = evict.iter().copied().collect();
        ev.sort_unstable();
        let evicted_from = |c: usize| -> HashSet<usize> { ev.iter().copied().filter(|&e| label[e] == c).collect() };
        let (ea, eb) = (evicted_from(a), evicted_from(b));
        let lost: f64 = ev
            .iter()
            .filter(|e| !disowned.contains(e))
            .map(|&e| {
                let (kept, out) = if label[e] == a { (&ka, &ea) } else { (&kb, &eb) };
                weight_to(e, kept) + 0.5 * weight_to(e, out)
            })
            .sum();
        if !still || gain - lost <= 0.0 || gain <= 0.0 || w <= 0.0 {
            forbidden.insert((a, b));
            continue;
        }
        for &e in &ev {
            evicted_times[e] += 1;
            let c = label[e];
            members[c].retain(|&m| m != e);
            label[e] = members.len();
            members.push(vec![e]);
            adj.push(HashMap::new());
        }
        // rebuild the rows of every cluster the eviction touched, and their neighbours' entries
        let touched: Vec<usize> = [a, b].into_iter().chain(ev.iter().map(|&e| label[e])).collect();
        for &c in &touched {
            for (k, _) in std::mem::take(&mut adj[c]) {
                adj[k].remove(&c);
            }
        }
        for &c in &touched {
            let row = adjacency(c, &members, &label);
            for (&k, &w) in &row {
                adj[k].insert(c, w);
            }
            queue.set_row(c, &row);
            adj[c] = row;
        }
        join(a, b, &mut members, &mut label, &mut adj, &mut queue);
    }
    // labels as the smallest member of each cluster, so that they read like `merge`'s
    let mut out = vec![0; n];
    for m in members.iter().filter(|m| !m.is_empty()) {
        let first = *m.iter().min().expect("not empty");
        for &x in m {
            out[x] = first;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Signed edges from (a, b, weight) triples.
    fn edges(list: &[(usize, usize, f64)]) -> HashMap<(usize, usize), f64> {
        list.iter().map(|&(a, b, w)| ((a, b), w)).collect()
    }

    #[test]
    fn merges_positive_keeps_exclusion() {
        // 0 and 1 are one camera at the same time: never together, even though both like 2
        let spans = [
            Span { camera: 0, first: 0, last: 10 },
            Span { camera: 0, first: 5, last: 15 },
            Span { camera: 1, first: 0, last: 15 },
            Span { camera: 2, first: 0, last: 15 },
        ];
        let e = edges(&[(0, 2, 10.0), (1, 2, 4.0), (2, 3, 6.0), (1, 3, -20.0)]);
        let spans: Vec<Vec<Span>> = spans.iter().map(|s| vec![*s]).collect();
        let l = merge(&spans, &e, &[], &[]);
        assert_eq!(l[0], l[2]);
        assert_eq!(l[2], l[3]);
        assert_ne!(l[0], l[1]);
    }

    #[test]
    fn a_blocked_join_evicts_the_short_tracklet_that_blocks_it() {
        // one person in three cameras over two halves of the take: 0/1 (camera 0), 2/3 (camera 1),
        // 5/6 (camera 2); 4 is a short duplicate of 0 (camera 0, same time) that attached to the
        // second half early
        let spans = [
            Span { camera: 0, first: 0, last: 100 },
            Span { camera: 0, first: 101, last: 200 },
            Span { camera: 1, first: 0, last: 100 },
            Span { camera: 1, first: 101, last: 200 },
            Span { camera: 0, first: 40, last: 45 },
            Span { camera: 2, first: 0, last: 100 },
            Span { camera: 2, first: 101, last: 200 },
        ];
        let size = [100, 100, 100, 100, 6, 100, 100];
        let mut e = edges(&[(0, 2, 5.0), (1, 3, 5.0), (1, 4, 2.0), (3, 4, 2.0), (2, 5, 3.5), (3, 6, 3.5)]);
        for pair in [(0, 3), (1, 2), (3, 5), (5, 6), (2, 6)] {
            e.insert(pair, 1.5);
        }
        let nested: Vec<Vec<Span>> = spans.iter().map(|s| vec![*s]).collect();
        let blocked = merge(&nested, &e, &[], &[]);
        assert_ne!(blocked[0], blocked[1], "plain merge: the duplicate keeps the halves apart");
        let l = merge_evicting(&spans, &size, &|_, _| true, &e, &[], &[], &[]);
        assert!([1, 2, 3, 5, 6].iter().all(|&k| l[k] == l[0]), "{l:?}");
        assert_ne!(l[4], l[0], "the duplicate is out");
        // not when the evicted tracklet was worth more than the join
        let mut strong = e.clone();
        strong.insert((1, 4), 20.0);
        strong.insert((3, 4), 20.0);
        let l = merge_evicting(&spans, &size, &|_, _| true, &strong, &[], &[], &[]);
        assert_ne!(l[0], l[1], "{l:?}");
        // nor when a human said the duplicate belongs (it is protected) and nothing else can go
        let l = merge_evicting(&spans, &size, &|_, _| true, &e, &[(1, 4)], &[(0, 4)], &[]);
        assert!(l[0] != l[1] && l[1] == l[4], "{l:?}");
    }

    #[test]
    fn a_pair_kept_apart_by_evidence_evicts_its_first_even_when_it_is_the_longer() {
        // one person in cameras 0 and 1; 2 is camera 2's long tracklet that turned into someone
        // else halfway (three views said so: it goes, not the short 3 it disagreed with)
        let spans = [
            Span { camera: 0, first: 0, last: 100 },
            Span { camera: 1, first: 0, last: 100 },
            Span { camera: 2, first: 0, last: 80 },
            Span { camera: 3, first: 60, last: 100 },
        ];
        let size = [100, 100, 80, 40];
        let e = edges(&[(0, 1, 90.0), (0, 2, 50.0), (1, 2, 50.0), (0, 3, 30.0), (1, 3, 30.0), (2, 3, 5.0)]);
        let plain = merge_evicting(&spans, &size, &|_, _| true, &e, &[], &[], &[]);
        assert!(plain.iter().all(|&l| l == plain[0]), "without the evidence all four are one: {plain:?}");
        let l = merge_evicting(&spans, &size, &|_, _| true, &e, &[], &[], &[(2, 3)]);
        assert!(l[0] == l[1] && l[1] == l[3], "{l:?}");
        assert_ne!(l[2], l[0], "the tracklet that missed is out: {l:?}");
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
