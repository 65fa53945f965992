//! The multi-view check of a first-pass clustering. Pairwise epipolar agreement cannot tell one
//! person from a stranger who stands on the same epipolar line — in a crowd every detection has
//! such "ghost" partners — and a chain of ghost links turns one cluster into one person, then
//! another, then a third (a 33-person scene: clusters 83 % pure, one following four people in
//! turn, jumping 2–3 m between them). Three views fix a point, not a line: where a cluster has ≥ 3
//! cameras at one moment, its torso triangulated from a pair of them and confirmed by a third is
//! where that person is, and a detection of the cluster far from it is someone else. Tracklet pairs
//! that disagree so more often than they agree are kept apart — the one that missed the point is
//! taken out of a cluster rather than the shorter (a ghost, or a tracker swap's second half) — and
//! the merge is run again.

use crate::geometry::{project_pose, triangulate_dlt, View};
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use nalgebra::{Vector2, Vector3};
use rayon::prelude::*;
use std::collections::{BTreeMap, BTreeSet, HashMap};

#[derive(Debug, Clone, serde::Serialize)]
pub struct ConsistencyParams {
    /// A detection agrees with a triangulated torso when the median reprojection error of its
    /// joints is within this share of its size in the image (the longer side of its box: a
    /// person's height when standing). Keypoint error is ≈ 0.03 of
    /// the height for real detectors (median, OpenPose on a crowded studio; our generator caps
    /// σ at 0.026), twice that once triangulated from two noisy views and seen from a third;
    /// a stranger half a metre away is ≈ 0.3 off.
    pub tolerance_of_height: f64,
    /// A point is triangulated from, and a detection judged on, at least this many torso joints
    /// (of shoulders, hips, neck and nose: the median of two is one bad joint away from wrong).
    pub min_joints: usize,
    /// Rounds of check and re-merge (each one can free a cluster of the ghosts it found).
    pub rounds: usize,
    /// Two tracklets are two people when one missed the other's point in at least this many
    /// moments, and more often than both fitted one.
    pub min_frames: usize,
}

impl Default for ConsistencyParams {
    fn default() -> Self {
        ConsistencyParams { tolerance_of_height: 0.15, min_joints: 3, min_frames: 3, rounds: 3 }
    }
}

/// Verdicts of judged moments (tracklet, agrees), by the moment's detections (tracklet, frame,
/// detection).
pub(crate) type Judged = HashMap<MomentKey, Vec<(usize, bool)>>;

/// A moment's detections: (tracklet, frame, detection) each.
pub(crate) type MomentKey = Vec<(usize, usize, usize)>;

/// One detection of a cluster at one moment: its tracklet and where it is.
#[derive(Clone, Copy)]
pub(crate) struct Seen {
    pub(crate) tracklet: usize,
    pub(crate) camera: usize,
    pub(crate) frame: usize,
    pub(crate) detection: usize,
}

/// Each torso joint of the scene's layout with its mirror image (a detector's left/right swap,
/// frequent from behind, is the same person); None without a layout.
pub(crate) fn torso_joints(scene: &Scene) -> Option<Vec<(usize, usize)>> {
    let layout = scene.layout?;
    Some(
        [
            ("LShoulder", "RShoulder"),
            ("RShoulder", "LShoulder"),
            ("LHip", "RHip"),
            ("RHip", "LHip"),
            ("Neck", "Neck"),
            ("Nose", "Nose"),
        ]
        .iter()
        .filter_map(|(n, m)| Some((layout.joint_index(n)?, layout.joint_index(m)?)))
        .collect(),
    )
}

/// Per cluster and reference frame: its detections there (calibrated, synced cameras only).
fn moments(scene: &Scene, tracklets: &[Tracklet], labels: &[usize]) -> BTreeMap<(usize, i64), Vec<Seen>> {
    let mut moments: BTreeMap<(usize, i64), Vec<Seen>> = BTreeMap::new();
    for (k, t) in tracklets.iter().enumerate() {
        if !scene.cameras[t.camera].calibrated {
            continue;
        }
        for &(f, d) in &t.members {
            if let Some(r) = scene.timeline.reference_frame(t.camera, f as f64) {
                moments.entry((labels[k], r.round() as i64)).or_default().push(Seen {
                    tracklet: k,
                    camera: t.camera,
                    frame: f,
                    detection: d,
                });
            }
        }
    }
    moments
}

