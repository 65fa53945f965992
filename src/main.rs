mod cli;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// Troupe: who is who in multi-camera footage of group activities — person association across
/// cameras and time, 3D skeletons, and multi-angle cuts that follow one person.
///
/// A scene is a folder in Pose2Sim layout: calibration/ (Pose2Sim TOML, Qualisys .qca.txt,
/// OpenCV XML, Panoptic JSON), videos/<cam>.mp4 or images/<cam>/, pose/<cam>_json/ (OpenPose
/// JSON), and an optional troupe.toml. Outputs go to <scene>/troupe/ unless --out says otherwise.
#[derive(Parser)]
#[command(name = "troupe", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Subcommand)]
enum Command {
    /// Print a scene's cameras (size, fps, frames, footage, calibration), layout, detections and warnings.
    Info {
        /// The scene folder.
        scene: PathBuf,
        /// Print one JSON object (with a `cameras` array) instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Detect 2D poses in a scene's footage with an ONNX pose model: <out>/pose/<camera>_json/.
    Detect(cli::detect::DetectArgs),
    /// Run the pipeline's stages on a scene (those it allows, in order; up-to-date ones are reused).
    Run(cli::run::RunArgs),
    /// Robust Continuous Clustering of raw vectors (research use): float32 N×D .npy in, labels out.
    Cluster {
        /// Descriptors, float32 N×D numpy `.npy`.
        #[arg(long)]
        descriptors: PathBuf,
        /// Labels, float32 N×1 `.npy` (integral values).
        #[arg(long)]
        out: PathBuf,
        /// Neighbours of the mutual-kNN graph.
        #[arg(long, default_value_t = 10)]
        k: usize,
        /// Use this graph instead of the mutual-kNN one: float32 E×2 `.npy` of row-index pairs
        /// (integral values, as the labels are); edge lengths come from the descriptors.
        #[arg(long)]
        graph: Option<PathBuf>,
    },
    /// Barnes-Hut t-SNE of raw vectors (research use): float32 N×D .npy in, N×2 out; prints the KL divergence.
    Tsne(cli::tsne::TsneArgs),
    /// The multi-angle cut of one person (after `troupe run`): cut/person_<P>.csv.
    Cut(cli::cut::CutArgs),
    /// The review queue (after `troupe run`): the most doubtful decisions (`--list`), and answers
    /// to them (`--answer ID accept|reject`), recorded in the edit log.
    Review(cli::review::ReviewArgs),
    /// Combine the chunks of a sharded run (`troupe run … --cameras C --frames A..B --out CHUNK`)
    /// into the artifacts one run writes; `troupe run <scene> --out OUT` continues from them.
    Merge(cli::shard::MergeArgs),
    /// Plan a sharded run: the chunks' commands (one camera × a frame window each), as JSON for a
    /// driver (`scripts/troupe_ray.py`) or as Slurm scripts (`--slurm DIR`).
    Plan(cli::shard::PlanArgs),
    /// Time the stages on synthetic scenes (figures for BENCHMARKS.md).
    Bench(cli::bench::BenchArgs),
    /// Compare what the pipeline wrote with the scene's gt/ (association, tracklets, sync, 3D, …).
    Eval {
        scene: PathBuf,
        /// The pipeline's output folder (default: <scene>/troupe).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Print JSON instead of the table.
        #[arg(long)]
        json: bool,
    },
    /// Fuzz the readers of every input and artifact with seeded mutations (stable toolchain; the
    /// same targets run under libFuzzer from `fuzz/`); `--write-corpus DIR` writes the seeds.
    Fuzz(cli::fuzz::FuzzArgs),
    /// Write a synthetic scene with ground truth (Pose2Sim layout + gt/), deterministic for a seed.
    Synth(SynthArgs),
    /// Run the demo: make a synthetic scene with ground truth, run the pipeline on it, evaluate,
    /// cut one person, then open it in the review window (when there is a display); `--real`: the
    /// same on real footage (Pose2Sim's demo clip, shipped) with the bundled pose model.
    Demo(cli::demo::DemoArgs),
    /// The review window: synced camera views, people, edits, the pipeline (also: `troupe` alone).
    Gui {
        /// A scene folder to open.
        scene: Option<PathBuf>,
        /// The panel to start on: cameras, tsne, 3d, cut or queue (the review queue).
        #[arg(long, default_value = "cameras")]
        tab: String,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        None => troupe::gui::run(None, troupe::gui::Tab::Cameras),
        Some(Command::Gui { scene, tab }) => match tab.as_str() {
            "cameras" => troupe::gui::run(scene, troupe::gui::Tab::Cameras),
            "tsne" => troupe::gui::run(scene, troupe::gui::Tab::Tsne),
            "3d" => troupe::gui::run(scene, troupe::gui::Tab::View3d),
            "cut" => troupe::gui::run(scene, troupe::gui::Tab::Cut),
            "queue" => troupe::gui::run(scene, troupe::gui::Tab::Queue),
            other => Err(anyhow::anyhow!("--tab {other}: expected cameras, tsne, 3d, cut or queue")),
        },
        Some(Command::Info { scene, json }) => cmd_info(&scene, json),
        Some(Command::Demo(a)) => cli::demo::demo(a),
        Some(Command::Synth(a)) => cmd_synth(a),
        Some(Command::Run(a)) => cli::run::run(a),
        Some(Command::Detect(a)) => cli::detect::detect(a),
        Some(Command::Merge(a)) => cli::shard::merge(a),
        Some(Command::Plan(a)) => cli::shard::plan(a),
        Some(Command::Bench(a)) => cli::bench::bench(a),
        Some(Command::Fuzz(a)) => cli::fuzz::fuzz(a),
        Some(Command::Cut(a)) => cli::cut::cut(a),
        Some(Command::Review(a)) => cli::review::review(a),
        Some(Command::Tsne(a)) => cli::tsne::tsne(a),
        Some(Command::Cluster { descriptors, out, k, graph }) => cmd_cluster(&descriptors, &out, k, graph.as_deref()),
        Some(Command::Eval { scene, out, json }) => cmd_eval(&scene, out, json),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

fn cmd_info(scene: &std::path::Path, json: bool) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(scene)?;
    let report = troupe::info::report(&scene);
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

#[derive(clap::Args)]
struct SynthArgs {
    /// Folder to write (must be empty or absent unless --force).
    dir: PathBuf,
    /// Actors moving through the area.
    #[arg(long, default_value_t = 10)]
    people: usize,
    /// People standing or drifting at the edges (the camera holders).
    #[arg(long, default_value_t = 2)]
    bystanders: usize,
    /// Cameras around the area.
    #[arg(long, default_value_t = 6)]
    cams: usize,
    /// Frames per camera.
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Frame rate; a comma list gives each camera its own (e.g. 30,60,30).
    #[arg(long, default_value = "30", value_delimiter = ',')]
    fps: Vec<f64>,
    /// Each camera starts up to this many frames late (unsynchronised cameras).
    #[arg(long, default_value_t = 0)]
    max_offset: usize,
    /// Hand-held cameras that pan and sway (per-frame poses in calibration/<cam>_poses.csv).
    #[arg(long)]
    moving: bool,
    /// Joint set: coco18 (the paper's) or body25.
    #[arg(long, default_value = "coco18")]
    layout: String,
    /// Image size, WIDTHxHEIGHT.
    #[arg(long, default_value = "960x540")]
    size: String,
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Render videos/<cam>.mp4: bodies with clothing and texture, shared uniforms, occlusion.
    #[arg(long)]
    render: bool,
    /// Clothing kits the actors share (default: one per three actors).
    #[arg(long, default_value_t = 0)]
    uniforms: usize,
    /// Write into a folder that is not empty.
    #[arg(long)]
    force: bool,
    /// How the 2D detector errs: `openpose` (what OpenPose does on a crowded studio: noise, occlusion,
    /// joints dropped in runs, low-confidence joints with large errors, duplicates, half skeletons,
    /// swaps from behind, limbs of a neighbour) or `clean` (noise, occlusion by people, misses, a few
    /// swaps: the model the figures in BENCHMARKS.md before session 7 were made with).
    #[arg(long, default_value = "openpose")]
    detector: String,
    /// Large static occluders (shelves, pillars) hiding body parts from some cameras (also rendered).
    #[arg(long, default_value_t = 0)]
    occluders: usize,
    /// Every actor leaves all views this many times (walks out past the area's edge, away for
    /// --away-seconds) and comes back in elsewhere; `gt/people.json` lists the absences.
    #[arg(long, default_value_t = 0)]
    away: usize,
    /// How long each absence lasts, MIN..MAX seconds.
    #[arg(long, default_value = "3..10", value_name = "MIN..MAX")]
    away_seconds: String,
    /// Also write a labelled person corpus (`<person>/<camera>_<frame>.png` crops, for `troupe run
    /// --labelled`) from the rendered footage, every 5th frame.
    #[arg(long, value_name = "DIR", requires = "render")]
    labelled: Option<PathBuf>,
}

fn cmd_synth(a: SynthArgs) -> anyhow::Result<()> {
    use anyhow::Context as _;
    let layout = troupe::scene::Layout::parse(&a.layout)
        .filter(|l| matches!(l, troupe::scene::Layout::Coco18 | troupe::scene::Layout::Body25))
        .with_context(|| format!("--layout {}: expected coco18 or body25", a.layout))?;
    let (w, h) = a
        .size
        .split_once('x')
        .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
        .filter(|(w, h)| *w >= 64 && *h >= 64)
        .with_context(|| format!("--size {}: expected WIDTHxHEIGHT, e.g. 960x540", a.size))?;
    anyhow::ensure!(a.cams >= 1 && a.frames >= 2, "need at least one camera and two frames");
    anyhow::ensure!(a.fps.iter().all(|f| f.is_finite() && *f > 0.0), "--fps must be positive");
    anyhow::ensure!(a.fps.len() == 1 || a.fps.len() == a.cams, "--fps takes one value or one per camera ({})", a.cams);
    let away_seconds = a
        .away_seconds
        .split_once("..")
        .and_then(|(lo, hi)| Some((lo.trim().parse::<f64>().ok()?, hi.trim().parse::<f64>().ok()?)))
        .filter(|(lo, hi)| lo.is_finite() && *lo > 0.0 && hi >= lo && hi.is_finite())
        .with_context(|| format!("--away-seconds {}: expected MIN..MAX in seconds, e.g. 3..10", a.away_seconds))?;
    if a.dir.exists() && std::fs::read_dir(&a.dir)?.next().is_some() && !a.force {
        anyhow::bail!("{} is not empty (use --force to write into it)", a.dir.display());
    }
    let params = troupe::synth::SynthParams {
        seed: a.seed,
        people: a.people,
        bystanders: a.bystanders,
        cameras: a.cams,
        frames: a.frames,
        fps: a.fps,
        max_offset: a.max_offset,
        moving: a.moving,
        layout,
        width: w,
        height: h,
        render: a.render,
        uniforms: a.uniforms,
        occluders: a.occluders,
        absences: troupe::synth::Absences { per_actor: a.away, seconds: away_seconds },
        noise: match a.detector.as_str() {
            "clean" => troupe::synth::NoiseModel::default(),
            "openpose" => troupe::synth::NoiseModel::openpose_studio(),
            other => anyhow::bail!("--detector {other}: expected clean or openpose"),
        },
    };
    let scene = troupe::synth::generate(&params);
    troupe::synth::write_scene(&scene, &a.dir).with_context(|| format!("writing {}", a.dir.display()))?;
    let dets: usize = scene.detections.iter().map(|d| d.detection_count()).sum();
    println!(
        "wrote {}: {} cameras × {} frames, {} people + {} bystanders, {} detections",
        a.dir.display(),
        a.cams,
        a.frames,
        a.people,
        a.bystanders,
        dets
    );
    if let Some(dir) = &a.labelled {
        let n = troupe::synth::write_labelled_corpus(&scene, &a.dir, dir, 5)?;
        println!("wrote {}: {n} labelled crops of {} people", dir.display(), a.people + a.bystanders);
    }
    Ok(())
}

fn cmd_eval(scene: &std::path::Path, out: Option<PathBuf>, json: bool) -> anyhow::Result<()> {
    let out = out.unwrap_or_else(|| troupe::store::default_out_dir(scene));
    let s = troupe::ingest::open_scene_with_detections(scene, &out)?;
    let report = troupe::eval::evaluate(&s, &out)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", report.to_text());
    }
    Ok(())
}

fn cmd_cluster(
    descriptors: &std::path::Path,
    out: &std::path::Path,
    k: usize,
    graph: Option<&std::path::Path>,
) -> anyhow::Result<()> {
    use troupe::cluster::rcc::{rcc, rcc_on_graph, read_graph, RccParams};
    use troupe::io::npy::{npy_bytes, read_npy, Matrix};
    let x = read_npy(descriptors)?;
    anyhow::ensure!(x.rows >= 2, "{}: needs at least two rows", descriptors.display());
    let edges = graph.map(|g| read_graph(g, &x)).transpose()?;
    let t = std::time::Instant::now();
    let p = RccParams { k, ..Default::default() };
    let r = match &edges {
        Some(e) => rcc_on_graph(&x, e, &p),
        None => rcc(&x, &p),
    };
    let labels = Matrix { rows: x.rows, cols: 1, data: r.labels.iter().map(|l| *l as f32).collect() };
    troupe::store::write_atomic(out, &npy_bytes(&labels))?;
    println!(
        "{} points × {} dims: {} clusters ({} edges, {} iterations) in {:.2} s (graph {:.2} s, iterations {:.2} s) → {}",
        x.rows,
        x.cols,
        r.clusters,
        r.edges,
        r.iterations,
        t.elapsed().as_secs_f64(),
        r.graph_s,
        r.iterations_s,
        out.display()
    );
    Ok(())
}
