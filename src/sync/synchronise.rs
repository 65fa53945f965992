//! [`synchronise`], step by step: the cameras as the evidence sees them ([`Tracks`], [`Rig`]),
//! what cannot be used and why, every usable pair's offset scan, the placement of the cameras
//! (pair offsets solved over the camera graph; uncalibrated pairs only as camera triples verify
//! them, with second looks where the triples could not yet decide), each uncalibrated pair's F at
//! the solved offsets, the reasons of the cameras left unsynchronised, the hand-set offsets, and
//! the tracklets matched at the final offsets.

use super::evidence::{self, matches, pair_evidence, CameraView, EvidenceParams};
use super::scan::{hypothesis_near, scan_pair, scan_pair_uncalibrated, PairScan};
use super::solve::{self, solve_offsets, PairOffset};
use super::transfer::{self, verify_triples, PairHypothesis, TransferCounts, Verdict};
use super::{duplicated_cameras, span_of, PairReport, SyncParams, SyncResult, TrackletMatch};
use crate::geometry::{undistort_frames, UndistortedTrack};
use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use rayon::prelude::*;
use std::collections::{BTreeMap, HashMap};

type Hypotheses = BTreeMap<(usize, usize), Vec<PairHypothesis>>;

/// `descriptors` (when the scene has them) gate the candidate tracklet pairs: median-like mean
/// cosine ≥ 0.5 and within 0.7 of the best candidate's (paper §3.2.1).
pub fn synchronise(
    scene: &Scene,
    tracklets: &[Tracklet],
    descriptors: Option<&crate::descriptor::Descriptors>,
    p: &SyncParams,
    job: &Job,
) -> Result<SyncResult, Cancelled> {
    let tracks = Tracks::new(scene, tracklets, p.scan_s);
    let rig = Rig::new(scene, p, &tracks, descriptors);
    let mut messages = rig.unusable_cameras();
    if let Some(w) = &tracks.windows {
        let fps = scene.timeline.reference_fps;
        let len = w.first().map_or(0.0, |(lo, hi)| (hi - lo) / fps);
        messages.push(format!(
            "a long take: offsets from {} windows of {len:.0} s spread over it (starting at {}), not every frame",
            w.len(),
            w.iter().map(|(lo, _)| format!("{:.0} s", lo / fps)).collect::<Vec<_>>().join(", ")
        ));
    }
    let scans = scan_pairs(&rig, job)?;
    job.check()?;
    let mut placement = Placement::from_scans(&rig, scans);
    job.progress(0.9, "checking uncalibrated offsets across camera triples");
    placement.place(&rig, job)?;
    placement.settle_hypotheses(&rig);
    let mut unsynchronised = placement.unsynchronised(&rig, &mut messages);
    let Placement { mut solved, estimated_f, reports, .. } = placement;
    apply_hand_offsets(&p.hand, &rig.names, &mut solved, &mut unsynchronised, &mut messages);
    job.progress(0.92, "matching tracklets at the found offsets");
    let matches = match_tracklets(&rig, &solved, &estimated_f);
    let fundamental = fundamentals(&rig, &estimated_f);
    job.progress(1.0, "done");
    Ok(SyncResult {
        offsets: rig
            .names
            .iter()
            .cloned()
            .zip(solved.offsets.iter().map(|o| o.map(|v| (v * 100.0).round() / 100.0)))
            .collect(),
        confidence: rig.names.iter().cloned().zip(solved.confidence.iter().copied()).collect(),
        pairs: reports,
        matches,
        fundamental,
        messages,
        agreement: Some((p.tau_px, p.joint_frac)),
        unsynchronised,
    })
}

/// Each camera's tracklets, undistorted keypoints, `[frame][detection]` → tracklet index and
/// tracklet spans: what the [`CameraView`]s borrow.
/// On a long take only the frames of the scan windows keep their detections (the rest look empty
/// to every step, so nothing is computed or held for them).
struct Tracks<'s> {
    per_cam: Vec<Vec<&'s Tracklet>>,
    points: Vec<UndistortedTrack>,
    index: Vec<Vec<Vec<usize>>>,
    spans: Vec<Vec<(usize, usize)>>,
    /// The reference frames compared, when not all (`super::scan_windows`).
    windows: Option<Vec<(f64, f64)>>,
}

