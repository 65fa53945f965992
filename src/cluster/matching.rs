//! Who is who at one moment, from every calibrated view at once. Two views agree on a line, not a
//! point: where cameras sit at one height every standing person lines up with a dozen strangers
//! (on a 47-person crowd, 90 % of the tracklet pairs that agreed epipolarly were two people, and a
//! single third view confirmed a stranger's triangulated torso about as often as a true one:
//! with forty people in its image someone stands near any point). What tells them apart is that
//! one detection is one person: the hypothesis that the most views confirm — a true person seen by
//! five cameras is confirmed by three more — takes its detections, and the ghosts that needed one
//! of them are gone (the greedy multi-view matching of multi-person 3D pose estimation, e.g.
//! Bridgeman et al. 2019; Dong et al. 2019 solve the same assignment with cycle consistency).
//! Two tracklets whose detections agreed epipolarly at a moment but went to two different
//! confirmed matches there were two people then: that counts against them like a disagreement.

use super::consistency::{pair_torso, relative_error, ConsistencyParams, Seen};
use crate::geometry::project_pose;
use crate::scene::Scene;
use rayon::prelude::*;
use std::collections::{BinaryHeap, HashMap, HashSet};

/// Moments whose candidates measure the error model.
const MODEL_MOMENTS: usize = 1000;

/// A detection: (camera, frame, index in the frame), packed into 8 bytes — an hour of footage
/// has tens of millions of agreeing pairs.
pub(crate) type Det = (u16, u32, u16);

/// The detection `i` of camera `c`'s frame `f`.
pub(crate) fn det(c: usize, f: usize, i: usize) -> Det {
    (c as u16, f as u32, i as u16)
}

/// One moment's hypothesis: two views' agreeing detections, their triangulated torso, and the
/// best-fitting detection of each other camera that confirms it (relative error, detection).
struct Hypothesis {
    pair: (Det, Det),
    supporters: Vec<(f64, Det)>,
    /// The pair's own reprojection error and the supporters', summed: ties go to the tighter fit.
    error: f64,
}

/// Per tracklet pair (lo, hi): `-penalty` for each moment that gave their agreeing detections
/// to two different matches that three or more views confirm. `agreeing`: the epipolarly
/// consistent detection pairs of calibrated camera pairs; `index[camera][frame][detection]`: the
/// tracklet (usize::MAX none).
pub(crate) fn apart(
    scene: &Scene,
    body: &[(usize, usize)],
    index: &[Vec<Vec<usize>>],
    agreeing: Vec<(Det, Det)>,
    penalty: f64,
) -> HashMap<(usize, usize), f64> {
    // grouped by moment: the reference frame of the first view
    let mut moments: HashMap<i64, Vec<(Det, Det)>> = HashMap::new();
    for (a, b) in agreeing {
        if let Some(t) = scene.timeline.reference_frame(a.0 as usize, a.1 as f64) {
            moments.entry(t.round() as i64).or_default().push((a, b));
        }
    }
    let mut moments: Vec<(i64, Vec<(Det, Det)>)> = moments.into_iter().collect();
    moments.sort_unstable_by_key(|m| m.0);
    let tracklet = |d: Det| index[d.0 as usize][d.1 as usize][d.2 as usize];
    // the error model from up to a thousand moments spread over the take (an hour's hypotheses
    // all at once would not fit in memory; those of the sampled moments are kept for their match)
    let stride = moments.len().div_ceil(MODEL_MOMENTS).max(1);
    let mut cached: Vec<Option<Vec<Hypothesis>>> = moments
        .par_iter()
        .enumerate()
        .map(|(i, (_, pairs))| (i % stride == 0).then(|| hypotheses_of(scene, body, pairs)))
        .collect();
    let model =
        ErrorModel::fit(cached.iter().flatten().flat_map(|h| h.iter().flat_map(|h| h.supporters.iter().map(|s| s.0))));
    let links: Vec<Vec<((usize, usize), f64)>> = moments
        .par_iter()
        .zip(cached.par_iter_mut())
        .map(|((_, pairs), cached)| {
            let hypotheses = cached.take().unwrap_or_else(|| hypotheses_of(scene, body, pairs));
            // the detections of each confirmed match
            let mut of: HashMap<Det, usize> = HashMap::new();
            for (k, members) in greedy(hypotheses, &model).into_iter().enumerate() {
                of.extend(members.into_iter().map(|d| (d, k)));
            }
            pairs
                .iter()
                .filter(|(a, b)| matches!((of.get(a), of.get(b)), (Some(x), Some(y)) if x != y))
                .map(|&(a, b)| {
                    let (ta, tb) = (tracklet(a), tracklet(b));
                    ((ta.min(tb), ta.max(tb)), -penalty)
                })
                .collect::<Vec<_>>()
        })
        .collect();
    let mut out: HashMap<(usize, usize), f64> = HashMap::new();
    for (k, w) in links.into_iter().flatten() {
        *out.entry(k).or_default() += w;
    }
    out
}

