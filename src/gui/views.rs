//! The grid of synced camera views with every detection drawn over its frame in its person's
//! colour; click selects, double-click maximises, drag assigns (drop on the people panel).

use super::palette::{person_colour, UNASSIGNED};
use super::session::Session;
use egui::{Align2, Color32, FontId, Pos2, Rect, Sense, Stroke, StrokeKind, Vec2};

/// What a drag out of a camera view carries: a tracklet index.
#[derive(Debug, Clone, Copy)]
pub struct DraggedTracklet(pub usize);

/// Trails show this many frames of a tracklet's past.
const TRAIL_FRAMES: usize = 45;

pub fn camera_grid(ui: &mut egui::Ui, s: &mut Session) {
    let n = s.scene.cameras.len();
    let shown: Vec<usize> = match s.view.maximised {
        Some(c) if c < n => vec![c],
        _ => (0..n).filter(|&c| !s.view.hidden[c]).collect(),
    };
    let area = ui.available_rect_before_wrap();
    if shown.is_empty() {
        ui.centered_and_justified(|ui| ui.label("every camera is hidden (View ▸ Cameras)"));
        return;
    }
    let aspect = {
        let c = &s.scene.cameras[shown[0]];
        c.width.max(1) as f32 / c.height.max(1) as f32
    };
    let (cols, rows) = grid_shape(shown.len(), area.size(), aspect);
    let cell = Vec2::new(area.width() / cols as f32, area.height() / rows as f32);
    s.hovered_camera = None;
    for (i, &c) in shown.iter().enumerate() {
        let (col, row) = (i % cols, i / cols);
        let rect =
            Rect::from_min_size(area.min + Vec2::new(col as f32 * cell.x, row as f32 * cell.y), cell).shrink(2.0);
        camera_view(ui, s, c, rect);
    }
    ui.advance_cursor_after_rect(area);
}

/// Columns × rows that make the cells' pictures largest.
pub fn grid_shape(n: usize, area: Vec2, aspect: f32) -> (usize, usize) {
    let mut best = (1, n.max(1), 0.0f32);
    for cols in 1..=n.max(1) {
        let rows = n.div_ceil(cols);
        let (w, h) = (area.x / cols as f32, area.y / rows as f32);
        let pic = if w / h > aspect { h * h * aspect } else { w * w / aspect };
        if pic > best.2 {
            best = (cols, rows, pic);
        }
    }
    (best.0, best.1)
}

