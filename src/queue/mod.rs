//! The review queue: every decision of the association that a person could overturn, with the
//! alternative and an estimated probability of being wrong, so that an annotator answers the most
//! doubtful first. Each decision is a yes/no proposition — "this is that person" — with the
//! pipeline's answer to it:
//! - `member`: a tracklet the clustering put in a person (the alternative: the best other person,
//!   or nobody);
//! - `unassigned`: a tracklet it left to nobody, and the person the evidence places it with;
//! - `pair`: two people seen at the same time, kept apart — or one person split in two?
//! - `reentry`: two sides of a person across a gap, joined or left apart (`reentries.json`);
//! - `sync`: a camera's time offset;
//! - `conflict`: two tracklets of one person that one camera sees at once — a human's merge wins
//!   over mutual exclusion, and this is the question it leaves (a duplicate, or someone else?);
//!   conflicts come first.
//!
//! Accepting says the proposition is true, rejecting that it is false; either becomes an edit in
//! the log (a hard constraint for every later clustering): accept = assign / merge / keep the
//! offset, reject = apart / split / unsynchronised. A decision the log already settles leaves the
//! queue; an answer that contradicts the log or a locked person is refused, naming both.
//!
//! `decisions.jsonl` (written by the cluster stage, one decision per line, most urgent first):
//! ```text
//! {"id":"member:cam02/17","kind":"member","question":"…","subject":[{"camera":"cam02","tracklet":17}],
//!  "candidate":{"camera":"cam01","tracklet":4},"person":3,"joined":true,"p_wrong":0.31,"evidence":[0.8,12.0,2.6],
//!  "impact":12,"frame":412,"alternatives":[{"person":5,"score":-6.1},{"person":null,"score":-9.0}]}
//! ```
//! `p_wrong` is the estimated chance that the pipeline's answer (`joined`) is wrong; `impact` the
//! detections it decides; the queue is ordered by `p_wrong × impact` (expected wrong detections).

pub mod calibration;
pub mod evidence;

use crate::cluster::edits::{constraints, effective, Constraints, Edit, TrackletRef};
use crate::cluster::reentry;
use crate::cluster::SignedEdges;
use crate::review::{EditError, Review};
use crate::scene::Scene;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;

pub const DECISIONS: &str = "decisions.jsonl";

#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    Member,
    Unassigned,
    Reentry,
    Sync,
    /// Two people the clustering kept apart who are seen at the same time: one person split in
    /// two (the same place, never in one camera at once), or two?
    Pair,
    /// Two tracklets of one person seen at once by one camera (a human's merge made it so, or a
    /// duplicate detection): is the shorter one that person too?
    Conflict,
}

impl Kind {
    pub const ALL: [Kind; 6] = [Kind::Member, Kind::Unassigned, Kind::Pair, Kind::Reentry, Kind::Sync, Kind::Conflict];
    pub fn name(self) -> &'static str {
        match self {
            Kind::Member => "member",
            Kind::Unassigned => "unassigned",
            Kind::Reentry => "reentry",
            Kind::Sync => "sync",
            Kind::Conflict => "conflict",
            Kind::Pair => "pair",
        }
    }
}

/// Another answer the evidence considered: a person (None: nobody) and its score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alternative {
    pub person: Option<i64>,
    pub score: f64,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Decision {
    /// Stable over re-runs: the kind and the tracklets (or camera) it is about.
    pub id: String,
    pub kind: Kind,
    pub question: String,
    /// The tracklets the proposition is about (a reentry: the later side's).
    pub subject: Vec<TrackletRef>,
    /// The person they would be, by an anchor tracklet (None for sync).
    pub candidate: Option<TrackletRef>,
    /// That person's id now.
    pub person: Option<i64>,
    /// Sync: the camera.
    pub camera: Option<String>,
    /// The pipeline's answer: the subject is the candidate (sync: the offset holds).
    pub joined: bool,
    /// Estimated chance that `joined` is wrong (calibrated, see `calibration.rs`).
    pub p_wrong: f64,
    /// The evidence for the pipeline's answer over the best alternative: [where it stands and
    /// continues (log-likelihood units; reentry: re-identification's ratio; sync: the logit of its
    /// confidence), multi-view agreement (frames, agreeing − 2 × disagreeing; pair: ln(1 + frames one camera
    /// sees both)), ln(1 + detections)].
    pub evidence: calibration::Features,
    /// Detections the answer decides.
    pub impact: usize,
    /// Where to look: a reference frame.
    pub frame: Option<i64>,
    pub alternatives: Vec<Alternative>,
    /// A question a human's edit raised (a merge that one camera sees twice): asked next.
    #[serde(default)]
    pub raised_by_edit: bool,
}

