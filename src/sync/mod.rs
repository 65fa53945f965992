//! Automatic synchronisation of unsynchronised cameras (paper §3.2.1 "Multi-view triplets"): for
//! each camera pair, every offset in [−2W, 2W] is scored by the number of geometrically consistent
//! tracklet matches; pairwise offsets are combined by robust least squares over the camera graph
//! (rejecting pairs that break cycle consistency); the matched tracklet pairs are kept as the
//! multi-view positives and must-links of the later stages.

mod duplicates;
mod evidence;
mod scan;
mod solve;
mod transfer;

pub use duplicates::duplicated_cameras;
pub use evidence::{matches, pair_evidence, pair_residual, CameraView, EvidenceParams, PairCounts, PairLines};
pub use scan::{hypothesis_near, scan_pair, scan_pair_uncalibrated, PairScan};
pub use solve::{solve_offsets, PairOffset};
pub use transfer::{triple_evidence, verify_triples, PairHypothesis, TransferCounts, Verdict};

use crate::geometry::{undistort_track, UndistortedTrack};
use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Serialize)]
pub struct SyncParams {
    /// Search half-window W in frames (offsets in [−2W, 2W]); default 2 × fps.
    pub window: Option<i64>,
    /// Epipolar agreement threshold in px at 960 px image width (scaled with the image).
    pub tau_px: f64,
    /// The same for uncalibrated pairs, whose F is estimated from the keypoints themselves: it is
    /// not loosened by the [`FALLBACKS`] (a loose band lets a wrong F "explain" anyone).
    pub keypoint_tau_px: f64,
    pub min_joints: usize,
    pub joint_frac: f64,
    pub stride: usize,
    /// A tracklet pair is a match when compared in ≥ this many frames …
    pub min_pair_frames: u32,
    /// … and consistent in this share of them.
    pub match_frac: f64,
    /// A pair's best offset must beat the best one ≥ 3 frames away by this ratio.
    pub peak_ratio: f64,
    /// Minimum score (consistent frames of matched tracklets) of a usable pair.
    pub min_score: f64,
    /// Offsets set by hand (the edit log's `offset` edits): camera → (reference, o_camera −
    /// o_reference, or `None` for "not synchronised"). They override what the footage says.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub hand: std::collections::BTreeMap<String, (String, Option<f64>)>,
}

impl Default for SyncParams {
    fn default() -> Self {
        SyncParams {
            window: None,
            tau_px: 8.0,
            keypoint_tau_px: 8.0,
            min_joints: 6,
            joint_frac: 0.75,
            stride: 2,
            min_pair_frames: 3,
            match_frac: 0.6,
            peak_ratio: 1.5,
            min_score: 12.0,
            hand: Default::default(),
        }
    }
}

/// Tracklets matched across two cameras at the final offsets.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct TrackletMatch {
    pub camera_a: String,
    pub tracklet_a: usize,
    pub camera_b: String,
    pub tracklet_b: usize,
    /// Frames where they agreed.
    pub frames: u32,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct PairReport {
    pub cameras: [String; 2],
    /// o_b − o_a in reference frames, `None` when the pair gave no reliable peak.
    pub offset: Option<f64>,
    pub score: f64,
    pub runner_up: f64,
    pub used: bool,
    /// Offset placed by testing the pair at the offset the other cameras predict for it (its own
    /// scan had no clear peak).
    #[serde(default)]
    pub confirmed: bool,
    /// Uncalibrated pairs: how many camera triples verified the offset by epipolar transfer
    /// (`sync::transfer`); an uncalibrated pair is used only when some triple did.
    #[serde(default)]
    pub triples: u32,
}

/// `sync.json`.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct SyncResult {
    pub offsets: std::collections::BTreeMap<String, Option<f64>>,
    pub confidence: std::collections::BTreeMap<String, f64>,
    pub pairs: Vec<PairReport>,
    pub matches: Vec<TrackletMatch>,
    /// Per camera pair, row-major F: from the calibration of static cameras, or estimated from the
    /// keypoints of uncalibrated ones; `null` for moving cameras (F changes with the frame).
    pub fundamental: std::collections::BTreeMap<String, Option<[f64; 9]>>,
    pub messages: Vec<String>,
    /// The epipolar agreement the offsets were found with: (τ px at 960 px, share of joints) — how
    /// noisy the calibration is, which clustering's multi-view evidence takes over.
    #[serde(default)]
    pub agreement: Option<(f64, f64)>,
    /// Per camera left without an offset: why (no detections, no reliable pair, no cycle to verify
    /// an uncalibrated camera's offset, pairs that disagree with the rest).
    #[serde(default)]
    pub unsynchronised: std::collections::BTreeMap<String, String>,
}

