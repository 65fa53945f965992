//! `troupe bench`: times the stages on synthetic scenes of a stated size. Figures go to BENCHMARKS.md.

use std::time::Instant;
use troupe::job::Job;
use troupe::synth::{generate, write_scene, SynthParams};

#[derive(clap::Args)]
pub struct BenchArgs {
    /// Smaller scenes (a quick check that the benchmark runs).
    #[arg(long)]
    quick: bool,
    /// Only the descriptor and adaptation section.
    #[arg(long)]
    descriptors_only: bool,
    /// Only the cut's dynamic programme (10 cameras × 10 000 frames of seeded costs).
    #[arg(long)]
    cut: bool,
    /// Only the review window's UI frame time and playback rate (6 × 1080p cameras from proxies).
    #[arg(long)]
    gui: bool,
    /// Also time this ONNX ReID model in the descriptor section.
    #[arg(long)]
    reid_model: Option<std::path::PathBuf>,
    /// Only the 3D solve: write each person's reconstruct problem to this folder for
    /// `benches/recon3d_scipy.py` and time troupe's solve of the same problems.
    #[arg(long, value_name = "DIR")]
    scipy: Option<std::path::PathBuf>,
    /// Only the 3D stage over N fresh random scenes (real-detector errors, occluders; median and
    /// worst of completeness, protocol PCP and MPJPE, beside the per-frame baseline).
    #[arg(long, value_name = "N")]
    skeletons: Option<usize>,
    /// Only synchronisation over N fresh random scenes (calibrated and not, 3–12 cameras, 2–20
    /// people, offsets up to 3 s): per camera the error against the reported confidence, and the
    /// reliability table (share within 1 frame per confidence bin).
    #[arg(long, value_name = "N")]
    sync: Option<usize>,
    /// Only self-calibration over N fresh random uncalibrated scenes (6–10 cameras, 8–14 people,
    /// offsets up to 60 frames): cameras placed, reprojection of the true joints, camera centres,
    /// metric scale and focal lengths against the generator's cameras.
    #[arg(long, value_name = "N")]
    selfcal: Option<usize>,
    /// Only the appearance path over N fresh random scenes with descriptors made from the truth
    /// and degraded in steps: the oracle curve (cluster quality against cross-view 1-NN), beside
    /// k-means told the number of people and geometry.
    #[arg(long, value_name = "N")]
    appearance: Option<usize>,
    /// Only re-identification across gaps over N fresh random scenes where every actor leaves
    /// all views and comes back (6–10 cameras, up to --frames frames, default 3 600): ARI with and
    /// without it, clusters against people, the joins made and the pairs left for a human.
    #[arg(long, value_name = "N")]
    away: Option<usize>,
    /// Only multi-view association by geometry over N fresh random calibrated scenes (3–12
    /// cameras, a quarter hand-held; crowds of 2–8, 9–20 and 21–60 actors in turn, at most
    /// --people with it; bystanders, occluders): ARI, clusters against people and the assigned
    /// share, beside the two-view graph; median and worst, overall and per crowd class.
    #[arg(long, value_name = "N")]
    association: Option<usize>,
    /// Only the multi-angle cut over N fresh random scenes (6–10 cameras, 8–14 people, occluders;
    /// three people followed in each): how often the chosen camera truly sees and faces the
    /// person, shot lengths, beside the paper's trellis; then the cut on a 10-camera × 10-minute take.
    #[arg(long, value_name = "N")]
    cuts: Option<usize>,
    /// Only the review queue over N fresh random scenes (long takes with absences, crowded
    /// crossings): a simulated annotator answers the queue's top decisions from the truth, ARI
    /// after 0, 5, 10, 20, 50 answers against random ones, the re-cluster time, the reliability table.
    #[arg(long, value_name = "N")]
    review: Option<usize>,
    /// Only sharding: the per-frame stages of this scene (with footage) run once and in chunks
    /// on 1 and 2 local workers, one CPU each — overhead, throughput, and that the merge equals the run.
    #[arg(long, value_name = "SCENE")]
    shard: Option<std::path::PathBuf>,
    /// With --shard: at least this many chunks (default 8).
    #[arg(long, default_value_t = 8)]
    chunks: usize,
    /// With --review: answers per scene (default 50).
    #[arg(long, default_value_t = 50)]
    answers: usize,
    /// With --review: also fit the calibration's Platt parameters on these scenes.
    #[arg(long)]
    fit: bool,
    /// Which scenes of the --sync matrix keep their calibration: both (alternating), yes or no.
    #[arg(long, default_value = "both")]
    calibration: String,
    /// The --sync matrix's ranges: wide (3–12 cameras, 2–20 people, offsets up to 90 frames),
    /// target (the sync issue's: 6–10 cameras, 8–14 people, offsets up to 60 frames) or crowd
    /// (3–12 cameras, 21–60 people, 0–2 occluders, offsets up to 90 frames).
    #[arg(long, default_value = "wide")]
    sync_range: String,
    /// The first seed of a random matrix (default: from the clock).
    #[arg(long)]
    seed: Option<u64>,
    /// The detector model of the random matrix: openpose (real-detector errors) or clean.
    #[arg(long, default_value = "openpose")]
    detector: String,
    /// The most occluders in a scene of the random matrix (each has 1 to this many; 0: none).
    #[arg(long, default_value_t = 3)]
    occluders: usize,
    /// People in the synthetic scenes (default 14; 6 with --quick).
    #[arg(long)]
    people: Option<usize>,
    /// Frames per camera (default 600; 120 with --quick).
    #[arg(long)]
    frames: Option<usize>,
    /// Cameras (default 10; 4 with --quick).
    #[arg(long)]
    cameras: Option<usize>,
}

