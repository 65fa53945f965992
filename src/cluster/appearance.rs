//! The paper's clustering (§5.1): Robust Continuous Clustering of the appearance descriptors of
//! sampled detections over a graph built from tracklets.
//!
//! - Sampling: detections with ≥ 9 keypoints; of those every one close to another person, and of
//!   the rest only the ones a straight line between their kept tracklet neighbours does not explain
//!   (at least one every `max_gap` frames).
//! - Tracklet similarity: the median cosine distance between their samples; a tracklet's
//!   neighbours are the tracklets nearer than `self_ratio` × the median self-distance of a
//!   tracklet (at most `max_k`), mutual, and never one it cannot be (the same camera at the same
//!   time, a human's cannot-link).
//! - The graph: inside a tracklet each sample links to its nearest samples of that tracklet and to
//!   the next one in time (a plain chain would be too weakly connected for RCC to pull a long
//!   tracklet together: a path's Laplacian has a tiny spectral gap); across two neighbouring
//!   tracklets — and across the multi-view matches that sync found, and a human's must-links,
//!   whatever the descriptors say — each sample links to its nearest sample on the other side.
//! - RCC's labels go back to whole tracklets (the majority of their samples), and a person still
//!   holding two overlapping tracklets of one camera keeps the longer.

use super::rcc::{rcc_on_graph, RccParams};
use super::Span;
use crate::descriptor::Descriptors;
use crate::io::npy::Matrix;
use crate::io::truth_csv::Tracklet;
use crate::scene::{BBox, Scene};
use rayon::prelude::*;
use std::collections::{BTreeSet, HashMap, HashSet};

#[derive(Debug, Clone, serde::Serialize)]
pub struct AppearanceParams {
    /// A detection needs this many keypoints to be sampled (the paper's 9).
    pub min_keypoints: usize,
    /// Close to another person: boxes grown by this share of their height on each side overlap.
    pub near: f32,
    /// Linearly interpolable: box centre and height within this share of the box height of the
    /// line between the kept neighbours.
    pub interpolable: f32,
    /// Never more than this many frames between two samples of a tracklet.
    pub max_gap: usize,
    /// Tracklet neighbours are nearer than this many times the median self-distance…
    pub self_ratio: f64,
    /// …and at most this many; but at least the nearest `min_k` (consecutive frames of a tracklet
    /// can be so alike that no other tracklet is within twice its self-distance, not even the same
    /// person seen by another camera; RCC's robust penalty cuts the wrong ones).
    pub max_k: usize,
    pub min_k: usize,
    /// Samples per tracklet used for the similarities (evenly spaced).
    pub similarity_samples: usize,
    /// Each sample's links to the nearest samples of its own tracklet.
    pub within_k: usize,
    /// Each sample's links to the nearest samples of each neighbouring tracklet.
    pub across_k: usize,
    pub delta_rule: DeltaRule,
    pub rcc: RccParams,
}

/// Where RCC's δ comes from.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub enum DeltaRule {
    /// The reference's: the mean of the shortest 1 % of all squared edges.
    Reference,
    /// The mean of this share of the shortest squared edges between different tracklets.
    AcrossShortest(f64),
}

impl Default for AppearanceParams {
    fn default() -> Self {
        AppearanceParams {
            min_keypoints: 9,
            near: 0.0,
            interpolable: 0.15,
            max_gap: 15,
            self_ratio: 2.0,
            max_k: 10,
            min_k: 3,
            similarity_samples: 12,
            within_k: 4,
            across_k: 1,
            delta_rule: DeltaRule::AcrossShortest(0.8),
            rcc: RccParams::default(),
        }
    }
}

fn centre(b: &BBox) -> (f32, f32) {
    (0.5 * (b.left + b.right), 0.5 * (b.top + b.bottom))
}

fn near(a: &BBox, b: &BBox, share: f32) -> bool {
    let (ga, gb) = (share * a.height(), share * b.height());
    a.left - ga <= b.right + gb
        && b.left - gb <= a.right + ga
        && a.top - ga <= b.bottom + gb
        && b.top - gb <= a.bottom + ga
}

