//! Re-identification across gaps: a person who leaves every view and comes back is, after the
//! clustering by geometry, two clusters that are never present at the same time. Every such pair
//! is scored by cues that say one person or two, each a log-likelihood ratio measured on the scene
//! itself (no hand-set similarity threshold):
//! - **body shape** (calibrated cameras): bone lengths triangulated frame by frame, stable per
//!   person to millimetres over many frames — a soft biometric that JSON-only scenes have too;
//! - **appearance** (descriptors): the cluster's mean descriptor;
//! - **plausibility**: a gap a person could not have walked (faster than anyone in the scene was
//!   seen to move) vetoes the pair.
//!
//! One person's pairs are measured on the two halves of each long cluster, two people's on
//! clusters present at the same time. The pairs are then joined by constrained agglomeration —
//! best first, never two clusters present at once, each join re-scored on the merged cluster —
//! and only while the join is clear: its ratio against "apart" and against the best competing
//! join (a cluster that could take its place) gives an estimated chance of being wrong; above
//! `max_doubt` the pair is left apart and reported for a human to decide.

use super::appearance::{LinkModel, LIMIT};
use super::trajectory::{median, trajectories, Member};
use crate::descriptor::Descriptors;
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use nalgebra::Vector2;
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap, HashSet};

mod shape;
use shape::{bone_lengths, estimate, population_spread, precision_llr, shape_distance, Estimate, Shape, BONES};

#[derive(Debug, Clone, serde::Serialize)]
pub struct ReentryParams {
    /// A join is made only when its estimated chance of being wrong is below this.
    pub max_doubt: f64,
}

impl Default for ReentryParams {
    fn default() -> Self {
        ReentryParams { max_doubt: 0.1 }
    }
}

/// One pair of clusters considered for a join across a gap.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
pub struct Decision {
    /// The clusters' labels (before the join).
    pub a: usize,
    pub b: usize,
    /// Detections of each.
    pub a_detections: usize,
    pub b_detections: usize,
    /// The longest tracklet of each side: what a human's must-link or cannot-link would name.
    pub a_tracklet: Option<super::edits::TrackletRef>,
    pub b_tracklet: Option<super::edits::TrackletRef>,
    /// Reference frames: the end of the earlier one's presence and the start of the later one's
    /// (the end after the start where the two overlap, by under a second, at a handover).
    pub gap: (i64, i64),
    /// Summed log-likelihood ratio one person : two, and each cue's share (None: no evidence).
    pub llr: f64,
    pub shape: Option<f64>,
    pub appearance: Option<f64>,
    pub plausible: bool,
    /// The best competing join's ratio (0: only "apart" competes).
    pub runner_up: f64,
    /// Estimated chance that joining them is wrong: 1 / (1 + e^(llr − runner-up)).
    pub doubt: f64,
    pub joined: bool,
}

/// What re-identification did: the joins made and the pairs left for a human.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Report {
    /// How many one-person / two-people pairs each cue's model was measured on.
    pub shape_pairs: (usize, usize),
    pub appearance_pairs: (usize, usize),
    /// The fastest anyone was seen to move (m/s, over 2 s), bounding what a gap allows.
    pub walk_bound: Option<f64>,
    pub decisions: Vec<Decision>,
}

impl Report {
    pub fn joins(&self) -> usize {
        self.decisions.iter().filter(|d| d.joined).count()
    }
    pub fn undecided(&self) -> usize {
        self.decisions.iter().filter(|d| !d.joined).count()
    }
}

/// A cluster's body: when it is present, its bone lengths frame by frame, its look, its path.
#[derive(Clone)]
struct Body {
    labels: Vec<usize>,
    detections: usize,
    /// Reference frames present, as sorted disjoint runs.
    runs: Vec<(i64, i64)>,
    /// Per bone: (reference frame, length in m), sorted by frame.
    lengths: Vec<Vec<(i64, f64)>>,
    /// Sum of unit descriptors and their count (with their frames for the halves).
    look: Vec<(i64, Vec<f32>)>,
    path: BTreeMap<i64, Vector2<f64>>,
    /// The shape and the mean look over all of it (kept up to date by `finish`).
    whole_shape: Vec<Option<Estimate>>,
    mean_look: Option<Vec<f32>>,
}

impl Body {
    fn finish(mut self) -> Body {
        self.whole_shape = shape(&self, i64::MIN, i64::MAX);
        self.mean_look = unit_mean(self.look.iter().map(|x| &x.1));
        self
    }
}

