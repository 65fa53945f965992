//! The review model behind the GUI: the association as the annotator sees it, the edits they make
//! (merge, split, assign, spurious, rename, lock, pin) and undo/redo. Every edit is appended to the
//! scene's edit log (fsynced) *before* it takes effect, so closing or crashing loses nothing, and
//! the association is always the clustering's answer with the log replayed on top.

mod export;
mod load;
mod replay;

pub use export::{export_edit_log, export_identities, export_mot};
pub use load::open_review;
pub use replay::Association;

use crate::cluster::edits::{append_edit, history, read_edit_log, Edit, TrackletRef, EDIT_LOG};
use crate::io::truth_csv::{IdentityRow, Tracklet};
use crate::scene::{Scene, Timeline};
use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};

/// One person as the people panel lists them.
#[derive(Debug, Clone, PartialEq)]
pub struct PersonSummary {
    pub id: i64,
    pub name: String,
    pub detections: usize,
    /// Camera indices that see them.
    pub cameras: BTreeSet<usize>,
    pub tracklets: Vec<usize>,
    pub locked: bool,
    /// The tracklet that names them in the edit log.
    pub anchor: TrackletRef,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum EditError {
    #[error("{0}")]
    Refused(String),
    #[error("cannot append to the edit log {path}: {message}")]
    Log { path: PathBuf, message: String },
}

#[derive(Clone)]
pub struct Review {
    pub cameras: Vec<String>,
    pub tracklets: Vec<Tracklet>,
    /// The timeline shown: sync's offsets with the ones set by hand over them.
    pub timeline: Timeline,
    /// Sync's offsets (before the hand-set ones).
    synced_offsets: Vec<Option<f64>>,
    /// Per camera: sync's confidence and, for a camera it left unsynchronised, why.
    pub sync_status: Vec<(Option<f64>, Option<String>)>,
    /// The offsets set by hand in the log (as of the last rebuild).
    hand: std::collections::BTreeMap<String, (String, Option<f64>)>,
    /// Per camera, per frame: how many detections.
    counts: Vec<Vec<usize>>,
    /// The clustering's person per tracklet (majority of its detections).
    base: Vec<i64>,
    /// The clustering's person for detections in no tracklet.
    base_loose: HashMap<(usize, usize, usize), i64>,
    /// Detections the clustering gave another person than most of their tracklet's (the part of a
    /// tracklet it split at a tracker's swap): theirs while no edit has moved the tracklet, and
    /// then whoever that person's tracklets are now (`split_to`).
    base_split: HashMap<(usize, usize, usize), i64>,
    /// Each person of the clustering: who most of their tracklets are after the edits (as of the
    /// last rebuild).
    split_to: HashMap<i64, i64>,
    by_ref: HashMap<(usize, usize), usize>,
    by_detection: HashMap<(usize, usize, usize), usize>,
    log_path: Option<PathBuf>,
    log: Vec<Edit>,
    state: Association,
}

impl Review {
    /// A review of `scene` from the clustering's `identities` (empty before clustering) and the
    /// edit log in `out` (read if it exists; edits are appended to it). `out: None` keeps edits in
    /// memory only.
    pub fn new(
        scene: &Scene,
        tracklets: Vec<Tracklet>,
        identities: &[IdentityRow],
        out: Option<&Path>,
    ) -> Result<Review, crate::io::error::FormatError> {
        let cameras: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        let counts = scene.poses.iter().map(|p| p.frames.iter().map(Vec::len).collect()).collect();
        let log_path = out.map(|o| o.join(EDIT_LOG));
        let log = match &log_path {
            Some(p) => read_edit_log(p)?,
            None => Vec::new(),
        };
        let by_ref = tracklets.iter().enumerate().map(|(k, t)| ((t.camera, t.id), k)).collect();
        let mut by_detection = HashMap::new();
        for (k, t) in tracklets.iter().enumerate() {
            for &(f, d) in &t.members {
                by_detection.insert((t.camera, f, d), k);
            }
        }
        let mut r = Review {
            cameras,
            tracklets,
            timeline: scene.timeline.clone(),
            synced_offsets: scene.timeline.offsets.clone(),
            sync_status: vec![(None, None); scene.cameras.len()],
            hand: Default::default(),
            counts,
            base: Vec::new(),
            base_loose: HashMap::new(),
            base_split: HashMap::new(),
            split_to: HashMap::new(),
            by_ref,
            by_detection,
            log_path,
            log,
            state: Association::default(),
        };
        r.set_identities(identities);
        Ok(r)
    }

