use super::*;
use crate::io::truth_csv::read_identities;

/// A small synthetic scene; tracklets = each true person's detections per camera, cut in two
/// halves (so a person has several tracklets per camera, as after real tracking). (Also the
/// review queue's tests' scene.)
pub(crate) fn fixture() -> (tempfile::TempDir, Scene, Vec<Tracklet>, Vec<IdentityRow>) {
    let dir = tempfile::tempdir().unwrap();
    let p = crate::synth::SynthParams { people: 3, bystanders: 0, cameras: 3, frames: 40, ..Default::default() };
    crate::synth::write_scene(&crate::synth::generate(&p), dir.path()).unwrap();
    let scene = crate::ingest::open_scene(dir.path()).unwrap();
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let truth = read_identities(&dir.path().join("gt/identities.csv"), &names).unwrap();
    let mut runs: BTreeMap<(usize, i64), Vec<(usize, usize)>> = BTreeMap::new();
    for r in truth.iter().filter(|r| r.person >= 0) {
        runs.entry((r.camera, r.person)).or_default().push((r.frame, r.detection));
    }
    let mut tracklets = Vec::new();
    for ((camera, _), mut members) in runs {
        members.sort();
        let half = members.len() / 2;
        for part in [members[..half].to_vec(), members[half..].to_vec()] {
            let id = tracklets.iter().filter(|t: &&Tracklet| t.camera == camera).count();
            tracklets.push(Tracklet { camera, id, members: part });
        }
    }
    (dir, scene, tracklets, truth)
}

fn open(scene: &Scene, tracklets: &[Tracklet], ids: &[IdentityRow], out: &Path) -> Review {
    Review::new(scene, tracklets.to_vec(), ids, Some(out)).unwrap()
}

#[test]
fn the_clustering_answer_is_what_an_unedited_review_shows() {
    let (dir, scene, tracklets, truth) = fixture();
    let r = open(&scene, &tracklets, &truth, dir.path());
    assert_eq!(r.identities(), truth);
    let people = r.people();
    assert_eq!(people.len(), 3);
    assert!(people.iter().all(|p| p.cameras.len() == 3 && p.tracklets.len() == 6 && !p.locked));
    assert_eq!(people.iter().map(|p| p.detections).sum::<usize>(), truth.iter().filter(|r| r.person >= 0).count());
}

#[test]
fn undo_of_a_merge_restores_both_people_exactly_and_redo_merges_again() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    let before = (r.people(), r.identities(), r.association().clone());
    r.merge(0, 2).unwrap();
    let merged = r.people();
    assert_eq!(merged.len(), 2);
    let joined = merged.iter().find(|p| p.id == 0).unwrap();
    assert_eq!(joined.detections, before.0[0].detections + before.0[2].detections);
    assert!(r.identities().iter().all(|x| x.person != 2));
    r.undo().unwrap();
    assert_eq!((r.people(), r.identities(), r.association().clone()), before);
    assert!(!r.can_undo() && r.can_redo());
    r.redo().unwrap();
    assert_eq!(r.people(), merged);
}

#[test]
fn replaying_the_log_on_disk_rebuilds_the_same_identities() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    r.merge(1, 2).unwrap();
    r.rename(1, "Alice").unwrap();
    let t = r.people()[0].tracklets[3];
    r.assign(t, 1).unwrap();
    r.mark_spurious(r.people()[0].tracklets[0]).unwrap();
    r.mark_detection_spurious(0, 5, 0).unwrap();
    r.undo().unwrap();
    r.mark_detection_spurious(1, 7, 0).unwrap();
    let again = open(&scene, &tracklets, &truth, dir.path());
    assert_eq!(again.edit_log(), r.edit_log());
    assert_eq!(again.identities(), r.identities());
    assert_eq!(again.people(), r.people());
    assert_eq!(again.people().iter().find(|p| p.id == 1).unwrap().name, "Alice");
    // the undone spurious detection stands undone, the later one stands
    assert_ne!(again.person_of(0, 5, 0), -1);
    assert_eq!(again.person_of(1, 7, 0), -1);
}