fn key(seen: &[Seen]) -> MomentKey {
    seen.iter().map(|s| (s.tracklet, s.frame, s.detection)).collect()
}

/// The moments of clustering `labels`, each one seen by ≥ 3 cameras judged into `judged` (those
/// not judged before); None without a layout.
fn judge(
    scene: &Scene,
    tracklets: &[Tracklet],
    labels: &[usize],
    p: &ConsistencyParams,
    judged: &mut Judged,
) -> Option<BTreeMap<(usize, i64), Vec<Seen>>> {
    let torso = torso_joints(scene)?;
    let moments = moments(scene, tracklets, labels);
    let judged_now: Vec<(MomentKey, Vec<(usize, bool)>)> = moments
        .par_iter()
        .filter(|(_, seen)| seen.iter().map(|s| s.camera).collect::<BTreeSet<_>>().len() >= 3)
        .filter(|(_, seen)| !judged.contains_key(&key(seen)))
        .map(|(_, seen)| (key(seen), judge_moment(scene, &torso, seen, p)))
        .collect();
    judged.extend(judged_now);
    Some(moments)
}

/// Each tracklet's verdicts in clustering `labels`: (reference frame, whether it fitted the point
/// its cluster's other views fixed there), in time order.
pub(crate) fn tracklet_verdicts(
    scene: &Scene,
    tracklets: &[Tracklet],
    labels: &[usize],
    p: &ConsistencyParams,
    judged: &mut Judged,
) -> Vec<Vec<(i64, bool)>> {
    let mut out = vec![Vec::new(); tracklets.len()];
    let Some(moments) = judge(scene, tracklets, labels, p, judged) else { return out };
    for (&(_, t), seen) in &moments {
        for &(k, ok) in judged.get(&key(seen)).into_iter().flatten() {
            out[k].push((t, ok));
        }
    }
    for v in &mut out {
        v.sort_unstable();
    }
    out
}

/// Where a tracklet changed person (a tracker's swap at a crossing): its verdicts (time order)
/// fit its cluster's point and then miss it, or the other way round. One rate of fitting against
/// two — before and after the best split — compared by their likelihoods with BIC's penalty for the
/// two extra parameters (the split's place and the second rate), `2 ln n`: a detector's odd bad
/// frame does not split a tracklet, a run of misses that starts and lasts does. The part that
/// misses must miss more often than it fits, in at least `min_frames` moments. Returns the first
/// reference frame where the second part begins: halfway between the moments either side of the
/// split.
pub(crate) fn swap_point(verdicts: &[(i64, bool)], min_frames: usize) -> Option<i64> {
    let n = verdicts.len();
    if n < 2 * min_frames {
        return None;
    }
    // log-likelihood of k fits in m moments at their own rate
    let ll = |k: usize, m: usize| -> f64 {
        let term = |x: usize| if x == 0 { 0.0 } else { x as f64 * (x as f64 / m as f64).ln() };
        term(k) + term(m - k)
    };
    let total = verdicts.iter().filter(|v| v.1).count();
    let mut before = 0;
    let mut best: Option<(f64, usize)> = None;
    for s in 1..n {
        before += verdicts[s - 1].1 as usize;
        // a split between two moments of the same frame is no split
        if verdicts[s].0 == verdicts[s - 1].0 {
            continue;
        }
        let (m1, m2) = (s, n - s);
        let (k1, k2) = (before, total - before);
        let misses = |k: usize, m: usize| m - k >= min_frames && 2 * k < m;
        let fits = |k: usize, m: usize| 2 * k > m;
        if !((fits(k1, m1) && misses(k2, m2)) || (misses(k1, m1) && fits(k2, m2))) {
            continue;
        }
        let gain = ll(k1, m1) + ll(k2, m2) - ll(total, n);
        if best.is_none_or(|(g, _)| gain > g) {
            best = Some((gain, s));
        }
    }
    let (gain, s) = best?;
    (2.0 * gain > 2.0 * (n as f64).ln()).then_some((verdicts[s - 1].0 + verdicts[s].0 + 1).div_euclid(2))
}