/// A body's shape: one estimate per bone (from the samples in frames `lo..=hi`).
fn shape(b: &Body, lo: i64, hi: i64) -> Vec<Option<Estimate>> {
    b.lengths
        .iter()
        .map(|s| {
            let v: Vec<f64> = s.iter().filter(|(t, _)| (lo..=hi).contains(t)).map(|x| x.1).collect();
            estimate(&v)
        })
        .collect()
}

/// The standard error of the random-effects pool of estimates (DerSimonian & Laird's moment
/// estimate of the variance between them; 0 for fewer than two).
fn random_effects_se(parts: &[Estimate]) -> f64 {
    if parts.len() < 2 {
        return 0.0;
    }
    let w: Vec<f64> = parts.iter().map(|e| e.se.powi(-2)).collect();
    let sw: f64 = w.iter().sum();
    let mean = parts.iter().zip(&w).map(|(e, w)| w * e.value).sum::<f64>() / sw;
    let q: f64 = parts.iter().zip(&w).map(|(e, w)| w * (e.value - mean).powi(2)).sum();
    let c = sw - w.iter().map(|w| w * w).sum::<f64>() / sw;
    let between = ((q - (parts.len() - 1) as f64) / c).max(0.0);
    parts.iter().map(|e| 1.0 / (e.se.powi(2) + between)).sum::<f64>().recip().sqrt()
}

/// A shape in millimetres with its standard errors, for `TROUPE_DEBUG`.
fn shape_text(s: &[Option<Estimate>]) -> String {
    let v: Vec<String> =
        s.iter().map(|e| e.map_or("-".into(), |e| format!("{:.0}±{:.1}", e.value * 1000.0, e.se * 1000.0))).collect();
    v.join(" ")
}

fn unit_mean<'a>(rows: impl Iterator<Item = &'a Vec<f32>>) -> Option<Vec<f32>> {
    let mut sum: Vec<f64> = Vec::new();
    let mut n = 0;
    for r in rows {
        if sum.is_empty() {
            sum = vec![0.0; r.len()];
        }
        sum.iter_mut().zip(r).for_each(|(s, v)| *s += *v as f64);
        n += 1;
    }
    let norm = sum.iter().map(|v| v * v).sum::<f64>().sqrt();
    (n >= 5 && norm > 0.0).then(|| sum.iter().map(|v| (v / norm) as f32).collect())
}

fn cosine_distance(a: &[f32], b: &[f32]) -> f64 {
    1.0 - a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64).sum::<f64>()
}

fn runs_of(frames: &mut Vec<i64>) -> Vec<(i64, i64)> {
    frames.sort_unstable();
    frames.dedup();
    let mut runs: Vec<(i64, i64)> = Vec::new();
    for &t in frames.iter() {
        match runs.last_mut() {
            Some(r) if r.1 + 1 == t => r.1 = t,
            _ => runs.push((t, t)),
        }
    }
    runs
}

/// Frames two presences share: both are sorted disjoint runs, walked side by side (every pair of
/// runs was compared before — on a long take, clusters of hundreds of runs, thousands of pairs).
fn shared_frames(a: &[(i64, i64)], b: &[(i64, i64)]) -> i64 {
    let (mut i, mut j, mut n) = (0, 0, 0);
    while let (Some(x), Some(y)) = (a.get(i), b.get(j)) {
        n += (x.1.min(y.1) - x.0.max(y.0) + 1).max(0);
        if x.1 < y.1 {
            i += 1;
        } else {
            j += 1;
        }
    }
    n
}

/// The scene's measured models: how one person's and two people's pairs differ.
struct Models {
    shape: Option<LinkModel>,
    floor: Vec<f64>,
    /// How much people differ in each bone (`population_spread`).
    spread: Vec<Option<f64>>,
    appearance: Option<LinkModel>,
    walk_bound: Option<f64>,
}

/// First frame, the frame that splits a body's presence in two equal halves, last frame.
fn halves(b: &Body) -> (i64, i64, i64) {
    let total: i64 = b.runs.iter().map(|r| r.1 - r.0 + 1).sum();
    let mut left = total / 2;
    let mut mid = b.runs[0].0;
    for &(x, y) in &b.runs {
        if left <= y - x {
            mid = x + left;
            break;
        }
        left -= y - x + 1;
    }
    (b.runs[0].0, mid, b.runs[b.runs.len() - 1].1)
}

