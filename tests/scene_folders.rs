//! Scene discovery on Pose2Sim-layout folders built here: OpenPose JSON + calibration TOML, name
//! matching, troupe.toml overrides, and the errors bad folders must give.

use nalgebra::{Matrix3, Vector3};
use std::path::Path;
use std::process::Command;
use troupe::geometry::{look_at, project};
use troupe::io::{calib_toml, openpose};
use troupe::scene::{Camera, Detection, Distortion, Extrinsics, Keypoint, Layout};

fn ring_camera(name: &str, i: usize, n: usize) -> Camera {
    let a = i as f64 / n as f64 * std::f64::consts::TAU;
    let centre = Vector3::new(4.0 * a.cos(), 4.0 * a.sin(), 1.5);
    Camera {
        name: name.into(),
        width: 1280,
        height: 720,
        fps: None,
        k: Matrix3::new(900.0, 0.0, 640.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0),
        distortion: Distortion { coeffs: [-0.05, 0.01, 0.0, 0.0, 0.0], fisheye: false },
        extrinsics: Extrinsics::Static(look_at(centre, Vector3::new(0.0, 0.0, 1.0), 0.0)),
        calibrated: true,
    }
}

/// Writes a scene of `cams` cameras and `frames` frames with one person whose 17 joints stand on a
/// vertical line drifting in x, projected exactly.
fn write_scene(dir: &Path, cams: &[&str], frames: usize) -> Vec<Camera> {
    let cameras: Vec<Camera> = cams.iter().enumerate().map(|(i, n)| ring_camera(n, i, cams.len())).collect();
    std::fs::create_dir_all(dir.join("calibration")).unwrap();
    std::fs::write(dir.join("calibration/Calib_scene.toml"), calib_toml::calibration_toml(&cameras)).unwrap();
    for c in &cameras {
        let pd = dir.join(format!("pose/{}_json", c.name));
        std::fs::create_dir_all(&pd).unwrap();
        for f in 0..frames {
            let keypoints = (0..17)
                .map(|j| {
                    let x = Vector3::new(0.01 * f as f64, 0.1 * (j % 3) as f64, 0.1 * j as f64);
                    let p = project(c, f, x).unwrap();
                    Keypoint { x: p.x as f32, y: p.y as f32, c: 0.9 }
                })
                .collect();
            let d = Detection { frame: f, index: 0, keypoints };
            std::fs::write(pd.join(openpose::pose_file_name(&c.name, f)), openpose::frame_json(&[d])).unwrap();
        }
    }
    cameras
}

#[test]
fn json_and_toml_scene_opens_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    let written = write_scene(dir.path(), &["cam01", "cam02", "cam03"], 12);
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    assert_eq!(s.cameras.len(), 3);
    assert_eq!(s.layout, Some(Layout::Coco17));
    assert_eq!(s.frames, vec![12, 12, 12]);
    assert_eq!(s.detection_count(), 36);
    for (a, b) in s.cameras.iter().zip(&written) {
        assert_eq!((a.name.as_str(), a.width, a.height), (b.name.as_str(), 1280, 720));
        assert!((a.pose(0).r - b.pose(0).r).norm() < 1e-9);
    }
    // no footage, no troupe.toml: the default frame rate, said out loud
    assert_eq!(s.timeline.fps, vec![30.0; 3]);
    assert!(s.warnings.iter().any(|w| w.contains("30 fps")), "{:?}", s.warnings);
}

#[test]
fn troupe_toml_overrides_fps_and_names() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), &["cam_01", "cam_02"], 5);
    std::fs::write(
        dir.path().join("troupe.toml"),
        "fps = 50\n[cameras.left]\npose = \"pose/cam_01_json\"\ncalibration_name = \"cam_01\"\n[cameras.right]\npose = \"pose/cam_02_json\"\ncalibration_name = \"cam_02\"\nfps = 25\n",
    )
    .unwrap();
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    let names: Vec<&str> = s.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["left", "right"]);
    assert_eq!(s.timeline.fps, vec![50.0, 25.0]);
    assert!(s.warnings.iter().all(|w| !w.contains("fps")), "{:?}", s.warnings);
}

