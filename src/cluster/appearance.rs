//! The paper's appearance path (§5.1) over tracklets, as one probabilistic cost whose parameters
//! are measured on the scene itself:
//!
//! 1. **Tracklet appearance** — the unit mean of a tracklet's detections' descriptors (those with
//!    ≥ 9 keypoints, the paper's rule), after trimming the share farthest from a first mean (a
//!    neighbour's limbs, a half skeleton, a box mostly covering someone else).
//! 2. **RCC** (Shah & Koltun) over the tracklet means, on the graph of each tracklet's nearest
//!    tracklets that it may be (never one of its own camera at the same time) plus sync's
//!    multi-view matches: the representatives of one person are pulled together while the robust
//!    penalty lets links across people go.
//! 3. **The link model** — how far apart the representatives of two tracklets of one person are,
//!    and of two people, measured on this scene's certain pairs: sync's multi-view matches and a
//!    human's must-links (one person; halves of long tracklets where there are too few), tracklets
//!    of one camera at the same time and a human's cannot-links (two people). A distance becomes
//!    the log-likelihood ratio of the two (smoothed histograms, made monotone).
//! 4. **Constrained correlation clustering** of the tracklet graph with those log-likelihood
//!    ratios as signed weights (the merge geometry uses): clusters join while the summed evidence
//!    says one person, never two tracklets of a camera at the same time.
//!
//! Earlier sessions ran RCC over thousands of sampled detections and cut its representatives'
//! graph at δ; consecutive samples of a tracklet are near-duplicates, so δ came out either too
//! small (nothing joined: 20 clusters for 10 people) or too large, and mutual exclusion was left
//! to evict tracklets afterwards (86 % assigned). Deciding at the tracklet level with a measured
//! cost removes both (BENCHMARKS.md, the oracle curve).

use super::rcc::{rcc_on_graph, RccParams};
use super::Span;
use crate::descriptor::Descriptors;
use crate::io::npy::Matrix;
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};

#[derive(Debug, Clone, serde::Serialize)]
pub struct AppearanceParams {
    /// A detection needs this many keypoints to count towards its tracklet's appearance (the
    /// paper's 9).
    pub min_keypoints: usize,
    /// The share of a tracklet's detections farthest from its first mean left out of the second.
    pub trim: f64,
    /// Each tracklet is scored against this many of its nearest tracklets (the signed graph).
    pub neighbours: usize,
    /// RCC over the tracklet means before the link model (false: the means themselves).
    pub rcc_refine: bool,
    /// RCC's graph: each tracklet's nearest tracklets it may be.
    pub rcc_neighbours: usize,
    pub rcc: RccParams,
    /// The log-likelihood ratio a multi-view match of sync adds to its pair's appearance (sync
    /// can be wrong in a crowd, so it is evidence, not a constraint).
    pub match_weight: f64,
    /// Fewer certain pairs of one person than this: halves of long tracklets join them.
    pub min_known_pairs: usize,
}

impl Default for AppearanceParams {
    fn default() -> Self {
        AppearanceParams {
            min_keypoints: 9,
            trim: 0.2,
            neighbours: 30,
            rcc_refine: true,
            rcc_neighbours: 10,
            rcc: RccParams::default(),
            match_weight: 4.0,
            min_known_pairs: 20,
        }
    }
}

/// Each tracklet's appearance: its unit mean descriptor (None: nothing usable) and how many
/// detections made it.
pub struct TrackletAppearance {
    pub mean: Vec<Option<Vec<f32>>>,
    pub count: Vec<usize>,
}

fn unit(v: &[f32]) -> Option<Vec<f32>> {
    let norm = v.iter().map(|x| x * x).sum::<f32>().sqrt();
    (norm.is_finite() && norm > 1e-12).then(|| v.iter().map(|x| x / norm).collect())
}

fn dot(a: &[f32], b: &[f32]) -> f64 {
    a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum()
}

