//! Pose detection: the MoveNet decoder on a recorded output, bad models, and MoveNet end to end on
//! the Pose2Sim demo footage checked by multi-view consistency with the Qualisys calibration.

mod common;

use common::{median, models, test_data};
use std::path::Path;
use troupe::detect::check::consistent_people;
use troupe::detect::decode::movenet;
use troupe::detect::letterbox::Letterbox;
use troupe::detect::{detect_scene, DetectOptions, Family, ModelCard, PoseModel};
use troupe::io::{npy, openpose};
use troupe::job::Job;
use troupe::onnx::Output;
use troupe::scene::Layout;

/// The recorded MoveNet output of frame 30 of cam01 decodes to the three people of the reference
/// keypoints (`pose_frame30_movenet`), mapped back to full-resolution pixels.
#[test]
fn movenet_decoder_on_a_recorded_output() {
    let m = npy::read_npy(Path::new("tests/data/movenet_cam01_frame30_output.npy")).unwrap();
    let out = Output { shape: vec![1, m.rows, m.cols], data: m.data.clone() };
    let people = movenet(&out, (256, 448), 0.25);
    assert_eq!(people.len(), 3, "scores {:?}", (0..m.rows).map(|r| m.row(r)[55]).collect::<Vec<_>>());
    let lb = Letterbox::fit((0.0, 0.0), (1088.0, 1920.0), (256, 448));
    let mapped: Vec<Vec<(f64, f64)>> =
        people.iter().map(|p| p.keypoints.iter().map(|k| lb.to_frame(k[0] as f64, k[1] as f64)).collect()).collect();
    // everyone inside the portrait frame, boxes around their keypoints
    for (p, kp) in people.iter().zip(&mapped) {
        assert!(kp.iter().all(|&(x, y)| (0.0..1088.0).contains(&x) && (0.0..1920.0).contains(&y)));
        let inside = p.keypoints.iter().filter(|k| {
            k[0] >= p.bbox[0] - 5.0 && k[0] <= p.bbox[2] + 5.0 && k[1] >= p.bbox[1] - 5.0 && k[1] <= p.bbox[3] + 5.0
        });
        assert!(inside.count() >= 15);
    }
    let Some(root) = test_data("pose2sim_demo_multiperson") else {
        return;
    };
    let reference = openpose::read_frame(
        &root.join("pose_frame30_movenet").join(openpose::pose_file_name("cam01", 30)),
        30,
        Some(Layout::Coco17),
    )
    .unwrap()
    .0;
    // each reference person has a decoded person within a few pixels (median over joints)
    for r in &reference {
        let best = mapped
            .iter()
            .map(|kp| {
                median(
                    r.keypoints
                        .iter()
                        .zip(kp)
                        .filter(|(k, _)| k.visible())
                        .map(|(k, &(x, y))| ((k.x as f64 - x).powi(2) + (k.y as f64 - y).powi(2)).sqrt())
                        .collect(),
                )
            })
            .fold(f64::INFINITY, f64::min);
        assert!(best < 8.0, "reference person {} is {best:.1} px from every decoded one", r.index);
    }
}

/// Missing, unreadable and mismatched models are errors that say what was found and expected,
/// before any footage is decoded.
#[test]
fn bad_models_are_named_errors() {
    let card = |p: &Path, f: Option<Family>| ModelCard { model: p.to_path_buf(), family: f, ..Default::default() };
    let err = |c: &ModelCard| PoseModel::open(c, 1).err().expect("must fail").to_string();
    let missing = err(&card(Path::new("/nonexistent/pose.onnx"), None));
    assert!(missing.contains("/nonexistent/pose.onnx") && missing.contains("no such model file"), "{missing}");
    let Some(reid) = models("osnet_x0_25_msmt17_torchreid.onnx") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let junk = dir.path().join("junk.onnx");
    std::fs::write(&junk, b"this is not a protobuf").unwrap();
    let e = err(&card(&junk, None));
    assert!(e.contains("junk.onnx") && e.contains("not a model"), "{e}");
    // a ReID model declared as a pose model
    let e = err(&card(&reid, Some(Family::Movenet)));
    assert!(e.contains("does not look like a movenet model") && e.contains("images f32 [?, 3, 256, 128]"), "{e}");
    assert!(e.contains("expected input i32 [1, H, W, 3]"), "{e}");
    let e = err(&card(&reid, Some(Family::YoloPose)));
    assert!(e.contains("yolo-pose") && e.contains("features f32"), "{e}");
    let e = err(&card(&reid, None));
    assert!(e.contains("fits no supported pose family"), "{e}");
    // the MoveNet model is recognised without a declared family, and a wrong layout is refused
    let Some(movenet) = models("movenet_multipose_lightning.onnx") else {
        return;
    };
    let m = PoseModel::open(&card(&movenet, None), 1).unwrap();
    assert_eq!((m.family, m.layout, m.joints), (Family::Movenet, Layout::Coco17, 17));
    let e = err(&ModelCard { layout: Some("BODY_25".into()), ..card(&movenet, None) });
    assert!(e.contains("BODY_25") && e.contains("17"), "{e}");
}

