//! `--render`: the cut as one video. Each reference frame shows its camera's frame at that time
//! (reference frame − the camera's sync offset), letterboxed to a common size, optionally with the
//! followed person's skeleton and box drawn over it; encoded through ffmpeg-next (H.264 where the
//! system FFmpeg has libx264, else MPEG-4), written to a temp file and renamed when complete.

use super::CutFrame;
use crate::io::error::{FormatError, Result};
use crate::io::video::{RgbFrame, VideoReader};
use crate::io::video_writer::VideoWriter;
use crate::job::{Cancelled, Job};
use crate::scene::{MediaSource, Scene};
use std::path::Path;

/// Frames ahead that are cheaper to decode through than to seek to.
const READ_THROUGH: usize = 30;

#[derive(Debug, Clone)]
pub struct RenderOptions {
    /// Output size; `None`: the largest camera's, at most 1920 wide (even sizes).
    pub size: Option<(u32, u32)>,
    /// Draw the followed person's skeleton and box (`who(camera, frame, detection)` is their id).
    pub overlay: Option<(i64, [u8; 3])>,
    /// Burn in this name and the camera's, top left.
    pub label: Option<String>,
}

#[derive(Debug, Clone, PartialEq)]
pub struct RenderStats {
    pub frames: usize,
    pub width: u32,
    pub height: u32,
    pub codec: String,
    /// Frames shown black: no footage of that camera at that time.
    pub missing: usize,
    /// The camera whose sound the render carries (the reference camera's, when its footage has
    /// audio), or why there is none.
    pub audio: std::result::Result<String, String>,
}

/// One sequential reader per camera, seeking only when the cut jumps.
struct Readers {
    video: Vec<Option<(VideoReader, Option<usize>)>>,
}

impl Readers {
    fn frame(&mut self, scene: &Scene, c: usize, k: usize) -> Result<Option<RgbFrame>> {
        match &scene.media[c] {
            None => Ok(None),
            Some(MediaSource::Images(files)) => match files.get(k) {
                Some(p) => crate::io::images::read_image(p, k).map(Some),
                None => Ok(None),
            },
            Some(MediaSource::Video(path)) => {
                if self.video[c].is_none() {
                    self.video[c] = Some((VideoReader::open(path, None)?, None));
                }
                let (r, last) = self.video[c].as_mut().expect("just opened");
                let ahead = last.is_some_and(|l| k > l && k <= l + READ_THROUGH) || (last.is_none() && k == 0);
                let f = if ahead {
                    let mut got = None;
                    while let Some(f) = r.next_frame()? {
                        if f.index >= k {
                            got = Some(f);
                            break;
                        }
                    }
                    got
                } else {
                    r.seek_frame(k)?
                };
                *last = f.as_ref().map(|f| f.index);
                Ok(f)
            }
        }
    }
}

