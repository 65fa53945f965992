//! `troupe bench --selfcal N`: self-calibration over a fresh random matrix of the sync issue's
//! scenes (6–10 cameras, 8–14 people and up to two bystanders, offsets up to 60 frames,
//! detections that err as OpenPose does), every scene stripped of its calibration as a user's
//! JSON-only folder would be, then run through tracklets and sync as `troupe run` runs them. Per
//! scene, against the generator's cameras: how many cameras were placed; the reprojection of the
//! true 3D joints through the estimated cameras (the truth carried into the estimate's frame by
//! the similarity that best maps the estimated camera centres onto the true ones); the camera
//! centres' error after that similarity, as a share of the scene's size (the largest distance
//! between two cameras); the metric scale the people's stature gave (that similarity's scale, 1
//! when right); the focal lengths' error; and the association and 3D of the whole run, beside the
//! same scene run with its true calibration (3D scored after the similarity to the truth).

use std::sync::{atomic::AtomicBool, mpsc::channel, Arc};
use troupe::geometry::{project_pose, similarity_fit};
use troupe::synth::{generate, pose_joints, write_scene, NoiseModel, Rng, SynthParams};

struct Row {
    reprojection_px: f64,
    centre_pct: f64,
    scale_error_pct: f64,
    focal_pct: f64,
    /// Cameras sync placed, and the share of them self-calibration placed.
    synced: usize,
    placed_of_synced: f64,
    ari: f64,
    ari_calibrated: f64,
    mpjpe_mm: f64,
    mpjpe_calibrated_mm: f64,
}

pub fn selfcal(n: usize, seed: Option<u64>, noise: NoiseModel) -> anyhow::Result<()> {
    let first = super::bench::first_seed(seed);
    let mut pick = Rng::new(first);
    println!(
        "{:>9} {:>4} {:>6} {:>7} {:>7} {:>9} {:>9} {:>8} {:>8} {:>7} {:>7} {:>8} {:>8} {:>7}",
        "seed",
        "cams",
        "people",
        "synced",
        "placed",
        "reproj px",
        "centre %",
        "scale %",
        "focal %",
        "ARI",
        "(calib)",
        "MPJPE mm",
        "(calib)",
        "run s"
    );
    let mut rows = Vec::new();
    for i in 0..n {
        let seed = first * 1000 + i as u64;
        let mut span = |lo: usize, hi: usize| lo + pick.below(hi - lo + 1);
        let cams = span(6, 10);
        let people = span(8, 14);
        let bystanders = span(0, 2);
        let p = SynthParams {
            seed,
            people,
            bystanders,
            cameras: cams,
            frames: 300,
            max_offset: 60,
            noise: noise.clone(),
            ..Default::default()
        };
        let synth = generate(&p);
        // the same scene with its calibration, for the baseline, and without
        let (with, without) = (tempfile::tempdir()?, tempfile::tempdir()?);
        write_scene(&synth, with.path())?;
        write_scene(&synth, without.path())?;
        std::fs::remove_dir_all(without.path().join("calibration"))?;
        let t = std::time::Instant::now();
        let (scene, outputs) = run_everything(without.path())?;
        let seconds = t.elapsed().as_secs_f64();
        let synced = scene
            .cameras
            .iter()
            .filter(|c| outputs.sync.as_ref().is_some_and(|s| s.offsets.get(&c.name).copied().flatten().is_some()))
            .count();
        let est = outputs.cameras.clone().unwrap_or_else(|| scene.cameras.clone());
        let placed: Vec<usize> = (0..cams).filter(|&c| est[c].calibrated).collect();
        let row = evaluate(&synth, &est, &placed);
        let scored = troupe::eval::evaluate(&scene, &without.path().join("troupe"))?;
        let (calibrated_scene, _) = run_everything(with.path())?;
        let baseline = troupe::eval::evaluate(&calibrated_scene, &with.path().join("troupe"))?;
        let ari = |e: &troupe::eval::EvalReport| e.association.as_ref().map_or(f64::NAN, |a| a.ari);
        let mpjpe = |e: &troupe::eval::EvalReport| match &e.skeletons {
            Ok(v) if !v.is_empty() => 1000.0 * v.iter().map(|p| p.mpjpe).sum::<f64>() / v.len() as f64,
            _ => f64::INFINITY,
        };
        let show = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
        println!(
            "{seed:>9} {cams:>4} {:>6} {synced:>5}/{cams:<2} {:>4}/{cams:<2} {:>9} {:>9} {:>8} {:>8} {:>7.3} {:>7.3} {:>8.1} {:>8.1} {seconds:>7.1}",
            format!("{people}+{bystanders}"),
            placed.len(),
            show(row.as_ref().map(|r| r.reprojection_px)),
            show(row.as_ref().map(|r| r.centre_pct)),
            show(row.as_ref().map(|r| r.scale_error_pct)),
            show(row.as_ref().map(|r| r.focal_pct)),
            ari(&scored),
            ari(&baseline),
            mpjpe(&scored),
            mpjpe(&baseline),
        );
        let mut r = row.unwrap_or(Row {
            reprojection_px: f64::INFINITY,
            centre_pct: f64::INFINITY,
            scale_error_pct: f64::INFINITY,
            focal_pct: f64::INFINITY,
            synced: 0,
            placed_of_synced: 0.0,
            ari: 0.0,
            ari_calibrated: 0.0,
            mpjpe_mm: f64::INFINITY,
            mpjpe_calibrated_mm: f64::INFINITY,
        });
        (r.ari, r.ari_calibrated, r.mpjpe_mm, r.mpjpe_calibrated_mm) =
            (ari(&scored), ari(&baseline), mpjpe(&scored), mpjpe(&baseline));
        r.synced = synced;
        r.placed_of_synced = if synced > 0 { placed.len() as f64 / synced as f64 } else { 0.0 };
        rows.push(r);
    }
    println!("\n{n} scenes (first seed {first}); median and worst over the scenes");
    let col = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    super::bench::print_median_worst("cameras placed (share of the synchronised)", col(&|r| r.placed_of_synced), true);
    // the calibration itself, where sync gave it three cameras or more to work with
    let calibrated: Vec<&Row> = rows.iter().filter(|r| r.synced >= 3).collect();
    println!("calibration figures over the {} scenes sync placed three cameras or more of:", calibrated.len());
    let col = |f: &dyn Fn(&Row) -> f64| calibrated.iter().map(|r| f(r)).collect::<Vec<f64>>();
    super::bench::print_median_worst(
        "reprojection of the true joints (px, median)",
        col(&|r| r.reprojection_px),
        false,
    );
    super::bench::print_median_worst("camera centres (% of scene size, worst cam)", col(&|r| r.centre_pct), false);
    super::bench::print_median_worst("metric scale error (%, |s − 1|)", col(&|r| r.scale_error_pct.abs()), false);
    super::bench::print_median_worst("focal length error (%, median cam)", col(&|r| r.focal_pct), false);
    println!("the whole run, over all {n} scenes:");
    let col = |f: &dyn Fn(&Row) -> f64| rows.iter().map(f).collect::<Vec<f64>>();
    super::bench::print_median_worst("association ARI, self-calibrated", col(&|r| r.ari), true);
    super::bench::print_median_worst("association ARI, the true calibration", col(&|r| r.ari_calibrated), true);
    super::bench::print_median_worst("MPJPE mm, self-calibrated (after similarity)", col(&|r| r.mpjpe_mm), false);
    super::bench::print_median_worst("MPJPE mm, the true calibration", col(&|r| r.mpjpe_calibrated_mm), false);
    Ok(())
}

