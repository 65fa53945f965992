//! The headless pipeline on synthetic scenes: numbers the stages reach, caching, cancellation and
//! the scenes sync must refuse to guess on.

use std::sync::atomic::AtomicBool;
use std::sync::mpsc::channel;
use std::sync::Arc;
use troupe::pipeline::{run, Event, Params, Stage};
use troupe::synth::{generate, write_scene, SynthParams};

fn scene(dir: &std::path::Path, p: &SynthParams) -> troupe::scene::Scene {
    write_scene(&generate(p), dir).unwrap();
    troupe::ingest::open_scene(dir).unwrap()
}

/// The scene in `dir` opened as a JSON-only folder would be: its calibration removed.
fn without_calibration(dir: &std::path::Path) -> troupe::scene::Scene {
    std::fs::remove_dir_all(dir.join("calibration")).unwrap();
    let s = troupe::ingest::open_scene(dir).unwrap();
    assert!(s.cameras.iter().all(|c| !c.calibrated));
    s
}

fn run_all(s: &troupe::scene::Scene, out: &std::path::Path, stages: &[Stage]) -> Vec<Event> {
    let (tx, rx) = channel();
    run(s, out, stages, &Params::default(), &tx, Arc::new(AtomicBool::new(false))).unwrap();
    drop(tx);
    rx.into_iter().collect()
}

/// Unsynchronised hand-held cameras: every camera within 1 frame, pure tracklets, people found.
#[test]
fn unsynchronised_moving_scene_end_to_end() {
    for seed in [21, 22] {
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams {
            seed,
            people: 10,
            bystanders: 2,
            cameras: 6,
            frames: 240,
            max_offset: 60,
            moving: seed == 22,
            ..Default::default()
        };
        let s = scene(dir.path(), &p);
        let out = dir.path().join("troupe");
        run_all(&s, &out, &Stage::ALL);
        let report = troupe::eval::evaluate(&s, &out).unwrap();
        eprintln!("seed {seed}:\n{}", report.to_text());
        let sync = report.sync.as_ref().unwrap();
        assert!(sync.unknown.is_empty() && sync.max_error <= 1.0, "sync {sync:?}");
        let t = report.tracklets.as_ref().unwrap();
        assert!(t.noise_pct <= 1.0, "tracklet noise {} %", t.noise_pct);
        assert!(t.mean_length >= 10.0, "tracklets of {} frames", t.mean_length);
        let a = report.association.as_ref().unwrap();
        // issue 7's numbers, from geometry alone (these two measured ARI 0.992 / 0.989, 98.9–99.3 %)
        assert!(a.ari >= 0.97 && a.accuracy >= 97.5 && a.clusters <= a.people + 2, "{a:?}");
        // the spatiotemporal skeletons: close to the truth, with steady bones (paper Table 7: ≤ 1.5 cm)
        let sk = report.skeletons.as_ref().unwrap();
        let mpjpe = sk.iter().map(|p| p.mpjpe).sum::<f64>() / sk.len() as f64;
        let pcp = sk.iter().map(|p| p.pcp).sum::<f64>() / sk.len() as f64;
        assert!(sk.len() >= 10 && mpjpe < 0.04 && pcp > 90.0, "{} people, MPJPE {mpjpe}, PCP {pcp}", sk.len());
        let stats: Vec<serde_json::Value> =
            serde_json::from_slice(&std::fs::read(out.join("skeletons_stats.json")).unwrap()).unwrap();
        let bone = stats.iter().map(|s| s["bone_length_deviation"].as_f64().unwrap()).sum::<f64>() / stats.len() as f64;
        assert!(bone < 0.015, "bone-length deviation {bone} m");
        let trc = std::fs::read_to_string(out.join("trc/person_0.trc")).unwrap();
        let lines: Vec<&str> = trc.lines().collect();
        assert!(lines[0].starts_with("PathFileType\t4") && lines[3].starts_with("Frame#\tTime\tNose"));
        let frames: usize = lines[2].split('\t').nth(2).unwrap().parse().unwrap();
        assert_eq!(lines.len(), 6 + frames, "one row per frame");
    }
}