fn measure(bodies: &[Body], fps: f64) -> Models {
    let n = bodies.len();
    let apart: Vec<(usize, usize)> = (0..n)
        .flat_map(|a| ((a + 1)..n).map(move |b| (a, b)))
        .filter(|&(a, b)| {
            let (x, y) = (&bodies[a].runs, &bodies[b].runs);
            let apart_in_time = x.is_empty() || y.is_empty() || x[x.len() - 1].1 < y[0].0 || y[y.len() - 1].1 < x[0].0;
            !apart_in_time && shared_frames(x, y) as f64 >= fps
        })
        .collect();
    // shape: the systematic floor per bone from the halves' disagreement beyond their errors
    let split: Vec<(Shape, Shape)> = bodies
        .iter()
        .map(|b| {
            let (lo, mid, hi) = halves(b);
            (shape(b, lo, mid - 1), shape(b, mid, hi))
        })
        .collect();
    let floor: Vec<f64> = (0..BONES.len())
        .map(|k| {
            let excess: Vec<f64> = split
                .iter()
                .filter_map(|(x, y)| {
                    let (x, y) = (x[k]?, y[k]?);
                    Some((x.value - y.value).powi(2) - x.se.powi(2) - y.se.powi(2))
                })
                .collect();
            if excess.is_empty() {
                0.0
            } else {
                median(excess).max(0.0).sqrt()
            }
        })
        .collect();
    let whole: Vec<&Vec<Option<Estimate>>> = bodies.iter().map(|b| &b.whole_shape).collect();
    let same: Vec<f64> = split.iter().filter_map(|(x, y)| shape_distance(x, y, &floor)).collect();
    let different: Vec<f64> = apart.iter().filter_map(|&(a, b)| shape_distance(whole[a], whole[b], &floor)).collect();
    let max_shape = different.iter().chain(&same).copied().fold(1.0, f64::max).min(50.0);
    let shape = (same.len() >= 3).then(|| LinkModel::fit_over(&same, &different, max_shape)).flatten();
    if std::env::var_os("TROUPE_DEBUG").is_some() {
        let q = |v: &[f64]| {
            let mut v = v.to_vec();
            v.sort_by(f64::total_cmp);
            let at = |f: f64| v.get(((v.len() as f64 - 1.0) * f) as usize).copied().unwrap_or(f64::NAN);
            format!("{:.2} {:.2} {:.2} {:.2} {:.2}", at(0.0), at(0.25), at(0.5), at(0.75), at(1.0))
        };
        eprintln!("reentry: floor {:?}", floor.iter().map(|f| (f * 1000.0).round()).collect::<Vec<_>>());
        eprintln!("reentry: same shape {}  different {}", q(&same), q(&different));
        eprintln!(
            "reentry: spread {:?}",
            population_spread(&whole).iter().map(|f| f.map(|f| (f * 1000.0).round())).collect::<Vec<_>>()
        );
        for (b, w) in bodies.iter().zip(&whole) {
            eprintln!("reentry: body {:?} {} dets: {}", b.labels, b.detections, shape_text(w));
        }
    }
    // appearance: the halves' mean looks against simultaneous clusters'
    let look_of =
        |b: &Body, lo: i64, hi: i64| unit_mean(b.look.iter().filter(|(t, _)| (lo..=hi).contains(t)).map(|x| &x.1));
    let same_look: Vec<f64> = bodies
        .iter()
        .filter_map(|b| {
            let (lo, mid, hi) = halves(b);
            Some(cosine_distance(&look_of(b, lo, mid - 1)?, &look_of(b, mid, hi)?))
        })
        .collect();
    let looks: Vec<&Option<Vec<f32>>> = bodies.iter().map(|b| &b.mean_look).collect();
    let different_look: Vec<f64> =
        apart.iter().filter_map(|&(a, b)| Some(cosine_distance(looks[a].as_ref()?, looks[b].as_ref()?))).collect();
    let appearance = (same_look.len() >= 3).then(|| LinkModel::fit(&same_look, &different_look)).flatten();
    // the fastest anyone moved over 2 s (99th percentile: a few bad ground points do not count)
    let w = (2.0 * fps).round() as i64;
    let mut speeds: Vec<f64> = Vec::new();
    for b in bodies {
        for (&t, p) in b.path.iter().step_by((fps / 2.0).max(1.0) as usize) {
            if let Some(q) = b.path.get(&(t + w)) {
                speeds.push((q - p).norm() / 2.0);
            }
        }
    }
    speeds.sort_by(f64::total_cmp);
    let walk_bound = (speeds.len() >= 20).then(|| speeds[(speeds.len() * 99 / 100).min(speeds.len() - 1)]);
    let spread = population_spread(&whole);
    Models { shape, floor, spread, appearance, walk_bound }
}

