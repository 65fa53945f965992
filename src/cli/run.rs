//! `troupe run`: the pipeline with progress bars; Ctrl-C cancels cleanly.

use super::cancel_flag;
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::path::PathBuf;

use troupe::pipeline::{self, Event, Params, Stage};

#[derive(clap::Args)]
pub struct RunArgs {
    /// The scene folder.
    scene: PathBuf,
    /// Output folder (default: <scene>/troupe).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Comma-separated stages to run (with what they need): tracklets, describe, sync, calibrate, adapt, cluster, reconstruct. Default: all.
    #[arg(long, value_delimiter = ',')]
    stages: Vec<String>,
    /// The number of people, when known: k-means on the appearance descriptors (the paper's baseline)
    /// instead of discovering the people; scenes without footage ignore it.
    #[arg(long)]
    people: Option<usize>,
    /// How detections become people: `geometry` (multi-view consistency, then trajectories),
    /// `rcc` (the paper's appearance path: tracklet appearance refined by RCC, a link model
    /// measured on the scene, constrained merging), or `auto`: geometry where two calibrated
    /// cameras are synced, then appearance joining what geometry could not; else `rcc`.
    /// (Default: what this output folder was last run with, else auto.)
    #[arg(long, value_enum)]
    cluster: Option<troupe::cluster::Method>,
    /// Reconstruct with the paper's per-frame baseline (triangulation refined per frame with
    /// left/right symmetry, no temporal term) instead of the spatiotemporal solve — its Table 7.
    #[arg(long)]
    baseline_3d: bool,
    /// A labelled person corpus (`<person_id>/<image>` folders or Market-1501 file names) for the
    /// adaptation's multitask softmax term α·E_SM (paper §3.3), or `[adapt] labelled` in troupe.toml.
    #[arg(long, value_name = "DIR")]
    labelled: Option<PathBuf>,
    /// ONNX ReID model for the appearance descriptors (or `[reid] model` in troupe.toml; default:
    /// the built-in pose-guided descriptor).
    #[arg(long)]
    reid_model: Option<PathBuf>,
    /// Forget the options this output folder was last run with (models, methods): defaults and
    /// the flags given. Without it, a flag not given keeps its last value (`run_options.json`).
    #[arg(long)]
    defaults: bool,
    /// When another `troupe run` computes in the same output folder: wait for it instead of stopping.
    #[arg(long)]
    wait: bool,
    /// Detect 2D poses in the footage first (needed when the scene has no pose files).
    #[command(flatten)]
    model: super::detect::ModelArgs,
    #[command(flatten)]
    chunk: super::shard::ChunkArgs,
}

pub fn run(a: RunArgs) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(&a.scene)?;
    for w in &scene.warnings {
        eprintln!("warning: {w}");
    }
    let stages: Vec<Stage> = if a.stages.is_empty() {
        Stage::ALL.to_vec()
    } else {
        a.stages
            .iter()
            .map(|s| {
                Stage::parse(s).ok_or_else(|| {
                    anyhow::anyhow!(
                        "unknown stage `{s}` (stages: tracklets, describe, sync, calibrate, adapt, cluster, reconstruct)"
                    )
                })
            })
            .collect::<anyhow::Result<_>>()?
    };
    if a.chunk.given() {
        let options = resolve_options(&a, None)?.0;
        let named = (!a.stages.is_empty()).then_some(stages.as_slice());
        let what = super::shard::ChunkOf::Run { stages: named, options };
        return super::shard::compute_chunk(scene, &a.scene, &a.chunk, a.out.as_deref(), &a.model, what);
    }
    let out = a.out.clone().unwrap_or_else(|| troupe::store::default_out_dir(&a.scene));
    let _lock = super::lock_output(&out, a.wait)?;
    let scene = match super::detect::model_card(&a.model, &a.scene)? {
        Some(card) if scene.media.iter().any(Option::is_some) => {
            let (scene, summary) = super::detect::detect_into(scene, &card, &super::detect::options(&a.model), &out)?;
            eprintln!("{:>10} {}", "detect", summary.trim_start_matches("detect: "));
            scene
        }
        _ if scene.poses.iter().all(|t| t.detection_count() == 0) && out.join("pose").is_dir() => {
            // detected before (`troupe detect` or an earlier `--pose-model` run): those poses
            troupe::ingest::open_scene_with_detections(&a.scene, &out)?
        }
        _ if scene.poses.iter().all(|t| t.detection_count() == 0) && scene.media.iter().any(Option::is_some) => {
            // footage, no poses, no model named: the bundled MoveNet
            let card = super::detect::bundled_card(&a.model)?;
            eprintln!(
                "{:>10} no pose files and no pose model given: detecting with {}",
                "detect",
                troupe::detect::bundled::MOVENET_NAME
            );
            let (scene, summary) = super::detect::detect_into(scene, &card, &super::detect::options(&a.model), &out)?;
            eprintln!("{:>10} {}", "detect", summary.trim_start_matches("detect: "));
            scene
        }
        _ => scene,
    };
    let (options, last) = resolve_options(&a, Some(&out))?;
    if last.as_ref().is_some_and(|l| *l == options) {
        eprintln!("{:>10} as last run: {}", "options", options.describe());
    } else if last.is_some() {
        eprintln!("{:>10} {} (changed since the last run)", "options", options.describe());
    }
    pipeline::write_run_options(&out, &options).map_err(|e| {
        anyhow::anyhow!("{}: cannot keep the run's options: {e}", out.join(pipeline::RUN_OPTIONS).display())
    })?;
    run_with_progress(scene, &out, stages, options.params())?;
    println!("outputs in {}", out.display());
    Ok(())
}

