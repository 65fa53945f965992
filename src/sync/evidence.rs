//! Epipolar evidence between the tracklets of two cameras at one time offset: which detection pairs
//! are consistent (their keypoints near each other's epipolar lines), summed per tracklet pair.

use crate::geometry::{fundamental_from_poses, UndistortedTrack};
use crate::scene::Camera;
use nalgebra::{Matrix3, Vector3};
use std::collections::HashMap;

/// What is compared, per camera: undistorted keypoints and the tracklet of each detection.
pub struct CameraView<'a> {
    pub camera: &'a Camera,
    pub points: &'a UndistortedTrack,
    /// `[frame][detection]` → tracklet index, `usize::MAX` for none.
    pub tracklet_of: &'a [Vec<usize>],
    /// First and last frame of each tracklet index.
    pub spans: &'a [(usize, usize)],
    /// This camera's frame rate over the reference's (offsets count reference frames).
    pub rate: f64,
}

/// The frame of camera b shown with frame `fa` of camera a when b runs `w` reference frames after a;
/// `None` when no frame of b falls within a quarter frame of that instant (other rates) or b has none.
#[inline]
pub fn partner_frame(a: &CameraView, b: &CameraView, fa: usize, w: i64) -> Option<usize> {
    if a.rate == b.rate && a.rate == 1.0 {
        let fb = fa as i64 - w;
        return (fb >= 0 && (fb as usize) < b.points.len()).then_some(fb as usize);
    }
    let exact = (fa as f64 / a.rate - w as f64) * b.rate;
    let fb = exact.round();
    ((exact - fb).abs() < 0.25 && fb >= 0.0 && (fb as usize) < b.points.len()).then_some(fb as usize)
}

/// The span of tracklet `tb` of camera b in camera a's frames.
pub(super) fn span_in_a(a: &CameraView, b: &CameraView, tb: usize, w: i64) -> (f64, f64) {
    let (b0, b1) = b.spans[tb];
    ((b0 as f64 / b.rate + w as f64) * a.rate, (b1 as f64 / b.rate + w as f64) * a.rate)
}

#[derive(Debug, Clone, Copy)]
pub struct EvidenceParams<'a> {
    /// Epipolar distance (px) under which a joint agrees.
    pub tau: f64,
    /// Joints two detections must share to be compared.
    pub min_joints: usize,
    /// Share of shared joints that must agree for the detection pair to be consistent.
    pub joint_frac: f64,
    /// Compare every `stride`-th frame of the first camera.
    pub stride: usize,
    /// `[ta][tb]`: the tracklet pairs appearance allows (all when `None`).
    pub allowed: Option<&'a [Vec<bool>]>,
}

/// Per tracklet pair (ta, tb): (frames compared, frames consistent).
pub type PairCounts = HashMap<(usize, usize), (u32, u32)>;

type Lines = Vec<Option<(Vector3<f64>, f64)>>;

/// Per-joint lines: the epipolar line of each keypoint (homogeneous) and its inverse norm.
fn lines(f: &Matrix3<f64>, pts: &[Option<nalgebra::Vector2<f64>>]) -> Lines {
    pts.iter()
        .map(|p| {
            p.map(|p| {
                let l = f * Vector3::new(p.x, p.y, 1.0);
                (l, 1.0 / (l.x * l.x + l.y * l.y).sqrt().max(1e-12))
            })
        })
        .collect()
}

/// The epipolar lines of every keypoint of two static cameras, computed once for a whole scan.
pub struct PairLines {
    a_in_b: Vec<Vec<Lines>>,
    b_in_a: Vec<Vec<Lines>>,
    /// Which joints each detection has (`present` of its lines), per frame: the scan asks at
    /// every offset, and building them there was a quarter of the sync stage.
    a_joints: Vec<Vec<u64>>,
    b_joints: Vec<Vec<u64>>,
}

