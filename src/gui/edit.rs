//! Edits from the GUI: each is one call into the review model (one undo step, appended to the log
//! before it takes effect); a refusal or a failed write becomes a message, never a panic.

use super::session::Session;
use crate::review::EditError;

/// Says how an edit went: `what` when it took effect, the refusal or the log error when not.
pub(super) fn report(s: &mut Session, what: &str, r: Result<(), EditError>) {
    match r {
        Ok(()) => s.say(what.to_string(), false),
        Err(e) => s.say(e.to_string(), true),
    }
}

pub fn merge_selected(s: &mut Session) {
    let sel = s.selection.people.clone();
    if sel.len() < 2 {
        return s.say("select two or more people (Ctrl+click) to merge them", true);
    }
    for &other in &sel[1..] {
        let r = s.review.merge(sel[0], other);
        if r.is_err() {
            return report(s, "", r);
        }
    }
    s.selection.people.truncate(1);
    s.say(format!("merged {} people into person {}", sel.len(), sel[0]), false);
}

/// Splits off the selected tracklets of the selected person, or else splits at the playhead.
pub fn split_selected(s: &mut Session) {
    let Some(&person) = s.selection.people.first() else {
        return s.say("select a person to split", true);
    };
    let mine: Vec<usize> = s
        .selection
        .tracklets
        .iter()
        .copied()
        .filter(|&k| s.review.association().tracklet_person[k] == person)
        .collect();
    let r = if mine.is_empty() { s.review.split_at(person, s.play.t) } else { s.review.split_tracklets(person, &mine) };
    let what = if mine.is_empty() {
        format!("split person {person} at frame {:.0}", s.play.t)
    } else {
        format!("split {} tracklets off person {person}", mine.len())
    };
    report(s, &what, r);
}

pub fn assign_tracklet(s: &mut Session, tracklet: usize, person: i64) {
    let r = s.review.assign(tracklet, person);
    report(s, &format!("tracklet assigned to person {person}"), r);
    if s.message.as_ref().is_some_and(|m| !m.error) {
        s.selection.people = vec![person];
    }
}

/// Number keys: the selected tracklet goes to the person on that row of the people panel.
pub fn assign_to_row(s: &mut Session, row: usize) {
    let Some(&k) = s.selection.tracklets.first() else {
        return s.say("select a detection first (click it in a view)", true);
    };
    let people = s.review.people();
    let Some(p) = people.get(row - 1) else {
        return s.say(format!("there is no row {row} in the people panel"), true);
    };
    assign_tracklet(s, k, p.id);
}

pub fn new_person(s: &mut Session) {
    let Some(&k) = s.selection.tracklets.first() else {
        return s.say("select a detection first (click it in a view)", true);
    };
    let r = s.review.assign_new(k);
    report(s, "the tracklet is a new person", r);
}

pub fn spurious(s: &mut Session) {
    let Some(&k) = s.selection.tracklets.first() else {
        return s.say("select a detection first (click it in a view)", true);
    };
    let r = s.review.mark_spurious(k);
    report(s, "tracklet marked spurious", r);
}

pub fn spurious_detection(s: &mut Session) {
    let Some((c, f, d)) = s.selection.detection else {
        return s.say("select a detection first (click it in a view)", true);
    };
    let r = s.review.mark_detection_spurious(c, f, d);
    report(s, "detection marked spurious", r);
}

pub fn rename(s: &mut Session, person: i64, name: &str) {
    let r = s.review.rename(person, name);
    report(s, &format!("person {person} is now {}", name.trim()), r);
}

pub fn start_rename(s: &mut Session) {
    let Some(&p) = s.selection.people.first() else {
        return s.say("select a person to rename", true);
    };
    let name = s.review.people().into_iter().find(|q| q.id == p).map(|q| q.name).unwrap_or_default();
    s.rename = Some((p, name));
}

pub fn toggle_lock(s: &mut Session) {
    let Some(&p) = s.selection.people.first() else {
        return s.say("select a person to lock", true);
    };
    let locked = s.review.association().locked.contains(&p);
    let r = s.review.set_locked(p, !locked);
    report(s, if locked { "unlocked" } else { "locked: re-clustering keeps them as they are" }, r);
}

pub fn undo(s: &mut Session) {
    let r = s.review.undo();
    report(s, "undone", r);
}

pub fn redo(s: &mut Session) {
    let r = s.review.redo();
    report(s, "redone", r);
}

/// Moves a camera on the timeline by hand (`frames`), or marks it not synchronised (`None`): an
/// `offset` edit in the log, which sync honours on every re-run.
pub fn nudge_offset(s: &mut Session, camera: usize, frames: Option<f64>) {
    let name = s.scene.cameras[camera].name.clone();
    let (r, what) = match frames {
        Some(d) => (s.review.nudge_offset(camera, d), format!("{name} moved {d:+} frame(s) by hand")),
        None => (s.review.set_offset(camera, None), format!("{name} set as not synchronised by hand")),
    };
    report(s, &what, r);
}
