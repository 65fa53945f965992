//! The paper's appearance clustering (RCC over tracklet appearance, a measured link model, §5.1) on
//! a synthetic scene whose descriptors are made from the truth: each person a direction in
//! descriptor space, each detection that direction plus noise. What it must find is then known.

use std::sync::atomic::AtomicBool;
use std::sync::mpsc::channel;
use std::sync::Arc;
use troupe::cluster::appearance::{cluster_tracklets, AppearanceParams, Known};
use troupe::descriptor::Descriptors;
use troupe::pipeline::{run, Params, Stage};
use troupe::synth::{generate, write_scene, Rng, SynthParams};

/// Descriptors from the truth: person p in camera c at frame f → centre p + a drift that changes
/// slowly from frame to frame (AR(1), N(0, noise²) per dimension at rest) + a trace of per-frame
/// noise; spurious detections random. Like real descriptors, consecutive frames of one tracklet
/// are near-duplicates, while views and moments far apart differ by ~noise.
fn truth_descriptors(truth: &[Vec<Vec<i64>>], dims: usize, noise: f64, seed: u64) -> Descriptors {
    let mut rng = Rng::new(seed);
    let people = truth.iter().flatten().flatten().copied().max().unwrap_or(0) as usize + 1;
    let centres: Vec<Vec<f64>> = (0..people).map(|_| (0..dims).map(|_| rng.normal()).collect()).collect();
    let keep = 0.98f64;
    let mut drift: std::collections::HashMap<(usize, i64), Vec<f64>> = Default::default();
    let (mut index, mut data) = (Vec::new(), Vec::new());
    for (c, frames) in truth.iter().enumerate() {
        for (f, dets) in frames.iter().enumerate() {
            for (d, &p) in dets.iter().enumerate() {
                index.push((c, f, d));
                let row: Vec<f64> = if p >= 0 {
                    let s = drift.entry((c, p)).or_insert_with(|| (0..dims).map(|_| noise * rng.normal()).collect());
                    for v in s.iter_mut() {
                        *v = keep * *v + (1.0 - keep * keep).sqrt() * noise * rng.normal();
                    }
                    let s = s.clone();
                    centres[p as usize].iter().zip(&s).map(|(m, s)| m + s + 0.01 * noise * rng.normal()).collect()
                } else {
                    (0..dims).map(|_| rng.normal()).collect()
                };
                data.extend(row.iter().map(|v| *v as f32));
            }
        }
    }
    Descriptors { index, dims, data }
}

#[test]
fn rcc_on_the_tracklet_graph_finds_the_people_without_their_number() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 5, people: 8, bystanders: 0, cameras: 4, frames: 150, ..Default::default() };
    let synth = generate(&p);
    write_scene(&synth, dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let (tx, _rx) = channel();
    let out = dir.path().join("troupe");
    let o = run(&scene, &out, &[Stage::Sync], &Params::default(), &tx, Arc::new(AtomicBool::new(false))).unwrap();
    let tracklets = o.tracklets.unwrap();
    // sync's multi-view matches, as the pipeline passes them
    let at: std::collections::HashMap<(String, usize), usize> =
        tracklets.iter().enumerate().map(|(k, t)| ((scene.cameras[t.camera].name.clone(), t.id), k)).collect();
    let links: Vec<(usize, usize)> = o
        .sync
        .unwrap()
        .matches
        .iter()
        .map(|m| (at[&(m.camera_a.clone(), m.tracklet_a)], at[&(m.camera_b.clone(), m.tracklet_b)]))
        .collect();
    let person = |t: &troupe::io::truth_csv::Tracklet, f: usize, d: usize| synth.truth[t.camera][f][d];
    let score = |labels: &[Option<usize>]| {
        let (mut pred, mut gt) = (Vec::new(), Vec::new());
        for (t, l) in tracklets.iter().zip(labels) {
            for &(f, d) in &t.members {
                pred.push(l.map_or(-1, |l| l as i64));
                gt.push(person(t, f, d));
            }
        }
        let clusters: std::collections::HashSet<i64> = pred.iter().copied().filter(|&p| p >= 0).collect();
        (troupe::eval::adjusted_rand_index(&pred, &gt), clusters.len())
    };
    let params = AppearanceParams::default();
    // distinct people: found, nearly all detections right, without being told how many (0.978
    // here; the sampled-detection RCC of earlier sessions 0.960)
    let clean = truth_descriptors(&synth.truth, 32, 0.3, 1);
    let known = Known { matches: &links, ..Default::default() };
    let labels = cluster_tracklets(&scene, &tracklets, &clean, known, &params).labels;
    let (ari, clusters) = score(&labels);
    eprintln!("ARI {ari:.3}, {clusters} clusters");
    assert!(ari > 0.95, "ARI {ari} with {clusters} clusters");
    // mutual exclusion holds: no cluster has two tracklets of one camera with detections in one
    // frame at two places (one body detected twice — boxes that coincide — is allowed)
    let one_body = |c: usize, f: usize, x: usize, y: usize| {
        let dets = scene.poses[c].at(f);
        let (p, q) = (dets[x].bbox().unwrap(), dets[y].bbox().unwrap());
        let w = (p.right.min(q.right) - p.left.max(q.left)).max(0.0);
        let h = (p.bottom.min(q.bottom) - p.top.max(q.top)).max(0.0);
        let area = |b: &troupe::scene::BBox| ((b.right - b.left) * (b.bottom - b.top)).max(1.0);
        w * h >= 0.5 * area(&p).min(area(&q))
    };
    for (a, ta) in tracklets.iter().enumerate() {
        for (b, tb) in tracklets.iter().enumerate().skip(a + 1) {
            if labels[a].is_some() && labels[a] == labels[b] && ta.camera == tb.camera {
                for &(f, x) in &ta.members {
                    if let Some(&(_, y)) = tb.members.iter().find(|m| m.0 == f) {
                        assert!(
                            one_body(ta.camera, f, x, y),
                            "tracklets {a} and {b} are two bodies in one person at frame {f}"
                        );
                    }
                }
            }
        }
    }
    // a human's cannot-link between two tracklets of one person in two cameras holds
    let longest = |who: i64, camera: usize| {
        (0..tracklets.len())
            .filter(|&t| tracklets[t].camera == camera)
            .filter(|&t| tracklets[t].members.iter().all(|&(f, d)| person(&tracklets[t], f, d) == who))
            .max_by_key(|&t| tracklets[t].members.len())
            .unwrap()
    };
    let (a, b) = (longest(0, 0), longest(0, 1));
    assert!(
        labels[a].is_some() && labels[a] == labels[b],
        "one person's tracklets apart: {:?} {:?}",
        labels[a],
        labels[b]
    );
    let cannot = [(a, b)];
    let apart = cluster_tracklets(&scene, &tracklets, &clean, Known { cannot: &cannot, ..known }, &params).labels;
    assert!(apart[a].is_some() && apart[b].is_some() && apart[a] != apart[b], "{:?} {:?}", apart[a], apart[b]);
    assert!(score(&apart).0 > 0.9);
}