impl Models {
    /// The body-shape ratio one person : two of two shapes: the scene's measured model of their
    /// distance, but never more than the shapes' precision allows (`precision_llr`).
    fn join_llr(&self, a: &[Option<Estimate>], b: &[Option<Estimate>]) -> Option<f64> {
        let measured = self.shape.as_ref()?.llr(shape_distance(a, b, &self.floor)?);
        let allowed = precision_llr(a, b, &self.floor, &self.spread).unwrap_or(measured);
        Some(measured.min(allowed).max(-LIMIT))
    }
}

/// The evidence that two bodies never present at once are one person.
struct Evidence {
    llr: f64,
    shape: Option<f64>,
    appearance: Option<f64>,
    plausible: bool,
    gap: (i64, i64),
}

/// Where a path is at its start or end: the median of its first / last second.
fn end_point(path: &BTreeMap<i64, Vector2<f64>>, first: bool, fps: f64) -> Option<(i64, Vector2<f64>)> {
    let take = fps.max(1.0) as usize;
    let pts: Vec<(i64, Vector2<f64>)> = if first {
        path.iter().take(take).map(|(t, p)| (*t, *p)).collect()
    } else {
        path.iter().rev().take(take).map(|(t, p)| (*t, *p)).collect()
    };
    if pts.len() < 3 {
        return None;
    }
    let xs: Vec<f64> = pts.iter().map(|p| p.1.x).collect();
    let ys: Vec<f64> = pts.iter().map(|p| p.1.y).collect();
    Some((pts[0].0, Vector2::new(median(xs), median(ys))))
}

fn evidence(a: &Body, b: &Body, m: &Models, fps: f64) -> Evidence {
    let (first, later) = if a.runs[0].0 <= b.runs[0].0 { (a, b) } else { (b, a) };
    let gap = (first.runs[first.runs.len() - 1].1, later.runs[0].0);
    let shape = m.join_llr(&a.whole_shape, &b.whole_shape);
    let appearance = m
        .appearance
        .as_ref()
        .and_then(|model| Some(model.llr(cosine_distance(a.mean_look.as_ref()?, b.mean_look.as_ref()?))));
    // could the first have walked to where the later began (or, overlapping, been there)?
    let plausible = match (m.walk_bound, end_point(&first.path, false, fps), end_point(&later.path, true, fps)) {
        (Some(v), Some((t0, p0)), Some((t1, p1))) => {
            // a metre for the ends' own uncertainty
            (p1 - p0).norm() <= v * (t1 - t0).abs().max(1) as f64 / fps + 1.0
        }
        _ => true,
    };
    let llr = if plausible { shape.unwrap_or(0.0) + appearance.unwrap_or(0.0) } else { -LIMIT };
    Evidence { llr, shape, appearance, plausible, gap }
}

/// The best set of links (each body followed by at most one, preceded by at most one) by total
/// ratio: a maximum-weight assignment of ends to starts where no link is a zero.
fn links(w: &[Vec<f64>]) -> Vec<(usize, usize)> {
    if w.is_empty() {
        return Vec::new();
    }
    crate::eval::max_weight_assignment(w)
        .into_iter()
        .enumerate()
        .filter_map(|(i, j)| j.filter(|&j| w[i][j] > 0.0).map(|j| (i, j)))
        .collect()
}

fn merged(a: &Body, b: &Body) -> Body {
    let mut frames: Vec<i64> = a.runs.iter().chain(&b.runs).flat_map(|&(x, y)| x..=y).collect();
    let mut lengths = a.lengths.clone();
    for (l, o) in lengths.iter_mut().zip(&b.lengths) {
        l.extend(o.iter().copied());
        l.sort_by_key(|x| x.0);
    }
    let mut look = a.look.clone();
    look.extend(b.look.iter().cloned());
    look.sort_by_key(|x| x.0);
    let mut path = a.path.clone();
    path.extend(b.path.iter().map(|(t, p)| (*t, *p)));
    Body {
        labels: a.labels.iter().chain(&b.labels).copied().collect(),
        detections: a.detections + b.detections,
        runs: runs_of(&mut frames),
        lengths,
        look,
        path,
        whole_shape: Vec::new(),
        mean_look: None,
    }
    .finish()
}

