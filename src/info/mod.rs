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

pub fn report(scene: &Scene) -> SceneReport {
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
                gt_reprojection_px: None,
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
            "{:<12} {:>11} {:>7} {:>7} {:>7} {:>11} {:>10}  {}",
            "camera", "size", "fps", "frames", "media", "detections", "gt reproj", "notes"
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
