//! The review queue tab: the pipeline's decisions, most doubtful × largest first; the current one
//! as its two sides side by side (thumbnails from every camera, when each is present), the views
//! jumped to the moment in question, and one-key answers — Enter accepts, X rejects (splits),
//! Space skips. Each answer is an edit in the log (replayed at once); the queue is rebuilt in the
//! background, and the cluster stage re-runs in the background with the answers as constraints.
//! The queue itself is `crate::queue` (no algorithm here).

use super::crops::Crops;
use super::session::Session;
use crate::queue::{self, Answer, Decision};
use egui::{Color32, RichText, Sense};
use std::collections::HashSet;
use std::sync::mpsc::{channel, Receiver};
use std::sync::Arc;

/// Thumbnails per side.
const SIDE_CROPS: usize = 8;

#[derive(Default)]
pub struct QueueView {
    pub decisions: Vec<Decision>,
    /// The id of the decision shown.
    pub current: Option<String>,
    pub skipped: HashSet<String>,
    /// Answers given in this window (the counter).
    pub answered: usize,
    /// The edit-log length the queue was built for (a new edit makes it stale).
    built_for: Option<usize>,
    building: Option<Receiver<(Vec<Decision>, Arc<crate::cluster::SignedEdges>)>>,
    /// Clustering's multi-view evidence (computed once, in the background).
    edges: Option<Arc<crate::cluster::SignedEdges>>,
    /// The cluster stage should re-run with the answers (once the pipeline is idle).
    pub recluster_due: bool,
    subject_crops: Crops,
    candidate_crops: Crops,
    pub error: Option<String>,
}

impl QueueView {
    /// The queue is about another association now (new clustering or a new edit).
    pub fn invalidate(&mut self) {
        self.built_for = None;
    }

    pub fn current(&self) -> Option<&Decision> {
        let id = self.current.as_ref()?;
        self.decisions.iter().find(|d| &d.id == id)
    }

    /// The first decision not skipped.
    fn next_open(&self) -> Option<String> {
        self.decisions.iter().find(|d| !self.skipped.contains(&d.id)).map(|d| d.id.clone())
    }
}

/// Starts a rebuild when the queue is stale; takes a finished one.
pub fn poll(s: &mut Session, ctx: &egui::Context) {
    let log_len = s.review.edit_log().len();
    if let Some(rx) = &s.queue.building {
        if let Ok((decisions, edges)) = rx.try_recv() {
            s.queue.building = None;
            s.queue.edges = Some(edges);
            s.queue.decisions = decisions;
            if s.queue.current().is_none() {
                s.queue.current = s.queue.next_open();
                // a new decision shown: the views go to it
                jump_to_current(s);
            }
        }
    }
    if s.queue.building.is_none() && s.queue.built_for != Some(log_len) && !s.review.tracklets.is_empty() {
        s.queue.built_for = Some(log_len);
        let (tx, rx) = channel();
        let (scene, review, edges, out, repaint) =
            (s.scene.clone(), s.review.clone(), s.queue.edges.clone(), s.out.clone(), ctx.clone());
        std::thread::Builder::new()
            .name("troupe-queue".into())
            .spawn(move || {
                let edges = edges.unwrap_or_else(|| {
                    let mut on = (*scene).clone();
                    on.timeline = review.timeline.clone();
                    Arc::new(crate::cluster::multiview_edges(&on, &review.tracklets, &Default::default()))
                });
                let reentries = queue::read_reentries(&out).ok().flatten();
                let decisions = queue::build(&scene, &review, Some(&edges), reentries.as_ref());
                let _ = tx.send((decisions, edges));
                repaint.request_repaint();
            })
            .expect("a queue thread");
        s.queue.building = Some(rx);
    }
    // the answers as constraints: the cluster stage again, in the background, when idle
    if s.queue.recluster_due && s.pipeline.is_none() && s.queue.building.is_none() {
        s.queue.recluster_due = false;
        s.run_stages(vec![crate::pipeline::Stage::Cluster]);
    }
}

/// Answers the current decision (Enter / X); Space skips it.
pub fn answer(s: &mut Session, answer: Option<Answer>) {
    let Some(d) = s.queue.current().cloned() else {
        s.say("the review queue is empty (or still being built)", false);
        return;
    };
    let Some(answer) = answer else {
        s.queue.skipped.insert(d.id.clone());
        s.queue.current = s.queue.next_open();
        jump_to_current(s);
        return;
    };
    match queue::edit_for(&s.review, &d, answer).and_then(|e| s.review.apply(e)) {
        Ok(()) => {
            s.queue.answered += 1;
            s.queue.error = None;
            // the next one, while the queue rebuilds
            s.queue.decisions.retain(|x| x.id != d.id);
            s.queue.current = s.queue.next_open();
            s.queue.recluster_due = true;
            jump_to_current(s);
        }
        Err(e) => s.queue.error = Some(e.to_string()),
    }
}

