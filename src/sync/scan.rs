//! The offset scan of one camera pair: a coarse score over every offset in the window, a
//! reliability test on its peak, then a fine search around the peak: the continuous epipolar
//! residual of the tracklets matched there places it to the frame (and below, by a parabola).
//! Uncalibrated pairs estimate F jointly with the offset: for each offset hypothesis, F from the
//! keypoints of candidate tracklet pairs (8-point in RANSAC), scored by how many other pairs it explains.

use super::evidence::{
    frames_compared, matches, pair_evidence, pair_residuals, span_in_a, CameraView, EvidenceParams, PairLines,
    PairResiduals,
};
use super::transfer::PairHypothesis;
use super::SyncParams;
use crate::geometry::{ransac_fundamental, sampson_distance};
use nalgebra::{Matrix3, Vector2};
use std::collections::HashMap;

#[derive(Debug, Clone)]
pub struct PairScan {
    /// o_b − o_a, when the peak is reliable.
    pub offset: Option<f64>,
    /// Peak height above the typical level of the curve.
    pub score: f64,
    /// The best height outside the peak's lobe.
    pub runner_up: f64,
    /// F estimated from keypoints (uncalibrated pairs).
    pub fundamental: Option<Matrix3<f64>>,
    /// The coarse score at each offset searched.
    pub curve: Vec<(i64, f64)>,
    /// Standard error of the offset in frames, where measured (calibrated pairs: from placing it
    /// again on each quarter of the matched people; uncalibrated ones: on each half).
    pub precision: Option<f64>,
    /// Uncalibrated pairs: the highest lobes of the curve (the reliable peak first when there is
    /// one), each placed with its F and people — for camera triples to choose among
    /// ([`super::transfer`]): in crowds the true offset is often the second or third peak.
    pub alternatives: Vec<PairHypothesis>,
}

/// How many lobes of an uncalibrated pair's curve are kept as hypotheses.
const ALTERNATIVES: usize = 3;

/// Baseline-subtracted peak of a score curve and its runner-up outside the peak's lobe; `Ok` when
/// reliable (index of the peak), `Err` otherwise. Both carry (height, runner-up).
///
/// `opportunity`: per offset, what chance agreement is proportional to (the frames compared there,
/// [`frames_compared`]); `None` for a flat chance level.
fn peak(raw: &[(i64, f64)], opportunity: Option<&[f64]>, p: &SyncParams) -> (Result<usize, ()>, f64, f64) {
    // people standing still agree at every offset, strangers in a crowd by chance: measure what
    // rises above the curve's median rate of agreement per opportunity
    let chance = chance_level(raw, opportunity);
    let s: Vec<f64> = raw.iter().zip(&chance).map(|(x, c)| (x.1 - c).max(0.0)).collect();
    let (best, &s0) = s.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1)).expect("window is not empty");
    let (mut lo, mut hi) = (best, best);
    while lo > 0 && s[lo - 1] > 0.5 * s0 {
        lo -= 1;
    }
    while hi + 1 < s.len() && s[hi + 1] > 0.5 * s0 {
        hi += 1;
    }
    let (lo, hi) = (lo.saturating_sub(3), (hi + 3).min(s.len() - 1));
    let runner = s.iter().enumerate().filter(|(i, _)| *i < lo || *i > hi).map(|(_, v)| *v).fold(0.0, f64::max);
    let ok = s0 >= p.min_score && s0 >= p.peak_ratio * runner;
    (if ok { Ok(best) } else { Err(()) }, s0, runner)
}

/// Per offset, the agreement expected without a true match: the median rate of agreement per
/// opportunity times that offset's opportunity (the curve's median where the chance level is flat).
fn chance_level(raw: &[(i64, f64)], opportunity: Option<&[f64]>) -> Vec<f64> {
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(0.0)
    };
    match opportunity {
        None => vec![median(raw.iter().map(|x| x.1).collect()); raw.len()],
        Some(n) => {
            let rate = median(raw.iter().zip(n).filter(|(_, n)| **n > 0.0).map(|(x, n)| x.1 / n).collect());
            n.iter().map(|n| rate * n).collect()
        }
    }
}

