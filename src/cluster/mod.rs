//! Clustering detections into people (paper §5.1). Scenes with geometry but no appearance
//! descriptors (OpenPose-JSON-only scenes) cluster their tracklet graph by multi-view consistency.

mod agglomerative;
pub mod appearance;
mod consistency;
pub mod edits;
mod graph;
pub mod kmeans;
pub mod knn;
mod matching;
pub mod rcc;
pub mod reentry;
mod resolve;
#[cfg(test)]
mod test_scene;
mod trajectory;
/// The median the clustering uses (of an even count, the mean of the middle two), for other stages' summaries.
pub(crate) use trajectory::median;
mod wide;

pub use agglomerative::{merge, merge_evicting, Span};
pub use consistency::ConsistencyParams;
pub use graph::{multiview_edges, GraphParams, SignedEdges};
pub use resolve::ResolveParams;
pub(crate) use trajectory::trajectories;
pub use trajectory::{join_by_trajectory, TrajectoryParams};

use crate::io::truth_csv::{IdentityRow, Tracklet};
use crate::job::{Cancelled, Job};
use crate::scene::Scene;

/// How detections become people.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    /// The strongest the scene allows: geometry where two calibrated cameras are synced, then
    /// appearance joining the clusters geometry could not (gaps, unplaced cameras); else the
    /// appearance clustering.
    #[default]
    Auto,
    /// Multi-view consistency of the tracklets, then trajectories (descriptors only break ties).
    Geometry,
    /// The paper's RCC over sampled detections' descriptors on the tracklet graph (§5.1).
    Rcc,
}

impl Method {
    /// `Auto` resolved for a synced scene.
    pub fn for_scene(self, scene: &Scene, has_descriptors: bool) -> Method {
        let synced_calibrated = (0..scene.cameras.len())
            .filter(|&c| scene.cameras[c].calibrated && scene.timeline.offsets[c].is_some())
            .count();
        match self {
            Method::Auto if synced_calibrated < 2 && has_descriptors => Method::Rcc,
            Method::Auto => Method::Geometry,
            m => m,
        }
    }
}

#[derive(Debug, Clone, serde::Serialize)]
pub struct ClusterParams {
    pub method: Method,
    pub appearance: appearance::AppearanceParams,
    pub graph: GraphParams,
    pub trajectory: TrajectoryParams,
    pub resolve: ResolveParams,
    pub consistency: ConsistencyParams,
    /// A cluster seen by one camera only needs this many detections to be a person.
    pub min_single_view_detections: usize,
    /// Any cluster needs this many (a second of footage): shorter leftovers no other stage could
    /// place stay unassigned, for a human to see, rather than becoming people of their own.
    pub min_detections: usize,
    /// After geometry, appearance joins the clusters geometry could not (`auto` with descriptors).
    pub appearance_joins: bool,
    /// Clusters never present at once joined across their gap (people who left and came back).
    pub reentry: reentry::ReentryParams,
}

impl Default for ClusterParams {
    fn default() -> Self {
        ClusterParams {
            method: Method::Auto,
            appearance: appearance::AppearanceParams::default(),
            graph: GraphParams::default(),
            trajectory: TrajectoryParams::default(),
            resolve: ResolveParams::default(),
            consistency: ConsistencyParams::default(),
            min_single_view_detections: 60,
            min_detections: 30,
            appearance_joins: false,
            reentry: reentry::ReentryParams::default(),
        }
    }
}

/// The human edits resolved against this run's tracklets (indices into its tracklet list).
struct Human {
    must: Vec<(usize, usize)>,
    /// (tracklet, a tracklet of the person it was put in): of `must`, the ones that move one tracklet.
    assign: Vec<(usize, usize)>,
    cannot: Vec<(usize, usize)>,
    spurious: std::collections::HashSet<usize>,
    /// (person id, its tracklets) of each locked person.
    locked: Vec<(i64, std::collections::BTreeSet<usize>)>,
    /// Single detections marked spurious.
    dropped: std::collections::HashSet<(usize, usize, usize)>,
}

