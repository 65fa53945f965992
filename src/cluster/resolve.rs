//! Two clusters that stand in the same place for a long time are one person whose join mutual
//! exclusion blocked: a few tracklets of someone else (a crossing, a swap the tracker made) put two
//! detections of one camera at the same time in the merged person. Here such joins are made after
//! all, and the blocking tracklets — the shorter of each conflicting pair — are taken out of the
//! person as clusters of their own (`absorb_fragments` then places them with the person they walk
//! with, or they stay unassigned), when they are a small share of it.

use super::agglomerative::Span;
use super::trajectory::{trajectories, Member};
use crate::scene::Scene;
use std::collections::HashSet;

#[derive(Debug, Clone, serde::Serialize)]
pub struct ResolveParams {
    /// The evicted tracklets may hold at most this share of the smaller cluster's detections.
    pub max_evicted: f64,
    /// A cluster with fewer detections is a fragment: it joins the person it walks with, if any.
    pub fragment: usize,
    /// …within this median distance (m) over their shared frames.
    pub fragment_together: f64,
}

impl Default for ResolveParams {
    fn default() -> Self {
        ResolveParams { max_evicted: 0.1, fragment: 60, fragment_together: 0.5 }
    }
}

/// What a human decided, which these joins respect: `protected` tracklets (under a human
/// constraint) are never evicted or moved, `cannot` tracklet pairs never end up together.
#[derive(Clone, Copy)]
pub struct Decided<'a> {
    pub protected: &'a HashSet<usize>,
    pub cannot: &'a [(usize, usize)],
}

/// The clusters of a labelling: their labels (sorted), tracklets, detections and ground trajectories.
struct Clusters {
    ids: Vec<usize>,
    tracks: Vec<Vec<usize>>,
    members: Vec<Vec<Member>>,
    traj: Vec<std::collections::BTreeMap<i64, nalgebra::Vector2<f64>>>,
}

impl Clusters {
    fn of(scene: &Scene, labels: &[Option<usize>], tracklet_members: &[Vec<Member>]) -> Clusters {
        let mut ids: Vec<usize> = labels.iter().flatten().copied().collect();
        ids.sort_unstable();
        ids.dedup();
        let mut tracks: Vec<Vec<usize>> = vec![Vec::new(); ids.len()];
        for (k, l) in labels.iter().enumerate() {
            if let Some(l) = l {
                tracks[ids.binary_search(l).expect("a label")].push(k);
            }
        }
        let members: Vec<Vec<Member>> =
            tracks.iter().map(|ts| ts.iter().flat_map(|&k| tracklet_members[k].iter().copied()).collect()).collect();
        let traj = trajectories(scene, &members);
        Clusters { ids, tracks, members, traj }
    }
}

fn overlaps(a: &Span, b: &Span) -> bool {
    a.camera == b.camera && a.first <= b.last && b.first <= a.last
}