/// The indices of the `count` highest lobes of a curve above its median, highest first (each
/// lobe: the run above half its peak, and three samples beyond, as in [`peak`]).
fn lobes(raw: &[(i64, f64)], count: usize) -> Vec<usize> {
    let mut sorted: Vec<f64> = raw.iter().map(|x| x.1).collect();
    sorted.sort_by(f64::total_cmp);
    let baseline = sorted[sorted.len() / 2];
    let mut s: Vec<f64> = raw.iter().map(|x| (x.1 - baseline).max(0.0)).collect();
    let mut found = Vec::new();
    while found.len() < count {
        let Some((best, &s0)) = s.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1)) else { break };
        if s0 <= 0.0 {
            break;
        }
        let (mut lo, mut hi) = (best, best);
        while lo > 0 && s[lo - 1] > 0.5 * s0 {
            lo -= 1;
        }
        while hi + 1 < s.len() && s[hi + 1] > 0.5 * s0 {
            hi += 1;
        }
        for v in &mut s[lo.saturating_sub(3)..=(hi + 3).min(raw.len() - 1)] {
            *v = 0.0;
        }
        found.push(best);
    }
    found
}

/// The fine search: the offset (±6 frames of `w_best`) minimising the matched pairs' residual,
/// and its standard error (frames). `None` when the residual has no minimum inside the search —
/// its lowest point at an end: the coarse peak was not where the people line up in time (a
/// plateau of a curve, someone standing or walking along an epipolar plane).
///
/// The standard error is measured, not assumed: the offset is placed again from each quarter of
/// the matched people; each quarter has a quarter of the data, so the spread of those four is
/// twice the full estimate's. In a dense crowd most matches are strangers and the residual's dip
/// is shallow: the quarters scatter, and the pair is weighted (and believed) accordingly.
fn fine(
    a: &CameraView,
    b: &CameraView,
    w_best: i64,
    ep: &EvidenceParams,
    cache: Option<&PairLines>,
    p: &SyncParams,
) -> Option<(f64, f64)> {
    const PARTS: usize = 4;
    let pairs: Vec<(usize, usize)> =
        matches(&pair_evidence(a, b, w_best, ep, cache, false), p.min_pair_frames, p.match_frac)
            .iter()
            .map(|m| (m.0, m.1))
            .collect();
    let part_of: HashMap<(usize, usize), usize> = pairs.iter().enumerate().map(|(k, &q)| (q, k % PARTS)).collect();
    let residuals: Vec<(i64, PairResiduals)> =
        ((w_best - 6)..=(w_best + 6)).map(|w| (w, pair_residuals(a, b, w, &pairs, 2.0 * ep.tau, None))).collect();
    let curve = |part: Option<usize>| -> Vec<(i64, f64)> {
        residuals
            .iter()
            .filter_map(|(w, by_pair)| {
                let (sum, n) = by_pair
                    .iter()
                    .filter(|(q, _)| part.is_none_or(|g| part_of[*q] == g))
                    .fold((0.0, 0), |s, (_, x)| (s.0 + x.0, s.1 + x.1));
                (n > 0).then(|| (*w, sum / n as f64))
            })
            .collect()
    };
    let lowest = |r: &[(i64, f64)]| (0..r.len()).min_by(|&x, &y| r[x].1.total_cmp(&r[y].1));
    let whole = curve(None);
    let k = lowest(&whole)?;
    if k == 0 || k + 1 == whole.len() {
        return None;
    }
    let offset = sub_frame(&whole, k);
    let placed: Vec<f64> =
        (0..PARTS).map(|g| curve(Some(g))).filter_map(|r| lowest(&r).map(|k| sub_frame(&r, k))).collect();
    let precision = if placed.len() >= 3 {
        let mean = placed.iter().sum::<f64>() / placed.len() as f64;
        let var = placed.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (placed.len() - 1) as f64;
        (0.5 * var.sqrt()).max(MIN_PRECISION)
    } else {
        MIN_PRECISION
    };
    Some((offset, precision))
}

