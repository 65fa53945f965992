use super::*;
use crate::cluster::test_scene::seen;

#[test]
fn runs_and_shared_frames() {
    let a = runs_of(&mut vec![5, 1, 2, 3, 7, 8]);
    assert_eq!(a, vec![(1, 3), (5, 5), (7, 8)]);
    assert_eq!(shared_frames(&a, &[(2, 7)]), 4);
    let b = runs_of(&mut vec![0, 1, 3, 4, 5, 8, 9, 10]);
    assert_eq!(b, vec![(0, 1), (3, 5), (8, 10)]);
    // (1,3)∩(0,1) = 1, (1,3)∩(3,5) = 1, (5,5)∩(3,5) = 1, (7,8)∩(8,10) = 1
    assert_eq!(shared_frames(&a, &b), 4);
    assert_eq!(shared_frames(&b, &a), 4);
    assert_eq!(shared_frames(&a, &[]), 0);
    assert_eq!(shared_frames(&[(0, 100)], &b), 8);
}

#[test]
fn a_shape_distance_is_in_standard_errors_and_needs_three_bones() {
    let e = |v: f64| Some(Estimate { value: v, se: 0.003 });
    let a = vec![e(0.40), e(0.45), e(0.30), None];
    let b = vec![e(0.40), e(0.45), e(0.30 + 0.003 * 2f64.sqrt() * 3.0), e(0.1)];
    let d = shape_distance(&a, &b, &[0.0; 4]).unwrap();
    assert!((d - 3f64.sqrt()).abs() < 1e-9, "{d}");
    // a systematic floor shrinks it
    assert!(shape_distance(&a, &b, &[0.01; 4]).unwrap() < 0.7);
    assert!(shape_distance(&a[..2], &b[..2], &[0.0; 2]).is_none());
}

/// A shape's evidence is bounded by how well it was measured: the same values measured to a
/// millimetre say "one person" strongly, measured to ten centimetres hardly at all, and precise
/// values far apart say "two people".
#[test]
fn the_evidence_of_two_shapes_is_bounded_by_their_precision() {
    let spread = [Some(0.025); 6];
    let floor = [0.0; 6];
    let shape = |se: f64, shift: f64| -> Vec<Option<Estimate>> {
        [0.37, 0.21, 0.33, 0.30, 0.46, 0.46].iter().map(|&v| Some(Estimate { value: v + shift, se })).collect()
    };
    let precise = precision_llr(&shape(0.001, 0.0), &shape(0.001, 0.0), &floor, &spread).unwrap();
    let rough = precision_llr(&shape(0.1, 0.0), &shape(0.1, 0.0), &floor, &spread).unwrap();
    assert!(precise > 10.0, "{precise}");
    assert!((0.0..0.5).contains(&rough), "{rough}");
    // a little rougher is a little less
    let middling = precision_llr(&shape(0.005, 0.0), &shape(0.005, 0.0), &floor, &spread).unwrap();
    assert!(rough < middling && middling < precise, "{rough} {middling} {precise}");
    // precise bones 4 standard errors apart each: two people
    let apart = precision_llr(&shape(0.001, 0.0), &shape(0.001, 0.004 * 2f64.sqrt()), &floor, &spread).unwrap();
    assert!(apart < -10.0, "{apart}");
    // everyone alike (no spread): shape cannot tell anyone apart
    let alike = precision_llr(&shape(0.001, 0.0), &shape(0.001, 0.0), &floor, &[Some(0.0); 6]).unwrap();
    assert!(alike.abs() < 1e-9, "{alike}");
    // fewer than three bones in common: no verdict
    let few: Vec<Option<Estimate>> = shape(0.001, 0.0).into_iter().take(2).collect();
    assert!(precision_llr(&few, &shape(0.001, 0.0), &floor, &spread).is_none());
    // nor where people's spread is not measured (too few bodies)
    let unmeasured = [None, None, None, None, Some(0.025), Some(0.025)];
    assert!(precision_llr(&shape(0.001, 0.0), &shape(0.001, 0.0), &floor, &unmeasured).is_none());
}

/// People's spread per bone is measured from the bodies' estimates beyond their errors, and a
/// few mixed-up bodies do not inflate it.
#[test]
fn the_population_spread_is_measured_beyond_the_errors() {
    let mut rng = crate::synth::Rng::new(11);
    let mut shapes: Vec<Shape> = (0..200)
        .map(|_| (0..BONES.len()).map(|_| Some(Estimate { value: 0.4 + 0.02 * rng.normal(), se: 0.01 })).collect())
        .collect();
    // (measured with their error: a value 0.01 off on average)
    for s in &mut shapes {
        for e in s.iter_mut().flatten() {
            e.value += 0.01 * rng.normal();
        }
    }
    // ten wild ones
    shapes.extend((0..10).map(|k| vec![Some(Estimate { value: 2.0 + k as f64, se: 0.01 }); BONES.len()]));
    let refs: Vec<&Shape> = shapes.iter().collect();
    for t in population_spread(&refs) {
        let t = t.expect("200 bodies measure it");
        assert!((t - 0.02).abs() < 0.004, "{t}");
    }
    // four bodies do not
    assert!(population_spread(&refs[..4]).iter().all(Option::is_none));
}