/// Puts the playhead at the decision's moment and selects the people it is about.
fn jump_to_current(s: &mut Session) {
    let Some(d) = s.queue.current().cloned() else { return };
    if let Some(f) = d.frame {
        s.play.t = (f as f64).clamp(s.play.first, s.play.last);
        s.play.playing = false;
    }
    let person_of = |r: &crate::cluster::edits::TrackletRef| {
        let k = s.review.tracklet_index(r)?;
        Some((k, s.review.association().tracklet_person[k]))
    };
    let mut people = Vec::new();
    let mut tracklets = Vec::new();
    for r in d.candidate.iter().chain(d.subject.first()) {
        if let Some((k, p)) = person_of(r) {
            tracklets.push(k);
            if p >= 0 && !people.contains(&p) {
                people.push(p);
            }
        }
    }
    s.selection.people = people;
    s.selection.tracklets = tracklets;
}

pub fn queue_panel(ui: &mut egui::Ui, s: &mut Session) {
    let ctx = ui.ctx().clone();
    poll(s, &ctx);
    let expected: f64 = s.queue.decisions.iter().map(|d| d.urgency()).sum();
    ui.horizontal(|ui| {
        ui.heading("Review queue");
        ui.label(format!(
            "{} decisions left · ≈{expected:.0} detections estimated wrong · {} answered",
            s.queue.decisions.len(),
            s.queue.answered
        ));
        if s.queue.building.is_some() {
            ui.add(egui::Spinner::new());
        }
    });
    ui.label(
        RichText::new("Enter: accept (yes, they are one) · X: reject (no: split / keep apart) · Space: skip").weak(),
    );
    if let Some(e) = &s.queue.error {
        ui.label(RichText::new(e).color(Color32::LIGHT_RED));
    }
    if s.queue.current.is_none() {
        s.queue.current = s.queue.next_open();
        // the first decision shown: the views go to it too
        jump_to_current(s);
    }
    let mut pick: Option<String> = None;
    egui::Panel::left("queue list").resizable(true).default_size(380.0).show(ui, |ui| {
        egui::ScrollArea::vertical().id_salt("queue rows").auto_shrink([false, false]).show(ui, |ui| {
            for d in s.queue.decisions.iter().take(300) {
                let current = s.queue.current.as_ref() == Some(&d.id);
                let skipped = s.queue.skipped.contains(&d.id);
                let text = format!("{:>5.2}  {:>6}  {}", d.p_wrong, d.impact, d.question);
                let mut t = RichText::new(text).monospace();
                if skipped {
                    t = t.weak();
                }
                if ui.selectable_label(current, t).clicked() {
                    pick = Some(d.id.clone());
                }
            }
            if s.queue.decisions.is_empty() && s.queue.building.is_none() {
                ui.label(RichText::new("nothing to ask: run the pipeline first, or every decision is answered").weak());
            }
        });
    });
    if let Some(id) = pick {
        s.queue.current = Some(id);
        jump_to_current(s);
    }
    let Some(d) = s.queue.current().cloned() else { return };
    ui.label(RichText::new(&d.question).strong());
    ui.label(format!(
        "the pipeline says {} · estimated chance that is wrong {:.0} % · {} detections{}",
        if d.joined { "yes" } else { "no" },
        100.0 * d.p_wrong,
        d.impact,
        if d.raised_by_edit { " · raised by your edit" } else { "" }
    ));
    ui.horizontal(|ui| {
        if ui.button("Accept (Enter)").clicked() {
            answer(s, Some(Answer::Accept));
        }
        if ui.button("Reject / split (X)").clicked() {
            answer(s, Some(Answer::Reject));
        }
        if ui.button("Skip (Space)").clicked() {
            answer(s, None);
        }
    });
    ui.separator();
    ui.columns(2, |cols| {
        side(&mut cols[0], s, &d, true);
        side(&mut cols[1], s, &d, false);
    });
}