    /// New clustering results (after "re-cluster with my edits"): the edits replay over them.
    pub fn set_identities(&mut self, identities: &[IdentityRow]) {
        let mut votes: Vec<BTreeMap<i64, usize>> = vec![BTreeMap::new(); self.tracklets.len()];
        self.base_loose.clear();
        for r in identities {
            match self.by_detection.get(&(r.camera, r.frame, r.detection)) {
                Some(&k) => *votes[k].entry(r.person).or_default() += 1,
                None if r.person >= 0 => {
                    self.base_loose.insert((r.camera, r.frame, r.detection), r.person);
                }
                None => {}
            }
        }
        // a tracklet's person: the one most of its detections have (ties: the smaller id)
        self.base = votes
            .iter()
            .map(|v| v.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0))).map_or(-1, |(p, _)| *p))
            .collect();
        self.base_split = identities
            .iter()
            .filter_map(|r| {
                let k = *self.by_detection.get(&(r.camera, r.frame, r.detection))?;
                (r.person != self.base[k]).then_some(((r.camera, r.frame, r.detection), r.person))
            })
            .collect();
        self.rebuild();
    }

    fn rebuild(&mut self) {
        let by_ref = &self.by_ref;
        let cameras = &self.cameras;
        let find = |r: &TrackletRef| {
            let c = cameras.iter().position(|n| *n == r.camera)?;
            by_ref.get(&(c, r.tracklet)).copied()
        };
        self.state = replay::replay(&self.base, &self.log, &self.cameras, &find);
        let mut now: HashMap<i64, BTreeMap<i64, usize>> = HashMap::new();
        for (&b, &p) in self.base.iter().zip(&self.state.tracklet_person) {
            *now.entry(b).or_default().entry(p).or_default() += 1;
        }
        self.split_to = now
            .into_iter()
            .filter_map(|(b, v)| Some((b, *v.iter().max_by(|x, y| x.1.cmp(y.1).then(y.0.cmp(x.0)))?.0)))
            .collect();
        // the offsets set by hand, over sync's (a reference without an offset counts as the origin)
        self.timeline.offsets = self.synced_offsets.clone();
        self.hand = crate::cluster::edits::hand_offsets(&self.log);
        for (camera, (reference, offset)) in &self.hand {
            let (Some(c), Some(r)) = (self.camera_index(camera), self.camera_index(reference)) else { continue };
            self.timeline.offsets[c] = offset.map(|o| self.timeline.offsets[r].unwrap_or(0.0) + o);
        }
    }

    fn camera_index(&self, name: &str) -> Option<usize> {
        self.cameras.iter().position(|n| n == name)
    }

    /// Sync's result: its offsets (hand-set ones stay over them) and per camera its confidence and
    /// why it left a camera unsynchronised.
    pub fn set_sync(&mut self, offsets: Vec<Option<f64>>, status: Vec<(Option<f64>, Option<String>)>) {
        self.synced_offsets = offsets;
        self.sync_status = status;
        self.rebuild();
    }

    /// Whether `camera`'s offset is one set by hand.
    pub fn offset_set_by_hand(&self, camera: usize) -> bool {
        self.hand.contains_key(&self.cameras[camera])
    }

    /// Sets `camera`'s offset by hand (`None`: not synchronised), relative to the first other
    /// camera that has one (or to the first other camera, taken as the origin, when none has).
    pub fn set_offset(&mut self, camera: usize, offset: Option<f64>) -> Result<(), EditError> {
        let edit = self.offset_edit(camera, offset)?;
        self.apply(edit)
    }

    /// The edit that sets `camera`'s offset by hand (see `set_offset`), not yet applied.
    pub fn offset_edit(&self, camera: usize, offset: Option<f64>) -> Result<Edit, EditError> {
        let reference = (0..self.cameras.len())
            .filter(|&r| r != camera)
            .find(|&r| self.timeline.offsets[r].is_some())
            .or_else(|| (0..self.cameras.len()).find(|&r| r != camera))
            .ok_or_else(|| refuse("one camera alone has no offset to set".into()))?;
        let base = self.timeline.offsets[reference].unwrap_or(0.0);
        Ok(Edit::Offset {
            camera: self.cameras[camera].clone(),
            reference: self.cameras[reference].clone(),
            offset: offset.map(|o| ((o - base) * 100.0).round() / 100.0),
        })
    }

    /// Moves `camera` by `frames` on the timeline (from offset 0 when it has none).
    pub fn nudge_offset(&mut self, camera: usize, frames: f64) -> Result<(), EditError> {
        let now = self.timeline.offsets[camera].unwrap_or(0.0);
        self.set_offset(camera, Some(now + frames))
    }

    pub fn association(&self) -> &Association {
        &self.state
    }

    pub fn edit_log(&self) -> &[Edit] {
        &self.log
    }

    pub fn log_path(&self) -> Option<&Path> {
        self.log_path.as_deref()
    }

    /// The tracklet a detection belongs to.
    pub fn tracklet_of(&self, camera: usize, frame: usize, detection: usize) -> Option<usize> {
        self.by_detection.get(&(camera, frame, detection)).copied()
    }

    /// Who a detection is now: −1 = nobody.
    pub fn person_of(&self, camera: usize, frame: usize, detection: usize) -> i64 {
        if self.state.spurious_detections.contains(&(camera, frame, detection)) {
            return -1;
        }
        match self.tracklet_of(camera, frame, detection) {
            Some(k) if self.state.tracklet_person[k] == self.base[k] => {
                match self.base_split.get(&(camera, frame, detection)) {
                    Some(p) => self.split_to.get(p).copied().unwrap_or(*p),
                    None => self.base[k],
                }
            }
            Some(k) => self.state.tracklet_person[k],
            None => self.base_loose.get(&(camera, frame, detection)).copied().unwrap_or(-1),
        }
    }

    /// The tracklet a reference names (None: not in this run).
    pub fn tracklet_index(&self, r: &TrackletRef) -> Option<usize> {
        let c = self.camera_index(&r.camera)?;
        self.by_ref.get(&(c, r.tracklet)).copied()
    }

    pub fn tracklet_ref(&self, k: usize) -> TrackletRef {
        let t = &self.tracklets[k];
        TrackletRef { camera: self.cameras[t.camera].clone(), tracklet: t.id }
    }

    /// Every person, by id.
    pub fn people(&self) -> Vec<PersonSummary> {
        let mut by_id: BTreeMap<i64, PersonSummary> = BTreeMap::new();
        for (k, &p) in self.state.tracklet_person.iter().enumerate() {
            if p < 0 {
                continue;
            }
            let t = &self.tracklets[k];
            let reference = self.tracklet_ref(k);
            let e = by_id.entry(p).or_insert_with(|| PersonSummary {
                id: p,
                name: String::new(),
                detections: 0,
                cameras: BTreeSet::new(),
                tracklets: Vec::new(),
                locked: self.state.locked.contains(&p),
                anchor: reference.clone(),
            });
            let spurious =
                t.members.iter().filter(|&&(f, d)| self.state.spurious_detections.contains(&(t.camera, f, d))).count();
            e.detections += t.members.len() - spurious;
            e.cameras.insert(t.camera);
            e.tracklets.push(k);
            if reference < e.anchor {
                e.anchor = reference;
            }
        }
        for (&(c, _, _), &p) in &self.base_loose {
            if let Some(e) = by_id.get_mut(&p) {
                e.detections += 1;
                e.cameras.insert(c);
            }
        }
        // a split tracklet's part counts for the person it went to
        for &(c, f, d) in self.base_split.keys() {
            let Some(k) = self.tracklet_of(c, f, d) else { continue };
            let now = self.state.tracklet_person[k];
            let p = self.person_of(c, f, d);
            if p == now || self.state.spurious_detections.contains(&(c, f, d)) {
                continue;
            }
            if let Some(e) = by_id.get_mut(&now) {
                e.detections -= 1;
            }
            if let Some(e) = by_id.get_mut(&p) {
                e.detections += 1;
                e.cameras.insert(c);
            }
        }
        let mut out: Vec<PersonSummary> = by_id.into_values().collect();
        for p in &mut out {
            p.name = self.state.names.get(&p.id).cloned().unwrap_or_else(|| format!("person {}", p.id));
        }
        out
    }

    fn person(&self, id: i64) -> Result<PersonSummary, EditError> {
        self.people().into_iter().find(|p| p.id == id).ok_or_else(|| refuse(format!("there is no person {id}")))
    }

    fn unlocked(&self, id: i64) -> Result<PersonSummary, EditError> {
        let p = self.person(id)?;
        if p.locked {
            return Err(refuse(format!("{} is locked: unlock them first", p.name)));
        }
        Ok(p)
    }

    /// Appends to the log on disk first, then takes effect.
    pub fn apply(&mut self, edit: Edit) -> Result<(), EditError> {
        if let Some(path) = &self.log_path {
            append_edit(path, &edit).map_err(|e| EditError::Log { path: path.clone(), message: e.to_string() })?;
        }
        self.log.push(edit);
        self.rebuild();
        Ok(())
    }

    pub fn can_undo(&self) -> bool {
        !history(&self.log).0.is_empty()
    }

    pub fn can_redo(&self) -> bool {
        !history(&self.log).1.is_empty()
    }

    pub fn undo(&mut self) -> Result<(), EditError> {
        if !self.can_undo() {
            return Err(refuse("nothing to undo".into()));
        }
        self.apply(Edit::Undo)
    }

    pub fn redo(&mut self) -> Result<(), EditError> {
        if !self.can_redo() {
            return Err(refuse("nothing to redo".into()));
        }
        self.apply(Edit::Redo)
    }

    /// `b` joins `a`.
    pub fn merge(&mut self, a: i64, b: i64) -> Result<(), EditError> {
        if a == b {
            return Err(refuse("pick two different people to merge".into()));
        }
        let (pa, pb) = (self.unlocked(a)?, self.unlocked(b)?);
        self.apply(Edit::Merge { a: pa.anchor, b: pb.anchor })
    }

    /// The person's tracklets that start at or after reference frame `at` become a new person.
    pub fn split_at(&mut self, person: i64, at: f64) -> Result<(), EditError> {
        let p = self.unlocked(person)?;
        let later: Vec<usize> =
            p.tracklets.iter().copied().filter(|&k| self.tracklet_start(k).is_some_and(|s| s >= at)).collect();
        if later.is_empty() || later.len() == p.tracklets.len() {
            return Err(refuse(format!(
                "{} has no tracklets on both sides of frame {at:.0}: nothing to split there",
                p.name
            )));
        }
        self.split_tracklets(person, &later)
    }

    /// These tracklets of `person` become a new person.
    pub fn split_tracklets(&mut self, person: i64, tracklets: &[usize]) -> Result<(), EditError> {
        let p = self.unlocked(person)?;
        if tracklets.is_empty() || tracklets.iter().any(|k| !p.tracklets.contains(k)) {
            return Err(refuse(format!("select tracklets of {} to split them off", p.name)));
        }
        let refs = tracklets.iter().map(|&k| self.tracklet_ref(k)).collect();
        self.apply(Edit::Split { person: p.anchor, tracklets: refs })
    }

    /// The tracklet belongs to `person` from now on.
    pub fn assign(&mut self, tracklet: usize, person: i64) -> Result<(), EditError> {
        let p = self.unlocked(person)?;
        self.check_tracklet_free(tracklet)?;
        if self.state.tracklet_person[tracklet] == person {
            return Err(refuse(format!("that tracklet already is {}", p.name)));
        }
        self.apply(Edit::Assign { tracklet: self.tracklet_ref(tracklet), person: p.anchor })
    }

    /// These tracklets belong to `person` from now on (one edit, one undo step).
    pub fn assign_many(&mut self, tracklets: &[usize], person: i64) -> Result<(), EditError> {
        let p = self.unlocked(person)?;
        let mut edits = Vec::new();
        for &k in tracklets {
            self.check_tracklet_free(k)?;
            if self.state.tracklet_person[k] != person {
                edits.push(Edit::Assign { tracklet: self.tracklet_ref(k), person: p.anchor.clone() });
            }
        }
        match edits.len() {
            0 => Err(refuse(format!("the selection already is {}", p.name))),
            1 => self.apply(edits.pop().expect("one edit")),
            _ => self.apply(Edit::Batch { edits }),
        }
    }

    /// These tracklets (of anyone) become one new person together.
    pub fn split_off(&mut self, tracklets: &[usize]) -> Result<(), EditError> {
        let Some(&first) = tracklets.first() else {
            return Err(refuse("select some detections first".into()));
        };
        for &k in tracklets {
            self.check_tracklet_free(k)?;
        }
        let owner = self.state.tracklet_person[first];
        if owner >= 0 {
            let p = self.person(owner)?;
            let mut all = p.tracklets.clone();
            let mut mine = tracklets.to_vec();
            all.sort();
            mine.sort();
            if all == mine {
                return Err(refuse(format!("the selection is all of {}: nothing to split off", p.name)));
            }
        }
        let anchor = if owner >= 0 { self.person(owner)?.anchor } else { self.tracklet_ref(first) };
        let refs = tracklets.iter().map(|&k| self.tracklet_ref(k)).collect();
        self.apply(Edit::Split { person: anchor, tracklets: refs })
    }

    /// The tracklet becomes a person of its own.
    pub fn assign_new(&mut self, tracklet: usize) -> Result<(), EditError> {
        self.check_tracklet_free(tracklet)?;
        let r = self.tracklet_ref(tracklet);
        let owner = self.state.tracklet_person[tracklet];
        let anchor = if owner >= 0 { self.person(owner)?.anchor } else { r.clone() };
        self.apply(Edit::Split { person: anchor, tracklets: vec![r] })
    }

    pub fn mark_spurious(&mut self, tracklet: usize) -> Result<(), EditError> {
        self.check_tracklet_free(tracklet)?;
        if self.state.tracklet_person[tracklet] < 0 && self.is_spurious_already(tracklet) {
            return Err(refuse("that tracklet is already marked spurious".into()));
        }
        self.apply(Edit::Spurious { tracklet: self.tracklet_ref(tracklet) })
    }

    pub fn mark_detection_spurious(&mut self, camera: usize, frame: usize, detection: usize) -> Result<(), EditError> {
        if let Some(k) = self.tracklet_of(camera, frame, detection) {
            self.check_tracklet_free(k)?;
        }
        self.apply(Edit::SpuriousDetection { camera: self.cameras[camera].clone(), frame, detection })
    }

    pub fn rename(&mut self, person: i64, name: &str) -> Result<(), EditError> {
        let p = self.person(person)?;
        let name = name.trim();
        if name.is_empty() || name == p.name {
            return Err(refuse("give a new, non-empty name".into()));
        }
        self.apply(Edit::Rename { person: p.anchor, name: name.to_string() })
    }

    /// Locks or unlocks a person: a locked person keeps exactly their tracklets and id when re-clustering.
    pub fn set_locked(&mut self, person: i64, locked: bool) -> Result<(), EditError> {
        let p = self.person(person)?;
        if p.locked == locked {
            return Ok(());
        }
        if locked {
            let tracklets = p.tracklets.iter().map(|&k| self.tracklet_ref(k)).collect();
            self.apply(Edit::Lock { person: p.anchor, id: p.id, tracklets })
        } else {
            self.apply(Edit::Unlock { person: p.anchor })
        }
    }

    /// The cut of `person` shows `camera` over reference frames `from..=to`.
    pub fn pin(&mut self, person: i64, from: i64, to: i64, camera: usize) -> Result<(), EditError> {
        let p = self.person(person)?;
        let (from, to) = (from.min(to), from.max(to));
        self.apply(Edit::Pin { person: p.anchor, from, to, camera: self.cameras[camera].clone() })
    }

    /// Where a tracklet starts on the reference timeline (None while its camera is unsynchronised).
    pub fn tracklet_start(&self, k: usize) -> Option<f64> {
        let t = &self.tracklets[k];
        self.timeline.reference_frame(t.camera, t.members.first()?.0 as f64)
    }

    /// Every detection's person now, in `identities.csv` order.
    pub fn identities(&self) -> Vec<IdentityRow> {
        let mut rows = Vec::new();
        for (c, frames) in self.counts.iter().enumerate() {
            for (f, &n) in frames.iter().enumerate() {
                for d in 0..n {
                    rows.push(IdentityRow { camera: c, frame: f, detection: d, person: self.person_of(c, f, d) });
                }
            }
        }
        rows
    }

    fn check_tracklet_free(&self, k: usize) -> Result<(), EditError> {
        if k >= self.tracklets.len() {
            return Err(refuse(format!("there is no tracklet {k}")));
        }
        let owner = self.state.tracklet_person[k];
        if owner >= 0 && self.state.locked.contains(&owner) {
            return Err(refuse(format!("that tracklet belongs to locked person {owner}: unlock them first")));
        }
        Ok(())
    }

    fn is_spurious_already(&self, k: usize) -> bool {
        let r = self.tracklet_ref(k);
        history(&self.log).0.iter().any(|e| matches!(e, Edit::Spurious { tracklet } if *tracklet == r))
    }
}

fn refuse(m: String) -> EditError {
    EditError::Refused(m)
}

#[cfg(test)]
pub(crate) mod tests;
