//! The semantic multi-angle cut (paper §5.3): a trellis of cameras × reference frames, solved for the
//! cheapest path by dynamic programming (the same optimum as the paper's shortest path).
//! Node cost: front-facing (the torso normal against the direction to the camera) and off-centre
//! (past 80 % of the half-frame), or a large constant where the person is not visible (out of frame,
//! covered by a nearer person, or — from their own detections — not seen by the camera at all).
//! Edge cost: a switch penalty γ and cut-on-action. The paper's λ3 term charges switches *during*
//! motion; editors cut *on* motion, where the movement hides the cut (the issue asks for that), so
//! here a switch while the person stands still is the dearer one. Shots last at least a minimum
//! length in seconds unless the camera loses the person — a constraint of the programme, not a
//! smoothing afterwards (the paper's average filter). Pinned ranges are hard constraints.

mod export;
mod label;
mod render;

pub use export::{edl, fcpxml, multicam, otio, shots, xmeml, Angle, Multicam, Shot};
pub use render::{render_cut, RenderOptions, RenderStats};

use crate::geometry::project;
use crate::io::truth_csv::IdentityRow;
use crate::recon3d::Track3d;
use crate::scene::{Layout, Scene};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// Weights: the paper's terms (the defaults of the authors' code, but λ1 = 2: with shots of 2 s,
/// facing the camera needs the weight; chosen on tuning scenes, see BENCHMARKS.md) and an editor's
/// shot length.
#[derive(Debug, Clone, Serialize)]
pub struct CutParams {
    /// λ1: front-facing term weight (the authors' code: 1).
    pub front: f64,
    /// λ2: off-centre term weight (0.25 in the authors' code).
    pub centre: f64,
    /// Share of the half-frame beyond which off-centre is penalised (0.8).
    pub centre_free: f64,
    /// Cost of a camera where the person is not visible (12).
    pub invisible: f64,
    /// λ3: cut-on-action weight — the extra cost of a switch while the person stands still
    /// (a switch costs `switch + action · e^(−v / action_speed)`, v the skeleton's RMS joint speed).
    pub action: f64,
    /// The speed (m/s) at which a switch counts as "on action" (its stillness cost falls to 1/e).
    pub action_speed: f64,
    /// λ4·γ: the switch penalty (γ = 0.7).
    pub switch: f64,
    /// The shortest shot (seconds): a shot ends sooner only where its camera loses the person or a
    /// pin demands it. Editors cut every 2–4 s when following a person.
    pub min_shot_s: f64,
    /// Share of the person's box another, nearer person may cover before the view counts as
    /// occluded (boxes are coarse: partial cover is what the person's detections measure, joint by
    /// joint, so the boxes only decide a nearly complete one; 0.5 before the detections were used).
    pub occlusion: f64,
    /// No shot is shorter than this (seconds), even where its camera loses the person — a flash
    /// of a fraction of a second is worse than a few frames of a hidden person; pins aside.
    pub min_flash_s: f64,
    /// The cost of a shot that ends at once where its camera loses the person, falling linearly to
    /// 0 at the shortest shot: how many frames of an invisible person (`invisible` each) a
    /// too-short shot is worth.
    pub short_shot: f64,
    /// With the person's detections: the share of their joints a camera's detection must have
    /// (within 0.2 s) for the camera to count as seeing them.
    pub detected_share: f64,
}

impl Default for CutParams {
    fn default() -> Self {
        CutParams {
            front: 2.0,
            centre: 0.25,
            centre_free: 0.8,
            invisible: 12.0,
            action: 1.0,
            action_speed: 0.3,
            switch: 0.7,
            min_shot_s: 2.0,
            min_flash_s: 0.5,
            occlusion: 0.8,
            short_shot: 36.0,
            detected_share: 0.5,
        }
    }
}

