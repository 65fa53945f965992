//! `troupe bench --cuts N`: the multi-angle cut over a fresh random matrix of scenes — 6–10
//! cameras, 8–14 people and a bystander, 15–20 s, one to three shelves and pillars, detections that
//! err as OpenPose does — with sync and association from the truth and the 3D skeletons from the
//! 3D stage, so that what is measured is the cut. Three people followed per scene. Scored against
//! the truth of the generator (not against detections): the chosen camera *sees* the person when
//! at least half of their joints are inside its frame and hidden by no body and no occluder; the
//! person *faces* it when their torso's front points its way (the paper's Fig. 13 criterion).
//! Beside it, the paper's trellis as published (no shortest shot, projection-only visibility).
//! Then one timing: the cut of one person on a 10-camera × 10-minute take.

use std::time::Instant;
use troupe::cut::{node_costs, solve, CutFrame, CutParams, Sightings};
use troupe::synth::{generate, write_scene, NoiseModel, Rng, SynthParams, SynthScene};

/// Seen on this share of the joints or more: the camera sees the person.
const SEES: f64 = 0.5;

/// Camera `c`'s own frame at reference frame `t`, where it has one.
fn camera_frame(scene: &troupe::scene::Scene, c: usize, t: i64) -> Option<usize> {
    let k = scene.timeline.camera_frame(c, t as f64)?.round();
    (k >= 0.0 && (k as usize) < scene.frames[c]).then_some(k as usize)
}

/// The truth: camera `c` sees `person` at reference frame `t`.
fn truly_sees(synth: &SynthScene, scene: &troupe::scene::Scene, person: i64, t: i64, c: usize) -> bool {
    camera_frame(scene, c, t).is_some_and(|k| synth.seen_share(c, k, person as usize) >= SEES)
}

#[derive(Default, Clone, Copy)]
struct Score {
    seen: f64,
    possible: f64,
    faces: f64,
    median_shot_s: f64,
    switches_per_min: f64,
    /// Shots under half a second (%).
    flashes: f64,
}

fn score(synth: &SynthScene, scene: &troupe::scene::Scene, person: i64, cut: &[CutFrame]) -> Score {
    let fps = scene.timeline.reference_fps;
    let mut seen = 0;
    let mut possible = 0;
    let mut faces = 0;
    for f in cut {
        let sees = |c: usize| truly_sees(synth, scene, person, f.frame, c);
        if sees(f.camera) {
            seen += 1;
        }
        if (0..scene.cameras.len()).any(sees) {
            possible += 1;
        }
        if camera_frame(scene, f.camera, f.frame).is_some_and(|k| synth.faces(f.camera, k, person as usize)) {
            faces += 1;
        }
    }
    let mut shots: Vec<usize> = Vec::new();
    for (i, f) in cut.iter().enumerate() {
        if i == 0 || cut[i - 1].camera != f.camera {
            shots.push(0);
        }
        *shots.last_mut().expect("a shot") += 1;
    }
    shots.sort_unstable();
    let n = cut.len().max(1) as f64;
    let flashes = 100.0 * shots.iter().filter(|s| (**s as f64) < 0.5 * fps).count() as f64 / shots.len().max(1) as f64;
    Score {
        seen: 100.0 * seen as f64 / possible.max(1) as f64,
        possible: 100.0 * possible as f64 / n,
        faces: 100.0 * faces as f64 / n,
        median_shot_s: shots.get(shots.len() / 2).copied().unwrap_or(0) as f64 / fps,
        switches_per_min: (shots.len().saturating_sub(1)) as f64 / (n / fps / 60.0),
        flashes,
    }
}