#[test]
fn synchronised_scene_estimates_zero_and_reruns_are_cached() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), &SynthParams { seed: 3, people: 6, cameras: 4, frames: 150, ..Default::default() });
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Sync]);
    let sync: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap();
    for (cam, o) in sync["offsets"].as_object().unwrap() {
        assert!(o.as_f64().unwrap().abs() < 0.5, "{cam}: {o}");
    }
    let before = std::fs::metadata(out.join("sync.json")).unwrap().modified().unwrap();
    let events = run_all(&s, &out, &[Stage::Sync]);
    let cached: Vec<bool> = events
        .iter()
        .filter_map(|e| if let Event::Finished { cached, .. } = e { Some(*cached) } else { None })
        .collect();
    // tracklets, describe (nothing to do without footage), sync
    assert_eq!(cached, vec![true, true, true], "tracklets and sync are up to date: {events:?}");
    assert_eq!(before, std::fs::metadata(out.join("sync.json")).unwrap().modified().unwrap());
    // a changed parameter recomputes
    let (tx, rx) = channel();
    let mut p = Params::default();
    p.sync.tau_px = 7.0;
    run(&s, &out, &[Stage::Sync], &p, &tx, Arc::new(AtomicBool::new(false))).unwrap();
    drop(tx);
    let cached: Vec<bool> = rx
        .into_iter()
        .filter_map(|e| if let Event::Finished { cached, .. } = e { Some(cached) } else { None })
        .collect();
    assert_eq!(cached, vec![true, true, false]);
}

/// A take longer than the sync's scan budget is compared in windows spread over it — and still
/// placed within a frame, saying so in `sync.json`.
#[test]
fn a_long_take_is_synchronised_from_windows_spread_over_it() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 23, people: 6, cameras: 4, frames: 600, max_offset: 30, ..Default::default() };
    let s = scene(dir.path(), &p);
    let out = dir.path().join("troupe");
    let mut params = Params::default();
    // 20 s of footage, 8 s of it compared: four windows of 2 s
    params.sync.scan_s = 8.0;
    let (tx, rx) = channel();
    run(&s, &out, &[Stage::Sync], &params, &tx, Arc::new(AtomicBool::new(false))).unwrap();
    drop(tx);
    drop(rx);
    let report = troupe::eval::evaluate(&s, &out).unwrap();
    let sync = report.sync.as_ref().unwrap();
    assert!(sync.unknown.is_empty() && sync.max_error <= 1.0, "sync {sync:?}");
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap();
    let said = json["messages"].as_array().unwrap().iter().any(|m| m.as_str().unwrap().contains("4 windows of 2 s"));
    assert!(said, "the windows are reported: {}", json["messages"]);
    // the windows: centred on the take's four quarters (2.5, 7.5, 12.5, 17.5 s), 2 s each
    let windows = troupe::sync::scan_windows(600.0, 30.0, 8.0).unwrap();
    assert_eq!(windows.len(), 4);
    assert!((windows[0].0 - 45.0).abs() < 1e-9 && (windows[0].1 - 105.0).abs() < 1e-9, "{windows:?}");
    assert!((windows[3].1 - 555.0).abs() < 1e-9, "{windows:?}");
    // and only they were compared: every tracklet matched has frames in one
    let mut spans: std::collections::HashMap<(String, u64), (f64, f64)> = Default::default();
    for line in std::fs::read_to_string(out.join("tracklets.csv")).unwrap().lines().skip(1) {
        let f: Vec<&str> = line.split(',').collect();
        let frame: f64 = f[2].parse().unwrap();
        let e = spans.entry((f[0].to_string(), f[1].parse().unwrap())).or_insert((frame, frame));
        *e = (e.0.min(frame), e.1.max(frame));
    }
    let matches = json["matches"].as_array().unwrap();
    assert!(matches.len() >= 6, "{} matches", matches.len());
    for m in matches {
        let (lo, hi) = spans[&(m["camera_a"].as_str().unwrap().to_string(), m["tracklet_a"].as_u64().unwrap())];
        assert!(windows.iter().any(|w| lo < w.1 && hi >= w.0), "a match outside the windows: {m} spans {lo}..{hi}");
    }
}

