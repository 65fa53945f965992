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
    // (confidence, error m) of every solved joint matched to a true one, over the whole matrix
    let mut by_confidence: Vec<(f64, f64)> = Vec::new();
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
            let errors = joint_errors(&rows, &truth, &acc);
            (100.0 * covered as f64 / present.len().max(1) as f64, pcp, mpjpe, bone, seconds, errors)
        };
        let (complete, pcp, mpjpe_mm, bone_dev_mm, seconds, errors) = score(&ReconParams::default());
        by_confidence.extend(errors);
        let (_, base_pcp, base_mpjpe_mm, _, _, _) =
            score(&ReconParams { baseline_only: true, ..ReconParams::default() });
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
    confidence_table(&mut by_confidence);
    Ok(())
}

/// Each solved joint of `rows` whose person was matched to a true one, with the true position.
fn matched_joints<'r>(
    rows: &'r [troupe::io::truth_csv::SkeletonRow],
    truth: &[troupe::io::truth_csv::SkeletonRow],
    acc: &[troupe::eval::PersonAccuracy],
) -> Vec<(&'r troupe::io::truth_csv::SkeletonRow, [f64; 3])> {
    let matched: std::collections::HashMap<i64, i64> = acc.iter().map(|a| (a.person, a.truth)).collect();
    let at: std::collections::HashMap<(i64, i64, &str), [f64; 3]> =
        truth.iter().map(|r| ((r.person, r.frame, r.joint.as_str()), r.xyz)).collect();
    rows.iter().filter_map(|r| Some((r, *at.get(&(*matched.get(&r.person)?, r.frame, r.joint.as_str()))?))).collect()
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

/// (confidence, error in m) of each matched solved joint.
fn joint_errors(
    rows: &[troupe::io::truth_csv::SkeletonRow],
    truth: &[troupe::io::truth_csv::SkeletonRow],
    acc: &[troupe::eval::PersonAccuracy],
) -> Vec<(f64, f64)> {
    matched_joints(rows, truth, acc).into_iter().filter_map(|(r, x)| Some((r.support?.1, distance(r.xyz, x)))).collect()
}

/// What the `confidence` column means on this matrix: per band, the joints' median and 90th
/// percentile error and the share within 5 and 10 cm of the truth.
fn confidence_table(pairs: &mut [(f64, f64)]) {
    println!("\nthe confidence column against the error, over the matrix:");
    println!(
        "{:>14} {:>9} {:>10} {:>10} {:>8} {:>8}",
        "confidence", "joints", "median mm", "90 % mm", "≤ 5 cm", "≤ 10 cm"
    );
    let bands = [(0.0, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.01)];
    for (lo, hi) in bands {
        let mut e: Vec<f64> = pairs.iter().filter(|(c, _)| *c >= lo && *c < hi).map(|(_, e)| *e).collect();
        if e.is_empty() {
            continue;
        }
        e.sort_by(f64::total_cmp);
        let n = e.len();
        let within = |d: f64| 100.0 * e.iter().filter(|x| **x <= d).count() as f64 / n as f64;
        println!(
            "{:>14} {n:>9} {:>10.1} {:>10.1} {:>7.1}% {:>7.1}%",
            if hi > 1.0 { format!("[{lo:.2}, 1]") } else { format!("[{lo:.2}, {hi:.2})") },
            1000.0 * e[n / 2],
            1000.0 * e[n * 9 / 10],
            within(0.05),
            within(0.10)
        );
    }
}

/// (TROUPE_DEBUG) Error of the joints by how many views support them, against the truth person
/// each reconstructed person was matched to.
fn support_breakdown(
    rows: &[troupe::io::truth_csv::SkeletonRow],
    truth: &[troupe::io::truth_csv::SkeletonRow],
    acc: &[troupe::eval::PersonAccuracy],
) {
    let mut by: std::collections::BTreeMap<(u32, String), Vec<f64>> = Default::default();
    let mut dz: std::collections::BTreeMap<(u32, String), Vec<f64>> = Default::default();
    for (r, x) in matched_joints(rows, truth, acc) {
        let Some((v, _)) = r.support else { continue };
        let e = distance(r.xyz, x);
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
