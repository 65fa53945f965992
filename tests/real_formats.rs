//! Readers checked on the real data sets in `TROUPE_TEST_DATA` (see `.ci/run`).

mod common;

use common::{median, test_data};
use nalgebra::{Vector2, Vector3};
use troupe::geometry::{project, triangulate_dlt, View};
use troupe::io::{openpose, panoptic, qualisys, video, wildtrack};
use troupe::scene::{Camera, Distortion, Layout};

/// Qualisys conversion proved by multi-view consistency: the two central people of frame 30
/// triangulate from MoveNet keypoints in 4 views with a median reprojection error of a few px.
#[test]
fn qualisys_calibration_triangulates_real_detections() {
    let Some(root) = test_data("pose2sim_demo_multiperson") else {
        return;
    };
    let cams = qualisys::read_qualisys(&root.join("calibration/Calib.qca.txt")).unwrap();
    assert_eq!(cams.len(), 4);
    assert_eq!((cams[0].width, cams[0].height), (1088, 1920));
    let dets: Vec<_> = cams
        .iter()
        .map(|c| {
            let p = root.join("pose_frame30_movenet").join(openpose::pose_file_name(&c.name, 30));
            openpose::read_frame(&p, 30, Some(Layout::Coco17)).unwrap().0
        })
        .collect();
    // which detection is which person in each camera (datasets/README.md)
    let people = [[0usize, 1, 0, 1], [1, 0, 1, 0]];
    for (with_distortion, bound) in [(false, 20.0), (true, 20.0)] {
        let cams: Vec<Camera> = cams
            .iter()
            .map(|c| Camera {
                distortion: if with_distortion { c.distortion } else { Distortion::none() },
                ..c.clone()
            })
            .collect();
        for person in people {
            let mut errors = Vec::new();
            for j in 0..17 {
                let views: Vec<View> = (0..4)
                    .filter_map(|c| {
                        let k = dets[c][person[c]].keypoints[j];
                        (k.c > 0.3).then(|| View {
                            camera: &cams[c],
                            pose: cams[c].pose(0),
                            pixel: Vector2::new(k.x as f64, k.y as f64),
                            weight: k.c as f64,
                        })
                    })
                    .collect();
                if views.len() < 3 {
                    continue;
                }
                let x = triangulate_dlt(&views).expect("in front of all cameras");
                for v in &views {
                    errors.push((project(v.camera, 0, x).unwrap() - v.pixel).norm());
                }
            }
            let m = median(errors.clone());
            eprintln!(
                "person {person:?} distortion={with_distortion}: median reprojection {m:.1} px over {}",
                errors.len()
            );
            assert!(errors.len() > 30, "too few joints triangulated");
            assert!(m < bound, "median reprojection {m:.1} px: the Qualisys conversion is wrong");
        }
    }
}

/// OpenCV XML proved by projecting MultiviewX ground positions to the boxes' bottom centres, on a
/// scene folder arranged the Pose2Sim way (calibration/intrinsic|extrinsic, images/<cam>/).
#[test]
fn multiviewx_ground_positions_project_to_box_bottoms() {
    let Some(root) = test_data("multiviewx_sample") else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let scene_dir = dir.path();
    std::os::unix::fs::symlink(root.join("calibrations"), scene_dir.join("calibration")).unwrap();
    std::fs::create_dir(scene_dir.join("images")).unwrap();
    for c in 1..=6 {
        std::os::unix::fs::symlink(root.join(format!("Image_subsets/C{c}")), scene_dir.join(format!("images/C{c}")))
            .unwrap();
    }
    let scene = troupe::ingest::open_scene(scene_dir).unwrap();
    let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["C1", "C2", "C3", "C4", "C5", "C6"]);
    assert!(scene.cameras.iter().all(|c| (c.width, c.height) == (1920, 1080) && c.calibrated));
    assert_eq!(scene.frames, vec![10; 6]);
    for (c, cam) in scene.cameras.iter().enumerate() {
        let (mut errs, mut behind) = (Vec::new(), 0);
        for f in 1..=10 {
            let people =
                wildtrack::read_position_annotations(&root.join(format!("annotations_positions/{f:05}.json"))).unwrap();
            for p in people {
                let Some(b) = p.boxes.get(c).copied().flatten() else {
                    continue;
                };
                let g = wildtrack::multiviewx_ground_position(p.position);
                let Some(px) = project(cam, 0, Vector3::new(g[0], g[1], g[2])) else {
                    behind += 1;
                    continue;
                };
                errs.push((px - Vector2::new(((b.left + b.right) / 2.0) as f64, b.bottom as f64)).norm());
                // a head 1.6 m up projects above the feet: the world's z is up
                let head = project(cam, 0, Vector3::new(g[0], g[1], 1.6)).unwrap();
                assert!(head.y < px.y);
            }
        }
        assert_eq!(behind, 0, "{}: ground positions behind the camera", cam.name);
        let m = median(errs.clone());
        eprintln!("{}: median {m:.1} px over {} boxes", cam.name, errs.len());
        assert!(errs.len() > 50);
        assert!(m < 10.0, "{}: ground positions land {m:.1} px from the box bottoms", cam.name);
    }
}

