//! Human edits as constraints. The GUI appends one JSON object per line to `edits.jsonl` (append-only,
//! fsynced: closing or crashing loses nothing); clustering replays the log as hard constraints, so a
//! re-run never undoes a human decision: cannot-links hold throughout, and the links (merge,
//! assign, a split's tracklets together) are made over whatever the automatic stages decided —
//! a merge of two people one camera sees at once stands, and the review queue asks which
//! detections are someone else. People are named by *anchor* tracklets (camera + tracklet
//! id), which survive re-runs, rather than by person ids, which a re-run may renumber.
//!
//! ```text
//! {"op":"merge","a":{"camera":"cam01","tracklet":4},"b":{"camera":"cam03","tracklet":17}}
//! {"op":"split","person":{"camera":"cam01","tracklet":4},"tracklets":[{"camera":"cam02","tracklet":9}]}
//! {"op":"assign","tracklet":{"camera":"cam02","tracklet":9},"person":{"camera":"cam01","tracklet":4}}
//! {"op":"apart","a":{"camera":"cam01","tracklet":4},"b":{"camera":"cam03","tracklet":17}}   (not one person; b leaves a's person)
//! {"op":"spurious","tracklet":{"camera":"cam05","tracklet":31}}
//! {"op":"spurious_detection","camera":"cam05","frame":120,"detection":3}
//! {"op":"lock","person":{"camera":"cam01","tracklet":4},"id":7,"tracklets":[…every tracklet of the person…]}
//! {"op":"unlock","person":{"camera":"cam01","tracklet":4}}
//! {"op":"rename","person":{"camera":"cam01","tracklet":4},"name":"Alice"}
//! {"op":"pin","person":{"camera":"cam01","tracklet":4},"from":120,"to":240,"camera":"cam03"}
//! {"op":"offset","camera":"cam04","reference":"cam01","offset":-73.0}   (o_cam04 − o_cam01 in reference frames; null: not synchronised)
//! {"op":"batch","edits":[{"op":"assign",…},{"op":"assign",…}]}   (several edits, one undo step)
//! {"op":"answer","decision":"member:cam02/17","kind":"member","p_wrong":0.31,"wrong":false,"edit":{"op":"assign",…}}
//!     (an answer to the review queue: the edit it made, and what the queue learns from it)
//! {"op":"undo"}   {"op":"redo"}
//! ```

use crate::io::error::{read_text, FormatError, Result};
use serde::{Deserialize, Serialize};
use std::path::Path;

pub const EDIT_LOG: &str = "edits.jsonl";

/// A tracklet by camera name and tracklet id (as in `tracklets.csv`).
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct TrackletRef {
    pub camera: String,
    pub tracklet: usize,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "op", rename_all = "snake_case")]
pub enum Edit {
    /// The people anchored at `a` and `b` are one.
    Merge {
        a: TrackletRef,
        b: TrackletRef,
    },
    /// These tracklets leave `person` and form a new person together.
    Split {
        person: TrackletRef,
        tracklets: Vec<TrackletRef>,
    },
    /// This tracklet belongs to `person` (and to nobody else).
    Assign {
        tracklet: TrackletRef,
        person: TrackletRef,
    },
    /// The tracklets `a` and `b` are not one person (a review-queue "reject"): a cannot-link
    /// only — unlike a split, `b` becomes nobody's until clustering places it elsewhere.
    Apart {
        a: TrackletRef,
        b: TrackletRef,
    },
    /// Not a person.
    Spurious {
        tracklet: TrackletRef,
    },
    SpuriousDetection {
        camera: String,
        frame: usize,
        detection: usize,
    },
    /// Freeze a person: exactly these tracklets, under this id.
    Lock {
        person: TrackletRef,
        id: i64,
        tracklets: Vec<TrackletRef>,
    },
    /// Lifts the lock of the person anchored at `person`.
    Unlock {
        person: TrackletRef,
    },
    Rename {
        person: TrackletRef,
        name: String,
    },
    /// The cut of `person` shows `camera` over reference frames `from..=to`.
    Pin {
        person: TrackletRef,
        from: i64,
        to: i64,
        camera: String,
    },
    /// `camera`'s time offset set by hand: `offset` reference frames after `reference`
    /// (o_camera − o_reference, the sign of `sync.json`); `None`: the camera is not synchronised.
    /// Sync honours it on every re-run.
    Offset {
        camera: String,
        reference: String,
        offset: Option<f64>,
    },
    /// Several edits made as one (e.g. a lasso selection assigned at once): one undo step.
    Batch {
        edits: Vec<Edit>,
    },
    /// An answer to a review-queue decision: the edit it made, the decision's estimated chance of
    /// being wrong and whether it was (the queue's calibration learns from its answers).
    Answer {
        decision: String,
        kind: String,
        p_wrong: f64,
        wrong: bool,
        edit: Box<Edit>,
    },
    /// Cancels the latest edit still in effect.
    Undo,
    /// Restores the latest undone edit (while nothing new came after it).
    Redo,
}

