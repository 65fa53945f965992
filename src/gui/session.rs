//! One open scene in the GUI: the review model, the camera feeds, the playhead, the selection and
//! the background work. The GUI's panels read and change this; none of them holds an algorithm.

use super::feeds::Feed;
use super::work::{PipelinePoll, PipelineRun, ProxyRun};
use crate::pipeline::{Params, Stage, StageState};
use crate::review::Review;
use crate::scene::Scene;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// What loading a scene produces (built off the UI thread).
pub struct Loaded {
    pub scene: Scene,
    pub out: PathBuf,
    pub review: Review,
    pub notes: Vec<String>,
    pub params: Params,
}

/// Opens a scene folder and what the pipeline wrote for it (`<scene>/troupe`).
pub fn load(root: &Path) -> Result<Loaded, String> {
    let out = crate::store::default_out_dir(root);
    let scene = crate::ingest::open_scene_with_detections(root, &out).map_err(|e| e.to_string())?;
    let (review, mut notes) = crate::review::open_review(&scene, &out).map_err(|e| e.to_string())?;
    notes.extend(scene.warnings.iter().cloned());
    let reid = crate::ingest::read_config(root).map_err(|e| e.to_string())?.reid;
    // the options the scene was last run with (models, methods), else the defaults and troupe.toml's
    let params = match crate::pipeline::read_run_options(&out).map_err(|e| e.to_string())? {
        Some(o) => o.params(),
        None => Params { reid, ..Default::default() },
    };
    Ok(Loaded { scene, out, review, notes, params })
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Playback {
    /// The playhead, in reference frames.
    pub t: f64,
    pub playing: bool,
    /// Frames per frame-time: ±1, ±2, ±4, ±8 (J/L shuttle).
    pub speed: f64,
    pub first: f64,
    pub last: f64,
}

#[derive(Debug, Clone, PartialEq)]
pub struct ViewOptions {
    pub skeletons: bool,
    pub boxes: bool,
    pub labels: bool,
    pub trails: bool,
    /// The 3D skeletons projected into each view (the paper's Fig. 11: bad frames stand out).
    pub reprojection: bool,
    pub hidden: Vec<bool>,
    pub maximised: Option<usize>,
}

#[derive(Debug, Clone, Default, PartialEq)]
pub struct Selection {
    /// Selected people, in the order they were picked (a merge keeps the first).
    pub people: Vec<i64>,
    pub tracklets: Vec<usize>,
    /// (camera, frame, detection)
    pub detection: Option<(usize, usize, usize)>,
}

/// What the central area shows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tab {
    Cameras,
    Tsne,
    View3d,
    Cut,
    Queue,
}

pub struct Message {
    pub text: String,
    pub error: bool,
}

fn manifest_time(out: &std::path::Path) -> Option<std::time::SystemTime> {
    std::fs::metadata(out.join(crate::store::MANIFEST_FILE)).and_then(|m| m.modified()).ok()
}

pub struct Session {
    /// The scene as drawn: with the cameras the calibrate stage found when it has none of its own.
    pub scene: Arc<Scene>,
    /// The scene as opened, which the pipeline runs on (its cache keys are the CLI's).
    pub given: Arc<Scene>,
    pub root: PathBuf,
    pub out: PathBuf,
    pub review: Review,
    pub notes: Vec<String>,
    pub params: Params,
    pub feeds: Vec<Option<Feed>>,
    /// Per camera: the texture on screen and the camera frame it shows.
    pub textures: Vec<Option<(egui::TextureHandle, usize)>>,
    /// Per camera, the size of the picture its detections are drawn in: its image's, or — for a
    /// JSON-only uncalibrated camera, whose size nothing records — what its keypoints span.
    pub picture: Vec<(f32, f32)>,
    pub feed_errors: Vec<Option<String>>,
    pub play: Playback,
    pub view: ViewOptions,
    pub selection: Selection,
    pub pipeline: Option<PipelineRun>,
    pub stage_status: Vec<(Stage, StageState)>,
    pub stage_errors: BTreeMap<Stage, String>,
    pub proxies: Option<ProxyRun>,
    /// (person, text being typed)
    pub rename: Option<(i64, String)>,
    pub message: Option<Message>,
    pub hovered_camera: Option<usize>,
    /// Frames presented per camera since opening (playback-rate figures).
    pub presented: Vec<u64>,
    pub crops: super::crops::Crops,
    pub tsne: super::tsne_panel::TsneView,
    pub tab: Tab,
    pub view3d: super::viewport3d::View3d,
    pub cut: super::cut_panel::CutView,
    pub queue: super::queue_panel::QueueView,
    /// The manifest's modification time when the artifacts were last read, and when it was last
    /// looked at: a `troupe run` in a terminal that replaces them is noticed within a second.
    outputs_seen: (Option<std::time::SystemTime>, std::time::Instant),
    repaint: egui::Context,
}