/// The trimmed unit mean of the given unit rows (None when there are none).
fn trimmed_mean(rows: &[&[f32]], dims: usize, trim: f64) -> Option<Vec<f32>> {
    let mean = |rows: &mut dyn Iterator<Item = &&[f32]>| {
        let mut sum = vec![0.0f32; dims];
        for r in rows {
            sum.iter_mut().zip(r.iter()).for_each(|(s, v)| *s += v);
        }
        unit(&sum)
    };
    let first = mean(&mut rows.iter())?;
    let drop = (rows.len() as f64 * trim) as usize;
    if rows.len() < 5 || drop == 0 {
        return Some(first);
    }
    let mut by_fit: Vec<(f64, usize)> = rows.iter().enumerate().map(|(i, r)| (dot(r, &first), i)).collect();
    by_fit.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    mean(&mut by_fit[..rows.len() - drop].iter().map(|&(_, i)| &rows[i])).or(Some(first))
}

/// The unit descriptors of a tracklet's detections with at least `min_keypoints` keypoints.
fn described(
    scene: &Scene,
    t: &Tracklet,
    lookup: &HashMap<(usize, usize, usize), usize>,
    descriptors: &Descriptors,
    min_keypoints: usize,
) -> Vec<Vec<f32>> {
    t.members
        .iter()
        .filter(|&&(f, d)| scene.poses[t.camera].at(f).get(d).is_some_and(|det| det.visible_count() >= min_keypoints))
        .filter_map(|&(f, d)| lookup.get(&(t.camera, f, d)).and_then(|&i| unit(descriptors.row(i))))
        .collect()
}

/// Step 1: each tracklet's trimmed unit mean over its detections with enough keypoints and a
/// finite descriptor (spurious tracklets: none).
pub fn tracklet_appearance(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &Descriptors,
    spurious: &HashSet<usize>,
    p: &AppearanceParams,
) -> TrackletAppearance {
    let lookup = descriptors.lookup();
    let (mean, count): (Vec<Option<Vec<f32>>>, Vec<usize>) = tracklets
        .par_iter()
        .enumerate()
        .map(|(k, t)| {
            if spurious.contains(&k) {
                return (None, 0);
            }
            let rows = described(scene, t, &lookup, descriptors, p.min_keypoints);
            let refs: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
            (trimmed_mean(&refs, descriptors.dims, p.trim), rows.len())
        })
        .unzip();
    TrackletAppearance { mean, count }
}

/// Step 3's model: the log-likelihood ratio "one person" : "two people" of a cosine distance.
#[derive(Debug, Clone)]
pub struct LinkModel {
    /// The ratio at distances 0, step, 2·step, … `max` (non-increasing).
    llr: Vec<f64>,
    step: f64,
    /// How many pairs of each kind it was measured on.
    pub same_pairs: usize,
    pub different_pairs: usize,
}

/// Grid points of a fitted model.
const GRID: usize = 400;
/// No distance is proof either way: the ratio stays within ±LIMIT.
pub const LIMIT: f64 = 8.0;

impl LinkModel {
    /// Fitted from cosine distances (0–2) of pairs known to be one person and known to be two.
    pub fn fit(same: &[f64], different: &[f64]) -> Option<LinkModel> {
        LinkModel::fit_over(same, different, 2.0)
    }

