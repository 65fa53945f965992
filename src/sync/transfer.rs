//! Epipolar transfer across a camera triple: the independent check of uncalibrated offsets that
//! the pairs' own curves cannot give. A pair's offset and its F are estimated from the same
//! keypoints, so a wrong offset can come with an F that "explains" it; a third camera cannot be
//! fooled that way. The detections that F_xy matches between cameras x and y at the hypothesised
//! offset have each joint transferred into z — the intersection of its epipolar lines F_xz·x and
//! F_yz·y (Hartley & Zisserman §15.3) — which must land on a joint of a detection there at the
//! hypothesised time. A unit (a pair of tracklets, one person seen together for a while) agrees
//! when most of its sampled frames do. Chance agreement is measured on the same triple, not
//! assumed: the same transfer against z's frames shifted by 0.5–1.5 s (people have walked
//! away by then; someone standing still agrees at every shift and so raises the chance rate, as
//! they should). Each of the three directions tests one pair's offset; a combination of three
//! hypotheses is verified when, in every direction (each with units enough to say), the agreeing units
//! are too many for that rate (a binomial tail, corrected for the combinations tried).

use super::evidence::{partner_frame, CameraView};
use nalgebra::{Matrix3, Vector2, Vector3};

/// One hypothesis of a camera pair: o_y − o_x and its F (x_yᵀ F x_x = 0).
#[derive(Debug, Clone)]
pub struct PairHypothesis {
    pub offset: f64,
    pub f: Matrix3<f64>,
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
    /// Enough people tested, at the hypothesis and at the shifts, for the tail to say anything
    /// (three agreeing out of three is p₀³: with fewer, no rate of chance could make it small).
    pub fn testable(&self) -> bool {
        self.tested >= 5 && self.null_tested >= 10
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
    (k..=n).map(|i| (ln_choose(n, i) + i as f64 * p.ln() + (n - i) as f64 * (1.0 - p).ln()).exp()).sum::<f64>().min(1.0)
}

/// Shifts of z's frames (reference frames) at which the chance agreement is measured: half a
/// second to a second and a half, where a walking person is most of a metre or more from where
/// they were (the nearer shifts keep slow walkers from passing an offset half a second off).
const NULL_SHIFTS: [i64; 6] = [-45, -30, -15, 15, 30, 45];

/// Does one frame's transfer land on a detection of z? `None` when it cannot be tested (fewer
/// than four joints with well-conditioned line pairs, or z has no such frame).
fn frame_agrees(
    px: &[Option<Vector2<f64>>],
    py: &[Option<Vector2<f64>>],
    z: &[Vec<Option<Vector2<f64>>>],
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
    extent: &Extent,
) -> Option<bool> {
    let mut transferred: Vec<(usize, Vector2<f64>, f64)> = Vec::new();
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
        transferred.push((j, Vector2::new(p.x / p.z, p.y / p.z), radius));
    }
    if transferred.len() < 4 {
        return None;
    }
    // where z cannot see, its detections say nothing
    let centre = transferred.iter().fold(Vector2::zeros(), |s, t| s + t.1) / transferred.len() as f64;
    if centre.x < extent.0.x || centre.y < extent.0.y || centre.x > extent.1.x || centre.y > extent.1.y {
        return None;
    }
    let best = z
        .iter()
        .map(|det| {
            transferred
                .iter()
                .filter(|(j, p, r)| det.get(*j).copied().flatten().is_some_and(|q| (q - p).norm() <= *r))
                .count()
        })
        .max()
        .unwrap_or(0);
    Some(2 * best >= transferred.len())
}