/// The least standard error a calibrated pair's offset is given (frames): below a tenth of a frame
/// the detections' own timing (rounded to frames) is what limits it.
const MIN_PRECISION: f64 = 0.1;

/// The minimum of a cost sampled at offsets, `k` its lowest sample, to a fraction of a frame: the
/// vertex of the parabola through it and its neighbours (when both are one frame away).
fn sub_frame(costs: &[(i64, f64)], k: usize) -> f64 {
    let w = costs[k].0 as f64;
    if k == 0 || k + 1 == costs.len() || costs[k - 1].0 != costs[k].0 - 1 || costs[k + 1].0 != costs[k].0 + 1 {
        return w;
    }
    let (l, c, r) = (costs[k - 1].1, costs[k].1, costs[k + 1].1);
    let den = l - 2.0 * c + r;
    if den > 0.0 {
        w + (0.5 * (l - r) / den).clamp(-0.5, 0.5)
    } else {
        w
    }
}

fn score_at(
    a: &CameraView,
    b: &CameraView,
    w: i64,
    ep: &EvidenceParams,
    cache: Option<&PairLines>,
    p: &SyncParams,
) -> f64 {
    matches(&pair_evidence(a, b, w, ep, cache, false), p.min_pair_frames, p.match_frac).iter().map(|m| m.2 as f64).sum()
}

/// Calibrated pair.
pub fn scan_pair(
    a: &CameraView,
    b: &CameraView,
    centre: i64,
    window: i64,
    tau: f64,
    p: &SyncParams,
    allowed: Option<&[Vec<bool>]>,
) -> PairScan {
    let coarse = EvidenceParams { tau, min_joints: p.min_joints, joint_frac: p.joint_frac, stride: p.stride, allowed };
    let cache = PairLines::new(a, b);
    let raw: Vec<(i64, f64)> = (centre - 2 * window..=centre + 2 * window)
        .map(|w| (w, score_at(a, b, w, &coarse, cache.as_ref(), p)))
        .collect();
    let opportunity: Vec<f64> = raw.iter().map(|x| frames_compared(a, b, x.0, coarse.stride) as f64).collect();
    let (found, score, runner_up) = peak(&raw, Some(&opportunity), p);
    let placed = found.ok().and_then(|best| fine(a, b, raw[best].0, &coarse, cache.as_ref(), p));
    let (offset, precision) = (placed.map(|x| x.0), placed.map(|x| x.1));
    PairScan { offset, score, runner_up, fundamental: None, curve: raw, precision, alternatives: Vec::new() }
}

/// Keypoint correspondences of two tracklets with camera b `w` frames behind, every `stride` frames.
fn correspondences(
    a: &CameraView,
    b: &CameraView,
    ta: usize,
    tb: usize,
    w: i64,
    stride: usize,
) -> (Vec<Vector2<f64>>, Vec<Vector2<f64>>) {
    let (mut xa, mut xb) = (Vec::new(), Vec::new());
    let (a0, a1) = a.spans[ta];
    for fa in (a0..=a1).step_by(stride.max(1)) {
        let Some(fb) = super::evidence::partner_frame(a, b, fa, w) else { continue };
        let (Some(i), Some(j)) =
            (a.tracklet_of[fa].iter().position(|&t| t == ta), b.tracklet_of[fb].iter().position(|&t| t == tb))
        else {
            continue;
        };
        for (p, q) in a.points[fa][i].iter().zip(&b.points[fb][j]) {
            if let (Some(p), Some(q)) = (p, q) {
                xa.push(*p);
                xb.push(*q);
            }
        }
    }
    (xa, xb)
}

/// A tracklet pair that may be one person at the offset under test, with its keypoints there.
struct Candidate {
    a: usize,
    b: usize,
    overlap: i64,
    xa: Vec<Vector2<f64>>,
    xb: Vec<Vector2<f64>>,
}