impl Decision {
    /// Expected wrongly associated detections: the queue's order.
    pub fn urgency(&self) -> f64 {
        self.p_wrong * self.impact as f64
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Answer {
    /// The proposition is true (keep it / make it so).
    Accept,
    /// It is false (split them / keep them apart / not synchronised).
    Reject,
}

fn tref(r: &TrackletRef) -> String {
    format!("{}/{}", r.camera, r.tracklet)
}

/// The constraints of the log as components: tracklets tied by must-links, and pairs of components
/// kept apart.
struct Settled {
    root: Vec<usize>,
    apart: std::collections::HashSet<(usize, usize)>,
}

impl Settled {
    fn new(review: &Review, c: &Constraints) -> Settled {
        let n = review.tracklets.len();
        let mut root: Vec<usize> = (0..n).collect();
        fn find(root: &mut [usize], x: usize) -> usize {
            let mut x = x;
            while root[x] != x {
                root[x] = root[root[x]];
                x = root[x];
            }
            x
        }
        let look = |r: &TrackletRef| review.tracklet_index(r);
        let mut pairs: Vec<(usize, usize)> = c.must.iter().filter_map(|(a, b)| Some((look(a)?, look(b)?))).collect();
        for (_, g) in &c.locked {
            let g: Vec<usize> = g.iter().filter_map(look).collect();
            pairs.extend(g.windows(2).map(|w| (w[0], w[1])));
        }
        for (a, b) in pairs {
            let (x, y) = (find(&mut root, a), find(&mut root, b));
            root[x] = y;
        }
        for k in 0..n {
            root[k] = find(&mut root, k);
        }
        let apart = c
            .cannot
            .iter()
            .filter_map(|(a, b)| Some((root[look(a)?], root[look(b)?])))
            .flat_map(|(x, y)| [(x, y), (y, x)])
            .collect();
        Settled { root, apart }
    }

    fn same(&self, a: usize, b: usize) -> bool {
        self.root[a] == self.root[b]
    }

    fn kept_apart(&self, a: usize, b: usize) -> bool {
        self.apart.contains(&(self.root[a], self.root[b]))
    }
}

/// The queue of `review` as it stands (its association with the edits replayed), most urgent
/// first. `edges`: clustering's multi-view evidence (`cluster::multiview_edges`), where it was
/// computed; `reentries`: re-identification's report of the last clustering. The scene is read on the review's timeline (its hand-set offsets).
pub fn build(
    scene: &Scene,
    review: &Review,
    edges: Option<&SignedEdges>,
    reentries: Option<&reentry::Report>,
) -> Vec<Decision> {
    if scene.timeline == review.timeline {
        return build_on_timeline(scene, review, edges, reentries);
    }
    // (offsets set by hand: the scene on the review's timeline)
    let mut on = scene.clone();
    on.timeline = review.timeline.clone();
    build_on_timeline(&on, review, edges, reentries)
}

fn build_on_timeline(
    scene: &Scene,
    review: &Review,
    edges: Option<&SignedEdges>,
    reentries: Option<&reentry::Report>,
) -> Vec<Decision> {
    let state = review.association();
    let log = review.edit_log();
    let human = constraints(log);
    let settled = Settled::new(review, &human);
    let person: Vec<i64> = state.tracklet_person.clone();
    let people = review.people();
    // a person is named by their longest tracklet: the one most surely theirs (the review's anchor,
    // the smallest reference, may be a stray that joined them)
    let longest: HashMap<i64, usize> = people
        .iter()
        .filter_map(|p| {
            let k = p.tracklets.iter().max_by_key(|&&k| (review.tracklets[k].members.len(), std::cmp::Reverse(k)))?;
            Some((p.id, *k))
        })
        .collect();
    let anchor: HashMap<i64, TrackletRef> = longest.iter().map(|(&p, &k)| (p, review.tracklet_ref(k))).collect();
    let first_of = &longest;
    let locked = |p: i64| p >= 0 && state.locked.contains(&p);
    // a tracklet a human placed (or locked) is not asked about again: it shares a component
    let mut component: HashMap<usize, usize> = HashMap::new();
    for &r in &settled.root {
        *component.entry(r).or_default() += 1;
    }
    let placed = |k: usize| component[&settled.root[k]] > 1;
    let spurious: std::collections::HashSet<TrackletRef> = human.spurious.into_iter().collect();
    let which: Vec<usize> = (0..review.tracklets.len())
        .filter(|&k| !locked(person[k]) && !spurious.contains(&review.tracklet_ref(k)))
        .filter(|&k| !placed(k))
        .collect();
    let apart = |k: usize, p: i64| first_of.get(&p).is_some_and(|&j| settled.kept_apart(k, j));
    let (cands, scales) = evidence::candidates(scene, &review.tracklets, &person, &apart, &which);
    // per tracklet: its multi-view agreement with each person
    let mut agreement: HashMap<usize, HashMap<i64, f64>> = HashMap::new();
    for (&(a, b), &w) in edges.into_iter().flatten() {
        for (x, y) in [(a, b), (b, a)] {
            if person[y] >= 0 {
                *agreement.entry(x).or_default().entry(person[y]).or_default() += w;
            }
        }
    }
    let agree = |k: usize, p: i64| agreement.get(&k).and_then(|m| m.get(&p)).copied().unwrap_or(0.0);
    let agree_best_other = |k: usize, p: Option<i64>| {
        agreement.get(&k).into_iter().flatten().filter(|(q, _)| Some(**q) != p).map(|(_, w)| *w).fold(0.0, f64::max)
    };
    let mut out = Vec::new();
    for (&k, c) in which.iter().zip(&cands) {
        let t = &review.tracklets[k];
        let me = review.tracklet_ref(k);
        let frame = review.tracklet_start(k).map(|f| f.round() as i64);
        let alternatives = |skip: Option<i64>| -> Vec<Alternative> {
            c.people
                .iter()
                .filter(|(p, _)| Some(*p) != skip)
                .take(3)
                .map(|&(p, s)| Alternative { person: Some(p), score: s })
                .chain(std::iter::once(Alternative { person: None, score: c.nobody }))
                .collect()
        };
        if person[k] >= 0 {
            let p = person[k];
            // named by their longest tracklet but this one (a person of one tracklet: nothing to ask)
            let Some(named) = people
                .iter()
                .find(|q| q.id == p)
                .and_then(|q| {
                    q.tracklets
                        .iter()
                        .filter(|&&j| j != k)
                        .max_by_key(|&&j| (review.tracklets[j].members.len(), std::cmp::Reverse(j)))
                })
                .map(|&j| review.tracklet_ref(j))
            else {
                continue;
            };
            let (_, other) = c.best_other(p);
            let evidence =
                [c.score_of(p) - other, agree(k, p) - agree_best_other(k, Some(p)), size_feature(t.members.len())];
            out.push(Decision {
                id: format!("member:{}", tref(&me)),
                kind: Kind::Member,
                question: format!("is {} ({} detections) person {p}?", tref(&me), t.members.len()),
                subject: vec![me],
                candidate: Some(named),
                person: Some(p),
                camera: None,
                joined: true,
                p_wrong: calibration::MEMBER.p_wrong(&evidence),
                evidence,
                impact: t.members.len(),
                frame,
                alternatives: alternatives(Some(p)),
                raised_by_edit: false,
            });
        } else if let Some(&(best, score)) = c.people.iter().find(|(p, _)| !locked(*p)) {
            let evidence = [c.nobody - score, -agree(k, best), size_feature(t.members.len())];
            out.push(Decision {
                id: format!("unassigned:{}", tref(&me)),
                kind: Kind::Unassigned,
                question: format!("is {} ({} detections, nobody's now) person {best}?", tref(&me), t.members.len()),
                subject: vec![me],
                candidate: anchor.get(&best).cloned(),
                person: Some(best),
                camera: None,
                joined: false,
                p_wrong: calibration::UNASSIGNED.p_wrong(&evidence),
                evidence,
                impact: t.members.len(),
                frame,
                alternatives: alternatives(Some(best)),
                raised_by_edit: false,
            });
        }
    }
    if let Some(r) = reentries {
        out.extend(reentry_decisions(review, r, &settled, &person));
    }
    out.extend(sync_decisions(review, scene));
    out.extend(conflict_decisions(scene, review, &settled, &person));
    out.extend(pair_decisions(scene, review, &settled, &person, &scales, &longest));
    // what the answers so far taught: per kind, the odds of being wrong scaled by how often the
    // answered ones were wrong against how often they were expected to be (one pseudo-count each)
    let learned = learned_odds(log);
    // (figures rounded to 1e-9: inputs read back from JSON differ from the computed ones in the
    // last bits, and a resumed run must write the same queue)
    let round = |x: f64| (x * 1e9).round() / 1e9;
    for d in &mut out {
        if let Some(&scale) = learned.get(d.kind.name()) {
            let p = d.p_wrong.clamp(1e-9, 1.0 - 1e-9);
            let odds = p / (1.0 - p) * scale;
            d.p_wrong = odds / (1.0 + odds);
        }
        d.p_wrong = round(d.p_wrong);
        d.evidence = d.evidence.map(round);
        for a in &mut d.alternatives {
            a.score = round(a.score);
        }
    }
    out.sort_by(|a, b| {
        b.raised_by_edit.cmp(&a.raised_by_edit).then(b.urgency().total_cmp(&a.urgency())).then_with(|| a.id.cmp(&b.id))
    });
    out
}

/// Per kind of decision, the factor on the odds of being wrong that the answers in the log call
/// for: (wrong answers + 1) / (expected wrong + 1) over (1 − p) odds — a calibration that keeps
/// learning from this scene's annotator.
fn learned_odds(log: &[Edit]) -> HashMap<String, f64> {
    // per kind: (wrong, expected wrong, right, expected right)
    let mut tally: HashMap<String, [f64; 4]> = HashMap::new();
    for e in effective(log) {
        if let Edit::Answer { kind, p_wrong, wrong, .. } = e {
            let t = tally.entry(kind).or_default();
            t[0] += if wrong { 1.0 } else { 0.0 };
            t[1] += p_wrong;
            t[2] += if wrong { 0.0 } else { 1.0 };
            t[3] += 1.0 - p_wrong;
        }
    }
    tally.into_iter().map(|(k, t)| (k, ((t[0] + 1.0) / (t[1] + 1.0)) / ((t[2] + 1.0) / (t[3] + 1.0)))).collect()
}

/// The third feature: how much a decision decides, on a log scale.
fn size_feature(detections: usize) -> f64 {
    (1.0 + detections as f64).ln()
}

/// Re-identification's pairs, as the association now has them.
fn reentry_decisions(review: &Review, r: &reentry::Report, settled: &Settled, person: &[i64]) -> Vec<Decision> {
    let state = review.association();
    let mut out = Vec::new();
    for d in &r.decisions {
        let (Some(a), Some(b)) = (d.a_tracklet.as_ref(), d.b_tracklet.as_ref()) else { continue };
        let (Some(ka), Some(kb)) = (review.tracklet_index(a), review.tracklet_index(b)) else { continue };
        if settled.same(ka, kb) || settled.kept_apart(ka, kb) {
            continue;
        }
        let (pa, pb) = (person[ka], person[kb]);
        if pa < 0 || pb < 0 || state.locked.contains(&pa) || state.locked.contains(&pb) {
            continue;
        }
        let joined = pa == pb;
        // the side of b: its person's tracklets on b's side of the gap (all of b's person when apart)
        let (start, end) = (review.tracklet_start(kb), review.tracklet_start(ka));
        let later = start.zip(end).is_none_or(|(s, e)| s >= e);
        // b's own tracklet first: an accept links the two the decision names
        let mut subject: Vec<TrackletRef> = (0..review.tracklets.len())
            .filter(|&k| person[k] == pb && !settled.same(k, ka))
            .filter(|&k| {
                !joined
                    || review.tracklet_start(k).is_some_and(|s| {
                        if later {
                            s >= d.gap.1 as f64 - 0.5
                        } else {
                            s <= d.gap.0 as f64 + 0.5
                        }
                    })
            })
            .map(|k| review.tracklet_ref(k))
            .collect();
        if !subject.contains(b) {
            continue;
        }
        subject.retain(|r| r != b);
        subject.insert(0, b.clone());
        let ratio = if joined { d.llr - d.runner_up } else { d.runner_up - d.llr };
        let evidence = [ratio, 0.0, size_feature(d.a_detections.min(d.b_detections))];
        out.push(Decision {
            id: format!("reentry:{}+{}", tref(a), tref(b)),
            kind: Kind::Reentry,
            question: format!(
                "are {} and {} one person across frames {}–{}? ({})",
                tref(a),
                tref(b),
                d.gap.0,
                d.gap.1,
                if joined { "joined now" } else { "apart now" }
            ),
            subject,
            candidate: Some(a.clone()),
            person: Some(pa),
            camera: None,
            joined,
            p_wrong: calibration::REENTRY.p_wrong(&evidence),
            evidence,
            impact: d.a_detections.min(d.b_detections),
            frame: Some(d.gap.1),
            alternatives: vec![Alternative { person: (!joined).then_some(pb), score: d.llr }],
            raised_by_edit: false,
        });
    }
    out
}

/// People seen at the same time whom the clustering kept apart.
fn pair_decisions(
    scene: &Scene,
    review: &Review,
    settled: &Settled,
    person: &[i64],
    scales: &evidence::Scales,
    longest: &HashMap<i64, usize>,
) -> Vec<Decision> {
    let state = review.association();
    let mut detections: HashMap<i64, usize> = HashMap::new();
    for (k, &p) in person.iter().enumerate() {
        if p >= 0 {
            *detections.entry(p).or_default() += review.tracklets[k].members.len();
        }
    }
    evidence::person_pairs(scene, &review.tracklets, person, scales)
        .into_iter()
        .filter(|e| !state.locked.contains(&e.a) && !state.locked.contains(&e.b))
        .filter_map(|e| {
            let (&ka, &kb) = (longest.get(&e.a)?, longest.get(&e.b)?);
            if settled.kept_apart(ka, kb) {
                return None;
            }
            let (ra, rb) = (review.tracklet_ref(ka), review.tracklet_ref(kb));
            let impact = detections[&e.a].min(detections[&e.b]);
            // (one camera seeing both is near proof of two people; a duplicate makes a few such frames)
            let evidence = [e.apart_score, (1.0 + e.exclusive as f64).ln(), size_feature(impact)];
            Some(Decision {
                id: format!("pair:{}+{}", tref(&ra), tref(&rb)),
                kind: Kind::Pair,
                question: format!(
                    "are person {} and person {} one person? (seen at the same time in {} frames, {:.2} m apart; one camera sees both in {} frames)",
                    e.a, e.b, e.shared, e.distance, e.exclusive
                ),
                subject: vec![rb],
                candidate: Some(ra),
                person: Some(e.a),
                camera: None,
                joined: false,
                p_wrong: calibration::PAIR.p_wrong(&evidence),
                evidence,
                impact,
                frame: None,
                alternatives: Vec::new(),
                raised_by_edit: false,
            })
        })
        .collect()
}

/// Pairs of one person's tracklets that one camera sees at the same frame.
fn conflict_decisions(scene: &Scene, review: &Review, settled: &Settled, person: &[i64]) -> Vec<Decision> {
    let mut frames_of: std::collections::BTreeMap<(usize, usize), (usize, usize)> = Default::default();
    for c in 0..scene.cameras.len() {
        for f in 0..scene.poses[c].frames.len() {
            let n = scene.poses[c].frames[f].len();
            let here: Vec<(i64, usize)> = (0..n)
                .filter_map(|d| review.tracklet_of(c, f, d))
                .filter(|&k| person[k] >= 0)
                .map(|k| (person[k], k))
                .collect();
            for (i, &(p, a)) in here.iter().enumerate() {
                for &(q, b) in &here[i + 1..] {
                    if p == q && a != b {
                        let e = frames_of.entry((a.min(b), a.max(b))).or_insert((f, 0));
                        e.1 += 1;
                    }
                }
            }
        }
    }
    let size = |k: usize| review.tracklets[k].members.len();
    // a person a human merged by hand (not an answer to the queue, whose joins across gaps leave
    // only a few frames of overlap): their conflicts are the merge's questions
    let edited: std::collections::HashSet<i64> = effective(review.edit_log())
        .iter()
        .filter_map(|e| match e {
            Edit::Merge { a, .. } => review.tracklet_index(a).map(|k| person[k]),
            _ => None,
        })
        .filter(|&p| p >= 0)
        .collect();
    let open: Vec<((usize, usize), (usize, usize))> =
        frames_of.into_iter().filter(|&((a, b), _)| !settled.same(a, b) && !settled.kept_apart(a, b)).collect();
    let shared_of: Vec<usize> = open.iter().map(|(_, (_, n))| *n).collect();
    let mut out: Vec<Decision> = open
        .into_iter()
        .map(|((a, b), (frame, shared))| {
            let (long, short) = if (size(a), std::cmp::Reverse(a)) >= (size(b), std::cmp::Reverse(b)) { (a, b) } else { (b, a) };
            let (l, s) = (review.tracklet_ref(long), review.tracklet_ref(short));
            let p = person[long];
            let c = &review.cameras[review.tracklets[short].camera];
            Decision {
                id: format!("conflict:{}+{}", tref(&l), tref(&s)),
                kind: Kind::Conflict,
                question: format!(
                    "{} and {} are both person {p} in {shared} frame(s) of {c} (from frame {frame}): is {} person {p} too (a duplicate), or someone else?",
                    tref(&l),
                    tref(&s),
                    tref(&s)
                ),
                subject: vec![s],
                candidate: Some(l),
                person: Some(p),
                camera: None,
                joined: true,
                // one camera cannot see one body twice unless the detector doubled it: only the size
                // of the shorter says anything (short ones are mostly duplicates)
                p_wrong: calibration::CONFLICT.p_wrong(&[0.0, 0.0, size_feature(size(short))]),
                evidence: [0.0, 0.0, size_feature(size(short))],
                impact: size(short),
                frame: review
                    .timeline
                    .reference_frame(review.tracklets[short].camera, frame as f64)
                    .map(|f| f.round() as i64),
                alternatives: Vec::new(),
                raised_by_edit: edited.contains(&p),
            }
        })
        .collect();
    // of the conflicts of a person an edit shaped, the one seen longest is the question asked next
    // (a join across a gap leaves a few frames of overlap at its ends; those rank as the rest)
    let mut longest: HashMap<i64, (usize, usize)> = HashMap::new();
    for (i, d) in out.iter().enumerate().filter(|(_, d)| d.raised_by_edit) {
        let p = d.person.expect("a conflict's person");
        let shared = shared_of[i];
        if longest.get(&p).is_none_or(|&(s, _)| shared > s) {
            longest.insert(p, (shared, i));
        }
    }
    let first: std::collections::HashSet<usize> = longest.values().map(|&(_, i)| i).collect();
    for (i, d) in out.iter_mut().enumerate() {
        d.raised_by_edit &= first.contains(&i);
    }
    out
}

/// Sync's offsets, each as sure as sync says (the reference camera and hand-set ones aside).
fn sync_decisions(review: &Review, scene: &Scene) -> Vec<Decision> {
    let detections: Vec<usize> = scene.poses.iter().map(|p| p.detection_count()).collect();
    (0..review.cameras.len())
        .filter(|&c| !review.offset_set_by_hand(c))
        .filter_map(|c| {
            let offset = review.timeline.offsets[c]?;
            let confidence = review.sync_status[c].0?;
            if confidence >= 1.0 {
                return None; // the reference
            }
            let c01 = confidence.clamp(1e-6, 1.0 - 1e-6);
            let evidence = [(c01 / (1.0 - c01)).ln(), 0.0, 0.0];
            let name = review.cameras[c].clone();
            Some(Decision {
                id: format!("sync:{name}"),
                kind: Kind::Sync,
                question: format!("is {name} at offset {offset:.1} frames? (sync: confidence {confidence:.2})"),
                subject: Vec::new(),
                candidate: None,
                person: None,
                camera: Some(name),
                joined: true,
                p_wrong: calibration::SYNC.p_wrong(&evidence),
                evidence,
                impact: detections[c],
                frame: None,
                alternatives: Vec::new(),
                raised_by_edit: false,
            })
        })
        .collect()
}

/// The edit that records `answer` to `d`, checked against the log: refused when it contradicts an
/// earlier edit or touches a locked person (the message names both).
pub fn edit_for(review: &Review, d: &Decision, answer: Answer) -> Result<Edit, EditError> {
    let refuse = |m: String| Err(EditError::Refused(m));
    if d.kind == Kind::Sync {
        let camera = d.camera.as_deref().unwrap_or_default();
        let c = review
            .cameras
            .iter()
            .position(|n| n == camera)
            .ok_or_else(|| EditError::Refused(format!("{}: there is no camera {camera}", d.id)))?;
        let offset = match answer {
            Answer::Accept => review.timeline.offsets[c],
            Answer::Reject => None,
        };
        return Ok(Edit::Answer {
            decision: d.id.clone(),
            kind: d.kind.name().into(),
            p_wrong: d.p_wrong,
            wrong: answer == Answer::Reject,
            edit: Box::new(review.offset_edit(c, offset)?),
        });
    }
    let (Some(candidate), Some(first)) = (d.candidate.as_ref(), d.subject.first()) else {
        return refuse(format!("{}: names no tracklets", d.id));
    };
    let (Some(kc), Some(ks)) = (review.tracklet_index(candidate), review.tracklet_index(first)) else {
        return refuse(format!("{}: its tracklets are not in this run (re-list the queue)", d.id));
    };
    let state = review.association();
    for &k in &[kc, ks] {
        let p = state.tracklet_person[k];
        if p >= 0 && state.locked.contains(&p) {
            let name = state.names.get(&p).cloned().unwrap_or_else(|| format!("person {p}"));
            return refuse(format!("{}: {} is locked (unlock them first to answer this)", d.id, name));
        }
    }
    let edit = match (d.kind, answer, d.joined) {
        (Kind::Reentry | Kind::Pair, Answer::Accept, _) => Edit::Merge { a: candidate.clone(), b: first.clone() },
        (Kind::Reentry, Answer::Reject, true) => {
            Edit::Split { person: candidate.clone(), tracklets: d.subject.clone() }
        }
        (_, Answer::Accept, _) => Edit::Assign { tracklet: first.clone(), person: candidate.clone() },
        (_, Answer::Reject, _) => Edit::Apart { a: candidate.clone(), b: first.clone() },
    };
    // an earlier edit that says the opposite
    let log = review.edit_log();
    let settled = Settled::new(review, &constraints(log));
    let contradicts = match answer {
        Answer::Accept => settled.kept_apart(kc, ks),
        Answer::Reject => settled.same(kc, ks),
    };
    let edit = Edit::Answer {
        decision: d.id.clone(),
        kind: d.kind.name().into(),
        p_wrong: d.p_wrong,
        wrong: (answer == Answer::Accept) != d.joined,
        edit: Box::new(edit),
    };
    if contradicts {
        let earlier = effective(log)
            .into_iter()
            .rev()
            .find(|e| {
                let c = constraints(std::slice::from_ref(e));
                let pairs = if answer == Answer::Accept { &c.cannot } else { &c.must };
                let look = |r: &TrackletRef| review.tracklet_index(r);
                pairs.iter().any(|(x, y)| match (look(x), look(y)) {
                    (Some(x), Some(y)) => {
                        (settled.same(x, kc) && settled.same(y, ks)) || (settled.same(x, ks) && settled.same(y, kc))
                    }
                    _ => false,
                }) || c.locked.iter().any(|(_, g)| g.contains(candidate) || g.contains(first))
            })
            .map(|e| serde_json::to_string(&e).expect("edits serialise"))
            .unwrap_or_else(|| "the edits before it".into());
        let said = if answer == Answer::Accept { "accept" } else { "reject" };
        return refuse(format!("{}: {said} contradicts an earlier edit, {earlier}; undo that first", d.id));
    }
    Ok(edit)
}

/// `decisions.jsonl`'s text: one decision per line.
pub fn to_jsonl(decisions: &[Decision]) -> String {
    decisions.iter().map(|d| serde_json::to_string(d).expect("decisions serialise") + "\n").collect()
}

/// Reads `decisions.jsonl`; a line that is not a decision is an error naming it.
pub fn read_decisions(path: &std::path::Path) -> crate::io::error::Result<Vec<Decision>> {
    let text = crate::io::error::read_text(path)?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| {
            serde_json::from_str(l).map_err(|e| {
                crate::io::error::FormatError::at(path, format!("line {}", i + 1), format!("not a decision: {e}"))
            })
        })
        .collect()
}

/// Re-identification's report of the last clustering (`reentries.json`), if it wrote one.
pub fn read_reentries(out: &std::path::Path) -> crate::io::error::Result<Option<reentry::Report>> {
    crate::io::error::read_json_if_exists(&out.join("reentries.json"))
}

#[cfg(test)]
mod tests;