/// A pool of clusters' estimates that disagree beyond their errors has the error of their spread,
/// not the (much smaller) error of all their samples; estimates that agree keep theirs.
#[test]
fn the_pooled_error_counts_the_clusters_disagreement() {
    let e = |value: f64, se: f64| Estimate { value, se };
    let agree = [e(0.300, 0.001), e(0.3005, 0.001), e(0.2995, 0.001), e(0.300, 0.001)];
    let pooled = 0.001 / 2.0;
    assert!((random_effects_se(&agree) - pooled).abs() < 1e-6, "{}", random_effects_se(&agree));
    let disagree = [e(0.290, 0.001), e(0.310, 0.001), e(0.295, 0.001), e(0.305, 0.001)];
    let spread = random_effects_se(&disagree);
    assert!(spread > 0.004 && spread < 0.008, "about sd/√k = 0.0091/2: {spread}");
    assert_eq!(random_effects_se(&agree[..1]), 0.0, "one estimate: nothing to pool");
}

/// Two people seen by four cameras, each in two halves: joined the wrong way round (each
/// person's first half handed over to the other's second half), body shape splits both joins
/// apart again; joined rightly, nothing is split.
#[test]
fn a_handover_to_another_body_is_split_and_a_right_one_is_not() {
    let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras();
    let of = |person: i64, frames: std::ops::Range<usize>| seen(&synth, person, &[0, 1, 2, 3], frames);
    // clusters: 0 = person 0 early, 1 = person 1 late, 2 = person 0 late, 3 = person 1 early
    let members = vec![of(0, 0..30), of(1, 30..60), of(0, 30..60), of(1, 0..30)];
    let judge = Judge::new(&scene, &members, &[0, 1, 2, 3], None);
    assert!(judge.models.shape.is_some(), "a shape model measured on the scene");
    let swapped = judge.split_swaps(&[0, 0, 1, 1], 0.1);
    assert_ne!(swapped[0], swapped[1], "{swapped:?}");
    assert_ne!(swapped[2], swapped[3], "{swapped:?}");
    assert_eq!(judge.split_swaps(&[0, 1, 0, 1], 0.1), vec![0, 1, 0, 1], "one person each: left as it is");
}

/// A 30-s take of two people: one cluster holds person 0 for its first half and person 1 for
/// its second (a tracker's swap chained them), eight others are one person each; the body
/// changes where the swap is, and nowhere in the others.
#[test]
fn a_body_that_turns_into_another_is_found_where_it_does() {
    let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras_for(900);
    let of = |person: i64, cams: [usize; 2], frames: std::ops::Range<usize>| seen(&synth, person, &cams, frames);
    let mut members: Vec<Vec<Member>> = Vec::new();
    for cams in [[0, 1], [2, 3], [0, 2], [1, 3]] {
        members.push(of(0, cams, 0..900));
        members.push(of(1, cams, 0..900));
    }
    let mut swapped = of(0, [0, 3], 0..450);
    swapped.extend(of(1, [0, 3], 450..900));
    members.push(swapped);
    let names: Vec<usize> = (0..members.len()).collect();
    let judge = Judge::new(&scene, &members, &names, None);
    let times = judge.swap_times(0.1);
    assert!(times[..8].iter().all(Option::is_none), "{times:?}");
    let at = times[8].expect("the swap is found");
    assert!((at - 450).abs() <= 30, "found at {at}");
}

/// Groups of clusters compared as wholes (what `resolve::join_blocked` asks before a join): one
/// person's earlier and later clusters are one body, two people's groups are two.
#[test]
fn groups_of_clusters_are_one_body_or_two() {
    let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras_for(900);
    let mut members: Vec<Vec<Member>> = Vec::new();
    for cams in [[0, 1], [2, 3]] {
        for frames in [0..300, 300..600, 600..900] {
            members.push(seen(&synth, 0, &cams, frames.clone()));
            members.push(seen(&synth, 1, &cams, frames));
        }
    }
    let names: Vec<usize> = (0..members.len()).collect();
    let judge = Judge::new(&scene, &members, &names, None);
    // person 0's clusters are the even ones: cameras 0–1 then 2–3, each over three stretches
    let same = judge.groups_shape_llr(&[0, 2], &[4]).expect("both seen by two cameras");
    assert!(same > 0.0, "one person, earlier and later: {same}");
    let two = judge.groups_shape_llr(&[0, 2, 4], &[1, 3, 5]).expect("both seen by two cameras");
    assert!(two < 0.0, "two people: {two}");
    let two_later = judge.groups_shape_llr(&[0, 2], &[5]).expect("both seen by two cameras");
    assert!(two_later < 0.0, "two people, one after the other: {two_later}");
}

