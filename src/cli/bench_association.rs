//! `troupe bench --association N`: multi-view association by geometry over a fresh random matrix
//! of calibrated JSON-only scenes — 3–12 cameras (a quarter hand-held), 150–450 frames, crowds in
//! three classes (2–8, 9–20 and 21–60 actors) with 0–3 bystanders by the cameras, 0–2 occluders,
//! detections that err as OpenPose does, offsets up to 30 frames; sync runs for real. Per scene:
//! ARI, clusters against people, the assigned share, the tracklets' impurity and mean length (what
//! the 2D tracker hands the clustering), sync's worst error and the cluster stage's time. Median and worst, overall and per crowd class. The seeds come from the clock unless
//! `--seed` fixes the first; a scene is remade with `troupe synth S --seed SEED --people P
//! --bystanders B --cams C --frames F --max-offset 30 --occluders O [--moving]`.

use troupe::synth::{generate, NoiseModel, Rng, SynthParams};

struct Row {
    class: usize,
    ari: f64,
    noise: f64,
    length: f64,
    over: i64,
    assigned: f64,
}

const CLASSES: [(&str, usize, usize); 3] = [("2–8", 2, 8), ("9–20", 9, 20), ("21–60", 21, 60)];

pub fn association(n: usize, seed: Option<u64>, noise: NoiseModel, max_people: usize) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>10} {:>4} {:>6} {:>7} {:>7} {:>4} {:>7} {:>10} {:>9} {:>8} {:>7} {:>9} {:>7}",
        "seed",
        "cams",
        "moving",
        "frames",
        "people",
        "occl",
        "ARI",
        "clusters",
        "assigned",
        "t-noise",
        "t-len",
        "sync err",
        "s"
    );
    let mut rows = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let class = i % CLASSES.len();
        let (_, lo, hi) = CLASSES[class];
        let hi = hi.min(max_people).max(1);
        let lo = lo.min(hi);
        let people = lo + pick.below(hi - lo + 1);
        let cams = 3 + pick.below(10);
        let moving = pick.below(4) == 0;
        let frames = 150 + 50 * pick.below(7);
        let bystanders = pick.below(4);
        let occluders = pick.below(3);
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames,
            max_offset: 30,
            moving,
            occluders,
            noise: noise.clone(),
            ..Default::default()
        };
        let synth = generate(&p);
        let super::bench::GeometryRun { synced, truth, present, sync_err, clustering: with, secs } =
            super::bench::geometry_run(&synth)?;
        let tracklets = &synced.tracklets;
        let a = troupe::eval::association(&truth, &with.rows);
        let by_detection = truth.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
        let t = troupe::eval::tracklet_metrics(tracklets, &by_detection);
        println!(
            "{seed:>10} {cams:>4} {:>6} {frames:>7} {people:>4}+{bystanders} {occluders:>4} {:>7.4} {:>5} / {:<3} {:>8.1}% {:>7.2}% {:>7.1} {:>9.2} {secs:>7.2}",
            if moving { "yes" } else { "no" },
            a.ari,
            a.clusters,
            present,
            a.assigned_pct,
            t.noise_pct,
            t.mean_length,
            sync_err,
        );
        rows.push(Row {
            class,
            ari: a.ari,
            noise: t.noise_pct,
            length: t.mean_length,
            over: a.clusters as i64 - present as i64,
            assigned: a.assigned_pct,
        });
    }
    println!();
    let summary = |name: &str, rows: &[&Row]| {
        if rows.is_empty() {
            return;
        }
        let (med, worst) = super::bench::median_worst(rows.iter().map(|r| r.ari).collect(), true);
        let (noise, noise_worst) = super::bench::median_worst(rows.iter().map(|r| r.noise).collect(), false);
        let (length, _) = super::bench::median_worst(rows.iter().map(|r| r.length).collect(), true);
        let (over_med, over_most) = super::bench::median_worst(rows.iter().map(|r| r.over as f64).collect(), false);
        let (asg, asg_worst) = super::bench::median_worst(rows.iter().map(|r| r.assigned).collect(), true);
        println!(
            "{name:<14} {:>3} scenes: ARI median {med:.4} / worst {worst:.4}; \
             tracklets impure median {noise:.2} % / worst {noise_worst:.2} %, mean length median {length:.1}; clusters − people median {over_med:+} / most {over_most:+}; assigned median {asg:.1} % / worst {asg_worst:.1} %",
            rows.len()
        );
    };
    summary("all", &rows.iter().collect::<Vec<_>>());
    for (k, (name, _, _)) in CLASSES.iter().enumerate() {
        summary(&format!("{name} actors"), &rows.iter().filter(|r| r.class == k).collect::<Vec<_>>());
    }
    Ok(())
}