#[test]
fn cancelling_keeps_finished_artifacts() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), &SynthParams { seed: 4, people: 6, cameras: 4, frames: 100, ..Default::default() });
    let out = dir.path().join("troupe");
    let cancel = Arc::new(AtomicBool::new(false));
    let (tx, rx) = channel();
    let c2 = cancel.clone();
    // cancel as soon as the sync stage starts
    let listener = std::thread::spawn(move || {
        for e in rx {
            if e == Event::Started(Stage::Sync) {
                c2.store(true, std::sync::atomic::Ordering::Relaxed);
            }
        }
    });
    let r = run(&s, &out, &Stage::ALL, &Params::default(), &tx, cancel);
    drop(tx);
    listener.join().unwrap();
    assert!(matches!(r, Err(troupe::pipeline::PipelineError::Cancelled("sync"))), "{r:?}");
    assert!(out.join("tracklets.csv").exists());
    assert!(!out.join("sync.json").exists() && !out.join("identities.csv").exists());
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("manifest.json")).unwrap()).unwrap();
    assert!(m["artifacts"].get("tracklets").is_some() && m["artifacts"].get("sync").is_none());
}

#[test]
fn cameras_sync_cannot_align_are_marked_unknown() {
    let dir = tempfile::tempdir().unwrap();
    let mut s = scene(
        dir.path(),
        &SynthParams { seed: 5, people: 5, cameras: 3, frames: 80, max_offset: 10, ..Default::default() },
    );
    // camera 3 loses every detection
    for f in s.poses[2].frames.iter_mut() {
        f.clear();
    }
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Sync]);
    let sync: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap();
    assert!(sync["offsets"]["cam03"].is_null());
    assert_eq!(sync["confidence"]["cam03"].as_f64(), Some(0.0));
    assert!(sync["messages"].as_array().unwrap().iter().any(|m| m.as_str().unwrap().contains("cam03: no detections")));
    // one camera alone: nothing to align, no made-up number for anybody else
    let one = tempfile::tempdir().unwrap();
    let s1 = scene(one.path(), &SynthParams { seed: 6, people: 3, cameras: 1, frames: 40, ..Default::default() });
    run_all(&s1, &one.path().join("troupe"), &[Stage::Sync]);
    let sync: serde_json::Value =
        serde_json::from_slice(&std::fs::read(one.path().join("troupe/sync.json")).unwrap()).unwrap();
    assert_eq!(sync["offsets"]["cam01"].as_f64(), Some(0.0));
}

/// Without calibration, F is estimated from the keypoints jointly with the offset; an offset is
/// reported only when camera triples verify it (epipolar transfer) and cycles tie the camera in;
/// clustering then uses the estimated F.
#[test]
fn uncalibrated_cameras_are_synchronised_from_keypoints() {
    let uncalibrated = |p: &SynthParams, dir: &std::path::Path| {
        write_scene(&generate(p), dir).unwrap();
        let s = without_calibration(dir);
        let out = dir.join("troupe");
        run_all(&s, &out, &[Stage::Sync]);
        let json: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap();
        (troupe::eval::evaluate(&s, &out).unwrap().sync.unwrap(), json)
    };
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        seed: 13,
        people: 6,
        bystanders: 1,
        cameras: 5,
        frames: 200,
        max_offset: 40,
        ..Default::default()
    };
    let (sync, json) = uncalibrated(&p, dir.path());
    assert!(sync.unknown.is_empty() && sync.max_error <= 1.0, "{sync:?}");
    let estimated = json["fundamental"].as_object().unwrap().values().filter(|f| f.is_array()).count();
    assert!(estimated >= 4, "the estimated F of the aligned pairs is reported: {}", json["fundamental"]);
    let verified = json["pairs"].as_array().unwrap().iter().filter(|r| r["triples"].as_u64() > Some(0)).count();
    assert!(verified >= 4, "the pairs used were verified by camera triples: {}", json["pairs"]);
    // and clustering takes sync's estimated geometry: the views are associated as if calibrated
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Cluster]);
    let a = troupe::eval::evaluate(&s, &out).unwrap().association.unwrap();
    assert!(a.ari >= 0.85 && a.clusters <= a.people + 3, "uncalibrated association: {a:?}");
    // three cameras, one of which no pair places clearly: a single cycle cannot be closed, and
    // the answer is "unsynchronised, because …" — never an offset made up from one pair
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 12, people: 8, bystanders: 2, cameras: 3, max_offset: 40, ..p };
    let (sync, json) = uncalibrated(&p, dir.path());
    assert!(sync.per_camera.values().flatten().all(|e| *e <= 1.0), "{sync:?}");
    for name in &sync.unknown {
        assert!(json["unsynchronised"][name].as_str().is_some_and(|w| !w.is_empty()), "{name}: {json}");
    }
}