impl Human {
    fn resolve(scene: &Scene, tracklets: &[Tracklet], human: &edits::Constraints) -> Human {
        use std::collections::HashMap;
        let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
        let index: HashMap<(usize, usize), usize> =
            tracklets.iter().enumerate().map(|(k, t)| ((t.camera, t.id), k)).collect();
        let find = |r: &edits::TrackletRef| {
            names.iter().position(|n| *n == r.camera).and_then(|c| index.get(&(c, r.tracklet)).copied())
        };
        let pairs = |v: &[(edits::TrackletRef, edits::TrackletRef)]| -> Vec<(usize, usize)> {
            v.iter().filter_map(|(a, b)| Some((find(a)?, find(b)?))).collect()
        };
        let locked: Vec<(i64, std::collections::BTreeSet<usize>)> =
            human.locked.iter().map(|(id, group)| (*id, group.iter().filter_map(find).collect())).collect();
        let mut must = pairs(&human.must);
        for (_, g) in &locked {
            let g: Vec<usize> = g.iter().copied().collect();
            must.extend(g.windows(2).map(|w| (w[0], w[1])));
        }
        Human {
            must,
            assign: pairs(&human.assign),
            cannot: pairs(&human.cannot),
            spurious: human.spurious.iter().filter_map(find).collect(),
            locked,
            dropped: human
                .spurious_detections
                .iter()
                .filter_map(|(c, f, d)| names.iter().position(|n| n == c).map(|c| (c, *f, *d)))
                .collect(),
        }
    }
}

impl Human {
    /// The tracklets a human decision names (left as the tracker made them).
    fn constrained(&self) -> std::collections::HashSet<usize> {
        let pairs = self.must.iter().chain(&self.assign).chain(&self.cannot);
        pairs
            .flat_map(|&(a, b)| [a, b])
            .chain(self.spurious.iter().copied())
            .chain(self.locked.iter().flat_map(|(_, g)| g.iter().copied()))
            .collect()
    }
}

/// The tracklets with each of `cuts` (tracklet, reference frame) split in two there: the earlier
/// part keeps its place in the list, the later one is appended. Both keep the tracker's id — what
/// `tracklets.csv` and a human's edits name — so a later decision about either names the tracklet
/// the annotator sees. (Indices of the tracklets before the split are unchanged: the human
/// constraints resolved against them still hold.)
fn split_tracklets(scene: &Scene, tracklets: &[Tracklet], cuts: &[(usize, i64)]) -> Vec<Tracklet> {
    let mut out = tracklets.to_vec();
    for &(k, at) in cuts {
        let t = &tracklets[k];
        let later = |f: usize| scene.timeline.reference_frame(t.camera, f as f64).is_some_and(|r| r >= at as f64 - 0.5);
        let (b, a): (Vec<_>, Vec<_>) = t.members.iter().partition(|m| later(m.0));
        if a.is_empty() || b.is_empty() {
            continue;
        }
        out[k].members = a;
        out.push(Tracklet { camera: t.camera, id: t.id, members: b });
    }
    out
}

/// What clustering by geometry decided: who each detection is, and the joins across gaps (made, and
/// left for a human).
pub struct Clustering {
    pub rows: Vec<IdentityRow>,
    pub reentries: reentry::Report,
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
) -> Result<Clustering, Cancelled> {
    job.progress(0.0, "multi-view evidence");
    let edges = multiview_edges(scene, tracklets, &p.graph);
    job.check()?;
    identities_from_edges(scene, tracklets, &edges, descriptors, p, human, job)
}

/// `identities_from_geometry` from its multi-view evidence (`multiview_edges` with `p.graph`),
/// which human edits do not change: re-clustering after an answer reuses it.
pub fn identities_from_edges(
    scene: &Scene,
    tracklets: &[Tracklet],
    edges: &SignedEdges,
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &ClusterParams,
    human: &edits::Constraints,
    job: &Job,
) -> Result<Clustering, Cancelled> {
    let human = Human::resolve(scene, tracklets, human);
    cluster_by_geometry(scene, tracklets, edges, descriptors, p, &human, (consistency::Judged::new(), true), job)
}