/// MoveNet end to end on the Pose2Sim demo: OpenPose JSON for all 4 × 100 frames; in ≥ 95 % of the
/// frames both central people are found in all 4 views, and their keypoints triangulate with the
/// Qualisys calibration to a median reprojection within 15 px.
#[test]
fn movenet_on_pose2sim_footage_agrees_with_the_calibration() {
    let (Some(root), Some(model)) =
        (test_data("pose2sim_demo_multiperson"), models("movenet_multipose_lightning.onnx"))
    else {
        return;
    };
    let scene = troupe::ingest::open_scene(&root).unwrap();
    let out = tempfile::tempdir().unwrap();
    let card = ModelCard { model, ..Default::default() };
    // the whole frame plus 2×2 tiles: at 256×448 alone MoveNet misses one of two people who
    // overlap in cam03 near the end (93 % of frames)
    let opts = DetectOptions { tiles: 2, ..Default::default() };
    let summary = detect_scene(&scene, &card, &opts, out.path(), &Job::default()).unwrap();
    assert_eq!(summary.iter().map(|c| c.frames).collect::<Vec<_>>(), vec![100; 4]);
    let mut scene = scene;
    troupe::ingest::attach_pose_folders(&mut scene, out.path()).unwrap();
    assert_eq!(scene.layout, Some(Layout::Coco17));
    let (mut both, mut errors) = (0, Vec::new());
    for f in 0..100 {
        let dets: Vec<&[troupe::scene::Detection]> = scene.poses.iter().map(|t| t.at(f)).collect();
        let people = consistent_people(&scene.cameras, &dets, f, 0.3, 25.0);
        if people.len() >= 2 {
            both += 1;
            errors.extend(people[..2].iter().map(|p| p.median_px));
        }
    }
    let m = median(errors);
    eprintln!("both people consistent in all 4 views in {both}/100 frames; median reprojection {m:.1} px");
    assert!(both >= 95, "only {both} frames");
    assert!(m <= 15.0, "median reprojection {m:.1} px");
}

/// `every` picks frames 0, N, 2N …; a cancelled job stops with `Cancelled` and writes nothing more.
#[test]
fn frame_stride_and_cancel() {
    let (Some(root), Some(model)) =
        (test_data("pose2sim_demo_multiperson"), models("movenet_multipose_lightning.onnx"))
    else {
        return;
    };
    let scene = troupe::ingest::open_scene(&root).unwrap();
    let card = ModelCard { model, ..Default::default() };
    let out = tempfile::tempdir().unwrap();
    let opts = DetectOptions { every: 25, ..Default::default() };
    let summary = detect_scene(&scene, &card, &opts, out.path(), &Job::default()).unwrap();
    assert!(summary.iter().all(|c| c.frames == 4));
    let files = openpose::list_pose_files(&out.path().join("cam02_json")).unwrap();
    assert_eq!(files.iter().map(|f| f.0).collect::<Vec<_>>(), vec![0, 25, 50, 75]);

    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let job = Job::new(cancel, std::sync::Arc::new(|_, _| {}));
    let out2 = tempfile::tempdir().unwrap();
    let r = detect_scene(&scene, &card, &DetectOptions::default(), out2.path(), &job);
    assert!(matches!(r, Err(troupe::detect::DetectError::Cancelled(_))), "{:?}", r.err());
    assert!(openpose::list_pose_files(&out2.path().join("cam01_json")).unwrap().is_empty());
}

