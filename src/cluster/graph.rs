//! The signed tracklet graph of a synced scene: for every pair of tracklets in two cameras that
//! co-occur, the frames where their keypoints agree with the epipolar geometry count for, the
//! frames where they disagree count against (two people can line up for a moment; one person
//! cannot disagree with itself for long).

use crate::geometry::{undistort_track, UndistortedTrack};
use crate::io::truth_csv::Tracklet;
use crate::scene::Scene;
use crate::sync::{pair_evidence, CameraView, EvidenceParams, PairLines};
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
    let parts: Vec<Vec<((usize, usize), f64)>> = pairs
        .par_iter()
        .map(|&(a, b)| {
            let w = (scene.timeline.offsets[b].unwrap() - scene.timeline.offsets[a].unwrap()).round() as i64;
            let tau = p.tau_px * width(a).max(width(b)) / 960.0;
            let ep =
                EvidenceParams { tau, min_joints: p.min_joints, joint_frac: p.joint_frac, stride: 1, allowed: None };
            let estimated =
                match (scene.cameras[a].calibrated && scene.cameras[b].calibrated, p.fundamental.get(&(a, b))) {
                    (false, Some(f)) => Some(PairLines::with_fundamental(&views[a], &views[b], f)),
                    _ => None,
                };
            pair_evidence(&views[a], &views[b], w, &ep, estimated.as_ref(), true)
                .into_iter()
                .map(|((ta, tb), (seen, agree))| {
                    let (lo, hi) = (ta.min(tb), ta.max(tb));
                    ((lo, hi), agree as f64 - p.disagree_weight * (seen - agree) as f64)
                })
                .collect()
        })
        .collect();
    parts.into_iter().flatten().collect()
}