/// `identities_from_edges` once the human edits are resolved. `(judged, may_split)`: the
/// three-view check's verdicts so far, and whether tracklets that changed person part-way may be
/// split (once: the split tracklets are clustered again from the start, reusing the verdicts of
/// the moments the split left as they were).
#[allow(clippy::too_many_arguments)]
fn cluster_by_geometry(
    scene: &Scene,
    tracklets: &[Tracklet],
    edges: &SignedEdges,
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &ClusterParams,
    human: &Human,
    (mut judged, may_split): (consistency::Judged, bool),
    job: &Job,
) -> Result<Clustering, Cancelled> {
    use std::collections::HashSet;
    let (must, cannot, spurious) = (&human.must, &human.cannot, &human.spurious);
    let mut edges = edges.clone();
    edges.retain(|(a, b), _| !spurious.contains(a) && !spurious.contains(b));
    job.progress(0.6, "merging tracklets");
    let spans: Vec<Vec<Span>> = tracklets.iter().map(|t| vec![Span::of(t)]).collect();
    let flat: Vec<Span> = spans.iter().map(|s| s[0]).collect();
    let size: Vec<usize> = tracklets.iter().map(|t| t.members.len()).collect();
    // one body detected twice (a duplicate, a partial skeleton over the whole) is not two people
    let together = |a: usize, b: usize| {
        flat[a].overlaps(&flat[b]) && appearance::two_bodies_at_once(scene, &tracklets[a], &tracklets[b])
    };
    // a human's links are made at the end, over whatever the automatic stages decided: made here,
    // a link across time (a re-entry) breaks what the stages in between assume of a first-pass
    // cluster (one stretch of presence), and a merge of two people one camera sees at once would
    // be undone by mutual exclusion — the human decision stands instead. Cannot-links hold throughout.
    let mut first = merge_evicting(&flat, &size, &together, &edges, &[], cannot, &[]);
    // three views say where a cluster's person is: tracklets far from it are someone else, and
    // the merge runs again with them kept apart like one camera's two people at once
    let initial = first.clone();
    let mut apart: std::collections::BTreeSet<(usize, usize)> = Default::default();
    for _ in 0..p.consistency.rounds {
        job.check()?;
        let before = apart.len();
        apart.extend(consistency::foreign_pairs(scene, tracklets, &first, &p.consistency, &mut judged));
        if apart.len() == before {
            break;
        }
        let pairs: Vec<(usize, usize)> = apart.iter().copied().collect();
        first = merge_evicting(&flat, &size, &together, &edges, &[], cannot, &pairs);
    }
    job.check()?;
    // a tracklet that fits its cluster's three-view point and then misses it (or the other way
    // round) followed one person, then another: a tracker's swap at a crossing. Kept whole, its
    // second part blocks its first person's join with their own later part (one camera would see
    // them twice) and drags its second person's place; split, each part goes with its own person.
    // (Judged in the clusters the check ended with, else in those it began with: the check takes
    // a tracklet that missed out of its cluster, and alone it is judged against nothing.)
    if may_split {
        let verdicts = consistency::tracklet_verdicts(scene, tracklets, &first, &p.consistency, &mut judged);
        let before = consistency::tracklet_verdicts(scene, tracklets, &initial, &p.consistency, &mut judged);
        let decided = human.constrained();
        let swap = |v: &[(i64, bool)]| consistency::swap_point(v, p.consistency.min_frames);
        let cuts: Vec<(usize, i64)> = (0..tracklets.len())
            .filter(|k| !decided.contains(k))
            .filter_map(|k| Some((k, swap(&verdicts[k]).or_else(|| swap(&before[k]))?)))
            .collect();
        if std::env::var_os("TROUPE_DEBUG").is_some() {
            eprintln!("cluster: {} tracklets split at a change of person", cuts.len());
        }
        if !cuts.is_empty() {
            let split = split_tracklets(scene, tracklets, &cuts);
            job.progress(0.5, "multi-view evidence of the split tracklets");
            let edges = multiview_edges(scene, &split, &p.graph);
            job.check()?;
            return cluster_by_geometry(scene, &split, &edges, descriptors, p, human, (judged, false), job);
        }
    }
    // second pass: whole clusters joined by where they are over time
    job.progress(0.8, "joining clusters by trajectory");
    let of_clusters = |first: &[usize]| {
        let mut ids: Vec<usize> = first.to_vec();
        ids.sort();
        ids.dedup();
        let mut members: Vec<Vec<trajectory::Member>> = vec![Vec::new(); ids.len()];
        let mut cspans: Vec<Vec<Span>> = vec![Vec::new(); ids.len()];
        for (k, t) in tracklets.iter().enumerate() {
            if spurious.contains(&k) {
                continue;
            }
            let i = ids.binary_search(&first[k]).expect("a label");
            members[i].extend(t.members.iter().map(|&(f, d)| (t.camera, f, d)));
            cspans[i].extend(spans[k].iter().copied());
        }
        let names: Vec<usize> = (0..members.len()).collect();
        let judge = reentry::Judge::new(scene, &members, &names, None);
        (ids, members, cspans, judge)
    };
    let (mut ids, mut members, mut cspans, mut judge) = of_clusters(&first);
    // a cluster whose body changes part-way is two people that a tracker's swap chained together
    // (its tracklet agreed with one person's views, then with another's): split where it changes,
    // each tracklet going with the side most of it is on
    let swaps = judge.swap_times(p.reentry.max_doubt);
    if swaps.iter().any(Option::is_some) {
        let mut fresh = first.iter().max().map_or(0, |m| m + 1);
        let mut later: std::collections::HashMap<usize, usize> = Default::default();
        for (k, t) in tracklets.iter().enumerate() {
            let i = ids.binary_search(&first[k]).expect("a label");
            let Some(at) = swaps[i] else { continue };
            let (c, f) = (t.camera, t.members[t.members.len() / 2].0);
            if scene.timeline.reference_frame(c, f as f64).is_some_and(|r| r.round() as i64 >= at) {
                first[k] = *later.entry(i).or_insert_with(|| {
                    fresh += 1;
                    fresh - 1
                });
            }
        }
        (ids, members, cspans, judge) = of_clusters(&first);
    }
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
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
    // bodies that say two people keep a leaver and an arrival nearby apart
    let unlike = |a: usize, b: usize| judge.shape_llr(a, b).is_some_and(|l| l < 0.0);
    let joined = join_by_trajectory(scene, &members, &cspans, &ccannot, appearance.as_deref(), &unlike, &p.trajectory);
    // and the joins that made one person of two bodies undone
    let joined = judge.split_swaps(&joined, p.reentry.max_doubt);
    let mut labels: Vec<Option<usize>> =
        first.iter().enumerate().map(|(k, &l)| (!spurious.contains(&k)).then(|| joined[pos(l)])).collect();
    job.check()?;
    // joins that mutual exclusion blocked over a few stray tracklets (human decisions untouched)
    let protected: HashSet<usize> =
        must.iter().flat_map(|&(a, b)| [a, b]).chain(cannot.iter().flat_map(|&(a, b)| [a, b])).collect();
    let tracklet_members: Vec<Vec<trajectory::Member>> =
        tracklets.iter().map(|t| t.members.iter().map(|&(f, d)| (t.camera, f, d)).collect()).collect();
    let flat_spans: Vec<Span> = spans.iter().map(|s| s[0]).collect();
    let decided = resolve::Decided { protected: &protected, cannot };
    // — never two that body shape says are two people: a swap split where the two stood
    // together would be undone
    let bodies_of = |ts: &[usize]| -> Vec<usize> {
        let mut v: Vec<usize> = ts.iter().map(|&k| pos(first[k])).collect();
        v.sort_unstable();
        v.dedup();
        v
    };
    let unlike_groups =
        |a: &[usize], b: &[usize]| judge.groups_shape_llr(&bodies_of(a), &bodies_of(b)).is_some_and(|l| l < 0.0);
    resolve::join_blocked(
        scene,
        &mut labels,
        &flat_spans,
        &tracklet_members,
        decided,
        &unlike_groups,
        &p.trajectory,
        &p.resolve,
    );
    resolve::absorb_fragments(scene, &mut labels, &flat_spans, &tracklet_members, decided, &p.resolve);
    job.check()?;
    if let Some(d) = descriptors.filter(|d| p.appearance_joins && !d.index.is_empty()) {
        job.progress(0.9, "joining clusters by appearance");
        // geometry's own joins are the certain pairs of one person the link model is measured on;
        // its evidence against a pair of clusters vetoes their join
        let matches: Vec<(usize, usize)> = edges
            .iter()
            .filter(|(&(a, b), &w)| w > 0.0 && labels[a].is_some() && labels[a] == labels[b])
            .map(|(&k, _)| k)
            .collect();
        let vetoed = cluster_vetoes(&edges, &labels, cannot);
        let known = appearance::Known { matches: &matches, must: &[], cannot, spurious: Some(spurious) };
        appearance::join_clusters(scene, tracklets, d, &mut labels, known, &vetoed, &p.appearance);
        job.check()?;
    }
    job.progress(0.95, "joining people across gaps");
    let vetoed = cluster_vetoes(&edges, &labels, cannot);
    let described = descriptors.filter(|d| !d.index.is_empty());
    let reentries = reentry::join_reentries(scene, tracklets, described, &mut labels, &vetoed, &p.reentry);
    job.check()?;
    duplicates_follow_their_twin(scene, tracklets, &mut labels, &protected);
    apply_links(&mut labels, human);
    let rows = identities_from_labels(scene, tracklets, labels, human, p);
    job.progress(1.0, "done");
    Ok(Clustering { rows, reentries })
}