/// Panoptic JSON proved by projecting the 3D ground truth into the HD cameras.
#[test]
fn panoptic_ground_truth_projects_into_hd_cameras() {
    let Some(root) = test_data("panoptic_mmpose/160906_band1") else {
        return;
    };
    let cams = panoptic::read_panoptic_calibration(&root.join("calibration_160906_band1.json"), &["hd"]).unwrap();
    assert_eq!(cams.len(), 31);
    assert!(cams.iter().all(|c| (c.width, c.height) == (1920, 1080)));
    let mut files: Vec<_> =
        std::fs::read_dir(root.join("hdPose3d_stage1_coco19")).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    let (mut inside, mut total) = (0usize, 0usize);
    for f in &files {
        for body in panoptic::read_panoptic_bodies(f).unwrap() {
            // people stand in the dome: at human height (Panoptic's y points down, units now metres)
            let neck = body.joints[0].expect("neck");
            assert!(neck.norm() < 5.0, "{neck:?}");
            for cam in &cams {
                for x in body.joints.iter().flatten() {
                    total += 1;
                    if let Some(p) = project(cam, 0, *x) {
                        if p.x >= 0.0 && p.y >= 0.0 && p.x < cam.width as f64 && p.y < cam.height as f64 {
                            inside += 1;
                        }
                    }
                }
            }
        }
    }
    let frac = inside as f64 / total as f64;
    eprintln!("{inside}/{total} ground-truth joints fall inside the HD images ({:.1} %)", 100.0 * frac);
    // the dome's HD cameras all look at the centre: most joints are seen by most cameras
    assert!(frac > 0.8, "{frac}");
}

/// The Pose2Sim demo's mp4: probe, decode frame 30 at full size, sequential reading agrees with seeking.
#[test]
fn pose2sim_video_decodes_and_seeks() {
    let Some(root) = test_data("pose2sim_demo_multiperson") else {
        return;
    };
    let p = root.join("videos/cam01.mp4");
    let info = video::probe(&p).unwrap();
    assert_eq!((info.width, info.height, info.frames), (1088, 1920, 100));
    assert!((info.fps - 60.0).abs() < 1e-9);
    let f30 = video::decode_frame(&p, 30).unwrap();
    assert_eq!((f30.index, f30.width, f30.height, f30.data.len()), (30, 1088, 1920, 1088 * 1920 * 3));
    let mut r = video::VideoReader::open(&p, None).unwrap();
    let mut seq = None;
    let mut count = 0;
    while let Some(f) = r.next_frame().unwrap() {
        assert_eq!(f.index, count, "frames come in order");
        if f.index == 30 {
            seq = Some(f.clone());
        }
        count += 1;
    }
    assert_eq!(count, 100);
    let seq = seq.unwrap();
    assert_eq!(seq.data, f30.data, "seeking and reading from the start give the same frame 30");
    // frame 30 differs from frame 0 (it is really another frame)
    let f0 = video::decode_frame(&p, 0).unwrap();
    let diff: u64 = f0.data.iter().zip(&f30.data).map(|(a, b)| (*a as i32 - *b as i32).unsigned_abs() as u64).sum();
    assert!(diff > 1000);
    // scaled decoding for proxies / display
    let mut small = video::VideoReader::open(&p, Some((272, 480))).unwrap();
    let s = small.next_frame().unwrap().unwrap();
    assert_eq!(s.data.len(), 272 * 480 * 3);
}

#[test]
fn truncated_mp4_is_a_named_error() {
    let Some(root) = test_data("pose2sim_demo_multiperson") else {
        return;
    };
    let bytes = std::fs::read(root.join("videos/cam01.mp4")).unwrap();
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("cut.mp4");
    std::fs::write(&p, &bytes[..bytes.len() / 3]).unwrap();
    let e = match video::VideoReader::open(&p, None) {
        Err(e) => e.to_string(),
        Ok(mut r) => {
            // the moov atom may survive; then decoding must end early or fail, never panic
            let mut n = 0;
            loop {
                match r.next_frame() {
                    Ok(Some(_)) => n += 1,
                    Ok(None) => break format!("ended after {n} frames"),
                    Err(e) => break e.to_string(),
                }
            }
        }
    };
    assert!(e.contains("cut.mp4") || e.starts_with("ended after"), "{e}");
}