impl<'s> Tracks<'s> {
    fn new(scene: &Scene, tracklets: &'s [Tracklet], scan_s: f64) -> Tracks<'s> {
        let n = scene.cameras.len();
        let per_cam: Vec<Vec<&Tracklet>> =
            (0..n).map(|c| tracklets.iter().filter(|t| t.camera == c).collect()).collect();
        let fps = scene.timeline.reference_fps;
        let rate = |c: usize| scene.timeline.fps[c] / fps;
        let take = (0..n).map(|c| scene.poses[c].frames.len() as f64 / rate(c)).fold(0.0, f64::max);
        let windows = super::scan_windows(take, fps, scan_s);
        let kept = |c: usize, f: usize| {
            windows.as_ref().is_none_or(|w| w.iter().any(|(lo, hi)| (lo * rate(c)..hi * rate(c)).contains(&(f as f64))))
        };
        let points: Vec<UndistortedTrack> = (0..n)
            .into_par_iter()
            .map(|c| undistort_frames(&scene.cameras[c], &scene.poses[c], 0.3, |f| kept(c, f)))
            .collect();
        let index = (0..n)
            .map(|c| {
                let mut idx = tracklet_index(scene, c, &per_cam[c]);
                idx.iter_mut().enumerate().filter(|(f, _)| !kept(c, *f)).for_each(|(_, d)| *d = Vec::new());
                idx
            })
            .collect();
        let spans = per_cam.iter().map(|ts| ts.iter().map(|t| span_of(t)).collect()).collect();
        Tracks { per_cam, points, index, spans, windows }
    }
}

/// What every step reads: the cameras as the evidence sees them, which can be used, the camera
/// pairs to scan, the thresholds scaled to each camera's image and the appearance gate.
struct Rig<'a> {
    scene: &'a Scene,
    p: &'a SyncParams,
    names: Vec<String>,
    per_cam: &'a [Vec<&'a Tracklet>],
    views: Vec<CameraView<'a>>,
    /// (copy, original, shift): footage under two names.
    duplicates: Vec<(usize, usize, i64)>,
    /// Usable camera pairs (a < b).
    pairs: Vec<(usize, usize)>,
    /// Per camera, per tracklet: its mean unit descriptor.
    gate: Option<Vec<Vec<Option<Vec<f32>>>>>,
}

impl<'a> Rig<'a> {
    fn new(
        scene: &'a Scene,
        p: &'a SyncParams,
        tracks: &'a Tracks<'a>,
        descriptors: Option<&crate::descriptor::Descriptors>,
    ) -> Rig<'a> {
        let n = scene.cameras.len();
        let views = (0..n)
            .map(|c| CameraView {
                camera: &scene.cameras[c],
                points: &tracks.points[c],
                tracklet_of: &tracks.index[c],
                spans: &tracks.spans[c],
                rate: scene.timeline.fps[c] / scene.timeline.reference_fps,
            })
            .collect();
        let mut rig = Rig {
            scene,
            p,
            names: scene.cameras.iter().map(|c| c.name.clone()).collect(),
            per_cam: &tracks.per_cam,
            views,
            duplicates: duplicated_cameras(&scene.poses),
            pairs: Vec::new(),
            gate: appearance_gate(&tracks.per_cam, descriptors),
        };
        rig.pairs = (0..n)
            .flat_map(|a| ((a + 1)..n).map(move |b| (a, b)))
            .filter(|&(a, b)| rig.usable(a) && rig.usable(b))
            .collect();
        rig
    }

    fn n(&self) -> usize {
        self.names.len()
    }

    fn duplicate(&self, c: usize) -> Option<&(usize, usize, i64)> {
        self.duplicates.iter().find(|x| x.0 == c)
    }

    /// Has detections, an F that can be had (calibrated, or static), and is not a copy.
    fn usable(&self, c: usize) -> bool {
        let cam = &self.scene.cameras[c];
        self.scene.poses[c].detection_count() > 0 && (cam.calibrated || !cam.is_moving()) && self.duplicate(c).is_none()
    }

    /// Image width over 960 px (an uncalibrated camera without footage has no known size: the
    /// reference width).
    fn scale(&self, a: usize) -> f64 {
        let w = self.scene.cameras[a].width;
        if w > 0 {
            w as f64 / 960.0
        } else {
            1.0
        }
    }

    fn tau(&self, a: usize) -> f64 {
        self.p.tau_px * self.scale(a)
    }

    fn keypoint_tau(&self, a: usize) -> f64 {
        self.p.keypoint_tau_px * self.scale(a)
    }

    fn allowed(&self, a: usize, b: usize) -> Option<Vec<Vec<bool>>> {
        self.gate.as_ref().map(|g| pair_gate(&g[a], &g[b]))
    }

    /// The messages for cameras that cannot take part: no detections, uncalibrated and moving,
    /// the same footage as another camera.
    fn unusable_cameras(&self) -> Vec<String> {
        let mut messages = Vec::new();
        for c in 0..self.n() {
            if self.scene.poses[c].detection_count() == 0 {
                messages.push(format!("{}: no detections, its offset stays unknown", self.names[c]));
            }
            if !self.scene.cameras[c].calibrated && self.scene.cameras[c].is_moving() {
                messages.push(format!(
                    "{}: uncalibrated and moving: F changes every frame and cannot be estimated; its offset stays unknown",
                    self.names[c]
                ));
            }
        }
        for &(d, o, shift) in &self.duplicates {
            messages.push(format!(
                "{}: its detections are {}'s (shifted by {shift} frames) — the same footage under two names? \
                 A copy is not a second view: left unsynchronised",
                self.names[d], self.names[o]
            ));
        }
        messages
    }
}