/// How much of the candidates `f` explains: the pairs whose median Sampson distance is under
/// `threshold`, one-to-one (best explained first), each counting its overlap only when it is
/// *distinct* — no other pair on its row or column explained nearly as well (under 1.5 × its
/// median). A near-degenerate F puts many people on one epipolar band: explained, but not
/// distinctly, so it cannot win on the number of people it "explains". Returns the score and the
/// indices of the counted pairs.
fn consensus(f: &Matrix3<f64>, judged: &[Candidate], threshold: f64) -> (f64, Vec<usize>) {
    let medians: Vec<f64> = judged
        .iter()
        .map(|c| {
            let mut d: Vec<f64> = c.xa.iter().zip(&c.xb).map(|(x, y)| sampson_distance(f, *x, *y)).collect();
            d.sort_by(f64::total_cmp);
            d[d.len() / 2]
        })
        .collect();
    let mut order: Vec<usize> = (0..judged.len()).filter(|&k| medians[k] < threshold).collect();
    order.sort_by(|&x, &y| medians[x].total_cmp(&medians[y]));
    // per row and per column, the two best-explained pairs: a pair's nearest rival is the best
    // other one on its row or its column
    let (mut rows, mut cols): (BestTwo, BestTwo) = Default::default();
    for &k in &order {
        for (side, key) in [(&mut rows, judged[k].a), (&mut cols, judged[k].b)] {
            let e = side.entry(key).or_insert([None, None]);
            if e[0].is_none() {
                e[0] = Some(k);
            } else if e[1].is_none() {
                e[1] = Some(k);
            }
        }
    }
    let rival = |side: &BestTwo, key: usize, k: usize| {
        side[&key].iter().flatten().find(|&&o| o != k).map_or(f64::INFINITY, |&o| medians[o])
    };
    let distinct = |k: usize| rival(&rows, judged[k].a, k).min(rival(&cols, judged[k].b, k)) >= 1.5 * medians[k];
    let (mut used_a, mut used_b) = (std::collections::HashSet::new(), std::collections::HashSet::new());
    let mut score = 0.0;
    let mut counted = Vec::new();
    for &k in &order {
        if used_a.contains(&judged[k].a) || used_b.contains(&judged[k].b) {
            continue;
        }
        used_a.insert(judged[k].a);
        used_b.insert(judged[k].b);
        if distinct(k) {
            score += judged[k].overlap as f64;
            counted.push(k);
        }
    }
    (score, counted)
}

/// Per row (or column) of candidate pairs, the indices of its two best-explained ones.
type BestTwo = std::collections::HashMap<usize, [Option<usize>; 2]>;

/// An F hypothesis at one offset: its score, F, and the tracklet pairs it distinctly explains.
type Hypothesis = (f64, Option<(Matrix3<f64>, Vec<(usize, usize)>)>);

/// The keypoint evidence of one uncalibrated pair: the tracklets that propose and judge F.
struct KeypointPair<'a, 'v> {
    a: &'a CameraView<'v>,
    b: &'a CameraView<'v>,
    /// The longest tracklets of each camera: they carry the most motion.
    ca: Vec<usize>,
    cb: Vec<usize>,
    /// How far (px) each of them moves in its image: tracklet index → travel.
    travel_a: std::collections::HashMap<usize, f64>,
    travel_b: std::collections::HashMap<usize, f64>,
    tau: f64,
    allowed: Option<&'a [Vec<bool>]>,
}