impl SyncResult {
    /// The multi-view tracklet matches as pairs of indices into `tracklets` (`names`: the scene's
    /// camera names; matches naming a camera or tracklet not there are left out).
    pub fn tracklet_links(&self, names: &[String], tracklets: &[Tracklet]) -> Vec<(usize, usize)> {
        self.weighted_links(names, tracklets).into_iter().map(|(a, b, _)| (a, b)).collect()
    }

    /// [`Self::tracklet_links`] with the frames each pair agreed in.
    pub fn weighted_links(&self, names: &[String], tracklets: &[Tracklet]) -> Vec<(usize, usize, u32)> {
        let index: std::collections::HashMap<(usize, usize), usize> =
            tracklets.iter().enumerate().map(|(k, t)| ((t.camera, t.id), k)).collect();
        let find = |camera: &str, id: usize| index.get(&(names.iter().position(|n| n == camera)?, id)).copied();
        self.matches
            .iter()
            .filter_map(|m| Some((find(&m.camera_a, m.tracklet_a)?, find(&m.camera_b, m.tracklet_b)?, m.frames)))
            .collect()
    }

    /// The pairs' F by camera indices (`names`: the scene's camera names), x_bᵀ F x_a = 0 for the
    /// pair (a, b), a < b; pairs without one (moving cameras, no estimate) are left out.
    pub fn fundamentals(&self, names: &[String]) -> std::collections::BTreeMap<(usize, usize), nalgebra::Matrix3<f64>> {
        let mut out = std::collections::BTreeMap::new();
        for (a, na) in names.iter().enumerate() {
            for (b, nb) in names.iter().enumerate().skip(a + 1) {
                if let Some(Some(f)) = self.fundamental.get(&format!("{na}-{nb}")) {
                    out.insert((a, b), nalgebra::Matrix3::from_row_slice(f));
                }
            }
        }
        out
    }
}

/// Per camera: `[frame][detection]` → index of its tracklet in `tracklets` of that camera.
fn tracklet_index(scene: &Scene, cam: usize, tracklets: &[&Tracklet]) -> Vec<Vec<usize>> {
    let mut idx: Vec<Vec<usize>> = scene.poses[cam].frames.iter().map(|d| vec![usize::MAX; d.len()]).collect();
    for (k, t) in tracklets.iter().enumerate() {
        for &(f, d) in &t.members {
            idx[f][d] = k;
        }
    }
    idx
}

/// Looser agreement thresholds tried, in order, when the default one leaves cameras unaligned:
/// (τ multiplier, share of joints). A real calibration's epipolar error can exceed τ = 8 px at 960
/// (the Pose2Sim demo's Qualisys calibration with MoveNet keypoints reprojects at ~13 px median):
/// then no tracklet pair agrees at any offset and the cameras stay unknown.
pub const FALLBACKS: [(f64, f64); 2] = [(2.0, 0.6), (4.0, 0.6)];

/// [`synchronise`] with the default thresholds, then — while some cameras stay unaligned — with
/// looser ones; the result aligning the most cameras wins (the tighter one on ties), and its
/// messages say which threshold it took.
pub fn synchronise_robust(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &SyncParams,
    job: &Job,
) -> Result<SyncResult, Cancelled> {
    let aligned = |r: &SyncResult| r.offsets.values().filter(|o| o.is_some()).count();
    let mut best = synchronise(scene, tracklets, descriptors, p, job)?;
    let n = scene.cameras.len();
    let calibrated_pairs = scene.cameras.iter().filter(|c| c.calibrated).count() >= 2;
    for (k, frac) in FALLBACKS {
        if aligned(&best) == n || !calibrated_pairs {
            break;
        }
        let loose = SyncParams { tau_px: p.tau_px * k, joint_frac: frac, ..p.clone() };
        let mut r = synchronise(scene, tracklets, descriptors, &loose, job)?;
        if aligned(&r) > aligned(&best) {
            r.messages.insert(
                0,
                format!(
                    "aligned with a looser epipolar threshold ({:.0} px at 960 px, {:.0} % of joints): \
                     at {:.0} px only {} of {n} cameras aligned — the calibration is noisier than that",
                    loose.tau_px,
                    100.0 * frac,
                    p.tau_px,
                    aligned(&best)
                ),
            );
            best = r;
        }
    }
    Ok(best)
}