fn camera_view(ui: &mut egui::Ui, s: &mut Session, c: usize, cell: Rect) {
    let id = ui.scope_id().with(("camera", c));
    let response = ui.interact(cell, id, Sense::click_and_drag());
    let painter = ui.painter_at(cell);
    painter.rect_filled(cell, 2.0, Color32::from_gray(18));
    if s.view.reprojection && s.view3d.skeletons.is_none() && s.view3d.load_error.is_none() {
        super::viewport3d::load_skeletons(s);
    }
    let cam = &s.scene.cameras[c];
    let (w, h) = s.picture[c];
    let scale = (cell.width() / w).min(cell.height() / h);
    let pic = Rect::from_center_size(cell.center(), Vec2::new(w * scale, h * scale));
    let frame = s.camera_frame(c);
    if frame.is_none() {
        painter.rect_filled(pic, 0.0, Color32::from_gray(24));
        painter.text(
            pic.center(),
            Align2::CENTER_CENTER,
            "no footage at this time",
            FontId::proportional(13.0),
            Color32::GRAY,
        );
    } else if let Some((tex, _)) = &s.textures[c] {
        painter.image(tex.id(), pic, Rect::from_min_max(Pos2::ZERO, Pos2::new(1.0, 1.0)), Color32::WHITE);
    } else {
        painter.rect_filled(pic, 0.0, Color32::from_gray(32));
        if s.scene.media[c].is_none() {
            // in the corner: the skeletons drawn over this cell are the view's content
            let at = pic.left_bottom() + Vec2::new(6.0, -4.0);
            painter.text(
                at,
                Align2::LEFT_BOTTOM,
                "no footage: detections only",
                FontId::proportional(11.0),
                Color32::GRAY,
            );
        } else {
            painter.text(pic.center(), Align2::CENTER_CENTER, "decoding…", FontId::proportional(13.0), Color32::GRAY);
        }
    }
    let to_screen = |x: f32, y: f32| Pos2::new(pic.min.x + x * scale, pic.min.y + y * scale);
    let hover = response.hover_pos();
    if hover.is_some() {
        s.hovered_camera = Some(c);
    }
    let mut hovered: Option<(usize, f32)> = None;
    if let Some(f) = frame {
        let dets = s.scene.poses[c].at(f);
        let any_selected = !s.selection.people.is_empty();
        for (d, det) in dets.iter().enumerate() {
            let person = s.review.person_of(c, f, d);
            let selected = s.selection.people.contains(&person)
                || s.selection.detection == Some((c, f, d))
                || s.review.tracklet_of(c, f, d).is_some_and(|k| s.selection.tracklets.contains(&k));
            let mut colour = if person >= 0 { person_colour(person) } else { UNASSIGNED };
            if any_selected && !selected {
                colour = colour.gamma_multiply(0.35);
            }
            let width = if selected { 3.0 } else { 1.5 };
            let Some(b) = det.bbox() else { continue };
            let r = Rect::from_min_max(to_screen(b.left, b.top), to_screen(b.right, b.bottom));
            if let Some(p) = hover.filter(|p| r.contains(*p)) {
                let area = r.area();
                if hovered.is_none_or(|(_, a)| area < a) {
                    hovered = Some((d, area));
                }
                let _ = p;
            }
            if s.view.boxes {
                painter.rect_stroke(r, 0.0, Stroke::new(width * 0.7, colour), StrokeKind::Middle);
            }
            if s.view.skeletons {
                if let Some(layout) = s.scene.layout {
                    for &(a, b2) in &layout.spec().limbs {
                        let (ka, kb) = (&det.keypoints[a], &det.keypoints[b2]);
                        if ka.visible() && kb.visible() {
                            painter.line_segment(
                                [to_screen(ka.x, ka.y), to_screen(kb.x, kb.y)],
                                Stroke::new(width, colour),
                            );
                        }
                    }
                }
                for k in det.keypoints.iter().filter(|k| k.visible()) {
                    painter.circle_filled(to_screen(k.x, k.y), width, colour);
                }
            }
            if s.view.trails {
                if let Some(k) = s.review.tracklet_of(c, f, d) {
                    let t = &s.review.tracklets[k];
                    let pts: Vec<Pos2> = t
                        .members
                        .iter()
                        .filter(|&&(g, _)| g <= f && g + TRAIL_FRAMES > f)
                        .filter_map(|&(g, e)| s.scene.poses[c].at(g).get(e).and_then(|x| x.bbox()))
                        .map(|b| to_screen((b.left + b.right) / 2.0, b.bottom))
                        .collect();
                    if pts.len() >= 2 {
                        painter.line(pts, Stroke::new(width, colour));
                    }
                }
            }
            if s.view.labels {
                let name = if person >= 0 {
                    s.review.association().names.get(&person).cloned().unwrap_or_else(|| format!("{person}"))
                } else {
                    "?".into()
                };
                let at = r.left_top() + Vec2::new(1.0, -1.0);
                let galley = painter.layout_no_wrap(name, FontId::proportional(12.0), Color32::BLACK);
                let bg = Rect::from_min_size(at - Vec2::new(0.0, galley.size().y), galley.size() + Vec2::new(4.0, 0.0));
                painter.rect_filled(bg, 2.0, colour);
                painter.galley(bg.min + Vec2::new(2.0, 0.0), galley, Color32::BLACK);
            }
        }
    }
    if s.view.reprojection {
        if let Some(f) = frame {
            reprojection(&painter, s, c, f, &to_screen);
        }
    }
    // the camera's caption
    let full_res = s.feeds[c].as_ref().is_some_and(|f| !f.reads_proxy());
    let sync = sync_caption(s, c);
    let caption = format!(
        "{}  {}{}{}",
        cam.name,
        frame.map_or("—".to_string(), |f| format!("frame {f}")),
        if sync.is_empty() { String::new() } else { format!("  {sync}") },
        if full_res { "  (full-res decode)" } else { "" }
    );
    let galley = painter.layout_no_wrap(caption, FontId::monospace(12.0), Color32::WHITE);
    painter.rect_filled(
        Rect::from_min_size(cell.min, galley.size() + Vec2::new(8.0, 4.0)),
        2.0,
        Color32::from_black_alpha(170),
    );
    painter.galley(cell.min + Vec2::new(4.0, 2.0), galley, Color32::WHITE);
    if let Some(e) = &s.feed_errors[c] {
        painter.text(
            cell.left_bottom() + Vec2::new(4.0, -4.0),
            Align2::LEFT_BOTTOM,
            e,
            FontId::proportional(12.0),
            Color32::LIGHT_RED,
        );
    }

    let hit = frame.and_then(|f| hovered.map(|(d, _)| (f, d)));
    if let Some((f, d)) = hit {
        let det = &s.scene.poses[c].at(f)[d];
        let person = s.review.person_of(c, f, d);
        let tracklet = s.review.tracklet_of(c, f, d);
        let conf =
            det.keypoints.iter().filter(|k| k.visible()).map(|k| k.c).sum::<f32>() / det.visible_count().max(1) as f32;
        let who = if person >= 0 {
            s.review.association().names.get(&person).cloned().unwrap_or_else(|| format!("person {person}"))
        } else {
            "unassigned".into()
        };
        let text = format!(
            "{who}\n{} frame {f} detection {d}\ntracklet {}\n{} keypoints, mean confidence {conf:.2}",
            cam.name,
            tracklet.map_or("—".into(), |k| s.review.tracklets[k].id.to_string()),
            det.visible_count()
        );
        let r = response.clone().on_hover_ui_at_pointer(|ui| {
            ui.label(text);
        });
        let _ = r;
    }
    if response.double_clicked() {
        s.view.maximised = if s.view.maximised == Some(c) { None } else { Some(c) };
    } else if response.clicked() {
        let add = ui.input(|i| i.modifiers.command);
        select(s, c, hit, add);
    }
    if response.drag_started() {
        if let Some(k) = hit.and_then(|(f, d)| s.review.tracklet_of(c, f, d)) {
            egui::DragAndDrop::set_payload(ui.ctx(), DraggedTracklet(k));
            select(s, c, hit, false);
        }
    }
    response.context_menu(|ui| {
        if ui.button(if s.view.maximised == Some(c) { "Back to the grid" } else { "Maximise" }).clicked() {
            s.view.maximised = if s.view.maximised == Some(c) { None } else { Some(c) };
            ui.close();
        }
        ui.separator();
        ui.label(sync_details(s, c));
        if let Some(why) = &s.review.sync_status[c].1 {
            ui.label(format!("sync: {why}"));
        }
        ui.horizontal(|ui| {
            ui.label("offset:");
            for (label, d) in [("−10", -10.0), ("−1", -1.0), ("+1", 1.0), ("+10", 10.0)] {
                if ui.button(label).on_hover_text(format!("move this camera {d:+} frames on the timeline")).clicked() {
                    super::edit::nudge_offset(s, c, Some(d));
                }
            }
        });
        if s.review.timeline.offsets[c].is_some() && ui.button("Mark as not synchronised").clicked() {
            super::edit::nudge_offset(s, c, None);
            ui.close();
        }
        ui.separator();
        if ui.button("Hide this camera").clicked() {
            s.view.hidden[c] = true;
            if s.view.maximised == Some(c) {
                s.view.maximised = None;
            }
            ui.close();
        }
    });
}