/// The diagonal of the box that each tracklet's centroid sweeps (px). Someone standing still
/// gives the same keypoints frame after frame: an F fitted to them alone is degenerate.
fn travel(v: &CameraView, tracklets: &[usize]) -> std::collections::HashMap<usize, f64> {
    tracklets
        .iter()
        .map(|&t| {
            let (f0, f1) = v.spans[t];
            let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
            for f in f0..=f1.min(v.points.len().saturating_sub(1)) {
                let Some(i) = v.tracklet_of[f].iter().position(|&k| k == t) else { continue };
                let pts: Vec<&Vector2<f64>> = v.points[f][i].iter().flatten().collect();
                if pts.is_empty() {
                    continue;
                }
                let c = pts.iter().fold(Vector2::zeros(), |s, p| s + **p) / pts.len() as f64;
                lo = lo.inf(&c);
                hi = hi.sup(&c);
            }
            (t, if lo.x.is_finite() { (hi - lo).norm() } else { 0.0 })
        })
        .collect()
}

impl<'a, 'v> KeypointPair<'a, 'v> {
    fn new(a: &'a CameraView<'v>, b: &'a CameraView<'v>, tau: f64, allowed: Option<&'a [Vec<bool>]>) -> Self {
        let longest = |v: &CameraView, n: usize| {
            let mut idx: Vec<usize> = (0..v.spans.len()).filter(|&t| v.spans[t].1 >= v.spans[t].0 + 12).collect();
            idx.sort_by_key(|&t| std::cmp::Reverse(v.spans[t].1 - v.spans[t].0));
            idx.truncate(n);
            idx
        };
        let (ca, cb) = (longest(a, 25), longest(b, 25));
        let (travel_a, travel_b) = (travel(a, &ca), travel(b, &cb));
        KeypointPair { a, b, ca, cb, travel_a, travel_b, tau, allowed }
    }

    fn overlap(&self, ta: usize, tb: usize, w: i64) -> i64 {
        let (a0, a1) = self.a.spans[ta];
        let (b0, b1) = span_in_a(self.a, self.b, tb, w);
        ((a1 as i64).min(b1.floor() as i64) - (a0 as i64).max(b0.ceil() as i64) + 1).max(0)
    }

    /// The tracklet pairs that overlap at offset `w` for at least 10 frames, longest overlap first,
    /// with their keypoints there (every third frame).
    fn candidates(&self, w: i64) -> Vec<Candidate> {
        let mut pairs: Vec<(usize, usize, i64)> = self
            .ca
            .iter()
            .flat_map(|&ta| self.cb.iter().map(move |&tb| (ta, tb)))
            .filter(|&(ta, tb)| self.allowed.is_none_or(|g| g[ta][tb]))
            .map(|(ta, tb)| (ta, tb, self.overlap(ta, tb, w)))
            .filter(|x| x.2 >= 10)
            .collect();
        pairs.sort_by_key(|x| std::cmp::Reverse(x.2));
        pairs
            .iter()
            .map(|&(qa, qb, o)| {
                let (xa, xb) = correspondences(self.a, self.b, qa, qb, w, 3);
                Candidate { a: qa, b: qb, overlap: o, xa, xb }
            })
            .filter(|c| c.xa.len() >= 12)
            .collect()
    }