impl PairLines {
    /// `None` for moving cameras, whose F changes with the frame pair.
    pub fn new(a: &CameraView, b: &CameraView) -> Option<PairLines> {
        if a.camera.is_moving() || b.camera.is_moving() {
            return None;
        }
        let f = fundamental_from_poses(&a.camera.k, a.camera.pose(0), &b.camera.k, b.camera.pose(0));
        Some(PairLines::with_fundamental(a, b, &f))
    }

    /// Lines under a given F (estimated from keypoints for uncalibrated cameras).
    pub fn with_fundamental(a: &CameraView, b: &CameraView, f: &Matrix3<f64>) -> PairLines {
        let ft = f.transpose();
        let a_in_b: Vec<Vec<Lines>> = a.points.iter().map(|dets| dets.iter().map(|p| lines(f, p)).collect()).collect();
        let b_in_a: Vec<Vec<Lines>> =
            b.points.iter().map(|dets| dets.iter().map(|p| lines(&ft, p)).collect()).collect();
        let joints = |l: &[Vec<Lines>]| l.iter().map(|dets| dets.iter().map(|x| present(x)).collect()).collect();
        PairLines { a_joints: joints(&a_in_b), b_joints: joints(&b_in_a), a_in_b, b_in_a }
    }
}

/// Is the detection pair consistent? Each shared joint's epipolar distance is taken in the image
/// where it is the smaller, min(|x_bᵀ F x_a| / ‖F x_a‖, |x_bᵀ F x_a| / ‖Fᵀ x_b‖): that is the view
/// where the person looks smaller. The symmetric mean carried the far view's pixel noise, magnified
/// by the size ratio, into the near one — a person close to one camera and far from another never
/// agreed with themself (a bystander 2 m from one camera and 15 m from the other: ~20 px vs ~5).
fn consistent(
    la: &Lines,
    lb: &Lines,
    pb: &[Option<nalgebra::Vector2<f64>>],
    shared_joints: u64,
    p: &EvidenceParams,
) -> Option<bool> {
    let (mut shared, mut good) = (0usize, 0usize);
    let n = la.len().min(lb.len());
    let limit = (1.0 - p.joint_frac) * n as f64 + 0.5;
    let mut agree = |j: usize| {
        let ((l, ia), (_, ib), x) =
            (la[j].expect("in the mask"), lb[j].expect("in the mask"), pb[j].expect("in the mask"));
        let e = (l.x * x.x + l.y * x.y + l.z).abs();
        shared += 1;
        if e * ia.min(ib) < p.tau {
            good += 1;
        }
        // early out: too many disagreeing joints already
        (shared - good) as f64 <= limit
    };
    if n <= 64 {
        // only the joints both detections have, in order (the masks spare the branches)
        let mut m = shared_joints & if n == 64 { u64::MAX } else { (1u64 << n) - 1 };
        while m != 0 {
            let j = m.trailing_zeros() as usize;
            m &= m - 1;
            if !agree(j) {
                return Some(false);
            }
        }
    } else {
        for j in (0..n).filter(|&j| la[j].is_some() && lb[j].is_some() && pb[j].is_some()) {
            if !agree(j) {
                return Some(false);
            }
        }
    }
    (shared >= p.min_joints).then_some(good as f64 >= p.joint_frac * shared as f64)
}

/// Bit j set when entry j is there (the first 64 entries).
fn present<T>(v: &[Option<T>]) -> u64 {
    v.iter().take(64).enumerate().filter(|(_, x)| x.is_some()).fold(0, |m, (j, _)| m | 1 << j)
}

