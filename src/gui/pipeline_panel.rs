//! The pipeline panel: every stage with its state, the running stage's progress, Run and Cancel.

use super::session::Session;
use crate::pipeline::{Stage, StageState};
use egui::{Color32, RichText};

pub fn pipeline_panel(ui: &mut egui::Ui, s: &mut Session) {
    ui.heading("Pipeline");
    let running = s.pipeline.as_ref().map(|r| (r.stage, r.fraction, r.message.clone(), r.is_cancelling()));
    let mut run: Option<Vec<Stage>> = None;
    egui::Grid::new("stages").num_columns(3).spacing([8.0, 4.0]).show(ui, |ui| {
        for (stage, state) in s.stage_status.clone() {
            ui.label(stage.name());
            let (text, colour) = if running.as_ref().is_some_and(|r| r.0 == Some(stage)) {
                ("running".to_string(), Color32::LIGHT_BLUE)
            } else if s.stage_errors.contains_key(&stage) {
                ("failed".to_string(), Color32::LIGHT_RED)
            } else {
                match state {
                    StageState::Done => ("done".into(), Color32::LIGHT_GREEN),
                    StageState::Stale => ("stale".into(), Color32::YELLOW),
                    StageState::Missing => ("missing".into(), Color32::GRAY),
                    StageState::NotApplicable => ("n/a".into(), Color32::DARK_GRAY),
                }
            };
            let l = ui.label(RichText::new(text).color(colour));
            if let Some(e) = s.stage_errors.get(&stage) {
                l.on_hover_text(e);
            }
            if ui
                .add_enabled(running.is_none() && state != StageState::NotApplicable, egui::Button::new("Run").small())
                .clicked()
            {
                run = Some(vec![stage]);
            }
            ui.end_row();
        }
    });
    options(ui, s, running.is_none());
    if s.needs_detection() {
        // what Run does first on footage without poses, said before it happens
        ui.label(
            RichText::new(format!(
                "footage without pose files: running detects them first with {}",
                crate::detect::bundled::MOVENET_NAME
            ))
            .weak(),
        );
    }
    if let Some((stage, fraction, message, cancelling)) = &running {
        let name = stage.map_or("starting", |s| s.name());
        ui.add(egui::ProgressBar::new(*fraction as f32).show_percentage().text(format!("{name}: {message}")));
        if ui
            .add_enabled(!cancelling, egui::Button::new(if *cancelling { "Cancelling…" } else { "Cancel (Ctrl+.)" }))
            .clicked()
        {
            s.cancel_work();
        }
    } else {
        ui.horizontal(|ui| {
            if ui.button("Run all (Ctrl+R)").clicked() {
                run = Some(Stage::ALL.to_vec());
            }
            if ui
                .button("Re-cluster with my edits")
                .on_hover_text("Ctrl+Shift+R: the edits are hard constraints")
                .clicked()
            {
                run = Some(vec![Stage::Cluster]);
            }
        });
    }
    for (stage, e) in &s.stage_errors {
        ui.label(RichText::new(format!("{}: {e}", stage.name())).color(Color32::LIGHT_RED));
    }
    if let Some(p) = &s.proxies {
        ui.separator();
        ui.label(format!("Proxies: {}/{} cameras", p.finished, p.cameras));
        ui.add(egui::ProgressBar::new(p.fraction() as f32).show_percentage());
        if ui.button("Cancel proxies").clicked() {
            p.cancel();
        }
    }
    if let Some(stages) = run {
        s.run_stages(stages);
    }
    if !s.notes.is_empty() {
        ui.separator();
        for n in &s.notes {
            ui.label(RichText::new(n).weak());
        }
    }
}

/// The run's options (those the scene was last run with, `run_options.json`): shown, and changed
/// here for the next run — a change makes the stages it touches stale.
fn options(ui: &mut egui::Ui, s: &mut Session, idle: bool) {
    use crate::cluster::Method;
    let before = crate::pipeline::RunOptions::of(&s.params);
    egui::CollapsingHeader::new(format!("Options: {}", before.describe())).id_salt("run options").show(ui, |ui| {
        ui.add_enabled_ui(idle, |ui| {
            ui.horizontal(|ui| {
                ui.label("Cluster");
                for (m, name) in [(Method::Auto, "auto"), (Method::Geometry, "geometry"), (Method::Rcc, "rcc")] {
                    ui.radio_value(&mut s.params.cluster.method, m, name);
                }
            });
            ui.horizontal(|ui| {
                let mut known = s.params.people.is_some();
                ui.checkbox(&mut known, "People known (k-means)");
                if known {
                    let mut n = s.params.people.unwrap_or(2);
                    ui.add(egui::DragValue::new(&mut n).range(1..=200));
                    s.params.people = Some(n);
                } else {
                    s.params.people = None;
                }
            });
            ui.checkbox(&mut s.params.reconstruct.baseline_only, "3D: the paper's per-frame baseline");
            ui.horizontal(|ui| match &s.params.reid {
                Some(r) => {
                    ui.label(format!("ReID model {}", r.model.display()));
                    if ui.small_button("Use the built-in descriptor").clicked() {
                        s.params.reid = None;
                    }
                }
                None => {
                    ui.label("Descriptor: built-in");
                }
            });
        });
    });
    if crate::pipeline::RunOptions::of(&s.params) != before {
        s.refresh_status();
    }
}
