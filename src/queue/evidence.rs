//! Who a tracklet is, as evidence rather than a verdict: for every tracklet, a score for each
//! person it could be and for "nobody", from two cues that every calibrated scene has and that work
//! down to a single detection:
//! - **where it stands**: its ground position against each person's ground trajectory *from the
//!   other cameras* (a person's own stretch in this camera would vouch for itself);
//! - **where its camera last and next saw someone**: the image step from the detection of each
//!   person just before the tracklet starts (and just after it ends) in the same camera, in box
//!   heights per √frame (a random walk's scale).
//!
//! Each observation scores −½·(d/σ)² (clipped at 5σ), σ measured on the scene itself from the
//! tracklets' distances to their own person (median of a 2D Gaussian's distance = 1.1774 σ); a
//! person not observed there, and "nobody", score −½·3² — a 3σ miss is as good as no one. The
//! scores are summed over one fixed set of observations per tracklet, so candidates compare like
//! for like. Their differences are log-likelihood ratios up to the frames' correlation, which the
//! calibration (`calibration.rs`) measures.

use crate::cluster::trajectories;
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use nalgebra::Vector2;
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap, HashSet};

/// How many observations a tracklet's ground position counts for at most.
const GROUND_WEIGHT: f64 = 5.0;
/// What an observation no candidate explains scores (a 3σ miss).
const NOBODY: f64 = -4.5;
/// The worst an observation scores (a 5σ miss).
const FLOOR: f64 = -12.5;

/// The candidates for one tracklet: (person, score), best first, and "nobody"'s score.
#[derive(Debug, Clone, Default)]
pub struct Candidates {
    pub people: Vec<(i64, f64)>,
    pub nobody: f64,
    pub observations: f64,
}

impl Candidates {
    pub fn score_of(&self, person: i64) -> f64 {
        self.people.iter().find(|(p, _)| *p == person).map_or(self.nobody, |(_, s)| *s)
    }

    /// The best score of anyone but `person` (nobody included).
    pub fn best_other(&self, person: i64) -> (Option<i64>, f64) {
        self.people
            .iter()
            .filter(|(p, _)| *p != person)
            .map(|&(p, s)| (Some(p), s))
            .chain(std::iter::once((None, self.nobody)))
            .max_by(|a, b| a.1.total_cmp(&b.1))
            .expect("nobody is always there")
    }
}

/// The scale of each cue, measured on the scene.
#[derive(Debug, Clone, Copy, serde::Serialize, serde::Deserialize)]
pub struct Scales {
    /// Ground distance (m) of a tracklet to its own person, per frame.
    pub ground: f64,
    /// Image step (box heights per √frame) to its own person's neighbouring detection.
    pub step: f64,
}

