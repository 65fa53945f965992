//! `troupe bench --away N`: people who leave every view and come back, over a fresh random matrix
//! of JSON-only scenes — 6–10 cameras, 600–3 600 frames, 6–14 actors and 0–2 bystanders,
//! every actor away 1–3 times for 3–10 s (`troupe synth --away`), detections that err as OpenPose
//! does, up to two occluders, offsets up to 30 frames. Sync runs for real. Per scene: ARI,
//! clusters against people and the assigned share with the re-identification across gaps and
//! without it (the same clustering, no joins across gaps) and with every link of the best
//! assignment made however unsure (doubt < 0.5: what answering the unsure pairs can add), the joins made and the pairs left for
//! a human, and the cluster stage's time. The seeds come from the clock unless `--seed` fixes the
//! first. A scene is remade with `troupe synth S --seed SEED --people P --bystanders B --cams C
//! --frames F --max-offset 30 --occluders O --away K`.

use troupe::synth::{generate, Absences, NoiseModel, Rng, SynthParams};

struct Row {
    ari: f64,
    without: f64,
    map: f64,
    over: i64,
}

pub fn away(n: usize, seed: Option<u64>, noise: NoiseModel, max_frames: usize) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>9} {:>4} {:>6} {:>7} {:>4} {:>5} {:>7} {:>8} {:>8} {:>10} {:>9} {:>8} {:>6} {:>9} {:>7}",
        "seed",
        "cams",
        "frames",
        "people",
        "occl",
        "away",
        "ARI",
        "no re-id",
        "all MAP",
        "clusters",
        "assigned",
        "joins",
        "unsure",
        "sync err",
        "s"
    );
    let mut rows = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let cams = 6 + pick.below(5);
        let frames = (600 + 300 * pick.below(11)).min(max_frames.max(600));
        let people = 6 + pick.below(9);
        let bystanders = pick.below(3);
        let per_actor = 1 + pick.below(3.min(frames / 600));
        let occluders = pick.below(3);
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames,
            max_offset: 30,
            occluders,
            noise: noise.clone(),
            absences: Absences { per_actor, seconds: (3.0, 10.0) },
            ..Default::default()
        };
        let synth = generate(&p);
        let super::bench::GeometryRun { synced: run, truth, present: people_present, sync_err, clustering: with, secs } =
            super::bench::geometry_run(&synth)?;
        let (synced, tracklets) = (&run.scene, &run.tracklets);
        let job = troupe::job::Job::default();
        let cp = troupe::cluster::ClusterParams::default();
        let off = troupe::cluster::ClusterParams {
            reentry: troupe::cluster::reentry::ReentryParams { max_doubt: 0.0 },
            ..cp.clone()
        };
        let without =
            troupe::cluster::identities_from_geometry(synced, tracklets, None, &off, &Default::default(), &job)?;
        // every link of the best assignment made, however unsure: what a human's answers can add
        let bold = troupe::cluster::ClusterParams {
            reentry: troupe::cluster::reentry::ReentryParams { max_doubt: 0.5 },
            ..cp.clone()
        };
        let map = troupe::cluster::identities_from_geometry(synced, tracklets, None, &bold, &Default::default(), &job)?;
        let a = troupe::eval::association(&truth, &with.rows);
        let b = troupe::eval::association(&truth, &without.rows);
        let m = troupe::eval::association(&truth, &map.rows);
        println!(
            "{seed:>9} {cams:>4} {frames:>6} {people:>5}+{bystanders} {occluders:>4} {per_actor:>5} {:>7.4} {:>8.4} {:>8.4} {:>5} / {:<3} {:>8.1}% {:>8} {:>6} {:>9.2} {secs:>7.2}",
            a.ari,
            b.ari,
            m.ari,
            a.clusters,
            people_present,
            a.assigned_pct,
            with.reentries.joins(),
            with.reentries.undecided(),
            sync_err,
        );
        rows.push(Row { ari: a.ari, without: b.ari, map: m.ari, over: a.clusters as i64 - people_present as i64 });
    }
    let stats = |v: Vec<f64>| {
        let mut v = v;
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v[0])
    };
    let (med, worst) = stats(rows.iter().map(|r| r.ari).collect());
    let (med0, worst0) = stats(rows.iter().map(|r| r.without).collect());
    let (med_map, worst_map) = stats(rows.iter().map(|r| r.map).collect());
    let over_max = rows.iter().map(|r| r.over).max().unwrap_or(0);
    let over_med = {
        let mut v: Vec<i64> = rows.iter().map(|r| r.over).collect();
        v.sort();
        v[v.len() / 2]
    };
    println!(
        "\n{n} scenes: ARI median {med:.4} / worst {worst:.4} (without re-identification {med0:.4} / {worst0:.4}; every link of the best assignment, however unsure, \
         {med_map:.4} / {worst_map:.4}); \
         clusters − people median {over_med:+} / most {over_max:+}"
    );
    Ok(())
}