/// `descriptors` (when the scene has them) gate the candidate tracklet pairs: median-like mean
/// cosine ≥ 0.5 and within 0.7 of the best candidate's (paper §3.2.1).
pub fn synchronise(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &SyncParams,
    job: &Job,
) -> Result<SyncResult, Cancelled> {
    let n = scene.cameras.len();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let mut messages = Vec::new();
    let per_cam: Vec<Vec<&Tracklet>> = (0..n).map(|c| tracklets.iter().filter(|t| t.camera == c).collect()).collect();
    let points: Vec<UndistortedTrack> =
        (0..n).into_par_iter().map(|c| undistort_track(&scene.cameras[c], &scene.poses[c], 0.3)).collect();
    let index: Vec<Vec<Vec<usize>>> = (0..n).map(|c| tracklet_index(scene, c, &per_cam[c])).collect();
    let spans: Vec<Vec<(usize, usize)>> = per_cam.iter().map(|ts| ts.iter().map(|t| span_of(t)).collect()).collect();
    let views: Vec<CameraView> = (0..n)
        .map(|c| CameraView {
            camera: &scene.cameras[c],
            points: &points[c],
            tracklet_of: &index[c],
            spans: &spans[c],
            rate: scene.timeline.fps[c] / scene.timeline.reference_fps,
        })
        .collect();
    let fps = scene.timeline.reference_fps;
    let window = p.window.unwrap_or((2.0 * fps).round() as i64);
    for c in 0..n {
        if scene.poses[c].detection_count() == 0 {
            messages.push(format!("{}: no detections, its offset stays unknown", names[c]));
        }
        if !scene.cameras[c].calibrated && scene.cameras[c].is_moving() {
            messages.push(format!(
                "{}: uncalibrated and moving: F changes every frame and cannot be estimated; its offset stays unknown",
                names[c]
            ));
        }
    }
    let duplicates = duplicated_cameras(&scene.poses);
    for &(d, o, shift) in &duplicates {
        messages.push(format!(
            "{}: its detections are {}'s (shifted by {shift} frames) — the same footage under two names? \
             A copy is not a second view: left unsynchronised",
            names[d], names[o]
        ));
    }
    let duplicate = |c: usize| duplicates.iter().find(|x| x.0 == c);
    let usable = |c: usize| {
        scene.poses[c].detection_count() > 0
            && (scene.cameras[c].calibrated || !scene.cameras[c].is_moving())
            && duplicate(c).is_none()
    };
    let pairs: Vec<(usize, usize)> =
        (0..n).flat_map(|a| ((a + 1)..n).map(move |b| (a, b))).filter(|&(a, b)| usable(a) && usable(b)).collect();
    // (an uncalibrated camera without footage has no known size: take the reference width)
    let scale = |a: usize| if scene.cameras[a].width > 0 { scene.cameras[a].width as f64 / 960.0 } else { 1.0 };
    let tau = |a: usize| p.tau_px * scale(a);
    let keypoint_tau = |a: usize| p.keypoint_tau_px * scale(a);
    let gate = appearance_gate(&per_cam, descriptors);
    let allowed = |a: usize, b: usize| gate.as_ref().map(|g| pair_gate(&g[a], &g[b]));
    let done = std::sync::atomic::AtomicUsize::new(0);
    let scans: Vec<Option<(usize, usize, PairScan)>> = pairs
        .par_iter()
        .map(|&(a, b)| {
            if job.is_cancelled() {
                return None;
            }
            let calibrated = scene.cameras[a].calibrated && scene.cameras[b].calibrated;
            // the recordings' start times, when both files have them, centre the search (paper §3.2.1)
            let centre = match (scene.start_times[a], scene.start_times[b]) {
                (Some(sa), Some(sb)) => ((sb - sa) * fps).round() as i64,
                _ => 0,
            };
            let gate = allowed(a, b);
            let scan = if calibrated {
                scan_pair(&views[a], &views[b], centre, window, tau(a).max(tau(b)), p, gate.as_deref())
            } else {
                let tau = keypoint_tau(a).max(keypoint_tau(b));
                scan_pair_uncalibrated(&views[a], &views[b], centre, window, tau, p, gate.as_deref())
            };
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            job.progress(0.9 * k as f64 / pairs.len() as f64, &format!("scanned {k}/{} camera pairs", pairs.len()));
            Some((a, b, scan))
        })
        .collect();
    job.check()?;
    let mut fixed_estimates = Vec::new();
    let mut reports = Vec::new();
    let mut estimated_f: std::collections::HashMap<(usize, usize), nalgebra::Matrix3<f64>> = Default::default();
    let mut hypotheses: std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>> = Default::default();
    for (a, b, scan) in scans.into_iter().flatten() {
        if let Some(f) = scan.fundamental {
            estimated_f.insert((a, b), f);
        }
        if !scan.alternatives.is_empty() {
            hypotheses.insert((a, b), scan.alternatives);
        }
        if let Some(o) = scan.offset {
            let reliability = (1.0 - scan.runner_up / scan.score).clamp(0.0, 0.95);
            let weight = 1.0 / scan.precision.unwrap_or(CALIBRATED_PRECISION).powi(2);
            fixed_estimates.push(PairOffset { a, b, offset: o, weight, reliability });
        }
        reports.push(PairReport {
            cameras: [names[a].clone(), names[b].clone()],
            offset: scan.offset,
            score: scan.score,
            runner_up: scan.runner_up,
            used: false,
            confirmed: false,
            triples: 0,
        });
    }
    // an uncalibrated pair that a third camera can check is used only as the triples verify it
    // (each verified hypothesis of it an estimate); one no triple can reach keeps its own peak
    let key = |x: usize, y: usize| (x.min(y), x.max(y));
    let testable = |hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
                    a: usize,
                    b: usize| {
        (0..n).any(|c| c != a && c != b && hypotheses.contains_key(&key(a, c)) && hypotheses.contains_key(&key(b, c)))
    };
    fixed_estimates.retain(|e| !(hypotheses.contains_key(&(e.a, e.b)) && testable(&hypotheses, e.a, e.b)));
    let radius: Vec<f64> = (0..n).map(|c| 2.0 * keypoint_tau(c)).collect();
    let mut transferred = Default::default();
    let with_triples =
        |fixed: &[PairOffset],
         hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
         done: &mut std::collections::HashMap<transfer::Combination, [TransferCounts; 3]>| {
            let mut verdicts = verify_triples(&views, hypotheses, &radius, done);
            keep_best_of_each_lobe(&mut verdicts, hypotheses);
            let mut estimates = fixed.to_vec();
            for (&(a, b, k), v) in &verdicts {
                let h = &hypotheses[&(a, b)][k];
                let reliability = (1.0 - v.chance).clamp(0.0, 0.95);
                estimates.push(PairOffset { a, b, offset: h.offset, weight: 1.0 / h.precision.powi(2), reliability });
            }
            estimates.sort_by(|x, y| (x.a, x.b).cmp(&(y.a, y.b)).then(x.offset.total_cmp(&y.offset)));
            (estimates, verdicts)
        };
    job.progress(0.9, "checking uncalibrated offsets across camera triples");
    let (estimates, mut verdicts) = with_triples(&fixed_estimates, &hypotheses, &mut transferred);
    let mut solved = solve_offsets(n, &estimates, 1.0);
    // a second look where the triples could not yet decide: pairs are tested at the offsets that
    // the solution (and, for a camera not yet placed, each of its own pairs' hypotheses) predicts
    // for them — no search, so a peak too weak to stand out of its own curve is found — and what
    // is found there is used only once a camera triple verifies it
    for _round in 0..2 {
        let wanted = second_looks(n, &pairs, &solved, &hypotheses, &|c| usable(c) && !scene.cameras[c].calibrated);
        if wanted.is_empty() {
            break;
        }
        job.check()?;
        let found: Vec<(usize, usize, PairHypothesis)> = wanted
            .par_iter()
            .filter_map(|&(a, b, predicted)| {
                let tau = keypoint_tau(a).max(keypoint_tau(b));
                let gate = allowed(a, b);
                Some((a, b, hypothesis_near(&views[a], &views[b], predicted, 1, tau, gate.as_deref())?))
            })
            .collect();
        if found.is_empty() {
            break;
        }
        for (a, b, h) in found {
            if let Some(r) = reports.iter_mut().find(|r| r.cameras == [names[a].clone(), names[b].clone()]) {
                r.confirmed = true;
            }
            let hs = hypotheses.entry((a, b)).or_default();
            if hs.iter().all(|x| (x.offset - h.offset).abs() > 0.5) {
                hs.push(h);
            }
        }
        fixed_estimates.retain(|e| !(hypotheses.contains_key(&(e.a, e.b)) && testable(&hypotheses, e.a, e.b)));
        let (estimates, v) = with_triples(&fixed_estimates, &hypotheses, &mut transferred);
        verdicts = v;
        solved = solve_offsets(n, &estimates, 1.0);
    }
    // per uncalibrated pair, the hypothesis at the solved offsets: its F matches the tracklets
    // below, and the report says what was used and how many triples verified it
    for (&(a, b), hs) in &hypotheses {
        let Some(at) = solved.offsets[b].zip(solved.offsets[a]).map(|(ob, oa)| ob - oa) else { continue };
        let near = (0..hs.len())
            .filter(|&k| (hs[k].offset - at).abs() <= 1.5)
            .min_by(|&x, &y| (hs[x].offset - at).abs().total_cmp(&(hs[y].offset - at).abs()));
        match near {
            Some(k) => {
                estimated_f.insert((a, b), hs[k].f);
                if let Some(r) = reports.iter_mut().find(|r| r.cameras == [names[a].clone(), names[b].clone()]) {
                    r.triples = verdicts.get(&(a, b, k)).map_or(0, |v| v.triples);
                    if r.triples > 0 {
                        r.offset = Some(hs[k].offset);
                    }
                }
            }
            None => {
                estimated_f.remove(&(a, b));
            }
        }
    }
    for r in reports.iter_mut() {
        let (a, b) = (
            names.iter().position(|x| *x == r.cameras[0]).unwrap(),
            names.iter().position(|x| *x == r.cameras[1]).unwrap(),
        );
        r.used = solved.inliers.iter().any(|&(x, y)| (x, y) == (a, b));
    }
    let mut unsynchronised = std::collections::BTreeMap::new();
    for c in 0..n {
        if solved.offsets[c].is_none() || solved.verified[c] || scene.cameras[c].calibrated {
            continue;
        }
        // an uncalibrated camera's pair estimated F and offset from the same keypoints: with no
        // cycle to check it against, a self-consistent wrong answer cannot be told from a right one
        solved.offsets[c] = None;
        solved.confidence[c] = 0.0;
        unsynchronised.insert(
            names[c].clone(),
            "uncalibrated, and a single camera pair links it to the synchronised cameras: no cycle of cameras \
             confirms that pair's offset"
                .to_string(),
        );
    }
    if let Some(root) = solved.root {
        if n > 1 && solved.offsets.iter().filter(|o| o.is_some()).count() == 1 {
            solved.offsets[root] = None;
            solved.confidence[root] = 0.0;
        }
    }
    for c in 0..n {
        if solved.offsets[c].is_some() || unsynchronised.contains_key(&names[c]) {
            continue;
        }
        let why = if let Some(&(_, o, shift)) = duplicate(c) {
            format!("the same detections as {} (shifted by {shift} frames): duplicated footage", names[o])
        } else if scene.poses[c].detection_count() == 0 {
            "no detections".to_string()
        } else if !usable(c) {
            "uncalibrated and moving: F changes every frame and cannot be estimated".to_string()
        } else if !scene.cameras[c].calibrated && hypotheses.keys().any(|&(a, b)| a == c || b == c) {
            "no camera triple verified an offset of its pairs: transferred into a third camera, the people its \
             pairs match did not land where the offsets put them (too few shared people, or no clear offset)"
                .to_string()
        } else if reports.iter().any(|r| r.cameras.contains(&names[c]) && r.offset.is_some()) {
            "its camera pairs disagree with the offsets the other cameras agree on".to_string()
        } else {
            "no camera pair aligned it reliably (views may not overlap, or too little motion)".to_string()
        };
        unsynchronised.insert(names[c].clone(), why);
    }
    for (c, why) in &unsynchronised {
        if usable(names.iter().position(|x| x == c).unwrap()) {
            messages.push(format!("{c}: unsynchronised — {why}"));
        }
    }
    apply_hand_offsets(&p.hand, &names, &mut solved, &mut unsynchronised, &mut messages);
    // the matched tracklets at the final offsets: multi-view positives and must-links
    job.progress(0.92, "matching tracklets at the found offsets");
    let known: Vec<(usize, usize)> =
        pairs.iter().copied().filter(|&(a, b)| solved.offsets[a].is_some() && solved.offsets[b].is_some()).collect();
    let found: Vec<Vec<TrackletMatch>> = known
        .par_iter()
        .map(|&(a, b)| {
            let w = (solved.offsets[b].unwrap() - solved.offsets[a].unwrap()).round() as i64;
            let ep = EvidenceParams {
                tau: if estimated_f.contains_key(&(a, b)) {
                    keypoint_tau(a).max(keypoint_tau(b))
                } else {
                    tau(a).max(tau(b))
                },
                min_joints: p.min_joints,
                joint_frac: p.joint_frac,
                stride: 1,
                allowed: None,
            };
            let gate = allowed(a, b);
            let ep = EvidenceParams { allowed: gate.as_deref(), ..ep };
            let cache = match estimated_f.get(&(a, b)) {
                Some(f) => Some(evidence::PairLines::with_fundamental(&views[a], &views[b], f)),
                None if scene.cameras[a].calibrated && scene.cameras[b].calibrated => {
                    evidence::PairLines::new(&views[a], &views[b])
                }
                None => return Vec::new(), // uncalibrated without an estimate: nothing to match with
            };
            let counts = pair_evidence(&views[a], &views[b], w, &ep, cache.as_ref(), false);
            matches(&counts, 2 * p.min_pair_frames, p.match_frac)
                .into_iter()
                .map(|(ta, tb, frames)| TrackletMatch {
                    camera_a: names[a].clone(),
                    tracklet_a: per_cam[a][ta].id,
                    camera_b: names[b].clone(),
                    tracklet_b: per_cam[b][tb].id,
                    frames,
                })
                .collect()
        })
        .collect();
    let mut fundamental = std::collections::BTreeMap::new();
    for &(a, b) in &pairs {
        let (ca, cb) = (&scene.cameras[a], &scene.cameras[b]);
        let derived = (ca.calibrated && cb.calibrated && !ca.is_moving() && !cb.is_moving())
            .then(|| crate::geometry::fundamental_from_poses(&ca.k, ca.pose(0), &cb.k, cb.pose(0)));
        let f = derived.or_else(|| estimated_f.get(&(a, b)).copied()).map(|f| {
            let mut v = [0.0; 9];
            for (i, x) in v.iter_mut().enumerate() {
                *x = f[(i / 3, i % 3)];
            }
            v
        });
        fundamental.insert(format!("{}-{}", names[a], names[b]), f);
    }
    job.progress(1.0, "done");
    Ok(SyncResult {
        offsets: names
            .iter()
            .cloned()
            .zip(solved.offsets.iter().map(|o| o.map(|v| (v * 100.0).round() / 100.0)))
            .collect(),
        confidence: names.iter().cloned().zip(solved.confidence.iter().copied()).collect(),
        pairs: reports,
        matches: found.into_iter().flatten().collect(),
        fundamental,
        messages,
        agreement: Some((p.tau_px, p.joint_frac)),
        unsynchronised,
    })
}

