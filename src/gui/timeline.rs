//! Transport and the timeline: play/pause, shuttle, step, and a bar to click or drag the playhead
//! over, with where the selected person is seen drawn under it.

use super::palette::person_colour;
use super::session::Session;
use egui::{Color32, Pos2, Rect, Sense, Stroke, Vec2};

pub fn transport(ui: &mut egui::Ui, s: &mut Session) {
    ui.horizontal(|ui| {
        if ui.button("|<<").on_hover_text("first frame (Home)").clicked() {
            go(s, s.play.first);
        }
        if ui.button("<|").on_hover_text("one frame back (←)").clicked() {
            step(s, -1.0);
        }
        let label = if s.play.playing { "Pause" } else { "Play" };
        if ui.button(label).on_hover_text("play / pause (Space)").clicked() {
            play_pause(s);
        }
        if ui.button("|>").on_hover_text("one frame forward (→)").clicked() {
            step(s, 1.0);
        }
        if ui.button(">>|").on_hover_text("last frame (End)").clicked() {
            go(s, s.play.last);
        }
        let fps = s.review.timeline.reference_fps;
        ui.monospace(format!(
            "frame {:>6.0} / {:.0}   {:>8.2} s   {}",
            s.play.t,
            s.play.last,
            s.play.t / fps,
            if s.play.playing { format!("{:+}×", s.play.speed) } else { "paused".into() }
        ));
    });
    timeline_bar(ui, s);
}

fn timeline_bar(ui: &mut egui::Ui, s: &mut Session) {
    let (rect, response) = ui.allocate_exact_size(Vec2::new(ui.available_width(), 26.0), Sense::click_and_drag());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 3.0, Color32::from_gray(40));
    let span = (s.play.last - s.play.first).max(1.0);
    let x_of = |t: f64| rect.min.x + ((t - s.play.first) / span) as f32 * rect.width();
    // where the selected person is seen (per camera, one thin row)
    if let Some(&p) = s.selection.people.first() {
        let n = s.scene.cameras.len().max(1);
        let h = (rect.height() - 6.0) / n as f32;
        for (k, t) in s.review.tracklets.iter().enumerate() {
            if s.review.association().tracklet_person[k] != p {
                continue;
            }
            let (Some(a), Some(b)) = (t.members.first(), t.members.last()) else { continue };
            let at = |f: usize| s.review.timeline.reference_frame(t.camera, f as f64).unwrap_or(f as f64);
            let y = rect.min.y + 3.0 + t.camera as f32 * h;
            let r = Rect::from_min_max(
                Pos2::new(x_of(at(a.0)), y),
                Pos2::new(x_of(at(b.0)).max(x_of(at(a.0)) + 1.0), y + h.max(1.0)),
            );
            painter.rect_filled(r, 0.0, person_colour(p).gamma_multiply(0.8));
        }
    }
    // ticks every second
    let fps = s.review.timeline.reference_fps.max(1.0);
    let every = if span / fps > 120.0 { 10.0 * fps } else { fps };
    let mut t = (s.play.first / every).ceil() * every;
    while t <= s.play.last {
        let x = x_of(t);
        painter
            .line_segment([Pos2::new(x, rect.max.y - 5.0), Pos2::new(x, rect.max.y)], Stroke::new(1.0, Color32::GRAY));
        t += every;
    }
    let x = x_of(s.play.t);
    painter.line_segment([Pos2::new(x, rect.min.y), Pos2::new(x, rect.max.y)], Stroke::new(2.0, Color32::WHITE));
    if let Some(pos) = response.interact_pointer_pos() {
        if response.dragged() || response.clicked() {
            let f = ((pos.x - rect.min.x) / rect.width()).clamp(0.0, 1.0) as f64;
            go(s, (s.play.first + f * span).round());
        }
    }
}

pub fn go(s: &mut Session, t: f64) {
    s.play.t = t.clamp(s.play.first, s.play.last);
}

pub fn step(s: &mut Session, by: f64) {
    s.play.playing = false;
    go(s, s.play.t.round() + by);
}

pub fn play_pause(s: &mut Session) {
    if !s.play.playing && s.play.t >= s.play.last {
        s.play.t = s.play.first;
    }
    s.play.playing = !s.play.playing;
    if s.play.speed < 0.0 && s.play.playing && s.play.t <= s.play.first {
        s.play.speed = 1.0;
    }
}

/// J/L: play in that direction; again: twice as fast (up to 8×); the other way: back to 1×.
pub fn shuttle(s: &mut Session, forward: bool) {
    let dir = if forward { 1.0 } else { -1.0 };
    if s.play.playing && s.play.speed.signum() == dir {
        s.play.speed = (s.play.speed * 2.0).clamp(-8.0, 8.0);
    } else {
        s.play.speed = dir;
        s.play.playing = true;
    }
    if forward && s.play.t >= s.play.last {
        s.play.t = s.play.first;
    }
    if !forward && s.play.t <= s.play.first {
        s.play.t = s.play.last;
    }
}
