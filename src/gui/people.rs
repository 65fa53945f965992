//! The people panel: every person with colour, name, detections, cameras and lock; the selected
//! person's crops from every camera; tracklets dragged from a view are dropped on a row to assign.

use super::crops::MAX_CROPS;
use super::palette::person_colour;
use super::session::Session;
use super::views::DraggedTracklet;
use egui::{Color32, RichText, Sense, Vec2};

pub fn people_panel(ui: &mut egui::Ui, s: &mut Session) {
    let people = s.review.people();
    let unassigned = s.review.association().tracklet_person.iter().filter(|p| **p < 0).count();
    ui.horizontal(|ui| {
        ui.heading(format!("People ({})", people.len()));
        ui.label(RichText::new(format!("{unassigned} unassigned tracklets")).weak());
    });
    ui.horizontal_wrapped(|ui| {
        let sel = s.selection.people.clone();
        if ui.add_enabled(sel.len() >= 2, egui::Button::new("Merge (M)")).clicked() {
            super::edit::merge_selected(s);
        }
        if ui.add_enabled(sel.len() == 1, egui::Button::new("Split (S)")).clicked() {
            super::edit::split_selected(s);
        }
        if ui.add_enabled(sel.len() == 1, egui::Button::new("Lock (Ctrl+L)")).clicked() {
            super::edit::toggle_lock(s);
        }
        if ui.add_enabled(s.review.can_undo(), egui::Button::new("Undo")).clicked() {
            super::edit::undo(s);
        }
        if ui.add_enabled(s.review.can_redo(), egui::Button::new("Redo")).clicked() {
            super::edit::redo(s);
        }
    });
    ui.separator();
    let crops_height = if s.selection.people.len() == 1 { 230.0 } else { 0.0 };
    egui::ScrollArea::vertical()
        .id_salt("people")
        .max_height((ui.available_height() - crops_height).max(80.0))
        .auto_shrink([false, false])
        .show(ui, |ui| {
            for (row, p) in people.iter().enumerate() {
                person_row(ui, s, row + 1, p);
            }
            if people.is_empty() {
                ui.label(RichText::new("nobody yet: run the pipeline (Ctrl+R) to cluster the detections").weak());
            }
        });
    if s.selection.people.len() == 1 {
        ui.separator();
        crops(ui, s);
    }
}

fn person_row(ui: &mut egui::Ui, s: &mut Session, row: usize, p: &crate::review::PersonSummary) {
    let selected = s.selection.people.contains(&p.id);
    let frame = egui::Frame::new().inner_margin(4.0).corner_radius(3.0).fill(if selected {
        ui.visuals().selection.bg_fill.gamma_multiply(0.5)
    } else {
        Color32::TRANSPARENT
    });
    // the row senses clicks underneath its contents (the lock button stays clickable)
    let row_ui = egui::UiBuilder::new().sense(Sense::click());
    let inner = ui.scope_builder(row_ui, |ui| {
        frame.show(ui, |ui| {
            ui.horizontal(|ui| {
                ui.label(RichText::new(if row <= 9 { format!("{row}") } else { " ".into() }).monospace().weak());
                let (r, _) = ui.allocate_exact_size(Vec2::new(14.0, 14.0), Sense::hover());
                ui.painter().rect_filled(r, 3.0, person_colour(p.id));
                let renaming = s.rename.as_ref().is_some_and(|(id, _)| *id == p.id);
                if renaming {
                    let (_, text) = s.rename.as_mut().expect("renaming");
                    let edit = ui.add(egui::TextEdit::singleline(text).desired_width(110.0));
                    edit.request_focus();
                    if edit.lost_focus() {
                        let (id, text) = s.rename.take().expect("renaming");
                        if ui.input(|i| i.key_pressed(egui::Key::Enter)) {
                            super::edit::rename(s, id, &text);
                        }
                    }
                } else {
                    ui.add(egui::Label::new(RichText::new(&p.name).strong()).selectable(false))
                        .on_hover_text("double-click (or F2) to rename");
                }
                ui.label(
                    RichText::new(format!("{} det · {} cam{}", p.detections, p.cameras.len(), plural(p.cameras.len())))
                        .weak(),
                );
                let lock = if p.locked { "locked" } else { "lock" };
                let l = ui.add(egui::Button::new(RichText::new(lock).small()).selected(p.locked)).on_hover_text(
                    if p.locked {
                        "locked: re-clustering keeps exactly these tracklets (click to unlock)"
                    } else {
                        "lock: re-clustering keeps exactly these tracklets"
                    },
                );
                if l.clicked() {
                    s.selection.people = vec![p.id];
                    super::edit::toggle_lock(s);
                }
            });
        })
    });
    let response = inner.response;
    if response.double_clicked() {
        s.rename = Some((p.id, p.name.clone()));
    } else if response.clicked() {
        let add = ui.input(|i| i.modifiers.command);
        if add {
            if let Some(i) = s.selection.people.iter().position(|&x| x == p.id) {
                s.selection.people.remove(i);
            } else {
                s.selection.people.push(p.id);
            }
        } else {
            s.selection.people = vec![p.id];
            s.selection.tracklets.clear();
            s.selection.detection = None;
        }
    }
    if let Some(drop) = response.dnd_hover_payload::<DraggedTracklet>() {
        let _ = drop;
        ui.painter().rect_stroke(response.rect, 3.0, (2.0, Color32::WHITE), egui::StrokeKind::Inside);
    }
    if let Some(dropped) = response.dnd_release_payload::<DraggedTracklet>() {
        super::edit::assign_tracklet(s, dropped.0, p.id);
    }
}

