//! The pipeline runner: the stage graph, cache keys from inputs + parameters (a re-run recomputes
//! only what changed), progress and cancellation reported over a channel — the same runner drives
//! `troupe run` and the GUI's background work.

mod fingerprint;
mod options;
mod stages;

pub use fingerprint::scene_fingerprint;
pub use options::{read_run_options, write_run_options, RunOptions, RUN_OPTIONS};
pub use stages::{
    adopt, self_calibrated_cameras, stage_params, write_descriptors, Adopted, Params, StageOutputs, SELFCAL_REPORT,
    SELFCAL_TOML,
};

use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use crate::store::{Store, StoreError};
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::mpsc::Sender;
use std::sync::Arc;

/// The stages in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize)]
pub enum Stage {
    Tracklets,
    /// Appearance descriptors (scenes with footage).
    Describe,
    Sync,
    /// Self-calibration from the people, for footage without a calibration.
    Calibrate,
    /// Self-supervised adaptation of the descriptors (scenes with footage).
    Adapt,
    Cluster,
    /// 3D skeletons of every person.
    Reconstruct,
}

impl Stage {
    pub const ALL: [Stage; 7] = [
        Stage::Tracklets,
        Stage::Describe,
        Stage::Sync,
        Stage::Calibrate,
        Stage::Adapt,
        Stage::Cluster,
        Stage::Reconstruct,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Stage::Tracklets => "tracklets",
            Stage::Describe => "describe",
            Stage::Sync => "sync",
            Stage::Calibrate => "calibrate",
            Stage::Adapt => "adapt",
            Stage::Cluster => "cluster",
            Stage::Reconstruct => "reconstruct",
        }
    }

    pub fn parse(s: &str) -> Option<Stage> {
        Stage::ALL.into_iter().find(|st| st.name() == s.trim())
    }

    /// Stages whose artifacts this one reads.
    pub fn needs(self) -> &'static [Stage] {
        match self {
            Stage::Tracklets | Stage::Describe => &[],
            Stage::Sync => &[Stage::Tracklets, Stage::Describe],
            Stage::Calibrate => &[Stage::Tracklets, Stage::Sync],
            Stage::Adapt => &[Stage::Tracklets, Stage::Describe, Stage::Sync],
            Stage::Cluster => &[Stage::Tracklets, Stage::Describe, Stage::Sync, Stage::Calibrate, Stage::Adapt],
            Stage::Reconstruct => &[Stage::Sync, Stage::Calibrate, Stage::Cluster],
        }
    }
}

/// What the runner tells whoever listens.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    Started(Stage),
    Progress {
        stage: Stage,
        fraction: f64,
        message: String,
    },
    /// `cached`: the artifact was up to date and was not recomputed.
    Finished {
        stage: Stage,
        cached: bool,
        summary: String,
    },
    Failed {
        stage: Stage,
        error: String,
    },
    Cancelled(Stage),
}

#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error(transparent)]
    Store(#[from] StoreError),
    #[error("{stage}: {message}")]
    Stage { stage: &'static str, message: String },
    #[error(transparent)]
    Locked(#[from] crate::store::LockError),
    #[error("cancelled during {0}; finished artifacts are kept")]
    Cancelled(&'static str),
}

/// Runs `wanted` stages (and the stages they need) on a scene, writing to `out`.
pub fn run(
    scene: &Scene,
    out: &Path,
    wanted: &[Stage],
    params: &Params,
    events: &Sender<Event>,
    cancel: Arc<AtomicBool>,
) -> Result<StageOutputs, PipelineError> {
    // one writer per output folder (a second run is refused, naming the holder)
    let _lock = crate::store::OutputLock::acquire(out, &command_line())?;
    let mut store = Store::open(out)?;
    // every stage wanted and, transitively, every stage it needs (a stage whose inputs were not
    // loaded would recompute from nothing and overwrite good artifacts)
    fn add(s: Stage, todo: &mut Vec<Stage>) {
        for &n in s.needs() {
            add(n, todo);
        }
        if !todo.contains(&s) {
            todo.push(s);
        }
    }
    let mut todo: Vec<Stage> = Vec::new();
    for &s in wanted {
        add(s, &mut todo);
    }
    todo.sort();
    let fingerprint = scene_fingerprint(scene);
    let mut outputs = StageOutputs::default();
    for stage in todo {
        let _ = events.send(Event::Started(stage));
        let tx = events.clone();
        let job = Job::new(
            cancel.clone(),
            Arc::new(move |fraction, message: &str| {
                let _ = tx.send(Event::Progress { stage, fraction, message: message.to_string() });
            }),
        );
        match stages::run_stage(stage, scene, &mut store, params, &fingerprint, &mut outputs, &job) {
            Ok((cached, summary)) => {
                let _ = events.send(Event::Finished { stage, cached, summary });
            }
            Err(stages::StageError::Cancelled(Cancelled)) => {
                let _ = events.send(Event::Cancelled(stage));
                return Err(PipelineError::Cancelled(stage.name()));
            }
            Err(e) => {
                let message = e.to_string();
                let _ = events.send(Event::Failed { stage, error: message.clone() });
                return Err(PipelineError::Stage { stage: stage.name(), message });
            }
        }
    }
    Ok(outputs)
}

/// This process's command line, for the lock's record of who computes.
pub fn command_line() -> String {
    std::env::args().collect::<Vec<_>>().join(" ")
}

/// Where a stage's artifact stands, for the GUI's pipeline panel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StageState {
    /// Never computed.
    Missing,
    /// Computed from other inputs or parameters (a re-run would recompute it).
    Stale,
    Done,
    /// The scene does not allow it (e.g. descriptors without footage).
    NotApplicable,
}

/// Each stage's state, from the cache keys the next run would use (nothing is computed).
pub fn status(scene: &Scene, out: &Path, params: &Params) -> Result<Vec<(Stage, StageState)>, PipelineError> {
    let store = Store::open(out)?;
    let fingerprint = scene_fingerprint(scene);
    let mut outputs = StageOutputs::default();
    let mut result = Vec::new();
    let no_footage = scene.media.iter().all(Option::is_none);
    for stage in Stage::ALL {
        let p = stages::stage_params(stage, &store, params)
            .map_err(|e| PipelineError::Stage { stage: stage.name(), message: e.to_string() })?;
        let key = stages::stage_key(stage, &fingerprint, &p, &outputs);
        let state = if no_footage && matches!(stage, Stage::Describe | Stage::Adapt)
            || stage == Stage::Calibrate && !stages::needs_self_calibration(scene)
        {
            StageState::NotApplicable
        } else if store.is_fresh(stage.name(), &key) {
            StageState::Done
        } else if store.existing(stage.name()).is_some() {
            StageState::Stale
        } else {
            StageState::Missing
        };
        outputs.keys.insert(stage.name(), key);
        result.push((stage, state));
    }
    Ok(result)
}
