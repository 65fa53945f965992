//! Epipolar transfer across a camera triple: the independent check of uncalibrated offsets that
//! the pairs' own curves cannot give. A pair's offset and its F are estimated from the same
//! keypoints, so a wrong offset can come with an F that "explains" it; a third camera cannot be
//! fooled that way. For the people that pair (x, y) matched, each joint seen in x and y is
//! transferred into z — the intersection of its epipolar lines F_xz·x and F_yz·y (Hartley &
//! Zisserman §15.3) — and must land on a joint of a detection there. A person agrees when most of
//! their sampled frames do. Chance agreement is measured on the same triple, not assumed: the same
//! transfer against z's frames shifted by whole seconds (people have walked away by then; someone
//! standing still agrees at every shift and so raises the chance rate, as they should). The triple
//! is verified when the agreeing people are too many for that rate (a binomial tail).

use super::evidence::{partner_frame, CameraView};
use nalgebra::{Matrix3, Vector2, Vector3};

/// One hypothesis of a camera pair: o_y − o_x, its F (x_yᵀ F x_x = 0) and the tracklet pairs it
/// matched (tracklet indices of x and y).
#[derive(Debug, Clone)]
pub struct PairHypothesis {
    pub offset: f64,
    pub f: Matrix3<f64>,
    pub people: Vec<(usize, usize)>,
    /// Standard error of the offset (frames).
    pub precision: f64,
}

/// People tested and agreeing, at the hypothesis and at the shifted (chance) frames.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TransferCounts {
    pub tested: u32,
    pub agreeing: u32,
    pub null_tested: u32,
    pub null_agreeing: u32,
}

impl TransferCounts {
    fn add(&mut self, o: TransferCounts) {
        self.tested += o.tested;
        self.agreeing += o.agreeing;
        self.null_tested += o.null_tested;
        self.null_agreeing += o.null_agreeing;
    }

    /// The chance that people agreeing at the chance rate would agree this often: the binomial
    /// tail P(X ≥ agreeing | tested, p₀), p₀ the shifted frames' rate (with half a person of prior
    /// each way so that a rate of zero is never certain).
    pub fn chance(&self) -> f64 {
        if self.tested == 0 {
            return 1.0;
        }
        let p0 = (self.null_agreeing as f64 + 0.5) / (self.null_tested as f64 + 1.0);
        binomial_tail(self.tested, self.agreeing, p0.clamp(1e-6, 1.0 - 1e-6))
    }
}

/// P(X ≥ k) for X ~ Binomial(n, p), summed in log space.
fn binomial_tail(n: u32, k: u32, p: f64) -> f64 {
    if k == 0 {
        return 1.0;
    }
    let ln_choose = |n: u32, i: u32| -> f64 {
        let lg = |m: u32| (1..=m).map(|v| (v as f64).ln()).sum::<f64>();
        lg(n) - lg(i) - lg(n - i)
    };
    (k..=n)
        .map(|i| (ln_choose(n, i) + i as f64 * p.ln() + (n - i) as f64 * (1.0 - p).ln()).exp())
        .sum::<f64>()
        .min(1.0)
}

/// Shifts of z's frames (reference frames) at which the chance agreement is measured: a second and
/// more, where a walking person is a metre or more away from where they were.
const NULL_SHIFTS: [i64; 4] = [-45, -30, 30, 45];

/// The detection of tracklet `t` at frame `f` of a view.
fn detection_of(v: &CameraView, f: usize, t: usize) -> Option<usize> {
    v.tracklet_of.get(f)?.iter().position(|&k| k == t)
}

