//! Detection as a cached step of a scene's outputs: the poses in `<out>/pose/` are reused while
//! the model file, the footage and the options are unchanged (a record in the store's manifest),
//! so that `troupe run`, `troupe detect` and the review window share one answer.

use super::{detect_scene, DetectError, DetectOptions, ModelCard};
use crate::job::Job;
use crate::scene::{MediaSource, Scene};
use crate::store::{hash_parts, ArtifactRecord, Store};
use std::path::{Path, PathBuf};

#[derive(Debug, thiserror::Error)]
pub enum CachedError {
    #[error(transparent)]
    Detect(#[from] DetectError),
    #[error(transparent)]
    Format(#[from] crate::io::error::FormatError),
    #[error("{0}: cannot read the pose model: {1}")]
    Model(PathBuf, std::io::Error),
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
}

/// Detects into `<out>/pose/` unless that is up to date; returns a one-line summary. The caller
/// attaches the poses to its scene (`ingest::attach_pose_folders`).
pub fn detect_cached(
    scene: &Scene,
    card: &ModelCard,
    opts: &DetectOptions,
    out: &Path,
    job: &Job,
) -> Result<String, CachedError> {
    let mut store = Store::open(out)?;
    let (key, params) = detect_key(scene, card, opts)?;
    if store.is_fresh("detect", &key) {
        return Ok("detect: up to date".to_string());
    }
    let t0 = std::time::Instant::now();
    let cams = detect_scene(scene, card, opts, &out.join("pose"), job)?;
    let frames: usize = cams.iter().map(|c| c.frames).sum();
    let names: Vec<&str> = cams.iter().map(|c| c.camera.as_str()).collect();
    record_detect(&mut store, &names, key, params)?;
    let per: Vec<String> = cams.iter().map(|c| format!("{} {}/{}", c.camera, c.people, c.frames)).collect();
    let s = t0.elapsed().as_secs_f64();
    Ok(format!(
        "detect: done: {frames} frames in {s:.1} s ({:.1} frames/s); people/frames per camera: {}",
        frames as f64 / s.max(1e-9),
        per.join(", ")
    ))
}

/// The cache key of detection on `scene` with `card` and `opts`, and the parameters it covers:
/// the program's build, the model file's hash, the footage (paths, sizes, times) and the options
/// that change results (worker count and threads change speed only).
pub fn detect_key(
    scene: &Scene,
    card: &ModelCard,
    opts: &DetectOptions,
) -> Result<(String, serde_json::Value), CachedError> {
    let model_hash = crate::onnx::file_hash(&card.model).map_err(|e| CachedError::Model(card.model.clone(), e))?;
    let footage = footage_fingerprint(scene);
    let params = serde_json::json!({ "card": card, "every": opts.every, "tiles": opts.tiles,
        "min_person_score": opts.min_person_score, "min_keypoint_score": opts.min_keypoint_score });
    let key = hash_parts([
        b"detect".as_slice(),
        crate::BUILD.as_bytes(),
        model_hash.as_bytes(),
        footage.as_bytes(),
        params.to_string().as_bytes(),
    ]);
    Ok((key, params))
}

/// Records the pose folders of `cameras` as the detect artifact under `key` (after a run, or a
/// sharded run's merge).
pub fn record_detect(
    store: &mut Store,
    cameras: &[&str],
    key: String,
    params: serde_json::Value,
) -> Result<(), crate::store::StoreError> {
    let files: Vec<String> = cameras.iter().map(|c| format!("pose/{c}_json")).collect();
    store.record("detect", ArtifactRecord::new(files, key, params))
}

/// Paths, sizes and modification times of the footage (a changed video invalidates its poses).
fn footage_fingerprint(scene: &Scene) -> String {
    let mut parts = Vec::new();
    for m in scene.media.iter().flatten() {
        let files: Vec<&PathBuf> = match m {
            MediaSource::Video(p) => vec![p],
            MediaSource::Images(v) => v.iter().collect(),
        };
        // the same files however the scene was named (relative or absolute, through a link): a
        // video resolved itself, an image sequence by its folder, once (not every image)
        let folder = match m {
            MediaSource::Images(v) => v.first().and_then(|f| f.parent()).and_then(|d| std::fs::canonicalize(d).ok()),
            MediaSource::Video(_) => None,
        };
        for f in files {
            let f = &match (&folder, f.file_name()) {
                (Some(d), Some(n)) => d.join(n),
                _ => std::fs::canonicalize(f).unwrap_or_else(|_| f.clone()),
            };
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