/// The first seed of a random matrix: the one given, else from the clock (a fresh matrix each
/// run; each scene's seed is printed so that it can be rerun).
pub fn first_seed(seed: Option<u64>) -> u64 {
    seed.unwrap_or_else(|| {
        std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(1, |d| d.as_secs() % 1_000_000)
    })
}

/// The median and the worst of a matrix's figures (the lowest when higher is better, else the
/// highest). `v` must not be empty.
pub fn median_worst(mut v: Vec<f64>, higher_is_better: bool) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[v.len() / 2], if higher_is_better { v[0] } else { v[v.len() - 1] })
}

/// Prints one line of a matrix's summary: `name  median …  worst …`.
pub fn print_median_worst(name: &str, v: Vec<f64>, higher_is_better: bool) {
    let (median, worst) = median_worst(v, higher_is_better);
    println!("{name:<42} median {median:>8.2}   worst {worst:>8.2}");
}

/// A generated scene written to a temporary folder and run through sync as `troupe run` would:
/// the folder (kept alive), the scene with sync's offsets, the tracklets and sync's result.
pub struct Synced {
    pub dir: tempfile::TempDir,
    pub scene: troupe::scene::Scene,
    pub tracklets: Vec<troupe::io::truth_csv::Tracklet>,
    pub sync: troupe::sync::SyncResult,
}

pub fn synced(synth: &troupe::synth::SynthScene) -> anyhow::Result<Synced> {
    use std::sync::{atomic::AtomicBool, mpsc::channel, Arc};
    let dir = tempfile::tempdir()?;
    write_scene(synth, dir.path())?;
    let mut scene = troupe::ingest::open_scene(dir.path())?;
    let (tx, _rx) = channel();
    let out = dir.path().join("troupe");
    let params = troupe::pipeline::Params::default();
    let o = troupe::pipeline::run(
        &scene,
        &out,
        &[troupe::pipeline::Stage::Sync],
        &params,
        &tx,
        Arc::new(AtomicBool::new(false)),
    )?;
    let (tracklets, sync) = (o.tracklets.unwrap_or_default(), o.sync.expect("sync ran"));
    for c in 0..scene.cameras.len() {
        scene.timeline.offsets[c] = sync.offsets.get(&scene.cameras[c].name).copied().flatten();
    }
    Ok(Synced { dir, scene, tracklets, sync })
}

/// A generated scene synced and clustered by geometry with the default parameters, as the
/// association matrices measure it: the synced scene, the truth, the people in it, sync's worst
/// error, the clustering and its time.
pub struct GeometryRun {
    pub synced: Synced,
    pub truth: Vec<troupe::io::truth_csv::IdentityRow>,
    pub present: usize,
    pub sync_err: f64,
    pub clustering: troupe::cluster::Clustering,
    pub secs: f64,
}