/// The run's options: the flags, then troupe.toml, then (unless `--defaults`) what `out` was last
/// run with. Returns them and the last run's.
fn resolve_options(
    a: &RunArgs,
    out: Option<&std::path::Path>,
) -> anyhow::Result<(pipeline::RunOptions, Option<pipeline::RunOptions>)> {
    let config = troupe::ingest::read_config(&a.scene)?;
    let last = match out {
        Some(out) if !a.defaults => pipeline::read_run_options(out)?,
        _ => None,
    };
    let remembered = last.clone().unwrap_or_default();
    let labelled = a
        .labelled
        .clone()
        .or_else(|| config.adapt.as_ref().and_then(|c| c.labelled.clone()))
        .or(remembered.labelled.clone());
    let reid = match (a.reid_model.clone(), config.reid) {
        (Some(p), Some(c)) => Some(troupe::descriptor::reid::ReidCard { model: p, ..c }),
        (Some(p), None) => Some(troupe::descriptor::reid::ReidCard::new(p)),
        (None, Some(c)) => Some(c),
        (None, None) => remembered.reid.clone(),
    };
    let options = pipeline::RunOptions {
        people: a.people.or(remembered.people),
        cluster: a.cluster.unwrap_or(remembered.cluster),
        baseline_3d: a.baseline_3d || remembered.baseline_3d,
        labelled,
        reid,
    };
    Ok((options, last))
}

/// Runs the pipeline on a worker thread, drawing its progress; Ctrl-C cancels.
pub fn run_with_progress(
    scene: troupe::scene::Scene,
    out: &std::path::Path,
    stages: Vec<Stage>,
    params: Params,
) -> anyhow::Result<()> {
    let cancel = cancel_flag();
    let (tx, rx) = std::sync::mpsc::channel();
    let worker = {
        let out = out.to_path_buf();
        std::thread::spawn(move || pipeline::run(&scene, &out, &stages, &params, &tx, cancel))
    };
    let bars = MultiProgress::new();
    let style = ProgressStyle::with_template("{prefix:>10} [{bar:30}] {percent:>3}% {msg}")
        .expect("template")
        .progress_chars("=> ");
    let mut open: HashMap<Stage, (ProgressBar, std::time::Instant)> = HashMap::new();
    for ev in rx {
        match ev {
            Event::Started(s) => {
                let b = bars.add(ProgressBar::new(1000).with_style(style.clone()).with_prefix(s.name()));
                open.insert(s, (b, std::time::Instant::now()));
            }
            Event::Progress { stage, fraction, message } => {
                if let Some((b, _)) = open.get(&stage) {
                    b.set_position((fraction * 1000.0) as u64);
                    b.set_message(message);
                }
            }
            Event::Finished { stage, cached, summary } => {
                let took = open.remove(&stage).map(|(b, t0)| {
                    b.finish_and_clear();
                    t0.elapsed().as_secs_f64()
                });
                let verdict =
                    if cached { "up to date:".to_string() } else { format!("done ({:.2} s):", took.unwrap_or(0.0)) };
                bars.suspend(|| eprintln!("{:>10} {verdict} {summary}", stage.name()));
            }
            Event::Failed { stage, error } => {
                if let Some((b, _)) = open.remove(&stage) {
                    b.finish_and_clear();
                }
                bars.suspend(|| eprintln!("{:>10} failed: {error}", stage.name()));
            }
            Event::Cancelled(stage) => {
                if let Some((b, _)) = open.remove(&stage) {
                    b.finish_and_clear();
                }
                bars.suspend(|| eprintln!("{:>10} cancelled", stage.name()));
            }
        }
    }
    worker.join().map_err(|_| anyhow::anyhow!("the pipeline thread panicked"))??;
    Ok(())
}