/// Every usable pair's offset scan, in parallel (calibrated pairs by their F, the others with F
/// estimated per offset hypothesis), centred on the recordings' start times where both have them.
fn scan_pairs(rig: &Rig, job: &Job) -> Result<Vec<(usize, usize, PairScan)>, Cancelled> {
    let (scene, p) = (rig.scene, rig.p);
    let fps = scene.timeline.reference_fps;
    let window = p.window.unwrap_or((2.0 * fps).round() as i64);
    let done = std::sync::atomic::AtomicUsize::new(0);
    let scans: Vec<Option<(usize, usize, PairScan)>> = rig
        .pairs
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
            let gate = rig.allowed(a, b);
            let (va, vb) = (&rig.views[a], &rig.views[b]);
            let scan = if calibrated {
                scan_pair(va, vb, centre, window, rig.tau(a).max(rig.tau(b)), p, gate.as_deref())
            } else {
                let tau = rig.keypoint_tau(a).max(rig.keypoint_tau(b));
                scan_pair_uncalibrated(va, vb, centre, window, tau, p, gate.as_deref())
            };
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            let total = rig.pairs.len();
            job.progress(0.9 * k as f64 / total as f64, &format!("scanned {k}/{total} camera pairs"));
            Some((a, b, scan))
        })
        .collect();
    job.check()?;
    Ok(scans.into_iter().flatten().collect())
}

/// The cameras' placement as it is worked out: the pair estimates, the uncalibrated pairs'
/// hypotheses and what the camera triples said of them, the solution, the pair reports.
struct Placement {
    /// Pair offsets used as they are (calibrated pairs; uncalibrated ones no triple can check).
    fixed_estimates: Vec<PairOffset>,
    reports: Vec<PairReport>,
    estimated_f: HashMap<(usize, usize), nalgebra::Matrix3<f64>>,
    hypotheses: Hypotheses,
    verdicts: HashMap<(usize, usize, usize), Verdict>,
    /// Epipolar transfers already computed (a triple's hypotheses are tested once).
    transferred: HashMap<transfer::Combination, [TransferCounts; 3]>,
    solved: solve::Solved,
}

fn key(x: usize, y: usize) -> (usize, usize) {
    (x.min(y), x.max(y))
}

/// Whether a third camera shares hypotheses with both a and b (so that triples can check (a, b)).
fn testable(n: usize, hypotheses: &Hypotheses, a: usize, b: usize) -> bool {
    (0..n).any(|c| c != a && c != b && hypotheses.contains_key(&key(a, c)) && hypotheses.contains_key(&key(b, c)))
}