/// The sampled descriptor rows of each tracklet, in frame order (paper §5.1's adaptive sampling).
fn sample(
    scene: &Scene,
    tracklets: &[Tracklet],
    lookup: &HashMap<(usize, usize, usize), usize>,
    p: &AppearanceParams,
) -> Vec<Vec<usize>> {
    tracklets
        .par_iter()
        .map(|t| {
            // (frame, descriptor row, box, close to someone) of the detections that qualify
            let cands: Vec<(usize, usize, BBox, bool)> = t
                .members
                .iter()
                .filter_map(|&(f, d)| {
                    let dets = scene.poses[t.camera].at(f);
                    let det = dets.get(d)?;
                    let row = *lookup.get(&(t.camera, f, d))?;
                    if det.visible_count() < p.min_keypoints {
                        return None;
                    }
                    let b = det.bbox()?;
                    let crowded = dets
                        .iter()
                        .enumerate()
                        .any(|(o, other)| o != d && other.bbox().is_some_and(|ob| near(&b, &ob, p.near)));
                    Some((f, row, b, crowded))
                })
                .collect();
            let explained = |a: usize, z: usize, k: usize| {
                let (fa, fz, fk) = (cands[a].0 as f32, cands[z].0 as f32, cands[k].0 as f32);
                let s = (fk - fa) / (fz - fa).max(1.0);
                let ((ax, ay), (zx, zy), (kx, ky)) = (centre(&cands[a].2), centre(&cands[z].2), centre(&cands[k].2));
                let (ah, zh, kh) = (cands[a].2.height(), cands[z].2.height(), cands[k].2.height());
                let tol = p.interpolable * kh;
                (ax + s * (zx - ax) - kx).abs() < tol
                    && (ay + s * (zy - ay) - ky).abs() < tol
                    && (ah + s * (zh - ah) - kh).abs() < tol
            };
            let mut kept: Vec<usize> = Vec::new();
            let mut last = 0;
            for k in 0..cands.len() {
                let keep = k == 0 || k + 1 == cands.len() || cands[k].3 || cands[k + 1].0 - cands[last].0 > p.max_gap
                    // the next one could not be reached from the last kept by a line through this
                    || !(last + 1..=k).all(|m| explained(last, k + 1, m));
                if keep {
                    kept.push(cands[k].1);
                    last = k;
                }
            }
            kept
        })
        .collect()
}

