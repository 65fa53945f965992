//! `troupe detect` (and the detect step of `troupe run`): 2D poses from footage with a pose model,
//! written as OpenPose JSON to `<out>/pose/`, reused while model, options and footage are unchanged.

use super::cancel_flag;
use indicatif::{ProgressBar, ProgressStyle};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use troupe::detect::{self, DetectOptions, Family, ModelCard};
use troupe::job::Job;
use troupe::scene::{MediaSource, Scene};
use troupe::store::{hash_parts, ArtifactRecord, Store};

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
}

pub fn detect(a: DetectArgs) -> anyhow::Result<()> {
    let scene = troupe::ingest::open_scene(&a.scene)?;
    let out = a.out.unwrap_or_else(|| troupe::store::default_out_dir(&a.scene));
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

/// Runs detection unless `<out>/pose` is up to date, then gives the scene the detected poses.
/// Returns the scene and a one-line summary.
pub fn detect_into(
    mut scene: Scene,
    card: &ModelCard,
    opts: &DetectOptions,
    out: &Path,
) -> anyhow::Result<(Scene, String)> {
    let mut store = Store::open(out)?;
    let model_hash = troupe::onnx::file_hash(&card.model)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the pose model: {e}", card.model.display()))?;
    let footage = footage_fingerprint(&scene);
    // worker count and threads change speed, not results
    let params = serde_json::json!({ "card": card, "every": opts.every, "tiles": opts.tiles,
        "min_person_score": opts.min_person_score, "min_keypoint_score": opts.min_keypoint_score });
    let key = hash_parts([
        b"detect".as_slice(),
        troupe::BUILD.as_bytes(),
        model_hash.as_bytes(),
        footage.as_bytes(),
        params.to_string().as_bytes(),
    ]);
    let pose_root = out.join("pose");
    let summary = if store.is_fresh("detect", &key) {
        "detect: up to date".to_string()
    } else {
        let bar = ProgressBar::new(1000)
            .with_style(
                ProgressStyle::with_template("{prefix:>10} [{bar:30}] {percent:>3}% {msg}")?.progress_chars("=> "),
            )
            .with_prefix("detect");
        let b = bar.clone();
        let job = Job::new(
            cancel_flag(),
            Arc::new(move |f, m: &str| {
                b.set_position((f * 1000.0) as u64);
                b.set_message(m.to_string());
            }),
        );
        let t0 = std::time::Instant::now();
        let cams = detect::detect_scene(&scene, card, opts, &pose_root, &job);
        bar.finish_and_clear();
        let cams = cams?;
        let frames: usize = cams.iter().map(|c| c.frames).sum();
        let files: Vec<String> = cams.iter().map(|c| format!("pose/{}_json", c.camera)).collect();
        store.record("detect", ArtifactRecord::new(files, key, params))?;
        let per: Vec<String> = cams.iter().map(|c| format!("{} {}/{}", c.camera, c.people, c.frames)).collect();
        format!(
            "detect: done: {frames} frames in {:.1} s ({:.1} frames/s); people/frames per camera: {}",
            t0.elapsed().as_secs_f64(),
            frames as f64 / t0.elapsed().as_secs_f64().max(1e-9),
            per.join(", ")
        )
    };
    troupe::ingest::attach_pose_folders(&mut scene, &pose_root)?;
    Ok((scene, summary))
}

/// Paths, sizes and modification times of the footage (a changed video invalidates its poses).
fn footage_fingerprint(scene: &Scene) -> String {
    let mut parts = Vec::new();
    for m in scene.media.iter().flatten() {
        let files: Vec<&PathBuf> = match m {
            MediaSource::Video(p) => vec![p],
            MediaSource::Images(v) => v.iter().collect(),
        };
        for f in files {
            let meta = std::fs::metadata(f).ok();
            let mtime = meta
                .as_ref()
                .and_then(|m| m.modified().ok())
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok());
            parts.push(format!("{}|{:?}|{:?}", f.display(), meta.map(|m| m.len()), mtime.map(|d| d.as_nanos())));
        }
    }
    parts.join("\n")
}
