//! Automatic synchronisation of unsynchronised cameras (paper §3.2.1 "Multi-view triplets"): for
//! each camera pair, every offset in [−2W, 2W] is scored by the number of geometrically consistent
//! tracklet matches; pairwise offsets are combined by robust least squares over the camera graph
//! (rejecting pairs that break cycle consistency); the matched tracklet pairs are kept as the
//! multi-view positives and must-links of the later stages.

mod duplicates;
mod evidence;
mod scan;
mod solve;
mod synchronise;
mod transfer;

pub use duplicates::duplicated_cameras;
pub use evidence::{
    matches, pair_evidence, pair_residuals, visit_pairs, CameraView, EvidenceParams, PairCounts, PairLines,
};
pub use scan::{hypothesis_near, scan_pair, scan_pair_uncalibrated, PairScan};
pub use solve::{solve_offsets, PairOffset};
pub use synchronise::synchronise;
pub use transfer::{triple_evidence, verify_triples, PairHypothesis, TransferCounts, Verdict};

use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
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
    /// The most footage (s) the offset evidence compares: a longer take is compared in
    /// [`SCAN_WINDOWS`] windows spread evenly over it, which fix the offsets as the whole take
    /// does (minutes of people agreeing at one offset) while the stage's time stays flat in the
    /// take's length — every pair's scan compares every frame at every offset tried.
    pub scan_s: f64,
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
            scan_s: 240.0,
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
    /// Standard error of `offset` (frames), where the scan measured one.
    #[serde(default)]
    pub precision: Option<f64>,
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

/// How many windows a take longer than [`SyncParams::scan_s`] is compared in.
pub const SCAN_WINDOWS: usize = 4;

/// The reference frames the offset evidence compares, `[lo, hi)`: `None` (all) for a take of at
/// most `scan_s`, else [`SCAN_WINDOWS`] equal windows totalling `scan_s`, centred on equal parts of
/// the take (`frames` long, in reference frames).
pub fn scan_windows(frames: f64, fps: f64, scan_s: f64) -> Option<Vec<(f64, f64)>> {
    let budget = scan_s * fps;
    if frames <= budget || budget <= 0.0 {
        return None;
    }
    let (k, len) = (SCAN_WINDOWS as f64, budget / SCAN_WINDOWS as f64);
    Some(
        (0..SCAN_WINDOWS)
            .map(|i| {
                let centre = (i as f64 + 0.5) * frames / k;
                (centre - 0.5 * len, centre + 0.5 * len)
            })
            .collect(),
    )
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

/// First and last frame of a tracklet.
pub fn span_of(t: &Tracklet) -> (usize, usize) {
    (t.members.first().map_or(0, |m| m.0), t.members.last().map_or(0, |m| m.0))
}
