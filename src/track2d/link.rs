//! Linking detections frame to frame from keypoint motion alone (the JSON-only tracker; the pixel
//! trackers vote through the same `link` decisions): constant-velocity prediction per joint,
//! distance normalised by the person's size, confidence-weighted; Hungarian assignment; then a link
//! is refused when it is ambiguous (ratio test, tighter where people overlap) or when the motion
//! jumps (instantaneous 2D velocity above 3× its running average, the paper's rule).

use super::pixels::Vote;
use crate::eval::max_weight_assignment;
use crate::io::truth_csv::Tracklet;
use crate::scene::{BBox, Detection, Keypoint, PoseTrack};

#[derive(Debug, Clone, serde::Serialize)]
pub struct LinkParams {
    /// Largest normalised motion cost that can still link.
    pub gate: f64,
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
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            gate: 0.2,
            ratio: 1.3,
            ratio_crowded: 1.7,
            crowd_iou: 0.2,
            speed_jump: 3.0,
            max_gap: 2,
            min_shared_joints: 4,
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

/// Links one camera's detections into tracklets.
/// `votes[f][d]`, when the camera has pixels: where the pixel trackers saw detection d of frame f go
/// in frame f + 1. A link they contradict is not made.
pub fn link_camera(
    camera: usize,
    track: &PoseTrack,
    p: &LinkParams,
    votes: Option<&[Vec<[Vote; 3]>]>,
) -> Vec<Tracklet> {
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
        let costs: Vec<Vec<Option<(f64, f64)>>> = active
            .iter()
            .map(|a| dets.iter().map(|d| motion_cost(a, d, f - a.last_frame, p.min_shared_joints)).collect())
            .collect();
        let weight: Vec<Vec<f64>> = costs
            .iter()
            .map(|row| {
                row.iter().map(|c| c.filter(|c| c.0 < p.gate).map(|c| p.gate - c.0 + 1e-6).unwrap_or(0.0)).collect()
            })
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
                .filter(|(k, _)| *k != j)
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
        for (j, d) in dets.iter().enumerate() {
            if taken[j] || d.visible_count() == 0 {
                continue;
            }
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
    done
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