/// One moment's hypotheses: its agreeing pairs that some third view could confirm, placed.
fn hypotheses_of(scene: &Scene, body: &[(usize, usize)], pairs: &[(Det, Det)]) -> Vec<Hypothesis> {
    let p = ConsistencyParams::default();
    let seen =
        |d: Det| Seen { tracklet: usize::MAX, camera: d.0 as usize, frame: d.1 as usize, detection: d.2 as usize };
    let mut hypotheses: Vec<Hypothesis> = Vec::new();
    // a third view's detection confirms a pair only if it agrees epipolarly with both (near the
    // triangulated point alone, a stranger passes where the person is hidden); those are the
    // only ones worth placing the point for
    let mut agree: HashMap<Det, Vec<Det>> = HashMap::new();
    for &(a, b) in pairs {
        agree.entry(a).or_default().push(b);
        agree.entry(b).or_default().push(a);
    }
    for &(a, b) in pairs {
        let with_b: HashSet<&Det> = agree[&b].iter().collect();
        let third: Vec<Det> =
            agree[&a].iter().filter(|d| d.0 != a.0 && d.0 != b.0 && with_b.contains(d)).copied().collect();
        if third.is_empty() {
            // nobody else to confirm it: a two-view match, which the matching does not judge
            continue;
        }
        let xs = pair_torso(scene, body, &seen(a), &seen(b), p.min_joints);
        let fit = |d: Det| {
            relative_error(scene, &seen(d), xs.as_ref()?, p.min_joints).filter(|&e| e <= p.tolerance_of_height)
        };
        let (Some(ea), Some(eb)) = (fit(a), fit(b)) else {
            // too little of a body to place, or the pair misses its own point
            continue;
        };
        let error = ea + eb;
        // per camera, its detection that fits the point best — when that one agrees with both
        let xs = xs.as_ref().expect("placed");
        let centre = xs.iter().map(|x| x.2).sum::<nalgebra::Vector3<f64>>() / xs.len() as f64;
        let mut cameras: Vec<(usize, usize)> = third.iter().map(|d| (d.0 as usize, d.1 as usize)).collect();
        cameras.sort_unstable();
        cameras.dedup();
        let supporters: Vec<(f64, Det)> = cameras
            .into_iter()
            .filter_map(|(c, f)| {
                let best = best_fit(scene, (c, f), centre, &fit)?;
                third.contains(&best.1).then_some(best)
            })
            .collect();
        hypotheses.push(Hypothesis { pair: (a, b), supporters, error });
    }
    hypotheses
}

/// How far a third view's detection lies from a triangulated point (a share of its height): the
/// person's own, a 2-D Gaussian's distance (Rayleigh, σ), or a stranger's who happens to be near
/// (a point uniform in the disc of the tolerance: density ∝ e). σ and the share of true ones are
/// measured on the scene's own candidates by EM — nothing here is set by hand but the
/// tolerance that bounds the disc.
struct ErrorModel {
    sigma: f64,
    share: f64,
    tolerance: f64,
}