fn plural(n: usize) -> &'static str {
    if n == 1 {
        ""
    } else {
        "s"
    }
}

/// The selected person from every camera, one thumbnail per tracklet.
fn crops(ui: &mut egui::Ui, s: &mut Session) {
    let person = s.selection.people[0];
    let Some(p) = s.review.people().into_iter().find(|q| q.id == person) else { return };
    // spread over cameras: round-robin over each camera's tracklets
    let mut by_camera: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for &k in &p.tracklets {
        by_camera.entry(s.review.tracklets[k].camera).or_default().push(k);
    }
    let mut picked = Vec::new();
    let mut round = 0;
    while picked.len() < MAX_CROPS && by_camera.values().any(|v| v.len() > round) {
        for v in by_camera.values() {
            if let Some(&k) = v.get(round) {
                if picked.len() < MAX_CROPS {
                    picked.push(k);
                }
            }
        }
        round += 1;
    }
    picked.sort_by_key(|&k| (s.review.tracklets[k].camera, s.review.tracklets[k].id));
    let items: Vec<(usize, usize, usize, usize)> = picked
        .iter()
        .map(|&k| {
            let t = &s.review.tracklets[k];
            let (f, d) = t.members[t.members.len() / 2];
            (k, t.camera, f, d)
        })
        .collect();
    let (scene, out, ctx) = (s.scene.clone(), s.out.clone(), ui.ctx().clone());
    s.crops.show_person(Some(person), &items, &scene, &out, &ctx);
    s.crops.poll(&ctx);
    ui.label(RichText::new(format!("{} from every camera (one per tracklet; click to jump there)", p.name)).strong());
    let mut jump = None;
    egui::ScrollArea::vertical().id_salt("crops").auto_shrink([false, false]).show(ui, |ui| {
        let mut start = 0;
        while start < s.crops.items.len() {
            let camera = s.crops.items[start].camera;
            let end = start + s.crops.items[start..].iter().take_while(|it| it.camera == camera).count();
            ui.label(RichText::new(&s.scene.cameras[camera].name).monospace().weak());
            ui.horizontal_wrapped(|ui| {
                for it in &s.crops.items[start..end] {
                    let resp = match &it.texture {
                        Some(t) => ui.add(egui::Image::new(t).max_height(72.0).sense(Sense::click())),
                        None => ui.add(egui::Spinner::new()),
                    };
                    if resp.clicked() {
                        jump = Some((it.camera, it.frame, it.detection, it.tracklet));
                    }
                }
            });
            start = end;
        }
        if s.crops.items.is_empty() {
            ui.label(RichText::new("no footage to cut thumbnails from").weak());
        }
    });
    if let Some((c, f, d, k)) = jump {
        if let Some(t) = s.review.timeline.reference_frame(c, f as f64).or(Some(f as f64)) {
            s.play.t = t.clamp(s.play.first, s.play.last);
            s.play.playing = false;
        }
        s.selection.detection = Some((c, f, d));
        s.selection.tracklets = vec![k];
    }
}