/// One side of the decision: the subject's tracklets, or the candidate person's.
fn side(ui: &mut egui::Ui, s: &mut Session, d: &Decision, subject: bool) {
    let refs: Vec<crate::cluster::edits::TrackletRef> = if subject {
        d.subject.clone()
    } else {
        // the candidate person's tracklets, as the association has them now
        let anchor = d.candidate.clone();
        let k = anchor.and_then(|r| s.review.tracklet_index(&r));
        let p = k.map(|k| s.review.association().tracklet_person[k]);
        match (k, p) {
            (Some(_), Some(p)) if p >= 0 => (0..s.review.tracklets.len())
                .filter(|&j| {
                    s.review.association().tracklet_person[j] == p && !d.subject.contains(&s.review.tracklet_ref(j))
                })
                .map(|j| s.review.tracklet_ref(j))
                .collect(),
            (Some(k), _) => vec![s.review.tracklet_ref(k)],
            _ => Vec::new(),
        }
    };
    let index: Vec<usize> = refs.iter().filter_map(|r| s.review.tracklet_index(r)).collect();
    let title = match (subject, d.kind) {
        (_, queue::Kind::Sync) => "".to_string(),
        (true, _) => format!("this ({} tracklets)", index.len()),
        (false, _) => match d.person {
            Some(p) => format!("person {p} ({} tracklets)", index.len()),
            None => "the other".into(),
        },
    };
    ui.label(RichText::new(title).strong());
    // when each side is present, on the reference timeline
    let (first, last) = (s.play.first, s.play.last.max(s.play.first + 1.0));
    let (rect, _) = ui.allocate_exact_size(egui::vec2(ui.available_width(), 10.0), Sense::hover());
    let painter = ui.painter_at(rect);
    painter.rect_filled(rect, 2.0, Color32::from_gray(40));
    let x = |t: f64| rect.left() + rect.width() * ((t - first) / (last - first)).clamp(0.0, 1.0) as f32;
    for &k in &index {
        let t = &s.review.tracklets[k];
        let (Some(a), Some(b)) = (
            t.members.first().and_then(|m| s.review.timeline.reference_frame(t.camera, m.0 as f64)),
            t.members.last().and_then(|m| s.review.timeline.reference_frame(t.camera, m.0 as f64)),
        ) else {
            continue;
        };
        let colour = if subject { Color32::LIGHT_BLUE } else { Color32::LIGHT_GREEN };
        painter.rect_filled(
            egui::Rect::from_min_max(egui::pos2(x(a), rect.top()), egui::pos2(x(b).max(x(a) + 1.0), rect.bottom())),
            0.0,
            colour,
        );
    }
    painter.line_segment(
        [egui::pos2(x(s.play.t), rect.top()), egui::pos2(x(s.play.t), rect.bottom())],
        egui::Stroke::new(1.0, Color32::WHITE),
    );
    // thumbnails spread over the cameras
    let mut picked: Vec<usize> = Vec::new();
    let mut cameras: Vec<usize> = index.iter().map(|&k| s.review.tracklets[k].camera).collect();
    cameras.sort_unstable();
    cameras.dedup();
    let mut round = 0;
    while picked.len() < SIDE_CROPS && round < index.len() {
        for &c in &cameras {
            if let Some(&k) = index.iter().filter(|&&k| s.review.tracklets[k].camera == c).nth(round) {
                if picked.len() < SIDE_CROPS {
                    picked.push(k);
                }
            }
        }
        round += 1;
    }
    let items: Vec<(usize, usize, usize, usize)> = picked
        .iter()
        .map(|&k| {
            let t = &s.review.tracklets[k];
            let (f, det) = t.members[t.members.len() / 2];
            (k, t.camera, f, det)
        })
        .collect();
    let (scene, out, ctx) = (s.scene.clone(), s.out.clone(), ui.ctx().clone());
    let crops = if subject { &mut s.queue.subject_crops } else { &mut s.queue.candidate_crops };
    crops.show_person(d.person.map(|p| p * 2 + subject as i64), &items, &scene, &out, &ctx);
    crops.poll(&ctx);
    ui.horizontal_wrapped(|ui| {
        for it in &crops.items {
            match &it.texture {
                Some(t) => {
                    ui.add(egui::Image::new(t).max_height(96.0))
                        .on_hover_text(format!("{} frame {}", scene.cameras[it.camera].name, it.frame));
                }
                None if scene.media[it.camera].is_some() => {
                    ui.add(egui::Spinner::new());
                }
                None => {
                    ui.label(RichText::new(format!("{} (no footage)", scene.cameras[it.camera].name)).weak());
                }
            }
        }
    });
}
