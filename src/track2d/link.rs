//! Linking detections frame to frame from keypoint motion alone (the JSON-only tracker; the pixel
//! trackers vote through the same `link` decisions): constant-velocity prediction per joint,
//! distance normalised by the person's size, confidence-weighted; Hungarian assignment; then a link
//! is refused when it is ambiguous (ratio test, tighter where people overlap) or when the motion
//! jumps (instantaneous 2D velocity above 3× its running average, the paper's rule). A second
//! detection of the same body (a detector's duplicate) is no rival: it would make every link of
//! that frame ambiguous.

use super::pixels::Vote;
use crate::eval::max_weight_assignment;
use crate::io::truth_csv::Tracklet;
use crate::scene::{BBox, Detection, Keypoint, PoseTrack};

#[derive(Debug, Clone, serde::Serialize)]
pub struct LinkParams {
    /// Largest normalised motion cost that can still link (the first pass's gate; the second's is
    /// measured, never wider).
    pub gate: f64,
    /// The share of a camera's first-pass links whose cost the measured gate admits.
    pub own_share: f64,
    /// The best candidate must be this many times cheaper than the runner-up…
    pub ratio: f64,
    /// …and this many times where the person's box overlaps another's.
    pub ratio_crowded: f64,
    /// IoU above which two boxes count as overlapping.
    pub crowd_iou: f64,
    /// Split when the instantaneous speed exceeds this multiple of the running average (paper: 3).
    pub speed_jump: f64,
    /// Frames a tracklet may skip (a missed detection) and still continue.
    pub max_gap: usize,
    /// Joints two detections must share to be compared.
    pub min_shared_joints: usize,
    /// Two detections of one frame nearer each other than this (normalised as the motion cost)
    /// are one body detected twice. Real detectors' joints err by a median 0.031 of the person's
    /// height (`real-detector-errors.md`), so two detections of one body differ by about √2 × that;
    /// twice it bounds them.
    pub duplicate: f64,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            gate: 0.2,
            own_share: 0.99,
            ratio: 1.3,
            ratio_crowded: 1.7,
            crowd_iou: 0.2,
            speed_jump: 3.0,
            max_gap: 2,
            min_shared_joints: 4,
            duplicate: 2.0 * std::f64::consts::SQRT_2 * 0.031,
        }
    }
}

struct Active {
    id: usize,
    members: Vec<(usize, usize)>,
    last: Vec<Keypoint>,
    /// Per-joint velocity (px/frame) from the last two members.
    vel: Vec<Option<(f32, f32)>>,
    last_frame: usize,
    scale: f32,
    /// Running average of the per-frame speed (normalised by scale).
    avg_speed: f64,
    steps: usize,
}

fn iou(a: &BBox, b: &BBox) -> f32 {
    let inter = a.intersection(b);
    let union = a.width() * a.height() + b.width() * b.height() - inter;
    if union > 0.0 {
        inter / union
    } else {
        0.0
    }
}

fn scale_of(d: &Detection) -> f32 {
    d.bbox().map(|b| b.height().max(b.width())).unwrap_or(0.0).max(30.0)
}

/// Normalised, confidence-weighted distance between a tracklet's predicted keypoints and a
/// detection, with the mean speed it implies; `None` with too few shared joints.
fn motion_cost(a: &Active, d: &Detection, gap: usize, min_shared: usize) -> Option<(f64, f64)> {
    let (mut sw, mut sd, mut sv, mut n) = (0.0f64, 0.0f64, 0.0f64, 0usize);
    for (j, (p, q)) in a.last.iter().zip(&d.keypoints).enumerate() {
        if !(p.visible() && q.visible()) {
            continue;
        }
        let (vx, vy) = a.vel[j].unwrap_or((0.0, 0.0));
        let (px, py) = (p.x + vx * gap as f32, p.y + vy * gap as f32);
        let w = p.c.min(q.c) as f64;
        sd += w * (((q.x - px).powi(2) + (q.y - py).powi(2)).sqrt() / a.scale) as f64;
        sv += w * (((q.x - p.x).powi(2) + (q.y - p.y).powi(2)).sqrt() / a.scale) as f64 / gap as f64;
        sw += w;
        n += 1;
    }
    (n >= min_shared && sw > 0.0).then(|| (sd / sw, sv / sw))
}