/// Tracklet pairs of one first-pass cluster that three views say are two people: in at least
/// `min_frames` moments one of them was far from the point the other helped fix, and that happened
/// more often than both fitted one point. Each pair is (the one that missed, the one that fixed
/// the point) — a ghost, or a tracklet that changed person (a tracker swap), comes first.
/// `labels`: the cluster of each tracklet; `judged`: the verdicts of moments already judged,
/// kept between rounds (a re-merge leaves most clusters as they were).
pub(crate) fn foreign_pairs(
    scene: &Scene,
    tracklets: &[Tracklet],
    labels: &[usize],
    p: &ConsistencyParams,
    judged: &mut Judged,
) -> Vec<(usize, usize)> {
    let Some(moments) = judge(scene, tracklets, labels, p, judged) else { return Vec::new() };
    let judged: Vec<&Vec<(usize, bool)>> = moments.values().filter_map(|seen| judged.get(&key(seen))).collect();
    // per tracklet pair: moments both fitted the point, and (directed) moments the first missed
    // the point the second helped fix
    let mut together: HashMap<(usize, usize), usize> = HashMap::new();
    let mut missed: HashMap<(usize, usize), usize> = HashMap::new();
    for verdicts in judged {
        let fit: Vec<usize> = verdicts.iter().filter(|v| v.1).map(|v| v.0).collect();
        for (i, &a) in fit.iter().enumerate() {
            for &b in &fit[i + 1..] {
                if a != b {
                    *together.entry((a.min(b), a.max(b))).or_default() += 1;
                }
            }
        }
        for &(t, _) in verdicts.iter().filter(|v| !v.1) {
            // (one camera's two tracklets at once are mutual exclusion's to judge: a duplicate
            // of one body is not a second person)
            for &u in fit.iter().filter(|&&u| tracklets[u].camera != tracklets[t].camera) {
                *missed.entry((t, u)).or_default() += 1;
            }
        }
    }
    let with = |a: usize, b: usize| together.get(&(a.min(b), a.max(b))).copied().unwrap_or(0);
    let by = |t: usize, u: usize| missed.get(&(t, u)).copied().unwrap_or(0);
    let mut out: Vec<(usize, usize)> = missed
        .keys()
        .map(|&(t, u)| (t.min(u), t.max(u)))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .filter(|&(a, b)| {
            let n = by(a, b) + by(b, a);
            n >= p.min_frames && n > with(a, b)
        })
        // the one that missed (more often) first: it is the one to take out (a ghost, a tracker
        // swap's second half); the other fixed a point with views that agree
        .map(|(a, b)| if by(a, b) >= by(b, a) { (a, b) } else { (b, a) })
        .collect();
    out.sort_unstable();
    out
}

/// One moment of a cluster seen by ≥ 3 cameras: the pair of detections whose triangulated torso
/// the most others confirm fixes the person; each detection then agrees with that point or not.
/// Returns (tracklet, agrees) per detection judged — nothing when no point was confirmed by a
/// third view (two against one cannot say which is the stranger).
fn judge_moment(scene: &Scene, torso: &[(usize, usize)], seen: &[Seen], p: &ConsistencyParams) -> Vec<(usize, bool)> {
    let Some(placed) = place(scene, torso, seen, p).filter(|x| x.support >= 1) else { return Vec::new() };
    (0..seen.len()).filter_map(|k| placed.verdict[k].map(|ok| (seen[k].tracklet, ok))).collect()
}

/// Views whose pairs are tried as the point of a moment.
const HYPOTHESIS_VIEWS: usize = 6;

/// Where a cluster's person is at one moment: torso joints (joint, its mirror, position).
pub(crate) type Torso = Vec<(usize, usize, Vector3<f64>)>;

struct Placed {
    /// Each detection of the moment: fits the point, or not (None: too little of it to say).
    verdict: Vec<Option<bool>>,
    /// Views besides the pair's two cameras that confirm the point.
    support: usize,
}

/// A detection's size in the image: the longer side of its box.
fn size(scene: &Scene, s: &Seen) -> Option<f64> {
    let b = scene.poses[s.camera].at(s.frame).get(s.detection)?.bbox()?;
    Some(b.height().max(b.width()) as f64)
}

/// A confident joint's pixel. Real OpenPose joints' error grows as confidence drops: 90 % of
/// them are within 0.094 of the person's height at 0.4–0.6, but only within 0.147 at 0.2–0.4
/// (`real-detector-errors.md`) — past the tolerance, so such joints would fail true views.
fn keypoint(scene: &Scene, s: &Seen, j: usize) -> Option<Vector2<f64>> {
    let k = scene.poses[s.camera].at(s.frame).get(s.detection)?.keypoints.get(j)?;
    (k.visible() && k.c >= MIN_CONFIDENCE).then(|| Vector2::new(k.x as f64, k.y as f64))
}

