//! Joining clusters into whole people by where they are: each cluster's ground trajectory
//! (hips triangulated where ≥ 2 of its cameras see it, else its feet's ray met with the ground),
//! then clusters that stand in the same place at the same time, or where one ends and the other
//! begins as the first's motion predicts, are merged; clusters apart at the same time repel.

use super::agglomerative::{merge, Span};
use crate::geometry::{project_pose, triangulate_dlt, undistort_pixel, View};
use crate::scene::{Layout, Scene};
use nalgebra::{Vector2, Vector3};
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Clone, serde::Serialize)]
pub struct TrajectoryParams {
    /// Same place (m) at the same time.
    pub together: f64,
    /// Same place (m) when together at least `long_s` seconds.
    pub together_long: f64,
    pub long_s: f64,
    /// Surely different people (m) at the same time.
    pub apart: f64,
    /// Longest gap (s) bridged between the end of one cluster and the start of another.
    pub max_gap_s: f64,
    /// Allowed miss (m) of a bridge: base and per second of gap.
    pub bridge_base: f64,
    pub bridge_per_s: f64,
    /// …plus this many times the two ends' scatter about their fitted lines (noisy single-view
    /// ground points make the ends themselves uncertain).
    pub bridge_noise: f64,
    /// With descriptors: gaps up to this long are bridged between clusters this similar (cosine of
    /// their mean descriptors) whose ends a walk at `walk_speed` m/s connects.
    pub appearance_min: f64,
    pub appearance_gap_s: f64,
    pub walk_speed: f64,
    /// A handover: the earlier cluster ends first, overlapping the later by at most this (s)…
    pub max_overlap_s: f64,
    /// …and the two are compared over this much (s) of each one's end and start.
    pub end_window_s: f64,
    /// The fastest a person moves (m/s), bounding the velocity a handover extrapolates with.
    pub max_speed: f64,
}

impl Default for TrajectoryParams {
    fn default() -> Self {
        TrajectoryParams {
            together: 0.3,
            together_long: 0.5,
            long_s: 1.3,
            apart: 0.8,
            max_gap_s: 1.0,
            bridge_base: 0.5,
            bridge_per_s: 0.6,
            bridge_noise: 1.5,
            appearance_min: 0.9,
            appearance_gap_s: 8.0,
            walk_speed: 2.0,
            max_overlap_s: 0.5,
            end_window_s: 0.5,
            max_speed: 4.0,
        }
    }
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let (mut ab, mut aa, mut bb) = (0.0f64, 0.0f64, 0.0f64);
    for (x, y) in a.iter().zip(b) {
        ab += (*x as f64) * (*y as f64);
        aa += (*x as f64).powi(2);
        bb += (*y as f64).powi(2);
    }
    ab / (aa * bb).sqrt().max(1e-12)
}

/// One detection of a cluster: camera, camera frame, detection index.
pub type Member = (usize, usize, usize);

fn joints(layout: Layout, names: &[&str]) -> Vec<usize> {
    names.iter().filter_map(|n| layout.joint_index(n)).collect()
}