/// The scene with the cameras `troupe run` calibrated from the people, when it has no calibration
/// of its own (a self-calibration that cannot be read leaves it as it is).
fn with_self_calibration(scene: &Scene, out: &Path) -> Scene {
    match crate::pipeline::self_calibrated_cameras(scene, out) {
        Ok(Some(cameras)) => Scene { cameras, ..scene.clone() },
        _ => scene.clone(),
    }
}

/// A camera's picture size (see `Session::picture`).
fn picture_size(scene: &Scene, c: usize) -> (f32, f32) {
    let cam = &scene.cameras[c];
    if cam.width > 0 && cam.height > 0 {
        return (cam.width as f32, cam.height as f32);
    }
    let (mut w, mut h) = (1.0f32, 1.0f32);
    for k in scene.poses[c].frames.iter().flatten().flat_map(|d| &d.keypoints).filter(|k| k.c > 0.0) {
        (w, h) = (w.max(k.x), h.max(k.y));
    }
    (w.ceil(), h.ceil())
}

impl Session {
    pub fn new(loaded: Loaded, ctx: &egui::Context, make_proxies: bool) -> Session {
        let Loaded { scene, out, review, notes, params } = loaded;
        let root = scene.root.clone();
        let given = Arc::new(scene);
        let scene = Arc::new(with_self_calibration(&given, &out));
        let n = scene.cameras.len();
        let feeds = (0..n)
            .map(|c| {
                let src = scene.media[c].clone()?;
                let cam = &scene.cameras[c];
                let (out, name, full) = (out.clone(), cam.name.clone(), (cam.width, cam.height));
                Some(Feed::spawn(move || crate::proxy::DisplaySource::new(&out, &name, src, full), ctx.clone()))
            })
            .collect();
        let (first, last) = reference_range(&scene, &review);
        let start = common_start(&scene, &review).clamp(first, last);
        let mut s = Session {
            scene: scene.clone(),
            given,
            root,
            out: out.clone(),
            review,
            notes,
            params,
            feeds,
            textures: vec![None; n],
            picture: (0..n).map(|c| picture_size(&scene, c)).collect(),
            feed_errors: vec![None; n],
            play: Playback { t: start, playing: false, speed: 1.0, first, last },
            view: ViewOptions {
                skeletons: true,
                boxes: true,
                labels: true,
                trails: false,
                reprojection: false,
                hidden: vec![false; n],
                maximised: None,
            },
            selection: Selection::default(),
            pipeline: None,
            stage_status: Vec::new(),
            stage_errors: BTreeMap::new(),
            proxies: None,
            rename: None,
            message: None,
            hovered_camera: None,
            presented: vec![0; n],
            crops: Default::default(),
            tsne: Default::default(),
            tab: Tab::Cameras,
            view3d: Default::default(),
            cut: Default::default(),
            queue: Default::default(),
            outputs_seen: (manifest_time(&out), std::time::Instant::now()),
            repaint: ctx.clone(),
        };
        s.refresh_status();
        let missing = (0..n).any(|c| {
            scene.media[c].as_ref().is_some_and(|m| crate::proxy::open_proxy(&out, &scene.cameras[c].name, m).is_none())
        });
        if make_proxies && missing {
            s.proxies = Some(ProxyRun::start(scene, out, ctx.clone()));
        }
        s
    }

    pub fn say(&mut self, text: impl Into<String>, error: bool) {
        self.message = Some(Message { text: text.into(), error });
    }