impl ErrorModel {
    fn fit(errors: impl Iterator<Item = f64>) -> ErrorModel {
        let tolerance = ConsistencyParams::default().tolerance_of_height;
        let errors: Vec<f64> = errors.filter(|e| e.is_finite()).collect();
        // (a start from the real detectors' keypoint error, ≈ 0.03 of the height)
        let mut m = ErrorModel { sigma: 0.03, share: 0.5, tolerance };
        if errors.len() < 20 {
            return m;
        }
        for _ in 0..50 {
            let (mut r_sum, mut r_e2) = (0.0, 0.0);
            for &e in &errors {
                let r = m.posterior(e);
                r_sum += r;
                r_e2 += r * e * e;
            }
            let sigma = (r_e2 / (2.0 * r_sum.max(1e-9))).sqrt().clamp(1e-3, tolerance);
            let share = (r_sum / errors.len() as f64).clamp(1e-3, 1.0 - 1e-3);
            let done = (sigma - m.sigma).abs() < 1e-5 && (share - m.share).abs() < 1e-5;
            m.sigma = sigma;
            m.share = share;
            if done {
                break;
            }
        }
        m
    }

    /// P(the detection is the person | its error e).
    fn posterior(&self, e: f64) -> f64 {
        let s2 = self.sigma * self.sigma;
        let own = self.share * e / s2 * (-e * e / (2.0 * s2)).exp();
        let stranger = (1.0 - self.share) * 2.0 * e / (self.tolerance * self.tolerance);
        own / (own + stranger).max(1e-300)
    }
}

/// One moment's confirmed matches: each the detections of distinct cameras, three or more, that
/// are one person. The hypothesis with the most confirming views (those more likely the person
/// than a stranger) takes its detections first; ties go to the tighter fit.
fn greedy(mut hypotheses: Vec<Hypothesis>, model: &ErrorModel) -> Vec<Vec<Det>> {
    for h in &mut hypotheses {
        h.supporters.retain(|s| model.posterior(s.0) > 0.5);
        h.error += h.supporters.iter().map(|s| s.0).sum::<f64>();
    }
    let mut out = Vec::new();
    // best first: the most confirming views, then the tighter fit (stale entries re-queued)
    #[derive(PartialEq)]
    struct Entry(usize, f64, usize);
    impl Eq for Entry {}
    impl PartialOrd for Entry {
        fn partial_cmp(&self, o: &Self) -> Option<std::cmp::Ordering> {
            Some(self.cmp(o))
        }
    }
    impl Ord for Entry {
        fn cmp(&self, o: &Self) -> std::cmp::Ordering {
            self.0.cmp(&o.0).then(o.1.total_cmp(&self.1)).then(o.2.cmp(&self.2))
        }
    }
    let mut heap: BinaryHeap<Entry> =
        hypotheses.iter().enumerate().map(|(k, h)| Entry(h.supporters.len(), h.error, k)).collect();
    let mut taken: HashSet<Det> = HashSet::new();
    while let Some(Entry(count, _, k)) = heap.pop().filter(|e| e.0 > 0) {
        let h = &hypotheses[k];
        let (a, b) = h.pair;
        if taken.contains(&a) || taken.contains(&b) {
            continue;
        }
        let free: Vec<&(f64, Det)> = h.supporters.iter().filter(|s| !taken.contains(&s.1)).collect();
        if free.len() < count {
            let error = h.error - h.supporters.iter().filter(|s| taken.contains(&s.1)).map(|s| s.0).sum::<f64>();
            heap.push(Entry(free.len(), error, k));
            continue;
        }
        let mut members = vec![a, b];
        members.extend(free.iter().map(|s| s.1));
        taken.extend(members.iter().copied());
        out.push(members);
    }
    out
}