impl Edit {
    /// The edit itself: an answer's edit, else this one.
    pub fn inner(&self) -> &Edit {
        match self {
            Edit::Answer { edit, .. } => edit.inner(),
            e => e,
        }
    }
}

/// The edits in effect after undo/redo, in order.
pub fn effective(log: &[Edit]) -> Vec<Edit> {
    history(log).0
}

/// (the edits in effect, the undone edits a redo would restore — the next one last).
pub fn history(log: &[Edit]) -> (Vec<Edit>, Vec<Edit>) {
    let mut done: Vec<Edit> = Vec::new();
    let mut undone: Vec<Edit> = Vec::new();
    for e in log {
        match e {
            Edit::Undo => {
                if let Some(x) = done.pop() {
                    undone.push(x);
                }
            }
            Edit::Redo => {
                if let Some(x) = undone.pop() {
                    done.push(x);
                }
            }
            other => {
                done.push(other.clone());
                undone.clear();
            }
        }
    }
    (done, undone)
}

/// Reads a log; a missing file is an empty log. A line that is not an edit is an error naming it.
pub fn read_edit_log(path: &Path) -> Result<Vec<Edit>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = read_text(path)?;
    let mut out = Vec::new();
    let lines: Vec<&str> = text.lines().collect();
    for (i, line) in lines.iter().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<Edit>(line) {
            Ok(e) => out.push(e),
            // a torn last line (a crash mid-append) is dropped, not fatal: everything before it stands
            Err(_) if i + 1 == lines.len() && !text.ends_with('\n') => break,
            Err(e) => return Err(FormatError::at(path, format!("line {}", i + 1), format!("not an edit: {e}"))),
        }
    }
    Ok(out)
}

/// Appends an edit (fsynced).
pub fn append_edit(path: &Path, e: &Edit) -> std::io::Result<()> {
    crate::store::append_line(path, &serde_json::to_string(e).expect("edits serialise"))
}

/// What clustering must respect, in tracklet terms.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Constraints {
    pub must: Vec<(TrackletRef, TrackletRef)>,
    /// The must-links that put one tracklet into a person (`assign`): the tracklet moves alone.
    pub assign: Vec<(TrackletRef, TrackletRef)>,
    pub cannot: Vec<(TrackletRef, TrackletRef)>,
    pub spurious: Vec<TrackletRef>,
    pub spurious_detections: Vec<(String, usize, usize)>,
    /// (id, tracklets) of locked people.
    pub locked: Vec<(i64, Vec<TrackletRef>)>,
    pub names: Vec<(TrackletRef, String)>,
}

/// Replays the effective edits into constraints.
pub fn constraints(log: &[Edit]) -> Constraints {
    let mut c = Constraints::default();
    for e in effective(log) {
        add_constraints(&mut c, e);
    }
    c
}