pub fn geometry_run(synth: &troupe::synth::SynthScene) -> anyhow::Result<GeometryRun> {
    let synced = synced(synth)?;
    let sync_err = sync_error(synth, &synced.scene);
    let truth = synth.truth_identities();
    let present = people_present(&truth);
    let cp = troupe::cluster::ClusterParams::default();
    let t = Instant::now();
    let clustering = troupe::cluster::identities_from_geometry(
        &synced.scene,
        &synced.tracklets,
        None,
        &cp,
        &Default::default(),
        &Job::default(),
    )?;
    Ok(GeometryRun { synced, truth, present, sync_err, clustering, secs: t.elapsed().as_secs_f64() })
}

/// The worst error (reference frames) of the offsets sync found against the generator's.
pub fn sync_error(synth: &troupe::synth::SynthScene, synced: &troupe::scene::Scene) -> f64 {
    (0..synced.cameras.len())
        .filter_map(|c| Some((synced.timeline.offsets[c]? - synth.offsets[c] as f64).abs()))
        .fold(0.0f64, f64::max)
}

/// How many true people the truth's detections show.
pub fn people_present(truth: &[troupe::io::truth_csv::IdentityRow]) -> usize {
    truth.iter().filter(|r| r.person >= 0).map(|r| r.person).collect::<std::collections::HashSet<_>>().len()
}

fn time<T>(what: &str, f: impl FnOnce() -> T) -> (T, f64) {
    let t = Instant::now();
    let r = f();
    let s = t.elapsed().as_secs_f64();
    println!("{what:<58} {s:>8.3} s");
    (r, s)
}

