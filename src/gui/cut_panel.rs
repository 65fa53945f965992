//! The cut editor: pick a person, their multi-angle cut is solved in the background (the cut
//! stage's Viterbi over front-facing / centring / occlusion costs) and previewed — the big view
//! plays the chosen camera at the playhead, the strip below shows the camera per frame (coloured
//! by camera) and the cost. Drag over the strip and pick a camera to pin that range (an edit in
//! the log, one undo step); the cut re-solves around the pins, and live when the switching penalty
//! or the shortest shot change. Export: EDL and OTIO.

use super::palette::person_colour;
use super::session::Session;
use crate::cut::{CutFrame, CutParams, Pin};
use crate::recon3d::Track3d;
use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use std::collections::BTreeMap;
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;

/// What a cut was solved from.
#[derive(Debug, Clone, PartialEq)]
struct Key {
    person: i64,
    switch: f64,
    min_shot_s: f64,
    pins: Vec<(i64, i64, usize)>,
    offsets: Vec<Option<f64>>,
}

pub struct CutView {
    pub person: Option<i64>,
    pub switch: f64,
    /// The shortest shot, seconds.
    pub min_shot_s: f64,
    /// The cut on screen.
    pub frames: Vec<CutFrame>,
    solved: Option<Key>,
    running: Option<(Key, Receiver<Vec<CutFrame>>)>,
    tracks: Option<Result<Arc<BTreeMap<i64, Track3d>>, String>>,
    /// A range dragged on the strip (reference frames).
    pub range: Option<(i64, i64)>,
    drag_from: Option<i64>,
    render: Option<RenderRun>,
}

/// An MP4 render in the background.
struct RenderRun {
    done: Receiver<Result<String, String>>,
    progress: Arc<std::sync::Mutex<f64>>,
    cancel: Arc<std::sync::atomic::AtomicBool>,
}

impl Default for CutView {
    fn default() -> Self {
        let p = CutParams::default();
        CutView {
            person: None,
            switch: p.switch,
            min_shot_s: p.min_shot_s,
            frames: Vec::new(),
            solved: None,
            running: None,
            tracks: None,
            range: None,
            drag_from: None,
            render: None,
        }
    }
}

impl CutView {
    /// The cut is up to date with the person, the sliders and the pins.
    pub fn is_current(&self) -> bool {
        self.running.is_none() && self.solved.is_some()
    }

    pub fn forget_tracks(&mut self) {
        self.tracks = None;
        self.solved = None;
    }
}

fn camera_colour(c: usize) -> Color32 {
    person_colour(c as i64 + 101)
}

fn load_tracks(s: &Session) -> Result<Arc<BTreeMap<i64, Track3d>>, String> {
    let layout = s.scene.layout.ok_or("the scene has no poses")?;
    let path = s.out.join("skeletons3d.csv");
    if !path.exists() {
        return Err("no 3D skeletons yet: run the reconstruct stage".into());
    }
    let rows = crate::io::truth_csv::read_skeletons(&path).map_err(|e| e.to_string())?;
    Ok(Arc::new(crate::recon3d::tracks_from_rows(&rows, layout)))
}