/// Clusters' bodies and the scene's measured models of what one person's pairs look like.
pub struct Judge {
    bodies: Vec<Option<Body>>,
    models: Models,
    fps: f64,
}

impl Judge {
    /// Bodies of the given clusters (`members[i]`, named `names[i]`) and the models measured on them.
    pub fn new(scene: &Scene, members: &[Vec<Member>], names: &[usize], descriptors: Option<&Descriptors>) -> Judge {
        let fps = scene.timeline.reference_fps;
        let paths = trajectories(scene, members);
        let lookup = descriptors.map(|d| d.lookup());
        let reference = |c: usize, f: usize| scene.timeline.reference_frame(c, f as f64).map(|t| t.round() as i64);
        let bodies: Vec<Option<Body>> = members
            .par_iter()
            .zip(paths)
            .enumerate()
            .map(|(i, (ms, path))| {
                let mut frames: Vec<i64> = ms.iter().filter_map(|&(c, f, _)| reference(c, f)).collect();
                if frames.is_empty() {
                    return None; // on no camera sync could place: nothing to compare in time
                }
                let look = match (descriptors, &lookup) {
                    (Some(d), Some(lk)) => ms
                        .iter()
                        .filter_map(|&(c, f, det)| {
                            let row = d.row(*lk.get(&(c, f, det))?);
                            let n = row.iter().map(|v| v * v).sum::<f32>().sqrt();
                            let t = reference(c, f)?;
                            (n.is_finite() && n > 0.0).then(|| (t, row.iter().map(|v| v / n).collect()))
                        })
                        .collect(),
                    _ => Vec::new(),
                };
                let body = Body {
                    labels: vec![names[i]],
                    detections: ms.len(),
                    runs: runs_of(&mut frames),
                    lengths: bone_lengths(scene, ms),
                    look,
                    path,
                    whole_shape: Vec::new(),
                    mean_look: None,
                };
                Some(body.finish())
            })
            .collect();
        let present: Vec<Body> = bodies.iter().flatten().cloned().collect();
        let models = measure(&present, fps);
        Judge { bodies, models, fps }
    }

    /// The body-shape log-likelihood ratio one person : two of clusters `a` and `b` (None: no
    /// model, or too little of either body seen by two cameras).
    pub fn shape_llr(&self, a: usize, b: usize) -> Option<f64> {
        let (x, y) = (self.bodies[a].as_ref()?, self.bodies[b].as_ref()?);
        self.models.join_llr(&x.whole_shape, &y.whole_shape)
    }

    /// The shape of the bodies of clusters `g` taken as one: per bone, the median of all their
    /// samples, with a standard error that also counts how much the clusters' own estimates
    /// differ beyond their errors (a random-effects pool, DerSimonian & Laird 1986: each cluster
    /// is one person seen by another set of cameras from other distances, and a fragment of
    /// someone else shifts its cluster, not a sample — the samples' error alone would shrink
    /// with every cluster added and make a chain of ten clusters of one person look like two).
    fn group_shape(&self, g: &[usize]) -> Shape {
        let bodies: Vec<&Body> = g.iter().filter_map(|&i| self.bodies[i].as_ref()).collect();
        (0..BONES.len())
            .map(|k| {
                let pooled =
                    estimate(&bodies.iter().flat_map(|b| b.lengths[k].iter().map(|x| x.1)).collect::<Vec<f64>>())?;
                let parts: Vec<Estimate> = bodies.iter().filter_map(|b| b.whole_shape[k]).collect();
                Some(Estimate { se: pooled.se.max(random_effects_se(&parts)), ..pooled })
            })
            .collect()
    }

    /// The body-shape ratio one person : two of the clusters `a` taken as one and the clusters `b`
    /// taken as one (None as for `shape_llr`).
    pub fn groups_shape_llr(&self, a: &[usize], b: &[usize]) -> Option<f64> {
        self.models.join_llr(&self.group_shape(a), &self.group_shape(b))
    }