/// Evidence for camera b running `w` frames after camera a (camera b frame = a frame − w).
///
/// With `all_pairs` every co-occurring tracklet pair is counted where compared (the disagreeing
/// ones are evidence too, for clustering). Without it only agreeing detection pairs are recorded
/// and "compared" is the pair's overlap in time — the fast form the offset scan needs.
pub fn pair_evidence(
    a: &CameraView,
    b: &CameraView,
    w: i64,
    p: &EvidenceParams,
    cache: Option<&PairLines>,
    all_pairs: bool,
) -> PairCounts {
    let mut counts = PairCounts::new();
    let stride = p.stride.max(1);
    visit_pairs(a, b, w, p, cache, |_, ta, _, tb, verdict| match verdict {
        true => {
            let e = counts.entry((ta, tb)).or_insert((0, 0));
            e.0 += 1;
            e.1 += 1;
        }
        false if all_pairs => counts.entry((ta, tb)).or_insert((0, 0)).0 += 1,
        false => {}
    });
    if !all_pairs {
        // compared = the strided frames of a in which both tracklets exist
        for ((ta, tb), e) in counts.iter_mut() {
            let (a0, a1) = a.spans[*ta];
            let (b0, b1) = span_in_a(a, b, *tb, w);
            let lo = (a0 as i64).max(b0.ceil() as i64);
            let hi = (a1 as i64).min(b1.floor() as i64);
            let s = stride as i64;
            let n = if hi < lo { 0 } else { (hi.div_euclid(s) - (lo + s - 1).div_euclid(s) + 1).max(0) };
            e.0 = (n as u32).max(e.1);
        }
    }
    counts
}

/// Every compared detection pair of tracklets (strided frames of a, their partner frames of b):
/// `visit((fa, i), ta, (fb, j), tb, consistent)`.
pub fn visit_pairs(
    a: &CameraView,
    b: &CameraView,
    w: i64,
    p: &EvidenceParams,
    cache: Option<&PairLines>,
    mut visit: impl FnMut((usize, usize), usize, (usize, usize), usize, bool),
) {
    let stride = p.stride.max(1);
    // lines of moving cameras, recomputed per frame pair
    let (mut own_a, mut own_b): (Vec<Lines>, Vec<Lines>);
    let (mut own_aj, mut own_bj): (Vec<u64>, Vec<u64>);
    for fa in (0..a.points.len()).step_by(stride) {
        let Some(fb) = partner_frame(a, b, fa, w) else { continue };
        let (da, db) = (&a.points[fa], &b.points[fb]);
        if da.is_empty() || db.is_empty() {
            continue;
        }
        // the lines and, per detection, which joints it has (a line exactly where a keypoint is)
        let (la, lb, aj, bj): (&[Lines], &[Lines], &[u64], &[u64]) = match cache {
            Some(c) => (&c.a_in_b[fa], &c.b_in_a[fb], &c.a_joints[fa], &c.b_joints[fb]),
            None => {
                let f = fundamental_from_poses(&a.camera.k, a.camera.pose(fa), &b.camera.k, b.camera.pose(fb));
                let ft = f.transpose();
                own_a = da.iter().map(|pts| lines(&f, pts)).collect();
                own_b = db.iter().map(|pts| lines(&ft, pts)).collect();
                own_aj = own_a.iter().map(|l| present(l)).collect();
                own_bj = own_b.iter().map(|l| present(l)).collect();
                (&own_a, &own_b, &own_aj, &own_bj)
            }
        };
        for (i, l_a) in la.iter().enumerate() {
            let ta = a.tracklet_of[fa][i];
            if ta == usize::MAX {
                continue;
            }
            let a_joints = aj[i];
            for (j, l_b) in lb.iter().enumerate() {
                let tb = b.tracklet_of[fb][j];
                if tb == usize::MAX || p.allowed.is_some_and(|a| !a[ta][tb]) {
                    continue;
                }
                if let Some(verdict) = consistent(l_a, l_b, &db[j], a_joints & bj[j], p) {
                    visit((fa, i), ta, (fb, j), tb, verdict);
                }
            }
        }
    }
}