pub fn bench(a: BenchArgs) -> anyhow::Result<()> {
    let (cams, frames, people) = if a.quick { (4, 120, 6) } else { (10, 600, 14) };
    let (cams, frames, people) = (a.cameras.unwrap_or(cams), a.frames.unwrap_or(frames), a.people.unwrap_or(people));
    println!("threads: {}", rayon::current_num_threads());
    if let Some(dir) = &a.scipy {
        return super::bench_recon3d::recon3d_vs_scipy(dir, people, frames, cams);
    }
    let noise = || match a.detector.as_str() {
        "openpose" => Ok(troupe::synth::NoiseModel::openpose_studio()),
        "clean" => Ok(troupe::synth::NoiseModel::default()),
        other => anyhow::bail!("--detector {other}: expected openpose or clean"),
    };
    if let Some(n) = a.skeletons {
        return super::bench_skeletons::skeletons(n, a.seed, noise()?, a.occluders, a.cameras);
    }
    if let Some(n) = a.appearance {
        return super::bench_appearance::appearance(n, a.seed, noise()?, a.occluders.min(2));
    }
    if let Some(n) = a.cuts {
        return super::bench_cut::cuts(n, a.seed, noise()?, a.occluders, a.quick);
    }
    if let Some(scene) = &a.shard {
        let extra: Vec<String> = match &a.reid_model {
            Some(m) => vec!["--reid-model".into(), m.display().to_string()],
            None => Vec::new(),
        };
        return super::bench_shard::shard(scene, a.chunks, &extra);
    }
    if let Some(n) = a.review {
        return super::bench_review::review(n, a.seed, noise()?, a.answers, a.fit);
    }
    if let Some(n) = a.association {
        return super::bench_association::association(n, a.seed, noise()?, a.people.unwrap_or(60));
    }
    if let Some(n) = a.away {
        return super::bench_away::away(n, a.seed, noise()?, a.frames.unwrap_or(3600));
    }
    if let Some(n) = a.selfcal {
        return super::bench_selfcal::selfcal(n, a.seed, noise()?);
    }
    if let Some(n) = a.sync {
        let calibration = match a.calibration.as_str() {
            "both" => None,
            "yes" => Some(true),
            "no" => Some(false),
            other => anyhow::bail!("--calibration {other}: expected both, yes or no"),
        };
        let range = match a.sync_range.as_str() {
            "wide" => super::bench_sync::Range::WIDE,
            "target" => super::bench_sync::Range::TARGET,
            "crowd" => super::bench_sync::Range::CROWD,
            other => anyhow::bail!("--sync-range {other}: expected wide, target or crowd"),
        };
        return super::bench_sync::sync(n, a.seed, noise()?, a.cameras, calibration, range);
    }
    if a.cut {
        cut_dp(a.quick);
        return Ok(());
    }
    if a.gui {
        return super::bench_gui::gui(a.quick);
    }
    if a.descriptors_only {
        return descriptors_and_adaptation(a.quick, a.reid_model.as_deref());
    }
    pixel_tracking(a.quick)?;
    descriptors_and_adaptation(a.quick, a.reid_model.as_deref())?;
    cut_dp(a.quick);
    for moving in [false, true] {
        let p = SynthParams {
            seed: 1,
            people,
            bystanders: 2,
            cameras: cams,
            frames,
            max_offset: 60,
            moving,
            ..Default::default()
        };
        let dir = tempfile::tempdir()?;
        let label =
            format!("{cams} cameras × {frames} frames × {people}+2 people{}", if moving { ", moving" } else { "" });
        println!("\n{label}");
        let (scene, _) = time("  synth (generate + write)", || {
            write_scene(&generate(&p), dir.path())?;
            troupe::ingest::open_scene(dir.path()).map_err(anyhow::Error::from)
        });
        let scene = scene?;
        let dets = scene.detection_count();
        let (tracklets, t_link) = time("  tracklets (JSON-only linking)", || {
            let p = troupe::track2d::TrackletParams { no_pixels: true, ..Default::default() };
            troupe::track2d::tracklets(&scene, &p, &Job::default()).expect("not cancelled").expect("no footage to fail")
        });
        println!("  {:<56} {:>8.0} detections/s", "", dets as f64 / t_link);
        let (sync, t_sync) = time("  sync stage (offset scan over [-120, 120], all pairs)", || {
            troupe::sync::synchronise(&scene, &tracklets, None, &Default::default(), &Job::default())
        });
        let sync = sync?;
        let pairs = cams * (cams - 1) / 2;
        println!("  {:<56} {:>8.1} pair-offsets/ms", "", (pairs * 241) as f64 / (t_sync * 1000.0));
        let mut synced = scene.clone();
        for (c, cam) in scene.cameras.iter().enumerate() {
            synced.timeline.offsets[c] = sync.offsets.get(&cam.name).copied().flatten();
        }
        let ids = time("  cluster (geometry: multi-view graph + merge)", || {
            troupe::cluster::identities_from_geometry(
                &synced,
                &tracklets,
                None,
                &Default::default(),
                &Default::default(),
                &Job::default(),
            )
        })
        .0?
        .rows;
        let rp = troupe::recon3d::ReconParams::default();
        let (init, _) = time("  reconstruct: per-frame RANSAC triangulation", || {
            troupe::recon3d::triangulate_people(&synced, &ids, &rp)
        });
        let (solved, _) = time("  reconstruct: spatiotemporal LM solve (all people)", || {
            troupe::recon3d::solve_people(&synced, &ids, &init, &rp)
        });
        let joints: usize =
            solved.values().map(|s| s.track.values().map(|v| v.iter().flatten().count()).sum::<usize>()).sum();
        println!("  {:<56} {:>8} people, {joints} joint positions", "", solved.len());
    }
    Ok(())
}

/// LK throughput: rendered 960×540 footage with 10 people; decode + pyramid + bidirectional LK of
/// keypoints and DoG points, per frame, on one core.
fn pixel_tracking(quick: bool) -> anyhow::Result<()> {
    let frames = if quick { 20 } else { 150 };
    let p = SynthParams { seed: 2, people: 10, bystanders: 0, cameras: 1, frames, render: true, ..Default::default() };
    let dir = tempfile::tempdir()?;
    write_scene(&generate(&p), dir.path())?;
    let scene = troupe::ingest::open_scene(dir.path())?;
    let src = scene.media[0].clone().expect("rendered");
    let dets = scene.poses[0].detection_count();
    println!("\nrendered 960×540, 10 people, {frames} frames, one camera (one core)");
    let pp = troupe::track2d::PixelParams::default();
    let (votes, s) = time("  decode + pyramids + LK votes (keypoints and DoG points)", || {
        troupe::track2d::camera_votes(&src, &scene.poses[0].frames, scene.layout, 0..usize::MAX, &pp, &Job::default())
    });
    let votes = votes.expect("not cancelled")?;
    let voted = votes.iter().flatten().filter(|v| v.iter().any(|x| matches!(x, troupe::track2d::Vote::To(_)))).count();
    println!(
        "  {:<56} {:>8.1} frames/s, {:.0} detections/s ({voted} of {dets} detections voted)",
        "",
        frames as f64 / s,
        dets as f64 / s
    );
    Ok(())
}