/// Joints below this confidence take no part in the check.
const MIN_CONFIDENCE: f32 = 0.4;

/// The median reprojection error of a detection against torso joints (the nearer of each joint
/// and its mirror: a left/right swap is the same person), as a share of the detection's size in
/// the image; None when it shows fewer than `min_joints` of them.
pub(crate) fn relative_error(scene: &Scene, s: &Seen, xs: &Torso, min_joints: usize) -> Option<f64> {
    let size = size(scene, s)?;
    let cam = &scene.cameras[s.camera];
    let mut e: Vec<f64> = xs
        .iter()
        .filter_map(|&(j, m, x)| {
            let at = project_pose(cam, cam.pose(s.frame), x)?;
            let d = |j: usize| keypoint(scene, s, j).map(|px| (at - px).norm());
            match (d(j), d(m)) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            }
        })
        .collect();
    if e.len() < min_joints {
        return None;
    }
    e.sort_by(f64::total_cmp);
    Some(e[e.len() / 2] / size.max(1.0))
}

/// The torso joints two detections of two cameras triangulate to, when they give at least
/// `min_joints` of them.
pub(crate) fn pair_torso(
    scene: &Scene,
    torso: &[(usize, usize)],
    a: &Seen,
    b: &Seen,
    min_joints: usize,
) -> Option<Torso> {
    let view = |s: &Seen, px: Vector2<f64>| View {
        camera: &scene.cameras[s.camera],
        pose: scene.cameras[s.camera].pose(s.frame),
        pixel: px,
        weight: 1.0,
    };
    let xs: Torso = torso
        .iter()
        .filter_map(|&(j, m)| {
            let (pa, pb) = (keypoint(scene, a, j)?, keypoint(scene, b, j)?);
            Some((j, m, triangulate_dlt(&[view(a, pa), view(b, pb)])?))
        })
        .collect();
    (xs.len() >= min_joints).then_some(xs)
}