    /// Where each cluster's body turns into someone else's (a reference frame; None: it does not):
    /// the shapes before and after are compared at moments 10 s apart (or a sixtieth of the
    /// presence, if longer), and the most different pair is taken when the chance that both are
    /// one person is under `max_doubt` (the bound a join across a gap must meet), then the moment
    /// refined to half a second within a step of it. (No correction for the many moments tried:
    /// the shape model's ratio is bounded — far tails say "unlikely", not "impossible" — and one
    /// would make no split possible: on a 10-minute take a swap 119 standard errors apart has a
    /// ratio of −3.0, the clusters that are one person +1.2 or more.)
    pub fn swap_times(&self, max_doubt: f64) -> Vec<Option<i64>> {
        let Some(model) = self.models.shape.as_ref() else { return vec![None; self.bodies.len()] };
        let fps = self.fps;
        self.bodies
            .par_iter()
            .map(|b| {
                let b = b.as_ref()?;
                let (lo, hi) = (b.runs[0].0, b.runs[b.runs.len() - 1].1);
                let step = ((10.0 * fps) as i64).max((hi - lo) / 60).max(1);
                let distance = |t: i64| shape_distance(&shape(b, lo, t - 1), &shape(b, t, hi), &self.models.floor);
                let coarse: Vec<(f64, i64)> = (1..)
                    .map(|k| lo + k * step)
                    .take_while(|&t| t <= hi - step)
                    .filter_map(|t| Some((distance(t)?, t)))
                    .collect();
                let &(d, t) = coarse.iter().max_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)))?;
                let one_person = 1.0 / (1.0 + model.llr(d).exp().recip());
                if std::env::var_os("TROUPE_DEBUG").is_some() && one_person <= max_doubt {
                    eprintln!(
                        "reentry: swap in {:?} ({} dets, {lo}..{hi}) at {t}: {d:.1} SE, P(one) {one_person:.3}",
                        b.labels, b.detections
                    );
                }
                if one_person > max_doubt {
                    return None;
                }
                let half = ((fps / 2.0) as usize).max(1);
                (t - step + 1..t + step)
                    .step_by(half)
                    .filter(|&u| u > lo && u <= hi)
                    .filter_map(|u| Some((distance(u)?, u)))
                    .max_by(|x, y| x.0.total_cmp(&y.0).then(y.1.cmp(&x.1)))
                    .map(|(_, u)| u)
            })
            .collect()
    }

    /// The trajectory join's people (`labels[i]`: the person of cluster i) split where body shape
    /// says that the earlier and the later part are two people — a handover to the wrong body at
    /// a crossing, which nothing later undoes and which carries one person's identity on as
    /// someone else's for the rest of the take. Each person's clusters in order of start; of the
    /// splits into an earlier and a later part, the one whose shapes differ most is made when the
    /// chance that both parts are one person is under `max_doubt`, and the parts are looked at
    /// again.
    pub fn split_swaps(&self, labels: &[usize], max_doubt: f64) -> Vec<usize> {
        let mut out = labels.to_vec();
        let Some(model) = self.models.shape.as_ref() else { return out };
        let body = |i: usize| self.bodies[i].as_ref().expect("a body");
        let mut groups: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
        for (i, &l) in labels.iter().enumerate() {
            if self.bodies[i].is_some() {
                groups.entry(l).or_default().push(i);
            }
        }
        let shape_of = |g: &[usize]| self.group_shape(g);
        let mut fresh = labels.iter().max().map_or(0, |m| m + 1);
        let mut work: Vec<Vec<usize>> = groups.into_values().filter(|g| g.len() >= 2).collect();
        while let Some(mut g) = work.pop() {
            if g.len() < 2 {
                continue;
            }
            g.sort_by_key(|&i| (body(i).runs[0].0, i));
            let splits: Vec<(f64, usize)> = (1..g.len())
                .into_par_iter()
                .filter_map(|at| {
                    let d = shape_distance(&shape_of(&g[..at]), &shape_of(&g[at..]), &self.models.floor)?;
                    Some((model.llr(d), at))
                })
                .collect();
            let Some(&(llr, at)) = splits.iter().min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))) else {
                continue;
            };
            let one_person = 1.0 / (1.0 + (-llr).exp());
            if one_person > max_doubt {
                continue;
            }
            if std::env::var_os("TROUPE_DEBUG").is_some() {
                let names = |s: &[usize]| s.iter().map(|&i| body(i).labels[0]).collect::<Vec<_>>();
                eprintln!(
                    "reentry: split {:?} | {:?}: P(one) {one_person:.3}; {} | {}",
                    names(&g[..at]),
                    names(&g[at..]),
                    shape_text(&shape_of(&g[..at])),
                    shape_text(&shape_of(&g[at..]))
                );
            }
            for &i in &g[at..] {
                out[i] = fresh;
            }
            fresh += 1;
            work.push(g[at..].to_vec());
            g.truncate(at);
            work.push(g);
        }
        out
    }
}