pub fn cuts(n: usize, seed: Option<u64>, noise: NoiseModel, max_occluders: usize, quick: bool) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>9} {:>4} {:>6} {:>4} {:>6} | {:>7} {:>7} {:>7} {:>7} {:>8} | {:>7} {:>7} {:>7} {:>8} | {:>7}",
        "seed",
        "cams",
        "people",
        "occl",
        "person",
        "seen %",
        "any %",
        "front %",
        "shot s",
        "cuts/min",
        "seen %",
        "front %",
        "shot s",
        "cuts/min",
        "cut ms"
    );
    println!("{:>34} | {:^42} | {:^34} |", "", "troupe cut (shots ≥ 2 s, detections)", "the paper's trellis");
    let mut ours: Vec<Score> = Vec::new();
    let mut paper: Vec<Score> = Vec::new();
    let mut times = Vec::new();
    // the trade-off around the defaults, on the same cuts
    let variants: Vec<(&str, CutParams)> = vec![
        ("λ1 = 1 (the authors' front weight)", CutParams { front: 1.0, ..Default::default() }),
        ("short-shot cost 100 (longer shots)", CutParams { short_shot: 100.0, ..Default::default() }),
        ("shortest shot 1 s", CutParams { min_shot_s: 1.0, ..Default::default() }),
        ("without the detections", CutParams::default()),
    ];
    let mut varied: Vec<Vec<Score>> = vec![Vec::new(); variants.len()];
    let mut bound: Vec<f64> = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let cams = 6 + pick.below(5);
        let people = 8 + pick.below(7);
        let frames = 450 + 30 * pick.below(6);
        let occluders = if max_occluders == 0 { 0 } else { 1 + pick.below(max_occluders) };
        let p = SynthParams {
            seed,
            people,
            bystanders: 1,
            cameras: cams,
            frames: if quick { 150 } else { frames },
            noise: noise.clone(),
            occluders,
            max_offset: 20,
            ..Default::default()
        };
        let dir = tempfile::tempdir()?;
        let synth = generate(&p);
        write_scene(&synth, dir.path())?;
        let mut scene = troupe::ingest::open_scene(dir.path())?;
        scene.timeline.offsets = synth.offsets.iter().map(|o| Some(*o as f64)).collect();
        let layout = scene.layout.expect("synth writes a layout");
        let ids = synth.truth_identities();
        let rp = troupe::recon3d::ReconParams::default();
        let init = troupe::recon3d::triangulate_people(&scene, &ids, &rp);
        let solved = troupe::recon3d::solve_people(&scene, &ids, &init, &rp);
        let rows = troupe::recon3d::skeleton_rows(&solved, layout);
        let tracks = troupe::recon3d::tracks_from_rows(&rows, layout);
        // three actors (not the bystander), drawn
        let mut followed: Vec<i64> = Vec::new();
        while followed.len() < 3.min(people) {
            let q = pick.below(people) as i64;
            if tracks.contains_key(&q) && !followed.contains(&q) {
                followed.push(q);
            }
        }
        for &person in &followed {
            let cp = CutParams::default();
            let t = Instant::now();
            let sightings = Sightings::of_person(&scene, &ids, person);
            let nodes = node_costs(&scene, person, &tracks, Some(&sightings), &cp);
            let cut = solve(&nodes, &tracks[&person], &[], &cp, scene.timeline.reference_fps);
            let ms = 1000.0 * t.elapsed().as_secs_f64();
            if std::env::var_os("TROUPE_DEBUG").is_some() {
                visibility_runs(&synth, &scene, person, &nodes);
                let geo = node_costs(&scene, person, &tracks, None, &cp);
                println!("    without detections:");
                visibility_runs(&synth, &scene, person, &geo);
                // the same programme on the truth's visibility: what better estimates could give
                let mut oracle = nodes.clone();
                for (t, costs) in oracle.iter_mut() {
                    for (c, cost) in costs.iter_mut().enumerate() {
                        let sees = truly_sees(&synth, &scene, person, *t, c);
                        if sees && !cost.1 {
                            *cost = (1.0, true)
                        } else if !sees {
                            *cost = (cp.invisible, false)
                        }
                    }
                }
                for m in [0.0, 1.0, 2.0] {
                    let op = CutParams { min_shot_s: m, ..cp.clone() };
                    let o = score(
                        &synth,
                        &scene,
                        person,
                        &solve(&oracle, &tracks[&person], &[], &op, scene.timeline.reference_fps),
                    );
                    println!(
                        "      oracle visibility, shots ≥ {m} s: seen {:.1} %, front {:.1} %, median shot {:.2} s",
                        o.seen, o.faces, o.median_shot_s
                    );
                }
            }
            let pp = CutParams { min_shot_s: 0.0, action: 0.0, ..Default::default() };
            let pnodes = node_costs(&scene, person, &tracks, None, &pp);
            let pcut = solve(&pnodes, &tracks[&person], &[], &pp, scene.timeline.reference_fps);
            let (a, b) = (score(&synth, &scene, person, &cut), score(&synth, &scene, person, &pcut));
            if std::env::var_os("TROUPE_DEBUG").is_some() {
                // the chosen camera's misses: believed visible (the estimate's fault) or held through
                let (mut believed, mut held, mut seen_share) = (0, 0, Vec::new());
                for f in &cut {
                    let k = scene.timeline.camera_frame(f.camera, f.frame as f64).map(|x| x.round() as usize);
                    let share = k.map_or(0.0, |k| {
                        synth.seen_share(f.camera, k.min(scene.frames[f.camera] - 1), person as usize)
                    });
                    if share < SEES {
                        if f.visible {
                            believed += 1
                        } else {
                            held += 1
                        }
                        seen_share.push(share);
                    }
                }
                seen_share.sort_by(f64::total_cmp);
                // does the skeleton's torso normal agree with the truth's about facing?
                let (mut agree, mut n) = (0, 0);
                for (t, costs) in &nodes {
                    for (c, cost) in costs.iter().enumerate().filter(|x| x.1 .1) {
                        let Some(k) = scene.timeline.camera_frame(c, *t as f64).map(|x| x.round() as usize) else {
                            continue;
                        };
                        let est = (cost.0 - cp.centre * 0.0) / cp.front < 1.0;
                        agree += (est == synth.faces(c, k.min(scene.frames[c] - 1), person as usize)) as usize;
                        n += 1;
                    }
                }
                println!(
                    "      facing: the skeleton agrees with the truth on {:.1} % of visible views",
                    100.0 * agree as f64 / n.max(1) as f64
                );
                println!(
                    "      misses: {believed} believed visible, {held} held through; their true shares (median) {:.2}",
                    seen_share.get(seen_share.len() / 2).copied().unwrap_or(0.0)
                );
            }
            println!(
                "{seed:>9} {cams:>4} {people:>6} {occluders:>4} {person:>6} | {:>7.1} {:>7.1} {:>7.1} {:>7.2} {:>8.1} | {:>7.1} {:>7.1} {:>7.2} {:>8.1} | {ms:>7.1}",
                a.seen, a.possible, a.faces, a.median_shot_s, a.switches_per_min, b.seen, b.faces, b.median_shot_s,
                b.switches_per_min
            );
            ours.push(a);
            paper.push(b);
            for (k, (name, vp)) in variants.iter().enumerate() {
                let with = (!name.starts_with("without")).then_some(&sightings);
                let vn = node_costs(&scene, person, &tracks, with, vp);
                let vc = solve(&vn, &tracks[&person], &[], vp, scene.timeline.reference_fps);
                varied[k].push(score(&synth, &scene, person, &vc));
            }
            bound.push(fewest_shots(&synth, &scene, person, &nodes));
            times.push(ms);
        }
    }
    let stat = super::bench::print_median_worst;
    println!("\n{} cuts over {n} scenes (first seed {first}):", ours.len());
    if ours.is_empty() {
        return Ok(());
    }
    stat("seen by the chosen camera (% of possible)", ours.iter().map(|s| s.seen).collect(), true);
    stat("facing the chosen camera (%)", ours.iter().map(|s| s.faces).collect(), true);
    stat("median shot (s)", ours.iter().map(|s| s.median_shot_s).collect(), true);
    stat("switches per minute", ours.iter().map(|s| s.switches_per_min).collect(), false);
    stat("shots under 0.5 s (%)", ours.iter().map(|s| s.flashes).collect(), false);
    stat("paper's trellis: seen (% of possible)", paper.iter().map(|s| s.seen).collect(), true);
    stat("paper's trellis: facing (%)", paper.iter().map(|s| s.faces).collect(), true);
    stat("paper's trellis: median shot (s)", paper.iter().map(|s| s.median_shot_s).collect(), true);
    stat("paper's trellis: switches per minute", paper.iter().map(|s| s.switches_per_min).collect(), false);
    stat("cut (node costs + solve, ms)", times, false);
    stat("bound: median shot keeping them always seen (s)", bound, true);
    for ((name, _), v) in variants.iter().zip(&varied) {
        let med = |f: &dyn Fn(&Score) -> f64, best_high: bool| {
            super::bench::median_worst(v.iter().map(f).collect(), best_high)
        };
        let ((s1, s2), (f1, f2), (m1, m2)) =
            (med(&|s| s.seen, true), med(&|s| s.faces, true), med(&|s| s.median_shot_s, true));
        println!("variant {name:<38} seen {s1:5.1} / {s2:5.1}   facing {f1:5.1} / {f2:5.1}   median shot {m1:4.2} / {m2:4.2} s");
    }
    long_take(quick)
}