/// The part of a view's image its people ever occupy (every keypoint's bounding box): JSON-only
/// footage has no image size, and outside it a view has nobody to agree with.
fn extent(v: &CameraView) -> Extent {
    let (mut lo, mut hi) = (Vector2::repeat(f64::INFINITY), Vector2::repeat(f64::NEG_INFINITY));
    for p in v.points.iter().flatten().flatten().flatten() {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

type Extent = (Vector2<f64>, Vector2<f64>);

/// A detection pair of cameras x and y that F_xy matches at the hypothesis' offset: the frame
/// and detection in each, and the pair of tracklets it belongs to (the unit that is counted: one
/// person seen together for a while).
struct Matched {
    unit: (usize, usize),
    fx: usize,
    dx: usize,
    fy: usize,
    dy: usize,
}

/// Every second frame of x, each detection matched to the one of y whose keypoints lie nearest
/// F_xy's epipolar lines of its own (median over ≥ 6 shared joints, under `tau` px, and clearly
/// nearer than any other detection of y: a crowd on one epipolar band matches nobody). Not only
/// the people that proposed the hypothesis: every detection pair F_xy explains is tested, and a
/// wrong F explains the wrong pairs.
fn matched_pairs(x: &CameraView, y: &CameraView, w_xy: i64, f_xy: &Matrix3<f64>, tau: f64) -> Vec<Matched> {
    let mut out = Vec::new();
    for fx in (0..x.points.len()).step_by(2) {
        let Some(fy) = partner_frame(x, y, fx, w_xy) else { continue };
        for (dx, px) in x.points[fx].iter().enumerate() {
            let tx = x.tracklet_of[fx].get(dx).copied().unwrap_or(usize::MAX);
            if tx == usize::MAX {
                continue;
            }
            let lines: Vec<Option<Vector3<f64>>> = px
                .iter()
                .map(|p| {
                    p.map(|p| {
                        let l = f_xy * Vector3::new(p.x, p.y, 1.0);
                        l / l.xy().norm().max(1e-12)
                    })
                })
                .collect();
            let mut ranked: Vec<(f64, usize)> = y.points[fy]
                .iter()
                .enumerate()
                .filter_map(|(dy, py)| {
                    let mut d: Vec<f64> = lines
                        .iter()
                        .zip(py)
                        .filter_map(|(l, q)| {
                            let (l, q) = (l.as_ref()?, q.as_ref()?);
                            Some((l.x * q.x + l.y * q.y + l.z).abs())
                        })
                        .collect();
                    if d.len() < 6 {
                        return None;
                    }
                    d.sort_by(f64::total_cmp);
                    Some((d[d.len() / 2], dy))
                })
                .collect();
            ranked.sort_by(|p, q| p.0.total_cmp(&q.0));
            let Some(&(best, dy)) = ranked.first() else { continue };
            if best > tau || ranked.get(1).is_some_and(|r| r.0 < 1.5 * best) {
                continue;
            }
            let ty = y.tracklet_of[fy].get(dy).copied().unwrap_or(usize::MAX);
            if ty != usize::MAX {
                out.push(Matched { unit: (tx, ty), fx, dx, fy, dy });
            }
        }
    }
    out
}

/// The matched pairs transferred into z at its frames `o_xz` (+ `shift`) behind x's: per unit
/// (tracklet pair) tested in ≥ 2 frames, whether most of them landed on a detection of z.
#[allow(clippy::too_many_arguments)]
fn transfer_matched(
    x: &CameraView,
    y: &CameraView,
    z: &CameraView,
    matched: &[Matched],
    o_xz: f64,
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
    extent: &Extent,
    shift: i64,
) -> (u32, u32) {
    let w_xz = o_xz.round() as i64 + shift;
    let mut units: std::collections::HashMap<(usize, usize), (u32, u32)> = Default::default();
    for m in matched {
        let Some(fz) = partner_frame(x, z, m.fx, w_xz) else { continue };
        let (px, py) = (&x.points[m.fx][m.dx], &y.points[m.fy][m.dy]);
        if let Some(agrees) = frame_agrees(px, py, &z.points[fz], f_xz, f_yz, radius, extent) {
            let u = units.entry(m.unit).or_default();
            u.0 += 1;
            u.1 += agrees as u32;
        }
    }
    units.values().filter(|u| u.0 >= 2).fold((0, 0), |(t, a), u| (t + 1, a + (2 * u.1 >= u.0) as u32))
}

/// One direction of a triple: what F_xy matches between x and y, transferred into z, at the
/// hypothesis and at the shifts.
#[allow(clippy::too_many_arguments)]
fn direction(
    x: &CameraView,
    y: &CameraView,
    z: &CameraView,
    (o_xy, f_xy): (f64, &Matrix3<f64>),
    o_xz: f64,
    f_xz: &Matrix3<f64>,
    f_yz: &Matrix3<f64>,
    radius: f64,
) -> TransferCounts {
    let extent = extent(z);
    let matched = matched_pairs(x, y, o_xy.round() as i64, f_xy, 0.5 * radius);
    let (tested, agreeing) = transfer_matched(x, y, z, &matched, o_xz, f_xz, f_yz, radius, &extent, 0);
    let mut c = TransferCounts { tested, agreeing, ..Default::default() };
    for s in NULL_SHIFTS {
        let (t, a) = transfer_matched(x, y, z, &matched, o_xz, f_xz, f_yz, radius, &extent, s);
        c.null_tested += t;
        c.null_agreeing += a;
    }
    c
}

/// The transfer evidence of one triple of hypotheses for cameras a < b < c — pair (a, b), (a, c)
/// and (b, c), each F mapping the first camera's points to lines in the second — in three
/// directions, each testing one pair's offset as the time of the camera transferred into (the
/// chance rate shifts exactly that): (a, b)'s matches into c tests o_ac, (b, c)'s into a tests
/// o_ab, (c, a)'s into b tests o_bc. `radius` (px): how far a transferred joint may land from the
/// detected one.
pub fn triple_evidence(
    views: [&CameraView; 3],
    ab: &PairHypothesis,
    ac: &PairHypothesis,
    bc: &PairHypothesis,
    radius: f64,
) -> [TransferCounts; 3] {
    let [a, b, c] = views;
    let (f_ab, f_ac, f_bc) = (&ab.f, &ac.f, &bc.f);
    [
        // (a, b) into c: a→c is F_ac, b→c is F_bc
        direction(a, b, c, (ab.offset, f_ab), ac.offset, f_ac, f_bc, radius),
        // (b, c) into a: b→a is F_abᵀ, c→a is F_acᵀ; a's frames run −o_ab behind b's
        direction(b, c, a, (bc.offset, f_bc), -ab.offset, &f_ab.transpose(), &f_ac.transpose(), radius),
        // (c, a) into b: c→b is F_bcᵀ, a→b is F_ab; (c, a)'s F is F_acᵀ
        direction(c, a, b, (-ac.offset, &f_ac.transpose()), -bc.offset, &f_bc.transpose(), f_ab, radius),
    ]
}

/// Three pairs' offsets closing a cycle to within this (frames) are tested together: each is
/// placed to about a frame or better.
const TRIPLE_TOLERANCE: f64 = 2.0;

/// The family-wise chance of verifying any wrong triple of a scene: each triple's binomial tail
/// is multiplied by the number of triples tested (Bonferroni) before it is compared with this.
pub const FALSE_ALARM: f64 = 0.01;

/// Cameras a < b < c and the index of one hypothesis of (a, b), (b, c) and (a, c).
pub type Combination = ([usize; 3], [usize; 3]);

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
/// per camera, how far (px) a transferred joint may land from a detected one. `done`: the evidence
/// of combinations tested before (hypotheses are only ever added, so their indices stay): a later
/// round transfers only the new ones.
pub fn verify_triples(
    views: &[CameraView],
    hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
    radius: &[f64],
    done: &mut std::collections::HashMap<Combination, [TransferCounts; 3]>,
) -> std::collections::HashMap<(usize, usize, usize), Verdict> {
    use rayon::prelude::*;
    let n = views.len();
    let none: Vec<PairHypothesis> = Vec::new();
    let of = |a: usize, b: usize| hypotheses.get(&(a, b)).unwrap_or(&none);
    let mut combos: Vec<Combination> = Vec::new();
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
    let fresh: Vec<(Combination, [TransferCounts; 3])> = combos
        .par_iter()
        .filter(|combo| !done.contains_key(*combo))
        .map(|&(cams, idx)| {
            let [a, b, c] = cams;
            let r = radius[a].max(radius[b]).max(radius[c]);
            let e = triple_evidence(
                [&views[a], &views[b], &views[c]],
                &of(a, b)[idx[0]],
                &of(a, c)[idx[2]],
                &of(b, c)[idx[1]],
                r,
            );
            ((cams, idx), e)
        })
        .collect();
    done.extend(fresh);
    let results: Vec<(Combination, [TransferCounts; 3])> = combos.iter().map(|combo| (*combo, done[combo])).collect();
    let debug = std::env::var_os("TROUPE_DEBUG_SYNC").is_some();
    let mut verdicts: std::collections::HashMap<(usize, usize, usize), Verdict> = Default::default();
    for (([a, b, c], [i, j, k]), e) in results {
        // every pair's offset must stand on its own direction: the combination is as doubtful as
        // its most doubtful direction, and a direction without people enough to say is no evidence
        let worst = e.iter().map(|d| if d.testable() { d.chance() } else { 1.0 }).fold(0.0, f64::max);
        let chance = (worst * tested).min(1.0);
        if debug {
            let said: Vec<String> = e
                .iter()
                .map(|d| format!("{}/{} (chance {}/{})", d.agreeing, d.tested, d.null_agreeing, d.null_tested))
                .collect();
            eprintln!(
                "triple {a}-{b}-{c}: o_ab {:+.2} o_bc {:+.2} o_ac {:+.2}: agree {} → {chance:.2e}",
                of(a, b)[i].offset,
                of(b, c)[j].offset,
                of(a, c)[k].offset,
                said.join(", ")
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
    use crate::geometry::{fundamental_from_poses, project_pose};
    use crate::scene::Camera;
    use crate::sync::evidence::tests::cam;

    /// Person `k` at frame `t` of the shared clock: walking a circle of their own, ten joints.
    fn joints(k: usize, t: f64) -> Vec<Vector3<f64>> {
        let phase = k as f64 * 1.3 + 0.05 * t;
        let at = Vector3::new(1.5 * k as f64 - 3.0, 0.0, 0.0) + 1.2 * Vector3::new(phase.cos(), phase.sin(), 0.0);
        (0..10)
            .map(|j| at + Vector3::new(0.1 * ((j % 3) as f64 - 1.0), 0.05 * (j % 2) as f64, 0.18 * j as f64))
            .collect()
    }

    /// Each camera's keypoints when camera `c` runs `lag[c]` frames behind the shared clock, one
    /// tracklet per person, whole take.
    struct Footage {
        points: crate::geometry::UndistortedTrack,
        tracklet_of: Vec<Vec<usize>>,
        spans: Vec<(usize, usize)>,
    }

    fn footage(c: &Camera, lag: i64, people: usize, frames: usize) -> Footage {
        let points = (0..frames)
            .map(|f| {
                (0..people)
                    .map(|k| joints(k, f as f64 + lag as f64).iter().map(|x| project_pose(c, c.pose(0), *x)).collect())
                    .collect()
            })
            .collect();
        Footage { points, tracklet_of: vec![(0..people).collect(); frames], spans: vec![(0, frames - 1); people] }
    }

    #[test]
    fn the_right_offsets_are_verified_by_transfer_and_a_wrong_one_is_not() {
        let cams =
            [cam(Vector3::new(0.0, -9.0, 3.0)), cam(Vector3::new(8.0, 4.0, 3.0)), cam(Vector3::new(-8.0, 5.0, 2.5))];
        // camera c's frame f shows the shared instant f + lag[c]; its frame f − (o_c − o_a) is camera
        // a's frame f (the pair convention): o_c = lag[c]
        let lag = [0i64, 7, -12];
        let feet: Vec<Footage> = (0..3).map(|c| footage(&cams[c], lag[c], 5, 150)).collect();
        let views: Vec<CameraView> = (0..3)
            .map(|c| CameraView {
                camera: &cams[c],
                points: &feet[c].points,
                tracklet_of: &feet[c].tracklet_of,
                spans: &feet[c].spans,
                rate: 1.0,
            })
            .collect();
        let hypothesis = |a: usize, b: usize, offset: f64| PairHypothesis {
            offset,
            f: fundamental_from_poses(&cams[a].k, cams[a].pose(0), &cams[b].k, cams[b].pose(0)),
            precision: 0.2,
        };
        let o = |c: usize| lag[c] as f64;
        let truth = |a, b| hypothesis(a, b, o(b) - o(a));
        let mut hypotheses = std::collections::BTreeMap::new();
        hypotheses.insert((0, 1), vec![truth(0, 1)]);
        hypotheses.insert((1, 2), vec![truth(1, 2)]);
        hypotheses.insert((0, 2), vec![truth(0, 2)]);
        // every person agrees, in each of the three directions
        let [ab, bc, ac] = [&hypotheses[&(0, 1)][0], &hypotheses[&(1, 2)][0], &hypotheses[&(0, 2)][0]];
        for e in triple_evidence([&views[0], &views[1], &views[2]], ab, ac, bc, 16.0) {
            assert!(e.tested == 5 && e.agreeing == 5, "{e:?}");
            assert!(e.null_agreeing * 5 < e.null_tested, "people 1–1.5 s later are elsewhere: {e:?}");
        }
        let verdicts = verify_triples(&views, &hypotheses, &[16.0; 3], &mut Default::default());
        for key in [(0, 1, 0), (1, 2, 0), (0, 2, 0)] {
            assert!(verdicts.get(&key).is_some_and(|v| v.triples == 1 && v.chance < 1e-6), "{key:?}: {verdicts:?}");
        }
        // a pair 20 frames off whose cycle still closes (the third pair made to agree with it), with
        // its F right: the people it matches were elsewhere 20 frames later, the transfer says so
        let wrong = [hypothesis(0, 1, o(1) - o(0) + 20.0), truth(1, 2), hypothesis(0, 2, o(2) - o(0) + 20.0)];
        let mut hypotheses = std::collections::BTreeMap::new();
        for (key, h) in [(0, 1), (1, 2), (0, 2)].into_iter().zip(wrong) {
            hypotheses.insert(key, vec![h]);
        }
        let verdicts = verify_triples(&views, &hypotheses, &[16.0; 3], &mut Default::default());
        assert!(verdicts.is_empty(), "{verdicts:?}");
    }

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