impl CutParams {
    /// The shortest shot in frames at `fps`.
    pub fn min_shot_frames(&self, fps: f64) -> usize {
        (self.min_shot_s * fps).round().max(1.0) as usize
    }
}

/// One frame of the cut.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct CutFrame {
    pub frame: i64,
    pub camera: usize,
    pub cost: f64,
    pub visible: bool,
}

/// A pinned range: reference frames `from..=to` show `camera`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pin {
    pub from: i64,
    pub to: i64,
    pub camera: usize,
}

fn joint(layout: Layout, v: &[Option<Vector3<f64>>], name: &str) -> Option<Vector3<f64>> {
    layout.joint_index(name).and_then(|i| v[i])
}

/// Box of a projected skeleton in a camera at a camera frame.
fn projected_box(scene: &Scene, cam: usize, frame: usize, v: &[Option<Vector3<f64>>]) -> Option<[f64; 4]> {
    let pts: Vec<_> = v.iter().flatten().filter_map(|x| project(&scene.cameras[cam], frame, *x)).collect();
    if pts.len() < 3 {
        return None;
    }
    let (mut b, mut e) = ([f64::MAX, f64::MAX], [f64::MIN, f64::MIN]);
    for p in &pts {
        b = [b[0].min(p.x), b[1].min(p.y)];
        e = [e[0].max(p.x), e[1].max(p.y)];
    }
    Some([b[0], b[1], e[0], e[1]])
}

/// Where the followed person's own detections are: per camera, the camera frames where a detection
/// is theirs (identities.csv, edits applied). The 3D skeleton's projection says where they would
/// be; the detections say whether the camera saw them there — a shelf or a pillar, a truncation, a
/// pose the detector missed are only in the detections.
#[derive(Debug, Clone, Default)]
pub struct Sightings {
    /// Per camera: camera frame → the share of the layout's joints its detection of the person has.
    pub frames: Vec<BTreeMap<usize, f64>>,
}

impl Sightings {
    /// From the person's detections `(camera, frame, detection)` of `scene`. A joint counts as
    /// detected when its confidence is at least half the median of the person's keypoints: guesses
    /// at hidden joints come with low confidence, and "low" is measured on the detector at hand
    /// (OpenPose's typical joint is at 0.8, MoveNet's lower).
    pub fn from_detections(scene: &Scene, mine: impl IntoIterator<Item = (usize, usize, usize)>) -> Sightings {
        let joints = scene.layout.map_or(1, |l| l.joint_count()).max(1) as f64;
        let dets: Vec<(usize, usize, &crate::scene::Detection)> =
            mine.into_iter().filter_map(|(c, f, d)| Some((c, f, scene.poses.get(c)?.frames.get(f)?.get(d)?))).collect();
        let mut conf: Vec<f32> =
            dets.iter().flat_map(|(_, _, d)| d.keypoints.iter().filter(|k| k.visible()).map(|k| k.c)).collect();
        conf.sort_by(f32::total_cmp);
        let min_c = conf.get(conf.len() / 2).copied().unwrap_or(0.0) / 2.0;
        let mut frames = vec![BTreeMap::new(); scene.cameras.len()];
        for (c, f, det) in dets {
            let share = det.keypoints.iter().filter(|k| k.visible() && k.c >= min_c).count() as f64 / joints;
            let e: &mut f64 = frames[c].entry(f).or_insert(0.0);
            *e = e.max(share);
        }
        Sightings { frames }
    }

    /// The person's rows of identities.csv.
    pub fn of_person(scene: &Scene, rows: &[IdentityRow], person: i64) -> Sightings {
        Self::from_detections(
            scene,
            rows.iter().filter(|r| r.person == person).map(|r| (r.camera, r.frame, r.detection)),
        )
    }