/// Verified hypotheses of one pair within this many frames of each other are one lobe of its curve
/// placed twice (a wrong placement a frame or two off transfers almost as well as the right one).
const SAME_LOBE: f64 = 4.0;

/// Of the verified hypotheses of each pair that lie in one lobe, only the one whose transfer was the
/// least likely by chance stays (more triples breaking ties).
fn keep_best_of_each_lobe(
    verdicts: &mut std::collections::HashMap<(usize, usize, usize), Verdict>,
    hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
) {
    let better = |x: &Verdict, y: &Verdict| x.chance < y.chance || (x.chance == y.chance && x.triples > y.triples);
    let keys: Vec<(usize, usize, usize)> = verdicts.keys().copied().collect();
    let beaten: Vec<(usize, usize, usize)> = keys
        .iter()
        .copied()
        .filter(|&(a, b, k)| {
            let (h, v) = (&hypotheses[&(a, b)][k], &verdicts[&(a, b, k)]);
            keys.iter().any(|&(x, y, j)| {
                (x, y) == (a, b)
                    && j != k
                    && (hypotheses[&(a, b)][j].offset - h.offset).abs() <= SAME_LOBE
                    && (better(&verdicts[&(a, b, j)], v) || (verdicts[&(a, b, j)] == *v && j < k))
            })
        })
        .collect();
    for k in beaten {
        verdicts.remove(&k);
    }
}