/// One frame's detections that are a detector's duplicate of another (see [`LinkParams::duplicate`]).
pub fn is_duplicate(a: &Detection, b: &Detection, p: &LinkParams) -> bool {
    body_distance(a, b, p.min_shared_joints).is_some_and(|d| d < p.duplicate)
}

/// Confidence-weighted mean distance between two detections' shared joints, normalised by the
/// larger one's size; `None` with fewer than `min_shared` shared joints.
fn body_distance(a: &Detection, b: &Detection, min_shared: usize) -> Option<f64> {
    let scale = scale_of(a).max(scale_of(b));
    let (mut sw, mut sd, mut n) = (0.0f64, 0.0f64, 0usize);
    for (p, q) in a.keypoints.iter().zip(&b.keypoints) {
        if p.visible() && q.visible() {
            let w = p.c.min(q.c) as f64;
            sd += w * (((q.x - p.x).powi(2) + (q.y - p.y).powi(2)).sqrt() / scale) as f64;
            sw += w;
            n += 1;
        }
    }
    (n >= min_shared && sw > 0.0).then(|| sd / sw)
}

/// Links one camera's detections into tracklets.
/// `votes[f][d]`, when the camera has pixels: where the pixel trackers saw detection d of frame f go
/// in frame f + 1. A link they contradict is not made.
///
/// The gate is measured per camera: a first pass links with `p.gate` and records the motion cost
/// of every link it makes; the second links with the cost that `p.own_share` of those stay under.
/// A person's own next detection costs what the detector's noise and the motion's change make it
/// cost; a link beyond that is mostly a stranger who stood where the person was not detected.
pub fn link_camera(
    camera: usize,
    track: &PoseTrack,
    p: &LinkParams,
    votes: Option<&[Vec<[Vote; 3]>]>,
) -> Vec<Tracklet> {
    // the duplicates of each frame, found once for both passes (few: a list of pairs, both ways)
    let twins: Vec<Vec<(usize, usize)>> = track
        .frames
        .iter()
        .map(|dets| {
            let n = dets.len();
            (0..n)
                .flat_map(|j| (0..n).map(move |k| (j, k)))
                .filter(|&(j, k)| j != k && is_duplicate(&dets[j], &dets[k], p))
                .collect()
        })
        .collect();
    let (first, mut costs) = link_with_gate(camera, track, p, votes, &twins, p.gate);
    if costs.len() < MIN_LINKS_MEASURED {
        return first;
    }
    costs.sort_by(f64::total_cmp);
    let measured = costs[((p.own_share * costs.len() as f64) as usize).min(costs.len() - 1)];
    link_with_gate(camera, track, p, votes, &twins, measured.min(p.gate)).0
}

/// Links a camera needs before its own gate is measured (a 1 % tail of fewer is a handful).
const MIN_LINKS_MEASURED: usize = 300;

