//! Clustering detections into people (paper §5.1). Scenes with geometry but no appearance
//! descriptors (OpenPose-JSON-only scenes) cluster their tracklet graph by multi-view consistency.

mod agglomerative;
pub mod edits;
mod graph;
pub mod kmeans;
pub mod rcc;
mod resolve;
mod trajectory;

pub use agglomerative::{merge, Span};
pub use graph::{multiview_edges, GraphParams, SignedEdges};
pub use resolve::ResolveParams;
pub use trajectory::{join_by_trajectory, TrajectoryParams};

use crate::io::truth_csv::{IdentityRow, Tracklet};
use crate::job::{Cancelled, Job};
use crate::scene::Scene;

#[derive(Debug, Clone, serde::Serialize)]
pub struct ClusterParams {
    pub graph: GraphParams,
    pub trajectory: TrajectoryParams,
    pub resolve: ResolveParams,
    /// A cluster seen by one camera only needs this many detections to be a person.
    pub min_single_view_detections: usize,
    /// Any cluster needs this many (a second of footage): shorter leftovers no other stage could
    /// place stay unassigned, for a human to see, rather than becoming people of their own.
    pub min_detections: usize,
}

impl Default for ClusterParams {
    fn default() -> Self {
        ClusterParams {
            graph: GraphParams::default(),
            trajectory: TrajectoryParams::default(),
            resolve: ResolveParams::default(),
            min_single_view_detections: 60,
            min_detections: 30,
        }
    }
}