#[test]
fn asking_for_rcc_without_footage_is_a_clear_error() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 3, people: 3, bystanders: 0, cameras: 3, frames: 40, ..Default::default() };
    write_scene(&generate(&p), dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let mut params = Params::default();
    params.cluster.method = troupe::cluster::Method::Rcc;
    let (tx, _rx) = channel();
    let out = dir.path().join("troupe");
    let e = run(&scene, &out, &Stage::ALL, &params, &tx, Arc::new(AtomicBool::new(false))).unwrap_err().to_string();
    assert!(e.contains("--cluster rcc") && e.contains("descriptors"), "{e}");
    assert!(!out.join("identities.csv").exists(), "no identities written");
    // auto clusters the same scene by geometry
    params.cluster.method = troupe::cluster::Method::Auto;
    run(&scene, &out, &Stage::ALL, &params, &tx, Arc::new(AtomicBool::new(false))).unwrap();
    assert!(out.join("identities.csv").exists());
}

/// The tracklet stage's tracklets of a scene, computed in `dir/troupe`.
fn tracklets_of(scene: &troupe::scene::Scene, dir: &std::path::Path) -> Vec<troupe::io::truth_csv::Tracklet> {
    let (tx, _rx) = channel();
    let cancel = Arc::new(AtomicBool::new(false));
    run(scene, &dir.join("troupe"), &[Stage::Tracklets], &Params::default(), &tx, cancel).unwrap().tracklets.unwrap()
}

#[test]
fn bad_descriptors_and_one_person_give_an_answer_not_a_panic() {
    let dir = tempfile::tempdir().unwrap();
    let p = SynthParams { seed: 9, people: 4, bystanders: 0, cameras: 3, frames: 120, ..Default::default() };
    let synth = generate(&p);
    write_scene(&synth, dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let tracklets = tracklets_of(&scene, dir.path());
    let params = AppearanceParams::default();
    // a third of the rows NaN, some rows zero, and rows for detections the scene does not have
    let mut d = truth_descriptors(&synth.truth, 16, 0.3, 2);
    for i in (0..d.index.len()).step_by(3) {
        d.data[i * 16..(i + 1) * 16].fill(f32::NAN);
    }
    for i in (1..d.index.len()).step_by(7) {
        d.data[i * 16..(i + 1) * 16].fill(0.0);
    }
    d.index.push((0, 100_000, 0));
    d.data.extend([1.0; 16]);
    let labels = cluster_tracklets(&scene, &tracklets, &d, Known::default(), &params).labels;
    let (mut pred, mut gt) = (Vec::new(), Vec::new());
    for (t, l) in tracklets.iter().zip(&labels) {
        for &(f, det) in &t.members {
            pred.push(l.map_or(-1, |l| l as i64));
            gt.push(synth.truth[t.camera][f][det]);
        }
    }
    let ari = troupe::eval::adjusted_rand_index(&pred, &gt);
    assert!(ari > 0.8, "ARI {ari} with a third of the descriptors NaN");
    // every descriptor NaN: nothing to cluster by, nobody assigned, no panic
    d.data.fill(f32::NAN);
    let none = cluster_tracklets(&scene, &tracklets, &d, Known::default(), &params).labels;
    assert!(none.iter().all(Option::is_none));
    // one person: no pair is known to be two people, so no model — sync-like matches still join
    let one = SynthParams { seed: 4, people: 1, bystanders: 0, cameras: 3, frames: 90, ..Default::default() };
    let synth = generate(&one);
    let dir = tempfile::tempdir().unwrap();
    write_scene(&synth, dir.path()).unwrap();
    let scene = troupe::ingest::open_scene(dir.path()).unwrap();
    let tracklets = tracklets_of(&scene, dir.path());
    let d = truth_descriptors(&synth.truth, 16, 0.3, 3);
    let longest = |c: usize| {
        (0..tracklets.len()).filter(|&k| tracklets[k].camera == c).max_by_key(|&k| tracklets[k].members.len()).unwrap()
    };
    let matches = [(longest(0), longest(1))];
    let r = cluster_tracklets(&scene, &tracklets, &d, Known { matches: &matches, ..Default::default() }, &params);
    assert!(r.labels[matches[0].0].is_some() && r.labels[matches[0].0] == r.labels[matches[0].1]);
}