    /// The frame camera `c` shows at the playhead (offset 0 while it is unsynchronised).
    pub fn camera_frame(&self, c: usize) -> Option<usize> {
        let tl = &self.review.timeline;
        let f = tl.camera_frame(c, self.play.t).unwrap_or(self.play.t * tl.fps[c] / tl.reference_fps).round();
        (f >= 0.0 && (f as usize) < self.scene.frames[c]).then_some(f as usize)
    }

    /// Advances playback by `dt` seconds, takes decoded frames, polls background work.
    pub fn tick(&mut self, ctx: &egui::Context, dt: f64) {
        if self.play.playing {
            let fps = self.review.timeline.reference_fps;
            self.play.t += dt * fps * self.play.speed;
            let forward = self.play.speed > 0.0;
            if (forward && self.play.t >= self.play.last) || (!forward && self.play.t <= self.play.first) {
                self.play.t = self.play.t.clamp(self.play.first, self.play.last);
                self.play.playing = false;
            }
            ctx.request_repaint();
        }
        for c in 0..self.feeds.len() {
            let want = if self.view.hidden[c] { None } else { self.camera_frame(c) };
            let Some(feed) = self.feeds[c].as_mut() else { continue };
            if let Some(k) = want {
                feed.request(k);
            }
            match feed.take() {
                Some(Ok(frame)) => {
                    let image = egui::ColorImage::from_rgb([frame.width as usize, frame.height as usize], &frame.data);
                    match &mut self.textures[c] {
                        Some((tex, shown)) => {
                            tex.set(image, egui::TextureOptions::LINEAR);
                            *shown = frame.index;
                        }
                        None => {
                            let tex = ctx.load_texture(format!("camera-{c}"), image, egui::TextureOptions::LINEAR);
                            self.textures[c] = Some((tex, frame.index));
                        }
                    }
                    self.presented[c] += 1;
                    self.feed_errors[c] = None;
                }
                Some(Err(e)) => self.feed_errors[c] = Some(e),
                None => {}
            }
        }
        self.poll_work();
    }

    /// Reloads the artifacts when another process (a `troupe run` in a terminal) replaced them;
    /// the edit log is read again with them, so edits made here meanwhile are all kept.
    fn notice_outside_changes(&mut self) {
        self.repaint.request_repaint_after(std::time::Duration::from_secs(1));
        if self.pipeline.is_some() || self.outputs_seen.1.elapsed() < std::time::Duration::from_secs(1) {
            return;
        }
        self.outputs_seen.1 = std::time::Instant::now();
        let now = manifest_time(&self.out);
        if now != self.outputs_seen.0 {
            self.reload_artifacts();
            self.say("the outputs changed on disk (another troupe run): reloaded, your edits kept", false);
        }
    }

    fn poll_work(&mut self) {
        self.notice_outside_changes();
        if let Some(p) = &mut self.proxies {
            for c in p.poll() {
                if let Some(f) = self.feeds[c].as_mut() {
                    f.proxy_ready();
                }
            }
            if p.is_done() {
                let errors = std::mem::take(&mut p.errors);
                self.proxies = None;
                if !errors.is_empty() {
                    self.say(format!("proxies: {}", errors.join("; ")), true);
                }
            }
        }
        let finished = match &mut self.pipeline {
            Some(run) => match run.poll() {
                PipelinePoll::Running => None,
                PipelinePoll::Finished(r) => Some((r, std::mem::take(&mut run.outcomes), run.detects)),
            },
            None => None,
        };
        if let Some((result, outcomes, detected)) = finished {
            self.pipeline = None;
            if detected {
                // the poses are new: the scene is opened again with them
                match crate::ingest::open_scene_with_detections(&self.root, &self.out) {
                    Ok(scene) => {
                        self.given = Arc::new(scene);
                        self.scene = self.given.clone();
                    }
                    Err(e) => self.say(format!("cannot read the detected poses: {e}"), true),
                }
            }
            for (stage, o) in outcomes {
                match o {
                    Ok(_) => {
                        self.stage_errors.remove(&stage);
                    }
                    Err(e) => {
                        self.stage_errors.insert(stage, e);
                    }
                }
            }
            match result {
                Ok(()) => self.say("pipeline finished", false),
                Err(e) => self.say(e, true),
            }
            self.reload_artifacts();
        }
    }

