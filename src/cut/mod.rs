//! The semantic multi-angle cut (paper §5.3): a trellis of cameras × reference frames, solved for the
//! cheapest path by dynamic programming (Viterbi — the same optimum as the paper's shortest path).
//! Node cost: front-facing (the torso normal against the direction to the camera) and off-centre
//! (past 80 % of the half-frame), or a large constant where the person is not visible (out of frame,
//! or covered by a nearer person); edge cost: cut-on-action (skeleton speed²) and a switch penalty γ.
//! Then shots shorter than a minimum are removed. Pinned ranges are hard constraints.

mod export;
mod label;
mod render;

pub use export::{edl, otio, shots, Shot};
pub use render::{render_cut, RenderOptions, RenderStats};

use crate::geometry::project;
use crate::recon3d::Track3d;
use crate::scene::{Layout, Scene};
use nalgebra::Vector3;
use serde::Serialize;
use std::collections::BTreeMap;

/// Weights with the defaults of the authors' code.
#[derive(Debug, Clone, Serialize)]
pub struct CutParams {
    /// λ1: front-facing term weight.
    pub front: f64,
    /// λ2: off-centre term weight (0.25 in the authors' code).
    pub centre: f64,
    /// Share of the half-frame beyond which off-centre is penalised (0.8).
    pub centre_free: f64,
    /// Cost of a camera where the person is not visible (12).
    pub invisible: f64,
    /// λ3: cut-on-action weight (per (m/frame)²).
    pub action: f64,
    /// λ4·γ: the switch penalty (γ = 0.7).
    pub switch: f64,
    /// Shots shorter than this (frames) are merged into their neighbours.
    pub min_shot: usize,
    /// Share of the person's box another, nearer person may cover before the view counts as occluded.
    pub occlusion: f64,
}

impl Default for CutParams {
    fn default() -> Self {
        CutParams {
            front: 1.0,
            centre: 0.25,
            centre_free: 0.8,
            invisible: 12.0,
            action: 1.0,
            switch: 0.7,
            min_shot: 15,
            occlusion: 0.5,
        }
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

/// Node costs `[frame][camera]` and visibility for one person, the others occluding.
pub fn node_costs(scene: &Scene, person: i64, people: &BTreeMap<i64, Track3d>, p: &CutParams) -> NodeCosts {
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
                costs.push((p.invisible, false));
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
            if !inside || occluded || my_depth <= 0.0 {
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

/// The cheapest camera path (Viterbi), then short shots removed; `pins` are obeyed exactly.
pub fn cut_person(
    scene: &Scene,
    person: i64,
    people: &BTreeMap<i64, Track3d>,
    pins: &[Pin],
    p: &CutParams,
) -> Vec<CutFrame> {
    let nodes = node_costs(scene, person, people, p);
    solve(&nodes, &people[&person], pins, p)
}

/// Node costs per frame and camera: (cost, visible).
pub type NodeCosts = Vec<(i64, Vec<(f64, bool)>)>;

/// The Viterbi path over given node costs (the edge costs from `track`'s motion and the switch
/// penalty), then short shots removed; `pins` are obeyed exactly.
pub fn solve(nodes: &NodeCosts, track: &Track3d, pins: &[Pin], p: &CutParams) -> Vec<CutFrame> {
    let n = nodes.first().map_or(0, |x| x.1.len());
    if nodes.is_empty() || n == 0 {
        return Vec::new();
    }
    let pinned = |t: i64| pins.iter().rev().find(|q| q.from <= t && t <= q.to).map(|q| q.camera);
    let node = |i: usize, c: usize| -> f64 {
        match pinned(nodes[i].0) {
            Some(pc) if pc != c => f64::INFINITY,
            _ => nodes[i].1[c].0,
        }
    };
    let speed2 = |i: usize| -> f64 {
        // skeleton motion between consecutive frames (m/frame)², over the joints both have
        let (Some(a), Some(b)) = (track.get(&nodes[i - 1].0), track.get(&nodes[i].0)) else { return 0.0 };
        let d: Vec<f64> =
            a.iter().zip(b).filter_map(|(x, y)| Some((x.as_ref()? - y.as_ref()?).norm_squared())).collect();
        d.iter().sum::<f64>() / d.len().max(1) as f64
    };
    let mut cost: Vec<f64> = (0..n).map(|c| node(0, c)).collect();
    let mut back: Vec<Vec<usize>> = vec![vec![0; n]];
    for i in 1..nodes.len() {
        let switch = p.switch + p.action * speed2(i) / (nodes[i].0 - nodes[i - 1].0).max(1) as f64;
        let best_prev = (0..n).min_by(|&a, &b| cost[a].total_cmp(&cost[b])).expect("cameras");
        let mut next = vec![0.0; n];
        let mut from = vec![0usize; n];
        for c in 0..n {
            let (stay, change) = (cost[c], cost[best_prev] + switch);
            (next[c], from[c]) = if stay <= change { (stay, c) } else { (change, best_prev) };
            next[c] += node(i, c);
        }
        cost = next;
        back.push(from);
    }
    let mut c = (0..n).min_by(|&a, &b| cost[a].total_cmp(&cost[b])).expect("cameras");
    let mut path = vec![0usize; nodes.len()];
    for i in (0..nodes.len()).rev() {
        path[i] = c;
        c = back[i][c];
    }
    remove_short_shots(&mut path, p.min_shot, &|i| pinned(nodes[i].0).is_some(), &|i, c| nodes[i].1[c].1);
    path.iter()
        .enumerate()
        .map(|(i, &c)| CutFrame { frame: nodes[i].0, camera: c, cost: nodes[i].1[c].0, visible: nodes[i].1[c].1 })
        .collect()
}

/// Shots shorter than `min` frames take the camera of a neighbouring shot that sees the person
/// there (pinned frames never change).
fn remove_short_shots(
    path: &mut [usize],
    min: usize,
    pinned: &dyn Fn(usize) -> bool,
    visible: &dyn Fn(usize, usize) -> bool,
) {
    loop {
        let mut shots: Vec<(usize, usize)> = Vec::new(); // [start, end)
        let mut s = 0;
        for i in 1..=path.len() {
            if i == path.len() || path[i] != path[s] {
                shots.push((s, i));
                s = i;
            }
        }
        let mut changed = false;
        for (k, &(a, b)) in shots.iter().enumerate() {
            if b - a >= min || shots.len() == 1 || (a..b).any(pinned) {
                continue;
            }
            let cands = [k.checked_sub(1).map(|j| path[shots[j].0]), shots.get(k + 1).map(|s| path[s.0])];
            if let Some(c) = cands.into_iter().flatten().find(|&c| (a..b).all(|i| visible(i, c))) {
                path[a..b].iter_mut().for_each(|x| *x = c);
                changed = true;
                break;
            }
        }
        if !changed {
            return;
        }
    }
}

/// `cut/person_<P>.csv`: `frame,camera,cost,visible`.
pub fn cut_csv(scene: &Scene, cut: &[CutFrame]) -> String {
    let mut s = String::from("frame,camera,cost,visible\n");
    for f in cut {
        s.push_str(&format!("{},{},{:.4},{}\n", f.frame, scene.cameras[f.camera].name, f.cost, f.visible as u8));
    }
    s
}