    /// The best F at offset `w`: each of the 20 longest-overlapping tracklet pairs proposes one
    /// (8-point in RANSAC), refined on what it explains, scored by [`consensus`].
    fn hypothesis_at(&self, w: i64) -> Hypothesis {
        let (a, b, tau) = (self.a, self.b, self.tau);
        // every candidate pair's keypoints at this offset, gathered once for all the hypotheses
        let judged = self.candidates(w);
        // the proposals: the pairs that overlap longest *and* move — a bystander standing still
        // overlaps everyone and proposes only degenerate F
        let mut proposers: Vec<(usize, usize, f64)> = judged
            .iter()
            .map(|c| (c.a, c.b, c.overlap as f64 * self.travel_a[&c.a].min(self.travel_b[&c.b])))
            .collect();
        proposers.sort_by(|x, y| y.2.total_cmp(&x.2));
        let mut best = (0.0, None);
        for (ta, tb) in proposers.iter().take(20).map(|c| (c.0, c.1)) {
            let (xa, xb) = correspondences(a, b, ta, tb, w, 1);
            let Some((f, mask)) = ransac_fundamental(&xa, &xb, 0.5 * tau, 40, (ta * 7919 + tb) as u64) else {
                continue;
            };
            if (mask.iter().filter(|m| **m).count() as f64) < 0.6 * xa.len() as f64 {
                continue; // this pair is not one person, or does not move enough
            }
            let (mut score, mut explained) = consensus(&f, &judged, 0.5 * tau);
            let mut f = f;
            // local optimisation: one person's keypoints leave F poorly conditioned (near-degenerate,
            // explaining anything along a band of the image); refit on every pair it explains —
            // several people spread over the area — and keep the refit if it explains more. A
            // hypothesis at a wrong offset fits mismatched people and falls apart here.
            for round in 0..2 {
                if explained.len() < 2 {
                    break;
                }
                let (ya, yb): (Vec<_>, Vec<_>) = explained
                    .iter()
                    .flat_map(|&k| judged[k].xa.iter().copied().zip(judged[k].xb.iter().copied()))
                    .unzip();
                let Some((g, _)) = ransac_fundamental(&ya, &yb, 0.5 * tau, 60, 31 + round) else { break };
                let (s2, e2) = consensus(&g, &judged, 0.5 * tau);
                if s2 <= score {
                    break;
                }
                (score, explained, f) = (s2, e2, g);
            }
            if score > best.0 {
                best = (score, Some((f, explained.iter().map(|&k| (judged[k].a, judged[k].b)).collect())));
            }
        }
        best
    }

    /// Robust cost of one F refitted to `people`'s keypoints at offset `w` (and that F), starting
    /// from `f`. Deterministic — robust reweighting, no sampling — so that costs at different
    /// offsets compare.
    fn fit_at(&self, w: i64, f: &Matrix3<f64>, people: &[(usize, usize)]) -> Option<(f64, Matrix3<f64>)> {
        let sigma = 0.25 * self.tau;
        let (mut xa, mut xb) = (Vec::new(), Vec::new());
        for &(ta, tb) in people {
            let (pa, pb) = correspondences(self.a, self.b, ta, tb, w, 1);
            xa.extend(pa);
            xb.extend(pb);
        }
        if xa.len() < 16 {
            return None;
        }
        let cost = |g: &Matrix3<f64>| {
            xa.iter().zip(&xb).map(|(x, y)| (sampson_distance(g, *x, *y) / sigma).powi(2).ln_1p()).sum::<f64>()
                / xa.len() as f64
        };
        // (iterated to convergence: a fit stopped early stays nearer its start, the F of the coarse
        // peak, and would bias the offset towards it)
        let (mut g, mut c) = (*f, cost(f));
        for _ in 0..30 {
            let wts: Vec<f64> =
                xa.iter().zip(&xb).map(|(x, y)| 1.0 / (1.0 + (sampson_distance(&g, *x, *y) / sigma).powi(2))).collect();
            let Some(h) = crate::geometry::eight_point(&xa, &xb, Some(&wts)) else { break };
            let ch = cost(&h);
            if ch >= c - 1e-6 * c {
                break;
            }
            (g, c) = (h, ch);
        }
        Some((c, g))
    }

    /// The offset to a fraction of a frame near a coarse one, with its F. The tracklet pairs F
    /// distinctly explains there are people the two cameras share; F is refitted to them at each
    /// nearby offset: only at the true one are their keypoints simultaneous, so only there does one
    /// F fit them all tightly (F fitted at the coarse peak absorbs a few frames of motion and would
    /// hold the offset there). While the cost still falls at an end of the range, the search walks
    /// on downhill, up to `reach` frames from the coarse offset.
    fn place(&self, w0: i64, f: &Matrix3<f64>, people: &[(usize, usize)], reach: i64) -> Option<(f64, Matrix3<f64>)> {
        let start = reach.min(6);
        let mut fits: Vec<(i64, f64, Matrix3<f64>)> =
            ((w0 - start)..=(w0 + start)).filter_map(|w| self.fit_at(w, f, people).map(|(r, g)| (w, r, g))).collect();
        loop {
            let k = (0..fits.len()).min_by(|&x, &y| fits[x].1.total_cmp(&fits[y].1))?;
            let w = if k == 0 {
                fits[0].0 - 1
            } else if k + 1 == fits.len() {
                fits[k].0 + 1
            } else {
                break;
            };
            if (w - w0).abs() > reach {
                break;
            }
            let Some((r, g)) = self.fit_at(w, f, people) else { break };
            if k == 0 {
                fits.insert(0, (w, r, g));
            } else {
                fits.push((w, r, g));
            }
        }
        let k = (0..fits.len()).min_by(|&x, &y| fits[x].1.total_cmp(&fits[y].1))?;
        let costs: Vec<(i64, f64)> = fits.iter().map(|x| (x.0, x.1)).collect();
        Some((sub_frame(&costs, k), fits[k].2))
    }