#[test]
fn split_at_the_playhead_makes_a_new_person_of_the_later_tracklets() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    let offsets = crate::io::truth_csv::read_offsets(&dir.path().join("gt/offsets.json")).unwrap();
    let synced = scene.cameras.iter().map(|cam| offsets[&cam.name]).collect();
    r.set_sync(synced, vec![(None, None); scene.cameras.len()]);
    let p = r.people()[0].clone();
    let starts: Vec<f64> = p.tracklets.iter().map(|&k| r.tracklet_start(k).unwrap()).collect();
    let at = starts.iter().cloned().fold(f64::MIN, f64::max);
    r.split_at(p.id, at).unwrap();
    let people = r.people();
    assert_eq!(people.len(), 4);
    let new = people.iter().find(|q| q.id == 3).unwrap();
    assert!(new.tracklets.iter().all(|&k| r.tracklet_start(k).unwrap() >= at));
    let old = people.iter().find(|q| q.id == p.id).unwrap();
    assert_eq!(old.tracklets.len() + new.tracklets.len(), p.tracklets.len());
    assert!(matches!(r.split_at(p.id, -1.0), Err(EditError::Refused(_))));
    r.undo().unwrap();
    assert_eq!(r.people()[0], p);
}

#[test]
fn a_locked_person_refuses_edits_until_unlocked() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    r.set_locked(0, true).unwrap();
    assert!(r.people()[0].locked);
    let e = r.merge(1, 0).unwrap_err();
    assert!(e.to_string().contains("locked"), "{e}");
    assert!(r.mark_spurious(r.people()[0].tracklets[0]).is_err());
    let log_len = r.edit_log().len();
    assert_eq!(log_len, 1, "a refused edit is not logged");
    r.set_locked(0, false).unwrap();
    r.merge(1, 0).unwrap();
    assert_eq!(r.people().len(), 2);
}

#[test]
fn a_new_person_from_one_tracklet_and_an_unwritable_log_loses_nothing() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    let k = r.people()[1].tracklets[2];
    r.assign_new(k).unwrap();
    assert_eq!(r.people().len(), 4);
    assert_eq!(r.people().iter().find(|p| p.id == 3).unwrap().tracklets, vec![k]);
    // the log cannot be written: the edit is refused and nothing changes
    let bad = dir.path().join("a-file");
    std::fs::write(&bad, "not a folder").unwrap();
    let mut q = Review::new(&scene, tracklets.clone(), &truth, Some(&bad)).unwrap();
    let before = q.people();
    assert!(matches!(q.merge(0, 1), Err(EditError::Log { .. })));
    assert_eq!(q.people(), before);
}

#[test]
fn exports_write_the_edited_association() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    r.merge(0, 1).unwrap();
    let csv = dir.path().join("export/identities.csv");
    std::fs::create_dir_all(csv.parent().unwrap()).unwrap();
    export_identities(&r, &csv).unwrap();
    let back = read_identities(&csv, &r.cameras).unwrap();
    assert_eq!(back, r.identities());
    let files = export_mot(&r, &scene, &dir.path().join("export/mot")).unwrap();
    assert_eq!(files.len(), 3);
    let text = std::fs::read_to_string(&files[0]).unwrap();
    let ids: BTreeSet<&str> = text.lines().map(|l| l.split(',').nth(1).unwrap()).collect();
    assert_eq!(ids, BTreeSet::from(["1", "3"]), "person 1 merged into person 0 (MOT id 1)");
    let log = dir.path().join("export/edits.jsonl");
    export_edit_log(&r, &log).unwrap();
    assert_eq!(read_edit_log(&log).unwrap(), r.edit_log());
}

