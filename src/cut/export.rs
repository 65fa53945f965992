//! What an editor opens: the cut as a **multicam** — every synchronised camera an angle, the cut as
//! angle selections — so it can be re-cut by hand, and as flat edit lists.
//! - FCPXML 1.9 (Final Cut Pro; DaVinci Resolve reads it): a `multicam` media of `mc-angle`s, one
//!   per camera placed at its sync offset, and a project whose spine is `mc-clip`s selecting the
//!   angle of each shot; a second project holds the same cut as plain `asset-clip`s (readers
//!   without multicam support, e.g. OpenTimelineIO's adapter, see that one).
//! - FCP 7 XML (xmeml 5; Premiere, Resolve): a sequence of the stacked, synchronised angles (one
//!   track per camera: Premiere's "Multi-Camera → Enable" on it nested makes it a multicam source)
//!   and the cut's sequence.
//! - OpenTimelineIO: one track per angle (at its offset) and the cut track on top, each cut clip's
//!   angle in its metadata.
//! - CMX 3600 EDL: the flattened list.
//!
//! Times: the multicam's timeline is the reference timeline from the earliest camera start; a
//! camera's frame at reference frame t is t − its offset (rounded to a whole frame: editors place
//! clips on frame boundaries), scaled by the frame-rate ratio.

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

/// A camera's sync offset as the exports place it: a whole reference frame.
fn placed(scene: &Scene, cam: usize) -> Option<i64> {
    scene.timeline.offsets[cam].map(|o| o.round() as i64)
}

/// Camera frame of reference frame `t` with the whole-frame offset.
fn source_frame(scene: &Scene, cam: usize, t: i64) -> f64 {
    let off = placed(scene, cam).unwrap_or(0);
    (t - off) as f64 * scene.timeline.fps[cam] / scene.timeline.reference_fps
}

