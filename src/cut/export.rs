//! Edit lists of a cut, so editors can open it in Resolve / Premiere / any OTIO tool and re-edit it:
//! CMX 3600 EDL and OpenTimelineIO JSON. Each shot is a clip of its camera's footage whose source
//! timecode is that camera's own time (its frame = reference frame − its sync offset).

use super::CutFrame;
use crate::scene::{MediaSource, Scene};
use std::fmt::Write as _;

/// One shot: a camera over reference frames `[start, end]` and the camera frames they show.
#[derive(Debug, Clone, PartialEq)]
pub struct Shot {
    pub camera: usize,
    pub start: i64,
    pub end: i64,
    pub source_start: f64,
}

pub fn shots(scene: &Scene, cut: &[CutFrame]) -> Vec<Shot> {
    let mut out: Vec<Shot> = Vec::new();
    for f in cut {
        match out.last_mut() {
            Some(s) if s.camera == f.camera && s.end + 1 == f.frame => s.end = f.frame,
            _ => {
                let src = scene.timeline.camera_frame(f.camera, f.frame as f64).unwrap_or(0.0);
                out.push(Shot { camera: f.camera, start: f.frame, end: f.frame, source_start: src });
            }
        }
    }
    out
}

/// HH:MM:SS:FF at an integer frame rate (non-drop).
fn timecode(frame: i64, fps: f64) -> String {
    let rate = fps.round().max(1.0) as i64;
    let f = frame.max(0);
    format!("{:02}:{:02}:{:02}:{:02}", f / rate / 3600, f / rate / 60 % 60, f / rate % 60, f % rate)
}

fn media_path(scene: &Scene, cam: usize) -> String {
    match &scene.media[cam] {
        Some(MediaSource::Video(p)) => p.display().to_string(),
        Some(MediaSource::Images(v)) => {
            v.first().and_then(|p| p.parent()).map(|p| p.display().to_string()).unwrap_or_default()
        }
        None => format!("{}.mp4", scene.cameras[cam].name),
    }
}

/// CMX 3600: one video event per shot; record timecode on the reference timeline.
pub fn edl(scene: &Scene, title: &str, shots: &[Shot]) -> String {
    let fps = scene.timeline.reference_fps;
    let first = shots.first().map_or(0, |s| s.start);
    let mut s = format!("TITLE: {title}\nFCM: NON-DROP FRAME\n\n");
    for (i, sh) in shots.iter().enumerate() {
        let cam_fps = scene.timeline.fps[sh.camera];
        let len = sh.end - sh.start + 1;
        let src_len = (len as f64 * cam_fps / fps).round() as i64;
        let src_in = sh.source_start.round() as i64;
        // reel names are at most 8 characters
        let reel: String =
            scene.cameras[sh.camera].name.chars().filter(|c| c.is_ascii_alphanumeric()).take(8).collect();
        let _ = writeln!(
            s,
            "{:03}  {:<8} V     C        {} {} {} {}",
            i + 1,
            reel,
            timecode(src_in, cam_fps),
            timecode(src_in + src_len, cam_fps),
            timecode(sh.start - first, fps),
            timecode(sh.end + 1 - first, fps)
        );
        let _ = writeln!(s, "* FROM CLIP NAME: {}\n", media_path(scene, sh.camera));
    }
    s
}

/// OpenTimelineIO (Timeline.1 → Stack.1 → Track.1 of Clip.1 with ExternalReference.1 media).
pub fn otio(scene: &Scene, title: &str, shots: &[Shot]) -> String {
    let rt = |v: f64, rate: f64| serde_json::json!({"OTIO_SCHEMA": "RationalTime.1", "rate": rate, "value": v});
    let clips: Vec<serde_json::Value> = shots
        .iter()
        .map(|sh| {
            let cam_fps = scene.timeline.fps[sh.camera];
            let len = (sh.end - sh.start + 1) as f64 * cam_fps / scene.timeline.reference_fps;
            let path = media_path(scene, sh.camera);
            let url = if path.starts_with('/') { format!("file://{path}") } else { path };
            serde_json::json!({
                "OTIO_SCHEMA": "Clip.1",
                "name": scene.cameras[sh.camera].name,
                "metadata": {"troupe": {"reference_start": sh.start, "reference_end": sh.end}},
                "source_range": {"OTIO_SCHEMA": "TimeRange.1", "start_time": rt(sh.source_start.round(), cam_fps), "duration": rt(len.round(), cam_fps)},
                "media_reference": {"OTIO_SCHEMA": "ExternalReference.1", "name": "", "target_url": url, "available_range": null, "metadata": {}},
                "effects": [],
                "markers": [],
                "enabled": true
            })
        })
        .collect();
    let timeline = serde_json::json!({
        "OTIO_SCHEMA": "Timeline.1",
        "name": title,
        "metadata": {},
        "global_start_time": null,
        "tracks": {
            "OTIO_SCHEMA": "Stack.1",
            "name": "tracks",
            "metadata": {},
            "source_range": null,
            "effects": [],
            "markers": [],
            "enabled": true,
            "children": [{
                "OTIO_SCHEMA": "Track.1",
                "name": "V1",
                "kind": "Video",
                "metadata": {},
                "source_range": null,
                "effects": [],
                "markers": [],
                "enabled": true,
                "children": clips
            }]
        }
    });
    serde_json::to_string_pretty(&timeline).expect("json") + "\n"
}

#[cfg(test)]
mod tests {
    #[test]
    fn timecodes() {
        assert_eq!(super::timecode(0, 30.0), "00:00:00:00");
        assert_eq!(super::timecode(30 * 3661 + 7, 30.0), "01:01:01:07");
        assert_eq!(super::timecode(59, 60.0), "00:00:00:59");
    }
}