/// How the camera sits on the timeline, in a few words for its caption: sync's confidence, set by
/// hand, or not synchronised (the offset itself is in the camera's menu).
fn sync_caption(s: &Session, c: usize) -> String {
    match (s.review.timeline.offsets[c], s.review.offset_set_by_hand(c), s.review.sync_status[c].0) {
        (None, true, _) => "not synchronised (by hand)".into(),
        (None, false, _) => "not synchronised".into(),
        (Some(_), true, _) => "offset by hand".into(),
        (Some(_), false, Some(conf)) if conf < 0.9 => format!("sync {conf:.2}, unsure"),
        (Some(_), false, Some(conf)) => format!("sync {conf:.2}"),
        (Some(_), false, None) => String::new(),
    }
}

/// The camera's offset and how it was found, for its menu.
fn sync_details(s: &Session, c: usize) -> String {
    match s.review.timeline.offsets[c] {
        Some(o) => format!("offset {o:+.2} frames · {}", sync_caption(s, c)),
        None => sync_caption(s, c),
    }
}

/// Click on a detection: it, its tracklet and its person become the selection (Ctrl adds).
pub fn select(s: &mut Session, c: usize, hit: Option<(usize, usize)>, add: bool) {
    let Some((f, d)) = hit else {
        if !add {
            s.selection = Default::default();
        }
        return;
    };
    let person = s.review.person_of(c, f, d);
    let tracklet = s.review.tracklet_of(c, f, d);
    if !add {
        s.selection = Default::default();
    }
    s.selection.detection = Some((c, f, d));
    if let Some(k) = tracklet {
        if let Some(i) = s.selection.tracklets.iter().position(|&x| x == k) {
            s.selection.tracklets.remove(i);
        } else {
            s.selection.tracklets.push(k);
        }
    }
    if person >= 0 && !s.selection.people.contains(&person) {
        s.selection.people.push(person);
    }
}

/// The 3D skeletons at this camera frame's reference time, projected into the camera: thin white
/// bones over the person's colour, where they disagree with the 2D detections a frame is bad.
fn reprojection(painter: &egui::Painter, s: &Session, c: usize, f: usize, to_screen: &dyn Fn(f32, f32) -> Pos2) {
    let (Some(sk), Some(layout)) = (&s.view3d.skeletons, s.scene.layout) else { return };
    let Some(t) = s.review.timeline.reference_frame(c, f as f64) else { return };
    let cam = &s.scene.cameras[c];
    for (person, joints) in sk.at(t) {
        let px: Vec<Option<Pos2>> = joints
            .iter()
            .map(|j| {
                let j = (*j)?;
                let p = crate::geometry::project(cam, f, nalgebra::Vector3::new(j.x as f64, j.y as f64, j.z as f64))?;
                Some(to_screen(p.x as f32, p.y as f32))
            })
            .collect();
        let colour = person_colour(*person);
        for &(a, b) in &layout.spec().limbs {
            if let (Some(Some(pa)), Some(Some(pb))) = (px.get(a), px.get(b)) {
                painter.line_segment([*pa, *pb], Stroke::new(3.0, Color32::from_black_alpha(160)));
                painter.line_segment([*pa, *pb], Stroke::new(1.2, colour.lerp_to_gamma(Color32::WHITE, 0.6)));
            }
        }
    }
}