/// [`link_camera`] with a given gate (`twins[f]`: frame f's duplicate pairs); also returns the
/// motion cost of each link made.
fn link_with_gate(
    camera: usize,
    track: &PoseTrack,
    p: &LinkParams,
    votes: Option<&[Vec<[Vote; 3]>]>,
    twins: &[Vec<(usize, usize)>],
    gate: f64,
) -> (Vec<Tracklet>, Vec<f64>) {
    let mut made: Vec<f64> = Vec::new();
    let mut done: Vec<Tracklet> = Vec::new();
    let mut active: Vec<Active> = Vec::new();
    let mut next_id = 0usize;
    let close = |a: Active, done: &mut Vec<Tracklet>| done.push(Tracklet { camera, id: a.id, members: a.members });
    for (f, dets) in track.frames.iter().enumerate() {
        // tracklets too old to continue end here
        let (keep, old): (Vec<Active>, Vec<Active>) =
            active.into_iter().partition(|a| f - a.last_frame <= p.max_gap + 1);
        old.into_iter().for_each(|a| close(a, &mut done));
        active = keep;
        let boxes: Vec<Option<BBox>> = dets.iter().map(|d| d.bbox()).collect();
        let crowded: Vec<bool> = (0..dets.len())
            .map(|j| {
                boxes[j].is_some_and(|b| {
                    boxes.iter().enumerate().any(|(k, o)| k != j && o.is_some_and(|o| iou(&b, &o) as f64 > p.crowd_iou))
                })
            })
            .collect();
        let twin = |j: usize, k: usize| twins[f].contains(&(j, k));
        let costs: Vec<Vec<Option<(f64, f64)>>> = active
            .iter()
            .map(|a| dets.iter().map(|d| motion_cost(a, d, f - a.last_frame, p.min_shared_joints)).collect())
            .collect();
        let weight: Vec<Vec<f64>> = costs
            .iter()
            .map(|row| row.iter().map(|c| c.filter(|c| c.0 < gate).map(|c| gate - c.0 + 1e-6).unwrap_or(0.0)).collect())
            .collect();
        let assignment = if active.is_empty() || dets.is_empty() {
            vec![None; active.len()]
        } else {
            max_weight_assignment(&weight)
        };
        let mut taken = vec![false; dets.len()];
        let mut survivors = Vec::new();
        for (i, mut a) in active.into_iter().enumerate() {
            let Some(j) = assignment[i].filter(|&j| weight[i][j] > 0.0) else {
                survivors.push(a); // unmatched this frame: may continue after a gap
                continue;
            };
            let (cost, speed) = costs[i][j].expect("gated");
            let ratio = if crowded[j] { p.ratio_crowded } else { p.ratio };
            // runner-ups: another detection for this tracklet, another tracklet for this detection
            let row_second = costs[i]
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != j && !twin(j, *k))
                .filter_map(|(_, c)| c.map(|c| c.0))
                .fold(f64::INFINITY, f64::min);
            let col_second = costs
                .iter()
                .enumerate()
                .filter(|(k, _)| *k != i)
                .filter_map(|(_, r)| r[j].map(|c| c.0))
                .fold(f64::INFINITY, f64::min);
            let ambiguous = row_second.min(col_second) < ratio * cost.max(0.01);
            let floor = 0.01; // a standing person's jitter is not a jump
            let jump = a.steps >= 2 && speed > p.speed_jump * a.avg_speed.max(floor);
            // the pixel trackers, where they have an opinion, must agree with the motion's choice
            let disagree = f == a.last_frame + 1
                && votes
                    .and_then(|v| v.get(a.last_frame))
                    .and_then(|v| v.get(a.members.last().map_or(0, |m| m.1)))
                    .is_some_and(|vs| {
                        // a vote for another detection splits; "went nowhere" splits only when both
                        // trackers say it (one alone fails too often on a textureless limb)
                        vs.iter().any(|v| matches!(v, Vote::To(k) if *k != j))
                            || vs[..2].iter().all(|v| *v == Vote::Nobody)
                    });
            if ambiguous || jump || disagree {
                close(a, &mut done);
                continue; // the detection starts a new tracklet below
            }
            taken[j] = true;
            made.push(cost);
            let d = &dets[j];
            let gap = (f - a.last_frame) as f32;
            // α-β filter per joint: the prediction is not as noisy as the last detection
            let (alpha, beta) = (0.6f32, 0.25f32);
            let mut est = Vec::with_capacity(d.keypoints.len());
            for (j, (p, q)) in a.last.iter().zip(&d.keypoints).enumerate() {
                match (p.visible(), q.visible()) {
                    (true, true) => {
                        let (vx, vy) = a.vel[j].unwrap_or((0.0, 0.0));
                        let (px, py) = (p.x + vx * gap, p.y + vy * gap);
                        let (rx, ry) = (q.x - px, q.y - py);
                        est.push(Keypoint { x: px + alpha * rx, y: py + alpha * ry, c: q.c });
                        a.vel[j] = Some((vx + beta * rx / gap, vy + beta * ry / gap));
                    }
                    (_, true) => {
                        est.push(*q);
                        a.vel[j] = None;
                    }
                    _ => {
                        est.push(Keypoint::default());
                        a.vel[j] = None;
                    }
                }
            }
            a.avg_speed = (a.avg_speed * a.steps as f64 + speed) / (a.steps + 1) as f64;
            a.steps += 1;
            a.last = est;
            a.scale = 0.8 * a.scale + 0.2 * scale_of(d);
            a.last_frame = f;
            a.members.push((f, d.index));
            survivors.push(a);
        }
        active = survivors;
        let mut followed = taken.clone();
        for (j, d) in dets.iter().enumerate() {
            if taken[j] || d.visible_count() == 0 {
                continue;
            }
            // a duplicate of a detection followed or starting here (the one with more confident
            // joints starts) is a tracklet of its own that ends at once: left open, it would rival
            // its twin's next link
            let evidence = |k: usize| (dets[k].keypoints.iter().map(|q| q.c as f64).sum::<f64>(), std::cmp::Reverse(k));
            if (0..dets.len()).any(|k| twin(j, k) && (followed[k] || (!taken[k] && evidence(k) > evidence(j)))) {
                taken[j] = true;
                done.push(Tracklet { camera, id: next_id, members: vec![(f, d.index)] });
                next_id += 1;
                continue;
            }
            taken[j] = true;
            followed[j] = true;
            active.push(Active {
                id: next_id,
                members: vec![(f, d.index)],
                last: d.keypoints.clone(),
                vel: vec![None; d.keypoints.len()],
                last_frame: f,
                scale: scale_of(d),
                avg_speed: 0.0,
                steps: 0,
            });
            next_id += 1;
        }
    }
    active.into_iter().for_each(|a| close(a, &mut done));
    done.sort_by_key(|t| t.id);
    (done, made)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Layout;

    /// A person-shaped detection (COCO-18 proportions) standing at (x, y) px, `h` px tall.
    fn person(frame: usize, index: usize, x: f32, y: f32, h: f32, jitter: f32) -> Detection {
        // joint offsets (fraction of height) of an upright front view, COCO-18 order
        let shape: [(f32, f32); 18] = [
            (0.0, -0.93),
            (0.0, -0.82),
            (-0.1, -0.8),
            (-0.14, -0.62),
            (-0.15, -0.45),
            (0.1, -0.8),
            (0.14, -0.62),
            (0.15, -0.45),
            (-0.06, -0.5),
            (-0.07, -0.27),
            (-0.07, -0.03),
            (0.06, -0.5),
            (0.07, -0.27),
            (0.07, -0.03),
            (-0.02, -0.95),
            (0.02, -0.95),
            (-0.04, -0.94),
            (0.04, -0.94),
        ];
        let keypoints = shape
            .iter()
            .enumerate()
            .map(|(j, (dx, dy))| {
                let wobble = jitter * (((frame * 31 + j * 17 + index * 7) % 13) as f32 / 6.0 - 1.0);
                Keypoint { x: x + dx * h + wobble, y: y + dy * h + wobble, c: 0.9 }
            })
            .collect();
        Detection { frame, index, keypoints }
    }

    /// Two people walk towards each other along the same line and cross: the tracker must split
    /// (or keep them apart), never carry one person's tracklet on with the other.
    #[test]
    fn a_crossing_splits_rather_than_swaps() {
        let mut track = PoseTrack::default();
        let mut who = std::collections::HashMap::new();
        for f in 0..60 {
            let t = f as f32;
            let a = (100.0 + 6.0 * t, 400.0, 160.0);
            let b = (460.0 - 6.0 * t, 404.0, 150.0);
            // the frame's order alternates: detectors give no identities
            let people = if f % 2 == 0 { [(0, a), (1, b)] } else { [(1, b), (0, a)] };
            let mut dets = Vec::new();
            for (i, (id, (x, y, h))) in people.into_iter().enumerate() {
                dets.push(person(f, i, x, y, h, 1.5));
                who.insert((f, i), id);
            }
            track.frames.push(dets);
        }
        assert_eq!(Layout::Coco18.joint_count(), 18);
        let tracklets = link_camera(0, &track, &LinkParams::default(), None);
        for t in &tracklets {
            let ids: std::collections::HashSet<i32> = t.members.iter().map(|m| who[m]).collect();
            assert_eq!(ids.len(), 1, "tracklet {} mixes both people: {:?}", t.id, t.members);
        }
        // away from the crossing (frames 0–20 and 40–59) each person is one long tracklet
        let longest = tracklets.iter().map(|t| t.members.len()).max().unwrap();
        assert!(longest >= 20, "{longest}");
    }

    /// A detector's duplicate — a second, partial skeleton of the same body a few pixels off —
    /// every fourth frame, beside a second person: neither walker's tracklet is cut by it.
    #[test]
    fn a_duplicate_detection_does_not_cut_the_tracklet() {
        let mut track = PoseTrack::default();
        let mut who = std::collections::HashMap::new();
        for f in 0..40 {
            let t = f as f32;
            let mut dets = vec![
                person(f, 0, 100.0 + 3.0 * t, 400.0, 160.0, 1.0),
                person(f, 1, 400.0 - 2.0 * t, 380.0, 150.0, 1.0),
            ];
            who.insert((f, 0), 0);
            who.insert((f, 1), 1);
            if f % 4 == 2 {
                let mut twin = person(f, 2, 103.0 + 3.0 * t, 402.0, 160.0, 1.0);
                for (j, k) in twin.keypoints.iter_mut().enumerate() {
                    if j % 3 == 0 {
                        *k = Keypoint::default();
                    } else {
                        k.c = 0.5;
                    }
                }
                dets.push(twin);
                who.insert((f, 2), 0);
            }
            track.frames.push(dets);
        }
        let tracklets = link_camera(0, &track, &LinkParams::default(), None);
        for t in &tracklets {
            let ids: std::collections::HashSet<i32> = t.members.iter().map(|m| who[m]).collect();
            assert_eq!(ids.len(), 1, "tracklet {} mixes both people: {:?}", t.id, t.members);
        }
        let mut lengths: Vec<usize> = tracklets.iter().map(|t| t.members.len()).collect();
        lengths.sort();
        assert_eq!(&lengths[lengths.len() - 2..], &[40, 40], "{tracklets:?}");
        // and with the duplicate treated as a rival, the walker's tracklet is cut at each one
        let strict = LinkParams { duplicate: 0.0, ..LinkParams::default() };
        assert!(link_camera(0, &track, &strict, None).iter().all(|t| who[&t.members[0]] != 0 || t.members.len() < 40));
    }

    /// A walker missed by the detector for one frame in which a stranger stands 0.15 of the
    /// walker's height from where the walker should be: inside the configured gate, but far beyond
    /// what this camera's links cost, so the walker's tracklet is not carried on with the stranger.
    #[test]
    fn a_stranger_where_a_missed_person_should_be_is_not_linked() {
        let mut track = PoseTrack::default();
        let mut stranger = std::collections::HashSet::new();
        for f in 0..400 {
            let x = 100.0 + 1.5 * f as f32;
            let dets = if f % 50 == 25 {
                stranger.insert((f, 0));
                vec![person(f, 0, x + 24.0, 400.0, 160.0, 1.0)]
            } else {
                vec![person(f, 0, x, 400.0, 160.0, 1.0)]
            };
            track.frames.push(dets);
        }
        let tracklets = link_camera(0, &track, &LinkParams::default(), None);
        for t in &tracklets {
            let strangers = t.members.iter().filter(|m| stranger.contains(m)).count();
            assert!(
                strangers == 0 || t.members.len() == strangers,
                "tracklet {} takes the stranger on: {:?}",
                t.id,
                t.members
            );
        }
        // the walker is one tracklet across all eight missed frames
        assert_eq!(tracklets.iter().map(|t| t.members.len()).max(), Some(392));
        // with the configured gate alone the stranger is taken
        let no_twins = vec![Vec::new(); track.frames.len()];
        let first = link_with_gate(0, &track, &LinkParams::default(), None, &no_twins, LinkParams::default().gate).0;
        assert!(first.iter().any(|t| t.members.len() > 1 && t.members.iter().any(|m| stranger.contains(m))));
    }

    #[test]
    fn a_jump_splits_the_tracklet() {
        let mut track = PoseTrack::default();
        for f in 0..30 {
            // steady walk, then a teleport of 60 px at frame 15 (a different person took the place)
            let x = 100.0 + 3.0 * f as f32 + if f >= 15 { 60.0 } else { 0.0 };
            track.frames.push(vec![person(f, 0, x, 400.0, 160.0, 0.5)]);
        }
        let tracklets = link_camera(0, &track, &LinkParams::default(), None);
        assert!(tracklets.len() >= 2, "{tracklets:?}");
        assert!(tracklets.iter().all(|t| t.members.iter().all(|m| m.0 < 15) || t.members.iter().all(|m| m.0 >= 15)));
    }
}
