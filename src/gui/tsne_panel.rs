//! The t-SNE panel: the detections' descriptors embedded in 2-D in the background (pretrained or
//! adapted — the paper's Fig. 8/9 comparison, live), coloured by person, camera or tracklet; hover
//! shows the crop; drag a lasso (Shift: a box) to select detections, then assign them to a person
//! or split them into a new one — each an ordinary edit, one undo step.

use super::crops::Crops;
use super::palette::person_colour;
use super::session::Session;
use crate::job::Job;
use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};
use std::collections::{BTreeSet, HashMap};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, Mutex};

/// Embeddings of more detections than this use a seeded random subset (interactive speed).
pub const MAX_POINTS: usize = 20_000;

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DescriptorSet {
    Pretrained,
    Adapted,
}

impl DescriptorSet {
    fn file(self) -> &'static str {
        match self {
            DescriptorSet::Pretrained => "pretrained",
            DescriptorSet::Adapted => "adapted",
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ColourBy {
    Person,
    Camera,
    Tracklet,
}

pub struct Embedded {
    /// (camera, frame, detection) per point.
    pub index: Vec<(usize, usize, usize)>,
    pub points: Vec<[f32; 2]>,
    pub kl: f64,
    pub total: usize,
}

enum Run {
    Computing { rx: Receiver<Result<Embedded, String>>, progress: Arc<Mutex<(f64, String)>>, cancel: Arc<AtomicBool> },
    Done(Embedded),
    Failed(String),
}

pub struct TsneView {
    pub set: DescriptorSet,
    pub colour: ColourBy,
    runs: HashMap<DescriptorSet, Run>,
    /// Selected points (indices into the shown embedding).
    pub picked: Vec<usize>,
    /// The lasso being drawn, in embedding coordinates.
    lasso: Vec<[f32; 2]>,
    hover: Crops,
    /// The person "Assign selection" gives the selection to.
    pub assign_to: Option<i64>,
    /// Where the last frame drew the embedding: (screen centre, embedding centre, pixels per unit).
    pub screen: Option<(Pos2, [f32; 2], f32)>,
}

impl Default for TsneView {
    fn default() -> Self {
        TsneView {
            set: DescriptorSet::Adapted,
            colour: ColourBy::Person,
            runs: HashMap::new(),
            picked: Vec::new(),
            lasso: Vec::new(),
            hover: Crops::default(),
            assign_to: None,
            screen: None,
        }
    }
}

impl TsneView {
    /// Where embedding point `p` was drawn.
    pub fn to_screen(&self, p: [f32; 2]) -> Option<Pos2> {
        let (c, mid, scale) = self.screen?;
        Some(c + Vec2::new((p[0] - mid[0]) * scale, (p[1] - mid[1]) * scale))
    }

    pub fn embedding(&self) -> Option<&Embedded> {
        match self.runs.get(&self.set) {
            Some(Run::Done(e)) => Some(e),
            _ => None,
        }
    }

    /// Starts computing the embedding of `set` unless it exists or is being computed.
    pub fn compute(
        &mut self,
        s_out: &std::path::Path,
        names: Vec<String>,
        set: DescriptorSet,
        repaint: &egui::Context,
    ) {
        if matches!(self.runs.get(&set), Some(Run::Done(_) | Run::Computing { .. })) {
            return;
        }
        let (tx, rx) = channel();
        let progress = Arc::new(Mutex::new((0.0, "loading descriptors".to_string())));
        let cancel = Arc::new(AtomicBool::new(false));
        let (out, p, c, repaint) = (s_out.to_path_buf(), progress.clone(), cancel.clone(), repaint.clone());
        std::thread::Builder::new()
            .name("troupe-tsne".into())
            .spawn(move || {
                let r = embed(&out, &names, set, &p, c, &repaint);
                let _ = tx.send(r);
                repaint.request_repaint();
            })
            .expect("a t-SNE thread");
        self.runs.insert(set, Run::Computing { rx, progress, cancel });
    }

    fn poll(&mut self) {
        for run in self.runs.values_mut() {
            if let Run::Computing { rx, .. } = run {
                if let Ok(r) = rx.try_recv() {
                    *run = match r {
                        Ok(e) => Run::Done(e),
                        Err(e) => Run::Failed(e),
                    };
                }
            }
        }
    }

    pub fn cancel(&self) {
        for run in self.runs.values() {
            if let Run::Computing { cancel, .. } = run {
                cancel.store(true, Ordering::Relaxed);
            }
        }
    }
}

fn embed(
    out: &std::path::Path,
    names: &[String],
    set: DescriptorSet,
    progress: &Arc<Mutex<(f64, String)>>,
    cancel: Arc<AtomicBool>,
    repaint: &egui::Context,
) -> Result<Embedded, String> {
    let d = crate::descriptor::load_descriptors(out, names, set.file()).map_err(|e| e.to_string())?;
    let total = d.index.len();
    let mut rows: Vec<usize> = (0..total).collect();
    if total > MAX_POINTS {
        let mut rng = crate::adapt::mining::Rng::new(11);
        for i in 0..MAX_POINTS {
            let j = i + rng.below(total - i);
            rows.swap(i, j);
        }
        rows.truncate(MAX_POINTS);
        rows.sort();
    }
    let x = crate::io::npy::Matrix {
        rows: rows.len(),
        cols: d.dims,
        data: rows.iter().flat_map(|&r| d.row(r).iter().copied()).collect(),
    };
    let (p, r) = (progress.clone(), repaint.clone());
    let job = Job::new(
        cancel,
        Arc::new(move |f, m: &str| {
            *p.lock().expect("progress") = (f, m.to_string());
            r.request_repaint();
        }),
    );
    let e = crate::tsne::tsne(&x, &Default::default(), &job).map_err(|e| e.to_string())?;
    Ok(Embedded {
        index: rows.iter().map(|&r| d.index[r]).collect(),
        points: e.points.iter().map(|q| [q[0] as f32, q[1] as f32]).collect(),
        kl: e.kl,
        total,
    })
}

pub fn tsne_panel(ui: &mut egui::Ui, s: &mut Session) {
    let names: Vec<String> = s.scene.cameras.iter().map(|c| c.name.clone()).collect();
    let adapted_exists = s.out.join("descriptors/adapted.npy").exists();
    let pretrained_exists = s.out.join("descriptors/pretrained.npy").exists();
    if !adapted_exists && s.tsne.set == DescriptorSet::Adapted {
        s.tsne.set = DescriptorSet::Pretrained;
    }
    s.tsne.poll();
    ui.horizontal(|ui| {
        ui.label("Descriptors:");
        ui.add_enabled_ui(pretrained_exists, |ui| {
            ui.selectable_value(&mut s.tsne.set, DescriptorSet::Pretrained, "pretrained");
        });
        ui.add_enabled_ui(adapted_exists, |ui| {
            ui.selectable_value(&mut s.tsne.set, DescriptorSet::Adapted, "adapted");
        });
        ui.separator();
        ui.label("Colour by:");
        ui.selectable_value(&mut s.tsne.colour, ColourBy::Person, "person");
        ui.selectable_value(&mut s.tsne.colour, ColourBy::Camera, "camera");
        ui.selectable_value(&mut s.tsne.colour, ColourBy::Tracklet, "tracklet");
    });
    if !pretrained_exists {
        ui.label("no descriptors yet: run the pipeline's describe stage (the scene needs footage)");
        return;
    }
    let set = s.tsne.set;
    let (out, ctx) = (s.out.clone(), ui.ctx().clone());
    s.tsne.compute(&out, names, set, &ctx);
    match s.tsne.runs.get(&set) {
        Some(Run::Computing { progress, cancel, .. }) => {
            let (f, m) = progress.lock().expect("progress").clone();
            ui.add(egui::ProgressBar::new(f as f32).show_percentage().text(format!("t-SNE: {m}")));
            if ui.button("Cancel").clicked() {
                cancel.store(true, Ordering::Relaxed);
            }
            return;
        }
        Some(Run::Failed(e)) => {
            ui.colored_label(Color32::LIGHT_RED, format!("t-SNE failed: {e}"));
            if ui.button("Try again").clicked() {
                s.tsne.runs.remove(&set);
            }
            return;
        }
        _ => {}
    }
    selection_bar(ui, s);
    scatter(ui, s);
}

fn selection_bar(ui: &mut egui::Ui, s: &mut Session) {
    let Some(e) = s.tsne.embedding() else { return };
    let tracklets: BTreeSet<usize> = s
        .tsne
        .picked
        .iter()
        .filter_map(|&i| e.index.get(i))
        .filter_map(|&(c, f, d)| s.review.tracklet_of(c, f, d))
        .collect();
    let info = format!(
        "{} points{} · KL {:.3} · selected: {} detections in {} tracklets",
        e.points.len(),
        if e.total > e.points.len() { format!(" (of {})", e.total) } else { String::new() },
        e.kl,
        s.tsne.picked.len(),
        tracklets.len()
    );
    let tracklets: Vec<usize> = tracklets.into_iter().collect();
    ui.horizontal_wrapped(|ui| {
        ui.label(info);
        if tracklets.is_empty() {
            ui.label(egui::RichText::new("drag a lasso (Shift: a box) to select").weak());
            return;
        }
        let people = s.review.people();
        let current = s.tsne.assign_to.and_then(|id| people.iter().find(|p| p.id == id)).map(|p| p.name.clone());
        egui::ComboBox::new("assign-to", "target person")
            .selected_text(current.unwrap_or_else(|| "person…".into()))
            .show_ui(ui, |ui| {
                for p in &people {
                    ui.selectable_value(&mut s.tsne.assign_to, Some(p.id), &p.name);
                }
            });
        if ui.add_enabled(s.tsne.assign_to.is_some(), egui::Button::new("Assign selection")).clicked() {
            let person = s.tsne.assign_to.expect("enabled only with a person");
            let r = s.review.assign_many(&tracklets, person);
            super::edit::report(s, &format!("{} tracklets assigned to person {person}", tracklets.len()), r);
        }
        if ui.button("Split selection into a new person").clicked() {
            let r = s.review.split_off(&tracklets);
            super::edit::report(s, &format!("{} tracklets are a new person", tracklets.len()), r);
        }
        if ui.button("Clear").clicked() {
            s.tsne.picked.clear();
        }
    });
}

fn scatter(ui: &mut egui::Ui, s: &mut Session) {
    let rect = ui.available_rect_before_wrap();
    let response = ui.allocate_rect(rect, Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(16));
    // (a borrow of the runs only, so the lasso and the screen mapping can change alongside)
    let Some(Run::Done(e)) = s.tsne.runs.get(&s.tsne.set) else { return };
    let (mut lo, mut hi) = ([f32::MAX; 2], [f32::MIN; 2]);
    for p in &e.points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let inner = rect.shrink(12.0);
    let scale = (inner.width() / (hi[0] - lo[0]).max(1e-6)).min(inner.height() / (hi[1] - lo[1]).max(1e-6));
    let mid = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    s.tsne.screen = Some((inner.center(), mid, scale));
    let to_screen = |p: [f32; 2]| inner.center() + Vec2::new((p[0] - mid[0]) * scale, (p[1] - mid[1]) * scale);
    let to_embedding = |q: Pos2| [(q.x - inner.center().x) / scale + mid[0], (q.y - inner.center().y) / scale + mid[1]];
    let any_selected = !s.selection.people.is_empty();
    let picked: std::collections::HashSet<usize> = s.tsne.picked.iter().copied().collect();
    for (i, (&p, &(c, f, d))) in e.points.iter().zip(&e.index).enumerate() {
        let person = s.review.person_of(c, f, d);
        let mut colour = match s.tsne.colour {
            ColourBy::Person => person_colour(person),
            ColourBy::Camera => person_colour(c as i64),
            ColourBy::Tracklet => s.review.tracklet_of(c, f, d).map_or(Color32::GRAY, |k| person_colour(k as i64)),
        };
        if any_selected && !s.selection.people.contains(&person) && !picked.contains(&i) {
            colour = colour.gamma_multiply(0.3);
        }
        let at = to_screen(p);
        if picked.contains(&i) {
            painter.circle(at, 3.5, colour, Stroke::new(1.0, Color32::WHITE));
        } else {
            painter.circle_filled(at, 2.0, colour);
        }
    }
    // the lasso or box being drawn
    let boxed = ui.input(|i| i.modifiers.shift);
    if response.drag_started() {
        s.tsne.lasso.clear();
    }
    if response.dragged() {
        if let Some(q) = response.interact_pointer_pos() {
            s.tsne.lasso.push(to_embedding(q));
        }
    }
    if s.tsne.lasso.len() >= 2 {
        let pts: Vec<Pos2> = s.tsne.lasso.iter().map(|&p| to_screen(p)).collect();
        if boxed {
            let r = Rect::from_two_pos(pts[0], *pts.last().expect("two points"));
            painter.rect_stroke(r, 0.0, Stroke::new(1.0, Color32::WHITE), egui::StrokeKind::Middle);
        } else {
            painter.add(egui::Shape::closed_line(pts, Stroke::new(1.0, Color32::WHITE)));
        }
    }
    if response.drag_stopped() && s.tsne.lasso.len() >= 3 {
        let add = ui.input(|i| i.modifiers.command);
        let lasso = std::mem::take(&mut s.tsne.lasso);
        let inside: Vec<usize> = if boxed {
            let (a, b) = (lasso[0], *lasso.last().expect("points"));
            let (x0, x1, y0, y1) = (a[0].min(b[0]), a[0].max(b[0]), a[1].min(b[1]), a[1].max(b[1]));
            (0..e.points.len())
                .filter(|&i| (x0..=x1).contains(&e.points[i][0]) && (y0..=y1).contains(&e.points[i][1]))
                .collect()
        } else {
            (0..e.points.len()).filter(|&i| inside_polygon(e.points[i], &lasso)).collect()
        };
        pick(s, inside, add);
        return;
    }
    // hover: the nearest point within 6 px
    let near = response.hover_pos().and_then(|q| {
        let e = s.tsne.embedding()?;
        e.points
            .iter()
            .enumerate()
            .map(|(i, &p)| (i, (to_screen(p) - q).length()))
            .filter(|(_, d)| *d < 6.0)
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map(|(i, _)| i)
    });
    if let Some(i) = near {
        let e = s.tsne.embedding().expect("an embedding");
        let (c, f, d) = e.index[i];
        let person = s.review.person_of(c, f, d);
        let k = s.review.tracklet_of(c, f, d).unwrap_or(usize::MAX);
        let (scene, out, ctx) = (s.scene.clone(), s.out.clone(), ui.ctx().clone());
        s.tsne.hover.show_person(None, &[(k, c, f, d)], &scene, &out, &ctx);
        s.tsne.hover.poll(&ctx);
        let tex = s.tsne.hover.items.first().and_then(|it| it.texture.clone());
        let text = format!(
            "{}\n{} frame {f} detection {d}",
            if person >= 0 { format!("person {person}") } else { "unassigned".into() },
            s.scene.cameras[c].name
        );
        response.clone().on_hover_ui_at_pointer(|ui| {
            if let Some(t) = &tex {
                ui.add(egui::Image::new(t).max_height(120.0));
            }
            ui.label(text);
        });
        if response.clicked() {
            pick(s, vec![i], ui.input(|m| m.modifiers.command));
            // and show that detection in the views
            if let Some(t) = s.review.timeline.reference_frame(c, f as f64) {
                s.play.t = t.clamp(s.play.first, s.play.last);
                s.play.playing = false;
            }
        }
    } else if response.clicked() && !ui.input(|m| m.modifiers.command) {
        pick(s, Vec::new(), false);
    }
}

/// The picked points become the selection everywhere: their tracklets and people.
pub fn pick(s: &mut Session, points: Vec<usize>, add: bool) {
    if !add {
        s.tsne.picked.clear();
        s.selection = Default::default();
    }
    let Some(e) = s.tsne.embedding() else { return };
    let dets: Vec<(usize, usize, usize)> = points.iter().filter_map(|&i| e.index.get(i).copied()).collect();
    for &i in &points {
        if !s.tsne.picked.contains(&i) {
            s.tsne.picked.push(i);
        }
    }
    for (c, f, d) in dets {
        if let Some(k) = s.review.tracklet_of(c, f, d) {
            if !s.selection.tracklets.contains(&k) {
                s.selection.tracklets.push(k);
            }
        }
        let p = s.review.person_of(c, f, d);
        if p >= 0 && !s.selection.people.contains(&p) {
            s.selection.people.push(p);
        }
        s.selection.detection.get_or_insert((c, f, d));
    }
}

/// Even-odd rule.
pub fn inside_polygon(p: [f32; 2], poly: &[[f32; 2]]) -> bool {
    let mut inside = false;
    let n = poly.len();
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) && p[0] < (b[0] - a[0]) * (p[1] - a[1]) / (b[1] - a[1]) + a[0] {
            inside = !inside;
        }
    }
    inside
}