/// A detector's duplicate of a body is a tracklet of one detection (the tracker keeps it out of its
/// twin's tracklet, see `track2d::LinkParams::duplicate`); alone it is too small to be anyone, so
/// one that no stage joined to others takes the person of its twin. Tracklets under a human's
/// constraint stay as they are.
fn duplicates_follow_their_twin(
    scene: &Scene,
    tracklets: &[Tracklet],
    labels: &mut [Option<usize>],
    protected: &std::collections::HashSet<usize>,
) {
    use std::collections::HashMap;
    let link = crate::track2d::LinkParams::default();
    // detections per label
    let mut size: HashMap<usize, usize> = HashMap::new();
    for (t, l) in tracklets.iter().zip(labels.iter()) {
        if let Some(l) = l {
            *size.entry(*l).or_default() += t.members.len();
        }
    }
    let mut owner: HashMap<(usize, usize, usize), usize> = HashMap::new();
    for (k, t) in tracklets.iter().enumerate() {
        for &(f, d) in &t.members {
            owner.insert((t.camera, f, d), k);
        }
    }
    let alone: Vec<usize> = (0..tracklets.len())
        .filter(|&k| {
            tracklets[k].members.len() == 1
                && !protected.contains(&k)
                && labels[k].is_some_and(|l| size.get(&l) == Some(&1))
        })
        .collect();
    for k in alone {
        let (c, (f, d)) = (tracklets[k].camera, tracklets[k].members[0]);
        let frame = scene.poses[c].at(f);
        let Some(me) = frame.get(d) else { continue };
        let twin = frame.iter().enumerate().find_map(|(e, other)| {
            let l = labels[*owner.get(&(c, f, e))?]?;
            (e != d && size.get(&l).is_some_and(|&n| n > 1) && crate::track2d::is_duplicate(me, other, &link))
                .then_some(l)
        });
        if let Some(l) = twin {
            labels[k] = Some(l);
        }
    }
}