/// `labels[k]`: tracklet k's cluster (None: spurious/unassigned); `span`/`size` per tracklet;
/// `members(cluster)` via `tracklet_members`; `human`'s protected tracklets are never evicted
/// and its cannot-links never joined; `together`: the trajectory join's parameters, whose
/// evidence of two clusters standing in one place picks the candidates; `unlike(a, b)`: the
/// tracklets `a` and `b` are two bodies (their shapes say two people: a swap split at a crossing
/// where the two stood together, which joined here would be undone). Rewrites `labels`.
#[allow(clippy::too_many_arguments)]
pub fn join_blocked(
    scene: &Scene,
    labels: &mut [Option<usize>],
    spans: &[Span],
    tracklet_members: &[Vec<Member>],
    human: Decided,
    unlike: &dyn Fn(&[usize], &[usize]) -> bool,
    together: &super::TrajectoryParams,
    p: &ResolveParams,
) -> usize {
    let Decided { protected, cannot } = human;
    let Clusters { ids, tracks, traj, .. } = Clusters::of(scene, labels, tracklet_members);
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    // candidate joins: the ones the trajectory join makes for standing in the same place at the
    // same time, strongest (the longest together) first
    let fps = scene.timeline.reference_fps;
    let mut pairs: Vec<(f64, usize, usize)> =
        super::trajectory::together_pairs(&traj, together, fps).into_iter().map(|((a, b), w)| (w, a, b)).collect();
    pairs.sort_by(|x, y| y.0.total_cmp(&x.0).then((x.1, x.2).cmp(&(y.1, y.2))));
    let human_apart: HashSet<(usize, usize)> =
        cannot.iter().filter_map(|&(a, b)| Some((pos(labels[a]?), pos(labels[b]?)))).collect();
    let mut group: Vec<usize> = (0..ids.len()).collect(); // union-find over the clusters
    fn root(g: &[usize], mut i: usize) -> usize {
        while g[i] != i {
            i = g[i];
        }
        i
    }
    let mut joined = 0;
    let mut out: HashSet<usize> = HashSet::new(); // evicted tracklets
    for (_, a, b) in pairs {
        let (ra, rb) = (root(&group, a), root(&group, b));
        let apart = |x: usize, y: usize| (x == ra && y == rb) || (x == rb && y == ra);
        if ra == rb || human_apart.iter().any(|&(x, y)| apart(root(&group, x), root(&group, y))) {
            continue;
        }
        let in_group = |r: usize| -> Vec<usize> {
            (0..ids.len())
                .filter(|&c| root(&group, c) == r)
                .flat_map(|c| tracks[c].iter().copied())
                .filter(|&k| labels[k].is_some() && !out.contains(&k))
                .collect()
        };
        let (ta, tb) = (in_group(ra), in_group(rb));
        if unlike(&ta, &tb) {
            continue;
        }
        let size = |ts: &[usize]| ts.iter().map(|&k| tracklet_members[k].len()).sum::<usize>();
        let mut evict: HashSet<usize> = HashSet::new();
        for &x in &ta {
            for &y in &tb {
                if overlaps(&spans[x], &spans[y]) {
                    evict.insert(if tracklet_members[x].len() <= tracklet_members[y].len() { x } else { y });
                }
            }
        }
        let evicted: usize = evict.iter().map(|&k| tracklet_members[k].len()).sum();
        let target = ta.iter().find(|k| !evict.contains(k)).and_then(|&k| labels[k]);
        if target.is_none()
            || evict.iter().any(|k| protected.contains(k))
            || evicted as f64 > p.max_evicted * size(&ta).min(size(&tb)) as f64
        {
            continue;
        }
        out.extend(evict.iter().copied());
        for &k in tb.iter().filter(|k| !evict.contains(k)) {
            labels[k] = target;
        }
        group[rb] = ra;
        joined += 1;
    }
    // each evicted tracklet: a cluster of its own
    let first_free = labels.iter().flatten().max().map_or(0, |m| m + 1);
    let mut out: Vec<usize> = out.into_iter().collect();
    out.sort_unstable();
    for (fresh, k) in (first_free..).zip(out) {
        labels[k] = Some(fresh);
    }
    joined
}