/// The detection of camera c's frame f that fits a placed point best (within the tolerance), of
/// those whose box is near the point's centre.
fn best_fit(
    scene: &Scene,
    (c, f): (usize, usize),
    centre: nalgebra::Vector3<f64>,
    fit: &impl Fn(Det) -> Option<f64>,
) -> Option<(f64, Det)> {
    let cam = &scene.cameras[c];
    let px = project_pose(cam, cam.pose(f), centre)?;
    let mut best: Option<(f64, Det)> = None;
    for (k, d) in scene.poses[c].at(f).iter().enumerate() {
        let Some(bb) = d.bbox() else { continue };
        // (the body's centre lies inside its box; a margin for a partial one)
        let m = 0.25 * bb.height().max(bb.width()) as f64;
        if px.x < bb.left as f64 - m
            || px.x > bb.right as f64 + m
            || px.y < bb.top as f64 - m
            || px.y > bb.bottom as f64 + m
        {
            continue;
        }
        if let Some(e) = fit(det(c, f, k)) {
            if best.is_none_or(|b| e < b.0) {
                best = Some((e, det(c, f, k)));
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_error_model_measures_the_true_views_spread_and_share_from_a_mixture() {
        // 700 true views' errors (Rayleigh, σ 0.04) and 300 strangers' (uniform in the disc of
        // the tolerance), from a fixed generator
        let mut rng = crate::synth::Rng::new(7);
        let tolerance = ConsistencyParams::default().tolerance_of_height;
        let mut errors = Vec::new();
        for _ in 0..700 {
            let (x, y) = (0.04 * rng.normal(), 0.04 * rng.normal());
            errors.push((x * x + y * y).sqrt().min(tolerance));
        }
        for _ in 0..300 {
            errors.push(tolerance * rng.f64().sqrt());
        }
        let m = ErrorModel::fit(errors.into_iter());
        assert!((m.sigma - 0.04).abs() < 0.005, "σ {}", m.sigma);
        assert!((m.share - 0.7).abs() < 0.06, "share {}", m.share);
        // a view at the spread is more likely the person, one near the tolerance's edge a stranger
        // (with 30 % strangers spread over a disc 3.75 σ wide, no error is certain: at most ≈ 0.94)
        assert!(m.posterior(0.04) > 0.85 && m.posterior(0.14) < 0.05, "{} {}", m.posterior(0.04), m.posterior(0.14));
        assert!(m.posterior(0.02) > m.posterior(0.06) && m.posterior(0.06) > m.posterior(0.1));
    }

    /// One detection is one person: three people seen by four cameras each, and a ghost — camera
    /// 0's view of person 0 agreeing epipolarly with camera 1's of person 1, which a stranger's
    /// detection near the point happens to confirm. The true matches take their detections first
    /// and the ghost, needing two of them, is never made: its two detections end in two people.
    #[test]
    fn a_ghost_that_needs_a_taken_detection_is_not_matched() {
        let model = ErrorModel { sigma: 0.03, share: 0.5, tolerance: ConsistencyParams::default().tolerance_of_height };
        let d = |camera: usize, person: usize| det(camera, 10, person);
        let mut hypotheses: Vec<Hypothesis> = (0..3)
            .map(|p| Hypothesis {
                pair: (d(0, p), d(1, p)),
                supporters: vec![(0.02, d(2, p)), (0.025, d(3, p))],
                error: 0.04,
            })
            .collect();
        // the ghost fits tighter than any true one, but fewer views confirm it
        hypotheses.push(Hypothesis { pair: (d(0, 0), d(1, 1)), supporters: vec![(0.01, d(2, 2))], error: 0.01 });
        // a supporter far beyond the spread is a stranger, and does not count
        hypotheses.push(Hypothesis { pair: (d(0, 2), d(1, 0)), supporters: vec![(0.14, d(2, 1)); 3], error: 0.02 });
        let matches = greedy(hypotheses, &model);
        assert_eq!(matches.len(), 3, "{matches:?}");
        for m in &matches {
            assert_eq!(m.len(), 4, "{m:?}");
            let person = m[0].2;
            assert!(m.iter().all(|x| x.2 == person), "one person's detections: {m:?}");
        }
        let of = |x: Det| matches.iter().position(|m| m.contains(&x));
        assert_ne!(of(d(0, 0)), of(d(1, 1)), "the ghost's two detections are two people");
    }
}
