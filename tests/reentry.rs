//! People who leave every view and come back (`troupe synth --away`): re-identification across the
//! gap by body shape, on JSON-only scenes (no appearance), through the pipeline's own tracklets
//! and sync.

use std::sync::atomic::AtomicBool;
use std::sync::mpsc::channel;
use std::sync::Arc;
use troupe::cluster::reentry::ReentryParams;
use troupe::cluster::{identities_from_geometry, ClusterParams};
use troupe::pipeline::{run, Params, Stage};
use troupe::synth::{generate, write_scene, Absences, NoiseModel, SynthParams};

struct Outcome {
    ari: f64,
    without: f64,
    clusters: usize,
    people: usize,
    report: troupe::cluster::reentry::Report,
    /// Every joined pair's named tracklets are one person in the output, every unsure pair's two.
    named_right: bool,
}

fn cluster_with_and_without(p: &SynthParams) -> Outcome {
    let dir = tempfile::tempdir().unwrap();
    let synth = generate(p);
    write_scene(&synth, dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (tx, _rx) = channel();
    let out = dir.path().join("troupe");
    let o = run(&scene, &out, &[Stage::Sync], &Params::default(), &tx, Arc::new(AtomicBool::new(false))).unwrap();
    let (tracklets, sync) = (o.tracklets.unwrap(), o.sync.unwrap());
    let mut synced = scene.clone();
    for (c, cam) in scene.cameras.iter().enumerate() {
        synced.timeline.offsets[c] = sync.offsets.get(&cam.name).copied().flatten();
    }
    let job = troupe::job::Job::default();
    let cp = ClusterParams::default();
    let with = identities_from_geometry(&synced, &tracklets, None, &cp, &Default::default(), &job).unwrap();
    let off = ClusterParams { reentry: ReentryParams { max_doubt: 0.0 }, ..cp };
    let without = identities_from_geometry(&synced, &tracklets, None, &off, &Default::default(), &job).unwrap();
    let truth = synth.truth_identities();
    let a = troupe::eval::association(&truth, &with.rows);
    let b = troupe::eval::association(&truth, &without.rows);
    let people = truth.iter().filter(|r| r.person >= 0).map(|r| r.person).collect::<std::collections::HashSet<_>>();
    let person: std::collections::HashMap<(usize, usize, usize), i64> =
        with.rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
    let person_of = |t: &Option<troupe::cluster::edits::TrackletRef>| {
        let t = t.as_ref()?;
        let c = scene.cameras.iter().position(|cam| cam.name == t.camera)?;
        let k = tracklets.iter().find(|k| k.camera == c && k.id == t.tracklet)?;
        let &(f, d) = k.members.first()?;
        person.get(&(c, f, d)).copied()
    };
    let named_right = with.reentries.decisions.iter().all(|d| {
        let (a, b) = (person_of(&d.a_tracklet).filter(|p| *p >= 0), person_of(&d.b_tracklet).filter(|p| *p >= 0));
        let one = a.is_some() && a == b;
        one == d.joined
    });
    Outcome {
        ari: a.ari,
        without: b.ari,
        clusters: a.clusters,
        people: people.len(),
        report: with.reentries,
        named_right,
    }
}

#[test]
fn people_who_leave_every_view_and_come_back_keep_their_identity_by_body_shape() {
    let p = SynthParams {
        seed: 31,
        people: 7,
        bystanders: 1,
        cameras: 6,
        frames: 600,
        max_offset: 20,
        noise: NoiseModel::openpose_studio(),
        absences: Absences { per_actor: 1, seconds: (3.0, 8.0) },
        ..Default::default()
    };
    let o = cluster_with_and_without(&p);
    // without it, each absence splits a person in two
    assert!(o.without < 0.85, "without re-identification {:.3}", o.without);
    assert!(o.ari > 0.93 && o.ari > o.without + 0.1, "ARI {:.3} (without {:.3})", o.ari, o.without);
    assert!(o.clusters <= o.people + 1, "{} clusters for {} people", o.clusters, o.people);
    // the joins made were clear ones, and each is reported with its evidence
    let made: Vec<_> = o.report.decisions.iter().filter(|d| d.joined).collect();
    assert!(made.len() >= 5, "{} joins", made.len());
    assert!(made.iter().all(|d| d.doubt <= 0.1 && d.llr > 0.0 && d.shape.is_some() && d.gap.0 < d.gap.1));
    assert!(o.named_right, "the report names the tracklets the joins were made between");
    let (same, different) = o.report.shape_pairs;
    assert!(same >= 3 && different > same, "measured on {same} / {different} pairs");
}

#[test]
fn a_take_that_ends_while_everyone_is_away_joins_nobody_wrongly() {
    // everyone leaves once and the take ends before anyone is back: nobody to re-identify
    let p = SynthParams {
        seed: 32,
        people: 6,
        bystanders: 1,
        cameras: 6,
        frames: 450,
        noise: NoiseModel::openpose_studio(),
        absences: Absences { per_actor: 1, seconds: (30.0, 40.0) },
        ..Default::default()
    };
    let o = cluster_with_and_without(&p);
    assert!(o.ari >= o.without - 0.01, "ARI {:.3} against {:.3} without", o.ari, o.without);
    assert!(o.ari > 0.9, "ARI {:.3}", o.ari);
}
