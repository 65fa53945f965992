//! Background work the GUI starts and watches without blocking: the pipeline (the same runner as
//! `troupe run`, its events over a channel; footage without poses is first detected with the
//! bundled model, as `troupe run` does) and the proxies. Each can be cancelled.

use crate::job::Job;
use crate::pipeline::{self, Event, Params, Stage};
use crate::scene::Scene;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;

/// A pipeline run in progress.
pub struct PipelineRun {
    events: Receiver<Event>,
    done: Receiver<Result<(), String>>,
    cancel: Arc<AtomicBool>,
    pub stage: Option<Stage>,
    pub fraction: f64,
    pub message: String,
    /// Per finished stage: Ok(summary) or Err(error).
    pub outcomes: Vec<(Stage, Result<String, String>)>,
    /// The run detected poses first (the session then reopens the scene with them).
    pub detects: bool,
}

/// What a poll saw.
pub enum PipelinePoll {
    Running,
    /// The run ended (`outcomes` says how each stage went).
    Finished(Result<(), String>),
}

impl PipelineRun {
    /// `detect`: a model to detect poses with first (into `<out>/pose`, cached as `troupe run` does).
    pub fn start(
        scene: Arc<Scene>,
        out: PathBuf,
        stages: Vec<Stage>,
        params: Params,
        detect: Option<crate::detect::ModelCard>,
        repaint: egui::Context,
    ) -> PipelineRun {
        let detects = detect.is_some();
        let (tx, events) = channel();
        let (done_tx, done) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let c = cancel.clone();
        std::thread::Builder::new()
            .name("troupe-pipeline".into())
            .spawn(move || {
                // the UI thread drains events; the repaint wakes it when one arrives
                let (relay_tx, relay_rx) = channel::<Event>();
                let forward = {
                    let repaint = repaint.clone();
                    std::thread::spawn(move || {
                        for e in relay_rx {
                            if tx.send(e).is_err() {
                                break;
                            }
                            repaint.request_repaint();
                        }
                    })
                };
                let first = stages.first().copied().unwrap_or(Stage::Tracklets);
                let detected = match &detect {
                    Some(card) => detect_first(&scene, &out, card, first, &relay_tx, &c).map(Some),
                    None => Ok(None),
                };
                let r = detected.and_then(|d| {
                    let s: &Scene = d.as_ref().unwrap_or(&scene);
                    pipeline::run(s, &out, &stages, &params, &relay_tx, c.clone())
                        .map(|_| ())
                        .map_err(|e| e.to_string())
                });
                drop(relay_tx);
                let _ = forward.join();
                let _ = done_tx.send(r);
                repaint.request_repaint();
            })
            .expect("a pipeline thread");
        PipelineRun {
            events,
            done,
            cancel,
            stage: None,
            fraction: 0.0,
            message: String::new(),
            outcomes: Vec::new(),
            detects,
        }
    }

    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    pub fn is_cancelling(&self) -> bool {
        self.cancel.load(Ordering::Relaxed)
    }

    /// Drains the events; `Finished` once the run has ended.
    pub fn poll(&mut self) -> PipelinePoll {
        for e in self.events.try_iter() {
            match e {
                Event::Started(s) => {
                    self.stage = Some(s);
                    self.fraction = 0.0;
                    self.message = "starting".into();
                }
                Event::Progress { stage, fraction, message } => {
                    self.stage = Some(stage);
                    self.fraction = fraction;
                    self.message = message;
                }
                Event::Finished { stage, summary, .. } => {
                    self.message = summary.clone();
                    self.outcomes.push((stage, Ok(summary)));
                }
                Event::Failed { stage, error } => {
                    self.message = error.clone();
                    self.outcomes.push((stage, Err(error)));
                }
                Event::Cancelled(_) => self.message = "cancelled".into(),
            }
        }
        match self.done.try_recv() {
            Ok(r) => PipelinePoll::Finished(r),
            Err(_) => PipelinePoll::Running,
        }
    }
}

/// Detects the scene's poses into `<out>/pose` (reused when up to date), reporting as `stage`'s
/// progress; returns the scene with them.
fn detect_first(
    scene: &Scene,
    out: &std::path::Path,
    card: &crate::detect::ModelCard,
    stage: Stage,
    tx: &std::sync::mpsc::Sender<Event>,
    cancel: &Arc<AtomicBool>,
) -> Result<Scene, String> {
    let progress = tx.clone();
    let job = Job::new(
        cancel.clone(),
        Arc::new(move |f, m: &str| {
            let _ = progress.send(Event::Progress { stage, fraction: f, message: format!("detecting poses: {m}") });
        }),
    );
    let summary =
        crate::detect::cached::detect_cached(scene, card, &Default::default(), out, &job).map_err(|e| e.to_string())?;
    let _ = tx.send(Event::Progress { stage, fraction: 1.0, message: summary });
    let mut s = scene.clone();
    crate::ingest::attach_pose_folders(&mut s, &out.join("pose")).map_err(|e| e.to_string())?;
    Ok(s)
}

/// Proxies of every camera with footage, made one camera after another.
pub struct ProxyRun {
    progress: Receiver<(usize, f64)>,
    done: Receiver<(usize, Result<(), String>)>,
    cancel: Arc<AtomicBool>,
    pub cameras: usize,
    pub finished: usize,
    pub current: Option<(usize, f64)>,
    pub errors: Vec<String>,
}

impl ProxyRun {
    pub fn start(scene: Arc<Scene>, out: PathBuf, repaint: egui::Context) -> ProxyRun {
        let (ptx, progress) = channel();
        let (dtx, done) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let c = cancel.clone();
        let todo: Vec<usize> = (0..scene.cameras.len()).filter(|&k| scene.media[k].is_some()).collect();
        let cameras = todo.len();
        std::thread::Builder::new()
            .name("troupe-proxies".into())
            .spawn(move || {
                for k in todo {
                    let tx = ptx.clone();
                    let r = repaint.clone();
                    let job = Job::new(
                        c.clone(),
                        Arc::new(move |f, _: &str| {
                            let _ = tx.send((k, f));
                            r.request_repaint();
                        }),
                    );
                    let src = scene.media[k].clone().expect("cameras with footage");
                    let result = match crate::proxy::build_proxy(&out, &scene.cameras[k].name, &src, &job) {
                        Err(_) => return,
                        Ok(r) => r.map(|_| ()).map_err(|e| e.to_string()),
                    };
                    let _ = dtx.send((k, result));
                    repaint.request_repaint();
                }
            })
            .expect("a proxy thread");
        ProxyRun { progress, done, cancel, cameras, finished: 0, current: None, errors: Vec::new() }
    }

    pub fn cancel(&self) {
        self.cancel.store(true, Ordering::Relaxed);
    }

    /// Cameras whose proxy was finished since the last poll.
    pub fn poll(&mut self) -> Vec<usize> {
        for p in self.progress.try_iter() {
            self.current = Some(p);
        }
        let mut ready = Vec::new();
        for (k, r) in self.done.try_iter() {
            self.finished += 1;
            match r {
                Ok(()) => ready.push(k),
                Err(e) => self.errors.push(e),
            }
        }
        ready
    }

    pub fn is_done(&self) -> bool {
        self.finished >= self.cameras || self.cancel.load(Ordering::Relaxed)
    }

    /// 0..1 over all cameras.
    pub fn fraction(&self) -> f64 {
        let cur = self.current.map_or(0.0, |(_, f)| f).min(1.0);
        ((self.finished as f64 + if self.finished < self.cameras { cur } else { 0.0 }) / self.cameras.max(1) as f64)
            .min(1.0)
    }
}