    /// The share of joints detected in `cam` at the detection nearest `frame` within `slack` frames
    /// (a detector's short misses do not make a camera blind); 0 without one.
    pub fn near(&self, cam: usize, frame: usize, slack: usize) -> f64 {
        self.frames.get(cam).map_or(0.0, |f| {
            f.range(frame.saturating_sub(slack)..=frame + slack)
                .min_by_key(|x| x.0.abs_diff(frame))
                .map_or(0.0, |x| *x.1)
        })
    }
}

/// How long a detector may miss a person (seconds) before the camera counts as not seeing them.
const SIGHTING_SLACK_S: f64 = 0.2;

/// Node costs `[frame][camera]` and visibility for one person, the others occluding; with
/// `sightings`, a camera also needs a detection of the person near the frame to count as seeing them.
pub fn node_costs(
    scene: &Scene,
    person: i64,
    people: &BTreeMap<i64, Track3d>,
    sightings: Option<&Sightings>,
    p: &CutParams,
) -> NodeCosts {
    let layout = scene.layout.expect("a scene with poses");
    let Some(track) = people.get(&person) else { return Vec::new() };
    let n = scene.cameras.len();
    let mut out = Vec::with_capacity(track.len());
    for (&t, v) in track {
        let ls = joint(layout, v, "LShoulder");
        let rs = joint(layout, v, "RShoulder");
        let lh = joint(layout, v, "LHip");
        let rh = joint(layout, v, "RHip");
        let centre = match (ls, rs, lh, rh) {
            (Some(a), Some(b), Some(c), Some(d)) => Some((a + b + c + d) / 4.0),
            _ => None,
        };
        // the torso's front: (left − right) × up, with up from hips to shoulders
        let normal = match (ls, rs, lh, rh) {
            (Some(a), Some(b), Some(c), Some(d)) => {
                let up = (a + b) / 2.0 - (c + d) / 2.0;
                Some((a - b).cross(&up).normalize())
            }
            _ => None,
        };
        let mut costs = Vec::with_capacity(n);
        for c in 0..n {
            let cam = &scene.cameras[c];
            let Some(cf) = scene
                .timeline
                .camera_frame(c, t as f64)
                .map(|f| f.round())
                .filter(|f| *f >= 0.0 && (*f as usize) < scene.frames[c])
            else {
                // no footage of this camera at that time (or not synchronised): worse than a view
                // where the person is hidden — the exports would have nothing to show
                costs.push((2.0 * p.invisible, false));
                continue;
            };
            let cf = cf as usize;
            let Some(bx) = projected_box(scene, c, cf, v) else {
                costs.push((p.invisible, false));
                continue;
            };
            let (w, h) = (cam.width as f64, cam.height as f64);
            let inside = bx[0] >= 0.0 && bx[1] >= 0.0 && bx[2] <= w && bx[3] <= h;
            // occluded: a nearer person's projected box covers much of this one
            let depth = |x: Vector3<f64>| (cam.pose(cf).r * x + cam.pose(cf).t).z;
            let my_depth = centre.map(depth).unwrap_or(f64::MAX);
            let area = ((bx[2] - bx[0]) * (bx[3] - bx[1])).max(1.0);
            let occluded = people.iter().filter(|(q, _)| **q != person).any(|(_, other)| {
                let Some(ov) = other.get(&t) else { return false };
                let oc = ov.iter().flatten().copied().fold(Vector3::zeros(), |a, b| a + b)
                    / ov.iter().flatten().count().max(1) as f64;
                if depth(oc) >= my_depth {
                    return false;
                }
                let Some(ob) = projected_box(scene, c, cf, ov) else { return false };
                let iw = (bx[2].min(ob[2]) - bx[0].max(ob[0])).max(0.0);
                let ih = (bx[3].min(ob[3]) - bx[1].max(ob[1])).max(0.0);
                iw * ih / area > p.occlusion
            });
            let slack = (SIGHTING_SLACK_S * scene.timeline.fps[c]).round() as usize;
            let unseen = sightings.is_some_and(|s| s.near(c, cf, slack) < p.detected_share);
            if !inside || occluded || unseen || my_depth <= 0.0 {
                costs.push((p.invisible, false));
                continue;
            }
            let front = match (normal, centre) {
                (Some(nv), Some(ce)) => 1.0 - nv.dot(&(cam.pose(cf).centre() - ce).normalize()),
                _ => 1.0,
            };
            let cx = ((bx[0] + bx[2]) / 2.0 - w / 2.0).abs() / (w / 2.0);
            let cy = ((bx[1] + bx[3]) / 2.0 - h / 2.0).abs() / (h / 2.0);
            let off = (cx.max(cy) - p.centre_free).max(0.0);
            costs.push((p.front * front + p.centre * off, true));
        }
        out.push((t, costs));
    }
    out
}