    /// Fitted from distances in `0..=max` of pairs known to be one person and known to be two
    /// (Gaussian kernel densities, Silverman's robust bandwidth, larger distances clamped to `max`); None
    /// when either side is empty.
    pub fn fit_over(same: &[f64], different: &[f64], max: f64) -> Option<LinkModel> {
        let step = max / GRID as f64;
        let grid: Vec<f64> = (0..=GRID).map(|i| i as f64 * step).collect();
        let density = |v: &[f64]| -> Option<Vec<f64>> {
            let v: Vec<f64> = v.iter().filter(|x| x.is_finite()).map(|x| x.clamp(0.0, max)).collect();
            if v.is_empty() {
                return None;
            }
            let n = v.len() as f64;
            let m = v.iter().sum::<f64>() / n;
            let sd = (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt();
            // Silverman's rule of thumb, robust form (0.9 · min(σ, IQR/1.34) · n^−1/5): a few
            // far values (a mixed-up cluster among one person's pairs) do not blur the peak
            let mut sorted = v.clone();
            sorted.sort_by(f64::total_cmp);
            let q = |f: f64| sorted[((sorted.len() - 1) as f64 * f).round() as usize];
            let iqr = (q(0.75) - q(0.25)) / 1.34;
            let spread = if iqr > 0.0 { sd.min(iqr) } else { sd };
            let h = (0.9 * spread * n.powf(-0.2)).max(2.0 * step);
            let f: Vec<f64> = grid
                .par_iter()
                .map(|g| v.iter().map(|x| (-0.5 * ((g - x) / h).powi(2)).exp()).sum::<f64>() / (n * h))
                .collect();
            // a floor well under the peak: far tails say "unlikely", not "impossible"
            let floor = 1e-3 * f.iter().copied().fold(0.0, f64::max);
            Some(f.into_iter().map(|y| y + floor).collect())
        };
        let (fs, fd) = (density(same)?, density(different)?);
        let raw: Vec<f64> = fs.iter().zip(&fd).map(|(s, d)| (s.ln() - d.ln()).clamp(-LIMIT, LIMIT)).collect();
        // farther is never more likely one person: the closest non-increasing fit, each grid
        // point weighted by how many pairs of either kind lie there
        let weight: Vec<f64> = fs.iter().zip(&fd).map(|(s, d)| s + d).collect();
        let llr = non_increasing_fit(&raw, &weight);
        Some(LinkModel { llr, step, same_pairs: same.len(), different_pairs: different.len() })
    }

    /// The log-likelihood ratio of a distance (linear between grid points).
    pub fn llr(&self, distance: f64) -> f64 {
        let x = (distance.max(0.0) / self.step).min((self.llr.len() - 1) as f64);
        let i = (x.floor() as usize).min(self.llr.len() - 2);
        let s = x - i as f64;
        self.llr[i] * (1.0 - s) + self.llr[i + 1] * s
    }

    /// The distance where the ratio crosses zero (one person and two equally likely).
    pub fn crossing(&self) -> f64 {
        self.llr.iter().position(|v| *v < 0.0).map_or(GRID as f64 * self.step, |i| i as f64 * self.step)
    }
}

/// Whether two tracklets of one camera are two bodies at once: a frame where both have a
/// detection and the boxes are not one body — less than half of the smaller box inside the other.
/// Boxes that coincide in every shared frame are one person detected twice (a duplicate, a
/// partial skeleton over the whole one), which mutual exclusion must not keep apart.
pub(super) fn two_bodies_at_once(scene: &Scene, a: &Tracklet, b: &Tracklet) -> bool {
    if a.camera != b.camera {
        return false;
    }
    let frames = &scene.poses[a.camera];
    let one_body = |f: usize, x: usize, y: usize| -> bool {
        let dets = frames.at(f);
        let (Some(p), Some(q)) = (dets.get(x).and_then(|d| d.bbox()), dets.get(y).and_then(|d| d.bbox())) else {
            return false;
        };
        let area = |b: &crate::scene::BBox| (b.width() * b.height()).max(1.0);
        p.intersection(&q) >= 0.5 * area(&p).min(area(&q))
    };
    let (mut i, mut j) = (0, 0);
    while i < a.members.len() && j < b.members.len() {
        let ((fa, da), (fb, db)) = (a.members[i], b.members[j]);
        match fa.cmp(&fb) {
            std::cmp::Ordering::Less => i += 1,
            std::cmp::Ordering::Greater => j += 1,
            std::cmp::Ordering::Equal => {
                if !one_body(fa, da, db) {
                    return true;
                }
                i += 1;
                j += 1;
            }
        }
    }
    false
}

/// The weighted least-squares non-increasing fit of `y` (pool adjacent violators).
fn non_increasing_fit(y: &[f64], w: &[f64]) -> Vec<f64> {
    // blocks of (mean, weight, length), merged while a block is above the one before it
    let mut blocks: Vec<(f64, f64, usize)> = Vec::with_capacity(y.len());
    for (&v, &wt) in y.iter().zip(w) {
        blocks.push((v, wt.max(1e-12), 1));
        while blocks.len() > 1 && blocks[blocks.len() - 1].0 > blocks[blocks.len() - 2].0 {
            let (b, a) = (blocks.pop().expect("two"), blocks.pop().expect("two"));
            let wt = a.1 + b.1;
            blocks.push(((a.0 * a.1 + b.0 * b.1) / wt, wt, a.2 + b.2));
        }
    }
    blocks.into_iter().flat_map(|(v, _, len)| std::iter::repeat_n(v, len)).collect()
}

/// Pairs known to be two people: tracklets of one camera at the same time (a sweep per camera in
/// order of first frame), and the given cannot-links.
fn known_different(
    spans: &[Span],
    has: &[bool],
    together: &dyn Fn(usize, usize) -> bool,
    cannot: &[(usize, usize)],
) -> Vec<(usize, usize)> {
    let mut out: Vec<(usize, usize)> = cannot.iter().filter(|&&(a, b)| has[a] && has[b]).copied().collect();
    let mut by_camera: HashMap<usize, Vec<usize>> = HashMap::new();
    for (k, s) in spans.iter().enumerate() {
        if has[k] {
            by_camera.entry(s.camera).or_default().push(k);
        }
    }
    for list in by_camera.values_mut() {
        list.sort_by_key(|&k| (spans[k].first, k));
        for (i, &a) in list.iter().enumerate() {
            for &b in &list[i + 1..] {
                if spans[b].first > spans[a].last {
                    break;
                }
                if together(a, b) {
                    out.push((a, b));
                }
            }
        }
    }
    out
}

/// The cosine distances a model is measured on, for the representatives `rep` of each tracklet.
fn distances(rep: &[Option<Vec<f32>>], pairs: &[(usize, usize)]) -> Vec<f64> {
    pairs.iter().filter_map(|&(a, b)| Some(1.0 - dot(rep[a].as_ref()?, rep[b].as_ref()?))).collect()
}

/// Same-person distances from halves of long tracklets (one view: closer than across views, so
/// only used where sync gave too few matches).
fn half_distances(scene: &Scene, tracklets: &[Tracklet], descriptors: &Descriptors, p: &AppearanceParams) -> Vec<f64> {
    let lookup = descriptors.lookup();
    tracklets
        .par_iter()
        .filter_map(|t| {
            let rows = described(scene, t, &lookup, descriptors, p.min_keypoints);
            if rows.len() < 20 {
                return None;
            }
            let refs: Vec<&[f32]> = rows.iter().map(|r| r.as_slice()).collect();
            let (a, b) = refs.split_at(refs.len() / 2);
            Some(1.0 - dot(&trimmed_mean(a, descriptors.dims, p.trim)?, &trimmed_mean(b, descriptors.dims, p.trim)?))
        })
        .collect()
}

/// Step 2: RCC over the tracklet means; the representatives, unit length, per tracklet.
fn refine_with_rcc(
    mean: &[Option<Vec<f32>>],
    dims: usize,
    allowed: &(dyn Fn(usize, usize) -> bool + Sync),
    links: &[(usize, usize)],
    p: &AppearanceParams,
) -> Vec<Option<Vec<f32>>> {
    let nodes: Vec<usize> = (0..mean.len()).filter(|&k| mean[k].is_some()).collect();
    if nodes.len() < 3 {
        return mean.to_vec();
    }
    let at: HashMap<usize, usize> = nodes.iter().enumerate().map(|(i, &k)| (k, i)).collect();
    let row = |i: usize| mean[nodes[i]].as_deref().expect("a node has a mean");
    let nearest: Vec<Vec<usize>> = (0..nodes.len())
        .into_par_iter()
        .map(|i| {
            let mut d: Vec<(f64, usize)> = (0..nodes.len())
                .filter(|&j| j != i && allowed(nodes[i], nodes[j]))
                .map(|j| (1.0 - dot(row(i), row(j)), j))
                .collect();
            d.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)));
            d.into_iter().take(p.rcc_neighbours).map(|e| e.1).collect()
        })
        .collect();
    let mut edges: HashSet<(usize, usize)> = HashSet::new();
    for (i, near) in nearest.iter().enumerate() {
        edges.extend(near.iter().map(|&j| (i.min(j), i.max(j))));
    }
    edges.extend(links.iter().filter_map(|&(a, b)| {
        let (i, j) = (*at.get(&a)?, *at.get(&b)?);
        (i != j && allowed(a, b)).then_some((i.min(j), i.max(j)))
    }));
    let x = Matrix { rows: nodes.len(), cols: dims, data: (0..nodes.len()).flat_map(|i| row(i).to_vec()).collect() };
    let mut graph: Vec<(usize, usize, f64)> =
        edges.into_iter().map(|(i, j)| (i, j, 2.0 * (1.0 - dot(row(i), row(j))).max(0.0))).collect();
    graph.sort_by_key(|e| (e.0, e.1));
    let result = rcc_on_graph(&x, &graph, &p.rcc);
    let mut out = vec![None; mean.len()];
    for (i, &k) in nodes.iter().enumerate() {
        let u: Vec<f32> = result.representatives[i * dims..(i + 1) * dims].iter().map(|v| *v as f32).collect();
        out[k] = unit(&u).or_else(|| mean[k].clone());
    }
    out
}