/// A human's links over the automatic labels: an assigned tracklet moves alone into its person;
/// the other links (merges, a split's tracklets together) join their whole clusters.
fn apply_links(labels: &mut [Option<usize>], human: &Human) {
    let mut fresh = labels.iter().flatten().max().map_or(0, |m| m + 1);
    let mut next = || {
        fresh += 1;
        fresh - 1
    };
    for &(t, person) in &human.assign {
        let to = match labels[person] {
            Some(l) => l,
            None => {
                let l = next();
                labels[person] = Some(l);
                l
            }
        };
        labels[t] = Some(to);
    }
    for &(a, b) in human.must.iter().filter(|p| !human.assign.contains(p)) {
        match (labels[a], labels[b]) {
            (Some(x), Some(y)) if x != y => {
                for l in labels.iter_mut().filter(|l| **l == Some(y)) {
                    *l = Some(x);
                }
            }
            (Some(x), None) => labels[b] = Some(x),
            (None, Some(y)) => labels[a] = Some(y),
            (None, None) => {
                let l = next();
                labels[a] = Some(l);
                labels[b] = Some(l);
            }
            _ => {}
        }
    }
}

/// Cluster-label pairs that must not be joined: geometry's summed evidence between them is
/// against it, or a human kept two of their tracklets apart.
fn cluster_vetoes(
    edges: &SignedEdges,
    labels: &[Option<usize>],
    cannot: &[(usize, usize)],
) -> std::collections::HashSet<(usize, usize)> {
    let mut between: std::collections::HashMap<(usize, usize), f64> = Default::default();
    for (&(a, b), &w) in edges {
        if let (Some(x), Some(y)) = (labels[a], labels[b]) {
            if x != y {
                *between.entry((x.min(y), x.max(y))).or_default() += w;
            }
        }
    }
    let mut vetoed: std::collections::HashSet<(usize, usize)> =
        between.into_iter().filter(|(_, w)| *w < 0.0).map(|(k, _)| k).collect();
    vetoed
        .extend(cannot.iter().filter_map(|&(a, b)| Some((labels[a]?, labels[b]?))).map(|(x, y)| (x.min(y), x.max(y))));
    vetoed
}