/// The strided frames of camera a that have a partner frame in b at offset `w`, both with
/// detections: the opportunities for agreement that the offset gives. It falls off linearly as the
/// recordings slide apart, whatever the truth — so chance agreement does too, and in a dense crowd
/// (where every detection agrees with someone) that makes a hump at offset 0 of the frame indices.
pub fn frames_compared(a: &CameraView, b: &CameraView, w: i64, stride: usize) -> usize {
    (0..a.points.len())
        .step_by(stride.max(1))
        .filter(|&fa| !a.points[fa].is_empty() && partner_frame(a, b, fa, w).is_some_and(|fb| !b.points[fb].is_empty()))
        .count()
}

/// One-to-one tracklet matches from evidence: pairs seen in ≥ `min_frames` compared frames and
/// consistent in ≥ `frac` of them, taken greedily by consistent count. Returns (ta, tb, consistent).
pub fn matches(counts: &PairCounts, min_frames: u32, frac: f64) -> Vec<(usize, usize, u32)> {
    let mut cands: Vec<(usize, usize, u32)> = counts
        .iter()
        .filter(|(_, &(n, c))| n >= min_frames && c as f64 >= frac * n as f64)
        .map(|(&(a, b), &(_, c))| (a, b, c))
        .collect();
    cands.sort_by(|x, y| y.2.cmp(&x.2).then(x.0.cmp(&y.0)).then(x.1.cmp(&y.1)));
    one_to_one(cands)
}

/// Greedy one-to-one: keeps, in the given order (best first), the pairs whose two sides are both still free.
pub fn one_to_one<T>(cands: impl IntoIterator<Item = (usize, usize, T)>) -> Vec<(usize, usize, T)> {
    let (mut ua, mut ub) = (std::collections::HashSet::new(), std::collections::HashSet::new());
    cands.into_iter().filter(|(a, b, _)| !ua.contains(a) && !ub.contains(b) && ua.insert(*a) && ub.insert(*b)).collect()
}

/// Per tracklet pair (ta, tb): the sum of its keypoints' truncated epipolar distances, and their number.
/// (Ordered: sums over it must not depend on a hash order — reruns give identical artifacts.)
pub type PairResiduals = std::collections::BTreeMap<(usize, usize), (f64, usize)>;