/// The most second looks one round takes (each costs about three offsets of a pair's scan).
const SECOND_LOOKS: usize = 48;

/// The (pair, predicted o_b − o_a) worth a second look: pairs between placed cameras, one of them
/// not yet verified, that have no hypothesis at the solved offsets; and, for each uncalibrated
/// camera c not placed, every offset its hypotheses with a placed camera a give it — then c's pair
/// with each other placed camera b, and (a, b), are looked at where that offset puts them, so that
/// the triple (a, b, c) can be tested. Highest lobes first, at most [`SECOND_LOOKS`].
fn second_looks(
    n: usize,
    pairs: &[(usize, usize)],
    solved: &solve::Solved,
    hypotheses: &std::collections::BTreeMap<(usize, usize), Vec<PairHypothesis>>,
    placeable: &dyn Fn(usize) -> bool,
) -> Vec<(usize, usize, f64)> {
    let key = |x: usize, y: usize| (x.min(y), x.max(y));
    let lacks = |a: usize, b: usize, predicted: f64| {
        hypotheses.get(&(a, b)).is_none_or(|hs| hs.iter().all(|h| (h.offset - predicted).abs() > 1.5))
    };
    let o = &solved.offsets;
    let mut wanted: Vec<(usize, usize, usize, f64)> = Vec::new(); // (rank, a, b, predicted)
    let mut want = |rank: usize, a: usize, b: usize, predicted: f64| {
        if pairs.contains(&(a, b)) && lacks(a, b, predicted) {
            wanted.push((rank, a, b, predicted));
        }
    };
    for &(a, b) in pairs {
        if let (Some(oa), Some(ob)) = (o[a], o[b]) {
            if (placeable(a) || placeable(b)) && (!solved.verified[a] || !solved.verified[b]) {
                want(0, a, b, ob - oa);
            }
        }
    }
    for c in (0..n).filter(|&c| o[c].is_none() && placeable(c)) {
        for a in (0..n).filter(|&a| o[a].is_some()) {
            let Some(hs) = hypotheses.get(&key(a, c)) else { continue };
            for (rank, h) in hs.iter().enumerate() {
                // o_c − o_a, whichever way round the pair is stored
                let oc = o[a].unwrap() + if a < c { h.offset } else { -h.offset };
                for b in (0..n).filter(|&b| b != a && o[b].is_some()) {
                    let (x, y) = key(b, c);
                    want(rank + 1, x, y, if x == b { oc - o[b].unwrap() } else { o[b].unwrap() - oc });
                    let (x, y) = key(a, b);
                    want(rank + 1, x, y, o[y].unwrap() - o[x].unwrap());
                }
            }
        }
    }
    wanted.sort_by(|x, y| x.0.cmp(&y.0).then((x.1, x.2).cmp(&(y.1, y.2))).then(x.3.total_cmp(&y.3)));
    let mut out: Vec<(usize, usize, f64)> = Vec::new();
    for (_, a, b, p) in wanted {
        if out.len() < SECOND_LOOKS && !out.iter().any(|x| (x.0, x.1) == (a, b) && (x.2 - p).abs() <= 1.5) {
            out.push((a, b, p));
        }
    }
    out
}