/// What the appearance clustering found, for reports and the review queue.
pub struct AppearanceClusters {
    /// The cluster of each tracklet (None: no usable appearance, or spurious).
    pub labels: Vec<Option<usize>>,
    /// The link model measured on the scene (None: too few certain pairs of either kind).
    pub model: Option<LinkModel>,
}

/// What else is known about the tracklets (indices into the tracklet list).
#[derive(Default, Clone, Copy)]
pub struct Known<'a> {
    /// Pairs sync saw to be one person (evidence, weighed).
    pub matches: &'a [(usize, usize)],
    /// A human's must-links and cannot-links (hard).
    pub must: &'a [(usize, usize)],
    pub cannot: &'a [(usize, usize)],
    /// Tracklets a human marked spurious: left out.
    pub spurious: Option<&'a HashSet<usize>>,
}

/// The signed appearance graph of the tracklets and what it was measured with (steps 1–3 and the
/// graph of step 4).
struct Measured {
    looks: TrackletAppearance,
    spans: Vec<Span>,
    model: Option<LinkModel>,
    /// Tracklet pairs with their log-likelihood ratios (sync's matches' weight added).
    edges: HashMap<(usize, usize), f64>,
}

fn measure(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &Descriptors,
    known: Known,
    p: &AppearanceParams,
) -> Measured {
    let (links, must, cannot) = (known.matches, known.must, known.cannot);
    let none = HashSet::new();
    let spurious = known.spurious.unwrap_or(&none);
    let n = tracklets.len();
    let looks = tracklet_appearance(scene, tracklets, descriptors, spurious, p);
    let has: Vec<bool> = looks.mean.iter().map(Option::is_some).collect();
    let spans: Vec<Span> = tracklets.iter().map(Span::of).collect();
    let together =
        |a: usize, b: usize| spans[a].overlaps(&spans[b]) && two_bodies_at_once(scene, &tracklets[a], &tracklets[b]);
    let apart: HashSet<(usize, usize)> = cannot.iter().map(|&(a, b)| (a.min(b), a.max(b))).collect();
    let allowed = |a: usize, b: usize| !together(a, b) && !apart.contains(&(a.min(b), a.max(b)));
    let links: Vec<(usize, usize)> =
        links.iter().filter(|&&(a, b)| a != b && has[a] && has[b] && allowed(a, b)).copied().collect();
    let rep = if p.rcc_refine {
        refine_with_rcc(&looks.mean, descriptors.dims, &allowed, &links, p)
    } else {
        looks.mean.clone()
    };
    // step 3: the link model from this scene's certain pairs
    let same_pairs: Vec<(usize, usize)> = links.iter().chain(must).copied().collect();
    let mut same = distances(&rep, &same_pairs);
    if same.len() < p.min_known_pairs {
        same.extend(half_distances(scene, tracklets, descriptors, p));
    }
    let different = distances(&rep, &known_different(&spans, &has, &together, cannot));
    let model = LinkModel::fit(&same, &different);
    let mut edges: HashMap<(usize, usize), f64> = HashMap::new();
    let Some(m) = &model else {
        return Measured { looks, spans, model, edges };
    };
    // step 4's graph: each tracklet's nearest allowed tracklets
    let rows: Vec<usize> = (0..n).filter(|&k| has[k]).collect();
    let scored: Vec<Vec<(usize, f64)>> = rows
        .par_iter()
        .map(|&a| {
            let ra = rep[a].as_deref().expect("has");
            let mut d: Vec<(f64, usize)> = rows
                .iter()
                .filter(|&&b| b != a && allowed(a, b))
                .map(|&b| (1.0 - dot(ra, rep[b].as_deref().expect("has")), b))
                .collect();
            d.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)));
            d.into_iter().take(p.neighbours).map(|(dist, b)| (b, m.llr(dist))).collect()
        })
        .collect();
    for (&a, near) in rows.iter().zip(&scored) {
        for &(b, w) in near {
            edges.insert((a.min(b), a.max(b)), w);
        }
    }
    for &(a, b) in &links {
        let d = 1.0 - dot(rep[a].as_deref().expect("has"), rep[b].as_deref().expect("has"));
        *edges.entry((a.min(b), a.max(b))).or_insert(m.llr(d)) += p.match_weight;
    }
    if std::env::var_os("TROUPE_DEBUG").is_some() {
        eprintln!(
            "appearance: {} tracklets with appearance of {n}, model from {} same / {} different pairs (crossing {:.3}), {} edges",
            rows.len(),
            m.same_pairs,
            m.different_pairs,
            m.crossing(),
            edges.len(),
        );
    }
    Measured { looks, spans, model, edges }
}