/// Truncated epipolar distances (px) of the keypoints of the given tracklet pairs, with camera b
/// `w` frames behind camera a, summed per pair (so that subsets of the people can be scored apart):
/// their mean is low where the pairs line up in time. Continuous in the offset, it places a peak
/// more precisely than counting agreeing frames.
/// `given`: the F of uncalibrated cameras (estimated); calibrated ones derive theirs.
pub fn pair_residuals(
    a: &CameraView,
    b: &CameraView,
    w: i64,
    pairs: &[(usize, usize)],
    truncate: f64,
    given: Option<&Matrix3<f64>>,
) -> PairResiduals {
    let wanted: std::collections::HashSet<(usize, usize)> = pairs.iter().copied().collect();
    let static_f = given.copied().or_else(|| {
        (!a.camera.is_moving() && !b.camera.is_moving())
            .then(|| fundamental_from_poses(&a.camera.k, a.camera.pose(0), &b.camera.k, b.camera.pose(0)))
    });
    let mut parts = PairResiduals::new();
    for fa in 0..a.points.len() {
        let Some(fb) = partner_frame(a, b, fa, w) else { continue };
        let mut f = None;
        for (i, pa) in a.points[fa].iter().enumerate() {
            for (j, pb) in b.points[fb].iter().enumerate() {
                let key = (a.tracklet_of[fa][i], b.tracklet_of[fb][j]);
                if !wanted.contains(&key) {
                    continue;
                }
                let f = *f.get_or_insert_with(|| {
                    static_f.unwrap_or_else(|| {
                        fundamental_from_poses(&a.camera.k, a.camera.pose(fa), &b.camera.k, b.camera.pose(fb))
                    })
                });
                let part = parts.entry(key).or_insert((0.0, 0));
                for (x, y) in pa.iter().zip(pb) {
                    if let (Some(x), Some(y)) = (x, y) {
                        part.0 += crate::geometry::epipolar_distance(&f, *x, *y).min(truncate);
                        part.1 += 1;
                    }
                }
            }
        }
    }
    parts
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;
    use crate::geometry::{look_at, project_pose};
    use crate::scene::{Distortion, Extrinsics};
    use nalgebra::Vector2;

    /// A static 960 × 540 camera at `centre` looking at the origin (f = 800 px).
    pub(in crate::sync) fn cam(centre: Vector3<f64>) -> Camera {
        Camera {
            name: "c".into(),
            width: 960,
            height: 540,
            fps: None,
            k: Matrix3::new(800.0, 0.0, 480.0, 0.0, 800.0, 270.0, 0.0, 0.0, 1.0),
            distortion: Distortion::none(),
            extrinsics: Extrinsics::Static(look_at(centre, Vector3::new(0.0, 0.0, 1.0), 0.0)),
            calibrated: true,
        }
    }

    /// Eight joints of an upright body standing at `at`.
    fn body(at: Vector3<f64>) -> Vec<Vector3<f64>> {
        [(0.0, 0.0, 1.7), (0.2, 0.0, 1.45), (-0.2, 0.0, 1.45), (0.15, 0.05, 0.95), (-0.15, -0.05, 0.95)]
            .iter()
            .chain(&[(0.15, 0.0, 0.5), (-0.15, 0.0, 0.5), (0.1, 0.1, 0.05)])
            .map(|&(x, y, z)| at + Vector3::new(x, y, z))
            .collect()
    }

    /// Pixels of the joints in `c`, each moved by `noise` px in a fixed pattern of directions.
    fn seen(c: &Camera, joints: &[Vector3<f64>], noise: f64) -> Vec<Option<Vector2<f64>>> {
        joints
            .iter()
            .enumerate()
            .map(|(j, x)| {
                let a = j as f64 * 2.1;
                Some(project_pose(c, c.pose(0), *x).unwrap() + Vector2::new(a.cos(), a.sin()) * noise)
            })
            .collect()
    }

    #[test]
    fn a_person_near_one_camera_and_far_from_the_other_agrees_with_themself() {
        // 2.5 m from a (large in its image), 15 m from b (small, and with the larger pixel noise
        // the synthetic detector gives far people): the symmetric mean made this ~20 px
        let (a, b) = (cam(Vector3::new(2.5, 0.0, 1.8)), cam(Vector3::new(-3.0, 14.5, 5.0)));
        let f = fundamental_from_poses(&a.k, a.pose(0), &b.k, b.pose(0));
        let p = EvidenceParams { tau: 8.0, min_joints: 5, joint_frac: 0.7, stride: 1, allowed: None };
        let person = body(Vector3::zeros());
        let (pa, pb) = (seen(&a, &person, 1.5), seen(&b, &person, 5.0));
        let (la, lb) = (lines(&f, &pa), lines(&f.transpose(), &pb));
        assert_eq!(consistent(&la, &lb, &pb, present(&la) & present(&lb) & present(&pb), &p), Some(true));
        // someone standing 0.7 m beside them, as b sees it, is not them
        let other = seen(&b, &body(Vector3::new(0.5, 0.5, 0.0)), 5.0);
        let lo = lines(&f.transpose(), &other);
        assert_eq!(consistent(&la, &lo, &other, present(&la) & present(&lo) & present(&other), &p), Some(false));
        // and too few shared joints say nothing
        let few: Vec<Option<Vector2<f64>>> = pb.iter().enumerate().map(|(j, x)| x.filter(|_| j < 4)).collect();
        let lf = lines(&f.transpose(), &few);
        assert_eq!(consistent(&la, &lf, &few, present(&la) & present(&lf) & present(&few), &p), None);
    }
}
