//! The review queue: decisions with a calibrated doubt, answers as edits, a human merge that wins
//! over mutual exclusion, and a scene that remembers how it was run.

use std::process::Command;
use troupe::cluster::edits::{read_edit_log, Edit, EDIT_LOG};
use troupe::queue::{self, Answer, Kind};
use troupe::review::open_review;

fn troupe(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_troupe")).args(args).output().expect("the binary runs")
}

fn ok(o: &std::process::Output) -> String {
    assert!(o.status.success(), "{}\n{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).to_string()
}

/// A JSON-only scene run through the pipeline (no reconstruction: the queue is about clustering).
fn scene(people: usize, frames: usize, seed: u64) -> tempfile::TempDir {
    let dir = tempfile::tempdir().unwrap();
    let s = dir.path().to_str().unwrap();
    let (people, frames, seed) = (people.to_string(), frames.to_string(), seed.to_string());
    ok(&troupe(&[
        "synth",
        s,
        "--force",
        "--people",
        &people,
        "--bystanders",
        "1",
        "--cams",
        "4",
        "--frames",
        &frames,
        "--max-offset",
        "10",
        "--seed",
        &seed,
    ]));
    ok(&troupe(&["run", s, "--stages", "cluster"]));
    dir
}

#[test]
fn a_wrong_assignment_tops_the_queue_and_rejecting_it_takes_it_out() {
    let dir = scene(5, 240, 31);
    let out = dir.path().join("troupe");
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (mut review, _) = open_review(&scene, &out).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth = troupe::io::truth_csv::read_identities(&dir.path().join("gt/identities.csv"), &names).unwrap();
    let truth_of = |c: usize, f: usize, d: usize| {
        truth.iter().find(|r| (r.camera, r.frame, r.detection) == (c, f, d)).map_or(-1, |r| r.person)
    };
    // the pipeline's own queue: decisions with a doubt, written by the cluster stage
    let written = queue::read_decisions(&out.join(queue::DECISIONS)).unwrap();
    assert!(!written.is_empty());
    assert!(written.iter().all(|d| (0.0..=1.0).contains(&d.p_wrong)));
    assert!(written.windows(2).all(|w| w[0].raised_by_edit >= w[1].raised_by_edit));
    // a long tracklet moved by hand into someone who stands elsewhere
    let people = review.people();
    let (a, b) = (&people[0], &people[1]);
    let &k = a
        .tracklets
        .iter()
        .filter(|&&k| review.tracklets[k].camera == review.tracklets[b.tracklets[0]].camera)
        .max_by_key(|&&k| review.tracklets[k].members.len())
        .unwrap();
    let moved = review.tracklet_ref(k);
    let t = review.tracklets[k].clone();
    assert!(t.members.len() >= 20, "a long tracklet: {}", t.members.len());
    let (f, det) = t.members[t.members.len() / 2];
    let first_of_b = &review.tracklets[b.tracklets[0]];
    let (fb, db) = first_of_b.members[0];
    assert_ne!(truth_of(t.camera, f, det), truth_of(first_of_b.camera, fb, db), "the premise: two people");
    // (straight into the association, as an automatic mistake would be, not as a constraint)
    let mut rows = review.identities();
    for r in rows.iter_mut() {
        if r.camera == t.camera && t.members.contains(&(r.frame, r.detection)) {
            r.person = b.id;
        }
    }
    review.set_identities(&rows);
    let decisions = queue::build(&scene_on_sync(&scene, &review), &review, None, None);
    let at = decisions
        .iter()
        .position(|d| d.kind == Kind::Member && d.subject == vec![moved.clone()])
        .expect("the moved tracklet is asked about");
    let d = &decisions[at];
    assert!(d.p_wrong > 0.5, "a tracklet 1 m+ from its person is doubtful: {d:?}");
    assert!(at < 10, "and near the top of the queue: {at} ({:?})", &decisions[..at.min(12)]);
    let before = d.urgency();
    assert!(decisions.iter().filter(|x| x.kind == Kind::Member).all(|x| x.urgency() <= before || x.impact > d.impact));
    // rejecting it: an "apart" edit on disk; the tracklet leaves that person
    let edit = queue::edit_for(&review, d, Answer::Reject).unwrap();
    assert!(matches!(edit.inner(), Edit::Apart { .. }), "{edit:?}");
    assert!(matches!(edit, Edit::Answer { wrong: true, .. }), "the answer says the pipeline was wrong: {edit:?}");
    review.apply(edit).unwrap();
    assert_eq!(review.association().tracklet_person[k], -1);
    let again = queue::build(&scene_on_sync(&scene, &review), &review, None, None);
    assert!(!again.iter().any(|x| x.id == d.id && x.kind == Kind::Member), "answered: out of the queue");
    // the same question answered the other way contradicts the log: refused, naming the earlier edit
    let e = queue::edit_for(&review, d, Answer::Accept).unwrap_err().to_string();
    assert!(e.contains("apart") && e.contains(&moved.camera), "{e}");
}

/// The scene on the offsets the review shows (sync's).
fn scene_on_sync(scene: &troupe::scene::Scene, review: &troupe::review::Review) -> troupe::scene::Scene {
    let mut s = scene.clone();
    s.timeline = review.timeline.clone();
    s
}

#[test]
fn review_lists_and_answers_headless_and_refuses_what_contradicts_a_lock() {
    let dir = scene(4, 200, 7);
    let s = dir.path().to_str().unwrap();
    let list = ok(&troupe(&["review", s, "--json", "--top", "5"]));
    let first: queue::Decision = serde_json::from_str(list.lines().next().expect("a decision")).unwrap();
    let table = ok(&troupe(&["review", s, "--list", "--top", "3"]));
    assert!(table.contains(&first.id), "{table}");
    // an answer is an edit in the log
    let said = ok(&troupe(&["review", s, "--answer", &first.id, "accept"]));
    assert!(said.contains("recorded"), "{said}");
    let log = read_edit_log(&dir.path().join("troupe").join(EDIT_LOG)).unwrap();
    assert_eq!(log.len(), 1);
    // the answered decision left the queue
    let list = ok(&troupe(&["review", s, "--json", "--top", "1000"]));
    assert!(!list.lines().any(|l| l.contains(&format!("\"id\":\"{}\"", first.id))), "{}", first.id);
    // a person locked: answers about them are refused, naming the person; the log keeps the lock only
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (mut review, _) = open_review(&scene, &dir.path().join("troupe")).unwrap();
    let next: Vec<queue::Decision> = list.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let d = next.iter().find(|d| d.person.is_some() && d.kind == Kind::Member).expect("a decision about a person");
    review.set_locked(d.person.unwrap(), true).unwrap();
    let e = queue::edit_for(&review, d, Answer::Reject).unwrap_err().to_string();
    assert!(e.contains("locked") && e.contains(&d.id), "{e}");
    assert_eq!(read_edit_log(&dir.path().join("troupe").join(EDIT_LOG)).unwrap().len(), 2, "the answer, the lock");
    // and the queue no longer asks about them
    let list = ok(&troupe(&["review", s, "--json", "--top", "100000"]));
    assert!(!list.lines().any(|l| l.contains(&format!("\"id\":\"{}\"", d.id))));
    let o = troupe(&["review", s, "--answer", "member:cam09/1", "accept"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no such decision"));
}

#[test]
fn a_human_merge_of_two_people_seen_at_once_stands_and_asks_which_is_who() {
    let dir = scene(4, 200, 11);
    let s = dir.path().to_str().unwrap();
    let out = dir.path().join("troupe");
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (mut review, _) = open_review(&scene, &out).unwrap();
    // two people one camera sees at the same time
    let people = review.people();
    let (a, b) = (people[0].id, people[1].id);
    review.merge(a, b).unwrap();
    ok(&troupe(&["run", s, "--stages", "cluster"]));
    let (review, _) = open_review(&scene, &out).unwrap();
    let pa = people[0].anchor.clone();
    let pb = people[1].anchor.clone();
    let k = |r: &troupe::cluster::edits::TrackletRef| {
        (0..review.tracklets.len()).find(|&k| review.tracklet_ref(k) == *r).unwrap()
    };
    let (ka, kb) = (k(&pa), k(&pb));
    assert_eq!(
        review.association().tracklet_person[ka],
        review.association().tracklet_person[kb],
        "re-clustering keeps the human merge"
    );
    // and the queue asks first about the detections one camera now sees twice
    let d = queue::read_decisions(&out.join(queue::DECISIONS)).unwrap();
    assert_eq!(d[0].kind, Kind::Conflict, "{:?}", &d[..3]);
    assert!(d[0].raised_by_edit && d[0].question.contains("someone else"), "{:?}", d[0]);
}

#[test]
fn the_scene_remembers_how_it_was_run() {
    let dir = scene(3, 120, 5);
    let s = dir.path().to_str().unwrap();
    ok(&troupe(&["run", s, "--stages", "cluster", "--cluster", "geometry"]));
    let o = troupe::pipeline::read_run_options(&dir.path().join("troupe")).unwrap().unwrap();
    assert_eq!(o.cluster, troupe::cluster::Method::Geometry);
    // the window opens with them: nothing it shows is stale for want of the options
    let loaded = troupe::gui::load(dir.path()).unwrap();
    assert_eq!(loaded.params.cluster.method, troupe::cluster::Method::Geometry);
    // a later run without the flag keeps them (and says so); --defaults forgets them
    let again = troupe(&["run", s, "--stages", "cluster"]);
    assert!(
        String::from_utf8_lossy(&again.stderr).contains("as last run"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(String::from_utf8_lossy(&again.stderr).contains("cluster up to date"));
    ok(&troupe(&["run", s, "--stages", "cluster", "--defaults"]));
    let o = troupe::pipeline::read_run_options(&dir.path().join("troupe")).unwrap().unwrap();
    assert_eq!(o.cluster, troupe::cluster::Method::Auto);
}