#[test]
fn pose_folder_without_calibration_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), &["cam01", "cam02"], 3);
    let extra = dir.path().join("pose/gopro7_json");
    std::fs::create_dir_all(&extra).unwrap();
    std::fs::copy(
        dir.path().join("pose/cam01_json").join(openpose::pose_file_name("cam01", 0)),
        extra.join(openpose::pose_file_name("gopro7", 0)),
    )
    .unwrap();
    let e = troupe::ingest::open_scene(dir.path()).unwrap_err().to_string();
    assert!(e.contains("gopro7_json") && e.contains("has no calibration") && e.contains("cam01, cam02"), "{e}");
}

#[test]
fn person_with_wrong_value_count_names_file_and_person() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), &["cam01", "cam02"], 3);
    let f = dir.path().join("pose/cam02_json").join(openpose::pose_file_name("cam02", 2));
    let vals: Vec<String> = (0..50).map(|i| i.to_string()).collect();
    std::fs::write(&f, format!("{{\"people\":[{{\"pose_keypoints_2d\":[{}]}}]}}", vals.join(","))).unwrap();
    let e = troupe::ingest::open_scene(dir.path()).unwrap_err().to_string();
    assert!(
        e.contains("cam02_000000000002_keypoints.json") && e.contains("person 0") && e.contains("50 values"),
        "{e}"
    );
    // a person of another layout than the scene's
    let vals: Vec<String> = (0..75).map(|i| i.to_string()).collect();
    std::fs::write(&f, format!("{{\"people\":[{{\"pose_keypoints_2d\":[{}]}}]}}", vals.join(","))).unwrap();
    let e = troupe::ingest::open_scene(dir.path()).unwrap_err().to_string();
    assert!(e.contains("BODY_25") && e.contains("COCO_17"), "{e}");
}

#[test]
fn info_prints_cameras_as_json() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(dir.path(), &["cam01", "cam02", "cam03"], 4);
    let out = Command::new(env!("CARGO_BIN_EXE_troupe")).arg("info").arg(dir.path()).arg("--json").output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cams = v["cameras"].as_array().unwrap();
    assert_eq!(cams.len(), 3);
    assert_eq!(cams[1]["name"], "cam02");
    assert_eq!((cams[1]["width"].as_u64(), cams[1]["height"].as_u64()), (Some(1280), Some(720)));
    assert_eq!(cams[1]["frames"].as_u64(), Some(4));
    assert_eq!(cams[1]["detections"].as_u64(), Some(4));
    assert_eq!(v["layout"], "COCO_17");
    // a broken folder: non-zero exit and the file named on stderr, no panic
    std::fs::write(dir.path().join("calibration/Calib_scene.toml"), "[cam_01]\nname = \"cam01\"\nsize = [1.0, 1.0]\n")
        .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_troupe")).arg("info").arg(dir.path()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("Calib_scene.toml") && err.contains("missing `matrix`"), "{err}");
    assert!(!err.contains("panicked"));
}

/// Footage and pose files that disagree in length: a warning that names the camera, the pose
/// folder and both counts (pose files made from other footage would otherwise pass silently).
#[test]
fn pose_files_and_footage_of_different_lengths_are_reported() {
    let dir = tempfile::tempdir().unwrap();
    let p = troupe::synth::SynthParams {
        seed: 3,
        people: 1,
        bystanders: 0,
        cameras: 2,
        frames: 12,
        width: 160,
        height: 96,
        render: true,
        ..Default::default()
    };
    troupe::synth::write_scene(&troupe::synth::generate(&p), dir.path()).unwrap();
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    assert!(!s.warnings.iter().any(|w| w.contains("pose files up to frame")), "{:?}", s.warnings);
    let pd = dir.path().join("pose/cam02_json");
    for f in 8..12 {
        std::fs::remove_file(pd.join(openpose::pose_file_name("cam02", f))).unwrap();
    }
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    let w = s.warnings.iter().find(|w| w.contains("pose files up to frame")).expect("a warning");
    assert!(w.contains("cam02") && w.contains("frame 8") && w.contains("12 frames"), "{w}");
}