    /// One more round of [`KeypointPair::place`]: the people `f` distinctly explains at the placed
    /// offset, and the offset placed from them (kept when they are enough to place it).
    fn replace(
        &self,
        offset: f64,
        f: Matrix3<f64>,
        people: Vec<(usize, usize)>,
    ) -> (f64, Matrix3<f64>, Vec<(usize, usize)>) {
        let w = offset.round() as i64;
        let judged = self.candidates(w);
        let (_, explained) = consensus(&f, &judged, 0.5 * self.tau);
        let chosen: Vec<(usize, usize)> = explained.iter().map(|&k| (judged[k].a, judged[k].b)).collect();
        if chosen.len() < 2 {
            return (offset, f, people);
        }
        match self.place(w, &f, &chosen, 6) {
            Some((o, g)) => (o, g, chosen),
            None => (offset, f, people),
        }
    }

    /// A coarse hypothesis (offset `w`, its F and people) placed to a fraction of a frame (walking
    /// up to `reach` frames downhill), its people chosen again there and placed once more, with
    /// the offset's standard error.
    fn settle(&self, w: i64, f: &Matrix3<f64>, people: &[(usize, usize)], reach: i64) -> Option<PairHypothesis> {
        let (offset, f) = self.place(w, f, people, reach)?;
        // the people explained at the coarse offset were chosen a few frames off: choose them
        // again at the placed offset, under the placed F, and place once more from those
        let (offset, f, people) = self.replace(offset, f, people.to_vec());
        let precision = self.precision(offset, &f, &people);
        Some(PairHypothesis { offset, f, precision })
    }

    /// Standard error of an offset placed from `people`: placed again from each half of them (every
    /// other pair), the two agree to within about twice it. A floor of 0.15 frame: two estimates
    /// can agree by luck.
    fn precision(&self, offset: f64, f: &Matrix3<f64>, people: &[(usize, usize)]) -> f64 {
        let half = |k: usize| -> Vec<(usize, usize)> { people.iter().skip(k).step_by(2).copied().collect() };
        let w0 = offset.round() as i64;
        match (self.place(w0, f, &half(0), 6), self.place(w0, f, &half(1), 6)) {
            (Some((o1, _)), Some((o2, _))) => (0.5 * (o1 - o2).abs()).max(0.15),
            // too few people to split: as unsure as the search range allows
            _ => 3.0,
        }
    }
}

