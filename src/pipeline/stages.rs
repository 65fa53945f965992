//! Each stage: its cache key, the plain function that computes it, and how its artifact is stored.

use super::Stage;
use crate::cluster::{self, ClusterParams};
use crate::io::truth_csv::{identities_csv, read_identities, read_tracklets, tracklets_csv, Tracklet};
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use crate::store::{hash_parts, ArtifactRecord, Store, StoreError};
use crate::sync::{self, SyncParams, SyncResult};
use crate::track2d::{self, TrackletParams};
use std::collections::{BTreeMap, HashMap};

/// Parameters of every stage (part of each stage's cache key).
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Params {
    pub tracklets: TrackletParams,
    pub sync: SyncParams,
    pub cluster: ClusterParams,
    pub reconstruct: crate::recon3d::ReconParams,
    /// The number of people when the user knows it (`--people N`): k-means instead of RCC.
    pub people: Option<usize>,
    pub adapt: crate::adapt::AdaptParams,
    /// An ONNX ReID backbone for the describe stage (default: the built-in descriptor).
    pub reid: Option<crate::descriptor::reid::ReidCard>,
    pub selfcal: crate::selfcal::SelfCalParams,
}

/// What the stages produced (or loaded from an up-to-date artifact), for the stages after them.
#[derive(Debug, Default)]
pub struct StageOutputs {
    pub tracklets: Option<Vec<Tracklet>>,
    pub sync: Option<SyncResult>,
    /// The scene's cameras with the self-calibrated ones, when the calibrate stage made any.
    pub cameras: Option<Vec<crate::scene::Camera>>,
    pub descriptors: Option<crate::descriptor::Descriptors>,
    pub identities: Option<Vec<crate::io::truth_csv::IdentityRow>>,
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

/// The parameters that go into a stage's cache key (its own settings, the backbone's hash, the edits).
pub fn stage_params(stage: Stage, store: &Store, params: &Params) -> Result<serde_json::Value, StageError> {
    Ok(match stage {
        Stage::Tracklets => json(&params.tracklets),
        // (the fallback thresholds are part of what sync computes)
        Stage::Sync => {
            serde_json::json!({ "sync": sync_params(store, params)?, "fallbacks": sync::FALLBACKS, "agreement": 2 })
        }
        Stage::Adapt => match &params.adapt.labelled {
            Some(dir) => {
                let corpus = crate::adapt::labelled::read_corpus(dir).map_err(StageError::Input)?;
                serde_json::json!({ "adapt": params.adapt, "labelled_corpus": corpus.fingerprint() })
            }
            None => json(&params.adapt),
        },
        Stage::Reconstruct => json(&params.reconstruct),
        Stage::Calibrate => json(&params.selfcal),
        Stage::Describe => match &params.reid {
            Some(card) => {
                let hash = crate::onnx::file_hash(&card.model)
                    .map_err(|e| StageError::Input(format!("{}: {e}", card.model.display())))?;
                serde_json::json!({"onnx": card, "model_sha256": hash})
            }
            None => serde_json::json!({"builtin": crate::descriptor::builtin::DIMS}),
        },
        Stage::Cluster => {
            // the human edits are an input: a new edit makes the clustering stale
            let log_path = store.path(cluster::edits::EDIT_LOG);
            let log = cluster::edits::read_edit_log(&log_path).map_err(|e| StageError::Input(e.to_string()))?;
            let log_hash = hash_parts([serde_json::to_string(&log).expect("edits serialise").as_bytes()]);
            serde_json::json!({ "cluster": params.cluster, "edits": log_hash, "people": params.people })
        }
    })
}

fn json<T: serde::Serialize>(v: &T) -> serde_json::Value {
    serde_json::to_value(v).expect("params serialise")
}

pub(super) fn stage_key(stage: Stage, fingerprint: &str, params: &serde_json::Value, outputs: &StageOutputs) -> String {
    // the program's version and code are part of the key: another build may compute another answer
    let mut parts: Vec<Vec<u8>> =
        vec![stage.name().into(), crate::BUILD.into(), fingerprint.into(), params.to_string().into()];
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
    match stage {
        Stage::Tracklets => run_tracklets(scene, store, params, fingerprint, outputs, job),
        Stage::Describe => run_describe(scene, store, params, fingerprint, outputs, job),
        Stage::Sync => run_sync(scene, store, params, fingerprint, outputs, job),
        Stage::Calibrate => run_calibrate(scene, store, params, fingerprint, outputs, job),
        Stage::Adapt => run_adapt(scene, store, params, fingerprint, outputs, job),
        Stage::Cluster => run_cluster(scene, store, params, fingerprint, outputs, job),
        Stage::Reconstruct => run_reconstruct(scene, store, params, fingerprint, outputs, job),
    }
}

/// The tracklets stage: single-view tracks (purity first), and their MOT files.
fn run_tracklets(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Tracklets;
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    let fresh = store.is_fresh(stage.name(), &key);
    let tracklets = if fresh {
        read_tracklets(&store.path("tracklets.csv"), &names).map_err(|e| StageError::Input(e.to_string()))?
    } else {
        job.check()?;
        job.progress(0.0, "linking detections");
        let t = track2d::tracklets(scene, &params.tracklets, job)?.map_err(|e| StageError::Input(e.to_string()))?;
        write_tracklets(scene, store, &t, &key, p)?;
        job.progress(1.0, "done");
        t
    };
    let n = tracklets.len();
    let mean = tracklets.iter().map(|t| t.members.len()).sum::<usize>() as f64 / n.max(1) as f64;
    outputs.tracklets = Some(tracklets);
    outputs.keys.insert(stage.name(), key);
    Ok((fresh, format!("{n} tracklets, mean length {mean:.1} frames")))
}

/// The describe stage: a descriptor per detection (the built-in one or an ONNX ReID model).
fn run_describe(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Describe;
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let backbone = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &backbone, outputs);
    if scene.media.iter().all(Option::is_none) {
        outputs.keys.insert(stage.name(), key);
        return Ok((true, "no footage: no appearance descriptors".into()));
    }
    let fresh = store.is_fresh(stage.name(), &key);
    let d = if fresh {
        load_descriptors(store, &names, "pretrained")?
    } else {
        let d = match &params.reid {
            Some(card) => {
                let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2).min(8);
                let min_kp = crate::descriptor::builtin::MIN_KEYPOINTS;
                match crate::descriptor::reid::describe_scene_onnx(scene, card, workers, min_kp, job) {
                    Ok(d) => d,
                    Err(crate::descriptor::reid::ReidError::Cancelled(c)) => return Err(c.into()),
                    Err(e) => return Err(StageError::Input(e.to_string())),
                }
            }
            None => crate::descriptor::describe_scene(scene, job)?.map_err(|e| StageError::Input(e.to_string()))?,
        };
        write_descriptors(store, &names, &d)?;
        let files = vec!["descriptors/index.csv".into(), "descriptors/pretrained.npy".into()];
        store.record(
            stage.name(),
            ArtifactRecord::new(files, key.clone(), serde_json::json!({ "backbone": backbone })),
        )?;
        d
    };
    let what = match &params.reid {
        Some(card) => format!("ONNX {}", card.model.file_name().and_then(|n| n.to_str()).unwrap_or("model")),
        None => "built-in pose-guided".into(),
    };
    let summary = format!("{} descriptors of {} dimensions ({what})", d.index.len(), d.dims);
    outputs.descriptors = Some(d);
    outputs.keys.insert(stage.name(), key);
    Ok((fresh, summary))
}