/// The pair of the moment's detections (two cameras) whose torso the most other views confirm
/// (ties: the smaller error); the pair must fit its own point (two views that disagree
/// epipolarly do not). None when no pair places one.
fn place(scene: &Scene, torso: &[(usize, usize)], seen: &[Seen], p: &ConsistencyParams) -> Option<Placed> {
    let n = seen.len();
    // hypotheses from the pairs of the largest views (the best-resolved; all pairs of a dozen
    // views cost 66 triangulations a moment for little more)
    let sizes: Vec<f64> = seen.iter().map(|s| size(scene, s).unwrap_or(0.0)).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&x, &y| sizes[y].total_cmp(&sizes[x]).then(x.cmp(&y)));
    order.truncate(HYPOTHESIS_VIEWS);
    // (confirming views, their summed relative error, the placed point)
    let mut best: Option<(usize, f64, Placed)> = None;
    for (i, &a) in order.iter().enumerate() {
        for &b in &order[i + 1..] {
            if seen[a].camera == seen[b].camera {
                continue;
            }
            let Some(xs) = pair_torso(scene, torso, &seen[a], &seen[b], p.min_joints) else { continue };
            let mut verdict: Vec<Option<bool>> = vec![None; n];
            let mut support = 0;
            let mut total = 0.0;
            for k in 0..n {
                let Some(e) = relative_error(scene, &seen[k], &xs, p.min_joints) else { continue };
                let ok = e <= p.tolerance_of_height;
                verdict[k] = Some(ok);
                if ok && seen[k].camera != seen[a].camera && seen[k].camera != seen[b].camera {
                    support += 1;
                    total += e;
                }
            }
            if verdict[a] != Some(true) || verdict[b] != Some(true) {
                continue;
            }
            if best.as_ref().is_none_or(|(s, t, _)| support > *s || (support == *s && total < *t)) {
                best = Some((support, total, Placed { verdict, support }));
            }
        }
    }
    best.map(|b| b.2)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two people seen by four synced cameras for 60 frames, and their detections as the tracklets
    /// (camera, person, frames) asked for.
    fn scene_of(wanted: &[(usize, i64, std::ops::Range<usize>)]) -> (tempfile::TempDir, Scene, Vec<Tracklet>) {
        let (dir, scene, synth) = crate::cluster::test_scene::two_people_four_cameras();
        let tracklets = wanted
            .iter()
            .enumerate()
            .map(|(id, (c, person, frames))| Tracklet {
                camera: *c,
                id,
                members: frames
                    .clone()
                    .filter_map(|f| synth.truth[*c][f].iter().position(|q| q == person).map(|d| (f, d)))
                    .collect(),
            })
            .collect();
        (dir, scene, tracklets)
    }

    #[test]
    fn a_ghost_among_three_agreeing_views_is_told_apart_and_a_true_cluster_is_left_alone() {
        // person 0 in cameras 0–2, and camera 3's view of person 1 put in with them
        let (_d, scene, tracklets) =
            scene_of(&[(0, 0, 0..60), (1, 0, 0..60), (2, 0, 0..60), (3, 1, 0..60), (3, 0, 0..60)]);
        assert!(tracklets.iter().all(|t| t.members.len() >= 40), "every view sees its person");
        let p = ConsistencyParams::default();
        let pairs = foreign_pairs(&scene, &tracklets, &[0, 0, 0, 0, 1], &p, &mut Judged::new());
        assert_eq!(
            pairs,
            vec![(3, 0), (3, 1), (3, 2)],
            "the ghost (first: the one to take out) against each view that placed the person"
        );
        // the right clustering: nothing to say
        assert!(foreign_pairs(&scene, &tracklets, &[0, 0, 0, 1, 0], &p, &mut Judged::new()).is_empty());
    }

    #[test]
    fn a_run_of_misses_that_starts_and_lasts_is_a_change_of_person_and_scattered_misses_are_not() {
        let seq = |s: &str| -> Vec<(i64, bool)> { s.chars().enumerate().map(|(t, c)| (t as i64, c == '+')).collect() };
        // fits, then misses from moment 30 on: split halfway between moments 29 and 30
        let swap = "+".repeat(30) + &"-".repeat(12);
        assert_eq!(swap_point(&seq(&swap), 3), Some(30));
        // the other way round: a tracklet that joined its person late
        assert_eq!(swap_point(&seq(&("-".repeat(8) + &"+".repeat(40))), 3), Some(8));
        // a miss every fifth moment: a detector's bad frames, not someone else
        assert_eq!(swap_point(&seq(&"++++-".repeat(10)), 3), None);
        // always missing (a ghost: mutual exclusion's and the foreign pairs' to handle), or too few misses
        assert_eq!(swap_point(&seq(&"-".repeat(40)), 3), None);
        assert_eq!(swap_point(&seq(&("+".repeat(40) + "--")), 3), None);
    }

    #[test]
    fn a_tracklet_that_changes_person_part_way_is_found_where_it_does() {
        // camera 0's tracklet follows person 0, then (a tracker's swap at frame 30) person 1; the
        // cluster is person 0 in cameras 1–3 throughout
        let (_d, scene, mut tracklets) =
            scene_of(&[(0, 0, 0..30), (1, 0, 0..60), (2, 0, 0..60), (3, 0, 0..60), (0, 1, 30..60)]);
        let later = tracklets.pop().unwrap().members;
        tracklets[0].members.extend(later);
        let verdicts =
            tracklet_verdicts(&scene, &tracklets, &[0; 4], &ConsistencyParams::default(), &mut Judged::new());
        let at = swap_point(&verdicts[0], 3).expect("the swap is found");
        // camera 0 sees person 1 from frame 44 on (1–1.4 m away, so it misses from 45): the split
        // falls after person 0's last detection and by the first miss
        assert!((30..=45).contains(&at), "between frames 30 and 45, not {at}");
        for v in &verdicts[1..] {
            assert_eq!(swap_point(v, 3), None, "the views of one person throughout are whole");
        }
    }

    #[test]
    fn a_cluster_that_turns_into_someone_else_is_split_where_the_views_disagree() {
        // one cluster: person 0 in all four cameras until frame 45, then person 1 (1–1.4 m away),
        // except that camera 0 stays with person 0 until frame 55
        let (_d, scene, tracklets) = scene_of(&[
            (0, 0, 0..55),
            (1, 0, 0..45),
            (2, 0, 0..45),
            (3, 0, 0..45),
            (0, 1, 55..60),
            (1, 1, 45..60),
            (2, 1, 45..60),
            (3, 1, 45..60),
        ]);
        let pairs = foreign_pairs(&scene, &tracklets, &[0; 8], &ConsistencyParams::default(), &mut Judged::new());
        assert_eq!(
            pairs,
            vec![(0, 5), (0, 6), (0, 7)],
            "camera 0's person 0 against the views of person 1 it overlapped"
        );
    }
}