/// Ground-plane (x, y) of each cluster at each reference frame.
pub(crate) fn trajectories(scene: &Scene, clusters: &[Vec<Member>]) -> Vec<BTreeMap<i64, Vector2<f64>>> {
    let Some(layout) = scene.layout else {
        return vec![BTreeMap::new(); clusters.len()];
    };
    let hips = joints(layout, &["LHip", "RHip"]);
    let ankles = joints(layout, &["LAnkle", "RAnkle"]);
    let reference = |c: usize, f: usize| scene.timeline.reference_frame(c, f as f64).map(|t| t.round() as i64);
    // per cluster and reference frame: its detections
    let by_frame: Vec<BTreeMap<i64, Vec<Member>>> = clusters
        .iter()
        .map(|ms| {
            let mut m: BTreeMap<i64, Vec<Member>> = BTreeMap::new();
            for &(c, f, d) in ms {
                if let Some(t) = reference(c, f) {
                    m.entry(t).or_default().push((c, f, d));
                }
            }
            m
        })
        .collect();
    let tri = |ms: &[Member], j: usize| -> Option<Vector3<f64>> {
        let views: Vec<View> = ms
            .iter()
            .filter_map(|&(c, f, d)| {
                let k = scene.poses[c].at(f).get(d)?.keypoints.get(j)?;
                (k.visible() && k.c > 0.3).then(|| View {
                    camera: &scene.cameras[c],
                    pose: scene.cameras[c].pose(f),
                    pixel: Vector2::new(k.x as f64, k.y as f64),
                    weight: k.c as f64,
                })
            })
            .collect();
        let x = triangulate_dlt(&views)?;
        // a wrong pairing triangulates far from its rays: keep only consistent points
        let ok = views.iter().all(|v| project_pose(v.camera, v.pose, x).is_some_and(|p| (p - v.pixel).norm() < 25.0));
        ok.then_some(x)
    };
    // the ground: where multi-view ankles are
    let mut ankle_z: Vec<f64> = Vec::new();
    for m in &by_frame {
        for ms in m.values().filter(|ms| ms.len() >= 2).take(50) {
            for &j in &ankles {
                if let Some(x) = tri(ms, j) {
                    ankle_z.push(x.z);
                }
            }
        }
    }
    ankle_z.sort_by(f64::total_cmp);
    let ground = if ankle_z.is_empty() { 0.0 } else { ankle_z[ankle_z.len() / 2] };
    // and the typical hip height, for people whose feet are out of the frame (near a camera)
    let mut hip_z: Vec<f64> = Vec::new();
    for m in &by_frame {
        for ms in m.values().filter(|ms| ms.len() >= 2).take(50) {
            hip_z.extend(hips.iter().filter_map(|&j| tri(ms, j)).map(|x| x.z));
        }
    }
    hip_z.sort_by(f64::total_cmp);
    let hip_height = if hip_z.is_empty() { ground + 0.9 } else { hip_z[hip_z.len() / 2] };
    let mean_of = |det: &crate::scene::Detection, js: &[usize]| -> Option<Vector2<f64>> {
        let pts: Vec<Vector2<f64>> = js
            .iter()
            .filter_map(|&j| {
                det.keypoints.get(j).filter(|k| k.visible() && k.c > 0.3).map(|k| Vector2::new(k.x as f64, k.y as f64))
            })
            .collect();
        (!pts.is_empty()).then(|| pts.iter().sum::<Vector2<f64>>() / pts.len() as f64)
    };
    let on_ground = |&(c, f, d): &Member| -> Option<Vector2<f64>> {
        let det = scene.poses[c].at(f).get(d)?;
        let (px, plane) = match mean_of(det, &ankles) {
            Some(p) => (p, ground),
            None => (mean_of(det, &hips)?, hip_height),
        };
        let cam = &scene.cameras[c];
        let pose = cam.pose(f);
        let n = undistort_pixel(cam, px);
        let dir = pose.r.transpose() * Vector3::new(n.x, n.y, 1.0);
        let centre = pose.centre();
        if dir.z.abs() < 1e-9 {
            return None;
        }
        let s = (plane - centre.z) / dir.z;
        (s > 0.0 && s < 100.0).then(|| {
            let x = centre + dir * s;
            Vector2::new(x.x, x.y)
        })
    };
    // the hips from the views that agree: all of them, else all but one (a stray tracklet — a
    // tracker's swap, a ghost — in a cluster must not drag its person's place towards someone
    // else's)
    let hips_of = |ms: &[Member]| -> Option<Vector2<f64>> {
        let at = |ms: &[Member]| -> Option<Vector2<f64>> {
            let multi: Vec<Vector3<f64>> = hips.iter().filter_map(|&j| tri(ms, j)).collect();
            (!multi.is_empty()).then(|| {
                let x = multi.iter().sum::<Vector3<f64>>() / multi.len() as f64;
                Vector2::new(x.x, x.y)
            })
        };
        if ms.len() < 2 {
            return None;
        }
        at(ms).or_else(|| {
            if ms.len() < 3 {
                return None;
            }
            // only when exactly one view's leaving makes the rest agree: two rays always meet
            // somewhere, so of three views two wrong ones can agree as well as two right ones
            let mut agreeing = (0..ms.len()).filter_map(|out| {
                let rest: Vec<Member> = ms.iter().enumerate().filter(|(k, _)| *k != out).map(|(_, m)| *m).collect();
                at(&rest)
            });
            let first = agreeing.next();
            if agreeing.next().is_some() {
                None
            } else {
                first
            }
        })
    };
    by_frame
        .iter()
        .map(|m| {
            m.iter()
                .filter_map(|(t, ms)| {
                    let p = hips_of(ms).or_else(|| {
                        // single-view ground points: their median, robust to one that is someone else
                        let g: Vec<Vector2<f64>> = ms.iter().filter_map(on_ground).collect();
                        match g.len() {
                            0 => None,
                            1 | 2 => Some(g.iter().sum::<Vector2<f64>>() / g.len() as f64),
                            _ => Some(Vector2::new(
                                median(g.iter().map(|p| p.x).collect()),
                                median(g.iter().map(|p| p.y).collect()),
                            )),
                        }
                    });
                    p.map(|p| (*t, p))
                })
                .collect()
        })
        .collect()
}