/// Descriptors/s of the built-in and (given) ONNX backbones on rendered footage, and the adapt
/// stage's training throughput in triplets/s.
fn descriptors_and_adaptation(quick: bool, reid: Option<&std::path::Path>) -> anyhow::Result<()> {
    let frames = if quick { 40 } else { 150 };
    let p = SynthParams {
        seed: 5,
        people: 6,
        bystanders: 1,
        cameras: 4,
        frames,
        render: true,
        width: 640,
        height: 360,
        ..Default::default()
    };
    let dir = tempfile::tempdir()?;
    write_scene(&generate(&p), dir.path())?;
    let scene = troupe::ingest::open_scene(dir.path())?;
    println!("\nrendered 640×360, 4 cameras × {frames} frames, 6+1 people");
    let (d, s) = time("  describe: built-in pose-guided (decode included)", || {
        troupe::descriptor::describe_scene(&scene, &Job::default())
    });
    let d = d.expect("not cancelled")?;
    println!("  {:<56} {:>8.0} descriptors/s", "", d.index.len() as f64 / s);
    if let Some(model) = reid {
        let card = troupe::descriptor::reid::ReidCard::new(model.to_path_buf());
        let workers = rayon::current_num_threads();
        let (o, s) = time("  describe: ONNX ReID, one session per core (decode included)", || {
            troupe::descriptor::reid::describe_scene_onnx(&scene, &card, workers, 9, &Job::default())
        });
        println!("  {:<56} {:>8.0} descriptors/s", "", o?.index.len() as f64 / s);
    }
    let tp = troupe::track2d::TrackletParams { no_pixels: true, ..Default::default() };
    let tracklets = troupe::track2d::tracklets(&scene, &tp, &Job::default()).expect("not cancelled")?;
    let sync = troupe::sync::synchronise(&scene, &tracklets, Some(&d), &Default::default(), &Job::default())
        .expect("not cancelled");
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let ap = troupe::adapt::AdaptParams::default();
    let (a, s) = time("  adapt: mining + training, default rounds", || {
        troupe::adapt::adapt(&d, &tracklets, &sync.matches, &names, None, &ap, &Job::default())
    });
    let a = a.expect("not cancelled").map_err(|e| anyhow::anyhow!(e))?;
    let seen: usize = a.rounds.iter().map(|r| r.0).sum::<usize>() * ap.train.epochs;
    println!("  {:<56} {:>8.0} triplets/s ({seen} triplet passes)", "", seen as f64 / s);
    Ok(())
}

/// The cut's dynamic programme alone: 10 cameras × 10 000 frames of node costs (seeded, with
/// stretches where cameras lose the person) and a moving skeleton for the cut-on-action term.
fn cut_dp(quick: bool) {
    let (cams, frames) = if quick { (10, 2_000) } else { (10, 10_000) };
    let mut rng = troupe::adapt::mining::Rng::new(9);
    let nodes: troupe::cut::NodeCosts = (0..frames as i64)
        .map(|f| {
            let costs = (0..cams)
                .map(|c| {
                    let hidden = ((f / 97 + c as i64) % 7) == 0;
                    if hidden {
                        (12.0, false)
                    } else {
                        (rng.unit() * 2.0 + ((f as f64 / 50.0 + c as f64).sin() + 1.0), true)
                    }
                })
                .collect();
            (f, costs)
        })
        .collect();
    let track: troupe::recon3d::Track3d = (0..frames as i64)
        .map(|f| {
            let x = (f as f64 / 30.0).sin();
            (f, (0..18).map(|j| Some(nalgebra::Vector3::new(x, j as f64 * 0.1, 1.0))).collect())
        })
        .collect();
    let p = troupe::cut::CutParams::default();
    let (cut, s) = time(&format!("cut DP (shots ≥ {} s), {cams} cameras × {frames} frames", p.min_shot_s), || {
        troupe::cut::solve(&nodes, &track, &[], &p, 30.0)
    });
    let switches = cut.windows(2).filter(|w| w[0].camera != w[1].camera).count();
    println!("{:<58} {:>8.2} ms, {switches} switches", "", s * 1000.0);
}