/// The cheapest camera path with shots of at least `p.min_shot_s`; `pins` are obeyed exactly.
pub fn cut_person(
    scene: &Scene,
    person: i64,
    people: &BTreeMap<i64, Track3d>,
    sightings: Option<&Sightings>,
    pins: &[Pin],
    p: &CutParams,
) -> Vec<CutFrame> {
    let nodes = node_costs(scene, person, people, sightings, p);
    solve(&nodes, &people[&person], pins, p, scene.timeline.reference_fps)
}

/// Node costs per frame and camera: (cost, visible).
pub type NodeCosts = Vec<(i64, Vec<(f64, bool)>)>;

/// The cheapest path over given node costs (reference frames at `fps`), by dynamic programming
/// over (camera, length of the current shot so far, counted up to the shortest shot L): a shot may
/// end before L frames only where its camera does not see the person at the next frame (the
/// person would be lost) — and then not before `min_flash_s` — or where a pin begins or ends. A
/// switch costs γ plus the cut-on-action term, which makes switches while the person is still
/// dearer than switches on motion. `pins` are obeyed exactly. O(frames × cameras × L) time, O(frames × cameras) memory.
pub fn solve(nodes: &NodeCosts, track: &Track3d, pins: &[Pin], p: &CutParams, fps: f64) -> Vec<CutFrame> {
    let n = nodes.first().map_or(0, |x| x.1.len());
    if nodes.is_empty() || n == 0 {
        return Vec::new();
    }
    let l = p.min_shot_frames(fps);
    // no flash shots: even where its camera loses the person, a shot lasts this long (pins aside)
    let flash = ((p.min_flash_s * fps).round() as usize).max(1);
    let pinned = |t: i64| pins.iter().rev().find(|q| q.from <= t && t <= q.to).map(|q| q.camera);
    let pin_at: Vec<Option<usize>> = nodes.iter().map(|x| pinned(x.0)).collect();
    let node = |i: usize, c: usize| -> f64 {
        match pin_at[i] {
            Some(pc) if pc != c => f64::INFINITY,
            _ => nodes[i].1[c].0,
        }
    };
    let switch_cost = |i: usize| -> f64 {
        // the skeleton's RMS joint speed (m/s) between consecutive frames, over the joints both have
        let (Some(a), Some(b)) = (track.get(&nodes[i - 1].0), track.get(&nodes[i].0)) else { return p.switch };
        let d: Vec<f64> =
            a.iter().zip(b).filter_map(|(x, y)| Some((x.as_ref()? - y.as_ref()?).norm_squared())).collect();
        if d.is_empty() {
            return p.switch;
        }
        let dt = (nodes[i].0 - nodes[i - 1].0).max(1) as f64 / fps;
        let speed = (d.iter().sum::<f64>() / d.len() as f64).sqrt() / dt;
        p.switch + p.action * (-speed / p.action_speed.max(1e-6)).exp()
    };
    // cost[c * l + (d − 1)]: the cheapest path ending on camera c with a current shot of d frames
    // (d = l: l or more)
    let at = |c: usize, d: usize| c * l + d - 1;
    let mut cost = vec![f64::INFINITY; n * l];
    for c in 0..n {
        cost[at(c, 1)] = node(0, c);
    }
    // per frame and camera: where a switch onto it came from (camera, shot length), and, for the
    // state "l or more", whether it was reached by staying from l − 1 (0), from l (1) or, when
    // l = 1, by a switch (2)
    let mut switch_from: Vec<Vec<(u32, u32)>> = vec![vec![(0, 0); n]];
    let mut full_from: Vec<Vec<u8>> = vec![vec![0; n]];
    let mut next = vec![f64::INFINITY; n * l];
    for i in 1..nodes.len() {
        let sc = switch_cost(i);
        let boundary = pin_at[i] != pin_at[i - 1];
        // the cheapest state of each camera that may end its shot here
        let leave: Vec<(f64, usize)> = (0..n)
            .map(|c| {
                let early = boundary || !nodes[i].1[c].1;
                if early {
                    // a shot cut short where the camera loses the person costs its missing share
                    let short = |d: usize| if boundary { 0.0 } else { p.short_shot * (l - d) as f64 / l as f64 };
                    let floor = if boundary { 1 } else { flash.min(l) };
                    (floor..=l)
                        .map(|d| (cost[at(c, d)] + short(d), d))
                        .min_by(|a, b| a.0.total_cmp(&b.0))
                        .expect("l ≥ 1")
                } else {
                    (cost[at(c, l)], l)
                }
            })
            .collect();
        // the best and second-best cameras to switch from (a switch onto c cannot come from c)
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| leave[a].0.total_cmp(&leave[b].0));
        let mut sf = vec![(0u32, 0u32); n];
        let mut ff = vec![0u8; n];
        for c in 0..n {
            let src = if order[0] != c { order[0] } else { order.get(1).copied().unwrap_or(c) };
            let switched = if src != c { leave[src].0 + sc } else { f64::INFINITY };
            sf[c] = (src as u32, leave[src].1 as u32);
            let nc = node(i, c);
            if l == 1 {
                let stay = cost[at(c, 1)];
                (next[at(c, 1)], ff[c]) = if stay <= switched { (stay, 1) } else { (switched, 2) };
                next[at(c, 1)] += nc;
                continue;
            }
            next[at(c, 1)] = switched + nc;
            for d in 2..l {
                next[at(c, d)] = cost[at(c, d - 1)] + nc;
            }
            let (from_short, from_full) = (cost[at(c, l - 1)], cost[at(c, l)]);
            (next[at(c, l)], ff[c]) = if from_full <= from_short { (from_full, 1) } else { (from_short, 0) };
            next[at(c, l)] += nc;
        }
        std::mem::swap(&mut cost, &mut next);
        switch_from.push(sf);
        full_from.push(ff);
    }
    // the last shot is no flash either (unless the whole cut is shorter, or a pin ends it)
    let last_floor = if pin_at[nodes.len() - 1].is_some() { 1 } else { flash.min(l).min(nodes.len()) };
    let ending = |k: &usize| k % l + 1 >= last_floor && cost[*k].is_finite();
    let best = (0..n * l)
        .filter(ending)
        .min_by(|&a, &b| cost[a].total_cmp(&cost[b]))
        .or_else(|| (0..n * l).min_by(|&a, &b| cost[a].total_cmp(&cost[b])))
        .expect("states");
    let (mut c, mut d) = (best / l, best % l + 1);
    let mut path = vec![0usize; nodes.len()];
    for i in (0..nodes.len()).rev() {
        path[i] = c;
        if i == 0 {
            break;
        }
        let by_switch = if l == 1 { full_from[i][c] == 2 } else { d == 1 };
        if by_switch {
            let (sc, sd) = switch_from[i][c];
            (c, d) = (sc as usize, sd as usize);
        } else if d == l && (l == 1 || full_from[i][c] == 1) {
            // stayed in "l or more"
        } else {
            d -= 1;
        }
    }
    path.iter()
        .enumerate()
        .map(|(i, &c)| CutFrame { frame: nodes[i].0, camera: c, cost: nodes[i].1[c].0, visible: nodes[i].1[c].1 })
        .collect()
}

