//! `troupe synth`: deterministic, its ground truth consistent with its detections, offsets real.

mod common;

use common::median;
use nalgebra::Vector3;
use std::collections::HashMap;
use std::path::Path;
use troupe::geometry::project;
use troupe::io::truth_csv::{read_identities, read_offsets, read_skeletons};
use troupe::synth::{generate, write_scene, SynthParams};

fn params(seed: u64) -> SynthParams {
    SynthParams { seed, people: 8, bystanders: 2, cameras: 4, frames: 60, max_offset: 20, ..Default::default() }
}

fn all_files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push((p.strip_prefix(dir).unwrap().display().to_string(), std::fs::read(&p).unwrap()));
            }
        }
    }
    out.sort();
    out
}

#[test]
fn same_seed_same_bytes_other_seed_other_scene() {
    let (a, b, c) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_scene(&generate(&params(11)), a.path()).unwrap();
    write_scene(&generate(&params(11)), b.path()).unwrap();
    write_scene(&generate(&params(12)), c.path()).unwrap();
    let (fa, fb, fc) = (all_files(a.path()), all_files(b.path()), all_files(c.path()));
    assert!(fa.len() > 200);
    assert!(fa == fb, "same seed, different bytes");
    assert!(fa != fc);
}

/// Projecting gt/skeletons3d.csv through the written calibration lands on the JSON keypoints of the
/// detections gt/identities.csv assigns, within the noise model, at the offset gt/offsets.json gives.
#[test]
fn ground_truth_agrees_with_detections_and_offsets_shift_the_footage() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { moving: true, ..params(5) };
    write_scene(&generate(&p), dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    assert!(scene.cameras.iter().all(|c| c.is_moving()));
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let ids = read_identities(&dir.path().join("gt/identities.csv"), &names).unwrap();
    let offsets = read_offsets(&dir.path().join("gt/offsets.json")).unwrap();
    let layout = scene.layout.unwrap();
    let mut skel: HashMap<(i64, i64), Vec<Vector3<f64>>> = HashMap::new();
    for r in read_skeletons(&dir.path().join("gt/skeletons3d.csv")).unwrap() {
        let v = skel.entry((r.person, r.frame)).or_insert_with(|| vec![Vector3::zeros(); layout.joint_count()]);
        v[layout.joint_index(&r.joint).unwrap()] = Vector3::from(r.xyz);
    }
    assert!(offsets.values().any(|o| o.unwrap() != 0.0), "the scene has offsets");
    let (mut right, mut shifted) = (Vec::new(), Vec::new());
    for r in ids.iter().filter(|r| r.person >= 0) {
        let cam = &scene.cameras[r.camera];
        let off = offsets[&cam.name].unwrap() as i64;
        let det = &scene.poses[r.camera].at(r.frame)[r.detection];
        for (shift, errs) in [(0i64, &mut right), (off, &mut shifted)] {
            // the right reference frame is camera frame + offset; "shifted" ignores the offset
            let t = r.frame as i64 + off - shift;
            let Some(joints) = skel.get(&(r.person, t)) else {
                continue;
            };
            for (k, x) in det.keypoints.iter().zip(joints) {
                if k.c > 0.4 {
                    let px = project(cam, r.frame, *x).unwrap();
                    errs.push(((px.x - k.x as f64).powi(2) + (px.y - k.y as f64).powi(2)).sqrt());
                }
            }
        }
    }
    let m = median(right.clone());
    let mut sorted = right.clone();
    sorted.sort_by(f64::total_cmp);
    let p95 = sorted[sorted.len() * 95 / 100];
    eprintln!(
        "gt reprojection: median {m:.2} px, p95 {p95:.2} px over {} joints; ignoring offsets: median {:.2}",
        right.len(),
        median(shifted.clone())
    );
    assert!(right.len() > 5000);
    // noise σ = 0.8 + 0.3·depth px per axis at 6–10 m: a radial median of about 3.5 px
    assert!(m < 5.0 && p95 < 12.0, "ground truth off the detections: median {m}, p95 {p95}");
    assert!(median(shifted) > 2.0 * m, "offsets do not shift the footage");
}

#[test]
fn a_real_detector_s_imperfections_are_there() {
    let s = generate(&params(9));
    let n_dets: usize = s.detections.iter().map(|d| d.detection_count()).sum();
    let spurious = s.truth.iter().flatten().flatten().filter(|p| **p < 0).count();
    assert!(spurious > 0 && spurious * 20 < n_dets, "{spurious} of {n_dets}");
    // joints go missing (occlusion, frame edges) but most are there
    let (mut vis, mut all) = (0, 0);
    for d in s.detections.iter().flat_map(|t| t.iter()) {
        vis += d.visible_count();
        all += d.keypoints.len();
    }
    let frac = vis as f64 / all as f64;
    assert!(frac > 0.6 && frac < 0.99, "{frac}");
    // order within a frame is not the person order
    let ordered =
        s.truth.iter().flatten().filter(|f| f.len() > 3).filter(|f| f.windows(2).all(|w| w[0] < w[1])).count();
    let multi = s.truth.iter().flatten().filter(|f| f.len() > 3).count();
    assert!(ordered * 4 < multi, "{ordered} of {multi} frames in person order");
}

