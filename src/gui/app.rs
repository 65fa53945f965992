//! The window: menus, the panels around the camera grid, key dispatch, scene loading off the UI
//! thread, the recent-scenes list and the frame-time overlay.

use super::session::{load, Loaded, Session, Tab};
use super::shortcuts::{self, Action};
use super::{cut_panel, edit, people, pipeline_panel, queue_panel, timeline, tsne_panel, viewport3d, views};
use crate::pipeline::Stage;
use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::sync::mpsc::{channel, Receiver};
use std::time::Instant;

#[derive(Debug, Clone, Copy)]
pub struct AppOptions {
    /// Make proxies in the background when a scene has none.
    pub make_proxies: bool,
    /// Remember opened scenes in the user's config folder.
    pub remember_recent: bool,
}

impl Default for AppOptions {
    fn default() -> Self {
        AppOptions { make_proxies: true, remember_recent: true }
    }
}

pub struct ReviewApp {
    pub session: Option<Session>,
    loading: Option<(PathBuf, Receiver<Result<Loaded, String>>)>,
    recent: Vec<PathBuf>,
    pub show_help: bool,
    pub frame_times: FrameTimes,
    error: Option<String>,
    options: AppOptions,
    /// The wgpu renderer is there (the 3D viewport's resources are installed).
    wgpu: bool,
    /// The tab a newly opened scene starts on.
    pub start_tab: Tab,
}

/// The UI thread's time per frame (what makes the window feel stuck when it is long).
#[derive(Default)]
pub struct FrameTimes {
    pub show: bool,
    pub samples: VecDeque<f32>,
    presented: Vec<(Instant, u64)>,
    pub playback_fps: f64,
}

impl FrameTimes {
    const KEEP: usize = 600;

    pub fn push(&mut self, ms: f32) {
        if self.samples.len() == Self::KEEP {
            self.samples.pop_front();
        }
        self.samples.push_back(ms);
    }

    /// The q-quantile of the kept samples (ms).
    pub fn quantile(&self, q: f64) -> f32 {
        let mut v: Vec<f32> = self.samples.iter().copied().collect();
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f32::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize]
    }

    /// Mean frames presented per second per playing camera over the last second or so.
    fn update_playback(&mut self, presented: &[u64]) {
        let now = Instant::now();
        let total: u64 = presented.iter().sum();
        self.presented.push((now, total));
        while self.presented.len() > 2 && now.duration_since(self.presented[0].0).as_secs_f64() > 1.0 {
            self.presented.remove(0);
        }
        let (t0, n0) = self.presented[0];
        let dt = now.duration_since(t0).as_secs_f64();
        let cams = presented.len().max(1) as f64;
        self.playback_fps = if dt > 0.2 { (total - n0) as f64 / dt / cams } else { 0.0 };
    }
}

impl ReviewApp {
    pub fn new(ctx: &egui::Context, scene: Option<PathBuf>, options: AppOptions) -> ReviewApp {
        let mut app = ReviewApp {
            session: None,
            loading: None,
            recent: if options.remember_recent { read_recent() } else { Vec::new() },
            show_help: false,
            frame_times: FrameTimes::default(),
            error: None,
            options,
            wgpu: false,
            start_tab: Tab::Cameras,
        };
        if let Some(p) = scene {
            app.open(ctx, p);
        }
        app
    }

    /// Installs the 3D viewport's GPU resources on the wgpu renderer.
    pub fn with_wgpu(mut self, render_state: Option<&eframe::egui_wgpu::RenderState>) -> ReviewApp {
        if let Some(rs) = render_state {
            viewport3d::install(rs);
            self.wgpu = true;
        }
        self
    }

    /// Starts loading a scene in the background (the window keeps responding).
    pub fn open(&mut self, ctx: &egui::Context, root: PathBuf) {
        let (tx, rx) = channel();
        let (r, repaint) = (root.clone(), ctx.clone());
        std::thread::spawn(move || {
            let _ = tx.send(load(&r));
            repaint.request_repaint();
        });
        self.loading = Some((root, rx));
    }