/// Footage without a calibration gets one from its people once synced: the cameras come back
/// where the generator put them (up to a similarity), a Pose2Sim TOML the user can keep is
/// written, and the scene gets 3D skeletons — scored after the similarity to the truth, with the
/// metric scale the people's stature gave.
#[test]
fn uncalibrated_cameras_are_calibrated_from_the_people() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        seed: 31,
        people: 8,
        bystanders: 1,
        cameras: 6,
        frames: 200,
        max_offset: 30,
        ..Default::default()
    };
    let synth = generate(&p);
    write_scene(&synth, dir.path()).unwrap();
    let s = without_calibration(dir.path());
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Reconstruct]);
    let report: troupe::selfcal::SelfCalReport =
        serde_json::from_slice(&std::fs::read(out.join(troupe::pipeline::SELFCAL_REPORT)).unwrap()).unwrap();
    assert!(report.cameras.len() >= 5 && report.reprojection_px < 3.0, "{report:?}");
    // independent starts reached the same cameras: nothing to be unsure about
    assert!(report.starts_agreeing >= 2 && !report.messages.iter().any(|m| m.contains("unsure")), "{report:?}");
    // every camera is either calibrated or named with the reason
    for cam in &s.cameras {
        assert!(
            report.cameras.contains_key(&cam.name) || report.left_out.get(&cam.name).is_some_and(|w| !w.is_empty())
        );
    }
    let cams = troupe::io::calib_toml::read_calibration_toml(&out.join(troupe::pipeline::SELFCAL_TOML)).unwrap();
    assert_eq!(cams.len(), report.cameras.len());
    let truth: Vec<&troupe::scene::Camera> =
        cams.iter().map(|c| synth.cameras.iter().find(|t| t.name == c.name).unwrap()).collect();
    let src: Vec<_> = cams.iter().map(|c| c.pose(0).centre()).collect();
    let dst: Vec<_> = truth.iter().map(|c| c.pose(0).centre()).collect();
    let (scale, r, t) = troupe::geometry::similarity_fit(&src, &dst).unwrap();
    let size = dst.iter().flat_map(|a| dst.iter().map(move |b| (a - b).norm())).fold(0.0, f64::max);
    for ((c, a), b) in cams.iter().zip(&src).zip(&dst) {
        let off = (scale * (r * a) + t - b).norm() / size;
        assert!(off < 0.03, "{}: centre {:.1} % of the scene off", c.name, 100.0 * off);
    }
    for (c, tc) in cams.iter().zip(&truth) {
        let rel = (c.k[(0, 0)] / tc.k[(0, 0)] - 1.0).abs();
        assert!(rel < 0.03, "{}: focal {} vs {}", c.name, c.k[(0, 0)], tc.k[(0, 0)]);
    }
    // metric from the people's stature (1.70 m assumed; these people are 1.55–1.95 m)
    assert!((scale - 1.0).abs() < 0.12, "scale {scale}");
    let e = troupe::eval::evaluate(&s, &out).unwrap();
    let skeletons = e.skeletons.unwrap();
    assert!(e.skeletons_alignment.is_some() && skeletons.len() >= 7, "{skeletons:?}");
    let mpjpe = skeletons.iter().map(|p| p.mpjpe).sum::<f64>() / skeletons.len() as f64;
    assert!(mpjpe < 0.08, "MPJPE {mpjpe} m after the similarity");
}