/// The cut of one person on a 10-camera × 10-minute take (the truth's skeletons of 10 people, so
/// that the timing is the cut's alone): node costs (occlusion by everyone else) and the solve.
fn long_take(quick: bool) -> anyhow::Result<()> {
    let frames = if quick { 1800 } else { 18_000 };
    let p = SynthParams { seed: 77, people: 10, bystanders: 0, cameras: 10, frames, ..Default::default() };
    let t = Instant::now();
    let dir = tempfile::tempdir()?;
    let synth = generate(&p);
    write_scene(&synth, dir.path())?;
    let mut scene = troupe::ingest::open_scene(dir.path())?;
    scene.timeline.offsets = synth.offsets.iter().map(|o| Some(*o as f64)).collect();
    let rows = troupe::io::truth_csv::read_skeletons(&dir.path().join("gt/skeletons3d.csv"))?;
    let tracks = troupe::recon3d::tracks_from_rows(&rows, scene.layout.expect("a layout"));
    let ids = synth.truth_identities();
    println!("\n10 cameras × {frames} frames, 10 people (generated in {:.0} s):", t.elapsed().as_secs_f64());
    let cp = CutParams::default();
    let t = Instant::now();
    let sightings = Sightings::of_person(&scene, &ids, 0);
    let nodes = node_costs(&scene, 0, &tracks, Some(&sightings), &cp);
    let costs_s = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let cut = solve(&nodes, &tracks[&0], &[], &cp, scene.timeline.reference_fps);
    let solve_s = t.elapsed().as_secs_f64();
    let shots = 1 + cut.windows(2).filter(|w| w[0].camera != w[1].camera).count();
    println!(
        "  troupe cut of person 0: node costs {costs_s:.3} s + solve {solve_s:.3} s = {:.3} s ({} frames, {shots} shots)",
        costs_s + solve_s,
        cut.len()
    );
    Ok(())
}