/// `cut/person_<P>.csv`: `frame,camera,cost,visible`.
pub fn cut_csv(scene: &Scene, cut: &[CutFrame]) -> String {
    let mut s = String::from("frame,camera,cost,visible\n");
    for f in cut {
        s.push_str(&format!("{},{},{:.4},{}\n", f.frame, scene.cameras[f.camera].name, f.cost, f.visible as u8));
    }
    s
}

/// The reference-frame ranges `[from, to]` where the cut's camera does not see the person (where it
/// could not follow them).
pub fn lost_ranges(cut: &[CutFrame]) -> Vec<(i64, i64)> {
    let mut out: Vec<(i64, i64)> = Vec::new();
    for f in cut.iter().filter(|f| !f.visible) {
        match out.last_mut() {
            Some(r) if r.1 + 1 == f.frame => r.1 = f.frame,
            _ => out.push((f.frame, f.frame)),
        }
    }
    out
}

/// For tests: a rendered scene of two people seen by two cameras (30 frames, 320×180), camera 1
/// starting 3 reference frames late.
#[cfg(test)]
pub(crate) fn two_camera_footage(dir: &std::path::Path) -> Scene {
    let p = crate::synth::SynthParams {
        people: 2,
        bystanders: 0,
        cameras: 2,
        frames: 30,
        width: 320,
        height: 180,
        render: true,
        ..Default::default()
    };
    crate::synth::write_scene(&crate::synth::generate(&p), dir).unwrap();
    let mut scene = crate::ingest::open_scene(dir).unwrap();
    scene.timeline.offsets = vec![Some(0.0), Some(3.0)];
    scene
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    /// A skeleton of one joint at x(t) per frame.
    fn track(frames: i64, x: impl Fn(i64) -> f64) -> Track3d {
        (0..frames).map(|f| (f, vec![Some(Vector3::new(x(f), 0.0, 1.0))])).collect()
    }

    fn shots(cut: &[CutFrame]) -> Vec<(i64, usize)> {
        let mut out: Vec<(i64, usize)> = Vec::new();
        for f in cut {
            if out.last().is_none_or(|s| s.1 != f.camera) {
                out.push((f.frame, f.camera));
            }
        }
        out
    }

    #[test]
    fn a_shot_ends_early_only_where_its_camera_loses_the_person() {
        // camera 1 is a little better on even 10-frame stripes: without a shortest shot the cut
        // flickers; with 1 s (30 frames) it holds
        let nodes: NodeCosts =
            (0..300).map(|f| (f, vec![(0.5, true), (if (f / 10) % 2 == 0 { 0.1 } else { 0.9 }, true)])).collect();
        let still = track(300, |_| 0.0);
        let free = solve(&nodes, &still, &[], &CutParams { min_shot_s: 0.0, action: 0.0, ..Default::default() }, 30.0);
        assert!(shots(&free).len() > 20, "{} shots", shots(&free).len());
        let p = CutParams { min_shot_s: 1.0, action: 0.0, ..Default::default() };
        let held = solve(&nodes, &still, &[], &p, 30.0);
        let s = shots(&held);
        for w in s.windows(2) {
            assert!(w[1].0 - w[0].0 >= 30, "a shot of {} frames: {s:?}", w[1].0 - w[0].0);
        }
        // camera 0 loses the person for frames 100–140: the cut leaves at once (even from a shot
        // just begun) and shows someone who sees them
        let mut lossy = nodes.clone();
        for n in lossy.iter_mut().filter(|n| (100..=140).contains(&n.0)) {
            n.1[0] = (p.invisible, false);
        }
        for n in lossy.iter_mut().filter(|n| (90..100).contains(&n.0)) {
            n.1[1] = (p.invisible, false); // only camera 0 sees them just before
        }
        let cut = solve(&lossy, &still, &[], &p, 30.0);
        assert!(cut.iter().filter(|f| (90..=140).contains(&f.frame)).all(|f| f.visible), "{:?}", shots(&cut));
        assert_eq!(lost_ranges(&cut), vec![]);
        // camera 0 loses the person for 3 frames and only camera 1 sees them then, for 8 frames:
        // without the floor the cut flashes to camera 1; with it (0.5 s), it holds camera 0
        let mut flicker = nodes.clone();
        for n in flicker.iter_mut() {
            n.1[1] = if (200..208).contains(&n.0) { (0.5, true) } else { (p.invisible, false) };
            if (202..205).contains(&n.0) {
                n.1[0] = (p.invisible, false);
            }
        }
        let flashy = solve(&flicker, &still, &[], &CutParams { min_flash_s: 0.0, ..p.clone() }, 30.0);
        assert!(flashy.iter().any(|f| f.camera == 1), "without the floor: a flash to camera 1");
        let held = solve(&flicker, &still, &[], &p, 30.0);
        assert!(held.iter().all(|f| f.camera == 0), "{:?}", shots(&held));
        assert_eq!(lost_ranges(&held), vec![(202, 204)]);
        // camera 0 loses the person for the last 5 frames, camera 1 sees them there: the cut
        // holds camera 0 rather than end on a 5-frame flash
        let mut tail = nodes.clone();
        for n in tail.iter_mut() {
            n.1[1] = if n.0 >= 295 { (0.5, true) } else { (p.invisible, false) };
            if n.0 >= 295 {
                n.1[0] = (p.invisible, false);
            }
        }
        let ended = solve(&tail, &still, &[], &p, 30.0);
        assert!(ended.iter().all(|f| f.camera == 0), "{:?}", shots(&ended));
        let flashy = solve(&tail, &still, &[], &CutParams { min_flash_s: 0.0, ..p.clone() }, 30.0);
        assert_eq!(flashy.last().unwrap().camera, 1, "without the floor it ends on camera 1");
        // a pin is obeyed and its edges may cut short
        let pin = Pin { from: 150, to: 160, camera: 0 };
        let pinned = solve(&nodes, &still, &[pin], &p, 30.0);
        assert!(pinned.iter().filter(|f| (150..=160).contains(&f.frame)).all(|f| f.camera == 0));
    }

    #[test]
    fn where_the_choice_is_free_the_cut_falls_on_motion() {
        // camera 0 is best until 40, camera 1 from 160; between, both are equal: one switch
        // somewhere in 40..160. The person stands until 100 and walks after.
        let nodes: NodeCosts = (0..200)
            .map(|f| {
                let (a, b) = if f < 40 {
                    (0.0, 1.0)
                } else if f > 160 {
                    (1.0, 0.0)
                } else {
                    (0.5, 0.5)
                };
                (f, vec![(a, true), (b, true)])
            })
            .collect();
        let walk = track(200, |f| if f < 100 { 0.0 } else { (f - 100) as f64 * 1.2 / 30.0 });
        let cut = solve(&nodes, &walk, &[], &CutParams { min_shot_s: 0.5, ..Default::default() }, 30.0);
        let s = shots(&cut);
        assert_eq!(s.len(), 2, "{s:?}");
        assert!((100..=160).contains(&s[1].0), "the switch at {} falls while they walk", s[1].0);
        let stand = track(200, |f| if f < 100 { (f as f64) * 1.2 / 30.0 } else { 100.0 * 1.2 / 30.0 });
        let s = shots(&solve(&nodes, &stand, &[], &CutParams { min_shot_s: 0.5, ..Default::default() }, 30.0));
        assert!((40..100).contains(&s[1].0), "the switch at {} falls while they walk", s[1].0);
    }
}