/// Joins clusters (`labels`, per tracklet) that are one person seen before and after a gap.
/// `vetoed`: label pairs never joined (geometry's evidence against them, a human's cannot-link).
pub fn join_reentries(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: Option<&Descriptors>,
    labels: &mut [Option<usize>],
    vetoed: &HashSet<(usize, usize)>,
    p: &ReentryParams,
) -> Report {
    let mut ids: Vec<usize> = labels.iter().flatten().copied().collect();
    ids.sort_unstable();
    ids.dedup();
    let pos = |l: usize| ids.binary_search(&l).expect("a label");
    let mut members: Vec<Vec<Member>> = vec![Vec::new(); ids.len()];
    for (k, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            let t = &tracklets[k];
            members[pos(*l)].extend(t.members.iter().map(|&(f, d)| (t.camera, f, d)));
        }
    }
    // each label's longest tracklet, to name the pair in the report
    let mut anchor: HashMap<usize, usize> = HashMap::new();
    for (k, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            let longer = anchor.get(l).is_none_or(|&a| tracklets[a].members.len() < tracklets[k].members.len());
            if longer {
                anchor.insert(*l, k);
            }
        }
    }
    let name = |label: usize| {
        anchor.get(&label).map(|&k| super::edits::TrackletRef {
            camera: scene.cameras[tracklets[k].camera].name.clone(),
            tracklet: tracklets[k].id,
        })
    };
    let Judge { mut bodies, models, fps } = Judge::new(scene, &members, &ids, descriptors);
    let mut report = Report {
        shape_pairs: models.shape.as_ref().map_or((0, 0), |m| (m.same_pairs, m.different_pairs)),
        appearance_pairs: models.appearance.as_ref().map_or((0, 0), |m| (m.same_pairs, m.different_pairs)),
        walk_bound: models.walk_bound,
        decisions: Vec::new(),
    };
    if models.shape.is_none() && models.appearance.is_none() {
        return report;
    }
    let vetoed_pair =
        |a: &Body, b: &Body| a.labels.iter().any(|&x| b.labels.iter().any(|&y| vetoed.contains(&(x.min(y), x.max(y)))));
    // rounds: the best set of links, the clear ones made, bodies merged and re-scored, until
    // no clear link is left
    loop {
        // bodies with something to compare (a shape or a look); the rest cannot be linked
        let live: Vec<usize> = (0..bodies.len())
            .filter(|&i| {
                bodies[i].as_ref().is_some_and(|b| b.whole_shape.iter().flatten().count() >= 3 || b.mean_look.is_some())
            })
            .collect();
        let body = |i: usize| bodies[live[i]].as_ref().expect("live");
        let m = live.len();
        // a link i → j: i's presence ends before j's begins
        let mut w = vec![vec![0.0f64; m]; m];
        let mut scored: HashMap<(usize, usize), Evidence> = HashMap::new();
        let ends: Vec<(i64, i64)> =
            (0..m).map(|i| (body(i).runs[0].0, body(i).runs[body(i).runs.len() - 1].1)).collect();
        // (or overlapping it by less than the second that makes two clusters two people in the
        // models: a handover where one camera's tracker swapped the two people for a moment — the
        // detections the two then both claim are taken out below)
        let after = |i: usize, j: usize| {
            ends[i].1 < ends[j].0
                || (ends[i].0 < ends[j].0
                    && ends[i].1 < ends[j].1
                    && (shared_frames(&body(i).runs, &body(j).runs) as f64) < fps)
        };
        let pairs: Vec<(usize, usize)> =
            (0..m).flat_map(|i| (0..m).map(move |j| (i, j))).filter(|&(i, j)| after(i, j)).collect();
        let evidence_of: Vec<Option<Evidence>> = pairs
            .par_iter()
            .map(|&(i, j)| (!vetoed_pair(body(i), body(j))).then(|| evidence(body(i), body(j), &models, fps)))
            .collect();
        for (&(i, j), e) in pairs.iter().zip(evidence_of) {
            if let Some(e) = e.filter(|e| e.llr > 0.0) {
                w[i][j] = e.llr;
                scored.insert((i, j), e);
            }
        }
        let best = links(&w);
        let total: f64 = best.iter().map(|&(i, j)| w[i][j]).sum();
        let mut clear: Vec<(usize, usize)> = Vec::new();
        let mut unsure: Vec<Decision> = Vec::new();
        for &(i, j) in &best {
            // the runner-up: the best set of links without this one
            let mut without = w.clone();
            without[i][j] = 0.0;
            let second: f64 = links(&without).iter().map(|&(x, y)| without[x][y]).sum();
            let margin = total - second;
            let doubt = 1.0 / (1.0 + margin.exp());
            let e = &scored[&(i, j)];
            let (x, y) = (body(i), body(j));
            let d = Decision {
                a: x.labels[0],
                b: y.labels[0],
                a_detections: x.detections,
                b_detections: y.detections,
                a_tracklet: name(x.labels[0]),
                b_tracklet: name(y.labels[0]),
                gap: e.gap,
                llr: e.llr,
                shape: e.shape,
                appearance: e.appearance,
                plausible: e.plausible,
                runner_up: e.llr - margin,
                doubt,
                joined: doubt <= p.max_doubt,
            };
            if d.joined {
                clear.push((i, j));
                report.decisions.push(d);
            } else {
                unsure.push(d);
            }
        }
        if clear.is_empty() {
            report.decisions.extend(unsure);
            break;
        }
        // chains of clear links become one body each
        let mut next: HashMap<usize, usize> = clear.iter().copied().collect();
        let heads: Vec<usize> =
            (0..m).filter(|i| !clear.iter().any(|&(_, j)| j == *i) && next.contains_key(i)).collect();
        let mut joined: Vec<(Vec<usize>, Body)> = Vec::new();
        for h in heads {
            let mut chain = vec![h];
            while let Some(j) = next.remove(chain.last().expect("a head")) {
                chain.push(j);
            }
            let mut merged_body = body(chain[0]).clone();
            for &k in &chain[1..] {
                merged_body = merged(&merged_body, body(k));
            }
            joined.push((chain.iter().map(|&k| live[k]).collect(), merged_body));
        }
        for (slots, merged_body) in joined {
            bodies[slots[0]] = Some(merged_body);
            for &s in &slots[1..] {
                bodies[s] = None;
            }
        }
    }
    // every label of a joined body becomes its first
    let mut to: HashMap<usize, usize> = HashMap::new();
    for b in bodies.iter().flatten() {
        for &l in &b.labels {
            to.insert(l, b.labels[0]);
        }
    }
    let before = labels.to_vec();
    for l in labels.iter_mut().flatten() {
        if let Some(&t) = to.get(l) {
            *l = t;
        }
    }
    evict_claimed_twice(tracklets, &before, labels);
    report
}