/// (TROUPE_DEBUG) Per camera: the share of frames the cut counts as seeing the person and the mean
/// run length of that, beside the truth's.
fn visibility_runs(synth: &SynthScene, scene: &troupe::scene::Scene, person: i64, nodes: &troupe::cut::NodeCosts) {
    for c in 0..scene.cameras.len() {
        let est: Vec<bool> = nodes.iter().map(|n| n.1[c].1).collect();
        let truth: Vec<bool> = nodes.iter().map(|n| truly_sees(synth, scene, person, n.0, c)).collect();
        let runs = |v: &[bool]| {
            let mut r = Vec::new();
            let mut n = 0;
            for &x in v {
                if x {
                    n += 1
                } else if n > 0 {
                    r.push(n);
                    n = 0
                }
            }
            if n > 0 {
                r.push(n)
            }
            (
                100.0 * v.iter().filter(|x| **x).count() as f64 / v.len().max(1) as f64,
                r.iter().sum::<usize>() as f64 / r.len().max(1) as f64,
            )
        };
        let agree = est.iter().zip(&truth).filter(|(a, b)| a == b).count();
        let fv = est.iter().zip(&truth).filter(|(a, b)| **a && !**b).count();
        let fi = est.iter().zip(&truth).filter(|(a, b)| !**a && **b).count();
        print!("      false visible {fv:4}, false invisible {fi:4} ");
        let ((e, er), (t, tr)) = (runs(&est), runs(&truth));
        println!(
            "      cam {c}: estimated {e:5.1} % (runs {er:5.1} fr)  truth {t:5.1} % (runs {tr:5.1} fr)  agree {:5.1} %",
            100.0 * agree as f64 / est.len().max(1) as f64
        );
    }
}

/// The median length (s) of the fewest shots that keep the person seen wherever some camera sees
/// them, on the truth's visibility (a greedy interval cover, which is optimal for the count: from
/// each cut, the camera that keeps seeing them longest). What no cut that always shows the person
/// can beat on this scene.
fn fewest_shots(synth: &SynthScene, scene: &troupe::scene::Scene, person: i64, nodes: &troupe::cut::NodeCosts) -> f64 {
    let vis: Vec<Vec<bool>> = nodes
        .iter()
        .map(|n| (0..scene.cameras.len()).map(|c| truly_sees(synth, scene, person, n.0, c)).collect())
        .collect();
    let (mut i, mut lens) = (0, Vec::new());
    while i < vis.len() {
        let run = |c: usize| (i..vis.len()).take_while(|&k| vis[k][c]).count();
        let best = (0..scene.cameras.len()).map(run).max().unwrap_or(0);
        if best == 0 {
            // nobody sees them here: the shot before goes on
            match lens.last_mut() {
                Some(l) => *l += 1,
                None => lens.push(1),
            }
            i += 1;
            continue;
        }
        lens.push(best);
        i += best;
    }
    lens.sort_unstable();
    lens.get(lens.len() / 2).copied().unwrap_or(0) as f64 / scene.timeline.reference_fps
}