/// Merges clusters by their trajectories; returns a new label per cluster.
/// `cannot`: cluster pairs a human kept apart; `unlike(a, b)`: the two clusters' bodies say two
/// people (a handover between them — one leaves as another arrives nearby — is not made).
pub fn join_by_trajectory(
    scene: &Scene,
    clusters: &[Vec<Member>],
    spans: &[Vec<Span>],
    cannot: &[(usize, usize)],
    appearance: Option<&[Option<Vec<f32>>]>,
    unlike: &(dyn Fn(usize, usize) -> bool + Sync),
    p: &TrajectoryParams,
) -> Vec<usize> {
    use rayon::prelude::*;
    let traj = trajectories(scene, clusters);
    let fps = scene.timeline.reference_fps;
    let weights: Vec<((usize, usize), f64)> = candidate_pairs(&traj, appearance.is_some(), p, fps)
        .par_iter()
        .filter_map(|&(a, b)| {
            let similar = appearance.and_then(|ap| Some(cosine(ap[a].as_ref()?, ap[b].as_ref()?)));
            let w = pair_weight(&traj[a], &traj[b], similar, &|| unlike(a, b), p, fps)?;
            (w != 0.0).then_some(((a, b), w))
        })
        .collect();
    let edges: HashMap<(usize, usize), f64> = weights.into_iter().collect();
    merge(spans, &edges, &[], cannot)
}

/// The pairs of trajectories present at once that [`join_by_trajectory`] would join for standing
/// in the same place (no handovers), with their weights: what it joins when mutual exclusion
/// lets it.
pub(super) fn together_pairs(traj: &[Trajectory], p: &TrajectoryParams, fps: f64) -> Vec<((usize, usize), f64)> {
    use rayon::prelude::*;
    pairs_within(traj, 0)
        .into_par_iter()
        .filter_map(|(a, b)| {
            let w = pair_weight(&traj[a], &traj[b], None, &|| true, p, fps)?;
            (w > 0.0).then_some(((a, b), w))
        })
        .collect()
}

/// The cluster pairs (a < b) that [`pair_weight`] can say something of: present at once, or one
/// starting within the longest bridge of the other's end — found by a sweep over their starts
/// rather than by trying every pair (an hour of footage has thousands of clusters, almost all of
/// them minutes apart).
fn candidate_pairs(traj: &[Trajectory], appearance: bool, p: &TrajectoryParams, fps: f64) -> Vec<(usize, usize)> {
    let bridge = if appearance { p.max_gap_s.max(p.appearance_gap_s) } else { p.max_gap_s };
    pairs_within(traj, (bridge * fps).ceil() as i64 + 1)
}

/// The trajectory pairs (a < b, sorted) that overlap in time or whose gap is at most `reach`
/// frames, by a sweep over their starts.
pub(super) fn pairs_within(traj: &[Trajectory], reach: i64) -> Vec<(usize, usize)> {
    let spans: Vec<Option<(i64, i64)>> =
        traj.iter().map(|t| Some((*t.first_key_value()?.0, *t.last_key_value()?.0))).collect();
    let mut order: Vec<(i64, i64, usize)> =
        spans.iter().enumerate().filter_map(|(i, s)| s.map(|(lo, hi)| (lo, hi, i))).collect();
    order.sort_unstable();
    let mut pairs = Vec::new();
    for (k, &(_, hi, a)) in order.iter().enumerate() {
        for &(lo, _, b) in &order[k + 1..] {
            if lo > hi + reach {
                break;
            }
            pairs.push((a.min(b), a.max(b)));
        }
    }
    pairs.sort_unstable();
    pairs
}