/// After joins over an overlap: where the two sides each had a tracklet in one camera at the same
/// time, one person would be seen twice — the shorter is someone else's (the stretch a tracker's
/// swap gave the wrong person) and becomes a cluster of its own. (`before`: the labels before the
/// joins; tracklets that shared a label then are left as they were.)
fn evict_claimed_twice(tracklets: &[Tracklet], before: &[Option<usize>], labels: &mut [Option<usize>]) {
    let mut by_person: BTreeMap<(usize, usize), Vec<usize>> = BTreeMap::new();
    for (k, l) in labels.iter().enumerate() {
        if let Some(l) = l {
            by_person.entry((*l, tracklets[k].camera)).or_default().push(k);
        }
    }
    let span = |k: usize| super::Span::of(&tracklets[k]);
    let mut out: Vec<usize> = Vec::new();
    for ks in by_person.values_mut() {
        ks.sort_by_key(|&k| (span(k).first, span(k).last));
        for (i, &a) in ks.iter().enumerate() {
            for &b in &ks[i + 1..] {
                // (one camera, sorted by start: the first that starts after a's end, and all later ones, miss it)
                if span(b).first > span(a).last {
                    break;
                }
                if before[a] != before[b] {
                    let shorter = if tracklets[a].members.len() < tracklets[b].members.len() { a } else { b };
                    out.push(shorter);
                }
            }
        }
    }
    out.sort_unstable();
    out.dedup();
    let first_free = labels.iter().flatten().max().map_or(0, |m| m + 1);
    for (fresh, k) in (first_free..).zip(out) {
        labels[k] = Some(fresh);
    }
}

#[cfg(test)]
mod tests;