/// The appearance clustering of the tracklets.
pub fn cluster_tracklets(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &Descriptors,
    known: Known,
    p: &AppearanceParams,
) -> AppearanceClusters {
    let Measured { looks, spans, model, edges } = measure(scene, tracklets, descriptors, known, p);
    let has: Vec<bool> = looks.mean.iter().map(Option::is_some).collect();
    let mut labels: Vec<Option<usize>> = (0..tracklets.len()).map(|k| has[k].then_some(k)).collect();
    let together =
        |a: usize, b: usize| spans[a].overlaps(&spans[b]) && two_bodies_at_once(scene, &tracklets[a], &tracklets[b]);
    let must: Vec<(usize, usize)> = known.must.iter().filter(|&&(a, b)| has[a] && has[b]).copied().collect();
    let edges = if model.is_some() {
        edges
    } else {
        // nothing to measure a cost on (one person; no camera ever sees two at once): only what
        // is certain joins — sync's matches and a human's must-links — the rest stays apart
        known
            .matches
            .iter()
            .filter(|&&(a, b)| has[a] && has[b] && a != b)
            .map(|&(a, b)| ((a.min(b), a.max(b)), 1.0))
            .collect()
    };
    let merged = super::merge_evicting(&spans, &looks.count, &together, &edges, &must, known.cannot, &[]);
    for (k, l) in labels.iter_mut().enumerate() {
        if l.is_some() {
            *l = Some(merged[k]);
        }
    }
    AppearanceClusters { labels, model }
}

