//! `troupe detect` (and the detect step of `troupe run`): 2D poses from footage with a pose model,
//! written as OpenPose JSON to `<out>/pose/`, reused while model, options and footage are unchanged.

use std::path::{Path, PathBuf};
use troupe::detect::{self, DetectOptions, Family, ModelCard};
use troupe::scene::Scene;

#[derive(clap::Args, Clone, Default)]
pub struct ModelArgs {
    /// Pose model (ONNX) for footage without pose files; or `[detect] model` in troupe.toml
    /// (default: the bundled MoveNet MultiPose Lightning).
    #[arg(long)]
    pub pose_model: Option<PathBuf>,
    /// Model family: movenet, yolo-pose, rtmo (default: recognised from the model's outputs).
    #[arg(long)]
    pub family: Option<String>,
    /// Model input WxH for models with a dynamic input (default: longer side 448, multiples of 32).
    #[arg(long)]
    pub input: Option<String>,
    /// Detect on every N-th frame only (long footage).
    #[arg(long, default_value_t = 1)]
    pub every: usize,
    /// Tiles per side added to the whole-frame pass, for small people in 4K footage.
    #[arg(long, default_value_t = 1)]
    pub tiles: u32,
    /// Inference workers, each its own session (default: one per core, up to 8).
    #[arg(long)]
    pub workers: Option<usize>,
    /// ONNX Runtime threads per worker (default 1).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(clap::Args)]
pub struct DetectArgs {
    /// The scene folder.
    scene: PathBuf,
    /// Output folder (default: <scene>/troupe); poses go to <out>/pose/<camera>_json/.
    #[arg(long)]
    out: Option<PathBuf>,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    chunk: super::shard::ChunkArgs,
}

pub fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(&a.scene)?;
    if a.chunk.given() {
        use super::shard::{compute_chunk, ChunkOf};
        return compute_chunk(scene, &a.scene, &a.chunk, a.out.as_deref(), &a.model, ChunkOf::Detect);
    }
    let out = a.out.unwrap_or_else(|| troupe::store::default_out_dir(&a.scene));
    let _lock = super::lock_output(&out, false)?;
    let card = match model_card(&a.model, &a.scene)? {
        Some(card) => card,
        None => {
            eprintln!("no pose model given: detecting with {}", troupe::detect::bundled::MOVENET_NAME);
            bundled_card(&a.model)?
        }
    };
    let (_, summary) = detect_into(scene, &card, &options(&a.model), &out)?;
    println!("{summary}");
    println!("poses in {}", out.join("pose").display());
    Ok(())
}

/// The model card from the flags over troupe.toml's `[detect]`; `None` when neither names a model.
pub fn model_card(a: &ModelArgs, scene_root: &Path) -> anyhow::Result<Option<ModelCard>> {
    let cfg = troupe::ingest::read_config(scene_root)?;
    let card = match (&a.pose_model, cfg.detect) {
        (Some(p), Some(c)) => ModelCard { model: p.clone(), ..c },
        (Some(p), None) => ModelCard { model: p.clone(), ..Default::default() },
        (None, Some(c)) => c,
        (None, None) => return Ok(None),
    };
    with_flags(card, a).map(Some)
}

/// The bundled model's card, with the flags (input size, family) applied.
pub fn bundled_card(a: &ModelArgs) -> anyhow::Result<ModelCard> {
    with_flags(troupe::detect::bundled::movenet_card().map_err(anyhow::Error::msg)?, a)
}

fn with_flags(mut card: ModelCard, a: &ModelArgs) -> anyhow::Result<ModelCard> {
    if let Some(f) = &a.family {
        card.family =
            Some(Family::parse(f).ok_or_else(|| anyhow::anyhow!("--family {f}: not movenet, yolo-pose or rtmo"))?);
    }
    if let Some(s) = &a.input {
        let parsed = s.split_once(['x', 'X']).and_then(|(w, h)| Some([w.trim().parse().ok()?, h.trim().parse().ok()?]));
        match parsed {
            Some([w, h]) if w > 0 && h > 0 && w % 32 == 0 && h % 32 == 0 => card.input = Some([w, h]),
            _ => anyhow::bail!("--input {s}: expected WxH in multiples of 32, e.g. 256x448"),
        }
    }
    Ok(card)
}

pub fn options(a: &ModelArgs) -> DetectOptions {
    let mut o = DetectOptions { every: a.every.max(1), tiles: a.tiles.max(1), ..Default::default() };
    if let Some(w) = a.workers {
        o.workers = w.max(1);
    }
    if let Some(t) = a.threads {
        o.threads = t.max(1);
    }
    o
}

/// Runs detection unless `<out>/pose` is up to date (with a progress bar; Ctrl-C cancels), then
/// gives the scene the detected poses. Returns the scene and a one-line summary.
pub fn detect_into(
    mut scene: Scene,
    card: &ModelCard,
    opts: &DetectOptions,
    out: &Path,
) -> anyhow::Result<(Scene, String)> {
    let (bar, job) = super::progress_job("detect")?;
    let summary = detect::cached::detect_cached(&scene, card, opts, out, &job);
    bar.finish_and_clear();
    let summary = summary?;
    troupe::ingest::attach_pose_folders(&mut scene, &out.join("pose"))?;
    Ok((scene, summary))
}