#[test]
fn a_selection_assigned_or_split_at_once_is_one_undo_step() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    let before = r.people();
    let picked: Vec<usize> = vec![before[1].tracklets[0], before[2].tracklets[1], before[2].tracklets[4]];
    r.assign_many(&picked, 0).unwrap();
    assert_eq!(r.edit_log().len(), 1, "one batch edit");
    assert!(picked.iter().all(|&k| r.association().tracklet_person[k] == 0));
    r.undo().unwrap();
    assert_eq!(r.people(), before);
    r.split_off(&picked).unwrap();
    let new = r.people().into_iter().find(|p| p.id == 3).unwrap();
    assert_eq!(new.tracklets.len(), 3);
    r.undo().unwrap();
    assert_eq!(r.people(), before);
    r.redo().unwrap();
    // replayed from disk, the batch stands as one edit
    let again = open(&scene, &tracklets, &truth, dir.path());
    assert_eq!(again.people(), r.people());
    let c = crate::cluster::edits::constraints(again.edit_log());
    assert_eq!(c.cannot.len(), 3, "each split tracklet cannot be with its old person");
}

#[test]
fn a_camera_nudged_by_hand_moves_on_the_timeline_and_stays_moved_when_reopened() {
    let (dir, scene, tracklets, truth) = fixture();
    let mut r = open(&scene, &tracklets, &truth, dir.path());
    r.set_sync(
        vec![Some(0.0), Some(12.0), None],
        vec![(Some(1.0), None), (Some(0.95), None), (None, Some("x".into()))],
    );
    r.nudge_offset(1, -1.0).unwrap();
    r.nudge_offset(1, -1.0).unwrap();
    assert_eq!(r.timeline.offsets[1], Some(10.0));
    assert!(r.offset_set_by_hand(1) && !r.offset_set_by_hand(0));
    // the unsynchronised camera placed by hand, then the offset cleared again
    r.set_offset(2, Some(-4.0)).unwrap();
    assert_eq!(r.timeline.offsets[2], Some(-4.0));
    r.set_offset(0, None).unwrap();
    assert_eq!(r.timeline.offsets[0], None);
    // a new sync result moves the cameras nobody touched; the hand-set ones stay, relative to
    // their reference
    r.set_sync(vec![Some(0.0), Some(30.0), Some(7.0)], vec![(None, None); 3]);
    assert_eq!(r.timeline.offsets[1], Some(10.0));
    let again = open(&scene, &tracklets, &truth, dir.path());
    let log = crate::cluster::edits::hand_offsets(again.edit_log());
    assert_eq!(log["cam02"], ("cam01".to_string(), Some(10.0)));
    r.undo().unwrap();
    assert_eq!(r.timeline.offsets[0], Some(0.0), "undo gives sync's offset back");
}

/// The clustering split a tracklet (a tracker's swap): its later part is another person. The
/// review shows each detection as the clustering said, counts it for that person, and after an
/// edit that merges that person into a third, the part follows them.
#[test]
fn a_tracklet_the_clustering_split_shows_each_part_as_its_person() {
    let (dir, scene, tracklets, truth) = fixture();
    // tracklet 0's last three detections clustered as person 2 (whose it is not: a made-up split)
    let t = &tracklets[0];
    let owner = truth
        .iter()
        .find(|r| (r.camera, r.frame, r.detection) == (t.camera, t.members[0].0, t.members[0].1))
        .unwrap()
        .person;
    let other = (0..3).find(|&p| p != owner).unwrap();
    let moved: Vec<(usize, usize)> = t.members[t.members.len() - 3..].to_vec();
    let ids: Vec<IdentityRow> = truth
        .iter()
        .map(|r| {
            let in_part = r.camera == t.camera && moved.contains(&(r.frame, r.detection));
            IdentityRow { person: if in_part { other } else { r.person }, ..*r }
        })
        .collect();
    let mut r = open(&scene, &tracklets, &ids, dir.path());
    assert_eq!(r.identities(), ids, "each detection as the clustering said");
    let count = |r: &Review, p: i64| r.people().iter().find(|x| x.id == p).map_or(0, |x| x.detections);
    let of = |p: i64| ids.iter().filter(|x| x.person == p).count();
    assert_eq!((count(&r, owner), count(&r, other)), (of(owner), of(other)));
    let third = (0..3).find(|&p| p != owner && p != other).unwrap();
    r.merge(third, other).unwrap();
    let (c, (f, d)) = (t.camera, moved[0]);
    assert_eq!(r.person_of(c, f, d), third, "the split part follows its person into the merge");
    assert_eq!(r.person_of(c, t.members[0].0, t.members[0].1), owner, "the rest of the tracklet stays");
}