impl Placement {
    fn from_scans(rig: &Rig, scans: Vec<(usize, usize, PairScan)>) -> Placement {
        let mut fixed_estimates = Vec::new();
        let mut reports = Vec::new();
        let mut estimated_f = HashMap::new();
        let mut hypotheses = Hypotheses::new();
        for (a, b, scan) in scans {
            if let Some(f) = scan.fundamental {
                estimated_f.insert((a, b), f);
            }
            if !scan.alternatives.is_empty() {
                hypotheses.insert((a, b), scan.alternatives);
            }
            if let Some(o) = scan.offset {
                let reliability = (1.0 - scan.runner_up / scan.score).clamp(0.0, 0.95);
                let weight = 1.0 / scan.precision.unwrap_or(CALIBRATED_PRECISION).powi(2);
                let evidence = if scan.fundamental.is_some() { weight } else { scan.score };
                fixed_estimates.push(PairOffset { a, b, offset: o, weight, reliability, evidence });
            }
            reports.push(PairReport {
                cameras: [rig.names[a].clone(), rig.names[b].clone()],
                offset: scan.offset,
                precision: scan.offset.and(scan.precision),
                score: scan.score,
                runner_up: scan.runner_up,
                used: false,
                confirmed: false,
                triples: 0,
            });
        }
        let mut placement = Placement {
            fixed_estimates,
            reports,
            estimated_f,
            hypotheses,
            verdicts: HashMap::new(),
            transferred: HashMap::new(),
            solved: solve_offsets(rig.n(), &[], 1.0),
        };
        placement.keep_untestable_fixed(rig.n());
        placement
    }

    /// An uncalibrated pair that a third camera can check is used only as the triples verify it
    /// (each verified hypothesis of it an estimate); one no triple can reach keeps its own peak.
    fn keep_untestable_fixed(&mut self, n: usize) {
        let hypotheses = &self.hypotheses;
        self.fixed_estimates.retain(|e| !(hypotheses.contains_key(&(e.a, e.b)) && testable(n, hypotheses, e.a, e.b)));
    }

    /// The triples' verdicts on the hypotheses, and the offsets solved from the fixed estimates
    /// plus each verified hypothesis.
    fn solve_with_triples(&mut self, rig: &Rig) {
        let radius: Vec<f64> = (0..rig.n()).map(|c| 2.0 * rig.keypoint_tau(c)).collect();
        let mut verdicts = verify_triples(&rig.views, &self.hypotheses, &radius, &mut self.transferred);
        keep_best_of_each_lobe(&mut verdicts, &self.hypotheses);
        let mut estimates = self.fixed_estimates.clone();
        for (&(a, b, k), v) in &verdicts {
            let h = &self.hypotheses[&(a, b)][k];
            let reliability = (1.0 - v.chance).clamp(0.0, 0.95);
            let weight = 1.0 / h.precision.powi(2);
            estimates.push(PairOffset { a, b, offset: h.offset, weight, reliability, evidence: weight });
        }
        estimates.sort_by(|x, y| (x.a, x.b).cmp(&(y.a, y.b)).then(x.offset.total_cmp(&y.offset)));
        self.verdicts = verdicts;
        self.solved = solve_offsets(rig.n(), &estimates, 1.0);
    }

    /// Solves, then takes a second look where the triples could not yet decide: pairs are tested
    /// at the offsets that the solution (and, for a camera not yet placed, each of its own pairs'
    /// hypotheses) predicts for them — no search, so a peak too weak to stand out of its own curve
    /// is found — and what is found there is used only once a camera triple verifies it.
    fn place(&mut self, rig: &Rig, job: &Job) -> Result<(), Cancelled> {
        self.solve_with_triples(rig);
        let placeable = |c: usize| rig.usable(c) && !rig.scene.cameras[c].calibrated;
        for _round in 0..2 {
            let wanted = second_looks(rig.n(), &rig.pairs, &self.solved, &self.hypotheses, &placeable);
            if wanted.is_empty() {
                break;
            }
            job.check()?;
            let found: Vec<(usize, usize, PairHypothesis)> = wanted
                .par_iter()
                .filter_map(|&(a, b, predicted)| {
                    let tau = rig.keypoint_tau(a).max(rig.keypoint_tau(b));
                    let gate = rig.allowed(a, b);
                    let h = hypothesis_near(&rig.views[a], &rig.views[b], predicted, 1, tau, gate.as_deref())?;
                    Some((a, b, h))
                })
                .collect();
            if found.is_empty() {
                break;
            }
            for (a, b, h) in found {
                if let Some(r) = self.report_mut(rig, a, b) {
                    r.confirmed = true;
                }
                let hs = self.hypotheses.entry((a, b)).or_default();
                if hs.iter().all(|x| (x.offset - h.offset).abs() > 0.5) {
                    hs.push(h);
                }
            }
            self.keep_untestable_fixed(rig.n());
            self.solve_with_triples(rig);
        }
        Ok(())
    }