/// The offsets a person set: each replaces the automatic one (confidence 1), relative to its
/// reference camera; a reference that has no offset becomes the timeline's origin when no camera
/// has one yet, and otherwise the edit waits (said in the messages) until the reference is placed.
fn apply_hand_offsets(
    hand: &std::collections::BTreeMap<String, (String, Option<f64>)>,
    names: &[String],
    solved: &mut solve::Solved,
    unsynchronised: &mut std::collections::BTreeMap<String, String>,
    messages: &mut Vec<String>,
) {
    let index = |n: &str| names.iter().position(|x| x == n);
    // references first placed by other hand offsets: a few passes settle chains of them
    for _ in 0..names.len().max(1) {
        let mut changed = false;
        for (camera, (reference, offset)) in hand {
            let (Some(c), Some(r)) = (index(camera), index(reference)) else { continue };
            let target = match offset {
                None => None,
                Some(o) => {
                    if solved.offsets[r].is_none() && solved.offsets.iter().all(Option::is_none) {
                        solved.offsets[r] = Some(0.0);
                        solved.confidence[r] = 1.0;
                        unsynchronised.remove(reference);
                    }
                    match solved.offsets[r] {
                        Some(base) => Some(base + o),
                        None => continue,
                    }
                }
            };
            if solved.offsets[c] != target {
                solved.offsets[c] = target;
                solved.confidence[c] = if target.is_some() { 1.0 } else { 0.0 };
                changed = true;
            }
            if target.is_some() {
                unsynchronised.remove(camera);
            } else {
                unsynchronised.insert(camera.clone(), "set as not synchronised by hand".into());
            }
        }
        if !changed {
            break;
        }
    }
    for (camera, (reference, offset)) in hand {
        match (index(camera), index(reference), offset) {
            (None, _, _) | (_, None, _) => messages.push(format!(
                "an offset set by hand names a camera this scene does not have ({camera} relative to {reference}): ignored"
            )),
            (Some(c), Some(_), Some(o)) if solved.offsets[c].is_some() => {
                messages.push(format!("{camera}: offset set by hand ({o:+.2} frames after {reference})"))
            }
            (Some(_), Some(_), Some(_)) => messages.push(format!(
                "{camera}: the offset set by hand is relative to {reference}, which is not synchronised: not applied"
            )),
            (Some(_), Some(_), None) => messages.push(format!("{camera}: set as not synchronised by hand")),
        }
    }
}