/// Where geometry has clustered (`labels`, per tracklet), appearance joins what geometry could
/// not: clusters that never share a camera at a time (a gap, a camera sync could not place, an
/// exit and re-entry) whose summed appearance evidence says one person. `vetoed`: cluster-label
/// pairs with evidence against them (geometry's disagreement, a human's cannot-link), never
/// joined. Returns how many joins were made.
pub fn join_clusters(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: &Descriptors,
    labels: &mut [Option<usize>],
    known: Known,
    vetoed: &HashSet<(usize, usize)>,
    p: &AppearanceParams,
) -> usize {
    let Measured { model, edges, .. } = measure(scene, tracklets, descriptors, known, p);
    if model.is_none() {
        return 0;
    }
    let mut ids: Vec<usize> = labels.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    let mut spans: Vec<Vec<Span>> = vec![Vec::new(); ids.len()];
    for (k, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            spans[pos(*l)].push(Span::of(&tracklets[k]));
        }
    }
    let mut summed: HashMap<(usize, usize), f64> = HashMap::new();
    for (&(a, b), &w) in &edges {
        if let (Some(la), Some(lb)) = (labels[a], labels[b]) {
            let (x, y) = (pos(la), pos(lb));
            if x != y {
                *summed.entry((x.min(y), x.max(y))).or_default() += w;
            }
        }
    }
    let cannot: Vec<(usize, usize)> = vetoed
        .iter()
        .filter(|(a, b)| ids.binary_search(a).is_ok() && ids.binary_search(b).is_ok())
        .map(|&(a, b)| (pos(a), pos(b)))
        .collect();
    let joined = super::merge(&spans, &summed, &[], &cannot);
    let mut made = HashSet::new();
    for l in labels.iter_mut().flatten() {
        let to = joined[pos(*l)];
        if to != pos(*l) {
            made.insert(pos(*l));
        }
        *l = ids[to];
    }
    made.len()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_link_model_is_monotone_and_crosses_between_the_two_kinds() {
        let same: Vec<f64> = (0..200).map(|i| 0.05 + 0.001 * (i % 50) as f64).collect();
        let different: Vec<f64> = (0..500).map(|i| 0.5 + 0.002 * (i % 100) as f64).collect();
        let m = LinkModel::fit(&same, &different).unwrap();
        // a few different pairs at distance 0 do not turn the whole model negative
        let mut odd = different.clone();
        odd.extend([0.0; 5]);
        assert!(LinkModel::fit(&same, &odd).unwrap().llr(0.06) > 2.0);
        assert!(m.llr(0.06) > 3.0 && m.llr(0.6) < -3.0);
        let c = m.crossing();
        assert!(c > 0.1 && c < 0.5, "crossing {c}");
        let mut last = f64::INFINITY;
        for i in 0..=400 {
            let v = m.llr(i as f64 * 0.005);
            assert!(v <= last + 1e-12 && v.abs() <= LIMIT);
            last = v;
        }
        assert!(LinkModel::fit(&[], &different).is_none());
    }

    #[test]
    fn a_trimmed_mean_ignores_the_odd_rows() {
        let a = [1.0f32, 0.0];
        let b = [0.0f32, 1.0];
        let rows: Vec<&[f32]> = vec![&a, &a, &a, &a, &a, &a, &a, &a, &b, &b];
        let m = trimmed_mean(&rows, 2, 0.2).unwrap();
        assert!(m[0] > 0.999, "{m:?}");
        let nan = [f32::NAN, 1.0];
        assert!(unit(&nan).is_none());
    }
}