/// Cameras at different rates, and offsets beyond the ±2W window that the footage's creation times
/// bring back within reach.
#[test]
fn mixed_rates_and_start_times() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        seed: 14,
        people: 8,
        cameras: 4,
        frames: 200,
        fps: vec![30.0, 60.0, 30.0, 60.0],
        max_offset: 40,
        ..Default::default()
    };
    let s = scene(dir.path(), &p);
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Sync]);
    let sync = troupe::eval::evaluate(&s, &out).unwrap().sync.unwrap();
    assert!(sync.unknown.is_empty() && sync.max_error <= 1.0, "mixed rates: {sync:?}");

    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams {
        seed: 19,
        people: 8,
        bystanders: 1,
        cameras: 3,
        frames: 240,
        max_offset: 200,
        render: true,
        width: 640,
        height: 360,
        ..Default::default()
    };
    let s = scene(dir.path(), &p);
    assert!(s.start_times.iter().all(|t| t.is_some()), "the footage carries creation times");
    let gt = troupe::io::truth_csv::read_offsets(&dir.path().join("gt/offsets.json")).unwrap();
    assert!(gt.values().any(|o| o.unwrap().abs() > 120.0), "an offset beyond the window: {gt:?}");
    let out = dir.path().join("troupe");
    run_all(&s, &out, &[Stage::Sync]);
    let sync = troupe::eval::evaluate(&s, &out).unwrap().sync.unwrap();
    assert!(sync.unknown.is_empty() && sync.max_error <= 1.0, "start times: {sync:?}");
}

/// Asking for one late stage after a full run reuses every artifact: the stages it needs are run
/// (cached) all the way up, never recomputed from nothing.
#[test]
fn a_late_stage_alone_reuses_everything_before_it() {
    let dir = tempfile::tempdir().unwrap();
    let s = scene(dir.path(), &SynthParams { seed: 4, people: 4, cameras: 3, frames: 90, ..Default::default() });
    let out = dir.path().join("troupe");
    run_all(&s, &out, &Stage::ALL);
    let ids = std::fs::read(out.join("identities.csv")).unwrap();
    let events = run_all(&s, &out, &[Stage::Reconstruct]);
    let finished: Vec<(Stage, bool)> = events
        .iter()
        .filter_map(|e| if let Event::Finished { stage, cached, .. } = e { Some((*stage, *cached)) } else { None })
        .collect();
    assert_eq!(finished.iter().map(|f| f.0).collect::<Vec<_>>(), Stage::ALL.to_vec(), "{events:?}");
    assert!(finished.iter().all(|f| f.1), "every stage up to date: {finished:?}");
    assert_eq!(std::fs::read(out.join("identities.csv")).unwrap(), ids);
}

/// Sync's answers on scenes it must not guess on, and the offsets a person sets by hand.
mod sync_honesty {
    use super::*;