/// Uncalibrated pair: F and offset together.
pub fn scan_pair_uncalibrated(
    a: &CameraView,
    b: &CameraView,
    centre: i64,
    window: i64,
    tau: f64,
    p: &SyncParams,
    allowed: Option<&[Vec<bool>]>,
) -> PairScan {
    let pair = KeypointPair::new(a, b, tau, allowed);
    let found: Vec<(i64, Hypothesis)> =
        (centre - 2 * window..=centre + 2 * window).step_by(2).map(|w| (w, pair.hypothesis_at(w))).collect();
    let curve: Vec<(i64, f64)> = found.iter().map(|x| (x.0, x.1 .0)).collect();
    let (peak_at, score, runner_up) = peak(&curve, None, p);
    let settled = |k: usize, reach: i64| {
        let (w, (_, hypothesis)) = &found[k];
        let (f, people) = hypothesis.as_ref()?;
        pair.settle(*w, f, people, reach)
    };
    let mut alternatives: Vec<PairHypothesis> = Vec::new();
    let mut offset = None;
    if let Ok(best) = peak_at {
        if let Some(h) = settled(best, 24) {
            offset = Some(h.offset);
            alternatives.push(h);
        }
    }
    for k in lobes(&curve, ALTERNATIVES) {
        if alternatives.len() >= ALTERNATIVES || peak_at == Ok(k) {
            continue;
        }
        if let Some(h) = settled(k, 6) {
            alternatives.push(h);
        }
    }
    let (fundamental, precision) = match offset {
        Some(_) => (Some(alternatives[0].f), Some(alternatives[0].precision)),
        None => (None, None),
    };
    PairScan { offset, score, runner_up, fundamental, curve, precision, alternatives }
}

/// A second look at an uncalibrated pair at an offset that other cameras predict for it (to within
/// `slack` frames): the best F hypothesis there, placed to a fraction of a frame. No search over
/// the window, so a peak too weak to stand out of the pair's own curve is found; nothing here
/// says it is right — a camera triple's transfer must verify it before it is used.
pub fn hypothesis_near(
    a: &CameraView,
    b: &CameraView,
    predicted: f64,
    slack: i64,
    tau: f64,
    allowed: Option<&[Vec<bool>]>,
) -> Option<PairHypothesis> {
    let pair = KeypointPair::new(a, b, tau, allowed);
    let w0 = predicted.round() as i64;
    let (w, (_, hypothesis)) =
        ((w0 - slack)..=(w0 + slack)).map(|w| (w, pair.hypothesis_at(w))).max_by(|x, y| x.1 .0.total_cmp(&y.1 .0))?;
    let (f, people) = hypothesis?;
    let h = pair.settle(w, &f, &people, slack + 2)?;
    ((h.offset - predicted).abs() <= slack as f64 + 0.5).then_some(h)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dense crowd's scan: every detection agrees with some stranger, so the score is a chance
    /// rate times the frames compared — which fall off linearly as the recordings slide apart,
    /// peaking at offset 0 of the frame indices whatever the truth — plus the true people's
    /// agreement, a narrow bump at the true offset (+37 here) that is small beside the chance level.
    #[test]
    fn a_crowds_chance_agreement_does_not_make_a_peak_at_offset_zero() {
        let frames = 200.0;
        let offsets: Vec<i64> = (-120..=120).collect();
        let opportunity: Vec<f64> = offsets.iter().map(|&w| (frames - (w as f64).abs()).max(0.0) / 2.0).collect();
        // a little texture so that the median is not degenerate (deterministic)
        let texture = |w: i64| 3.0 * ((w as f64 * 1.7).sin() + (w as f64 * 0.61).cos());
        let curve: Vec<(i64, f64)> = offsets
            .iter()
            .zip(&opportunity)
            .map(|(&w, n)| {
                (w, 8.0 * n + texture(w) + if (w - 37).abs() <= 2 { 60.0 - 15.0 * (w - 37).abs() as f64 } else { 0.0 })
            })
            .collect();
        let p = SyncParams::default();
        let (found, _, _) = peak(&curve, Some(&opportunity), &p);
        assert_eq!(found.map(|k| curve[k].0), Ok(37));
        // a flat chance level sees the slide's apex as a clear peak: confidently 37 frames off
        let (flat, _, _) = peak(&curve, None, &p);
        assert!(flat.is_ok_and(|k| curve[k].0.abs() <= 3), "{flat:?}");
        // no true people: nothing stands out of the chance level
        let chance_only: Vec<(i64, f64)> =
            offsets.iter().zip(&opportunity).map(|(&w, n)| (w, 8.0 * n + texture(w))).collect();
        assert!(peak(&chance_only, Some(&opportunity), &p).0.is_err());
    }
}