/// The cut's shots; frames where the chosen camera has no footage (before its first frame or
/// after its last) are left out: there is nothing of it to show there.
pub fn shots(scene: &Scene, cut: &[CutFrame]) -> Vec<Shot> {
    let mut out: Vec<Shot> = Vec::new();
    let has_footage = |f: &CutFrame| {
        let k = source_frame(scene, f.camera, f.frame).round();
        placed(scene, f.camera).is_some() && k >= 0.0 && (k as usize) < scene.frames[f.camera]
    };
    for f in cut.iter().filter(|f| has_footage(f)) {
        match out.last_mut() {
            Some(s) if s.camera == f.camera && s.end + 1 == f.frame => s.end = f.frame,
            _ => out.push(Shot {
                camera: f.camera,
                start: f.frame,
                end: f.frame,
                source_start: source_frame(scene, f.camera, f.frame),
            }),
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

fn media_url(scene: &Scene, cam: usize) -> String {
    let path = media_path(scene, cam);
    let path = std::path::Path::new(&path);
    let abs = if path.is_absolute() {
        path.to_path_buf()
    } else {
        std::fs::canonicalize(path).unwrap_or_else(|_| path.to_path_buf())
    };
    let s = abs.display().to_string();
    if !abs.is_absolute() {
        return s; // unknown footage: a relative name the editor relinks
    }
    // percent-encode what a file URL cannot carry as is
    let mut url = String::from("file://");
    for b in s.bytes() {
        match b {
            b'A'..=b'Z' | b'a'..=b'z' | b'0'..=b'9' | b'/' | b'-' | b'_' | b'.' | b'~' => url.push(b as char),
            _ => {
                let _ = write!(url, "%{b:02X}");
            }
        }
    }
    url
}

fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
}

/// One camera as an angle of the multicam.
#[derive(Debug, Clone, PartialEq)]
pub struct Angle {
    pub camera: usize,
    pub name: String,
    /// Where the camera's frame 0 lies on the multicam's timeline (reference frames from `origin`).
    pub place: i64,
    /// The camera's frames, and their length in reference frames.
    pub frames: usize,
    pub length: i64,
}

/// The synchronised cameras as angles; cameras that sync could not place are left out (named in
/// `unplaced`: an editor cannot line them up either).
#[derive(Debug, Clone, PartialEq)]
pub struct Multicam {
    /// The reference frame at the multicam's time 0 (the earliest camera start).
    pub origin: i64,
    pub angles: Vec<Angle>,
    pub unplaced: Vec<String>,
    /// The multicam's length in reference frames.
    pub length: i64,
    /// The sound under the cut: the reference camera's (the timeline's camera 0), when its footage
    /// has audio and it is synchronised.
    pub audio: Option<(usize, crate::io::video_writer::AudioInfo)>,
}

/// The reference camera's sound, when its footage has any.
fn reference_audio(scene: &Scene) -> Option<(usize, crate::io::video_writer::AudioInfo)> {
    let Some(MediaSource::Video(p)) = scene.media.first()? else { return None };
    scene.timeline.offsets.first().copied().flatten()?;
    crate::io::video_writer::audio_info(p).map(|a| (0, a))
}

pub fn multicam(scene: &Scene) -> Multicam {
    let tl = &scene.timeline;
    let placed_cams: Vec<(usize, i64)> =
        (0..scene.cameras.len()).filter_map(|c| placed(scene, c).map(|o| (c, o))).collect();
    let origin = placed_cams.iter().map(|x| x.1).min().unwrap_or(0);
    let angles: Vec<Angle> = placed_cams
        .iter()
        .map(|&(c, o)| Angle {
            camera: c,
            name: scene.cameras[c].name.clone(),
            place: o - origin,
            frames: scene.frames[c],
            length: (scene.frames[c] as f64 * tl.reference_fps / tl.fps[c]).round() as i64,
        })
        .collect();
    let unplaced =
        (0..scene.cameras.len()).filter(|c| tl.offsets[*c].is_none()).map(|c| scene.cameras[c].name.clone()).collect();
    let length = angles.iter().map(|a| a.place + a.length).max().unwrap_or(0);
    Multicam { origin, angles, unplaced, length, audio: reference_audio(scene) }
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

fn rt(v: f64, rate: f64) -> serde_json::Value {
    serde_json::json!({"OTIO_SCHEMA": "RationalTime.1", "rate": rate, "value": v})
}

fn range(start: f64, duration: f64, rate: f64) -> serde_json::Value {
    serde_json::json!({"OTIO_SCHEMA": "TimeRange.1", "start_time": rt(start, rate), "duration": rt(duration, rate)})
}

fn otio_clip(scene: &Scene, cam: usize, name: &str, src: (f64, f64), metadata: serde_json::Value) -> serde_json::Value {
    let rate = scene.timeline.fps[cam];
    let available = range(0.0, scene.frames[cam] as f64, rate);
    serde_json::json!({
        "OTIO_SCHEMA": "Clip.1",
        "name": name,
        "metadata": metadata,
        "source_range": range(src.0, src.1, rate),
        "media_reference": {"OTIO_SCHEMA": "ExternalReference.1", "name": scene.cameras[cam].name,
            "target_url": media_url(scene, cam), "available_range": available, "metadata": {}},
        "effects": [],
        "markers": [],
        "enabled": true
    })
}

fn otio_gap(frames: i64, rate: f64) -> serde_json::Value {
    serde_json::json!({"OTIO_SCHEMA": "Gap.1", "name": "", "metadata": {}, "source_range": range(0.0, frames as f64, rate),
        "effects": [], "markers": [], "enabled": true})
}

fn otio_track(name: &str, children: Vec<serde_json::Value>, metadata: serde_json::Value) -> serde_json::Value {
    serde_json::json!({"OTIO_SCHEMA": "Track.1", "name": name, "kind": "Video", "metadata": metadata,
        "source_range": null, "effects": [], "markers": [], "enabled": true, "children": children})
}

/// OpenTimelineIO: the angles, one track each (a gap, then the camera's whole footage, so that
/// the tracks line up in sync), and on top the cut track ("cut"), each clip naming its angle in
/// `metadata.troupe.angle`. The cut track starts at the multicam's time of the first shot.
pub fn otio(scene: &Scene, title: &str, shots: &[Shot]) -> String {
    let fps = scene.timeline.reference_fps;
    let mc = multicam(scene);
    let mut tracks: Vec<serde_json::Value> = mc
        .angles
        .iter()
        .map(|a| {
            let mut children = Vec::new();
            if a.place > 0 {
                children.push(otio_gap(a.place, fps));
            }
            let clip = otio_clip(scene, a.camera, &a.name, (0.0, a.frames as f64), serde_json::json!({}));
            children.push(clip);
            otio_track(&a.name, children, serde_json::json!({"troupe": {"angle": a.name}}))
        })
        .collect();
    let mut cut = Vec::new();
    let mut at = mc.origin;
    for sh in shots {
        if sh.start > at {
            cut.push(otio_gap(sh.start - at, fps));
        }
        let cam_fps = scene.timeline.fps[sh.camera];
        let len = ((sh.end - sh.start + 1) as f64 * cam_fps / fps).round();
        let name = &scene.cameras[sh.camera].name;
        let meta = serde_json::json!({"troupe": {"angle": name, "reference_start": sh.start, "reference_end": sh.end}});
        cut.push(otio_clip(scene, sh.camera, name, (sh.source_start.round(), len), meta));
        at = sh.end + 1;
    }
    tracks.push(otio_track("cut", cut, serde_json::json!({"troupe": {"cut": true}})));
    if let Some((c, _)) = mc.audio {
        // the reference camera's sound, in sync under every angle and the cut
        let a = mc.angles.iter().find(|a| a.camera == c).expect("the reference camera is an angle");
        let mut children = Vec::new();
        if a.place > 0 {
            children.push(otio_gap(a.place, fps));
        }
        children.push(otio_clip(scene, c, &a.name, (0.0, a.frames as f64), serde_json::json!({})));
        let mut track = otio_track("sound", children, serde_json::json!({"troupe": {"sound_of": a.name}}));
        track["kind"] = "Audio".into();
        tracks.push(track);
    }
    let angles: Vec<&str> = mc.angles.iter().map(|a| a.name.as_str()).collect();
    let timeline = serde_json::json!({
        "OTIO_SCHEMA": "Timeline.1",
        "name": title,
        "metadata": {"troupe": {"multicam": {"angles": angles, "origin_reference_frame": mc.origin,
            "unsynchronised": mc.unplaced}, "cut_track": "cut"}},
        "global_start_time": null,
        "tracks": {
            "OTIO_SCHEMA": "Stack.1",
            "name": "tracks",
            "metadata": {},
            "source_range": null,
            "effects": [],
            "markers": [],
            "enabled": true,
            "children": tracks
        }
    });
    serde_json::to_string_pretty(&timeline).expect("json") + "\n"
}

/// A frame rate as FCPXML's frame duration (numerator, denominator in seconds): 30 → 1/30,
/// 29.97 → 1001/30000.
fn frame_duration(fps: f64) -> (i64, i64) {
    let n = fps.round();
    if (fps - n).abs() < 1e-3 {
        (1, n as i64)
    } else {
        let ntsc = (fps * 1.001).round();
        if (fps - ntsc / 1.001).abs() < 1e-3 {
            (1001, ntsc as i64 * 1000)
        } else {
            (1000, (fps * 1000.0).round() as i64)
        }
    }
}

/// `k` frames at `fps` as an FCPXML rational time.
fn fcp_time(k: i64, fps: f64) -> String {
    if k == 0 {
        return "0s".into();
    }
    let (num, den) = frame_duration(fps);
    format!("{}/{}s", k * num, den)
}

/// FCPXML 1.9 (see the module comment). Times are whole frames of the reference rate.
pub fn fcpxml(scene: &Scene, title: &str, shots: &[Shot]) -> String {
    let fps = scene.timeline.reference_fps;
    let mc = multicam(scene);
    let mut s =
        String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!DOCTYPE fcpxml>\n<fcpxml version=\"1.9\">\n");
    s.push_str("  <resources>\n");
    // one format per camera (its size and rate) and the multicam's (the reference camera's)
    let fmt = |c: usize| format!("f{c}");
    for (c, cam) in scene.cameras.iter().enumerate() {
        let (n, d) = frame_duration(scene.timeline.fps[c]);
        let _ = writeln!(
            s,
            "    <format id=\"{}\" frameDuration=\"{n}/{d}s\" width=\"{}\" height=\"{}\"/>",
            fmt(c),
            cam.width,
            cam.height
        );
    }
    let ref_cam = mc.angles.first().map_or(0, |a| a.camera);
    for (c, cam) in scene.cameras.iter().enumerate() {
        let sound = match mc.audio {
            Some((ac, a)) if ac == c => {
                format!(" hasAudio=\"1\" audioSources=\"1\" audioChannels=\"{}\" audioRate=\"{}\"", a.channels, a.rate)
            }
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "    <asset id=\"a{c}\" name=\"{}\" start=\"0s\" duration=\"{}\" hasVideo=\"1\" format=\"{}\" videoSources=\"1\"{sound}>\n      <media-rep kind=\"original-media\" src=\"{}\"/>\n    </asset>",
            xml_escape(&cam.name),
            fcp_time(scene.frames[c] as i64, scene.timeline.fps[c]),
            fmt(c),
            xml_escape(&media_url(scene, c))
        );
    }
    let mc_name = format!("{title} multicam");
    let _ = writeln!(
        s,
        "    <media id=\"mc\" name=\"{}\">\n      <multicam format=\"{}\" tcStart=\"0s\" tcFormat=\"NDF\">",
        xml_escape(&mc_name),
        fmt(ref_cam)
    );
    for a in &mc.angles {
        let _ = writeln!(s, "        <mc-angle name=\"{0}\" angleID=\"{0}\">", xml_escape(&a.name));
        if a.place > 0 {
            let _ = writeln!(
                s,
                "          <gap name=\"Gap\" offset=\"0s\" start=\"0s\" duration=\"{}\"/>",
                fcp_time(a.place, fps)
            );
        }
        let _ = writeln!(
            s,
            "          <asset-clip ref=\"a{}\" name=\"{}\" offset=\"{}\" start=\"0s\" duration=\"{}\" format=\"{}\" tcFormat=\"NDF\"/>",
            a.camera,
            xml_escape(&a.name),
            fcp_time(a.place, fps),
            fcp_time(a.frames as i64, scene.timeline.fps[a.camera]),
            fmt(a.camera)
        );
        s.push_str("        </mc-angle>\n");
    }
    s.push_str("      </multicam>\n    </media>\n  </resources>\n");
    let first = shots.first().map_or(0, |sh| sh.start);
    let duration = shots.last().map_or(0, |sh| sh.end + 1 - first);
    let _ = writeln!(s, "  <library>\n    <event name=\"{}\">", xml_escape(title));
    let sequence_open = |s: &mut String, name: &str| {
        let _ = writeln!(
            s,
            "      <project name=\"{}\">\n        <sequence format=\"{}\" duration=\"{}\" tcStart=\"0s\" tcFormat=\"NDF\">\n          <spine>",
            xml_escape(name),
            fmt(ref_cam),
            fcp_time(duration, fps)
        );
    };
    let gap = |s: &mut String, at: i64, len: i64| {
        let _ = writeln!(
            s,
            "            <gap name=\"Gap\" offset=\"{}\" start=\"0s\" duration=\"{}\"/>",
            fcp_time(at, fps),
            fcp_time(len, fps)
        );
    };
    // the multicam project: each shot an mc-clip showing its camera's angle
    sequence_open(&mut s, title);
    let mut at = first;
    for sh in shots {
        if sh.start > at {
            gap(&mut s, at - first, sh.start - at);
        }
        let name = xml_escape(&scene.cameras[sh.camera].name);
        let _ = writeln!(
            s,
            "            <mc-clip ref=\"mc\" name=\"{}\" offset=\"{}\" start=\"{}\" duration=\"{}\">\n{}            </mc-clip>",
            xml_escape(&mc_name),
            fcp_time(sh.start - first, fps),
            fcp_time(sh.start - mc.origin, fps),
            fcp_time(sh.end + 1 - sh.start, fps),
            // the picture of the shot's angle; the sound of the reference camera's, throughout
            match mc.audio.map(|a| a.0) {
                Some(ac) if ac != sh.camera => format!(
                    "              <mc-source angleID=\"{}\" srcEnable=\"audio\"/>\n              <mc-source angleID=\"{name}\" srcEnable=\"video\"/>\n",
                    xml_escape(&scene.cameras[ac].name)
                ),
                _ => format!("              <mc-source angleID=\"{name}\" srcEnable=\"all\"/>\n"),
            }
        );
        at = sh.end + 1;
    }
    s.push_str("          </spine>\n        </sequence>\n      </project>\n");
    // the same cut flattened: each shot an asset-clip of its camera's footage
    sequence_open(&mut s, &format!("{title} (flattened)"));
    let mut at = first;
    for (i, sh) in shots.iter().enumerate() {
        if sh.start > at {
            gap(&mut s, at - first, sh.start - at);
        }
        let cam_fps = scene.timeline.fps[sh.camera];
        let len = ((sh.end - sh.start + 1) as f64 * cam_fps / fps).round() as i64;
        let start = sh.source_start.round() as i64;
        // with the reference camera's sound: the pictures only, and that sound as one clip
        // connected below the first shot (its offset in the first clip's own time), under the cut
        let sound = mc.audio.filter(|_| i == 0).map(|(c, _)| {
            let src = source_frame(scene, c, first).round() as i64;
            let len = (duration as f64 * scene.timeline.fps[c] / fps).round() as i64;
            format!(
                ">\n              <asset-clip ref=\"a{c}\" name=\"{} (sound)\" lane=\"-1\" offset=\"{}\" start=\"{}\" duration=\"{}\" format=\"{}\" tcFormat=\"NDF\" srcEnable=\"audio\"/>\n            </asset-clip",
                xml_escape(&scene.cameras[c].name),
                fcp_time(start, cam_fps),
                fcp_time(src, scene.timeline.fps[c]),
                fcp_time(len, scene.timeline.fps[c]),
                fmt(c)
            )
        });
        let _ = writeln!(
            s,
            "            <asset-clip ref=\"a{}\" name=\"{}\" offset=\"{}\" start=\"{}\" duration=\"{}\" format=\"{}\" tcFormat=\"NDF\"{}{}>",
            sh.camera,
            xml_escape(&scene.cameras[sh.camera].name),
            fcp_time(sh.start - first, fps),
            fcp_time(start, cam_fps),
            fcp_time(len, cam_fps),
            fmt(sh.camera),
            if mc.audio.is_some() { " srcEnable=\"video\"" } else { "" },
            sound.unwrap_or_else(|| "/".into())
        );
        at = sh.end + 1;
    }
    s.push_str("          </spine>\n        </sequence>\n      </project>\n    </event>\n  </library>\n</fcpxml>\n");
    s
}

/// `<rate>` of FCP 7 XML: an integer timebase and whether it is NTSC (×1000/1001).
fn xmeml_rate(fps: f64) -> String {
    let (num, den) = frame_duration(fps);
    let (base, ntsc) = if num == 1001 { (den / 1000, "TRUE") } else { ((fps.round()) as i64, "FALSE") };
    format!("<rate><timebase>{base}</timebase><ntsc>{ntsc}</ntsc></rate>")
}

/// FCP 7 XML (xmeml version 5), see the module comment. The angles' sequence comes first; the
/// cut's clips refer to the same `file` elements.
pub fn xmeml(scene: &Scene, title: &str, shots: &[Shot]) -> String {
    let fps = scene.timeline.reference_fps;
    let mc = multicam(scene);
    let rate = xmeml_rate(fps);
    let mut s = String::from("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<!DOCTYPE xmeml>\n<xmeml version=\"5\">\n");
    let _ = writeln!(s, "  <project>\n    <name>{}</name>\n    <children>", xml_escape(title));
    let mut defined = vec![false; scene.cameras.len()];
    let mut file = |s: &mut String, c: usize, indent: &str| {
        if std::mem::replace(&mut defined[c], true) {
            let _ = writeln!(s, "{indent}<file id=\"file-{c}\"/>");
            return;
        }
        let cam = &scene.cameras[c];
        let path = media_path(scene, c);
        let base = std::path::Path::new(&path).file_name().map(|n| n.to_string_lossy().to_string()).unwrap_or(path);
        let sound = match mc.audio {
            Some((ac, a)) if ac == c => format!(
                "<audio><channelcount>{}</channelcount><samplecharacteristics><samplerate>{}</samplerate></samplecharacteristics></audio>",
                a.channels, a.rate
            ),
            _ => String::new(),
        };
        let _ = writeln!(
            s,
            "{indent}<file id=\"file-{c}\">\n{indent}  <name>{}</name>\n{indent}  <pathurl>{}</pathurl>\n{indent}  {}\n{indent}  <duration>{}</duration>\n{indent}  <media><video><samplecharacteristics><width>{}</width><height>{}</height></samplecharacteristics></video>{sound}</media>\n{indent}</file>",
            xml_escape(&base),
            xml_escape(&media_url(scene, c)),
            xmeml_rate(scene.timeline.fps[c]),
            scene.frames[c],
            cam.width,
            cam.height
        );
    };
    let clipitem = |s: &mut String, id: &str, c: usize, tl: (i64, i64), src: (i64, i64)| {
        let _ = writeln!(
            s,
            "            <clipitem id=\"{id}\">\n              <name>{}</name>\n              <duration>{}</duration>\n              {}\n              <start>{}</start>\n              <end>{}</end>\n              <in>{}</in>\n              <out>{}</out>",
            xml_escape(&scene.cameras[c].name),
            scene.frames[c],
            xmeml_rate(scene.timeline.fps[c]),
            tl.0,
            tl.1,
            src.0,
            src.1
        );
    };
    let (w, h) =
        mc.angles.first().map_or((1920, 1080), |a| (scene.cameras[a.camera].width, scene.cameras[a.camera].height));
    let seq_open = |s: &mut String, id: &str, name: &str, duration: i64| {
        let _ = writeln!(
            s,
            "      <sequence id=\"{id}\">\n        <name>{}</name>\n        <duration>{duration}</duration>\n        {rate}\n        <media>\n          <video>\n            <format><samplecharacteristics><width>{w}</width><height>{h}</height></samplecharacteristics></format>",
            xml_escape(name)
        );
    };
    // the reference camera's sound: one clip over (timeline start, end) from its frame `src`
    let sound = |s: &mut String, file: &mut dyn FnMut(&mut String, usize, &str), id: &str, tl: (i64, i64), src: i64| {
        let Some((c, _)) = mc.audio else { return };
        let len = ((tl.1 - tl.0) as f64 * scene.timeline.fps[c] / fps).round() as i64;
        s.push_str("          <audio>\n          <track>\n");
        clipitem(s, id, c, tl, (src, src + len));
        file(s, c, "              ");
        s.push_str("              <sourcetrack><mediatype>audio</mediatype><trackindex>1</trackindex></sourcetrack>\n");
        s.push_str("            </clipitem>\n          </track>\n          </audio>\n");
    };
    // the angles, stacked and in sync
    seq_open(&mut s, "angles", &format!("{title} angles"), mc.length);
    for a in &mc.angles {
        s.push_str("          <track>\n");
        clipitem(&mut s, &format!("angle-{}", a.camera), a.camera, (a.place, a.place + a.length), (0, a.frames as i64));
        file(&mut s, a.camera, "              ");
        s.push_str("            </clipitem>\n          </track>\n");
    }
    s.push_str("          </video>\n");
    if let Some(a) = mc.audio.and_then(|(c, _)| mc.angles.iter().find(|a| a.camera == c)) {
        sound(&mut s, &mut file, "angles-sound", (a.place, a.place + a.length), 0);
    }
    s.push_str("        </media>\n      </sequence>\n");
    // the cut, from the first shot
    let first = shots.first().map_or(0, |sh| sh.start);
    let duration = shots.last().map_or(0, |sh| sh.end + 1 - first);
    seq_open(&mut s, "cut", title, duration);
    s.push_str("          <track>\n");
    for (i, sh) in shots.iter().enumerate() {
        let cam_fps = scene.timeline.fps[sh.camera];
        let len = ((sh.end - sh.start + 1) as f64 * cam_fps / fps).round() as i64;
        let src = sh.source_start.round() as i64;
        clipitem(
            &mut s,
            &format!("shot-{}", i + 1),
            sh.camera,
            (sh.start - first, sh.end + 1 - first),
            (src, src + len),
        );
        file(&mut s, sh.camera, "              ");
        s.push_str("            </clipitem>\n");
    }
    s.push_str("          </track>\n          </video>\n");
    if let Some((c, _)) = mc.audio {
        let src = source_frame(scene, c, first).round() as i64;
        sound(&mut s, &mut file, "cut-sound", (0, duration), src);
    }
    s.push_str("        </media>\n      </sequence>\n    </children>\n  </project>\n</xmeml>\n");
    s
}

#[cfg(test)]
mod tests {
    #[test]
    fn timecodes() {
        assert_eq!(super::timecode(0, 30.0), "00:00:00:00");
        assert_eq!(super::timecode(30 * 3661 + 7, 30.0), "01:01:01:07");
        assert_eq!(super::timecode(59, 60.0), "00:00:00:59");
    }

    /// With sound on the reference camera: the FCPXML multicam takes its sound under every
    /// shot (and the shot's angle for the picture), FCP 7 XML and OTIO carry it on an audio
    /// track; OpenTimelineIO's adapters still read every file.
    #[test]
    fn the_reference_cameras_sound_carries_into_every_multicam() {
        use crate::scene::MediaSource;
        let dir = tempfile::tempdir().unwrap();
        let mut scene = crate::cut::two_camera_footage(dir.path());
        let Some(MediaSource::Video(v0)) = scene.media[0].clone() else { panic!("rendered footage") };
        let toned = dir.path().join("cam0_sound.mp4");
        crate::io::video_writer::with_test_tone(&v0, &toned, |_| 440.0).unwrap();
        scene.media[0] = Some(MediaSource::Video(toned));
        let cut: Vec<super::CutFrame> = (5..25)
            .map(|f| super::CutFrame { frame: f, camera: if f < 15 { 1 } else { 0 }, cost: 0.0, visible: true })
            .collect();
        let shots = super::shots(&scene, &cut);
        let fcp = super::fcpxml(&scene, "p", &shots);
        let dtd = || roxmltree::ParsingOptions { allow_dtd: true, ..Default::default() };
        let doc = roxmltree::Document::parse_with_options(&fcp, dtd()).unwrap();
        let asset = doc.descendants().find(|n| n.has_tag_name("asset") && n.attribute("id") == Some("a0")).unwrap();
        assert_eq!((asset.attribute("hasAudio"), asset.attribute("audioChannels")), (Some("1"), Some("1")));
        let clips: Vec<_> = doc.descendants().filter(|n| n.has_tag_name("mc-clip")).collect();
        assert_eq!(clips.len(), 2);
        let sources = |n: &roxmltree::Node| -> Vec<(String, String)> {
            n.children()
                .filter(|c| c.has_tag_name("mc-source"))
                .map(|c| (c.attribute("angleID").unwrap().into(), c.attribute("srcEnable").unwrap().into()))
                .collect()
        };
        let (c0, c1) = (scene.cameras[0].name.clone(), scene.cameras[1].name.clone());
        assert_eq!(sources(&clips[0]), vec![(c0.clone(), "audio".into()), (c1, "video".into())]);
        assert_eq!(sources(&clips[1]), vec![(c0.clone(), "all".into())]);
        let flat = doc
            .descendants()
            .find(|n| n.has_tag_name("project") && n.attribute("name") == Some("p (flattened)"))
            .unwrap();
        let sound = flat.descendants().find(|n| n.attribute("lane") == Some("-1")).unwrap();
        assert_eq!(
            (
                sound.attribute("ref"),
                sound.attribute("srcEnable"),
                sound.attribute("start"),
                sound.attribute("duration")
            ),
            (Some("a0"), Some("audio"), Some("5/30s"), Some("20/30s")),
            "the reference camera's sound from reference frame 5, under the whole cut"
        );
        assert_eq!(sound.parent().unwrap().attribute("offset"), Some("0s"), "connected to the first shot");
        let xml = super::xmeml(&scene, "p", &shots);
        let doc = roxmltree::Document::parse_with_options(&xml, dtd()).unwrap();
        let seq = doc.descendants().find(|n| n.has_tag_name("sequence") && n.attribute("id") == Some("cut")).unwrap();
        let audio =
            seq.descendants().find(|n| n.has_tag_name("audio") && n.parent().unwrap().has_tag_name("media")).unwrap();
        let item = audio.descendants().find(|n| n.has_tag_name("clipitem")).unwrap();
        let num =
            |tag: &str| item.children().find(|c| c.has_tag_name(tag)).unwrap().text().unwrap().parse::<i64>().unwrap();
        assert_eq!(
            (num("start"), num("end"), num("in")),
            (0, 20, 5),
            "the sound under the whole cut, from reference frame 5"
        );
        let otio: serde_json::Value = serde_json::from_str(&super::otio(&scene, "p", &shots)).unwrap();
        let tracks = otio["tracks"]["children"].as_array().unwrap();
        let sound = tracks.iter().find(|t| t["kind"] == "Audio").unwrap();
        assert_eq!(sound["children"].as_array().unwrap().last().unwrap()["name"], c0.as_str());
        // the independent readers take them too
        for (ext, text) in [
            ("otio", super::otio(&scene, "p", &shots)),
            ("fcpxml", fcp),
            ("xml", xml),
            ("edl", super::edl(&scene, "p", &shots)),
        ] {
            std::fs::write(dir.path().join(format!("p.{ext}")), text).unwrap();
        }
        let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/readers/read_exports.py");
        if let Ok(o) = std::process::Command::new("python3").arg(&script).arg(dir.path()).arg("p").arg("30").output() {
            if o.status.code() != Some(3) {
                assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
                let got: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
                let sound = &got["fcpxml_adapter"]["sound"];
                assert_eq!((sound[0][0].as_i64(), sound[0][1].as_i64()), (Some(0), Some(20)), "{sound}");
            }
        }
    }

    #[test]
    fn frames_without_the_cameras_footage_are_left_out_of_the_shots() {
        let dir = tempfile::tempdir().unwrap();
        let p = crate::synth::SynthParams { people: 1, bystanders: 0, cameras: 2, frames: 30, ..Default::default() };
        crate::synth::write_scene(&crate::synth::generate(&p), dir.path()).unwrap();
        let mut scene = crate::ingest::open_scene(dir.path()).unwrap();
        scene.timeline.offsets = vec![Some(0.0), Some(3.0)];
        // camera 1 for reference frames 0..10: its footage begins at reference frame 3
        let cut: Vec<super::CutFrame> = (0..35)
            .map(|f| super::CutFrame { frame: f, camera: usize::from(f < 10), cost: 0.0, visible: true })
            .collect();
        let shots = super::shots(&scene, &cut);
        assert_eq!(shots[0].start, 3);
        assert_eq!(shots[0].source_start, 0.0);
        assert_eq!(shots.last().unwrap().end, 29, "camera 0's footage ends at frame 29");
        // the EDL's source and record lengths agree on every event
        let edl = super::edl(&scene, "p", &shots);
        let frames = |tc: &str| {
            let v: Vec<i64> = tc.split(':').map(|x| x.parse().unwrap()).collect();
            ((v[0] * 60 + v[1]) * 60 + v[2]) * 30 + v[3]
        };
        for line in edl.lines().filter(|l| l.starts_with("00")) {
            let f: Vec<&str> = line.split_whitespace().collect();
            assert_eq!(frames(f[5]) - frames(f[4]), frames(f[7]) - frames(f[6]), "{line}");
        }
    }

    #[test]
    fn fcpxml_times_are_exact_frames() {
        assert_eq!(super::frame_duration(30.0), (1, 30));
        assert_eq!(super::frame_duration(30000.0 / 1001.0), (1001, 30000));
        assert_eq!(super::frame_duration(25.0), (1, 25));
        assert_eq!(super::fcp_time(123, 30.0), "123/30s");
        assert_eq!(super::fcp_time(10, 30000.0 / 1001.0), "10010/30000s");
        assert_eq!(super::fcp_time(0, 30.0), "0s");
        assert!(super::xmeml_rate(30000.0 / 1001.0).contains("<timebase>30</timebase><ntsc>TRUE</ntsc>"));
    }
}