/// Writes the tracklets stage's files (`tracklets.csv`, one MOT file per camera) and records them
/// under `key`.
fn write_tracklets(
    scene: &Scene,
    store: &mut Store,
    t: &[Tracklet],
    key: &str,
    p: serde_json::Value,
) -> Result<(), StageError> {
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let mut files = vec!["tracklets.csv".to_string()];
    store.write_file("tracklets.csv", tracklets_csv(&names, t).as_bytes())?;
    for (c, name) in names.iter().enumerate() {
        let mine: Vec<&Tracklet> = t.iter().filter(|x| x.camera == c).collect();
        // (not tracks/<cam>.txt: that is the cluster stage's, with person ids — two
        // artifacts sharing a file left whichever ran last, and a stale record of it)
        let rel = format!("tracks/tracklets/{name}.txt");
        store.write_file(&rel, track2d::mot_lines(&mine, &scene.poses[c], &|x| x.id as i64 + 1).as_bytes())?;
        files.push(rel);
    }
    store.record(Stage::Tracklets.name(), ArtifactRecord::new(files, key.to_string(), p))?;
    Ok(())
}

/// Writes descriptors as `descriptors/index.csv` + `descriptors/pretrained.npy` (the describe
/// stage's files; a chunk of a sharded run writes the same into its own folder).
pub fn write_descriptors(
    store: &Store,
    names: &[String],
    d: &crate::descriptor::Descriptors,
) -> Result<(), StoreError> {
    let mut index = String::from("camera,frame,detection\n");
    for (c, f, k) in &d.index {
        index.push_str(&format!("{},{f},{k}\n", names[*c]));
    }
    let m = crate::io::npy::Matrix { rows: d.index.len(), cols: d.dims, data: d.data.clone() };
    store.write_file("descriptors/pretrained.npy", &crate::io::npy::npy_bytes(&m))?;
    store.write_file("descriptors/index.csv", index.as_bytes())?;
    Ok(())
}

