//! The offset scan of one camera pair: a coarse score over every offset in the window, a
//! reliability test on its peak, then a fine search around the peak: the continuous epipolar
//! residual of the tracklets matched there places it to the frame (and below, by a parabola).
//! Uncalibrated pairs estimate F jointly with the offset: for each offset hypothesis, F from the
//! keypoints of candidate tracklet pairs (8-point in RANSAC), scored by how many other pairs it explains.

use super::evidence::{
    matches, one_to_one, pair_evidence, pair_residual, span_in_a, CameraView, EvidenceParams, PairLines,
};
use super::SyncParams;
use crate::geometry::{ransac_fundamental, sampson_distance};
use nalgebra::{Matrix3, Vector2};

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
}

/// Baseline-subtracted peak of a score curve and its runner-up outside the peak's lobe; `Ok` when
/// reliable (index of the peak), `Err` otherwise. Both carry (height, runner-up).
fn peak(raw: &[(i64, f64)], p: &SyncParams) -> (Result<usize, ()>, f64, f64) {
    // people standing still agree at every offset: measure what rises above the curve's median
    let mut sorted: Vec<f64> = raw.iter().map(|x| x.1).collect();
    sorted.sort_by(f64::total_cmp);
    let baseline = sorted[sorted.len() / 2];
    let s: Vec<f64> = raw.iter().map(|x| (x.1 - baseline).max(0.0)).collect();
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

/// The fine search: the offset (±6 frames of `w_best`) minimising the matched pairs' residual.
fn fine(
    a: &CameraView,
    b: &CameraView,
    w_best: i64,
    ep: &EvidenceParams,
    cache: Option<&PairLines>,
    f: Option<&Matrix3<f64>>,
    p: &SyncParams,
) -> f64 {
    let pairs: Vec<(usize, usize)> =
        matches(&pair_evidence(a, b, w_best, ep, cache, false), p.min_pair_frames, p.match_frac)
            .iter()
            .map(|m| (m.0, m.1))
            .collect();
    let r: Vec<(i64, f64)> = ((w_best - 6)..=(w_best + 6))
        .filter_map(|w| pair_residual(a, b, w, &pairs, 2.0 * ep.tau, f).map(|r| (w, r)))
        .collect();
    let Some((k, &(wf, rf))) = r.iter().enumerate().min_by(|x, y| x.1 .1.total_cmp(&y.1 .1)) else {
        return w_best as f64;
    };
    let refine = if k > 0 && k + 1 < r.len() && r[k - 1].0 == wf - 1 && r[k + 1].0 == wf + 1 {
        let (l, rr) = (r[k - 1].1, r[k + 1].1);
        let den = l - 2.0 * rf + rr;
        if den > 0.0 {
            (0.5 * (l - rr) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    wf as f64 + refine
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
    let (found, score, runner_up) = peak(&raw, p);
    let offset = found.ok().map(|best| fine(a, b, raw[best].0, &coarse, cache.as_ref(), None, p));
    PairScan { offset, score, runner_up, fundamental: None }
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
    // the longest tracklets carry the most motion: they propose and judge the hypotheses
    let longest = |v: &CameraView, n: usize| {
        let mut idx: Vec<usize> = (0..v.spans.len()).filter(|&t| v.spans[t].1 >= v.spans[t].0 + 12).collect();
        idx.sort_by_key(|&t| std::cmp::Reverse(v.spans[t].1 - v.spans[t].0));
        idx.truncate(n);
        idx
    };
    let (ca, cb) = (longest(a, 25), longest(b, 25));
    let overlap = |ta: usize, tb: usize, w: i64| {
        let (a0, a1) = a.spans[ta];
        let (b0, b1) = span_in_a(a, b, tb, w);
        ((a1 as i64).min(b1.floor() as i64) - (a0 as i64).max(b0.ceil() as i64) + 1).max(0)
    };
    let hypotheses_at = |w: i64| -> (f64, Option<Matrix3<f64>>) {
        let mut pairs: Vec<(usize, usize, i64)> = ca
            .iter()
            .flat_map(|&ta| cb.iter().map(move |&tb| (ta, tb)))
            .map(|(ta, tb)| (ta, tb, overlap(ta, tb, w)))
            .filter(|x| x.2 >= 10)
            .collect();
        pairs.sort_by_key(|x| std::cmp::Reverse(x.2));
        let mut best = (0.0, None);
        for &(ta, tb, _) in pairs.iter().take(20) {
            let (xa, xb) = correspondences(a, b, ta, tb, w, 1);
            let Some((f, mask)) = ransac_fundamental(&xa, &xb, 0.5 * tau, 40, (ta * 7919 + tb) as u64) else {
                continue;
            };
            if (mask.iter().filter(|m| **m).count() as f64) < 0.6 * xa.len() as f64 {
                continue; // this pair is not one person, or does not move enough
            }
            // the consensus: pairs this F explains (median Sampson under τ), one-to-one, by overlap
            let mut explained: Vec<(usize, usize, i64)> = pairs
                .iter()
                .filter(|&&(qa, qb, _)| {
                    let (ya, yb) = correspondences(a, b, qa, qb, w, 3);
                    if ya.len() < 12 {
                        return false;
                    }
                    let mut d: Vec<f64> = ya.iter().zip(&yb).map(|(x, y)| sampson_distance(&f, *x, *y)).collect();
                    d.sort_by(f64::total_cmp);
                    d[d.len() / 2] < 0.5 * tau
                })
                .copied()
                .collect();
            explained.sort_by_key(|x| std::cmp::Reverse(x.2));
            let score: f64 = one_to_one(explained).iter().map(|x| x.2 as f64).sum();
            if score > best.0 {
                best = (score, Some(f));
            }
        }
        best
    };
    let ws: Vec<i64> = (centre - 2 * window..=centre + 2 * window).step_by(2).collect();
    let found: Vec<(i64, f64, Option<Matrix3<f64>>)> = ws
        .iter()
        .map(|&w| {
            let (s, f) = hypotheses_at(w);
            (w, s, f)
        })
        .collect();
    let raw: Vec<(i64, f64)> = found.iter().map(|x| (x.0, x.1)).collect();
    let (peak_at, score, runner_up) = peak(&raw, p);
    let Ok(best) = peak_at else { return PairScan { offset: None, score, runner_up, fundamental: None } };
    let (w_best, _, f) = &found[best];
    let Some(f) = f else { return PairScan { offset: None, score, runner_up, fundamental: None } };
    // refit F on every pair it explains at the peak, then place the offset like a calibrated pair
    let coarse = EvidenceParams { tau, min_joints: p.min_joints, joint_frac: p.joint_frac, stride: 1, allowed };
    let lines = PairLines::with_fundamental(a, b, f);
    let m = matches(&pair_evidence(a, b, *w_best, &coarse, Some(&lines), false), p.min_pair_frames, p.match_frac);
    let (mut xa, mut xb) = (Vec::new(), Vec::new());
    for (ta, tb, _) in &m {
        let (pa, pb) = correspondences(a, b, *ta, *tb, *w_best, 1);
        xa.extend(pa);
        xb.extend(pb);
    }
    let f = ransac_fundamental(&xa, &xb, 0.5 * tau, 200, 17).map(|r| r.0).unwrap_or(*f);
    let lines = PairLines::with_fundamental(a, b, &f);
    let offset = fine(a, b, *w_best, &coarse, Some(&lines), Some(&f), p);
    PairScan { offset: Some(offset), score, runner_up, fundamental: Some(f) }
}