    /// Loads a scene before returning (tests, scripts).
    pub fn open_now(&mut self, ctx: &egui::Context, root: &Path) -> Result<(), String> {
        let loaded = load(root)?;
        self.opened(ctx, root.to_path_buf(), loaded);
        Ok(())
    }

    fn opened(&mut self, ctx: &egui::Context, root: PathBuf, loaded: Loaded) {
        if let Some(old) = &self.session {
            old.cancel_work();
        }
        let mut session = Session::new(loaded, ctx, self.options.make_proxies);
        session.tab = self.start_tab;
        self.session = Some(session);
        self.error = None;
        if self.options.remember_recent {
            self.recent.retain(|p| *p != root);
            self.recent.insert(0, root);
            self.recent.truncate(10);
            write_recent(&self.recent);
        }
    }

    pub fn show(&mut self, ui: &mut egui::Ui) {
        let start = Instant::now();
        let ctx = ui.ctx().clone();
        if let Some((root, rx)) = &self.loading {
            if let Ok(r) = rx.try_recv() {
                let root = root.clone();
                self.loading = None;
                match r {
                    Ok(loaded) => self.opened(&ctx, root, loaded),
                    Err(e) => self.error = Some(e),
                }
            }
        }
        let dt = ctx.input(|i| i.stable_dt).min(0.1) as f64;
        if let Some(s) = &mut self.session {
            s.tick(&ctx, dt);
        }
        for a in shortcuts::pressed(&ctx) {
            self.act(&ctx, a);
        }
        egui::Panel::top("menu").show(ui, |ui| self.menu(ui));
        egui::Panel::bottom("status").show(ui, |ui| self.status_line(ui));
        let wgpu = self.wgpu;
        match &mut self.session {
            Some(s) => {
                egui::Panel::bottom("timeline").show(ui, |ui| timeline::transport(ui, s));
                egui::Panel::left("pipeline").resizable(true).default_size(240.0).show(ui, |ui| {
                    egui::ScrollArea::vertical()
                        .id_salt("pipeline")
                        .show(ui, |ui| pipeline_panel::pipeline_panel(ui, s));
                });
                egui::Panel::right("people")
                    .resizable(true)
                    .default_size(320.0)
                    .show(ui, |ui| people::people_panel(ui, s));
                let fill = egui::Frame::NONE.fill(ui.visuals().panel_fill);
                egui::CentralPanel::default().frame(fill).show(ui, |ui| {
                    ui.horizontal(|ui| {
                        ui.add_space(4.0);
                        ui.selectable_value(&mut s.tab, Tab::Cameras, "Cameras");
                        ui.selectable_value(&mut s.tab, Tab::Tsne, "t-SNE of the descriptors");
                        ui.selectable_value(&mut s.tab, Tab::View3d, "3D skeletons");
                        ui.selectable_value(&mut s.tab, Tab::Cut, "Cut");
                        ui.selectable_value(&mut s.tab, Tab::Queue, "Review queue");
                    });
                    match s.tab {
                        Tab::Cameras => views::camera_grid(ui, s),
                        Tab::Tsne => tsne_panel::tsne_panel(ui, s),
                        Tab::View3d => viewport3d::viewport(ui, s, wgpu),
                        Tab::Cut => cut_panel::cut_panel(ui, s),
                        Tab::Queue => queue_panel::queue_panel(ui, s),
                    }
                });
            }
            None => {
                egui::CentralPanel::default().show(ui, |ui| self.welcome(ui));
            }
        }
        shortcuts::help_window(&ctx, &mut self.show_help);
        let ms = start.elapsed().as_secs_f32() * 1000.0;
        self.frame_times.push(ms);
        if let Some(s) = &self.session {
            self.frame_times.update_playback(&s.presented);
        }
        if self.frame_times.show {
            self.frame_time_overlay(&ctx);
        }
    }