/// `--render`: each person's pixels lie inside their detection's box (grown by the body's width),
/// the footage decodes to the scene's size and frame count, and a seed gives the same bytes.
#[test]
fn rendered_people_sit_in_their_boxes() {
    let p =
        SynthParams { seed: 8, people: 5, bystanders: 1, cameras: 2, frames: 12, render: true, ..Default::default() };
    let s = generate(&p);
    let cam = &s.cameras[0];
    let (w, h) = (cam.width as usize, cam.height as usize);
    let (mut inside, mut total) = (0usize, 0usize);
    for f in 0..p.frames {
        let mut rgb = vec![0u8; w * h * 3];
        let mut mask = vec![0u16; w * h];
        let bg = troupe::synth::background(cam, cam.pose(f), p.seed);
        troupe::synth::render_frame(&s, 0, f, &bg, &mut rgb, Some(&mut mask));
        for (d, who) in s.detections[0].at(f).iter().zip(&s.truth[0][f]) {
            if *who < 0 || d.visible_count() < 12 {
                continue;
            }
            let b = d.bbox().unwrap();
            let grow = 0.25 * b.height(); // joints are inside the body; its outline is wider
            for y in 0..h {
                for x in 0..w {
                    if mask[y * w + x] as i64 == who + 1 {
                        total += 1;
                        let (xf, yf) = (x as f32, y as f32);
                        if xf >= b.left - grow && xf <= b.right + grow && yf >= b.top - grow && yf <= b.bottom + grow {
                            inside += 1;
                        }
                    }
                }
            }
        }
    }
    assert!(total > 5000, "{total}");
    assert!(inside as f64 > 0.97 * total as f64, "{inside} of {total} pixels inside their person's box");
    let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    write_scene(&s, a.path()).unwrap();
    write_scene(&generate(&p), b.path()).unwrap();
    let v = a.path().join("videos/cam01.mp4");
    assert!(
        std::fs::read(&v).unwrap() == std::fs::read(b.path().join("videos/cam01.mp4")).unwrap(),
        "same seed, different video bytes"
    );
    let info = troupe::io::video::probe(&v).unwrap();
    assert_eq!((info.width, info.height, info.frames, info.fps), (960, 540, 12, 30.0));
    let scene = troupe::ingest::open_scene(a.path()).unwrap();
    assert!(scene.media.iter().all(|m| m.is_some()));
}

/// On rendered footage the pixel trackers vote, and the tracklets they allow stay pure.
#[test]
fn pixel_tracklets_on_rendered_footage_are_pure() {
    for seed in [41, 42] {
        pixel_tracklets_pure(seed);
    }
}

fn pixel_tracklets_pure(seed: u64) {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed, people: 8, bystanders: 1, cameras: 2, frames: 60, render: true, ..Default::default() };
    write_scene(&generate(&p), dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let job = troupe::job::Job::default();
    let votes = troupe::track2d::camera_votes(
        scene.media[0].as_ref().unwrap(),
        &scene.poses[0].frames,
        scene.layout,
        0..usize::MAX,
        &Default::default(),
        &job,
    )
    .unwrap()
    .unwrap();
    let agreeing =
        votes.iter().flatten().filter(|v| v[..2].iter().all(|x| matches!(x, troupe::track2d::Vote::To(_)))).count();
    assert!(agreeing * 2 > scene.poses[0].detection_count(), "LK voted for {agreeing} detections");
    let t = troupe::track2d::tracklets(&scene, &Default::default(), &job).unwrap().unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth: HashMap<_, _> = read_identities(&dir.path().join("gt/identities.csv"), &names)
        .unwrap()
        .into_iter()
        .map(|r| ((r.camera, r.frame, r.detection), r.person))
        .collect();
    let m = troupe::eval::tracklet_metrics(&t, &truth);
    assert!(m.noise_pct <= 1.0 && m.mean_length > 8.0, "{m:?}");
}

/// A shelf between a camera and the only person hides them in the rendered frame (no pixel of
/// theirs in the mask) as it does in the detections; without it they are there.
#[test]
fn a_rendered_occluder_hides_who_stands_behind_it() {
    let p =
        SynthParams { seed: 6, people: 1, bystanders: 0, cameras: 1, frames: 5, render: true, ..Default::default() };
    let mut s = generate(&p);
    let cam = &s.cameras[0];
    let t = s.starts[0] + 2.0 / s.fps(0);
    let at = s.people[0].at(t);
    let c = cam.pose(2).centre();
    let (dx, dy) = (at.x - c.x, at.y - c.y);
    let mid = Vector3::new(c.x + 0.5 * dx, c.y + 0.5 * dy, 0.0);
    let (w, h) = (cam.width as usize, cam.height as usize);
    let bg = troupe::synth::background(cam, cam.pose(2), 6);
    let mut rgb = vec![0u8; w * h * 3];
    let mut mask = vec![0u16; w * h];
    let seen = |s: &troupe::synth::SynthScene, rgb: &mut Vec<u8>, mask: &mut Vec<u16>| {
        troupe::synth::render_frame(s, 0, 2, &bg, rgb, Some(mask));
        mask.iter().filter(|m| **m == 1).count()
    };
    assert!(seen(&s, &mut rgb, &mut mask) > 500, "the person is in view without the shelf");
    // 3 m wide, 2.6 m high, across the line of sight halfway
    s.occluders = vec![troupe::synth::Occluder {
        centre: mid,
        half: Vector3::new(1.5, 0.25, 1.3),
        yaw: dy.atan2(dx) + std::f64::consts::FRAC_PI_2,
    }];
    assert_eq!(seen(&s, &mut rgb, &mut mask), 0, "hidden behind the shelf");
}