/// Starts solving when what the cut depends on changed; takes a finished solve.
fn keep_solved(s: &mut Session, repaint: &egui::Context) {
    if let Some((key, rx)) = &s.cut.running {
        if let Ok(frames) = rx.try_recv() {
            s.cut.solved = Some(key.clone());
            s.cut.frames = frames;
            s.cut.running = None;
        }
    }
    let Some(person) = s.cut.person else { return };
    let Some(Ok(tracks)) = s.cut.tracks.clone() else { return };
    let pins: Vec<(i64, i64, usize)> = s
        .review
        .association()
        .pins
        .iter()
        .filter(|p| p.0 == person)
        .filter_map(|(_, a, b, cam)| Some((*a, *b, s.review.cameras.iter().position(|n| n == cam)?)))
        .collect();
    let key = Key {
        person,
        switch: s.cut.switch,
        min_shot_s: s.cut.min_shot_s,
        pins,
        offsets: s.review.timeline.offsets.clone(),
    };
    let busy_with = s.cut.running.as_ref().map(|r| &r.0);
    if s.cut.solved.as_ref() == Some(&key) || busy_with == Some(&key) {
        return;
    }
    if busy_with.is_some() {
        return; // the next frame starts the newest wish once this one is done
    }
    if !tracks.contains_key(&person) {
        s.cut.frames.clear();
        s.cut.solved = Some(key);
        return;
    }
    // the person's own detections as the window shows them (edits included)
    let mut mine = Vec::new();
    for (c, track) in s.scene.poses.iter().enumerate() {
        for (f, dets) in track.frames.iter().enumerate() {
            mine.extend((0..dets.len()).filter(|&d| s.review.person_of(c, f, d) == person).map(|d| (c, f, d)));
        }
    }
    let sightings = crate::cut::Sightings::from_detections(&s.scene, mine);
    let (tx, rx) = channel();
    let (scene, timeline, repaint, k) = (s.scene.clone(), s.review.timeline.clone(), repaint.clone(), key.clone());
    std::thread::Builder::new()
        .name("troupe-cut".into())
        .spawn(move || {
            let mut synced = (*scene).clone();
            synced.timeline = timeline;
            let pins: Vec<Pin> = k.pins.iter().map(|&(from, to, camera)| Pin { from, to, camera }).collect();
            let p = CutParams { switch: k.switch, min_shot_s: k.min_shot_s, ..Default::default() };
            let _ = tx.send(crate::cut::cut_person(&synced, k.person, &tracks, Some(&sightings), &pins, &p));
            repaint.request_repaint();
        })
        .expect("a cut thread");
    s.cut.running = Some((key, rx));
}

pub fn cut_panel(ui: &mut egui::Ui, s: &mut Session) {
    if s.cut.tracks.is_none() {
        s.cut.tracks = Some(load_tracks(s));
    }
    if let Some(Err(e)) = &s.cut.tracks {
        ui.label(e.as_str());
        return;
    }
    let people = s.review.people();
    if s.cut.person.is_none() {
        // the selected person, or else whoever is seen most
        s.cut.person =
            s.selection.people.first().copied().or_else(|| people.iter().max_by_key(|p| p.detections).map(|p| p.id));
    }
    ui.horizontal_wrapped(|ui| {
        let name = s.cut.person.and_then(|p| people.iter().find(|q| q.id == p)).map(|p| p.name.clone());
        egui::ComboBox::new("cut-person", "person to follow")
            .selected_text(name.unwrap_or_else(|| "pick…".into()))
            .show_ui(ui, |ui| {
                for p in &people {
                    ui.selectable_value(&mut s.cut.person, Some(p.id), &p.name);
                }
            });
        ui.add(egui::Slider::new(&mut s.cut.switch, 0.0..=5.0).text("switching penalty"));
        ui.add(egui::Slider::new(&mut s.cut.min_shot_s, 0.0..=8.0).step_by(0.1).suffix(" s").text("shortest shot"))
            .on_hover_text("Shots end sooner only where the camera loses the person or a pin ends");
        if s.cut.running.is_some() {
            ui.add(egui::Spinner::new());
        }
        export_buttons(ui, s);
    });
    let ctx = ui.ctx().clone();
    keep_solved(s, &ctx);
    let area = ui.available_rect_before_wrap();
    let strip_h = 64.0;
    let preview = Rect::from_min_max(area.min, Pos2::new(area.max.x, area.max.y - strip_h - 34.0));
    let strip = Rect::from_min_max(
        Pos2::new(area.min.x, area.max.y - strip_h - 30.0),
        Pos2::new(area.max.x, area.max.y - 30.0),
    );
    preview_view(ui, s, preview);
    strip_view(ui, s, strip);
    ui.advance_cursor_after_rect(Rect::from_min_max(area.min, Pos2::new(area.max.x, area.max.y - 30.0)));
    pin_row(ui, s);
}

/// The camera the cut shows at the playhead.
pub fn camera_at(s: &Session) -> Option<usize> {
    let t = s.play.t.round() as i64;
    s.cut.frames.iter().find(|f| f.frame == t).map(|f| f.camera)
}