/// Renders `cut` (frames in order) to `out`. `who` names each detection's person (for the overlay).
pub fn render_cut(
    scene: &Scene,
    cut: &[CutFrame],
    who: &dyn Fn(usize, usize, usize) -> i64,
    out: &Path,
    opts: &RenderOptions,
    job: &Job,
) -> std::result::Result<Result<RenderStats>, Cancelled> {
    if cut.is_empty() {
        return Ok(Err(FormatError::new(out, "the cut is empty: nothing to render")));
    }
    let (w, h) = opts.size.unwrap_or_else(|| {
        let (mw, mh) =
            scene.cameras.iter().map(|c| (c.width, c.height)).max_by_key(|s| s.0 * s.1).unwrap_or((1280, 720));
        let s = (1920.0 / mw as f64).min(1.0);
        ((((mw as f64 * s) as u32) & !1).max(2), (((mh as f64 * s) as u32) & !1).max(2))
    });
    let fps = scene.timeline.reference_fps;
    // the sound of the reference camera (the timeline's camera 0), under every shot
    let reference = 0;
    let audio = match (&scene.media.first().cloned().flatten(), scene.timeline.offsets.first().copied().flatten()) {
        (Some(MediaSource::Video(p)), Some(_)) if crate::io::video_writer::has_audio(p) => {
            let origin = crate::io::video::probe(p).map(|i| i.start_time).unwrap_or(0.0);
            Ok(crate::io::video_writer::AudioSource { path: p.clone(), origin })
        }
        (Some(MediaSource::Video(_)), Some(_)) => {
            Err(format!("{}'s footage has no audio", scene.cameras[reference].name))
        }
        (Some(MediaSource::Video(_)), None) => Err(format!("{} is not synchronised", scene.cameras[reference].name)),
        _ => Err(format!("{} has no video file (no audio to carry)", scene.cameras[reference].name)),
    };
    let mut writer = match VideoWriter::create_with_audio(out, w, h, fps, 0, None, audio.as_ref().ok()) {
        Ok(v) => v,
        Err(e) => return Ok(Err(e)),
    };
    let mut readers = Readers { video: (0..scene.cameras.len()).map(|_| None).collect() };
    let mut canvas = vec![0u8; (w * h * 3) as usize];
    let mut missing = 0;
    for (i, cf) in cut.iter().enumerate() {
        if i % 10 == 0 {
            job.check()?;
            job.progress(i as f64 / cut.len() as f64, "rendering the cut");
        }
        canvas.fill(0);
        let c = cf.camera;
        let k = scene.timeline.camera_frame(c, cf.frame as f64).map(|f| f.round()).filter(|f| *f >= 0.0);
        let frame = match k {
            Some(k) => match readers.frame(scene, c, k as usize) {
                Ok(f) => f,
                Err(e) => return Ok(Err(e)),
            },
            None => None,
        };
        match frame {
            Some(f) => {
                let (scale, ox, oy) = letterbox(&f, w, h, &mut canvas);
                if let (Some((person, colour)), Some(k)) = (opts.overlay, k) {
                    draw_person(scene, c, k as usize, person, who, colour, scale, ox, oy, w, h, &mut canvas);
                }
            }
            None => missing += 1,
        }
        if let Some(name) = &opts.label {
            let scale = (h as usize / 270).max(1);
            let colour = opts.overlay.map_or([255, 255, 255], |o| o.1);
            let text = format!("{name}  {}", scene.cameras[c].name);
            super::label::draw_text(&mut canvas, (w as usize, h as usize), (8, 8), &text, scale, colour);
        }
        if let Err(e) = writer.push_rgb(&canvas) {
            return Ok(Err(e));
        }
        if let Some(k0) = audio.is_ok().then(|| scene.timeline.camera_frame(reference, cf.frame as f64)).flatten() {
            let f0 = scene.timeline.fps[reference];
            let from = k0 / f0;
            if let Err(e) = writer.copy_audio(from, from + 1.0 / fps, i as f64 / fps) {
                return Ok(Err(e));
            }
        }
    }
    let codec = writer.codec_name.clone();
    job.progress(1.0, "finishing");
    let audio = audio.map(|_| scene.cameras[reference].name.clone());
    Ok(writer.finish().map(|_| RenderStats { frames: cut.len(), width: w, height: h, codec, missing, audio }))
}

/// The frame scaled into the canvas, aspect kept and centred; returns (scale, x offset, y offset).
fn letterbox(f: &RgbFrame, w: u32, h: u32, canvas: &mut [u8]) -> (f64, f64, f64) {
    let s = (w as f64 / f.width as f64).min(h as f64 / f.height as f64);
    let (ow, oh) = (
        ((f.width as f64 * s).round() as usize).min(w as usize),
        ((f.height as f64 * s).round() as usize).min(h as usize),
    );
    let (ox, oy) = ((w as usize - ow) / 2, (h as usize - oh) / 2);
    let start = (oy * w as usize + ox) * 3;
    crate::io::images::resample_rgb(
        &f.data,
        (f.width, f.height),
        (0.0, 0.0),
        (1.0 / s, 1.0 / s),
        (ow, oh),
        &mut canvas[start..],
        w as usize,
    );
    (s, ox as f64, oy as f64)
}

#[allow(clippy::too_many_arguments)]
fn draw_person(
    scene: &Scene,
    c: usize,
    k: usize,
    person: i64,
    who: &dyn Fn(usize, usize, usize) -> i64,
    colour: [u8; 3],
    scale: f64,
    ox: f64,
    oy: f64,
    w: u32,
    h: u32,
    canvas: &mut [u8],
) {
    let Some(layout) = scene.layout else { return };
    let at = |x: f32, y: f32| (x as f64 * scale + ox, y as f64 * scale + oy);
    for (d, det) in scene.poses[c].at(k).iter().enumerate() {
        if who(c, k, d) != person {
            continue;
        }
        for &(a, b) in &layout.spec().limbs {
            let (ka, kb) = (&det.keypoints[a], &det.keypoints[b]);
            if ka.visible() && kb.visible() {
                line(canvas, w, h, at(ka.x, ka.y), at(kb.x, kb.y), colour, 2);
            }
        }
        if let Some(bb) = det.bbox() {
            let (p, q) = (at(bb.left, bb.top), at(bb.right, bb.bottom));
            for (a, b) in [(p, (q.0, p.1)), ((q.0, p.1), q), (q, (p.0, q.1)), ((p.0, q.1), p)] {
                line(canvas, w, h, a, b, colour, 1);
            }
        }
    }
}