/// The scene in `dir` run through every stage as `troupe run` runs it.
fn run_everything(dir: &std::path::Path) -> anyhow::Result<(troupe::scene::Scene, troupe::pipeline::StageOutputs)> {
    let scene = troupe::ingest::open_scene(dir)?;
    let (tx, _rx) = channel();
    let o = troupe::pipeline::run(
        &scene,
        &dir.join("troupe"),
        &troupe::pipeline::Stage::ALL,
        &Default::default(),
        &tx,
        Arc::new(AtomicBool::new(false)),
    )?;
    Ok((scene, o))
}

/// The figures of one scene; `None` with fewer than three placed cameras (no similarity to fit).
fn evaluate(synth: &troupe::synth::SynthScene, est: &[troupe::scene::Camera], placed: &[usize]) -> Option<Row> {
    let truth = &synth.cameras;
    let src: Vec<_> = placed.iter().map(|&c| est[c].pose(0).centre()).collect();
    let dst: Vec<_> = placed.iter().map(|&c| truth[c].pose(0).centre()).collect();
    let (s, r, t) = similarity_fit(&src, &dst)?;
    let mut size: f64 = 0.0;
    for a in truth {
        for b in truth {
            size = size.max((a.pose(0).centre() - b.pose(0).centre()).norm());
        }
    }
    if std::env::var_os("TROUPE_DEBUG_SELFCAL").is_some() {
        for (k, &c) in placed.iter().enumerate() {
            eprintln!(
                "  {}: focal {:.0} vs {:.0}, centre off {:.2} m, k1 {:.3} vs {:.3}, pp {:.0},{:.0} vs {:.0},{:.0}",
                truth[c].name,
                est[c].k[(0, 0)],
                truth[c].k[(0, 0)],
                (s * (r * src[k]) + t - dst[k]).norm(),
                est[c].distortion.coeffs[0],
                truth[c].distortion.coeffs[0],
                est[c].k[(0, 2)],
                est[c].k[(1, 2)],
                truth[c].k[(0, 2)],
                truth[c].k[(1, 2)]
            );
        }
    }
    let centre_pct = src.iter().zip(&dst).map(|(a, b)| 100.0 * (s * (r * a) + t - b).norm() / size).fold(0.0, f64::max);
    // the true joints, every 5th reference frame, through both cameras
    let layout = synth.params.layout;
    let (lo, hi) = synth.reference_range();
    let mut errors = Vec::new();
    for person in &synth.people {
        for f in (lo..=hi).step_by(5) {
            let time = synth.reference_time(f);
            if !person.present(time) {
                continue;
            }
            for x in pose_joints(&person.body, &person.at(time)).for_layout(layout) {
                let x_est = r.transpose() * (x - t) / s;
                for &c in placed {
                    let (tc, ec) = (&truth[c], &est[c]);
                    let Some(p) = project_pose(tc, tc.pose(0), x) else { continue };
                    if p.x < 0.0 || p.y < 0.0 || p.x > tc.width as f64 || p.y > tc.height as f64 {
                        continue;
                    }
                    if let Some(q) = project_pose(ec, ec.pose(0), x_est) {
                        errors.push((p - q).norm());
                    } else {
                        errors.push(f64::INFINITY);
                    }
                }
            }
        }
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
    };
    let focal = placed.iter().map(|&c| 100.0 * (est[c].k[(0, 0)] / truth[c].k[(0, 0)] - 1.0).abs()).collect();
    Some(Row {
        reprojection_px: median(errors),
        centre_pct,
        scale_error_pct: 100.0 * (s - 1.0),
        focal_pct: median(focal),
        synced: 0,
        placed_of_synced: 0.0,
        ari: f64::NAN,
        ari_calibrated: f64::NAN,
        mpjpe_mm: f64::NAN,
        mpjpe_calibrated_mm: f64::NAN,
    })
}