    fn welcome(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        ui.vertical_centered(|ui| {
            ui.add_space(60.0);
            ui.heading("Troupe");
            ui.label("who is who across cameras and time");
            ui.add_space(20.0);
            if let Some((root, _)) = &self.loading {
                ui.add(egui::Spinner::new());
                ui.label(format!("opening {} …", root.display()));
            } else if ui.button("Open a scene folder… (Ctrl+O)").clicked() {
                self.pick_scene(&ctx);
            }
            if let Some(e) = &self.error {
                ui.add_space(10.0);
                ui.colored_label(egui::Color32::LIGHT_RED, e);
            }
            if !self.recent.is_empty() {
                ui.add_space(20.0);
                ui.label("Recent scenes");
                let mut pick = None;
                for p in &self.recent {
                    if ui.link(p.display().to_string()).clicked() {
                        pick = Some(p.clone());
                    }
                }
                if let Some(p) = pick {
                    self.open(&ctx, p);
                }
            }
        });
    }

    fn pick_scene(&mut self, ctx: &egui::Context) {
        if let Some(dir) = rfd::FileDialog::new().set_title("Open a scene folder").pick_folder() {
            self.open(ctx, dir);
        }
    }

    fn menu(&mut self, ui: &mut egui::Ui) {
        let ctx = ui.ctx().clone();
        egui::MenuBar::new().ui(ui, |ui| {
            ui.menu_button("File", |ui| {
                if ui.button("Open scene…").clicked() {
                    self.pick_scene(&ctx);
                }
                ui.menu_button("Recent", |ui| {
                    let mut pick = None;
                    for p in &self.recent {
                        if ui.button(p.display().to_string()).clicked() {
                            pick = Some(p.clone());
                        }
                    }
                    if self.recent.is_empty() {
                        ui.label("none yet");
                    }
                    if let Some(p) = pick {
                        self.open(&ctx, p);
                    }
                });
                if ui.add_enabled(self.session.is_some(), egui::Button::new("Close scene")).clicked() {
                    if let Some(s) = self.session.take() {
                        s.cancel_work();
                    }
                }
                if ui.button("Quit").clicked() {
                    ctx.send_viewport_cmd(egui::ViewportCommand::Close);
                }
            });
            let Some(s) = &mut self.session else {
                ui.menu_button("Help", |ui| {
                    if ui.button("Shortcuts (F1)").clicked() {
                        self.show_help = true;
                    }
                });
                return;
            };
            ui.menu_button("Edit", |ui| {
                let items: [(&str, Action, bool); 9] = [
                    ("Undo", Action::Undo, s.review.can_undo()),
                    ("Redo", Action::Redo, s.review.can_redo()),
                    ("Merge selected people", Action::Merge, s.selection.people.len() >= 2),
                    ("Split selected person", Action::Split, s.selection.people.len() == 1),
                    ("Selected tracklet → new person", Action::NewPerson, !s.selection.tracklets.is_empty()),
                    ("Mark tracklet spurious", Action::Spurious, !s.selection.tracklets.is_empty()),
                    ("Mark detection spurious", Action::SpuriousDetection, s.selection.detection.is_some()),
                    ("Rename person", Action::Rename, s.selection.people.len() == 1),
                    ("Lock / unlock person", Action::Lock, s.selection.people.len() == 1),
                ];
                for (label, action, enabled) in items {
                    if ui.add_enabled(enabled, egui::Button::new(label)).clicked() {
                        act_on(s, action);
                    }
                }
            });
            ui.menu_button("View", |ui| {
                ui.checkbox(&mut s.view.skeletons, "Skeletons (E)");
                ui.checkbox(&mut s.view.boxes, "Boxes (B)");
                ui.checkbox(&mut s.view.labels, "Labels (T)");
                ui.checkbox(&mut s.view.trails, "Tracklet trails (R)");
                ui.checkbox(&mut s.view.reprojection, "3D skeletons reprojected (P)");
                ui.separator();
                ui.menu_button("Cameras", |ui| {
                    for (c, cam) in s.scene.cameras.iter().enumerate() {
                        let mut shown = !s.view.hidden[c];
                        if ui.checkbox(&mut shown, &cam.name).changed() {
                            s.view.hidden[c] = !shown;
                        }
                    }
                    if ui.button("Show all").clicked() {
                        s.view.hidden.iter_mut().for_each(|h| *h = false);
                    }
                });
                if ui.add_enabled(s.view.maximised.is_some(), egui::Button::new("Back to the grid (F)")).clicked() {
                    s.view.maximised = None;
                }
                ui.checkbox(&mut self.frame_times.show, "Frame-time overlay (F12)");
            });
            ui.menu_button("Pipeline", |ui| {
                let idle = s.pipeline.is_none();
                if ui.add_enabled(idle, egui::Button::new("Run all stages")).clicked() {
                    s.run_stages(Stage::ALL.to_vec());
                }
                if ui.add_enabled(idle, egui::Button::new("Re-cluster with my edits")).clicked() {
                    s.run_stages(vec![Stage::Cluster]);
                }
                if ui.add_enabled(s.is_busy(), egui::Button::new("Cancel")).clicked() {
                    s.cancel_work();
                }
            });
            ui.menu_button("Export", |ui| export_menu(ui, s));
            ui.menu_button("Help", |ui| {
                if ui.button("Shortcuts (F1)").clicked() {
                    self.show_help = true;
                }
            });
        });
    }