/// What a stage computed elsewhere — the chunks of a sharded run, merged — adopted as this output
/// folder's artifact, under the cache key a run of the stage on `scene` with `params` would give
/// it: a later `troupe run` sees it as up to date. Only the per-frame stages can be adopted.
pub enum Adopted<'a> {
    Tracklets(&'a [Tracklet]),
    Descriptors(&'a crate::descriptor::Descriptors),
}

/// Records `what` in `store` (see [`Adopted`]); returns the key it was recorded under.
pub fn adopt(scene: &Scene, store: &mut Store, params: &Params, what: Adopted) -> Result<String, StageError> {
    let fingerprint = super::scene_fingerprint(scene);
    let stage = match what {
        Adopted::Tracklets(_) => Stage::Tracklets,
        Adopted::Descriptors(_) => Stage::Describe,
    };
    let p = stage_params(stage, store, params)?;
    // (the per-frame stages need no other stage: their key is the scene's and their own parameters')
    let key = stage_key(stage, &fingerprint, &p, &StageOutputs::default());
    match what {
        Adopted::Tracklets(t) => write_tracklets(scene, store, t, &key, p)?,
        Adopted::Descriptors(d) => {
            let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
            write_descriptors(store, &names, d)?;
            let files = vec!["descriptors/index.csv".into(), "descriptors/pretrained.npy".into()];
            store
                .record(stage.name(), ArtifactRecord::new(files, key.clone(), serde_json::json!({ "backbone": p })))?;
        }
    }
    Ok(key)
}

/// The reconstruct stage: every person's 3D skeleton, TRC, BVH and their statistics.
fn run_reconstruct(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Reconstruct;
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    let fresh = store.is_fresh(stage.name(), &key);
    let Some(layout) = scene.layout else {
        outputs.keys.insert(stage.name(), key);
        return Ok((true, "no poses: nothing to reconstruct".into()));
    };
    let summary = if fresh {
        "skeletons up to date".to_string()
    } else {
        let ids = outputs.identities.as_deref().unwrap_or_default();
        let synced = synced_scene(scene, outputs);
        job.progress(0.0, "triangulating");
        let started = std::time::Instant::now();
        let init = crate::recon3d::triangulate_people(&synced, ids, &params.reconstruct);
        job.check()?;
        job.progress(
            0.3,
            if params.reconstruct.baseline_only { "per-frame refinement" } else { "spatiotemporal solve" },
        );
        let t_tri = started.elapsed().as_secs_f64();
        let skeletons =
            crate::recon3d::solve_people_with(&synced, ids, &init, &params.reconstruct, &job.part(0.3, 0.95))?;
        let t_solve = started.elapsed().as_secs_f64();
        job.check()?;
        let rows = crate::recon3d::skeleton_rows(&skeletons, layout);
        store.write_file("skeletons3d.csv", crate::io::truth_csv::skeletons_csv(&rows).as_bytes())?;
        let mut files = vec!["skeletons3d.csv".to_string(), "skeletons_stats.json".to_string()];
        let mut stats = Vec::new();
        for (person, skeleton) in &skeletons {
            let track = &skeleton.track;
            let rel = format!("trc/person_{person}.trc");
            let name = format!("person_{person}.trc");
            store.write_file(
                &rel,
                crate::recon3d::trc_text(&name, track, layout, synced.timeline.reference_fps).as_bytes(),
            )?;
            files.push(rel);
            let rel = format!("bvh/person_{person}.bvh");
            let fps = synced.timeline.reference_fps;
            store.write_file(&rel, crate::recon3d::bvh::bvh_text(track, layout, &skeleton.lengths, fps).as_bytes())?;
            files.push(rel);
            stats.push(crate::recon3d::person_stats(&synced, ids, *person, track, layout));
        }
        store.write_file(
            "skeletons_stats.json",
            serde_json::to_string_pretty(&stats).expect("stats serialise").as_bytes(),
        )?;
        store.record(stage.name(), ArtifactRecord::new(files, key.clone(), p))?;
        if std::env::var_os("TROUPE_DEBUG").is_some() {
            let t_write = started.elapsed().as_secs_f64() - t_solve;
            eprintln!("reconstruct: triangulate {t_tri:.3} s, solve {:.3} s, write {t_write:.3} s", t_solve - t_tri);
        }
        let n = stats.len().max(1) as f64;
        let share = |views: u32| {
            let k = rows.iter().filter(|r| r.support.is_some_and(|s| s.0 == views)).count();
            100.0 * k as f64 / rows.len().max(1) as f64
        };
        let (inferred, single) = (share(0), share(1));
        let calibrated = synced.cameras.iter().filter(|c| c.calibrated).count();
        // who got no skeleton and why (without a calibration nobody does, and the summary says so)
        let missing = crate::recon3d::without_skeletons(&synced, ids, &skeletons);
        let missing = if missing.is_empty() || calibrated < 2 {
            String::new()
        } else {
            let listed: Vec<String> = missing.iter().take(4).map(|(p, why)| format!("person {p}: {why}")).collect();
            let more = if missing.len() > 4 { format!("; and {} more", missing.len() - 4) } else { String::new() };
            format!("; without a skeleton — {}{more}", listed.join("; "))
        };
        let summary = if stats.is_empty() && calibrated < 2 {
            "fewer than two calibrated cameras: no skeletons (3D needs a calibration, and calibrating from \
             the people placed fewer than two cameras: selfcal.json says why)"
                .to_string()
        } else if stats.is_empty() {
            "no person is seen by two synced cameras at once: no skeletons".to_string()
        } else {
            format!(
                "{} people, {} joint positions ({inferred:.1} % inferred, {single:.1} % from one view); \
                     bone-length deviation {:.2} cm, symmetry deviation {:.2} cm, median reprojection {:.1} px ({})",
                stats.len(),
                rows.len(),
                100.0 * stats.iter().map(|s| s.bone_length_deviation).sum::<f64>() / n,
                100.0 * stats.iter().map(|s| s.symmetry_deviation).sum::<f64>() / n,
                // the median person's median: one joint placed by the priors near a camera's centre
                // projects thousands of pixels away, and a mean of such makes nonsense (1e18 px)
                crate::cluster::median(stats.iter().map(|s| s.median_reprojection_px).collect()),
                if params.reconstruct.baseline_only { "per-frame baseline" } else { "spatiotemporal" }
            )
        };
        summary + &missing
    };
    outputs.keys.insert(stage.name(), key);
    Ok((fresh, summary))
}

/// The sync stage: the cameras' offsets, their confidence, and why a camera is left out.
fn run_sync(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Sync;
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    let fresh = store.is_fresh(stage.name(), &key);
    let result: SyncResult = if fresh {
        let bytes = store.read_file("sync.json")?;
        serde_json::from_slice(&bytes)
            .map_err(|e| StageError::Input(format!("{}: {e}", store.path("sync.json").display())))?
    } else {
        let tracklets = outputs.tracklets.as_deref().unwrap_or_default();
        let sp = sync_params(store, params)?;
        let r = sync::synchronise_robust(scene, tracklets, outputs.descriptors.as_ref(), &sp, job)?;
        let text = serde_json::to_string_pretty(&r).expect("sync result serialises");
        store.write_file("sync.json", text.as_bytes())?;
        store.record(stage.name(), ArtifactRecord::new(vec!["sync.json".into()], key.clone(), p))?;
        r
    };
    let known = result.offsets.values().filter(|o| o.is_some()).count();
    let unsure: Vec<String> = result
        .offsets
        .iter()
        .filter(|(name, o)| o.is_some() && result.confidence.get(*name).is_some_and(|c| *c < 0.9))
        .map(|(name, _)| format!("{name} ({:.2})", result.confidence[name]))
        .collect();
    let mut summary =
        format!("{known}/{} cameras aligned, {} tracklet matches", result.offsets.len(), result.matches.len());
    if !unsure.is_empty() {
        summary += &format!("; confidence under 0.9: {}", unsure.join(", "));
    }
    // why a camera is left unsynchronised, and what else sync noticed, on the console too
    for m in &result.messages {
        summary += &format!("\n           {m}");
    }
    outputs.sync = Some(result);
    outputs.keys.insert(stage.name(), key);
    Ok((fresh, summary))
}

/// Whether the scene needs its cameras calibrated from the people: fewer than two are calibrated.
pub(super) fn needs_self_calibration(scene: &Scene) -> bool {
    scene.layout.is_some() && scene.cameras.len() >= 2 && scene.cameras.iter().filter(|c| c.calibrated).count() < 2
}

/// The scene's cameras with those the calibrate stage wrote to `out` (none when the scene is
/// calibrated or there is no self-calibration).
pub fn self_calibrated_cameras(
    scene: &Scene,
    out: &std::path::Path,
) -> Result<Option<Vec<crate::scene::Camera>>, crate::io::FormatError> {
    let path = out.join(SELFCAL_TOML);
    if !needs_self_calibration(scene) || !path.is_file() {
        return Ok(None);
    }
    let mut cameras = scene.cameras.clone();
    for cam in crate::io::calib_toml::read_calibration_toml(&path)? {
        if let Some(c) = scene.camera_index(&cam.name) {
            cameras[c] = crate::scene::Camera { fps: scene.cameras[c].fps, ..cam };
        }
    }
    Ok(Some(cameras))
}

/// The file the self-calibration is written to (Pose2Sim's format), and its report.
pub const SELFCAL_TOML: &str = "calibration_selfcal.toml";
pub const SELFCAL_REPORT: &str = "selfcal.json";

/// The calibrate stage: for footage without a calibration, the cameras from the people once
/// sync has placed them in time (a Pose2Sim TOML the user can keep, and what it assumed).
fn run_calibrate(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Calibrate;
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    outputs.keys.insert(stage.name(), key.clone());
    if !needs_self_calibration(scene) {
        return Ok((true, "calibration given: nothing to calibrate".into()));
    }
    let fresh = store.is_fresh(stage.name(), &key);
    let report: crate::selfcal::SelfCalReport = if fresh {
        let bytes = store.read_file(SELFCAL_REPORT)?;
        let report = serde_json::from_slice(&bytes)
            .map_err(|e| StageError::Input(format!("{}: {e}", store.path(SELFCAL_REPORT).display())))?;
        outputs.cameras = self_calibrated_cameras(scene, store.dir()).map_err(|e| StageError::Input(e.to_string()))?;
        report
    } else {
        let synced = synced_scene(scene, outputs);
        let tracklets = outputs.tracklets.as_deref().unwrap_or_default();
        let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        let links = outputs.sync.as_ref().map_or(Vec::new(), |s| s.weighted_links(&names, tracklets));
        let result = crate::selfcal::self_calibrate(&synced, tracklets, &links, &params.selfcal, job)?;
        let placed: Vec<crate::scene::Camera> = result
            .cameras
            .iter()
            .zip(&scene.cameras)
            .filter(|(c, given)| c.calibrated && !given.calibrated)
            .map(|(c, _)| c.clone())
            .collect();
        let mut files = vec![SELFCAL_REPORT.to_string()];
        if placed.len() >= 2 {
            store.write_file(SELFCAL_TOML, crate::io::calib_toml::calibration_toml(&placed).as_bytes())?;
            files.push(SELFCAL_TOML.to_string());
            outputs.cameras = Some(result.cameras.clone());
        } else if let Err(e) = std::fs::remove_file(store.path(SELFCAL_TOML)) {
            // an earlier run's calibration must not be read back as this one's
            if e.kind() != std::io::ErrorKind::NotFound {
                return Err(StageError::Input(format!("{}: {e}", store.path(SELFCAL_TOML).display())));
            }
        }
        let text = serde_json::to_string_pretty(&result.report).expect("report serialises") + "\n";
        store.write_file(SELFCAL_REPORT, text.as_bytes())?;
        store.record(stage.name(), ArtifactRecord::new(files, key.clone(), p))?;
        result.report
    };
    let placed = report.cameras.len();
    let mut summary = if placed >= 2 {
        format!(
            "{placed}/{} cameras calibrated from the people: reprojection {:.1} px median over {} points, scale \
             from a median stature of {:.2} m ({SELFCAL_TOML}: copy it into the scene's calibration/ to keep it)",
            scene.cameras.len(),
            report.reprojection_px,
            report.points,
            report.assumed_height_m
        )
    } else {
        format!("no calibration from the people ({SELFCAL_REPORT} says why)")
    };
    for (name, why) in &report.left_out {
        summary += &format!("\n           {name}: not calibrated — {why}");
    }
    for m in &report.messages {
        summary += &format!("\n           {m}");
    }
    Ok((fresh, summary))
}

/// The cluster stage: who every detection is (the human edits as constraints), the MOT files and
/// the joins across gaps.
fn run_cluster(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Cluster;
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    // the human edits are an input: a new edit makes the clustering stale
    let log_path = store.path(cluster::edits::EDIT_LOG);
    let log = cluster::edits::read_edit_log(&log_path).map_err(|e| StageError::Input(e.to_string()))?;
    let human = cluster::edits::constraints(&log);
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    let fresh = store.is_fresh(stage.name(), &key);
    let mut reentries: Option<cluster::reentry::Report> = None;
    let mut edges: Option<cluster::SignedEdges> = None;
    let mut queue_summary: Option<(usize, f64)> = None;
    let rows = if fresh {
        read_identities(&store.path("identities.csv"), &names).map_err(|e| StageError::Input(e.to_string()))?
    } else {
        let tracklets = outputs.tracklets.as_deref().unwrap_or_default();
        let synced = synced_scene(scene, outputs);
        let described = outputs.descriptors.as_ref().filter(|d| !d.index.is_empty());
        let method = params.cluster.method.for_scene(&synced, described.is_some());
        if method == cluster::Method::Rcc && described.is_none() {
            return Err(StageError::Input(format!(
                "{}: clustering by appearance (--cluster rcc) needs descriptors, and this scene has no \
                     footage to describe (videos/); --cluster geometry or auto clusters it by geometry",
                scene.root.display()
            )));
        }
        let rows = match (params.people, described, method) {
            // the number of people known and descriptors at hand: the paper's k-means baseline
            (Some(n), Some(d), _) => cluster::identities_from_kmeans(&synced, d, n),
            (_, Some(d), cluster::Method::Rcc) => cluster::identities_from_appearance(
                &synced,
                tracklets,
                d,
                &sync_links(&names, tracklets, outputs.sync.as_ref()),
                &params.cluster,
                &human,
                job,
            )?,
            _ => {
                let cp = cluster::ClusterParams {
                    appearance_joins: params.cluster.method == cluster::Method::Auto,
                    ..cluster_params_for(&params.cluster, outputs.sync.as_ref(), &names)
                };
                job.progress(0.0, "multi-view evidence");
                edges = Some(cluster::multiview_edges(&synced, tracklets, &cp.graph));
                job.check()?;
                let e = edges.as_ref().expect("just computed");
                let c = cluster::identities_from_edges(
                    &synced,
                    tracklets,
                    e,
                    outputs.descriptors.as_ref(),
                    &cp,
                    &human,
                    job,
                )?;
                reentries = Some(c.reentries);
                c.rows
            }
        };
        // the review queue: the decisions a person could overturn, most doubtful first
        let decisions = {
            let mut review = crate::review::Review::new(&synced, tracklets.to_vec(), &rows, Some(store.dir()))
                .map_err(|e| StageError::Input(e.to_string()))?;
            if let Some(s) = outputs.sync.as_ref() {
                let status =
                    names.iter().map(|n| (s.confidence.get(n).copied(), s.unsynchronised.get(n).cloned())).collect();
                review.set_sync(synced.timeline.offsets.clone(), status);
            }
            crate::queue::build(&synced, &review, edges.as_ref(), reentries.as_ref())
        };
        store.write_file(crate::queue::DECISIONS, crate::queue::to_jsonl(&decisions).as_bytes())?;
        queue_summary = Some((decisions.len(), decisions.iter().map(|d| d.urgency()).sum::<f64>()));
        let mut files =
            vec!["identities.csv".to_string(), "tracks/all.txt".to_string(), crate::queue::DECISIONS.to_string()];
        if let Some(r) = &reentries {
            // the joins across gaps, and the pairs left apart for a human to decide
            let text = serde_json::to_string_pretty(r).map_err(|e| StageError::Input(e.to_string()))? + "\n";
            store.write_file("reentries.json", text.as_bytes())?;
            files.push("reentries.json".to_string());
        }
        store.write_file("identities.csv", identities_csv(&names, &rows).as_bytes())?;
        let person: HashMap<(usize, usize, usize), i64> =
            rows.iter().map(|r| ((r.camera, r.frame, r.detection), r.person)).collect();
        let mut all = String::new();
        for (c, name) in names.iter().enumerate() {
            // one MOT track per (tracklet, person): a person's id on every box of theirs
            let mine: Vec<&Tracklet> = tracklets.iter().filter(|t| t.camera == c).collect();
            let label =
                |t: &Tracklet| t.members.first().and_then(|&(f, d)| person.get(&(c, f, d))).map_or(-1, |p| p + 1);
            let text = track2d::mot_lines(&mine, &scene.poses[c], &label);
            for line in text.lines() {
                all.push_str(name);
                all.push(',');
                all.push_str(line);
                all.push('\n');
            }
            let rel = format!("tracks/{name}.txt");
            store.write_file(&rel, text.as_bytes())?;
            files.push(rel);
        }
        store.write_file("tracks/all.txt", all.as_bytes())?;
        store.record(stage.name(), ArtifactRecord::new(files, key.clone(), p))?;
        rows
    };
    let people: std::collections::HashSet<i64> = rows.iter().filter(|r| r.person >= 0).map(|r| r.person).collect();
    let assigned = rows.iter().filter(|r| r.person >= 0).count();
    outputs.keys.insert(stage.name(), key);
    let method = match (params.people, outputs.descriptors.as_ref().filter(|d| !d.index.is_empty())) {
        (Some(_), Some(_)) => " (k-means on descriptors: the paper's baseline)",
        _ => "",
    };
    let mut summary = format!("{} people, {assigned}/{} detections assigned{method}", people.len(), rows.len());
    // the joins across gaps, and the pairs left for a human (fresh runs only)
    if let Some(r) = reentries.as_ref().filter(|r| !r.decisions.is_empty()) {
        summary += &format!("; across gaps {} joined, {} left unsure (reentries.json)", r.joins(), r.undecided());
    }
    if let Some((n, expected)) = queue_summary {
        summary +=
            &format!("; review queue {n} decisions, ≈{expected:.0} detections estimated wrong (decisions.jsonl)");
    }
    outputs.identities = Some(rows);
    Ok((fresh, summary))
}

/// Clustering's epipolar agreement is at least as loose as the one sync needed: a calibration too
/// noisy for the default threshold would otherwise turn true cross-view pairs into disagreements.
/// The clustering parameters with what sync measured: its agreement threshold when looser, and
/// the F it estimated for camera pairs that are not both calibrated.
fn cluster_params_for(p: &ClusterParams, sync: Option<&SyncResult>, names: &[String]) -> ClusterParams {
    let mut q = p.clone();
    if let Some(s) = sync {
        q.graph.fundamental.extend(s.fundamentals(names));
    }
    if let Some((tau, frac)) = sync.and_then(|s| s.agreement) {
        if tau > q.graph.tau_px {
            q.graph.tau_px = tau;
            q.graph.joint_frac = q.graph.joint_frac.min(frac);
        }
    }
    q
}

/// The sync parameters with the offsets set by hand in the edit log.
fn sync_params(store: &Store, params: &Params) -> Result<sync::SyncParams, StageError> {
    let log = cluster::edits::read_edit_log(&store.path(cluster::edits::EDIT_LOG))
        .map_err(|e| StageError::Input(e.to_string()))?;
    Ok(sync::SyncParams { hand: cluster::edits::hand_offsets(&log), ..params.sync.clone() })
}

/// The scene as the stages after sync see it: the offsets sync found (cameras it could not align
/// keep theirs unknown), and the self-calibrated cameras.
fn synced_scene(scene: &Scene, outputs: &StageOutputs) -> Scene {
    let mut s = scene.clone();
    if let Some(r) = &outputs.sync {
        for (c, cam) in scene.cameras.iter().enumerate() {
            if let Some(o) = r.offsets.get(&cam.name) {
                s.timeline.offsets[c] = *o;
            }
        }
    }
    if let Some(cameras) = &outputs.cameras {
        s.cameras = cameras.clone();
    }
    s
}

fn sync_links(names: &[String], tracklets: &[Tracklet], sync: Option<&SyncResult>) -> Vec<(usize, usize)> {
    sync.map_or(Vec::new(), |s| s.tracklet_links(names, tracklets))
}

fn load_descriptors(store: &Store, names: &[String], set: &str) -> Result<crate::descriptor::Descriptors, StageError> {
    crate::descriptor::load_descriptors(store.dir(), names, set).map_err(|e| StageError::Input(e.to_string()))
}

/// The adapt stage: adapted descriptors replace the pretrained ones for the stages after it.
fn run_adapt(
    scene: &Scene,
    store: &mut Store,
    params: &Params,
    fingerprint: &str,
    outputs: &mut StageOutputs,
    job: &Job,
) -> Result<(bool, String), StageError> {
    let stage = Stage::Adapt;
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    let p = stage_params(stage, store, params)?;
    let key = stage_key(stage, fingerprint, &p, outputs);
    outputs.keys.insert(stage.name(), key.clone());
    let Some(pretrained) = outputs.descriptors.as_ref().filter(|d| !d.index.is_empty()) else {
        return Ok((true, "no descriptors: nothing to adapt".into()));
    };
    if store.is_fresh(stage.name(), &key) {
        let d = load_descriptors(store, &names, "adapted")?;
        let summary = format!("{} adapted descriptors up to date", d.index.len());
        outputs.descriptors = Some(d);
        return Ok((true, summary));
    }
    let tracklets = outputs.tracklets.as_deref().unwrap_or_default();
    let matches = outputs.sync.as_ref().map(|s| s.matches.as_slice()).unwrap_or_default();
    // the multitask corpus, described by the scene's backbone (an unreadable corpus stops the stage)
    let labelled = match (&params.adapt.labelled, scene.layout) {
        (Some(dir), Some(layout)) => {
            let corpus = crate::adapt::labelled::read_corpus(dir).map_err(StageError::Input)?;
            job.progress(0.0, "describing the labelled corpus");
            let f =
                crate::adapt::labelled::corpus_features(&corpus, layout, params.reid.as_ref(), &job.part(0.0, 0.1))?;
            Some(f.map_err(StageError::Input)?)
        }
        _ => None,
    };
    let train_job = if labelled.is_some() { job.part(0.1, 1.0) } else { job.clone() };
    let adapted = match crate::adapt::adapt(
        pretrained,
        tracklets,
        matches,
        &names,
        labelled.as_ref(),
        &params.adapt,
        &train_job,
    )? {
        Ok(a) => a,
        Err(why) => return Ok((false, format!("not adapted ({why}); clustering uses the pretrained descriptors"))),
    };
    let d = &adapted.descriptors;
    let m = crate::io::npy::Matrix { rows: d.index.len(), cols: d.dims, data: d.data.clone() };
    store.write_file("descriptors/adapted.npy", &crate::io::npy::npy_bytes(&m))?;
    let key_of = |r: usize| {
        let (c, f, k) = d.index[r];
        format!("{},{f},{k}", names[c])
    };
    let mut csv = String::from("anchor_camera,anchor_frame,anchor_detection,positive_camera,positive_frame,positive_detection,negative_camera,negative_frame,negative_detection\n");
    for t in &adapted.triplets {
        csv.push_str(&format!("{},{},{}\n", key_of(t[0]), key_of(t[1]), key_of(t[2])));
    }
    store.write_file("descriptors/triplets.csv", csv.as_bytes())?;
    adapted.head.save(&store.path("descriptors/head.safetensors")).map_err(StageError::Input)?;
    let rounds: Vec<serde_json::Value> = adapted
        .rounds
        .iter()
        .map(|(t, x, l)| serde_json::json!({"triplets": t, "cross_view_pairs": x, "loss": l}))
        .collect();
    let files = vec![
        "descriptors/adapted.npy".to_string(),
        "descriptors/triplets.csv".into(),
        "descriptors/head.safetensors".into(),
    ];
    store
        .record(stage.name(), ArtifactRecord::new(files, key, serde_json::json!({ "params": p, "rounds": rounds })))?;
    let (t, x, l) = adapted.rounds.last().copied().unwrap_or_default();
    let summary = format!(
        "{} descriptors adapted over {} rounds ({t} triplets, {x} cross-view tracklet pairs, loss {l:.3})",
        d.index.len(),
        adapted.rounds.len()
    );
    outputs.descriptors = Some(adapted.descriptors);
    Ok((false, summary))
}