fn preview_view(ui: &mut egui::Ui, s: &mut Session, rect: Rect) {
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(14));
    let Some(c) = camera_at(s) else {
        let text = if s.cut.person.is_none() { "pick a person to follow" } else { "the cut does not cover this frame" };
        painter.text(rect.center(), egui::Align2::CENTER_CENTER, text, egui::FontId::proportional(14.0), Color32::GRAY);
        return;
    };
    let cam = &s.scene.cameras[c];
    let (w, h) = s.picture[c];
    let scale = (rect.width() / w).min(rect.height() / h);
    let pic = Rect::from_center_size(rect.center(), Vec2::new(w * scale, h * scale));
    if let Some((tex, _)) = &s.textures[c] {
        painter.image(tex.id(), pic, Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
    }
    painter.rect_stroke(pic, 0.0, Stroke::new(3.0, camera_colour(c)), egui::StrokeKind::Outside);
    // the followed person in this view
    if let (Some(person), Some(f)) = (s.cut.person, s.camera_frame(c)) {
        for (d, det) in s.scene.poses[c].at(f).iter().enumerate() {
            if s.review.person_of(c, f, d) != person {
                continue;
            }
            if let Some(b) = det.bbox() {
                let at = |x: f32, y: f32| Pos2::new(pic.min.x + x * scale, pic.min.y + y * scale);
                let r = Rect::from_min_max(at(b.left, b.top), at(b.right, b.bottom));
                painter.rect_stroke(r, 0.0, Stroke::new(2.0, person_colour(person)), egui::StrokeKind::Outside);
            }
        }
    }
    let caption = format!("cut: {}", cam.name);
    painter.text(
        pic.left_top() + Vec2::new(6.0, 4.0),
        egui::Align2::LEFT_TOP,
        caption,
        egui::FontId::monospace(13.0),
        Color32::WHITE,
    );
}

fn strip_view(ui: &mut egui::Ui, s: &mut Session, rect: Rect) {
    let response = ui.interact(rect, ui.scope_id().with("cut-strip"), Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(30));
    let (first, last) = (s.play.first, s.play.last);
    let span = (last - first).max(1.0);
    let x_of = |t: f64| rect.min.x + ((t - first) / span) as f32 * rect.width();
    let t_of = |x: f32| (first + ((x - rect.min.x) / rect.width()).clamp(0.0, 1.0) as f64 * span).round() as i64;
    let band = Rect::from_min_max(rect.min, Pos2::new(rect.max.x, rect.min.y + rect.height() * 0.55));
    for f in &s.cut.frames {
        let (x0, x1) = (x_of(f.frame as f64 - 0.5), x_of(f.frame as f64 + 0.5));
        let colour = if f.visible { camera_colour(f.camera) } else { camera_colour(f.camera).gamma_multiply(0.35) };
        painter.rect_filled(
            Rect::from_min_max(Pos2::new(x0, band.min.y), Pos2::new(x1.max(x0 + 1.0), band.max.y)),
            0.0,
            colour,
        );
    }
    // the cost per frame, under the cameras
    let finite: Vec<f64> = s.cut.frames.iter().map(|f| f.cost).filter(|c| c.is_finite()).collect();
    let top = finite.iter().cloned().fold(1e-9, f64::max);
    let pts: Vec<Pos2> = s
        .cut
        .frames
        .iter()
        .filter(|f| f.cost.is_finite())
        .map(|f| Pos2::new(x_of(f.frame as f64), rect.max.y - 2.0 - (f.cost / top) as f32 * (rect.height() * 0.4)))
        .collect();
    if pts.len() >= 2 {
        painter.line(pts, Stroke::new(1.0, Color32::LIGHT_GRAY));
    }
    // pins
    if let Some(person) = s.cut.person {
        for (_, a, b, cam) in s.review.association().pins.iter().filter(|p| p.0 == person) {
            let r = Rect::from_min_max(
                Pos2::new(x_of(*a as f64 - 0.5), rect.min.y),
                Pos2::new(x_of(*b as f64 + 0.5), band.max.y),
            );
            painter.rect_stroke(r, 0.0, Stroke::new(2.0, Color32::WHITE), egui::StrokeKind::Inside);
            painter.text(
                r.left_top() + Vec2::new(3.0, 1.0),
                egui::Align2::LEFT_TOP,
                format!("pin {cam}"),
                egui::FontId::proportional(10.0),
                Color32::WHITE,
            );
        }
    }
    if let Some((a, b)) = s.cut.range {
        let r = Rect::from_min_max(
            Pos2::new(x_of(a as f64 - 0.5), rect.min.y),
            Pos2::new(x_of(b as f64 + 0.5), rect.max.y),
        );
        painter.rect_filled(r, 0.0, Color32::from_white_alpha(40));
    }
    let x = x_of(s.play.t);
    painter.line_segment([Pos2::new(x, rect.min.y), Pos2::new(x, rect.max.y)], Stroke::new(2.0, Color32::WHITE));
    if let Some(pos) = response.interact_pointer_pos() {
        let t = t_of(pos.x);
        if response.drag_started() {
            s.cut.drag_from = Some(t);
        }
        if response.dragged() {
            if let Some(a) = s.cut.drag_from {
                s.cut.range = Some((a.min(t), a.max(t)));
            }
        }
        if response.clicked() {
            s.play.t = (t as f64).clamp(first, last);
            s.play.playing = false;
            s.cut.range = None;
        }
    }
    if response.drag_stopped() {
        s.cut.drag_from = None;
    }
}

