//! `troupe bench --skeletons N`: the 3D stage over a fresh random matrix of scenes — 6–10 cameras,
//! 8–14 people and a bystander, 150–300 frames, one to three shelves and pillars, detections that
//! err as OpenPose does on a crowded studio — with sync and association from the truth, so that
//! what is measured is the 3D stage alone. Per scene: completeness (presence frames with every
//! joint), PCP in the Shelf/Campus protocol and MPJPE of the complete solve and of the paper's
//! per-frame baseline; then the median and the worst. The seeds come from the clock unless
//! `--seed` fixes the first; each scene's seed is printed so that it can be rerun.

use std::collections::BTreeSet;
use std::time::Instant;
use troupe::recon3d::{skeleton_rows, solve_people, triangulate_people, ReconParams};
use troupe::synth::{generate, write_scene, NoiseModel, Rng, SynthParams};

struct Row {
    complete: f64,
    pcp: f64,
    mpjpe_mm: f64,
    base_pcp: f64,
    base_mpjpe_mm: f64,
    bone_dev_mm: f64,
    seconds: f64,
}

/// `cameras`: every scene with this many cameras instead of 6–10.
pub fn skeletons(
    n: usize,
    seed: Option<u64>,
    noise: NoiseModel,
    max_occluders: usize,
    cameras: Option<usize>,
) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>8} {:>4} {:>6} {:>6} {:>4} {:>9} {:>8} {:>9} {:>9} {:>10} {:>9} {:>7}",
        "seed",
        "cams",
        "people",
        "frames",
        "occl",
        "complete",
        "PCP",
        "MPJPE mm",
        "base PCP",
        "base MPJPE",
        "bone mm",
        "solve s"
    );
    let mut rows = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let cams = 6 + pick.below(5);
        let cams = cameras.unwrap_or(cams);
        let people = 8 + pick.below(7);
        let frames = 150 + 30 * pick.below(6);
        let occluders = if max_occluders == 0 { 0 } else { 1 + pick.below(max_occluders) };
        let p = SynthParams {
            seed,
            people,
            bystanders: 1,
            cameras: cams,
            frames,
            noise: noise.clone(),
            occluders,
            ..Default::default()
        };
        let dir = tempfile::tempdir()?;
        let synth = generate(&p);
        write_scene(&synth, dir.path())?;
        let mut scene = troupe::ingest::open_scene(dir.path())?;
        scene.timeline.offsets = synth.offsets.iter().map(|o| Some(*o as f64)).collect();
        let layout = scene.layout.expect("synth writes a layout");
        let ids = synth.truth_identities();
        let truth = troupe::io::truth_csv::read_skeletons(&dir.path().join("gt/skeletons3d.csv"))?;
        let present = troupe::recon3d::presence(&scene, &ids);
        let score = |params: &ReconParams| {
            let t = Instant::now();
            let init = triangulate_people(&scene, &ids, params);
            let solved = solve_people(&scene, &ids, &init, params);
            let seconds = t.elapsed().as_secs_f64();
            let complete: BTreeSet<(i64, i64)> = solved
                .iter()
                .flat_map(|(p, s)| {
                    s.track.iter().filter(|(_, v)| v.iter().all(Option::is_some)).map(move |(t, _)| (*p, *t))
                })
                .collect();
            let covered = present.iter().filter(|k| complete.contains(k)).count();
            let rows = skeleton_rows(&solved, layout);
            let pcp = troupe::eval::protocol_pcp(&rows, &truth, &present).average;
            let acc = troupe::eval::skeleton_accuracy(&rows, &truth, layout);
            let mpjpe = 1000.0 * acc.iter().map(|a| a.mpjpe).sum::<f64>() / acc.len().max(1) as f64;
            let bone: Vec<f64> = solved
                .iter()
                .map(|(p, s)| troupe::recon3d::person_stats(&scene, &ids, *p, &s.track, layout).bone_length_deviation)
                .collect();
            let bone = 1000.0 * bone.iter().sum::<f64>() / bone.len().max(1) as f64;
            if std::env::var_os("TROUPE_DEBUG").is_some() {
                support_breakdown(&rows, &truth, &acc);
            }
            (100.0 * covered as f64 / present.len().max(1) as f64, pcp, mpjpe, bone, seconds)
        };
        let (complete, pcp, mpjpe_mm, bone_dev_mm, seconds) = score(&ReconParams::default());
        let (_, base_pcp, base_mpjpe_mm, _, _) = score(&ReconParams { baseline_only: true, ..ReconParams::default() });
        println!(
            "{seed:>8} {cams:>4} {people:>6} {frames:>6} {occluders:>4} {complete:>8.2}% {pcp:>7.2}% {mpjpe_mm:>9.1} {base_pcp:>8.2}% {base_mpjpe_mm:>10.1} {bone_dev_mm:>9.1} {seconds:>7.2}"
        );
        rows.push(Row { complete, pcp, mpjpe_mm, base_pcp, base_mpjpe_mm, bone_dev_mm, seconds });
    }
    let stat = |name: &str, v: Vec<f64>, higher_is_better: bool| {
        let (median, worst) = super::bench::median_worst(v, higher_is_better);
        println!("{name:<28} median {median:>8.2}   worst {worst:>8.2}");
    };
    println!("\n{} scenes (first seed {first}):", rows.len());
    if rows.is_empty() {
        return Ok(());
    }
    stat("complete frames (%)", rows.iter().map(|r| r.complete).collect(), true);
    stat("protocol PCP (%)", rows.iter().map(|r| r.pcp).collect(), true);
    stat("MPJPE (mm)", rows.iter().map(|r| r.mpjpe_mm).collect(), false);
    stat("baseline protocol PCP (%)", rows.iter().map(|r| r.base_pcp).collect(), true);
    stat("baseline MPJPE (mm)", rows.iter().map(|r| r.base_mpjpe_mm).collect(), false);
    stat("bone-length deviation (mm)", rows.iter().map(|r| r.bone_dev_mm).collect(), false);
    stat("solve (s)", rows.iter().map(|r| r.seconds).collect(), false);
    Ok(())
}

