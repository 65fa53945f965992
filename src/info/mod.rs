//! `troupe info`: what a scene folder holds, as a report the CLI prints as text or JSON.

use crate::scene::{MediaSource, Scene};
use serde::Serialize;

#[derive(Debug, Serialize)]
pub struct SceneReport {
    pub root: String,
    pub calibration: Option<String>,
    pub layout: Option<String>,
    pub cameras: Vec<CameraReport>,
    pub detections: usize,
    pub warnings: Vec<String>,
}

#[derive(Debug, Serialize)]
pub struct CameraReport {
    pub name: String,
    pub width: u32,
    pub height: u32,
    pub fps: f64,
    pub frames: usize,
    /// `video`, `images` or `none`.
    pub media: String,
    pub media_path: Option<String>,
    pub calibrated: bool,
    pub moving: bool,
    pub detections: usize,
    /// Frames with at least one detection.
    pub frames_with_detections: usize,
    /// Mean reprojection error (px) of ground-truth 3D joints against their detections, where the scene has `gt/`.
    pub gt_reprojection_px: Option<f64>,
}

/// Mean pixel distance between the projected `gt/skeletons3d.csv` joints and the keypoints (confidence
/// > 0.4) of the detections `gt/identities.csv` gives them, per camera; `None` without ground truth.
pub fn gt_reprojection(scene: &Scene) -> Vec<Option<f64>> {
    use crate::io::truth_csv::{read_identities, read_offsets, read_skeletons};
    let none = vec![None; scene.cameras.len()];
    let gt = scene.root.join("gt");
    let (Some(layout), true) = (scene.layout, gt.join("skeletons3d.csv").exists()) else { return none };
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let (Ok(ids), Ok(offsets), Ok(rows)) = (
        read_identities(&gt.join("identities.csv"), &names),
        read_offsets(&gt.join("offsets.json")),
        read_skeletons(&gt.join("skeletons3d.csv")),
    ) else {
        return none;
    };
    let mut skel: std::collections::HashMap<(i64, i64), Vec<Option<nalgebra::Vector3<f64>>>> = Default::default();
    for r in rows {
        if let Some(j) = layout.joint_index(&r.joint) {
            skel.entry((r.person, r.frame)).or_insert_with(|| vec![None; layout.joint_count()])[j] =
                Some(nalgebra::Vector3::from(r.xyz));
        }
    }
    let mut sums = vec![(0.0f64, 0usize); scene.cameras.len()];
    for r in ids.iter().filter(|r| r.person >= 0) {
        let cam = &scene.cameras[r.camera];
        let Some(off) = offsets.get(&cam.name).copied().flatten() else { continue };
        let t = (r.frame as f64 * scene.timeline.reference_fps / scene.timeline.fps[r.camera] + off).round() as i64;
        let (Some(joints), Some(det)) = (skel.get(&(r.person, t)), scene.poses[r.camera].at(r.frame).get(r.detection))
        else {
            continue;
        };
        for (k, x) in det.keypoints.iter().zip(joints) {
            if let (true, Some(x)) = (k.c > 0.4, x) {
                if let Some(p) = crate::geometry::project(cam, r.frame, *x) {
                    sums[r.camera].0 += ((p.x - k.x as f64).powi(2) + (p.y - k.y as f64).powi(2)).sqrt();
                    sums[r.camera].1 += 1;
                }
            }
        }
    }
    sums.into_iter().map(|(s, n)| (n > 0).then(|| s / n as f64)).collect()
}

pub fn report(scene: &Scene) -> SceneReport {
    let reprojection = gt_reprojection(scene);
    let cameras = scene
        .cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let (media, media_path) = match &scene.media[i] {
                Some(MediaSource::Video(p)) => ("video", Some(p.display().to_string())),
                Some(MediaSource::Images(v)) => {
                    ("images", v.first().and_then(|p| p.parent()).map(|p| p.display().to_string()))
                }
                None => ("none", None),
            };
            CameraReport {
                name: c.name.clone(),
                width: c.width,
                height: c.height,
                fps: scene.timeline.fps[i],
                frames: scene.frames[i],
                media: media.into(),
                media_path,
                calibrated: c.calibrated,
                moving: c.is_moving(),
                detections: scene.poses[i].detection_count(),
                frames_with_detections: scene.poses[i].frames.iter().filter(|f| !f.is_empty()).count(),
                gt_reprojection_px: reprojection[i],
            }
        })
        .collect();
    SceneReport {
        root: scene.root.display().to_string(),
        calibration: scene.calibration_source.as_ref().map(|p| p.display().to_string()),
        layout: scene.layout.map(|l| l.name().to_string()),
        cameras,
        detections: scene.detection_count(),
        warnings: scene.warnings.clone(),
    }
}

impl SceneReport {
    /// The human-readable table `troupe info` prints.
    pub fn to_text(&self) -> String {
        use std::fmt::Write as _;
        let mut s = String::new();
        let _ = writeln!(s, "scene        {}", self.root);
        let _ = writeln!(s, "calibration  {}", self.calibration.as_deref().unwrap_or("none (uncalibrated)"));
        let _ = writeln!(s, "layout       {}", self.layout.as_deref().unwrap_or("no poses"));
        let _ = writeln!(s, "detections   {}", self.detections);
        let _ = writeln!(s);
        let _ = writeln!(
            s,
            "{:<12} {:>11} {:>7} {:>7} {:>7} {:>11} {:>10}  notes",
            "camera", "size", "fps", "frames", "media", "detections", "gt reproj"
        );
        for c in &self.cameras {
            let mut notes = Vec::new();
            if !c.calibrated {
                notes.push("uncalibrated");
            }
            if c.moving {
                notes.push("moving");
            }
            let reproj = c.gt_reprojection_px.map(|e| format!("{e:.2} px")).unwrap_or_else(|| "-".into());
            let _ = writeln!(
                s,
                "{:<12} {:>11} {:>7.2} {:>7} {:>7} {:>11} {:>10}  {}",
                c.name,
                format!("{}×{}", c.width, c.height),
                c.fps,
                c.frames,
                c.media,
                c.detections,
                reproj,
                notes.join(", ")
            );
        }
        for w in &self.warnings {
            let _ = writeln!(s, "warning: {w}");
        }
        s
    }
}