pub(super) type Trajectory = BTreeMap<i64, Vector2<f64>>;

/// How far apart two trajectories are in each frame both have, looked up over their overlap only.
pub(super) fn shared_distances(a: &Trajectory, b: &Trajectory) -> Vec<f64> {
    let (Some((&a0, _)), Some((&a1, _)), Some((&b0, _)), Some((&b1, _))) =
        (a.first_key_value(), a.last_key_value(), b.first_key_value(), b.last_key_value())
    else {
        return Vec::new();
    };
    let (lo, hi) = (a0.max(b0), a1.min(b1));
    if lo > hi {
        return Vec::new(); // (`range` panics on an empty one)
    }
    a.range(lo..=hi).filter_map(|(t, x)| b.get(t).map(|y| (x - y).norm())).collect()
}

/// The evidence that two clusters are one person, from their trajectories: together at the same
/// time (+), apart at the same time (−), or one handing over to the other — it ends where the
/// other begins, as its motion predicts (+). None: nothing to say.
fn pair_weight(
    a: &Trajectory,
    b: &Trajectory,
    similar: Option<f64>,
    unlike: &dyn Fn() -> bool,
    p: &TrajectoryParams,
    fps: f64,
) -> Option<f64> {
    let (&a0, &a1) = (a.first_key_value()?.0, a.last_key_value()?.0);
    let (&b0, &b1) = (b.first_key_value()?.0, b.last_key_value()?.0);
    let shared = shared_distances(a, b);
    // the earlier-starting one hands over when it also ends first, overlapping the other briefly
    let (first, later, end, start, later_end) =
        if (a0, a1) <= (b0, b1) { (a, b, a1, b0, b1) } else { (b, a, b1, a0, a1) };
    let overlap = end - start + 1; // ≤ 0: a gap of 1 − overlap frames
    let handover = end < later_end && overlap as f64 <= p.max_overlap_s * fps && !unlike();
    if shared.len() >= 3 {
        let mut s = shared.clone();
        s.sort_by(f64::total_cmp);
        let med = s[s.len() / 2];
        return Some(if med < p.together {
            shared.len() as f64
        } else if med < p.together_long && shared.len() as f64 >= p.long_s * fps {
            // near each other for a long time: single-view ground estimates are noisy
            0.5 * shared.len() as f64
        } else if med > p.apart {
            -2.0 * shared.len() as f64
        } else if handover {
            handover_weight(first, later, end, start, similar, p, fps).unwrap_or(0.0)
        } else {
            0.0
        });
    }
    if !handover {
        return None;
    }
    handover_weight(first, later, end, start, similar, p, fps)
}

/// A bridge from `first` (ending at `end`) to `later` (starting at `start`): each one's motion over
/// its last / first half second, robustly fitted as single-view ground points are noisy, meets the
/// other's in the middle.
fn handover_weight(
    first: &Trajectory,
    later: &Trajectory,
    end: i64,
    start: i64,
    similar: Option<f64>,
    p: &TrajectoryParams,
    fps: f64,
) -> Option<f64> {
    let max_gap = (p.max_gap_s * fps).round() as i64;
    let gap = (start - end - 1).max(0);
    // a longer gap is bridged only by someone who looks the same and could have walked it
    let long_ok = similar.is_some_and(|s| s >= p.appearance_min) && gap as f64 <= p.appearance_gap_s * fps;
    if gap > max_gap && !long_ok {
        return None;
    }
    let w = (p.end_window_s * fps).round().max(1.0) as i64;
    // each side carried on at its own velocity to the middle of the gap (or of the overlap): a
    // person turning while hidden is met halfway rather than missed by a straight line
    let mid = 0.5 * (end + start) as f64;
    let max_speed = p.max_speed / fps;
    let (pe, ve, se) = motion(first, end - w + 1, end, end as f64, max_speed)?;
    let (ps, vs, ss) = motion(later, start, start + w - 1, start as f64, max_speed)?;
    let (ae, as_) = (pe + ve * (mid - end as f64), ps + vs * (mid - start as f64));
    let miss = (ae - as_).norm();
    let allowed = p.bridge_base + p.bridge_per_s * gap as f64 / fps + p.bridge_noise * se.hypot(ss);
    if gap <= max_gap && miss < allowed {
        // the closer and sooner, the likelier: the merge takes the best bridge first
        Some((4.0 * (1.0 - gap as f64 / (max_gap + 1) as f64) + 1.0) * (1.0 - 0.5 * miss / allowed))
    } else if long_ok && (pe - ps).norm() < 0.5 + p.walk_speed * gap as f64 / fps {
        Some(1.0)
    } else {
        None
    }
}

