//! Each stage: its cache key, the plain function that computes it, and how its artifact is stored.

use super::Stage;
use crate::io::truth_csv::{read_tracklets, tracklets_csv, Tracklet};
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use crate::store::{hash_parts, ArtifactRecord, Store, StoreError};
use crate::sync::{self, SyncParams, SyncResult};
use crate::track2d::{self, LinkParams};
use std::collections::BTreeMap;

/// Parameters of every stage (part of each stage's cache key).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Params {
    pub link: LinkParams,
    pub sync: SyncParams,
    /// The number of people when the user knows it (`--people N`): k-means instead of RCC.
    pub people: Option<usize>,
}

/// What the stages produced (or loaded from an up-to-date artifact), for the stages after them.
#[derive(Debug, Default)]
pub struct StageOutputs {
    pub tracklets: Option<Vec<Tracklet>>,
    pub sync: Option<SyncResult>,
    /// Cache keys of the finished stages (downstream keys include them).
    pub keys: BTreeMap<&'static str, String>,
}

#[derive(Debug, thiserror::Error)]
pub enum StageError {
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{0}")]
    Input(String),
}

fn stage_key(stage: Stage, fingerprint: &str, params: &serde_json::Value, outputs: &StageOutputs) -> String {
    // the program's version is part of the key: another build may compute another answer
    let mut parts: Vec<Vec<u8>> = vec![
        stage.name().into(),
        env!("CARGO_PKG_VERSION").into(),
        fingerprint.into(),
        params.to_string().into(),
    ];
    for n in stage.needs() {
        parts.push(outputs.keys.get(n.name()).cloned().unwrap_or_default().into());
    }
    hash_parts(parts.iter().map(Vec::as_slice))
}

/// Runs one stage unless its artifact is fresh. Returns (cached, one-line summary).
pub fn run_stage(
    stage: Stage,
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    match stage {
        Stage::Tracklets => {
            let p = serde_json::to_value(&params.link).expect("params serialise");
            let key = stage_key(stage, fingerprint, &p, outputs);
            let fresh = store.is_fresh(stage.name(), &key);
            let tracklets = if fresh {
                read_tracklets(&store.path("tracklets.csv"), &names).map_err(|e| StageError::Input(e.to_string()))?
            } else {
                job.check()?;
                job.progress(0.0, "linking detections");
                let t = track2d::tracklets(scene, &params.link);
                job.check()?;
                let mut files = vec!["tracklets.csv".to_string()];
                store.write_file("tracklets.csv", tracklets_csv(&names, &t).as_bytes())?;
                for (c, name) in names.iter().enumerate() {
                    let mine: Vec<&Tracklet> = t.iter().filter(|x| x.camera == c).collect();
                    let rel = format!("tracks/{name}.txt");
                    store.write_file(
                        &rel,
                        track2d::mot_lines(&mine, &scene.poses[c], &|x| x.id as i64 + 1).as_bytes(),
                    )?;
                    files.push(rel);
                }
                store.record(stage.name(), ArtifactRecord::new(files, key.clone(), p))?;
                job.progress(1.0, "done");
                t
            };
            let n = tracklets.len();
            let mean = tracklets.iter().map(|t| t.members.len()).sum::<usize>() as f64 / n.max(1) as f64;
            outputs.tracklets = Some(tracklets);
            outputs.keys.insert(stage.name(), key);
            Ok((fresh, format!("{n} tracklets, mean length {mean:.1} frames")))
        }
        Stage::Sync => {
            let p = serde_json::to_value(&params.sync).expect("params serialise");
            let key = stage_key(stage, fingerprint, &p, outputs);
            let fresh = store.is_fresh(stage.name(), &key);
            let result: SyncResult = if fresh {
                let bytes = store.read_file("sync.json")?;
                serde_json::from_slice(&bytes)
                    .map_err(|e| StageError::Input(format!("{}: {e}", store.path("sync.json").display())))?
            } else {
                let tracklets = outputs.tracklets.as_deref().unwrap_or_default();
                let r = sync::synchronise(scene, tracklets, &params.sync, job)?;
                let text = serde_json::to_string_pretty(&r).expect("sync result serialises");
                store.write_file("sync.json", text.as_bytes())?;
                store.record(
                    stage.name(),
                    ArtifactRecord::new(vec!["sync.json".into()], key.clone(), p),
                )?;
                r
            };
            let known = result.offsets.values().filter(|o| o.is_some()).count();
            let summary = format!(
                "{known}/{} cameras aligned, {} tracklet matches",
                result.offsets.len(),
                result.matches.len()
            );
            outputs.sync = Some(result);
            outputs.keys.insert(stage.name(), key);
            Ok((fresh, summary))
        }
        Stage::Cluster => Err(StageError::Input(format!("stage {} is not built yet", stage.name()))),
    }
}