/// Does one frame's transfer land on a detection of z? `None` when it cannot be tested (fewer
/// than four joints with well-conditioned line pairs, or z has no such frame).
fn frame_agrees(
    px: &[Option<Vector2<f64>>],
    py: &[Option<Vector2<f64>>],
    z: &[Vec<Option<Vector2<f64>>>],
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
) -> Option<bool> {
    let mut transferred: Vec<(usize, Vector2<f64>)> = Vec::new();
    for (j, (a, b)) in px.iter().zip(py).enumerate() {
        let (Some(a), Some(b)) = (a, b) else { continue };
        let l1 = f_xz * Vector3::new(a.x, a.y, 1.0);
        let l2 = f_yz * Vector3::new(b.x, b.y, 1.0);
        let (n1, n2) = (l1.xy(), l2.xy());
        // nearly parallel lines meet anywhere along them: no test (the trifocal plane)
        let sin = (n1.x * n2.y - n1.y * n2.x).abs() / (n1.norm() * n2.norm()).max(1e-12);
        if sin < 0.2 {
            continue;
        }
        let p = l1.cross(&l2);
        if p.z.abs() < 1e-12 {
            continue;
        }
        transferred.push((j, Vector2::new(p.x / p.z, p.y / p.z)));
    }
    if transferred.len() < 4 {
        return None;
    }
    let best = z
        .iter()
        .map(|det| {
            transferred
                .iter()
                .filter(|(j, p)| det.get(*j).copied().flatten().is_some_and(|q| (q - p).norm() <= radius))
                .count()
        })
        .max()
        .unwrap_or(0);
    Some(2 * best >= transferred.len())
}

/// The people of pair (x, y) transferred into z, at the hypothesis (`shift` 0) or shifted.
#[allow(clippy::too_many_arguments)]
fn transfer_people(
    x: &CameraView,
    y: &CameraView,
    z: &CameraView,
    h_xy: &PairHypothesis,
    o_xz: f64,
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
    shift: i64,
) -> (u32, u32) {
    let (w_xy, w_xz) = (h_xy.offset.round() as i64, o_xz.round() as i64 + shift);
    let (mut tested, mut agreeing) = (0, 0);
    for &(tx, ty) in &h_xy.people {
        let (f0, f1) = x.spans[tx];
        let (mut frames, mut good) = (0u32, 0u32);
        for fx in (f0..=f1).step_by(3) {
            let (Some(fy), Some(fz)) = (partner_frame(x, y, fx, w_xy), partner_frame(x, z, fx, w_xz)) else {
                continue;
            };
            let (Some(dx), Some(dy)) = (detection_of(x, fx, tx), detection_of(y, fy, ty)) else { continue };
            match frame_agrees(&x.points[fx][dx], &y.points[fy][dy], &z.points[fz], f_xz, f_yz, radius) {
                Some(true) => {
                    frames += 1;
                    good += 1;
                }
                Some(false) => frames += 1,
                None => {}
            }
        }
        if frames >= 3 {
            tested += 1;
            agreeing += (2 * good >= frames) as u32;
        }
    }
    (tested, agreeing)
}

/// One direction of a triple: the people of (x, y) into z, at the hypothesis and at the shifts.
#[allow(clippy::too_many_arguments)]
fn direction(
    x: &CameraView,
    y: &CameraView,
    z: &CameraView,
    h_xy: &PairHypothesis,
    o_xz: f64,
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
) -> TransferCounts {
    let (tested, agreeing) = transfer_people(x, y, z, h_xy, o_xz, f_xz, f_yz, radius, 0);
    let mut c = TransferCounts { tested, agreeing, ..Default::default() };
    for s in NULL_SHIFTS {
        let (t, a) = transfer_people(x, y, z, h_xy, o_xz, f_xz, f_yz, radius, s);
        c.null_tested += t;
        c.null_agreeing += a;
    }
    c
}

/// The transfer evidence of one triple of hypotheses for cameras a < b < c — pair (a, b), (a, c)
/// and (b, c), each F mapping the first camera's points to lines in the second — in all three
/// directions: (a, b)'s people into c, (a, c)'s into b, (b, c)'s into a. `radius` (px): how far a
/// transferred joint may land from the detected one.
pub fn triple_evidence(
    views: [&CameraView; 3],
    ab: &PairHypothesis,
    ac: &PairHypothesis,
    bc: &PairHypothesis,
    radius: f64,
) -> TransferCounts {
    let [a, b, c] = views;
    let (f_ab, f_ac, f_bc) = (&ab.f, &ac.f, &bc.f);
    let mut total = TransferCounts::default();
    // (a, b) into c: a→c is F_ac, b→c is F_bc
    total.add(direction(a, b, c, ab, ac.offset, f_ac, f_bc, radius));
    // (a, c) into b: a→b is F_ab, c→b is F_bcᵀ
    total.add(direction(a, c, b, ac, ab.offset, f_ab, &f_bc.transpose(), radius));
    // (b, c) into a: b→a is F_abᵀ, c→a is F_acᵀ; b's frames run o_ab behind a's
    total.add(direction(b, c, a, bc, -ab.offset, &f_ab.transpose(), &f_ac.transpose(), radius));
    total
}