/// (TROUPE_DEBUG) Error of the joints by how many views support them, against the truth person
/// each reconstructed person was matched to.
fn support_breakdown(
    rows: &[troupe::io::truth_csv::SkeletonRow],
    truth: &[troupe::io::truth_csv::SkeletonRow],
    acc: &[troupe::eval::PersonAccuracy],
) {
    let matched: std::collections::HashMap<i64, i64> = acc.iter().map(|a| (a.person, a.truth)).collect();
    let at: std::collections::HashMap<(i64, i64, &str), [f64; 3]> =
        truth.iter().map(|r| ((r.person, r.frame, r.joint.as_str()), r.xyz)).collect();
    let mut by: std::collections::BTreeMap<(u32, String), Vec<f64>> = Default::default();
    let mut dz: std::collections::BTreeMap<(u32, String), Vec<f64>> = Default::default();
    for r in rows {
        let (Some(t), Some((v, _))) = (matched.get(&r.person), r.support) else { continue };
        let Some(x) = at.get(&(*t, r.frame, r.joint.as_str())) else { continue };
        let e = ((r.xyz[0] - x[0]).powi(2) + (r.xyz[1] - x[1]).powi(2) + (r.xyz[2] - x[2]).powi(2)).sqrt();
        let part = r.joint.trim_start_matches(['L', 'R']).to_string();
        dz.entry((v.min(2), part.clone())).or_default().push(r.xyz[2] - x[2]);
        by.entry((v.min(2), part)).or_default().push(e);
    }
    // (mm at the 10th, 50th and 90th percentile)
    let mm = |e: &mut Vec<f64>, q: usize| {
        e.sort_by(f64::total_cmp);
        1000.0 * e[e.len() * q / 100]
    };
    for ((v, part), mut e) in dz {
        let (p10, p50, p90) = (mm(&mut e, 10), mm(&mut e, 50), mm(&mut e, 90));
        println!("    dz views {v} {part:<10} p10 {p10:>6.1} median {p50:>6.1} p90 {p90:>6.1} mm");
    }
    for ((v, part), mut e) in by {
        e.sort_by(f64::total_cmp);
        let n = e.len();
        println!(
            "    views {}{:<2} {part:<10} {n:>7} joints   median {:>6.1} mm   90 % {:>6.1} mm",
            v,
            if v == 2 { "+" } else { "" },
            1000.0 * e[n / 2],
            1000.0 * e[n * 9 / 10]
        );
    }
}
