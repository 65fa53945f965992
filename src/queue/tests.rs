use super::*;
use crate::io::truth_csv::IdentityRow;
use crate::review::tests::fixture;

#[test]
fn the_true_association_is_not_doubted_and_a_left_out_tracklet_is_placed_with_its_person() {
    let (_d, scene, tracklets, truth) = fixture();
    let review = Review::new(&scene, tracklets.clone(), &truth, None).unwrap();
    let q = build(&scene, &review, None, None);
    let members: Vec<&Decision> = q.iter().filter(|d| d.kind == Kind::Member).collect();
    assert_eq!(members.len(), tracklets.len(), "every tracklet of a person of several is asked about");
    let doubted = members.iter().filter(|d| d.p_wrong > 0.5).count();
    assert!(doubted * 10 <= members.len(), "{doubted} of {} right decisions doubted", members.len());
    // one tracklet left to nobody: the queue asks whether it is its true person, and thinks so
    let k = 3;
    let t = &tracklets[k];
    let rows: Vec<IdentityRow> = truth
        .iter()
        .map(|r| IdentityRow {
            person: if r.camera == t.camera && t.members.contains(&(r.frame, r.detection)) { -1 } else { r.person },
            ..*r
        })
        .collect();
    let review = Review::new(&scene, tracklets.clone(), &rows, None).unwrap();
    let q = build(&scene, &review, None, None);
    let d = q.iter().find(|d| d.kind == Kind::Unassigned && d.subject == vec![review.tracklet_ref(k)]).unwrap();
    let (f, det) = t.members[0];
    let own = truth.iter().find(|r| (r.camera, r.frame, r.detection) == (t.camera, f, det)).unwrap().person;
    assert_eq!(d.person, Some(own), "{d:?}");
    assert!(!d.joined && d.p_wrong > 0.5, "leaving it out is probably wrong: {d:?}");
    // accepting it puts it there; the answer settles the question
    let mut review = review;
    let e = edit_for(&review, d, Answer::Accept).unwrap();
    assert!(matches!(e.inner(), Edit::Assign { .. }), "{e:?}");
    review.apply(e).unwrap();
    assert_eq!(review.association().tracklet_person[k], own);
    assert!(!build(&scene, &review, None, None).iter().any(
        |x| x.subject.first() == Some(&review.tracklet_ref(k)) && matches!(x.kind, Kind::Member | Kind::Unassigned)
    ));
}

#[test]
fn each_kind_of_answer_is_the_edit_it_says() {
    let (_d, scene, tracklets, truth) = fixture();
    let review = Review::new(&scene, tracklets.clone(), &truth, None).unwrap();
    let (a, b) = (review.tracklet_ref(0), review.tracklet_ref(1));
    let d = |kind, joined| Decision {
        id: "x".into(),
        kind,
        question: String::new(),
        subject: vec![b.clone()],
        candidate: Some(a.clone()),
        person: None,
        camera: None,
        joined,
        p_wrong: 0.5,
        evidence: [0.0; 3],
        impact: 1,
        frame: None,
        alternatives: Vec::new(),
        raised_by_edit: false,
    };
    let edit = |kind, joined, answer| edit_for(&review, &d(kind, joined), answer).unwrap().inner().clone();
    assert!(matches!(edit(Kind::Reentry, true, Answer::Reject), Edit::Split { .. }), "a join across a gap undone");
    assert!(matches!(edit(Kind::Reentry, false, Answer::Reject), Edit::Apart { .. }));
    assert!(matches!(edit(Kind::Pair, false, Answer::Accept), Edit::Merge { .. }));
    assert!(matches!(edit(Kind::Member, true, Answer::Reject), Edit::Apart { .. }));
    assert!(matches!(edit(Kind::Conflict, true, Answer::Accept), Edit::Assign { .. }));
    // a decision that names tracklets this run does not have
    let mut gone = d(Kind::Member, true);
    gone.subject = vec![TrackletRef { camera: "cam01".into(), tracklet: 999 }];
    assert!(edit_for(&review, &gone, Answer::Accept).unwrap_err().to_string().contains("re-list"));
}

#[test]
fn answers_teach_the_queue_how_often_its_kind_is_wrong() {
    let (_d, scene, tracklets, truth) = fixture();
    let mut review = Review::new(&scene, tracklets.clone(), &truth, None).unwrap();
    let before = build(&scene, &review, None, None);
    let member = |q: &[Decision]| q.iter().filter(|d| d.kind == Kind::Member).map(|d| d.p_wrong).sum::<f64>();
    // three answers that each say a doubted member decision was right
    for _ in 0..3 {
        let q = build(&scene, &review, None, None);
        let d = q.iter().find(|d| d.kind == Kind::Member).unwrap();
        let e = edit_for(&review, d, Answer::Accept).unwrap();
        assert!(matches!(e, Edit::Answer { wrong: false, .. }));
        review.apply(e).unwrap();
    }
    let after = build(&scene, &review, None, None);
    let n = |q: &[Decision]| q.iter().filter(|d| d.kind == Kind::Member).count() as f64;
    assert!(member(&after) / n(&after) < member(&before) / n(&before), "right answers lower the kind's doubt");
}