/// Small clusters (a tracker's leftovers, stretches the multi-view graph could not place) join the
/// large cluster they stand with at the same time, when no camera would see that person twice.
pub fn absorb_fragments(
    scene: &Scene,
    labels: &mut [Option<usize>],
    spans: &[Span],
    tracklet_members: &[Vec<Member>],
    human: Decided,
    p: &ResolveParams,
) -> usize {
    let Decided { protected, cannot } = human;
    let Clusters { ids, tracks, members, traj } = Clusters::of(scene, labels, tracklet_members);
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    let apart: HashSet<(usize, usize)> = cannot
        .iter()
        .filter_map(|&(a, b)| {
            let (x, y) = (pos(labels[a]?), pos(labels[b]?));
            Some((x.min(y), x.max(y)))
        })
        .collect();
    let mut moves = Vec::new();
    for s in (0..ids.len()).filter(|&c| members[c].len() < p.fragment) {
        if tracks[s].iter().any(|k| protected.contains(k)) {
            continue;
        }
        let mut best: Option<(f64, usize)> = None;
        for b in (0..ids.len()).filter(|&c| members[c].len() >= p.fragment) {
            if apart.contains(&(s.min(b), s.max(b))) {
                continue;
            }
            let mut d: Vec<f64> = traj[s].iter().filter_map(|(t, x)| traj[b].get(t).map(|y| (x - y).norm())).collect();
            if d.len() < 3 {
                continue;
            }
            d.sort_by(f64::total_cmp);
            let med = d[d.len() / 2];
            let clash = tracks[s].iter().any(|&x| tracks[b].iter().any(|&y| overlaps(&spans[x], &spans[y])));
            if med < p.fragment_together && !clash && best.is_none_or(|(m, _)| med < m) {
                best = Some((med, b));
            }
        }
        if let Some((_, b)) = best {
            moves.push((s, ids[b]));
        }
    }
    for &(s, to) in &moves {
        for &k in &tracks[s] {
            labels[k] = Some(to);
        }
    }
    moves.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cluster::TrajectoryParams as TP;

    /// Person 0 seen by four cameras, clustered as two halves (cameras 0–1 and 2–3), the second half
    /// holding an `intruder`-frame stretch of person 1 in camera 0.
    fn split_person(intruder: usize) -> (tempfile::TempDir, Scene, Vec<Vec<Member>>, Vec<Span>) {
        let (dir, scene, synth) = crate::cluster::test_scene::two_people_four_cameras();
        let of = |person: i64, c: usize, frames: std::ops::Range<usize>| -> Vec<Member> {
            frames.filter_map(|f| synth.truth[c][f].iter().position(|&q| q == person).map(|d| (c, f, d))).collect()
        };
        let mut members: Vec<Vec<Member>> = (0..4).map(|c| of(0, c, 0..60)).collect();
        // the first `intruder` frames in which camera 0 sees person 1
        members.push(of(1, 0, 0..60).into_iter().take(intruder).collect());
        assert_eq!(members[4].len(), intruder, "camera 0 sees person 1 long enough");
        let spans = members.iter().map(|m| Span { camera: m[0].0, first: m[0].1, last: m.last().unwrap().1 }).collect();
        (dir, scene, members, spans)
    }

    /// `join_blocked` with the default parameters; `protected` and `cannot` as a human left them,
    /// `unlike` what body shape says of two groups of tracklets.
    fn blocked(
        scene: &Scene,
        labels: &mut [Option<usize>],
        members: &[Vec<Member>],
        spans: &[Span],
        protected: &HashSet<usize>,
        cannot: &[(usize, usize)],
        unlike: &dyn Fn(&[usize], &[usize]) -> bool,
    ) -> usize {
        let human = Decided { protected, cannot };
        join_blocked(scene, labels, spans, members, human, unlike, &TP::default(), &ResolveParams::default())
    }

    #[test]
    fn a_join_blocked_by_a_short_stray_tracklet_is_made_without_it() {
        let (_d, scene, members, spans) = split_person(5);
        assert!(members.iter().all(|m| m.len() >= 5), "every tracklet has detections");
        let mut labels = vec![Some(0), Some(0), Some(1), Some(1), Some(1)];
        let n = blocked(&scene, &mut labels, &members, &spans, &HashSet::new(), &[], &|_, _| false);
        assert_eq!(n, 1);
        assert!(labels[..4].iter().all(|l| *l == labels[0] && l.is_some()), "{labels:?}");
        assert!(
            labels[4].is_some() && labels[4] != labels[0],
            "the stray tracklet is left out, as a cluster of its own"
        );
    }

    /// The two halves stand together for half a second only — one ends as the other begins, the
    /// stray tracklet in between — and are joined all the same: the trajectory join's own
    /// evidence, not a minimum stretch.
    #[test]
    fn a_join_blocked_over_a_short_stretch_together_is_made() {
        let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras();
        let of = |person: i64, c: usize, frames: std::ops::Range<usize>| -> Vec<Member> {
            frames.filter_map(|f| synth.truth[c][f].iter().position(|&q| q == person).map(|d| (c, f, d))).collect()
        };
        // the stranger: person 1 in camera 0 or 1 while both halves are there
        let stray = (0..2).map(|c| of(1, c, 25..40)).max_by_key(|m| m.len()).unwrap();
        let mut members: Vec<Vec<Member>> =
            vec![of(0, 0, 0..40), of(0, 1, 0..40), of(0, 2, 25..60), of(0, 3, 25..60), stray];
        assert!(members.iter().all(|m| m.len() >= 3), "every tracklet has detections");
        members[4].truncate(4);
        let spans: Vec<Span> =
            members.iter().map(|m| Span { camera: m[0].0, first: m[0].1, last: m.last().unwrap().1 }).collect();
        assert!(spans[..2].iter().any(|s| s.overlaps(&spans[4])), "the stray tracklet blocks the join");
        let mut labels = vec![Some(0), Some(0), Some(1), Some(1), Some(1)];
        let before = labels.clone();
        let n = blocked(&scene, &mut labels, &members, &spans, &HashSet::new(), &[], &|_, _| false);
        assert_eq!(n, 1, "{labels:?}");
        assert!(labels[..4].iter().all(|l| *l == labels[0]), "{labels:?}");
        assert_ne!(labels[4], labels[0], "the stray tracklet is left out");
        // the same halves when their bodies say two people (a swap split where two stood
        // together): left apart, the stray tracklet where it was
        let mut labels = before.clone();
        let unlike = |a: &[usize], b: &[usize]| a.contains(&0) != b.contains(&0);
        let n = blocked(&scene, &mut labels, &members, &spans, &HashSet::new(), &[], &unlike);
        assert_eq!((n, &labels), (0, &before));
    }

    #[test]
    fn a_large_conflict_or_a_human_decision_keeps_them_apart() {
        let (_d, scene, members, spans) = split_person(15);
        let mut labels = vec![Some(0), Some(0), Some(1), Some(1), Some(1)];
        let before = labels.clone();
        blocked(&scene, &mut labels, &members, &spans, &HashSet::new(), &[], &|_, _| false);
        assert_eq!(labels, before, "15 stray detections (> 10 % of the smaller half) are too many to evict");
        let (_d, scene, members, spans) = split_person(5);
        let mut labels = vec![Some(0), Some(0), Some(1), Some(1), Some(1)];
        let protected: HashSet<usize> = [4].into();
        blocked(&scene, &mut labels, &members, &spans, &protected, &[], &|_, _| false);
        assert_eq!(labels, before, "a tracklet a human placed is never evicted");
        let mut labels = before.clone();
        blocked(&scene, &mut labels, &members, &spans, &HashSet::new(), &[(0, 2)], &|_, _| false);
        assert_eq!(labels, before, "a human cannot-link holds");
    }

    #[test]
    fn a_fragment_joins_the_person_it_walks_with() {
        let (_d, scene, mut members, _) = split_person(10);
        // person 0 seen by cameras 1–3 (one cluster), camera 0's stretch of them as a fragment, and
        // camera 0's stretch of person 1 as another
        let stretch: Vec<Member> = members[0].iter().copied().filter(|m| (30..40).contains(&m.1)).collect();
        members[0] = stretch;
        let spans: Vec<Span> =
            members.iter().map(|m| Span { camera: m[0].0, first: m[0].1, last: m.last().unwrap().1 }).collect();
        let mut labels = vec![Some(5), Some(1), Some(1), Some(1), Some(7)];
        let n = absorb_fragments(
            &scene,
            &mut labels,
            &spans,
            &members,
            Decided { protected: &HashSet::new(), cannot: &[] },
            &ResolveParams::default(),
        );
        assert_eq!(n, 1, "{labels:?}");
        assert_eq!(labels, vec![Some(1), Some(1), Some(1), Some(1), Some(7)], "person 1's stretch stays apart");
        let mut labels = vec![Some(5), Some(1), Some(1), Some(1), Some(7)];
        absorb_fragments(
            &scene,
            &mut labels,
            &spans,
            &members,
            Decided { protected: &[0].into(), cannot: &[] },
            &ResolveParams::default(),
        );
        assert_eq!(labels[0], Some(5), "a human's tracklet stays where it was put");
    }
}