fn pin_row(ui: &mut egui::Ui, s: &mut Session) {
    ui.horizontal(|ui| {
        let Some((a, b)) = s.cut.range else {
            for (c, cam) in s.scene.cameras.iter().enumerate() {
                ui.label(
                    egui::RichText::new(format!(" {} ", cam.name))
                        .background_color(camera_colour(c))
                        .color(Color32::BLACK),
                );
            }
            ui.label(egui::RichText::new("· drag over the strip to pick a range, then a camera to pin it").weak());
            lock_shot_button(ui, s);
            return;
        };
        ui.label(format!("frames {a}–{b}: pin"));
        let mut chosen = None;
        for (c, cam) in s.scene.cameras.iter().enumerate() {
            let b = egui::Button::new(egui::RichText::new(&cam.name).color(Color32::BLACK)).fill(camera_colour(c));
            if ui.add(b).clicked() {
                chosen = Some(c);
            }
        }
        if ui.button("Cancel").clicked() {
            s.cut.range = None;
        }
        if let (Some(c), Some(person)) = (chosen, s.cut.person) {
            match s.review.pin(person, a, b, c) {
                Ok(()) => s.say(
                    format!("frames {a}–{b} of person {person}'s cut pinned to {}", s.scene.cameras[c].name),
                    false,
                ),
                Err(e) => s.say(e.to_string(), true),
            }
            s.cut.range = None;
        }
    });
}

/// The shot under the playhead: its first and last reference frames and camera.
pub fn shot_at_playhead(s: &Session) -> Option<(i64, i64, usize)> {
    let t = s.play.t.round() as i64;
    let i = s.cut.frames.iter().position(|f| f.frame == t)?;
    let c = s.cut.frames[i].camera;
    let same = |f: &CutFrame| f.camera == c;
    let mut a = i;
    while a > 0 && same(&s.cut.frames[a - 1]) && s.cut.frames[a - 1].frame + 1 == s.cut.frames[a].frame {
        a -= 1;
    }
    let mut b = i;
    while b + 1 < s.cut.frames.len()
        && same(&s.cut.frames[b + 1])
        && s.cut.frames[b].frame + 1 == s.cut.frames[b + 1].frame
    {
        b += 1;
    }
    Some((s.cut.frames[a].frame, s.cut.frames[b].frame, c))
}

/// "Lock this shot": pins the shot under the playhead (its range, its camera), so re-solving with
/// other settings or pins keeps it.
fn lock_shot_button(ui: &mut egui::Ui, s: &mut Session) {
    let (Some(person), Some((a, b, c))) = (s.cut.person, shot_at_playhead(s).filter(|_| s.cut.is_current())) else {
        return;
    };
    let cam = s.scene.cameras[c].name.clone();
    if ui.button(format!("Lock this shot ({cam}, frames {a}–{b})")).clicked() {
        match s.review.pin(person, a, b, c) {
            Ok(()) => s.say(format!("shot {a}–{b} of person {person}'s cut locked to {cam}"), false),
            Err(e) => s.say(e.to_string(), true),
        }
    }
}

fn export_buttons(ui: &mut egui::Ui, s: &mut Session) {
    render_button(ui, s);
    let Some(person) = s.cut.person.filter(|_| !s.cut.frames.is_empty()) else { return };
    let title = format!("person_{person}");
    let formats = [
        ("FCPXML…", "fcpxml", "Final Cut Pro / Resolve: multicam clip, the cut as angle selections"),
        ("FCP 7 XML…", "xml", "Premiere / Resolve: the synced angles stacked, and the cut"),
        ("OTIO…", "otio", "OpenTimelineIO: a track per angle and the cut track"),
        ("EDL…", "edl", "CMX 3600: the flattened cut"),
    ];
    ui.label("export");
    for (label, ext, hover) in formats {
        if ui.button(label).on_hover_text(hover).clicked() {
            let mut synced = (*s.scene).clone();
            synced.timeline = s.review.timeline.clone();
            if let Some(path) = rfd::FileDialog::new().set_file_name(format!("{title}.{ext}")).save_file() {
                let shots = crate::cut::shots(&synced, &s.cut.frames);
                let text = match ext {
                    "edl" => crate::cut::edl(&synced, &title, &shots),
                    "otio" => crate::cut::otio(&synced, &title, &shots),
                    "fcpxml" => crate::cut::fcpxml(&synced, &title, &shots),
                    _ => crate::cut::xmeml(&synced, &title, &shots),
                };
                match crate::store::write_atomic(&path, text.as_bytes()) {
                    Ok(()) => s.say(format!("exported {}", path.display()), false),
                    Err(e) => s.say(format!("export failed: {e}"), true),
                }
            }
        }
    }
}