fn cosine_distance(a: &[f32], b: &[f32]) -> f64 {
    1.0 - a.iter().zip(b).map(|(x, y)| (*x as f64) * (*y as f64)).sum::<f64>()
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

/// RCC's cluster of each tracklet (None: nothing sampled, spurious, or evicted by mutual
/// exclusion). `links`: tracklet pairs seen to be one person (sync's multi-view matches, a
/// human's must-links); `cannot`: pairs known not to be.
pub fn cluster_tracklets(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &Descriptors,
    links: &[(usize, usize)],
    cannot: &[(usize, usize)],
    spurious: &HashSet<usize>,
    p: &AppearanceParams,
) -> Vec<Option<usize>> {
    let n = tracklets.len();
    let lookup = descriptors.lookup();
    let mut samples = sample(scene, tracklets, &lookup, p);
    for &k in spurious {
        samples[k].clear();
    }
    // unit descriptors: cosines are dot products
    let unit: Vec<Vec<f32>> = (0..descriptors.index.len())
        .into_par_iter()
        .map(|i| {
            let r = descriptors.row(i);
            let norm = r.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            r.iter().map(|v| v / norm).collect()
        })
        .collect();
    let dist = |a: usize, b: usize| cosine_distance(&unit[a], &unit[b]);
    let few: Vec<Vec<usize>> = samples
        .iter()
        .map(|s| {
            let m = p.similarity_samples.max(2);
            if s.len() <= m {
                s.clone()
            } else {
                (0..m).map(|i| s[i * (s.len() - 1) / (m - 1)]).collect()
            }
        })
        .collect();
    let self_distance: Vec<f64> = few
        .iter()
        .filter_map(|s| {
            median(s.iter().enumerate().flat_map(|(i, &a)| s[i + 1..].iter().map(move |&b| dist(a, b))).collect())
        })
        .collect();
    let reach = p.self_ratio * median(self_distance).unwrap_or(0.1);
    let spans: Vec<Span> = tracklets.iter().map(Span::of).collect();
    let apart: HashSet<(usize, usize)> = cannot.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    let allowed = |a: usize, b: usize| !spans[a].overlaps(&spans[b]) && !apart.contains(&(a.min(b), a.max(b)));
    // each tracklet's neighbours: nearer than `reach`, the nearest max_k, mutual
    let neighbours: Vec<Vec<usize>> = (0..n)
        .into_par_iter()
        .map(|a| {
            if few[a].is_empty() {
                return Vec::new();
            }
            let mut close: Vec<(f64, usize)> = (0..n)
                .filter(|&b| b != a && !few[b].is_empty() && allowed(a, b))
                .filter_map(|b| {
                    let d = median(few[a].iter().flat_map(|&x| few[b].iter().map(move |&y| dist(x, y))).collect())?;
                    Some((d, b))
                })
                .collect();
            close.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            let within = close.iter().take_while(|c| c.0 <= reach).count();
            close.truncate(within.clamp(p.min_k, p.max_k));
            close.into_iter().map(|(_, b)| b).collect()
        })
        .collect();
    let mut linked: BTreeSet<(usize, usize)> = BTreeSet::new();
    for (a, nb) in neighbours.iter().enumerate() {
        linked.extend(nb.iter().filter(|&&b| neighbours[b].contains(&a)).map(|&b| (a.min(b), a.max(b))));
    }
    linked.extend(
        links
            .iter()
            .filter(|&&(a, b)| a != b && !samples[a].is_empty() && !samples[b].is_empty() && allowed(a, b))
            .map(|&(a, b)| (a.min(b), a.max(b))),
    );
    // the graph over the samples: node = position in `rows`
    let rows: Vec<usize> = samples.iter().flatten().copied().collect();
    if rows.len() < 2 {
        return vec![None; n];
    }
    let mut first_node = Vec::with_capacity(n + 1);
    first_node.push(0);
    for s in &samples {
        first_node.push(first_node.last().unwrap() + s.len());
    }
    let nodes = |t: usize| first_node[t]..first_node[t + 1];
    let mut edges: HashSet<(usize, usize)> = HashSet::new();
    let add = |edges: &mut HashSet<(usize, usize)>, u: usize, v: usize| {
        if u != v {
            edges.insert((u.min(v), u.max(v)));
        }
    };
    let nearest = |from: usize, to: usize, count: usize| -> Vec<usize> {
        let mut d: Vec<(f64, usize)> =
            nodes(to).filter(|&v| v != from).map(|v| (dist(rows[from], rows[v]), v)).collect();
        d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
        d.into_iter().take(count).map(|e| e.1).collect()
    };
    for t in 0..n {
        for u in nodes(t) {
            if u + 1 < first_node[t + 1] {
                add(&mut edges, u, u + 1);
            }
            for v in nearest(u, t, p.within_k) {
                add(&mut edges, u, v);
            }
        }
    }
    let within: HashSet<(usize, usize)> = edges.clone();
    for &(a, b) in &linked {
        for (from, to) in [(a, b), (b, a)] {
            for u in nodes(from) {
                for v in nearest(u, to, p.across_k) {
                    add(&mut edges, u, v);
                }
            }
        }
    }
    let x = Matrix {
        rows: rows.len(),
        cols: descriptors.dims,
        data: rows.iter().flat_map(|&r| unit[r].iter().copied()).collect(),
    };
    let mut graph: Vec<(usize, usize, f64)> = edges
        .into_iter()
        .map(|(u, v)| (u, v, x.row(u).iter().zip(x.row(v)).map(|(a, b)| (*a as f64 - *b as f64).powi(2)).sum()))
        .collect();
    graph.sort_by_key(|e| (e.0, e.1));
    // δ from the edges between tracklets: inside one, consecutive samples are near-duplicates
    // whose lengths would make δ (and the final μ) so small that nothing ends up joined
    let mut across: Vec<f64> = graph.iter().filter(|e| !within.contains(&(e.0, e.1))).map(|e| e.2).collect();
    across.sort_by(f64::total_cmp);
    let delta = match p.delta_rule {
        DeltaRule::Reference => None,
        DeltaRule::AcrossShortest(share) => {
            let m = ((across.len() as f64 * share) as usize).clamp(1, across.len().max(1));
            (!across.is_empty()).then(|| across[..m].iter().sum::<f64>() / m as f64)
        }
    };
    let result = rcc_on_graph(&x, &graph, &RccParams { delta, ..p.rcc.clone() });
    if std::env::var_os("TROUPE_DEBUG").is_some() {
        eprintln!(
            "appearance RCC: {} samples of {} detections, {} edges, {} linked tracklet pairs, reach {reach:.3}, {} clusters, {} iterations",
            x.rows,
            tracklets.iter().map(|t| t.members.len()).sum::<usize>(),
            graph.len(),
            linked.len(),
            result.clusters,
            result.iterations
        );
    }
    // back to tracklets: the majority label of their samples
    let mut labels: Vec<Option<usize>> = (0..n)
        .map(|t| {
            let mut count: HashMap<usize, usize> = HashMap::new();
            for v in nodes(t) {
                *count.entry(result.labels[v]).or_default() += 1;
            }
            count.into_iter().max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0))).map(|(l, _)| l)
        })
        .collect();
    // a cannot-link RCC's clusters still break: the shorter tracklet becomes a cluster of its own
    let mut fresh = result.clusters;
    for &(a, b) in cannot {
        if labels[a].is_some() && labels[a] == labels[b] {
            let shorter = if tracklets[a].members.len() < tracklets[b].members.len() { a } else { b };
            labels[shorter] = Some(fresh);
            fresh += 1;
        }
    }
    // mutual exclusion: within a person, the longer of two overlapping tracklets of a camera stays
    let mut order: Vec<usize> = (0..n).filter(|&k| labels[k].is_some()).collect();
    order.sort_by(|&a, &b| tracklets[b].members.len().cmp(&tracklets[a].members.len()).then(a.cmp(&b)));
    let mut kept: HashMap<usize, Vec<usize>> = HashMap::new();
    for k in order {
        let mine = kept.entry(labels[k].expect("labelled")).or_default();
        if mine.iter().any(|&o| spans[o].overlaps(&spans[k])) {
            labels[k] = None;
        } else {
            mine.push(k);
        }
    }
    labels
}
