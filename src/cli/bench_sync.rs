//! `troupe bench --sync N`: synchronisation over a fresh random matrix of scenes — calibrated and
//! not (every other scene loses its calibration, as a user's JSON-only folder would), 3–12 cameras,
//! 2–20 people and up to two bystanders, unknown offsets up to 3 s, detections that err as OpenPose
//! does (or the target range, or crowds of 21–60 with occluders) — and, per camera, the reported offset and confidence against the truth. What it answers:
//! does the confidence mean what it says? The reliability table bins the cameras by confidence and
//! gives, per bin, the share within one frame of the truth; a camera reported with confidence
//! ≥ 0.9 and more than a frame off is the failure that matters, and each one is listed.

use troupe::job::Job;
use troupe::synth::{generate, write_scene, NoiseModel, Rng, SynthParams};

/// One camera of one scene.
struct Cam {
    seed: u64,
    calibrated: bool,
    name: String,
    /// |estimated − true| in frames, `None` when sync left it unsynchronised.
    error: Option<f64>,
    confidence: f64,
}

/// The matrix's ranges (inclusive).
pub struct Range {
    pub cameras: (usize, usize),
    pub people: (usize, usize),
    pub max_offset: usize,
    /// Large static occluders per scene (drawn only where the most is above 0, so that the other
    /// ranges keep their scenes).
    pub occluders: (usize, usize),
}

impl Range {
    pub const WIDE: Range = Range { cameras: (3, 12), people: (2, 20), max_offset: 90, occluders: (0, 0) };
    /// The sync issue's "numbers to reach" scenes.
    pub const TARGET: Range = Range { cameras: (6, 10), people: (8, 14), max_offset: 60, occluders: (0, 0) };
    /// Crowds up to the paper's 60 people: there a stranger agrees with almost anyone by chance.
    pub const CROWD: Range = Range { cameras: (3, 12), people: (21, 60), max_offset: 90, occluders: (0, 2) };
}