/// Standard error (frames) taken for a calibrated pair's offset: its scan places the peak by a
/// parabola through a residual that the given F makes sharp (a tenth of a frame is what the
/// calibrated synthetic scenes reach: BENCHMARKS.md).
const CALIBRATED_PRECISION: f64 = 0.1;

/// First and last frame of a tracklet.
pub fn span_of(t: &Tracklet) -> (usize, usize) {
    (t.members.first().map_or(0, |m| m.0), t.members.last().map_or(0, |m| m.0))
}

/// Per camera, per tracklet: its mean unit descriptor (`None` without descriptors).
fn appearance_gate(
    per_cam: &[Vec<&Tracklet>],
    d: Option<&crate::descriptor::Descriptors>,
) -> Option<Vec<Vec<Option<Vec<f32>>>>> {
    let d = d.filter(|d| !d.index.is_empty())?;
    let row = d.lookup();
    Some(
        per_cam
            .iter()
            .enumerate()
            .map(|(c, ts)| ts.iter().map(|t| d.unit_mean(&row, t.members.iter().map(|&(f, k)| (c, f, k))).0).collect())
            .collect(),
    )
}

/// `[ta][tb]`: similarity ≥ 0.5 and ≥ 0.7 × the best candidate's for `ta`; tracklets without
/// descriptors are not gated.
fn pair_gate(a: &[Option<Vec<f32>>], b: &[Option<Vec<f32>>]) -> Vec<Vec<bool>> {
    a.iter()
        .map(|da| {
            let Some(da) = da else { return vec![true; b.len()] };
            let sims: Vec<Option<f32>> =
                b.iter().map(|db| db.as_ref().map(|db| da.iter().zip(db).map(|(x, y)| x * y).sum())).collect();
            let best = sims.iter().flatten().copied().fold(f32::MIN, f32::max);
            sims.iter().map(|s| s.is_none_or(|s| s >= 0.5 && s >= 0.7 * best)).collect()
        })
        .collect()
}