/// Who each detection is: one row per detection of the scene, person −1 when unassigned. The
/// human edits' constraints are hard: must-links join, cannot-links never do, spurious is −1,
/// a locked person keeps exactly its tracklets and its id.
pub fn identities_from_geometry(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &ClusterParams,
    human: &edits::Constraints,
    job: &Job,
) -> Result<Vec<IdentityRow>, Cancelled> {
    use std::collections::{BTreeSet, HashMap, HashSet};
    let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
    let index: HashMap<(usize, usize), usize> =
        tracklets.iter().enumerate().map(|(k, t)| ((t.camera, t.id), k)).collect();
    let find = |r: &edits::TrackletRef| {
        names.iter().position(|n| *n == r.camera).and_then(|c| index.get(&(c, r.tracklet)).copied())
    };
    let pairs = |v: &[(edits::TrackletRef, edits::TrackletRef)]| -> Vec<(usize, usize)> {
        v.iter().filter_map(|(a, b)| Some((find(a)?, find(b)?))).collect()
    };
    let spurious: HashSet<usize> = human.spurious.iter().filter_map(find).collect();
    let mut must = pairs(&human.must);
    for (_, group) in &human.locked {
        let g: Vec<usize> = group.iter().filter_map(find).collect();
        must.extend(g.windows(2).map(|w| (w[0], w[1])));
    }
    let cannot = pairs(&human.cannot);

    job.progress(0.0, "multi-view evidence");
    let mut edges = multiview_edges(scene, tracklets, &p.graph);
    edges.retain(|(a, b), _| !spurious.contains(a) && !spurious.contains(b));
    job.check()?;
    job.progress(0.6, "merging tracklets");
    let spans: Vec<Vec<Span>> = tracklets
        .iter()
        .map(|t| {
            vec![Span {
                camera: t.camera,
                first: t.members.first().map_or(0, |m| m.0),
                last: t.members.last().map_or(0, |m| m.0),
            }]
        })
        .collect();
    let first = merge(&spans, &edges, &must, &cannot);
    job.check()?;
    // second pass: whole clusters joined by where they are over time
    job.progress(0.8, "joining clusters by trajectory");
    let mut ids: Vec<usize> = first.clone();
    ids.sort();
    ids.dedup();
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    let mut members: Vec<Vec<trajectory::Member>> = vec![Vec::new(); ids.len()];
    let mut cspans: Vec<Vec<Span>> = vec![Vec::new(); ids.len()];
    for (k, t) in tracklets.iter().enumerate() {
        if spurious.contains(&k) {
            continue;
        }
        let i = pos(first[k]);
        members[i].extend(t.members.iter().map(|&(f, d)| (t.camera, f, d)));
        cspans[i].extend(spans[k].iter().copied());
    }
    let ccannot: Vec<(usize, usize)> = cannot.iter().map(|&(a, b)| (pos(first[a]), pos(first[b]))).collect();
    // each cluster's mean appearance, where descriptors exist
    let appearance: Option<Vec<Option<Vec<f32>>>> = descriptors.filter(|d| !d.index.is_empty()).map(|d| {
        let lookup = d.lookup();
        members
            .iter()
            .map(|ms| match d.unit_mean(&lookup, ms.iter().copied()) {
                (mean, n) if n >= 5 => mean,
                _ => None,
            })
            .collect()
    });
    let joined = join_by_trajectory(scene, &members, &cspans, &ccannot, appearance.as_deref(), &p.trajectory);
    let mut labels: Vec<Option<usize>> =
        first.iter().enumerate().map(|(k, &l)| (!spurious.contains(&k)).then(|| joined[pos(l)])).collect();
    job.check()?;
    // joins that mutual exclusion blocked over a few stray tracklets (human decisions untouched)
    let protected: HashSet<usize> =
        must.iter().flat_map(|&(a, b)| [a, b]).chain(cannot.iter().flat_map(|&(a, b)| [a, b])).collect();
    let tracklet_members: Vec<Vec<trajectory::Member>> =
        tracklets.iter().map(|t| t.members.iter().map(|&(f, d)| (t.camera, f, d)).collect()).collect();
    let flat_spans: Vec<Span> = spans.iter().map(|s| s[0]).collect();
    resolve::join_blocked(scene, &mut labels, &flat_spans, &tracklet_members, &protected, &cannot, &p.resolve);
    resolve::absorb_fragments(scene, &mut labels, &flat_spans, &tracklet_members, &protected, &cannot, &p.resolve);
    job.check()?;
    // locked people: exactly their tracklets; whatever else clustered with them is left unassigned
    let mut pinned: HashMap<usize, i64> = HashMap::new();
    for (id, group) in &human.locked {
        let g: BTreeSet<usize> = group.iter().filter_map(find).collect();
        let Some(&anchor) = g.iter().next() else { continue };
        let Some(cluster) = labels[anchor] else { continue };
        for (k, l) in labels.iter_mut().enumerate() {
            if *l == Some(cluster) && !g.contains(&k) {
                *l = None;
            }
        }
        pinned.insert(cluster, *id);
    }
    // clusters → people, largest first after the pinned ids; tiny single-view clusters stay unassigned
    let mut size: HashMap<usize, (usize, BTreeSet<usize>)> = HashMap::new();
    for (t, l) in tracklets.iter().zip(&labels) {
        if let Some(l) = l {
            let e = size.entry(*l).or_default();
            e.0 += t.members.len();
            e.1.insert(t.camera);
        }
    }
    let mut order: Vec<(usize, usize)> = size
        .iter()
        .filter(|(l, (n, cams))| {
            !pinned.contains_key(l) && *n >= p.min_detections && (cams.len() >= 2 || *n >= p.min_single_view_detections)
        })
        .map(|(l, (n, _))| (*l, *n))
        .collect();
    order.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let taken: HashSet<i64> = pinned.values().copied().collect();
    let mut person: HashMap<usize, i64> = pinned.clone();
    let mut next = 0i64;
    for (l, _) in order {
        while taken.contains(&next) {
            next += 1;
        }
        person.insert(l, next);
        next += 1;
    }
    let dropped: HashSet<(usize, usize, usize)> = human
        .spurious_detections
        .iter()
        .filter_map(|(c, f, d)| names.iter().position(|n| n == c).map(|c| (c, *f, *d)))
        .collect();
    let mut assigned: HashMap<(usize, usize, usize), i64> = HashMap::new();
    for (t, l) in tracklets.iter().zip(&labels) {
        if let Some(p) = l.and_then(|l| person.get(&l)) {
            for &(f, d) in &t.members {
                assigned.insert((t.camera, f, d), *p);
            }
        }
    }
    let mut rows = Vec::with_capacity(scene.detection_count());
    for (c, track) in scene.poses.iter().enumerate() {
        for (f, dets) in track.frames.iter().enumerate() {
            for d in 0..dets.len() {
                let who =
                    if dropped.contains(&(c, f, d)) { -1 } else { assigned.get(&(c, f, d)).copied().unwrap_or(-1) };
                rows.push(IdentityRow { camera: c, frame: f, detection: d, person: who });
            }
        }
    }
    job.progress(1.0, "done");
    Ok(rows)
}

/// The paper's k-means baseline: the detections' descriptors in `people` clusters; detections with
/// no descriptor (too few keypoints) stay unassigned.
pub fn identities_from_kmeans(
    scene: &Scene,
    descriptors: &crate::descriptor::Descriptors,
    people: usize,
) -> Vec<IdentityRow> {
    let labels = kmeans::kmeans(&descriptors.data, descriptors.dims, people, 100, 7);
    let assigned: std::collections::HashMap<(usize, usize, usize), i64> =
        descriptors.index.iter().zip(&labels).map(|(k, l)| (*k, *l as i64)).collect();
    let mut rows = Vec::with_capacity(scene.detection_count());
    for (c, track) in scene.poses.iter().enumerate() {
        for (f, dets) in track.frames.iter().enumerate() {
            for d in 0..dets.len() {
                rows.push(IdentityRow {
                    camera: c,
                    frame: f,
                    detection: d,
                    person: assigned.get(&(c, f, d)).copied().unwrap_or(-1),
                });
            }
        }
    }
    rows
}