/// A line `thick` pixels wide (a square brush stepped along it).
fn line(canvas: &mut [u8], w: u32, h: u32, a: (f64, f64), b: (f64, f64), colour: [u8; 3], thick: i64) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = ((a.0 + (b.0 - a.0) * t).round() as i64, (a.1 + (b.1 - a.1) * t).round() as i64);
        for dy in -(thick / 2)..=(thick - 1) / 2 + thick / 2 {
            for dx in -(thick / 2)..=(thick - 1) / 2 + thick / 2 {
                let (px, py) = (x + dx, y + dy);
                if px >= 0 && py >= 0 && px < w as i64 && py < h as i64 {
                    let o = ((py as usize) * w as usize + px as usize) * 3;
                    canvas[o..o + 3].copy_from_slice(&colour);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::AtomicBool;
    use std::sync::Arc;

    fn diff(a: &[u8], b: &[u8]) -> f64 {
        a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / a.len() as f64
    }

    #[test]
    fn each_frame_of_the_render_is_its_cameras_frame_at_that_time() {
        let dir = tempfile::tempdir().unwrap();
        let scene = crate::cut::two_camera_footage(dir.path());
        // camera 0 for frames 5..15, camera 1 for 15..25
        let cut: Vec<CutFrame> = (5..25)
            .map(|f| CutFrame { frame: f, camera: if f < 15 { 0 } else { 1 }, cost: 0.0, visible: true })
            .collect();
        let out = dir.path().join("cut.mp4");
        let job = Job::new(Arc::new(AtomicBool::new(false)), Arc::new(|_, _: &str| {}));
        let opts = RenderOptions { size: None, overlay: None, label: None };
        let stats = render_cut(&scene, &cut, &|_, _, _| -1, &out, &opts, &job).unwrap().unwrap();
        assert_eq!((stats.frames, stats.width, stats.height, stats.missing), (20, 320, 180, 0));
        assert!(stats.audio.is_err(), "synthetic footage has no sound");
        let info = crate::io::video::probe(&out).unwrap();
        assert_eq!(info.frames, 20);
        let video = |c: usize| match &scene.media[c] {
            Some(MediaSource::Video(p)) => p.clone(),
            _ => unreachable!(),
        };
        for (i, cf) in cut.iter().enumerate().step_by(4) {
            let got = crate::io::video::decode_frame(&out, i).unwrap();
            let k = (cf.frame as f64 - scene.timeline.offsets[cf.camera].unwrap()) as usize;
            let want = crate::io::video::decode_frame(&video(cf.camera), k).unwrap();
            let other = crate::io::video::decode_frame(&video(1 - cf.camera), k).unwrap();
            let (d, e) = (diff(&got.data, &want.data), diff(&got.data, &other.data));
            assert!(d < 6.0 && d < e, "frame {}: {d:.2} from its camera, {e:.2} from the other", cf.frame);
        }
        // with sound on the reference camera: the render carries it, in step with the pictures —
        // a tone that steps every sixth of a second is heard where the shots' times say
        let tone = |t: f64| 300.0 + 300.0 * (6.0 * t).floor();
        let toned = dir.path().join("cam0_sound.mp4");
        crate::io::video_writer::with_test_tone(&video(0), &toned, tone).unwrap();
        let mut loud = scene.clone();
        loud.media[0] = Some(MediaSource::Video(toned));
        let out_a = dir.path().join("cut_sound.mp4");
        let st = render_cut(&loud, &cut, &|_, _, _| -1, &out_a, &opts, &job).unwrap().unwrap();
        assert_eq!(st.audio.as_deref(), Ok(scene.cameras[0].name.as_str()));
        assert_eq!(crate::io::video::probe(&out_a).unwrap().frames, 20);
        let (samples, rate, first) = crate::io::video_writer::read_test_audio(&out_a).unwrap();
        assert!(first.abs() < 0.03, "the sound starts with the pictures, not at {first:.3} s");
        let length = samples.len() as f64 / rate as f64;
        assert!((length - 20.0 / 30.0).abs() < 0.06, "{length:.3} s of sound under 0.667 s of pictures");
        let start = cut[0].frame as f64 / 30.0; // the reference camera's time at the render's start
        for k in 1..=4 {
            let at = (k as f64 + 0.5) / 6.0 - start; // the middle of the tone's k-th step, in the render
            let (a, b) = (((at - 0.02) * rate as f64) as usize, ((at + 0.02) * rate as f64) as usize);
            let crossings = samples[a..b].windows(2).filter(|w| (w[0] < 0.0) != (w[1] < 0.0)).count();
            let hz = crossings as f64 / 2.0 / 0.04;
            let want = tone(at + start);
            assert!(
                (hz - want).abs() < 0.15 * want,
                "at {at:.3} s of the render: {hz:.0} Hz, the source has {want:.0} Hz"
            );
        }
        // cancelled: no file takes the name
        let out2 = dir.path().join("cancelled.mp4");
        let stop = Job::new(Arc::new(AtomicBool::new(true)), Arc::new(|_, _: &str| {}));
        assert!(render_cut(&scene, &cut, &|_, _, _| -1, &out2, &opts, &stop).is_err());
        assert!(!out2.exists());
        let leftovers = std::fs::read_dir(dir.path())
            .unwrap()
            .filter(|e| e.as_ref().unwrap().file_name().to_string_lossy().contains("tmp"));
        assert_eq!(leftovers.count(), 0);
    }
}
