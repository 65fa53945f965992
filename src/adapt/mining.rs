//! Automatic triplet generation (paper §3.2.1), with no labels: positives from tracklets and from
//! the tracklet pairs sync matched across cameras (pruned by cycle consistency over camera
//! triples), negatives from mutual exclusion (two people in one camera at one time).

use crate::io::truth_csv::Tracklet;
use crate::sync::TrackletMatch;
use std::collections::{HashMap, HashSet};

/// A triplet of descriptor rows: anchor, positive, negative.
pub type Triplet = [usize; 3];

/// The groups of descriptor rows that mining works on.
#[derive(Debug, Clone, Default)]
pub struct MiningInput {
    /// Rows of each tracklet (one person by construction), tracklets indexed 0..n.
    pub tracklet_rows: Vec<Vec<usize>>,
    /// Pairs of tracklets that are the same person across cameras (after pruning).
    pub cross_view: Vec<(usize, usize)>,
    /// Per tracklet, the tracklets of its camera that overlap it in time (never the same person).
    pub exclusive: Vec<Vec<usize>>,
}

/// Groups rows by tracklet, keeps the cycle-consistent cross-view matches, finds co-occurring
/// tracklets. `row_of` maps (camera, frame, detection) to a descriptor row.
pub fn mining_input(
    tracklets: &[Tracklet],
    matches: &[TrackletMatch],
    camera_names: &[String],
    row_of: &HashMap<(usize, usize, usize), usize>,
) -> MiningInput {
    let tracklet_rows: Vec<Vec<usize>> = tracklets
        .iter()
        .map(|t| t.members.iter().filter_map(|&(f, d)| row_of.get(&(t.camera, f, d)).copied()).collect())
        .collect();
    let by_key: HashMap<(usize, usize), usize> =
        tracklets.iter().enumerate().map(|(i, t)| ((t.camera, t.id), i)).collect();
    let cam = |name: &str| camera_names.iter().position(|n| n == name);
    let pairs: Vec<(usize, usize)> = matches
        .iter()
        .filter_map(|m| {
            let a = by_key.get(&(cam(&m.camera_a)?, m.tracklet_a))?;
            let b = by_key.get(&(cam(&m.camera_b)?, m.tracklet_b))?;
            Some((*a, *b))
        })
        .collect();
    let cross_view = cycle_consistent(&pairs, tracklets);
    // co-occurring tracklets of one camera
    let spans: Vec<(usize, usize)> = tracklets
        .iter()
        .map(|t| {
            let lo = t.members.iter().map(|m| m.0).min().unwrap_or(0);
            let hi = t.members.iter().map(|m| m.0).max().unwrap_or(0);
            (lo, hi)
        })
        .collect();
    let mut per_cam: HashMap<usize, Vec<usize>> = HashMap::new();
    for (i, t) in tracklets.iter().enumerate() {
        per_cam.entry(t.camera).or_default().push(i);
    }
    let frame_sets: Vec<HashSet<usize>> = tracklets.iter().map(|t| t.members.iter().map(|m| m.0).collect()).collect();
    let exclusive: Vec<Vec<usize>> = tracklets
        .iter()
        .enumerate()
        .map(|(i, t)| {
            per_cam[&t.camera]
                .iter()
                .copied()
                .filter(|&j| j != i && spans[i].0 <= spans[j].1 && spans[j].0 <= spans[i].1)
                // they share at least one frame
                .filter(|&j| tracklets[j].members.iter().any(|m| frame_sets[i].contains(&m.0)))
                .collect()
        })
        .collect();
    MiningInput { tracklet_rows, cross_view, exclusive }
}

/// Drops a match a↔b when some third camera contradicts it: a matches c there and b matches
/// c′ ≠ c in the same camera (a cycle over the camera triple that does not close).
pub fn cycle_consistent(pairs: &[(usize, usize)], tracklets: &[Tracklet]) -> Vec<(usize, usize)> {
    let mut partners: HashMap<usize, HashMap<usize, HashSet<usize>>> = HashMap::new();
    for &(a, b) in pairs {
        partners.entry(a).or_default().entry(tracklets[b].camera).or_default().insert(b);
        partners.entry(b).or_default().entry(tracklets[a].camera).or_default().insert(a);
    }
    let empty = HashMap::new();
    pairs
        .iter()
        .copied()
        .filter(|&(a, b)| {
            let (pa, pb) = (partners.get(&a).unwrap_or(&empty), partners.get(&b).unwrap_or(&empty));
            pa.iter().all(|(cam, ca)| {
                if *cam == tracklets[a].camera || *cam == tracklets[b].camera {
                    return true;
                }
                match pb.get(cam) {
                    // both matched in the third camera: to overlapping sets of tracklets
                    Some(cb) => !ca.is_disjoint(cb),
                    None => true,
                }
            })
        })
        .collect()
}