/// `troupe run --pose-model` on the Pose2Sim demo (synchronised footage, a real calibration noisier
/// than the default epipolar threshold): every camera is aligned at offset ≈ 0, the two central
/// people are each one person across the four views, and they get 3D skeletons.
#[test]
fn troupe_run_on_pose2sim_footage_syncs_every_camera_and_reconstructs_both_people() {
    let (Some(root), Some(model)) =
        (test_data("pose2sim_demo_multiperson"), models("movenet_multipose_lightning.onnx"))
    else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    common::copy_footage_scene(&root, &scene);
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_troupe"))
        .args(["run", scene.to_str().unwrap(), "--pose-model", model.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let out = scene.join("troupe");
    let offsets = troupe::io::truth_csv::read_offsets(&out.join("sync.json")).unwrap();
    assert_eq!(offsets.len(), 4);
    for (cam, o) in &offsets {
        let o = o.unwrap_or_else(|| panic!("{cam} was not synchronised"));
        assert!(o.abs() <= 1.0, "{cam}: offset {o:.2} frames (the footage is synchronised)");
    }
    let skeletons = troupe::io::truth_csv::read_skeletons(&out.join("skeletons3d.csv")).unwrap();
    let people: std::collections::BTreeSet<i64> = skeletons.iter().map(|r| r.person).collect();
    assert!(people.len() >= 2, "skeletons for {people:?}");
    // both central people are one person each across all four views (clustering takes over the
    // looser agreement the calibration needed)
    let names: Vec<String> = (1..=4).map(|k| format!("cam0{k}")).collect();
    let ids = troupe::io::truth_csv::read_identities(&out.join("identities.csv"), &names).unwrap();
    let mut cams: std::collections::BTreeMap<i64, std::collections::BTreeSet<usize>> = Default::default();
    for r in ids.iter().filter(|r| r.person >= 0) {
        cams.entry(r.person).or_default().insert(r.camera);
    }
    let everywhere = cams.values().filter(|c| c.len() == 4).count();
    assert!(everywhere >= 2, "people seen in all four cameras: {everywhere} ({cams:?})");
    // issue 20: the two central people (the most detections) complete in all 100 frames, every
    // joint; no joint more than 0.3 m from where it was a frame earlier; reprojection ≤ 15 px
    let mut count: std::collections::BTreeMap<i64, usize> = Default::default();
    for r in ids.iter().filter(|r| r.person >= 0) {
        *count.entry(r.person).or_default() += 1;
    }
    let mut by_count: Vec<(usize, i64)> = count.iter().map(|(p, n)| (*n, *p)).collect();
    by_count.sort_unstable_by(|a, b| b.cmp(a));
    let layout = troupe::scene::Layout::Coco17;
    let tracks = troupe::recon3d::tracks_from_rows(&skeletons, layout);
    for &(_, person) in &by_count[..2] {
        let track = &tracks[&person];
        let complete = track.values().filter(|v| v.iter().all(Option::is_some)).count();
        assert_eq!(complete, 100, "person {person}: every joint in {complete} of 100 frames");
        let mut worst = 0.0f64;
        for (t, v) in track {
            if let Some(prev) = track.get(&(t - 1)) {
                for (a, b) in v.iter().zip(prev) {
                    worst = worst.max((a.unwrap() - b.unwrap()).norm());
                }
            }
        }
        assert!(worst <= 0.3, "person {person}: a joint jumps {worst:.2} m between frames");
    }
    let stats: Vec<serde_json::Value> =
        serde_json::from_slice(&std::fs::read(out.join("skeletons_stats.json")).unwrap()).unwrap();
    for &(_, person) in &by_count[..2] {
        let s = stats.iter().find(|s| s["person"] == person).unwrap();
        let px = s["median_reprojection_px"].as_f64().unwrap();
        assert!(px <= 15.0, "person {person}: median reprojection {px:.1} px");
    }
}

/// Issue 28: `troupe demo --real` from the shipped clip and the bundled model alone — no model
/// path, no ORT_DYLIB_PATH (ONNX Runtime found through python3) — ends with 3D skeletons of the
/// two central people and the cut of one of them.
#[test]
fn the_real_demo_runs_from_what_is_shipped() {
    if !common::onnxruntime_installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("real");
    let cache = dir.path().join("cache");
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_troupe"))
        .args(["demo", "--real", "--no-gui", "--dir", scene.to_str().unwrap()])
        .env_remove("ORT_DYLIB_PATH")
        .env("XDG_CACHE_HOME", &cache)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&run.stdout).to_string() + &String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{text}");
    assert!(text.contains("bundled"), "says which model it used: {text}");
    assert!(cache.join("troupe/onnxruntime-library").is_file(), "the library's place is cached");
    let out = scene.join("troupe");
    let skeletons = troupe::io::truth_csv::read_skeletons(&out.join("skeletons3d.csv")).unwrap();
    let people: std::collections::BTreeSet<i64> = skeletons.iter().map(|r| r.person).collect();
    assert!(people.len() >= 2, "{people:?}");
    let cuts: Vec<_> = std::fs::read_dir(out.join("cut")).unwrap().flatten().collect();
    assert!(cuts.iter().any(|e| e.file_name().to_string_lossy().ends_with(".csv")), "a cut was made");
}

/// Without ORT_DYLIB_PATH, a cached answer or a python3 to ask, detection stops before any work
/// with a message that says what to install.
#[test]
fn no_onnx_runtime_anywhere_is_a_clear_message() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene");
    common::copy_footage_scene(&common::shipped_demo(), &scene);
    let run = std::process::Command::new(env!("CARGO_BIN_EXE_troupe"))
        .args(["detect", scene.to_str().unwrap()])
        .env_remove("ORT_DYLIB_PATH")
        .env("PATH", dir.path().join("nothing-here"))
        .env("XDG_CACHE_HOME", dir.path().join("cache"))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&run.stderr);
    assert!(!run.status.success());
    assert!(err.contains("ONNX Runtime not found") && err.contains("pip install onnxruntime"), "{err}");
    assert!(!scene.join("troupe/pose").exists() || std::fs::read_dir(scene.join("troupe/pose")).unwrap().count() == 0);
}