    fn status_line(&self, ui: &mut egui::Ui) {
        ui.horizontal(|ui| match &self.session {
            Some(s) => {
                ui.label(egui::RichText::new(s.root.display().to_string()).monospace().weak());
                ui.separator();
                let n: usize = s.review.edit_log().len();
                ui.label(format!("{n} entries in the edit log"));
                if let Some(m) = &s.message {
                    ui.separator();
                    let colour = if m.error { egui::Color32::LIGHT_RED } else { ui.visuals().text_color() };
                    ui.colored_label(colour, &m.text);
                }
            }
            None => {
                ui.label("no scene open");
            }
        });
    }

    fn frame_time_overlay(&self, ctx: &egui::Context) {
        egui::Area::new(egui::Id::unique("frame-times")).anchor(egui::Align2::RIGHT_TOP, [-330.0, 30.0]).show(
            ctx,
            |ui| {
                egui::Frame::popup(ui.style()).show(ui, |ui| {
                    let f = &self.frame_times;
                    ui.monospace(format!(
                        "UI frame  p50 {:.1} ms  p95 {:.1} ms  max {:.1} ms\nplayback  {:.1} frames/s per camera",
                        f.quantile(0.5),
                        f.quantile(0.95),
                        f.quantile(1.0),
                        f.playback_fps
                    ));
                });
            },
        );
    }

    fn act(&mut self, ctx: &egui::Context, a: Action) {
        match a {
            Action::Help => self.show_help = !self.show_help,
            Action::FrameTime => self.frame_times.show = !self.frame_times.show,
            Action::Open => self.pick_scene(ctx),
            _ => {
                if let Some(s) = &mut self.session {
                    act_on(s, a);
                }
            }
        }
    }
}