/// Scores every tracklet in `which` against every person. `person[k]`: tracklet k's person now
/// (−1: nobody); `apart(k, p)`: a human said tracklet k is not person p.
pub fn candidates(
    scene: &Scene,
    tracklets: &[Tracklet],
    person: &[i64],
    apart: &(dyn Fn(usize, i64) -> bool + Sync),
    which: &[usize],
) -> (Vec<Candidates>, Scales) {
    let n_cams = scene.cameras.len();
    let mut people: Vec<i64> = person.iter().copied().filter(|&p| p >= 0).collect();
    people.sort_unstable();
    people.dedup();
    // per person: their detections outside each camera (their trajectory as the others see it)
    let mut clusters: Vec<Vec<(usize, usize, usize)>> = Vec::new();
    let mut slot: HashMap<(i64, usize), usize> = HashMap::new();
    for &p in &people {
        let mine: Vec<&Tracklet> = tracklets.iter().zip(person).filter(|(_, q)| **q == p).map(|(t, _)| t).collect();
        for c in 0..n_cams {
            slot.insert((p, c), clusters.len());
            clusters.push(
                mine.iter()
                    .filter(|t| t.camera != c)
                    .flat_map(|t| t.members.iter().map(move |&(f, d)| (t.camera, f, d)))
                    .collect(),
            );
        }
    }
    let first_tracklet = clusters.len();
    clusters.extend(
        which.iter().map(|&k| tracklets[k].members.iter().map(|&(f, d)| (tracklets[k].camera, f, d)).collect()),
    );
    let traj = trajectories(scene, &clusters);
    // who each detection is
    let mut who: Vec<Vec<Vec<i64>>> =
        scene.poses.iter().map(|t| t.frames.iter().map(|d| vec![-1; d.len()]).collect()).collect();
    for (t, &p) in tracklets.iter().zip(person) {
        for &(f, d) in &t.members {
            who[t.camera][f][d] = p;
        }
    }
    let window = |c: usize| (scene.timeline.fps[c] * 0.5).round().max(1.0) as usize;
    let neighbours = |k: usize| -> [Vec<(i64, f64)>; 2] {
        let t = &tracklets[k];
        let c = t.camera;
        let (&(f0, d0), &(f1, d1)) = (t.members.first().expect("a tracklet"), t.members.last().expect("a tracklet"));
        let frames = &scene.poses[c].frames;
        let g = window(c);
        let step = |from: (usize, usize), to_frame: usize, to: usize| -> Option<f64> {
            let a = frames[from.0].get(from.1)?.bbox()?;
            let b = frames[to_frame].get(to)?.bbox()?;
            let h = a.height().max(b.height()).max(1.0) as f64;
            let (ca, cb) = (
                Vector2::new((a.left + a.right) as f64, (a.top + a.bottom) as f64) * 0.5,
                Vector2::new((b.left + b.right) as f64, (b.top + b.bottom) as f64) * 0.5,
            );
            let gap = (from.0 as f64 - to_frame as f64).abs().max(1.0);
            Some((ca - cb).norm() / h / gap.sqrt())
        };
        let mut out: [Vec<(i64, f64)>; 2] = [Vec::new(), Vec::new()];
        let scan = |out: &mut Vec<(i64, f64)>, range: Box<dyn Iterator<Item = usize>>, from: (usize, usize)| {
            let mut seen: HashSet<i64> = HashSet::new();
            for f in range {
                for (d, &p) in who[c][f].iter().enumerate() {
                    if p >= 0 && seen.insert(p) {
                        if let Some(s) = step(from, f, d) {
                            out.push((p, s));
                        }
                    }
                }
            }
        };
        scan(&mut out[0], Box::new((f0.saturating_sub(g)..f0).rev()), (f0, d0));
        scan(&mut out[1], Box::new(f1 + 1..(f1 + 1 + g).min(frames.len())), (f1, d1));
        out
    };
    // people seen by tracklet k's camera during its frames (one camera cannot see a person twice)
    let busy = |k: usize| -> HashSet<i64> {
        let t = &tracklets[k];
        let mine: HashSet<(usize, usize)> = t.members.iter().copied().collect();
        let (f0, f1) = (t.members.first().expect("a tracklet").0, t.members.last().expect("a tracklet").0);
        let mut out = HashSet::new();
        for f in f0..=f1 {
            for (d, &p) in who[t.camera][f].iter().enumerate() {
                if p >= 0 && !mine.contains(&(f, d)) {
                    out.insert(p);
                }
            }
        }
        out
    };
    // the scales: each tracklet's distances to its own person
    let own: Vec<(Vec<f64>, Vec<f64>)> = which
        .par_iter()
        .enumerate()
        .filter(|(_, &k)| person[k] >= 0)
        .map(|(i, &k)| {
            let p = person[k];
            let theirs = &traj[slot[&(p, tracklets[k].camera)]];
            let ground: Vec<f64> = ground_distance(&traj[first_tracklet + i], theirs)
                .filter(|&(_, f)| f >= 0.5)
                .map(|(d, _)| d)
                .into_iter()
                .collect();
            let steps: Vec<f64> =
                neighbours(k).iter().flat_map(|side| side.iter().filter(|(q, _)| *q == p).map(|(_, s)| *s)).collect();
            (ground, steps)
        })
        .collect();
    let scale = |mut v: Vec<f64>, floor: f64, default: f64| -> f64 {
        if v.len() < 20 {
            return default;
        }
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2] / 1.1774).max(floor)
    };
    let scales = Scales {
        ground: scale(own.iter().flat_map(|o| o.0.iter().copied()).collect(), 0.02, 0.15),
        step: scale(own.iter().flat_map(|o| o.1.iter().copied()).collect(), 0.005, 0.05),
    };
    let term = |d: f64, sigma: f64| (-0.5 * (d / sigma).powi(2)).max(FLOOR);
    let out: Vec<Candidates> = which
        .par_iter()
        .enumerate()
        .map(|(i, &k)| {
            let c = tracklets[k].camera;
            let mine: &BTreeMap<i64, Vector2<f64>> = &traj[first_tracklet + i];
            let sides = neighbours(k);
            let excluded = busy(k);
            // every person with something to say about this tracklet
            let mut cands: HashSet<i64> = sides.iter().flatten().map(|(p, _)| *p).collect();
            for &p in &people {
                let theirs = &traj[slot[&(p, c)]];
                if mine.keys().any(|t| theirs.contains_key(t)) {
                    cands.insert(p);
                }
            }
            // (a tracklet's own person may have a second detection there: a duplicate, or a
            // tracker's overlapping fragment — that asks a question, it does not rule them out)
            cands.retain(|&p| (p == person[k] || !excluded.contains(&p)) && !apart(k, p));
            if person[k] >= 0 && !apart(k, person[k]) {
                cands.insert(person[k]);
            }
            // the ground counts as up to GROUND_WEIGHT observations: a tracklet's frames share its
            // camera's error, so its median distance is what it says
            let weight = (mine.len() as f64).min(GROUND_WEIGHT);
            let observations = weight + 2.0;
            let mut scored: Vec<(i64, f64)> = cands
                .into_iter()
                .map(|p| {
                    let theirs = &traj[slot[&(p, c)]];
                    let ground = match ground_distance(mine, theirs) {
                        Some((d, share)) => weight * (share * term(d, scales.ground) + (1.0 - share) * NOBODY),
                        None => weight * NOBODY,
                    };
                    let steps: f64 = sides
                        .iter()
                        .map(|side| side.iter().find(|(q, _)| *q == p).map_or(NOBODY, |(_, s)| term(*s, scales.step)))
                        .sum();
                    (p, ground + steps)
                })
                .collect();
            scored.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            Candidates { people: scored, nobody: NOBODY * observations, observations }
        })
        .collect();
    (out, scales)
}