/// "Render MP4…": the cut encoded in the background, with progress and cancel.
fn render_button(ui: &mut egui::Ui, s: &mut Session) {
    use std::sync::atomic::Ordering;
    if let Some(r) = &s.cut.render {
        if let Ok(result) = r.done.try_recv() {
            s.cut.render = None;
            match result {
                Ok(m) => s.say(m, false),
                Err(e) => s.say(e, true),
            }
        } else {
            let f = *r.progress.lock().expect("progress");
            ui.add(egui::ProgressBar::new(f as f32).show_percentage().desired_width(160.0).text("rendering"));
            if ui.button("Cancel render").clicked() {
                r.cancel.store(true, Ordering::Relaxed);
            }
            return;
        }
    }
    let Some(person) = s.cut.person.filter(|_| !s.cut.frames.is_empty() && s.cut.is_current()) else { return };
    if !ui.button("Render MP4…").clicked() {
        return;
    }
    let Some(path) = rfd::FileDialog::new().set_file_name(format!("person_{person}.mp4")).save_file() else { return };
    start_render(s, person, path, ui.ctx().clone());
}

/// Starts rendering the cut on screen to `path` (also used by tests).
pub fn start_render(s: &mut Session, person: i64, path: std::path::PathBuf, repaint: egui::Context) {
    let mut synced = (*s.scene).clone();
    synced.timeline = s.review.timeline.clone();
    let frames = s.cut.frames.clone();
    // the followed person's detections, as the window shows them (edits included)
    let mut mine = std::collections::HashSet::new();
    for (c, track) in s.scene.poses.iter().enumerate() {
        for (f, dets) in track.frames.iter().enumerate() {
            for d in 0..dets.len() {
                if s.review.person_of(c, f, d) == person {
                    mine.insert((c, f, d));
                }
            }
        }
    }
    let c = person_colour(person).to_array();
    let name = s.review.association().names.get(&person).cloned().unwrap_or_else(|| format!("person {person}"));
    let opts = crate::cut::RenderOptions { size: None, overlay: Some((person, [c[0], c[1], c[2]])), label: Some(name) };
    let progress = Arc::new(std::sync::Mutex::new(0.0));
    let cancel = Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (tx, done) = channel();
    let (p, r) = (progress.clone(), repaint.clone());
    let job = crate::job::Job::new(
        cancel.clone(),
        Arc::new(move |f, _: &str| {
            *p.lock().expect("progress") = f;
            r.request_repaint();
        }),
    );
    std::thread::Builder::new()
        .name("troupe-render".into())
        .spawn(move || {
            let who = |c: usize, f: usize, d: usize| if mine.contains(&(c, f, d)) { person } else { -1 };
            let result = match crate::cut::render_cut(&synced, &frames, &who, &path, &opts, &job) {
                Err(_) => Err(format!("render cancelled: {} was not written", path.display())),
                Ok(Err(e)) => Err(format!("render failed: {e}")),
                Ok(Ok(st)) => Ok(format!(
                    "rendered {} frames {}×{} ({}, {}) → {}",
                    st.frames,
                    st.width,
                    st.height,
                    st.codec,
                    match &st.audio {
                        Ok(cam) => format!("sound from {cam}"),
                        Err(why) => format!("no sound: {why}"),
                    },
                    path.display()
                )),
            };
            let _ = tx.send(result);
            repaint.request_repaint();
        })
        .expect("a render thread");
    s.cut.render = Some(RenderRun { done, progress, cancel });
}

impl CutView {
    /// A render is running.
    pub fn is_rendering(&self) -> bool {
        self.render.is_some()
    }
}
