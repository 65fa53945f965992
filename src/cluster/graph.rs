//! The signed tracklet graph of a synced scene: for every pair of tracklets in two cameras that
//! co-occur, the frames where their keypoints agree with the epipolar geometry count for, the
//! frames where they disagree count against (two people can line up for a moment; one person
//! cannot disagree with itself for long). Where three or more calibrated cameras can confirm a
//! point, agreement that each moment's multi-view matching (`matching`) undoes counts against.

use super::matching::{det, Det};
use crate::geometry::{undistort_track, UndistortedTrack};
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use crate::sync::{pair_evidence, CameraView, EvidenceParams, PairCounts, PairLines};
use rayon::prelude::*;
use std::collections::HashMap;

#[derive(Debug, Clone, serde::Serialize)]
pub struct GraphParams {
    /// Epipolar agreement threshold in px at 960 px width.
    pub tau_px: f64,
    pub min_joints: usize,
    pub joint_frac: f64,
    /// Weight of a disagreeing frame against an agreeing one.
    pub disagree_weight: f64,
    /// The epipolar geometry sync estimated from the keypoints for camera pairs (a < b) that are
    /// not both calibrated (`sync.json`'s `fundamental`): with it, uncalibrated synced cameras
    /// take part like calibrated ones. (Not serialised: it is sync's output, which the stage's
    /// inputs already name.)
    #[serde(skip)]
    pub fundamental: std::collections::BTreeMap<(usize, usize), nalgebra::Matrix3<f64>>,
}

impl Default for GraphParams {
    fn default() -> Self {
        GraphParams {
            tau_px: 8.0,
            min_joints: 5,
            joint_frac: 0.7,
            disagree_weight: 2.0,
            fundamental: Default::default(),
        }
    }
}

/// Edges between tracklets (indices into the scene's tracklet list) with signed weights.
pub type SignedEdges = HashMap<(usize, usize), f64>;

/// Builds the signed graph; cameras whose offset is unknown take no part.
pub fn multiview_edges(scene: &Scene, tracklets: &[Tracklet], p: &GraphParams) -> SignedEdges {
    let n = scene.cameras.len();
    // global tracklet index of each (camera, frame, detection)
    let mut index: Vec<Vec<Vec<usize>>> =
        scene.poses.iter().map(|t| t.frames.iter().map(|d| vec![usize::MAX; d.len()]).collect()).collect();
    for (k, t) in tracklets.iter().enumerate() {
        for &(f, d) in &t.members {
            index[t.camera][f][d] = k;
        }
    }
    let spans: Vec<(usize, usize)> = tracklets.iter().map(crate::sync::span_of).collect();
    let points: Vec<UndistortedTrack> =
        (0..n).into_par_iter().map(|c| undistort_track(&scene.cameras[c], &scene.poses[c], 0.3)).collect();
    let views: Vec<CameraView> = (0..n)
        .map(|c| CameraView {
            camera: &scene.cameras[c],
            points: &points[c],
            tracklet_of: &index[c],
            spans: &spans,
            rate: scene.timeline.fps[c] / scene.timeline.reference_fps,
        })
        .collect();
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|a| ((a + 1)..n).map(move |b| (a, b)))
        .filter(|&(a, b)| scene.timeline.offsets[a].is_some() && scene.timeline.offsets[b].is_some())
        .filter(|&(a, b)| {
            (scene.cameras[a].calibrated && scene.cameras[b].calibrated) || p.fundamental.contains_key(&(a, b))
        })
        .collect();
    // (an uncalibrated camera without footage has no known size: its pixels are taken at 960 wide)
    let width = |c: usize| if scene.cameras[c].width > 0 { scene.cameras[c].width as f64 } else { 960.0 };
    // three calibrated views fix a point where two fix only a line: with three or more, two
    // calibrated views' agreeing detections that each moment's multi-view matching (`matching`)
    // gives to two different people count as a disagreement
    let calibrated: Vec<usize> =
        (0..n).filter(|&c| scene.cameras[c].calibrated && scene.timeline.offsets[c].is_some()).collect();
    // (every joint with its mirror image: a left/right swap is the same person)
    let body = scene.layout.map(|l| {
        let spec = l.spec();
        let mirror =
            |j: usize| spec.mirror_joints.iter().find_map(|&(a, b)| (a == j).then_some(b).or((b == j).then_some(a)));
        (0..l.joint_count()).map(|j| (j, mirror(j).unwrap_or(j))).collect::<Vec<_>>()
    });
    #[allow(clippy::type_complexity)]
    let parts: Vec<(Vec<((usize, usize), f64)>, Vec<(Det, Det)>)> = pairs
        .par_iter()
        .map(|&(a, b)| {
            let w = (scene.timeline.offsets[b].unwrap() - scene.timeline.offsets[a].unwrap()).round() as i64;
            let tau = p.tau_px * width(a).max(width(b)) / 960.0;
            let ep =
                EvidenceParams { tau, min_joints: p.min_joints, joint_frac: p.joint_frac, stride: 1, allowed: None };
            let corroborate =
                calibrated.len() >= 3 && body.is_some() && scene.cameras[a].calibrated && scene.cameras[b].calibrated;
            let estimated =
                match (scene.cameras[a].calibrated && scene.cameras[b].calibrated, p.fundamental.get(&(a, b))) {
                    (false, Some(f)) => Some(PairLines::with_fundamental(&views[a], &views[b], f)),
                    _ => None,
                };
            let mut agreeing = Vec::new();
            let counts = if corroborate {
                // the agreeing detection pairs are also for the moments' matching to judge
                let mut counts = PairCounts::new();
                crate::sync::visit_pairs(&views[a], &views[b], w, &ep, None, |(fa, i), ta, (fb, j), tb, ok| {
                    let e = counts.entry((ta, tb)).or_default();
                    e.0 += 1;
                    if ok {
                        e.1 += 1;
                        agreeing.push((det(a, fa, i), det(b, fb, j)));
                    }
                });
                counts
            } else {
                pair_evidence(&views[a], &views[b], w, &ep, estimated.as_ref(), true)
            };
            let part = counts
                .into_iter()
                .map(|((ta, tb), (seen, agree))| {
                    let (lo, hi) = (ta.min(tb), ta.max(tb));
                    ((lo, hi), agree as f64 - p.disagree_weight * (seen - agree) as f64)
                })
                .collect();
            (part, agreeing)
        })
        .collect();
    let mut edges: SignedEdges = HashMap::new();
    let mut agreeing = Vec::new();
    for (part, agree) in parts {
        edges.extend(part);
        agreeing.extend(agree);
    }
    if let Some(body) = body.filter(|_| !agreeing.is_empty()) {
        let apart = super::matching::apart(scene, &body, &index, agreeing, 1.0 + p.disagree_weight);
        for (k, w) in apart {
            *edges.entry(k).or_default() += w;
        }
    }
    edges
}