    fn report_mut(&mut self, rig: &Rig, a: usize, b: usize) -> Option<&mut PairReport> {
        let cameras = [rig.names[a].clone(), rig.names[b].clone()];
        self.reports.iter_mut().find(|r| r.cameras == cameras)
    }

    /// Per uncalibrated pair, the hypothesis at the solved offsets: its F matches the tracklets
    /// later, and the report says what was used and how many triples verified it; then which
    /// pairs the solution used.
    fn settle_hypotheses(&mut self, rig: &Rig) {
        let keys: Vec<(usize, usize)> = self.hypotheses.keys().copied().collect();
        for (a, b) in keys {
            let o = &self.solved.offsets;
            let Some(at) = o[b].zip(o[a]).map(|(ob, oa)| ob - oa) else { continue };
            let hs = &self.hypotheses[&(a, b)];
            let near = (0..hs.len())
                .filter(|&k| (hs[k].offset - at).abs() <= 1.5)
                .min_by(|&x, &y| (hs[x].offset - at).abs().total_cmp(&(hs[y].offset - at).abs()));
            match near {
                Some(k) => {
                    let (f, offset, precision) = (hs[k].f, hs[k].offset, hs[k].precision);
                    self.estimated_f.insert((a, b), f);
                    let triples = self.verdicts.get(&(a, b, k)).map_or(0, |v| v.triples);
                    if let Some(r) = self.report_mut(rig, a, b) {
                        r.triples = triples;
                        if r.triples > 0 {
                            r.offset = Some(offset);
                            r.precision = Some(precision);
                        }
                    }
                }
                None => {
                    self.estimated_f.remove(&(a, b));
                }
            }
        }
        for r in self.reports.iter_mut() {
            let (a, b) = (
                rig.names.iter().position(|x| *x == r.cameras[0]).unwrap(),
                rig.names.iter().position(|x| *x == r.cameras[1]).unwrap(),
            );
            r.used = self.solved.inliers.iter().any(|&(x, y)| (x, y) == (a, b));
        }
    }

    /// The cameras left without an offset, each with why (in the messages too, for the usable
    /// ones). An uncalibrated camera placed by a single pair is taken out: its pair estimated F
    /// and offset from the same keypoints, and with no cycle to check it a self-consistent wrong
    /// answer cannot be told from a right one. A lone placed camera has no offset either.
    fn unsynchronised(&mut self, rig: &Rig, messages: &mut Vec<String>) -> BTreeMap<String, String> {
        let (n, names, scene) = (rig.n(), &rig.names, rig.scene);
        let solved = &mut self.solved;
        let mut unsynchronised = BTreeMap::new();
        for c in 0..n {
            if solved.offsets[c].is_none() || solved.verified[c] || scene.cameras[c].calibrated {
                continue;
            }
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
            let why = if let Some(&(_, o, shift)) = rig.duplicate(c) {
                format!("the same detections as {} (shifted by {shift} frames): duplicated footage", names[o])
            } else if scene.poses[c].detection_count() == 0 {
                "no detections".to_string()
            } else if !rig.usable(c) {
                "uncalibrated and moving: F changes every frame and cannot be estimated".to_string()
            } else if !scene.cameras[c].calibrated && self.hypotheses.keys().any(|&(a, b)| a == c || b == c) {
                "no camera triple verified an offset of its pairs: transferred into a third camera, the people its \
                 pairs match did not land where the offsets put them (too few shared people, or no clear offset)"
                    .to_string()
            } else if self.reports.iter().any(|r| r.cameras.contains(&names[c]) && r.offset.is_some()) {
                "its camera pairs disagree with the offsets the other cameras agree on".to_string()
            } else {
                "no camera pair aligned it reliably (views may not overlap, or too little motion)".to_string()
            };
            unsynchronised.insert(names[c].clone(), why);
        }
        for (c, why) in &unsynchronised {
            if rig.usable(names.iter().position(|x| x == c).unwrap()) {
                messages.push(format!("{c}: unsynchronised — {why}"));
            }
        }
        unsynchronised
    }
}