/// The paper's method (§5.1, `appearance`): tracklet appearance refined by RCC, sync's multi-view
/// matches (`links`, tracklet index pairs) as evidence, a measured link model, and constrained
/// merging; a human's links hold and a locked person keeps its tracklets.
pub fn identities_from_appearance(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &crate::descriptor::Descriptors,
    links: &[(usize, usize)],
    p: &ClusterParams,
    human: &edits::Constraints,
    job: &Job,
) -> Result<Vec<IdentityRow>, Cancelled> {
    let human = Human::resolve(scene, tracklets, human);
    job.progress(0.0, "clustering appearance (RCC)");
    let known =
        appearance::Known { matches: links, must: &human.must, cannot: &human.cannot, spurious: Some(&human.spurious) };
    let labels = appearance::cluster_tracklets(scene, tracklets, descriptors, known, &p.appearance).labels;
    job.check()?;
    let rows = identities_from_labels(scene, tracklets, labels, &human, p);
    job.progress(1.0, "done");
    Ok(rows)
}

/// One row per detection of the scene from each tracklet's cluster (None: unassigned): locked
/// people keep exactly their tracklets and ids, the other clusters become people largest first,
/// and clusters too small to be a person (`min_detections`, or `min_single_view_detections` when
/// one camera saw them) stay unassigned.
fn identities_from_labels(
    scene: &Scene,
    tracklets: &[Tracklet],
    mut labels: Vec<Option<usize>>,
    human: &Human,
    p: &ClusterParams,
) -> Vec<IdentityRow> {
    use std::collections::{BTreeSet, HashMap, HashSet};
    // locked people: exactly their tracklets; whatever else clustered with them is left unassigned
    let mut pinned: HashMap<usize, i64> = HashMap::new();
    for (id, g) in &human.locked {
        let Some(&anchor) = g.iter().next() else { continue };
        let Some(cluster) = labels[anchor] else { continue };
        for (k, l) in labels.iter_mut().enumerate() {
            if *l == Some(cluster) && !g.contains(&k) {
                *l = None;
            }
        }
        pinned.insert(cluster, *id);
    }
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
                let who = if human.dropped.contains(&(c, f, d)) {
                    -1
                } else {
                    assigned.get(&(c, f, d)).copied().unwrap_or(-1)
                };
                rows.push(IdentityRow { camera: c, frame: f, detection: d, person: who });
            }
        }
    }
    rows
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

#[cfg(test)]
mod twin_tests {
    use super::*;

