//! Thumbnails of one person from every camera (one per tracklet, from its middle frame), cut in
//! the background from the proxies (or the footage) — an intruder in a cluster stands out at once.

use crate::proxy::DisplaySource;
use crate::scene::Scene;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;

/// At most this many thumbnails per person, spread over the cameras.
pub const MAX_CROPS: usize = 32;
const THUMB_HEIGHT: usize = 96;

pub struct CropItem {
    pub camera: usize,
    pub frame: usize,
    pub detection: usize,
    pub tracklet: usize,
    pub texture: Option<egui::TextureHandle>,
}

#[derive(Default)]
pub struct Crops {
    pub person: Option<i64>,
    /// What the items were made from: (tracklet, camera, frame, detection).
    key: Vec<(usize, usize, usize, usize)>,
    pub items: Vec<CropItem>,
    rx: Option<Receiver<(usize, egui::ColorImage)>>,
    cancel: Option<Arc<AtomicBool>>,
}

impl Crops {
    /// Starts cutting the thumbnails of `person` (their tracklets given), unless they are shown already.
    pub fn show_person(
        &mut self,
        person: Option<i64>,
        tracklets: &[(usize, usize, usize, usize)],
        scene: &Arc<Scene>,
        out: &std::path::Path,
        repaint: &egui::Context,
    ) {
        if self.person == person && self.key == tracklets {
            return;
        }
        self.key = tracklets.to_vec();
        if let Some(c) = self.cancel.take() {
            c.store(true, Ordering::Relaxed);
        }
        self.person = person;
        self.items = tracklets
            .iter()
            .map(|&(tracklet, camera, frame, detection)| CropItem { camera, frame, detection, tracklet, texture: None })
            .collect();
        if self.items.is_empty() {
            self.rx = None;
            return;
        }
        let (tx, rx) = channel();
        let cancel = Arc::new(AtomicBool::new(false));
        let jobs: Vec<(usize, usize, usize, usize)> =
            self.items.iter().enumerate().map(|(i, it)| (i, it.camera, it.frame, it.detection)).collect();
        let (scene, out, repaint, stop) = (scene.clone(), PathBuf::from(out), repaint.clone(), cancel.clone());
        std::thread::Builder::new()
            .name("troupe-crops".into())
            .spawn(move || {
                let mut sources: Vec<Option<DisplaySource>> = (0..scene.cameras.len()).map(|_| None).collect();
                for (i, c, f, d) in jobs {
                    if stop.load(Ordering::Relaxed) {
                        return;
                    }
                    let Some(media) = scene.media[c].clone() else { continue };
                    let cam = &scene.cameras[c];
                    let src = sources[c]
                        .get_or_insert_with(|| DisplaySource::new(&out, &cam.name, media, (cam.width, cam.height)));
                    let Some(b) = scene.poses[c].at(f).get(d).and_then(|x| x.bbox()) else { continue };
                    let Ok(Some(frame)) = src.frame(f) else { continue };
                    let s = frame.width as f32 / cam.width.max(1) as f32;
                    if let Some(img) = cut(&frame, [b.left * s, b.top * s, b.right * s, b.bottom * s]) {
                        if tx.send((i, img)).is_err() {
                            return;
                        }
                        repaint.request_repaint();
                    }
                }
            })
            .expect("a crop thread");
        self.rx = Some(rx);
        self.cancel = Some(cancel);
    }

    pub fn poll(&mut self, ctx: &egui::Context) {
        let Some(rx) = &self.rx else { return };
        for (i, img) in rx.try_iter() {
            if let Some(it) = self.items.get_mut(i) {
                it.texture = Some(ctx.load_texture(format!("crop-{i}"), img, egui::TextureOptions::LINEAR));
            }
        }
    }
}

/// The box (10 % margin) resized to THUMB_HEIGHT rows.
fn cut(f: &crate::io::video::RgbFrame, b: [f32; 4]) -> Option<egui::ColorImage> {
    let (w, h) = (f.width as f32, f.height as f32);
    let m = 0.1 * (b[3] - b[1]);
    let (x0, y0) = ((b[0] - m).clamp(0.0, w - 1.0), (b[1] - m).clamp(0.0, h - 1.0));
    let (x1, y1) = ((b[2] + m).clamp(0.0, w), (b[3] + m).clamp(0.0, h));
    if x1 - x0 < 2.0 || y1 - y0 < 2.0 {
        return None;
    }
    let oh = THUMB_HEIGHT;
    let ow = (((x1 - x0) / (y1 - y0)) * oh as f32).round().clamp(8.0, 2.0 * oh as f32) as usize;
    let mut data = vec![0u8; ow * oh * 3];
    let step = ((x1 - x0) as f64 / ow as f64, (y1 - y0) as f64 / oh as f64);
    crate::io::images::resample_rgb(
        &f.data,
        (f.width, f.height),
        (x0 as f64, y0 as f64),
        step,
        (ow, oh),
        &mut data,
        ow,
    );
    Some(egui::ColorImage::from_rgb([ow, oh], &data))
}