/// The matched tracklets at the final offsets (every frame): the multi-view positives and
/// must-links of the later stages.
fn match_tracklets(
    rig: &Rig,
    solved: &solve::Solved,
    estimated_f: &HashMap<(usize, usize), nalgebra::Matrix3<f64>>,
) -> Vec<TrackletMatch> {
    let (scene, p, names) = (rig.scene, rig.p, &rig.names);
    let known: Vec<(usize, usize)> = rig
        .pairs
        .iter()
        .copied()
        .filter(|&(a, b)| solved.offsets[a].is_some() && solved.offsets[b].is_some())
        .collect();
    let found: Vec<Vec<TrackletMatch>> = known
        .par_iter()
        .map(|&(a, b)| {
            let w = (solved.offsets[b].unwrap() - solved.offsets[a].unwrap()).round() as i64;
            let tau = if estimated_f.contains_key(&(a, b)) {
                rig.keypoint_tau(a).max(rig.keypoint_tau(b))
            } else {
                rig.tau(a).max(rig.tau(b))
            };
            let gate = rig.allowed(a, b);
            let ep = EvidenceParams {
                tau,
                min_joints: p.min_joints,
                joint_frac: p.joint_frac,
                stride: 1,
                allowed: gate.as_deref(),
            };
            let (va, vb) = (&rig.views[a], &rig.views[b]);
            let cache = match estimated_f.get(&(a, b)) {
                Some(f) => Some(evidence::PairLines::with_fundamental(va, vb, f)),
                None if scene.cameras[a].calibrated && scene.cameras[b].calibrated => evidence::PairLines::new(va, vb),
                None => return Vec::new(), // uncalibrated without an estimate: nothing to match with
            };
            let counts = pair_evidence(va, vb, w, &ep, cache.as_ref(), false);
            matches(&counts, 2 * p.min_pair_frames, p.match_frac)
                .into_iter()
                .map(|(ta, tb, frames)| TrackletMatch {
                    camera_a: names[a].clone(),
                    tracklet_a: rig.per_cam[a][ta].id,
                    camera_b: names[b].clone(),
                    tracklet_b: rig.per_cam[b][tb].id,
                    frames,
                })
                .collect()
        })
        .collect();
    found.into_iter().flatten().collect()
}

/// Per usable pair, row-major F: from the calibration of static cameras, else the estimate.
fn fundamentals(
    rig: &Rig,
    estimated_f: &HashMap<(usize, usize), nalgebra::Matrix3<f64>>,
) -> BTreeMap<String, Option<[f64; 9]>> {
    let mut fundamental = BTreeMap::new();
    for &(a, b) in &rig.pairs {
        let (ca, cb) = (&rig.scene.cameras[a], &rig.scene.cameras[b]);
        let derived = (ca.calibrated && cb.calibrated && !ca.is_moving() && !cb.is_moving())
            .then(|| crate::geometry::fundamental_from_poses(&ca.k, ca.pose(0), &cb.k, cb.pose(0)));
        let f = derived.or_else(|| estimated_f.get(&(a, b)).copied()).map(|f| {
            let mut v = [0.0; 9];
            for (i, x) in v.iter_mut().enumerate() {
                *x = f[(i / 3, i % 3)];
            }
            v
        });
        fundamental.insert(format!("{}-{}", rig.names[a], rig.names[b]), f);
    }
    fundamental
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

/// Standard error (frames) taken for a pair's offset where its scan did not measure one (the
/// calibrated scan measures it from quarters of the matched people; a tenth of a frame is what the
/// calibrated synthetic scenes reach: BENCHMARKS.md).
const CALIBRATED_PRECISION: f64 = 0.1;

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