/// `calibration`: `Some(true)` only calibrated scenes, `Some(false)` only uncalibrated, `None` both.
pub fn sync(
    n: usize,
    seed: Option<u64>,
    noise: NoiseModel,
    cameras: Option<usize>,
    calibration: Option<bool>,
    range: Range,
) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>9} {:>5} {:>4} {:>6} {:>6} {:>7} {:>8} {:>9} {:>10} {:>7}",
        "seed", "calib", "cams", "people", "offset", "synced", "≤1 frame", "max err", "min conf≥.9", "sync s"
    );
    let mut all: Vec<Cam> = Vec::new();
    let mut scenes_all_within = 0;
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let calibrated = calibration.unwrap_or(i % 2 == 0);
        let mut span = |(lo, hi): (usize, usize)| lo + pick.below(hi - lo + 1);
        let cams = cameras.unwrap_or_else(|| span(range.cameras));
        let people = span(range.people);
        let occluders = if range.occluders.1 > 0 { span(range.occluders) } else { 0 };
        let bystanders = pick.below(3);
        let max_offset = range.max_offset;
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames: 300,
            max_offset,
            occluders,
            noise: noise.clone(),
            ..Default::default()
        };
        let dir = tempfile::tempdir()?;
        let synth = generate(&p);
        write_scene(&synth, dir.path())?;
        if !calibrated {
            std::fs::remove_dir_all(dir.path().join("calibration"))?;
        }
        let scene = troupe::ingest::open_scene(dir.path())?;
        let job = Job::default();
        let tp = troupe::track2d::TrackletParams { no_pixels: true, ..Default::default() };
        let tracklets = troupe::track2d::tracklets(&scene, &tp, &job).expect("not cancelled")?;
        let t = std::time::Instant::now();
        let r = troupe::sync::synchronise_robust(&scene, &tracklets, None, &Default::default(), &job)
            .expect("not cancelled");
        let seconds = t.elapsed().as_secs_f64();
        let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        // both timelines re-referenced to the first synchronised camera (right by definition: its
        // confidence says how well the others are tied to it)
        let first = names.iter().position(|n| r.offsets[n].is_some());
        let mut mine = Vec::new();
        for (c, name) in names.iter().enumerate() {
            let error = first.and_then(|k| {
                let truth = (synth.offsets[c] - synth.offsets[k]) as f64;
                Some(((r.offsets[name]? - r.offsets[&names[k]]?) - truth).abs())
            });
            mine.push(Cam { seed, calibrated, name: name.clone(), error, confidence: r.confidence[name] });
        }
        if std::env::var_os("TROUPE_DEBUG_SYNC").is_some() {
            for c in &mine {
                eprintln!("  {} error {:?} confidence {:.4}", c.name, c.error, c.confidence);
            }
            for pr in &r.pairs {
                let (a, b) =
                    (names.iter().position(|n| *n == pr.cameras[0]), names.iter().position(|n| *n == pr.cameras[1]));
                let truth = (synth.offsets[b.unwrap()] - synth.offsets[a.unwrap()]) as f64;
                eprintln!(
                    "  pair {}-{}: truth {truth:+.0} offset {:?} used {} triples {} confirmed {}",
                    pr.cameras[0], pr.cameras[1], pr.offset, pr.used, pr.triples, pr.confirmed
                );
            }
        }
        let synced = mine.iter().filter(|c| c.error.is_some()).count();
        let within = mine.iter().filter(|c| c.error.is_some_and(|e| e <= 1.0)).count();
        if within == cams {
            scenes_all_within += 1;
        }
        let max_err = mine.iter().filter_map(|c| c.error).fold(0.0, f64::max);
        let confident_worst = mine
            .iter()
            .filter(|c| c.confidence >= 0.9)
            .filter_map(|c| c.error)
            .fold(f64::NAN, |a: f64, b| if a.is_nan() { b } else { a.max(b) });
        println!(
            "{seed:>9} {:>5} {cams:>4} {:>6} {max_offset:>6} {synced:>4}/{cams:<2} {within:>5}/{cams:<2} {max_err:>9.2} {:>10} {seconds:>7.1}",
            if calibrated { "yes" } else { "no" },
            format!("{people}+{bystanders}"),
            if confident_worst.is_nan() { "-".to_string() } else { format!("{confident_worst:.2}") },
        );
        all.extend(mine);
    }
    println!("\n{n} scenes (first seed {first}); every camera within 1 frame in {scenes_all_within} of them");
    for (label, filter) in [("calibrated", Some(true)), ("uncalibrated", Some(false)), ("all", None)] {
        let cams: Vec<&Cam> = all.iter().filter(|c| filter.is_none_or(|f| c.calibrated == f)).collect();
        if cams.is_empty() {
            continue;
        }
        println!("\n{label}: {} cameras", cams.len());
        println!("{:<16} {:>8} {:>14} {:>16}", "confidence", "cameras", "synchronised", "within 1 frame");
        for (lo, hi) in [(0.0, 0.5), (0.5, 0.9), (0.9, 0.99), (0.99, 1.01)] {
            let bin: Vec<&&Cam> = cams.iter().filter(|c| c.confidence >= lo && c.confidence < hi).collect();
            let synced: Vec<f64> = bin.iter().filter_map(|c| c.error).collect();
            let within = synced.iter().filter(|e| **e <= 1.0).count();
            println!(
                "{:<16} {:>8} {:>14} {:>15}",
                format!("[{lo:.2}, {:.2})", hi.min(1.0)),
                bin.len(),
                synced.len(),
                if synced.is_empty() {
                    "-".to_string()
                } else {
                    format!("{:.1} %", 100.0 * within as f64 / synced.len() as f64)
                }
            );
        }
    }
    let wrong: Vec<&Cam> = all.iter().filter(|c| c.confidence >= 0.9 && c.error.is_some_and(|e| e > 1.0)).collect();
    println!("\nreported with confidence ≥ 0.9 and more than 1 frame off: {}", wrong.len());
    for c in wrong {
        println!(
            "  seed {} {} ({}): {:.2} frames off at confidence {:.3}",
            c.seed,
            c.name,
            if c.calibrated { "calibrated" } else { "uncalibrated" },
            c.error.unwrap_or(f64::NAN),
            c.confidence
        );
    }
    Ok(())
}