/// The median distance between a tracklet's ground points and a person's over their shared frames,
/// and the share of the tracklet's frames that are shared.
fn ground_distance(mine: &BTreeMap<i64, Vector2<f64>>, theirs: &BTreeMap<i64, Vector2<f64>>) -> Option<(f64, f64)> {
    let mut d: Vec<f64> = mine.iter().filter_map(|(t, x)| theirs.get(t).map(|y| (x - y).norm())).collect();
    if d.is_empty() {
        return None;
    }
    d.sort_by(f64::total_cmp);
    Some((d[d.len() / 2], d.len() as f64 / mine.len() as f64))
}

/// Two people seen at the same time: how far apart they stand, and how often one camera sees both
/// at once (which one person cannot do).
#[derive(Debug, Clone)]
pub struct PairEvidence {
    pub a: i64,
    pub b: i64,
    /// Reference frames where both have a ground position.
    pub shared: usize,
    /// Their median ground distance over those frames (m).
    pub distance: f64,
    /// (camera, frame) where one camera sees both.
    pub exclusive: usize,
    /// The evidence for "two people" over "one": the ground term like a tracklet's (up to
    /// GROUND_WEIGHT observations) against a 3σ miss.
    pub apart_score: f64,
}

/// Every pair of people present at the same time somewhere.
pub fn person_pairs(scene: &Scene, tracklets: &[Tracklet], person: &[i64], scales: &Scales) -> Vec<PairEvidence> {
    let mut people: Vec<i64> = person.iter().copied().filter(|&p| p >= 0).collect();
    people.sort_unstable();
    people.dedup();
    let members: Vec<Vec<(usize, usize, usize)>> = people
        .iter()
        .map(|&p| {
            tracklets
                .iter()
                .zip(person)
                .filter(|(_, q)| **q == p)
                .flat_map(|(t, _)| t.members.iter().map(move |&(f, d)| (t.camera, f, d)))
                .collect()
        })
        .collect();
    let traj = trajectories(scene, &members);
    // per (camera, frame): the people seen there
    let mut seen: HashMap<(usize, usize), Vec<usize>> = HashMap::new();
    for (i, ms) in members.iter().enumerate() {
        for &(c, f, _) in ms {
            let v = seen.entry((c, f)).or_default();
            if !v.contains(&i) {
                v.push(i);
            }
        }
    }
    let mut exclusive: HashMap<(usize, usize), usize> = HashMap::new();
    for v in seen.values() {
        for (x, &i) in v.iter().enumerate() {
            for &j in &v[x + 1..] {
                *exclusive.entry((i.min(j), i.max(j))).or_default() += 1;
            }
        }
    }
    let n = people.len();
    (0..n)
        .flat_map(|i| ((i + 1)..n).map(move |j| (i, j)))
        .collect::<Vec<_>>()
        .par_iter()
        .filter_map(|&(i, j)| {
            let (small, large) = if traj[i].len() <= traj[j].len() { (i, j) } else { (j, i) };
            let (distance, share) = ground_distance(&traj[small], &traj[large])?;
            let shared = (share * traj[small].len() as f64).round() as usize;
            let weight = (shared as f64).min(GROUND_WEIGHT);
            let term = (-0.5 * (distance / scales.ground).powi(2)).max(FLOOR);
            Some(PairEvidence {
                a: people[i],
                b: people[j],
                shared,
                distance,
                exclusive: exclusive.get(&(i, j)).copied().unwrap_or(0),
                apart_score: weight * (NOBODY - term),
            })
        })
        .collect()
}