    fn sync_json(out: &std::path::Path) -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(out.join("sync.json")).unwrap()).unwrap()
    }

    /// One walker, three calibrated cameras, recordings in step (truth: every offset 0). The walker's
    /// path leaves long stretches where positions agree at many offsets — plateaus, not peaks —
    /// and sync used to put two cameras 43 frames off. Whatever it reports must be right: a
    /// camera is placed within a frame of the others, or left unsynchronised with its reason.
    #[test]
    fn one_walker_whose_timing_the_footage_does_not_fix_gets_no_made_up_offset() {
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams { seed: 7, people: 1, bystanders: 0, cameras: 3, frames: 150, ..Default::default() };
        let s = scene(dir.path(), &p);
        let out = dir.path().join("troupe");
        run_all(&s, &out, &[Stage::Sync]);
        let sync = sync_json(&out);
        let placed: Vec<(String, f64)> =
            sync["offsets"].as_object().unwrap().iter().filter_map(|(c, o)| Some((c.clone(), o.as_f64()?))).collect();
        for (c, o) in &placed {
            for (d, q) in &placed {
                assert!((o - q).abs() <= 1.0, "{c} at {o}, {d} at {q}: {sync}");
            }
        }
        for c in ["cam01", "cam02", "cam03"] {
            if sync["offsets"][c].is_null() {
                assert!(sync["unsynchronised"][c].is_string(), "{c} unsynchronised without a reason: {sync}");
            }
        }
    }

    /// An uncalibrated camera whose people are other people (its detections come from another
    /// scene): no made-up offset for it, and the reason in sync.json; the others still align.
    #[test]
    fn an_uncalibrated_camera_that_shares_nobody_is_left_unsynchronised_with_its_reason() {
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams {
            seed: 12,
            people: 8,
            bystanders: 2,
            cameras: 4,
            frames: 200,
            max_offset: 40,
            ..Default::default()
        };
        write_scene(&generate(&p), dir.path()).unwrap();
        // camera 4's pose files replaced by those of another scene's camera 4
        let other = tempfile::tempdir().unwrap();
        write_scene(&generate(&SynthParams { seed: 99, ..p.clone() }), other.path()).unwrap();
        let (mine, theirs) = (dir.path().join("pose/cam04_json"), other.path().join("pose/cam04_json"));
        std::fs::remove_dir_all(&mine).unwrap();
        std::fs::rename(&theirs, &mine).unwrap();
        let s = without_calibration(dir.path());
        let out = dir.path().join("troupe");
        run_all(&s, &out, &[Stage::Sync]);
        let json = sync_json(&out);
        assert!(json["offsets"]["cam04"].is_null(), "a stranger camera got an offset: {}", json["offsets"]);
        assert!(json["unsynchronised"]["cam04"].as_str().is_some_and(|w| !w.is_empty()), "{json}");
        assert!(json["messages"].as_array().unwrap().iter().any(|m| m.as_str().unwrap().starts_with("cam04:")));
        let sync = troupe::eval::evaluate(&s, &out).unwrap().sync.unwrap();
        // the three real views: every one placed is within a frame
        assert!(sync.per_camera.values().flatten().all(|e| *e <= 1.0), "{sync:?}");
    }

    #[test]
    fn duplicated_footage_is_named_and_not_synchronised() {
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams { seed: 5, people: 5, cameras: 3, frames: 80, max_offset: 10, ..Default::default() };
        let mut s = scene(dir.path(), &p);
        s.poses[2] = s.poses[0].clone();
        let out = dir.path().join("troupe");
        run_all(&s, &out, &[Stage::Sync]);
        let json = sync_json(&out);
        assert!(json["offsets"]["cam03"].is_null());
        assert!(json["unsynchronised"]["cam03"].as_str().unwrap().contains("cam01"), "{json}");
        assert!(json["offsets"]["cam02"].is_number());
    }

    /// An offset set by hand (an edit in the log) wins over sync's on every re-run; "not
    /// synchronised" by hand is honoured too; undoing it gives sync's answer back.
    #[test]
    fn offsets_set_by_hand_are_honoured_by_reruns() {
        use troupe::cluster::edits::{append_edit, Edit, EDIT_LOG};
        let dir = tempfile::tempdir().unwrap();
        let p = SynthParams { seed: 7, people: 6, cameras: 3, frames: 120, max_offset: 20, ..Default::default() };
        let s = scene(dir.path(), &p);
        let out = dir.path().join("troupe");
        run_all(&s, &out, &[Stage::Sync]);
        let auto = sync_json(&out);
        let o1 = auto["offsets"]["cam01"].as_f64().unwrap();
        let log = out.join(EDIT_LOG);
        let hand = Edit::Offset { camera: "cam02".into(), reference: "cam01".into(), offset: Some(-33.0) };
        append_edit(&log, &hand).unwrap();
        run_all(&s, &out, &[Stage::Sync]);
        let json = sync_json(&out);
        assert!((json["offsets"]["cam02"].as_f64().unwrap() - (o1 - 33.0)).abs() < 1e-9, "{}", json["offsets"]);
        assert_eq!(json["confidence"]["cam02"].as_f64(), Some(1.0));
        assert!(json["messages"].as_array().unwrap().iter().any(|m| m.as_str().unwrap().contains("set by hand")));
        append_edit(&log, &Edit::Offset { camera: "cam03".into(), reference: "cam01".into(), offset: None }).unwrap();
        run_all(&s, &out, &[Stage::Sync]);
        let json = sync_json(&out);
        assert!(json["offsets"]["cam03"].is_null());
        assert_eq!(json["unsynchronised"]["cam03"].as_str(), Some("set as not synchronised by hand"));
        append_edit(&log, &Edit::Undo).unwrap();
        append_edit(&log, &Edit::Undo).unwrap();
        run_all(&s, &out, &[Stage::Sync]);
        assert_eq!(sync_json(&out)["offsets"], auto["offsets"]);
    }
}
