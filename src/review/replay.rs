//! The association an annotator sees: the clustering's answer with the edits in effect replayed on
//! top, in order. Replaying from the clustering's answer (rather than mutating it) is what makes
//! undo exact: undoing a merge gives back both people with exactly their tracklets and ids.

use crate::cluster::edits::{effective, Edit, TrackletRef};
use std::collections::{BTreeMap, BTreeSet, HashSet};

/// Who is who after the edits.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Association {
    /// Per tracklet: its person, −1 = nobody (unassigned or spurious).
    pub tracklet_person: Vec<i64>,
    /// Detections marked spurious one by one: (camera, frame, detection).
    pub spurious_detections: HashSet<(usize, usize, usize)>,
    pub names: BTreeMap<i64, String>,
    pub locked: BTreeSet<i64>,
    /// (person, from, to, camera) in reference frames.
    pub pins: Vec<(i64, i64, i64, String)>,
}

/// Replays `log` (undo/redo resolved) over the base assignment. `find` maps a tracklet reference to
/// its index; references to tracklets that no longer exist are skipped.
pub fn replay(
    base: &[i64],
    log: &[Edit],
    cameras: &[String],
    find: &dyn Fn(&TrackletRef) -> Option<usize>,
) -> Association {
    let mut a = Association { tracklet_person: base.to_vec(), ..Default::default() };
    let mut next = base.iter().copied().max().unwrap_or(-1) + 1;
    let mut fresh = || {
        next += 1;
        next - 1
    };
    for e in effective(log) {
        apply(&mut a, e, cameras, find, &mut fresh);
    }
    a
}

fn apply(
    a: &mut Association,
    e: Edit,
    cameras: &[String],
    find: &dyn Fn(&TrackletRef) -> Option<usize>,
    fresh: &mut dyn FnMut() -> i64,
) {
    let tp = &mut a.tracklet_person;
    match e {
        Edit::Merge { a: x, b: y } => {
            let (Some(x), Some(y)) = (find(&x), find(&y)) else { return };
            let (px, py) = (tp[x], tp[y]);
            match (px >= 0, py >= 0) {
                (true, true) if px != py => {
                    for p in tp.iter_mut().filter(|p| **p == py) {
                        *p = px;
                    }
                    if let Some(n) = a.names.remove(&py) {
                        a.names.entry(px).or_insert(n);
                    }
                    if a.locked.remove(&py) {
                        a.locked.insert(px);
                    }
                }
                (true, false) => tp[y] = px,
                (false, true) => tp[x] = py,
                (false, false) => {
                    let id = fresh();
                    tp[x] = id;
                    tp[y] = id;
                }
                _ => {}
            }
        }
        Edit::Split { person: _, tracklets } => {
            let id = fresh();
            for t in tracklets.iter().filter_map(find) {
                tp[t] = id;
            }
        }
        Edit::Assign { tracklet, person } => {
            let (Some(t), Some(p)) = (find(&tracklet), find(&person)) else { return };
            if tp[p] < 0 {
                tp[p] = fresh();
            }
            tp[t] = tp[p];
        }
        Edit::Apart { a: x, b: y } => {
            let (Some(x), Some(y)) = (find(&x), find(&y)) else { return };
            if tp[x] >= 0 && tp[x] == tp[y] {
                tp[y] = -1;
            }
        }
        Edit::Spurious { tracklet } => {
            if let Some(t) = find(&tracklet) {
                tp[t] = -1;
            }
        }
        Edit::SpuriousDetection { camera, frame, detection } => {
            if let Some(c) = cameras.iter().position(|n| *n == camera) {
                a.spurious_detections.insert((c, frame, detection));
            }
        }
        Edit::Lock { person, .. } => {
            if let Some(p) = find(&person).map(|t| tp[t]).filter(|p| *p >= 0) {
                a.locked.insert(p);
            }
        }
        Edit::Unlock { person } => {
            if let Some(p) = find(&person).map(|t| tp[t]) {
                a.locked.remove(&p);
            }
        }
        Edit::Rename { person, name } => {
            if let Some(p) = find(&person).map(|t| tp[t]).filter(|p| *p >= 0) {
                a.names.insert(p, name);
            }
        }
        Edit::Pin { person, from, to, camera } => {
            if let Some(p) = find(&person).map(|t| tp[t]).filter(|p| *p >= 0) {
                a.pins.push((p, from, to, camera));
            }
        }
        Edit::Batch { edits } => {
            for e in edits {
                apply(a, e, cameras, find, fresh);
            }
        }
        Edit::Answer { edit, .. } => apply(a, *edit, cameras, find, fresh),
        // (time offsets: the review's timeline, not the association)
        Edit::Offset { .. } | Edit::Undo | Edit::Redo => {}
    }
}