/// Three pairs' offsets closing a cycle to within this (frames) are tested together: each is
/// placed to about a frame or better.
const TRIPLE_TOLERANCE: f64 = 2.0;

/// The family-wise chance of verifying any wrong triple of a scene: each triple's binomial tail
/// is multiplied by the number of triples tested (Bonferroni) before it is compared with this.
pub const FALSE_ALARM: f64 = 0.01;

/// What the triples said of one hypothesis of one pair.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Verdict {
    /// Camera triples that verified it.
    pub triples: u32,
    /// The smallest family-wise chance among them (tail × triples tested).
    pub chance: f64,
}

/// Every camera triple a < b < c whose three pairs have hypotheses: each combination of one
/// hypothesis per pair that closes its cycle (o_ab + o_bc ≈ o_ac) is tested by transfer; the
/// hypotheses of the combinations that pass get a [`Verdict`], keyed by (a, b, index). `radius`:
/// per camera, how far (px) a transferred joint may land from a detected one.
pub fn verify_triples(
    views: &[CameraView],
    hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
    radius: &[f64],
) -> std::collections::HashMap<(usize, usize, usize), Verdict> {
    use rayon::prelude::*;
    let n = views.len();
    let none: Vec<PairHypothesis> = Vec::new();
    let of = |a: usize, b: usize| hypotheses.get(&(a, b)).unwrap_or(&none);
    let mut combos: Vec<([usize; 3], [usize; 3])> = Vec::new();
    for a in 0..n {
        for b in (a + 1)..n {
            for c in (b + 1)..n {
                for (i, ab) in of(a, b).iter().enumerate() {
                    for (j, bc) in of(b, c).iter().enumerate() {
                        for (k, ac) in of(a, c).iter().enumerate() {
                            if (ab.offset + bc.offset - ac.offset).abs() <= TRIPLE_TOLERANCE {
                                combos.push(([a, b, c], [i, j, k]));
                            }
                        }
                    }
                }
            }
        }
    }
    let tested = combos.len().max(1) as f64;
    let results: Vec<(([usize; 3], [usize; 3]), TransferCounts)> = combos
        .par_iter()
        .map(|&(cams, idx)| {
            let [a, b, c] = cams;
            let r = radius[a].max(radius[b]).max(radius[c]);
            let e = triple_evidence([&views[a], &views[b], &views[c]], &of(a, b)[idx[0]], &of(a, c)[idx[2]], &of(b, c)[idx[1]], r);
            ((cams, idx), e)
        })
        .collect();
    let debug = std::env::var_os("TROUPE_DEBUG_SYNC").is_some();
    let mut verdicts: std::collections::HashMap<(usize, usize, usize), Verdict> = Default::default();
    for (([a, b, c], [i, j, k]), e) in results {
        let chance = (e.chance() * tested).min(1.0);
        if debug {
            eprintln!(
                "triple {a}-{b}-{c}: o_ab {:+.2} o_bc {:+.2} o_ac {:+.2}: {}/{} people agree, chance rate {}/{} → {chance:.2e}",
                of(a, b)[i].offset, of(b, c)[j].offset, of(a, c)[k].offset, e.agreeing, e.tested, e.null_agreeing, e.null_tested
            );
        }
        if chance >= FALSE_ALARM {
            continue;
        }
        for key in [(a, b, i), (b, c, j), (a, c, k)] {
            let v = verdicts.entry(key).or_insert(Verdict { triples: 0, chance: 1.0 });
            v.triples += 1;
            v.chance = v.chance.min(chance);
        }
    }
    verdicts
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_binomial_tail_is_a_probability_that_falls_with_more_agreement() {
        assert_eq!(binomial_tail(10, 0, 0.3), 1.0);
        let exact = 0.3f64.powi(10);
        assert!((binomial_tail(10, 10, 0.3) - exact).abs() < 1e-15);
        let mut last = 1.0;
        for k in 1..=10 {
            let t = binomial_tail(10, k, 0.3);
            assert!(t <= last && t > 0.0);
            last = t;
        }
        // P(X ≥ 1) = 1 − (1 − p)ⁿ
        assert!((binomial_tail(5, 1, 0.2) - (1.0 - 0.8f64.powi(5))).abs() < 1e-12);
    }
}