/// Small deterministic generator (SplitMix64) for sampling.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    pub fn below(&mut self, n: usize) -> usize {
        (self.next_u64() % n.max(1) as u64) as usize
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// Samples `per_group` triplets per positive group (each tracklet, each cross-view pair): anchor and
/// positive from the group, the negative from a tracklet exclusive with the anchor's (or the
/// positive's). `hard`: among 8 candidate negatives, the one most similar to the anchor under
/// `similar` (the paper: only after the first iteration).
pub fn sample_triplets(
    input: &MiningInput,
    per_group: usize,
    hard: bool,
    similar: &dyn Fn(usize, usize) -> f32,
    rng: &mut Rng,
) -> Vec<Triplet> {
    let mut out = Vec::new();
    let negative = |t: usize, a: usize, rng: &mut Rng| -> Option<usize> {
        let ex = &input.exclusive[t];
        let candidates: Vec<usize> = (0..if hard { 8 } else { 1 })
            .filter_map(|_| {
                let u = ex.get(rng.below(ex.len()))?;
                let rows = &input.tracklet_rows[*u];
                rows.get(rng.below(rows.len())).copied()
            })
            .collect();
        candidates.into_iter().max_by(|&x, &y| similar(a, x).total_cmp(&similar(a, y)))
    };
    // within tracklets
    for (t, rows) in input.tracklet_rows.iter().enumerate() {
        if rows.len() < 2 || input.exclusive[t].is_empty() {
            continue;
        }
        for _ in 0..per_group {
            let (a, p) = (rows[rng.below(rows.len())], rows[rng.below(rows.len())]);
            if a == p {
                continue;
            }
            if let Some(n) = negative(t, a, rng) {
                out.push([a, p, n]);
            }
        }
    }
    // across views: twice the share, the paper finds them the more useful
    for &(ta, tb) in &input.cross_view {
        let (ra, rb) = (&input.tracklet_rows[ta], &input.tracklet_rows[tb]);
        if ra.is_empty() || rb.is_empty() {
            continue;
        }
        for k in 0..2 * per_group {
            // alternate which view is the anchor
            let (t, r, s) = if k % 2 == 0 { (ta, ra, rb) } else { (tb, rb, ra) };
            let (a, p) = (r[rng.below(r.len())], s[rng.below(s.len())]);
            if let Some(n) = negative(t, a, rng) {
                out.push([a, p, n]);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tracklet(camera: usize, id: usize, frames: std::ops::Range<usize>) -> Tracklet {
        Tracklet { camera, id, members: frames.map(|f| (f, id)).collect() }
    }

    #[test]
    fn a_cycle_that_does_not_close_is_pruned() {
        // cameras 0, 1, 2; tracklets 0 (cam 0), 1 and 2 (cam 1), 3 (cam 2)
        let ts = vec![tracklet(0, 0, 0..10), tracklet(1, 1, 0..10), tracklet(1, 2, 0..10), tracklet(2, 3, 0..10)];
        // 0↔1, 0↔3, 1↔3: a closed triangle; 2↔3 contradicts nothing on its own… but 0↔2 would
        let closed = cycle_consistent(&[(0, 1), (0, 3), (1, 3)], &ts);
        assert_eq!(closed.len(), 3);
        // 0↔1 and 3↔2 and 0↔3: in camera 1, tracklet 0 (via 1) and 3 (via 2) disagree
        let open = cycle_consistent(&[(0, 1), (3, 2), (0, 3)], &ts);
        assert!(!open.contains(&(0, 3)), "{open:?}");
        assert!(open.contains(&(0, 1)) && open.contains(&(3, 2)));
    }

    #[test]
    fn negatives_come_from_co_occurring_tracklets_of_the_same_camera() {
        let ts = vec![tracklet(0, 0, 0..10), tracklet(0, 1, 5..15), tracklet(0, 2, 20..30), tracklet(1, 3, 0..10)];
        let row_of: HashMap<(usize, usize, usize), usize> = ts
            .iter()
            .flat_map(|t| t.members.iter().map(move |&(f, d)| (t.camera, f, d)))
            .enumerate()
            .map(|(i, k)| (k, i))
            .collect();
        let m = TrackletMatch { camera_a: "a".into(), tracklet_a: 0, camera_b: "b".into(), tracklet_b: 3, frames: 5 };
        let input = mining_input(&ts, &[m], &["a".into(), "b".into()], &row_of);
        assert_eq!(input.exclusive[0], vec![1]);
        assert!(input.exclusive[2].is_empty(), "no overlap in time");
        assert_eq!(input.cross_view, vec![(0, 3)]);
        let mut rng = Rng::new(1);
        let tr = sample_triplets(&input, 4, false, &|_, _| 0.0, &mut rng);
        assert!(!tr.is_empty());
        let tracklet_of = |r: usize| input.tracklet_rows.iter().position(|rows| rows.contains(&r)).unwrap();
        for [a, p, n] in tr {
            let (ta, tp, tn) = (tracklet_of(a), tracklet_of(p), tracklet_of(n));
            assert!(ta == tp || input.cross_view.contains(&(ta.min(tp), ta.max(tp))));
            assert!(input.exclusive[ta].contains(&tn) || input.exclusive[tp].contains(&tn));
        }
    }
}