/// The median (of an even count, the mean of the middle two).
pub(crate) fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

/// Where the trajectory is at time `at`, how fast it moves (m per frame, at most `max_speed`) and
/// how far its points scatter about that (robust σ, m), from its points in frames `lo..=hi`: the
/// Theil–Sen line (median of the pairwise slopes, then the
/// median intercept), which a few bad single-view ground points do not tilt. None from fewer than
/// three points: a cluster of a few single detections has no end to speak of (chains of them went
/// anywhere).
fn motion(traj: &Trajectory, lo: i64, hi: i64, at: f64, max_speed: f64) -> Option<(Vector2<f64>, Vector2<f64>, f64)> {
    let pts: Vec<(f64, Vector2<f64>)> = traj.range(lo..=hi).map(|(t, x)| (*t as f64, *x)).collect();
    if pts.len() < 3 {
        return None;
    }
    let mut slopes: [Vec<f64>; 2] = [Vec::new(), Vec::new()];
    for (i, (ti, xi)) in pts.iter().enumerate() {
        for (tj, xj) in &pts[i + 1..] {
            // slopes over a frame or two are mostly noise
            if tj - ti >= 3.0 {
                for k in 0..2 {
                    slopes[k].push((xj[k] - xi[k]) / (tj - ti));
                }
            }
        }
    }
    let mut v = if slopes[0].is_empty() {
        Vector2::zeros()
    } else {
        let [sx, sy] = slopes;
        Vector2::new(median(sx), median(sy))
    };
    if v.norm() > max_speed {
        v *= max_speed / v.norm();
    }
    let at_x = |k: usize| median(pts.iter().map(|(t, x)| x[k] + v[k] * (at - t)).collect());
    let here = Vector2::new(at_x(0), at_x(1));
    // 1.4826 × the median absolute residual: σ of Gaussian scatter
    let scatter =
        |k: usize| 1.4826 * median(pts.iter().map(|(t, x)| (x[k] - here[k] - v[k] * (t - at)).abs()).collect());
    Some((here, v, scatter(0).hypot(scatter(1))))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A walk from `from` at `v` (m per frame) over frames `t0..=t1`, with ±`noise` m of ground
    /// estimate jitter and one wild point (a bad single-view estimate) at its last frame.
    fn walk(t0: i64, t1: i64, from: Vector2<f64>, v: Vector2<f64>, noise: f64) -> Trajectory {
        (t0..=t1)
            .map(|t| {
                let jitter = Vector2::new((t as f64 * 1.7).sin(), (t as f64 * 2.3).cos()) * noise;
                let wild = if t == t1 { Vector2::new(-2.0, 1.0) } else { Vector2::zeros() };
                (t, from + v * (t - t0) as f64 + jitter + wild)
            })
            .collect()
    }

    /// A cluster of one person whose tracklet in a fourth camera is someone else (a tracker's
    /// swap): where its own views agree, it stays where they put the person instead of being
    /// pulled towards the stranger.
    #[test]
    fn a_stray_view_does_not_move_a_cluster() {
        let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras();
        let of = |person: i64, c: usize| -> Vec<Member> {
            (0..60).filter_map(|f| Some((c, f, synth.truth[c][f].iter().position(|&q| q == person)?))).collect()
        };
        let clean: Vec<Member> = (0..3).flat_map(|c| of(0, c)).collect();
        let stranger = of(1, 3);
        let mut stray = clean.clone();
        stray.extend(stranger.iter().copied());
        let other: Vec<Member> = (0..3).flat_map(|c| of(1, c)).collect();
        let t = trajectories(&scene, &[clean.clone(), stray, other]);
        // frames where the person's three views see them, the stranger's view is there too and the
        // stranger stands metres away (nearer, two people's rays can agree)
        let views = |f: usize| clean.iter().filter(|m| m.1 == f).count();
        let far = |f: i64| t[2].get(&f).is_some_and(|o| (o - t[0][&f]).norm() > 1.5);
        let frames: Vec<i64> =
            stranger.iter().map(|m| m.1).filter(|&f| views(f) == 3).map(|f| f as i64).filter(|&f| far(f)).collect();
        assert!(frames.len() >= 10, "{} frames to compare", frames.len());
        for f in frames {
            let (a, b) = (t[0][&f], t[1][&f]);
            // (the stranger, metres away, moved the mean of the four views' ground points by ~¼ of that)
            assert!((a - b).norm() < 0.25, "frame {f}: {a:?} moved to {b:?}");
        }
    }

    #[test]
    fn a_handover_through_a_turn_while_hidden_is_bridged() {
        let p = TrajectoryParams::default();
        // walking −x at 2.4 m/s, hidden for 3 frames, reappearing walking −y
        let first = walk(0, 111, Vector2::new(4.5, 2.3), Vector2::new(-0.08, 0.0), 0.05);
        let end = Vector2::new(4.5 - 0.08 * 111.0, 2.3);
        let later = walk(115, 200, end + Vector2::new(-0.1, -0.3), Vector2::new(0.0, -0.08), 0.05);
        let w = pair_weight(&first, &later, None, &|| false, &p, 30.0).expect("a bridge");
        assert!(w > 1.0, "{w}");
        // the same reappearance 1.5 m further on is someone else
        let elsewhere = walk(115, 200, end + Vector2::new(-0.1, -1.8), Vector2::new(0.0, -0.08), 0.05);
        assert_eq!(pair_weight(&first, &elsewhere, None, &|| false, &p, 30.0), None);
        // and beyond the longest gap, nothing is bridged without appearance
        let late = walk(160, 200, end + Vector2::new(-0.1, -0.3), Vector2::new(0.0, -0.08), 0.05);
        assert_eq!(pair_weight(&first, &late, None, &|| false, &p, 30.0), None);
    }

    #[test]
    fn a_short_overlap_at_the_same_place_is_a_handover_and_stray_points_bridge_nothing() {
        let p = TrajectoryParams::default();
        // someone standing still; one cluster ends as the other begins, 5 frames of overlap 0.4 m apart
        let here = Vector2::new(4.4, -2.35);
        let first = walk(0, 152, here, Vector2::zeros(), 0.1);
        let later = walk(148, 299, here + Vector2::new(0.3, 0.0), Vector2::zeros(), 0.1);
        assert!(pair_weight(&first, &later, None, &|| false, &p, 30.0).is_some_and(|w| w > 1.0));
        // two single detections are no trajectory to hand over from
        let stray: Trajectory = [(158, here), (160, here)].into_iter().collect();
        assert_eq!(pair_weight(&first, &stray, None, &|| false, &p, 30.0), None);
    }

    #[test]
    fn the_noisier_the_ends_the_wider_the_bridge() {
        let p = TrajectoryParams::default();
        // a person standing, seen at a grazing angle by one camera: ground estimates scatter ±0.6 m;
        // the next cluster starts 3 frames later 0.8 m away (beyond the 0.56 m a clean end gets)
        let here = Vector2::new(0.2, 5.5);
        let there = here + Vector2::new(-0.5, -0.62);
        let noisy = walk(0, 60, here, Vector2::zeros(), 0.6);
        let after = walk(64, 120, there, Vector2::zeros(), 0.1);
        assert!(pair_weight(&noisy, &after, None, &|| false, &p, 30.0).is_some(), "noisy ends bridged");
        let strict = TrajectoryParams { bridge_noise: 0.0, ..p.clone() };
        assert_eq!(pair_weight(&noisy, &after, None, &|| false, &strict, 30.0), None, "only through the scatter");
        // the same miss between two clean ends is someone else
        let clean = walk(0, 60, here, Vector2::zeros(), 0.05);
        let after_clean = walk(64, 120, there, Vector2::zeros(), 0.05);
        assert_eq!(pair_weight(&clean, &after_clean, None, &|| false, &p, 30.0), None);
    }
}