    /// Re-reads tracklets, identities and sync after a run; the edit log replays on top.
    pub fn reload_artifacts(&mut self) {
        self.outputs_seen = (manifest_time(&self.out), std::time::Instant::now());
        // a run may have calibrated the cameras from the people
        self.scene = Arc::new(with_self_calibration(&self.given, &self.out));
        self.picture = (0..self.scene.cameras.len()).map(|c| picture_size(&self.scene, c)).collect();
        match crate::review::open_review(&self.scene, &self.out) {
            Ok((review, notes)) => {
                self.review = review;
                self.notes = notes;
                let (first, last) = reference_range(&self.scene, &self.review);
                self.play.first = first;
                self.play.last = last;
                self.play.t = self.play.t.clamp(first, last);
                let people: Vec<i64> = self.review.people().iter().map(|p| p.id).collect();
                self.selection.people.retain(|p| people.contains(p));
                self.selection.tracklets.retain(|&k| k < self.review.tracklets.len());
                // skeletons are read again when the viewport next draws
                self.view3d.skeletons = None;
                self.view3d.load_error = None;
                self.cut.forget_tracks();
                self.queue.invalidate();
            }
            Err(e) => self.say(format!("cannot read the pipeline's outputs: {e}"), true),
        }
        self.refresh_status();
    }

    pub fn refresh_status(&mut self) {
        match crate::pipeline::status(&self.given, &self.out, &self.params) {
            Ok(s) => self.stage_status = s,
            Err(e) => self.say(e.to_string(), true),
        }
    }

    /// Runs the given stages (and what they need) in the background.
    pub fn run_stages(&mut self, stages: Vec<Stage>) {
        if self.pipeline.is_some() {
            self.say("the pipeline is already running (cancel it first)", true);
            return;
        }
        self.stage_errors.clear();
        // the options of this run are the scene's from now on (the CLI's next run uses them too)
        if let Err(e) = crate::pipeline::write_run_options(&self.out, &crate::pipeline::RunOptions::of(&self.params)) {
            self.say(format!("{}: cannot keep the run's options: {e}", self.out.display()), true);
            return;
        }
        // footage without poses: detect first with the bundled model, as `troupe run` does
        let detect = if self.needs_detection() {
            match crate::detect::bundled::movenet_card() {
                Ok(card) => {
                    self.say(format!("no pose files: detecting with {}", crate::detect::bundled::MOVENET_NAME), false);
                    Some(card)
                }
                Err(e) => {
                    self.say(e, true);
                    return;
                }
            }
        } else {
            None
        };
        self.pipeline = Some(PipelineRun::start(
            self.given.clone(),
            self.out.clone(),
            stages,
            self.params.clone(),
            detect,
            self.repaint.clone(),
        ));
    }

    /// The scene has footage but no poses (nor detected ones): running the pipeline detects first.
    pub fn needs_detection(&self) -> bool {
        self.scene.media.iter().any(Option::is_some) && self.scene.poses.iter().all(|t| t.detection_count() == 0)
    }

    pub fn cancel_work(&self) {
        if let Some(p) = &self.pipeline {
            p.cancel();
        }
        if let Some(p) = &self.proxies {
            p.cancel();
        }
        self.tsne.cancel();
    }

    pub fn is_busy(&self) -> bool {
        self.pipeline.is_some() || self.proxies.is_some()
    }
}

/// The first reference frame at which every camera has footage (where a review starts).
fn common_start(scene: &Scene, review: &Review) -> f64 {
    let tl = &review.timeline;
    (0..scene.cameras.len()).map(|c| tl.reference_frame(c, 0.0).unwrap_or(0.0)).fold(f64::MIN, f64::max).ceil()
}

/// The playhead's range: from the earliest first frame to the latest last frame of any camera.
fn reference_range(scene: &Scene, review: &Review) -> (f64, f64) {
    let tl = &review.timeline;
    let mut first = f64::MAX;
    let mut last = f64::MIN;
    for c in 0..scene.cameras.len() {
        let n = scene.frames[c].max(1) as f64;
        let at = |f: f64| tl.reference_frame(c, f).unwrap_or(f * tl.reference_fps / tl.fps[c]);
        first = first.min(at(0.0));
        last = last.max(at(n - 1.0));
    }
    if first > last {
        (0.0, 0.0)
    } else {
        (first, last)
    }
}