/// The session-level actions (edits, transport, view).
pub fn act_on(s: &mut Session, a: Action) {
    match a {
        // in the review queue, Space skips the decision shown
        Action::PlayPause if s.tab == Tab::Queue => queue_panel::answer(s, None),
        Action::PlayPause => timeline::play_pause(s),
        Action::QueueAccept if s.tab == Tab::Queue => queue_panel::answer(s, Some(crate::queue::Answer::Accept)),
        Action::QueueReject if s.tab == Tab::Queue => queue_panel::answer(s, Some(crate::queue::Answer::Reject)),
        Action::QueueAccept | Action::QueueReject => {}
        Action::ShuttleBack => timeline::shuttle(s, false),
        Action::ShuttleForward => timeline::shuttle(s, true),
        Action::Pause => s.play.playing = false,
        Action::StepBack => timeline::step(s, -1.0),
        Action::StepForward => timeline::step(s, 1.0),
        Action::Home => timeline::go(s, s.play.first),
        Action::End => timeline::go(s, s.play.last),
        Action::Merge => edit::merge_selected(s),
        Action::Split => edit::split_selected(s),
        Action::AssignToRow(n) => edit::assign_to_row(s, n),
        Action::NewPerson => edit::new_person(s),
        Action::Spurious => edit::spurious(s),
        Action::SpuriousDetection => edit::spurious_detection(s),
        Action::Rename => edit::start_rename(s),
        Action::Lock => edit::toggle_lock(s),
        Action::Undo => edit::undo(s),
        Action::Redo => edit::redo(s),
        Action::ToggleSkeletons => s.view.skeletons = !s.view.skeletons,
        Action::ToggleBoxes => s.view.boxes = !s.view.boxes,
        Action::ToggleLabels => s.view.labels = !s.view.labels,
        Action::ToggleTrails => s.view.trails = !s.view.trails,
        Action::ToggleReprojection => s.view.reprojection = !s.view.reprojection,
        Action::Maximise => {
            s.view.maximised = match (s.view.maximised, s.hovered_camera) {
                (Some(_), _) => None,
                (None, Some(c)) => Some(c),
                (None, None) => None,
            }
        }
        Action::Deselect => {
            s.selection = Default::default();
            s.rename = None;
        }
        Action::RunPipeline => s.run_stages(Stage::ALL.to_vec()),
        Action::Recluster => s.run_stages(vec![Stage::Cluster]),
        Action::Cancel => s.cancel_work(),
        Action::Help | Action::FrameTime | Action::Open => {}
    }
}

fn export_menu(ui: &mut egui::Ui, s: &mut Session) {
    let save = |name: &str| rfd::FileDialog::new().set_file_name(name).save_file();
    if ui.button("Identities CSV (with my edits)…").clicked() {
        if let Some(p) = save("identities.csv") {
            let r = crate::review::export_identities(&s.review, &p);
            s.say(result_text(r.map(|_| p.display().to_string())), false);
        }
    }
    if ui.button("MOTChallenge, one file per camera…").clicked() {
        if let Some(dir) = rfd::FileDialog::new().set_title("Folder for the MOT files").pick_folder() {
            let r = crate::review::export_mot(&s.review, &s.scene, &dir);
            s.say(result_text(r.map(|f| format!("{} files in {}", f.len(), dir.display()))), false);
        }
    }
    if ui.button("Edit log (JSON lines)…").clicked() {
        if let Some(p) = save("edits.jsonl") {
            let r = crate::review::export_edit_log(&s.review, &p);
            s.say(result_text(r.map(|_| p.display().to_string())), false);
        }
    }
    let skeletons = s.out.join("skeletons3d.csv");
    if ui.add_enabled(skeletons.exists(), egui::Button::new("3D skeletons CSV…")).clicked() {
        if let Some(p) = save("skeletons3d.csv") {
            let r = std::fs::read(&skeletons).and_then(|b| crate::store::write_atomic(&p, &b));
            s.say(result_text(r.map(|_| p.display().to_string())), false);
        }
    }
    if ui.button("The cut (EDL, OTIO, MP4): in the Cut tab").clicked() {
        s.tab = Tab::Cut;
        ui.close();
    }
    if let Some(m) = &mut s.message {
        m.error = m.text.starts_with("export failed");
    }
}

fn result_text(r: std::io::Result<String>) -> String {
    match r {
        Ok(what) => format!("exported {what}"),
        Err(e) => format!("export failed: {e}"),
    }
}

fn recent_file() -> Option<PathBuf> {
    let base = std::env::var_os("XDG_CONFIG_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".config")))?;
    Some(base.join("troupe").join("recent.json"))
}

fn read_recent() -> Vec<PathBuf> {
    let Some(p) = recent_file() else { return Vec::new() };
    std::fs::read(p).ok().and_then(|b| serde_json::from_slice::<Vec<PathBuf>>(&b).ok()).unwrap_or_default()
}

fn write_recent(list: &[PathBuf]) {
    if let Some(p) = recent_file() {
        let _ = crate::store::write_atomic(&p, serde_json::to_string(list).expect("paths serialise").as_bytes());
    }
}