fn add_constraints(c: &mut Constraints, e: Edit) {
    match e {
        Edit::Merge { a, b } => {
            // a later merge overrides an earlier split between the same two
            c.cannot.retain(|(x, y)| !((*x == a && *y == b) || (*x == b && *y == a)));
            c.must.push((a, b));
        }
        Edit::Split { person, tracklets } => {
            c.must.retain(|(x, y)| !tracklets.iter().any(|t| (x == t && *y == person) || (y == t && *x == person)));
            for t in &tracklets {
                c.cannot.push((t.clone(), person.clone()));
            }
            for w in tracklets.windows(2) {
                c.must.push((w[0].clone(), w[1].clone()));
            }
        }
        Edit::Assign { tracklet, person } => {
            // an earlier link of this tracklet elsewhere gives way
            c.must.retain(|(x, y)| *x != tracklet && *y != tracklet);
            c.assign.retain(|(x, _)| *x != tracklet);
            c.assign.push((tracklet.clone(), person.clone()));
            c.must.push((tracklet, person));
        }
        Edit::Apart { a, b } => {
            c.must.retain(|(x, y)| !((*x == a && *y == b) || (*x == b && *y == a)));
            c.cannot.push((b, a));
        }
        Edit::Spurious { tracklet } => c.spurious.push(tracklet),
        Edit::SpuriousDetection { camera, frame, detection } => c.spurious_detections.push((camera, frame, detection)),
        Edit::Lock { id, tracklets, .. } => c.locked.push((id, tracklets)),
        Edit::Unlock { person } => c.locked.retain(|(_, g)| !g.contains(&person)),
        Edit::Rename { person, name } => c.names.push((person, name)),
        Edit::Batch { edits } => {
            for e in edits {
                add_constraints(c, e);
            }
        }
        Edit::Answer { edit, .. } => add_constraints(c, *edit),
        Edit::Pin { .. } | Edit::Offset { .. } | Edit::Undo | Edit::Redo => {}
    }
}

/// The offsets set by hand and still in effect: per camera, the latest (reference, offset).
pub fn hand_offsets(log: &[Edit]) -> std::collections::BTreeMap<String, (String, Option<f64>)> {
    fn walk(e: &Edit, out: &mut std::collections::BTreeMap<String, (String, Option<f64>)>) {
        match e {
            Edit::Offset { camera, reference, offset } => {
                out.insert(camera.clone(), (reference.clone(), *offset));
            }
            Edit::Batch { edits } => edits.iter().for_each(|e| walk(e, out)),
            Edit::Answer { edit, .. } => walk(edit, out),
            _ => {}
        }
    }
    let mut out = Default::default();
    for e in effective(log) {
        walk(&e, &mut out);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn t(c: &str, k: usize) -> TrackletRef {
        TrackletRef { camera: c.into(), tracklet: k }
    }

    #[test]
    fn undo_and_redo_replay_exactly() {
        let m = Edit::Merge { a: t("cam01", 1), b: t("cam02", 5) };
        let s = Edit::Spurious { tracklet: t("cam03", 2) };
        assert_eq!(effective(&[m.clone(), s.clone(), Edit::Undo]), vec![m.clone()]);
        assert_eq!(effective(&[m.clone(), s.clone(), Edit::Undo, Edit::Redo]), vec![m.clone(), s.clone()]);
        // a new edit after an undo drops the redo history
        let r = Edit::Rename { person: t("cam01", 1), name: "Ann".into() };
        assert_eq!(effective(&[m.clone(), s, Edit::Undo, r.clone(), Edit::Redo]), vec![m.clone(), r]);
        assert_eq!(effective(&[m, Edit::Undo, Edit::Undo]), vec![]);
    }

    #[test]
    fn the_log_round_trips_and_a_torn_tail_is_dropped() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join(EDIT_LOG);
        let edits = vec![
            Edit::Merge { a: t("cam01", 1), b: t("cam02", 5) },
            Edit::Lock { person: t("cam01", 1), id: 3, tracklets: vec![t("cam01", 1), t("cam02", 5)] },
            Edit::Pin { person: t("cam01", 1), from: 10, to: 20, camera: "cam02".into() },
        ];
        for e in &edits {
            append_edit(&p, e).unwrap();
        }
        assert_eq!(read_edit_log(&p).unwrap(), edits);
        std::fs::write(&p, std::fs::read_to_string(&p).unwrap() + "{\"op\":\"mer").unwrap();
        assert_eq!(read_edit_log(&p).unwrap(), edits);
        std::fs::write(&p, "{\"op\":\"explode\"}\n").unwrap();
        assert!(read_edit_log(&p).unwrap_err().to_string().contains("line 1"));
        let c = constraints(&edits);
        assert_eq!(c.must, vec![(t("cam01", 1), t("cam02", 5))]);
        assert_eq!(c.locked[0].0, 3);
    }
}
