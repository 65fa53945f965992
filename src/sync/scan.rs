//! The offset scan of one camera pair: a coarse score over every offset in the window, a
//! reliability test on its peak, then a fine re-scoring around the peak with a stricter epipolar
//! threshold on every frame to place it to the frame (and below, by a parabola).

use super::evidence::{matches, pair_evidence, pair_residual, CameraView, EvidenceParams, PairLines};
use super::SyncParams;

#[derive(Debug, Clone)]
pub struct PairScan {
    /// o_b − o_a, when the peak is reliable.
    pub offset: Option<f64>,
    /// Peak height above the typical level of the curve.
    pub score: f64,
    /// The best height outside the peak's lobe.
    pub runner_up: f64,
}

fn curve(
    a: &CameraView,
    b: &CameraView,
    ws: impl Iterator<Item = i64>,
    ep: &EvidenceParams,
    p: &SyncParams,
    cache: Option<&PairLines>,
) -> Vec<(i64, f64)> {
    ws.map(|w| {
        let counts = pair_evidence(a, b, w, ep, cache, false);
        (w, matches(&counts, p.min_pair_frames, p.match_frac).iter().map(|m| m.2 as f64).sum())
    })
    .collect()
}

pub fn scan_pair(a: &CameraView, b: &CameraView, window: i64, tau: f64, p: &SyncParams) -> PairScan {
    let coarse = EvidenceParams { tau, min_joints: p.min_joints, joint_frac: p.joint_frac, stride: p.stride };
    let cache = PairLines::new(a, b);
    let raw = curve(a, b, -2 * window..=2 * window, &coarse, p, cache.as_ref());
    // people standing still agree at every offset: measure what rises above the curve's median
    let mut sorted: Vec<f64> = raw.iter().map(|x| x.1).collect();
    sorted.sort_by(f64::total_cmp);
    let baseline = sorted[sorted.len() / 2];
    let s: Vec<f64> = raw.iter().map(|x| (x.1 - baseline).max(0.0)).collect();
    let (best, &s0) = s.iter().enumerate().max_by(|x, y| x.1.total_cmp(y.1)).expect("window is not empty");
    // the peak's lobe: where the curve stays above half the peak, plus a margin
    let (mut lo, mut hi) = (best, best);
    while lo > 0 && s[lo - 1] > 0.5 * s0 {
        lo -= 1;
    }
    while hi + 1 < s.len() && s[hi + 1] > 0.5 * s0 {
        hi += 1;
    }
    let (lo, hi) = (lo.saturating_sub(3), (hi + 3).min(s.len() - 1));
    let runner_up = s.iter().enumerate().filter(|(i, _)| *i < lo || *i > hi).map(|(_, v)| *v).fold(0.0, f64::max);
    if s0 < p.min_score || s0 < p.peak_ratio * runner_up {
        return PairScan { offset: None, score: s0, runner_up };
    }
    // fine: the tracklets matched at the peak, their mean epipolar residual over every frame of a
    // ±6-frame neighbourhood; its minimum (and the parabola through it) is the offset
    let w_best = raw[best].0;
    let pairs: Vec<(usize, usize)> =
        matches(&pair_evidence(a, b, w_best, &coarse, cache.as_ref(), false), p.min_pair_frames, p.match_frac)
            .iter()
            .map(|m| (m.0, m.1))
            .collect();
    let f: Vec<(i64, f64)> = ((w_best - 6)..=(w_best + 6))
        .filter_map(|w| pair_residual(a, b, w, &pairs, 2.0 * tau).map(|r| (w, r)))
        .collect();
    let Some((k, &(wf, rf))) = f.iter().enumerate().min_by(|x, y| x.1 .1.total_cmp(&y.1 .1)) else {
        return PairScan { offset: Some(w_best as f64), score: s0, runner_up };
    };
    let refine = if k > 0 && k + 1 < f.len() && f[k - 1].0 == wf - 1 && f[k + 1].0 == wf + 1 {
        let (l, r) = (f[k - 1].1, f[k + 1].1);
        let den = l - 2.0 * rf + r;
        if den > 0.0 {
            (0.5 * (l - r) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    PairScan { offset: Some(wf as f64 + refine), score: s0, runner_up }
}
