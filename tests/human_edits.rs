//! The edit log replayed by clustering: a re-run keeps every human decision, undo restores.

use std::collections::HashMap;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::channel;
use std::sync::Arc;
use troupe::cluster::edits::{append_edit, Edit, TrackletRef, EDIT_LOG};
use troupe::io::truth_csv::{read_identities, read_tracklets};
use troupe::pipeline::{run, Params, Stage};
use troupe::synth::{generate, write_scene, SynthParams};

fn cluster(s: &troupe::scene::Scene, out: &std::path::Path) -> HashMap<(usize, usize, usize), i64> {
    let (tx, _rx) = channel();
    run(s, out, &[Stage::Cluster], &Params::default(), &tx, Arc::new(AtomicBool::new(false))).unwrap();
    let names: Vec<String> = s.cameras.iter().map(|c| c.name.clone()).collect();
    read_identities(&out.join("identities.csv"), &names)
        .unwrap()
        .into_iter()
        .map(|r| ((r.camera, r.frame, r.detection), r.person))
        .collect()
}

#[test]
fn merge_split_spurious_lock_and_undo() {
    let dir = tempfile::tempdir().unwrap();
    write_scene(
        &generate(&SynthParams { seed: 51, people: 5, bystanders: 1, cameras: 3, frames: 90, ..Default::default() }),
        dir.path(),
    )
    .unwrap();
    let s = troupe::ingest::open_scene(dir.path()).unwrap();
    let out = dir.path().join("troupe");
    let before = cluster(&s, &out);
    let names: Vec<String> = s.cameras.iter().map(|c| c.name.clone()).collect();
    let tracklets = read_tracklets(&out.join("tracklets.csv"), &names).unwrap();
    let person_of = |ids: &HashMap<(usize, usize, usize), i64>, t: &troupe::io::truth_csv::Tracklet| {
        ids[&(t.camera, t.members[0].0, t.members[0].1)]
    };
    let anchor = |t: &troupe::io::truth_csv::Tracklet| TrackletRef { camera: names[t.camera].clone(), tracklet: t.id };
    // a long tracklet of a person seen elsewhere too, and another tracklet of that person
    let mut by_len: Vec<&troupe::io::truth_csv::Tracklet> = tracklets.iter().collect();
    by_len.sort_by_key(|t| std::cmp::Reverse(t.members.len()));
    let a = *by_len.iter().find(|t| person_of(&before, t) >= 0).unwrap();
    let c = *by_len.iter().find(|t| person_of(&before, t) == person_of(&before, a) && t.camera != a.camera).unwrap();
    let b =
        *by_len.iter().find(|t| person_of(&before, t) >= 0 && person_of(&before, t) != person_of(&before, a)).unwrap();
    let log = out.join(EDIT_LOG);

    append_edit(&log, &Edit::Split { person: anchor(c), tracklets: vec![anchor(a)] }).unwrap();
    let split = cluster(&s, &out);
    assert_ne!(person_of(&split, a), person_of(&split, c), "the split holds after a re-run");
    append_edit(&log, &Edit::Merge { a: anchor(a), b: anchor(c) }).unwrap();
    let merged = cluster(&s, &out);
    assert_eq!(person_of(&merged, a), person_of(&merged, c), "a later merge overrides the split");

    append_edit(&log, &Edit::Undo).unwrap();
    append_edit(&log, &Edit::Undo).unwrap();
    assert_eq!(cluster(&s, &out), before, "undo restores the clustering exactly");

    append_edit(&log, &Edit::Spurious { tracklet: anchor(b) }).unwrap();
    let edited = cluster(&s, &out);
    assert_eq!(person_of(&edited, b), -1);

    // lock a person under id 42: their detections keep that id on every re-run
    let p = person_of(&edited, a);
    let group: Vec<TrackletRef> = tracklets.iter().filter(|t| person_of(&edited, t) == p).map(anchor).collect();
    append_edit(&log, &Edit::Lock { person: group[0].clone(), id: 42, tracklets: group.clone() }).unwrap();
    let locked = cluster(&s, &out);
    for g in &group {
        let t = tracklets.iter().find(|t| names[t.camera] == g.camera && t.id == g.tracklet).unwrap();
        assert_eq!(person_of(&locked, t), 42);
    }
    assert_eq!(cluster(&s, &out), locked, "re-running with the same log changes nothing");
}