    /// A camera of the two-person scene with a detector's duplicate of person 0 at frame 10 (a
    /// partial skeleton 2 px off): the duplicate's tracklet of one detection takes person 0's label;
    /// a lone detection of person 1, no one's duplicate, keeps its own; so does a protected one.
    #[test]
    fn a_duplicate_left_alone_joins_its_twin() {
        let (_d, mut scene, synth) = test_scene::two_people_four_cameras();
        let seen = |c: usize, person: i64| -> Vec<(usize, usize)> {
            (0..60).filter_map(|f| Some((f, synth.truth[c][f].iter().position(|&q| q == person)?))).collect()
        };
        // the camera that sees both people most
        let c = (0..4).max_by_key(|&c| seen(c, 0).len().min(seen(c, 1).len())).unwrap();
        let (zero, one) = (seen(c, 0), seen(c, 1));
        assert!(zero.len() > 20 && one.len() > 20, "camera {c} sees both");
        let (at, of_zero) = zero[10];
        let frame = &mut scene.poses[c].frames[at];
        let mut twin = frame[of_zero].clone();
        twin.index = frame.len();
        for (j, k) in twin.keypoints.iter_mut().enumerate() {
            if j % 3 == 0 {
                *k = crate::scene::Keypoint::default();
            } else {
                k.x += 2.0;
            }
        }
        let dup = twin.index;
        frame.push(twin);
        let track = |id: usize, members: Vec<(usize, usize)>| Tracklet { camera: c, id, members };
        let lone = one[one.len() / 2];
        let tracklets = vec![
            track(0, zero.clone()),
            track(1, one.iter().copied().filter(|&m| m != lone).collect()),
            track(2, vec![(at, dup)]),
            track(3, vec![lone]),
        ];
        let mut labels = vec![Some(0), Some(1), Some(2), Some(3)];
        duplicates_follow_their_twin(&scene, &tracklets, &mut labels, &Default::default());
        assert_eq!(labels, vec![Some(0), Some(1), Some(0), Some(3)]);
        let mut labels = vec![Some(0), Some(1), Some(2), Some(3)];
        duplicates_follow_their_twin(&scene, &tracklets, &mut labels, &[2].into_iter().collect());
        assert_eq!(labels[2], Some(2), "a human's constraint holds");
    }
}

#[cfg(test)]
mod swap_tests {
    use super::*;

    /// Camera 1's tracker swaps the two people at frame 45 (each of its tracklets follows one, then
    /// the other); cameras 0, 2 and 3 follow each throughout. The swapped tracklets are split where
    /// their person changes and every detection ends up with its own person.
    #[test]
    fn tracklets_a_tracker_swapped_are_split_and_each_part_goes_with_its_person() {
        let (_d, scene, synth) = test_scene::two_people_four_cameras();
        let of = |c: usize, person: i64, frames: std::ops::Range<usize>| -> Vec<(usize, usize)> {
            frames.filter_map(|f| Some((f, synth.truth[c][f].iter().position(|&q| q == person)?))).collect()
        };
        let mut tracklets: Vec<Tracklet> = Vec::new();
        for (p, q) in [(0, 1), (1, 0)] {
            let members = [of(1, p, 0..45), of(1, q, 45..60)].concat();
            tracklets.push(Tracklet { camera: 1, id: tracklets.len(), members });
        }
        for c in [0, 2, 3] {
            for p in 0..2 {
                tracklets.push(Tracklet { camera: c, id: tracklets.len(), members: of(c, p, 0..60) });
            }
        }
        let sizes: Vec<usize> = tracklets.iter().map(|t| t.members.len()).collect();
        assert!(sizes[..2].iter().all(|&n| n >= 55) && sizes.iter().all(|&n| n >= 10), "{sizes:?}");
        let job = Job::default();
        let out =
            identities_from_geometry(&scene, &tracklets, None, &ClusterParams::default(), &Default::default(), &job)
                .unwrap();
        // one label per true person, different ones for the two
        let mut label: std::collections::HashMap<i64, i64> = Default::default();
        let given: std::collections::HashSet<(usize, usize, usize)> =
            tracklets.iter().flat_map(|t| t.members.iter().map(|&(f, d)| (t.camera, f, d))).collect();
        for r in out.rows.iter().filter(|r| given.contains(&(r.camera, r.frame, r.detection))) {
            let truth = synth.truth[r.camera][r.frame][r.detection];
            // (camera 0's short view of person 1 may stay unassigned; the swapped camera's may not)
            assert!(r.person >= 0 || r.camera == 0, "camera {} frame {} assigned", r.camera, r.frame);
            if r.person >= 0 {
                assert_eq!(*label.entry(truth).or_insert(r.person), r.person, "camera {} frame {}", r.camera, r.frame);
            }
        }
        assert_eq!(label.len(), 2);
        assert_ne!(label[&0], label[&1]);
    }
}