#[test]
fn links_are_chosen_together_not_best_first() {
    // two leavers (rows) and two arrivals (columns): best-first takes 4.42 and is left with
    // 0.82; together, 1.82 + 4.19 is the better pair of links
    let w = vec![vec![0.0, 0.0, 4.42, 1.82], vec![0.0, 0.0, 4.19, 0.82], vec![0.0; 4], vec![0.0; 4]];
    let mut l = links(&w);
    l.sort();
    assert_eq!(l, vec![(0, 3), (1, 2)]);
    // no link where nothing says one person
    assert!(links(&[vec![0.0, 0.0], vec![0.0, 0.0]]).is_empty());
    assert!(links(&[]).is_empty());
}

#[test]
fn the_halves_split_a_presence_with_gaps_in_two() {
    let b = Body {
        labels: vec![0],
        detections: 0,
        runs: vec![(0, 9), (20, 29)],
        lengths: vec![Vec::new(); BONES.len()],
        look: Vec::new(),
        path: BTreeMap::new(),
        whole_shape: Vec::new(),
        mean_look: None,
    };
    assert_eq!(halves(&b), (0, 20, 29));
}

/// A 30-s take: person 0's first cluster has cameras 1–3 until frame 440 and camera 0 until 470,
/// the second has cameras 1–3 from 450 and camera 0 from 470 (they share 20 frames, under the
/// second that makes two clusters two people); person 1 is seen throughout. The two clusters of
/// person 0 are joined, with all their tracklets (no camera saw them twice); person 1 stays apart.
#[test]
fn clusters_of_one_person_that_overlap_for_a_moment_are_joined() {
    let (_d, scene, synth) = crate::cluster::test_scene::two_people_four_cameras_for(900);
    let tracklet = |c: usize, person: i64, frames: std::ops::Range<usize>| Tracklet {
        camera: c,
        id: 0,
        members: seen(&synth, person, &[c], frames).into_iter().map(|(_, f, d)| (f, d)).collect(),
    };
    let mut tracklets = Vec::new();
    let mut labels = Vec::new();
    for c in 0..4 {
        tracklets.push(tracklet(c, 0, 0..if c == 0 { 470 } else { 440 }));
        labels.push(Some(0));
        tracklets.push(tracklet(c, 0, if c == 0 { 470..900 } else { 450..900 }));
        labels.push(Some(1));
        tracklets.push(tracklet(c, 1, 0..900));
        labels.push(Some(2));
    }
    tracklets.retain(|t| !t.members.is_empty());
    labels.truncate(tracklets.len());
    assert_eq!(tracklets.len(), 12, "every camera sees both people");
    let report = join_reentries(&scene, &tracklets, None, &mut labels, &HashSet::new(), &ReentryParams::default());
    assert_eq!(labels[0], labels[1], "{:?}", report.decisions);
    assert!(labels.chunks(3).all(|l| l[0] == l[1] && l[1] != l[2]), "{labels:?}");
}

/// After joins over an overlap, of two tracklets of one camera at once the shorter leaves the
/// person, unless the two were one cluster before the joins.
#[test]
fn a_tracklet_two_joined_clusters_both_claim_in_one_camera_is_taken_out() {
    let t = |camera: usize, frames: std::ops::Range<usize>| Tracklet {
        camera,
        id: 0,
        members: frames.map(|f| (f, 0)).collect(),
    };
    let tracklets = vec![t(0, 0..100), t(0, 90..120), t(1, 95..200), t(0, 130..200), t(0, 110..115)];
    let before = vec![Some(0), Some(0), Some(1), Some(1), Some(0)];
    let mut labels = vec![Some(5); 5];
    evict_claimed_twice(&tracklets, &before, &mut labels);
    // tracklet 1 (camera 0, one cluster with 0 and 4 before) overlaps 0 and 4 but not 3: it stays;
    // nothing of cluster 1 overlaps in one camera either
    assert_eq!(labels, vec![Some(5); 5]);
    let before = vec![Some(0), Some(1), Some(1), Some(1), Some(0)];
    evict_claimed_twice(&tracklets, &before, &mut labels);
    // now 1 (30 detections) is the other cluster's against 0 (100) and 4 (5): 1 and 4 are the shorter
    assert_eq!(labels[0], Some(5));
    assert_ne!(labels[1], Some(5));
    assert_ne!(labels[4], Some(5));
    assert_ne!(labels[1], labels[4], "each a cluster of its own");
    assert_eq!(&labels[2..4], &[Some(5), Some(5)]);
}
