//! `troupe merge`: chunks into the artifacts one run writes — pose folders, tracklets (linked over
//! the whole take from the chunks' pixel votes), descriptors — recorded under the cache keys a run
//! would give them, so that `troupe run` continues from them. Everything is checked before
//! anything is written: chunks computed alike, every frame of every camera computed exactly once,
//! the frames two chunks both detected detected alike; otherwise it refuses, naming the chunks.

use super::compute::read_votes_csv;
use super::{read_record, show, ShardRecord};
use crate::io::error::FormatError;
use crate::io::openpose::pose_file_name;
use crate::job::Job;
use crate::pipeline::{adopt, Adopted};
use crate::scene::Scene;
use crate::store::{write_atomic, Store};
use crate::track2d::{link_camera, Vote};
use rayon::prelude::*;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// What a merge combined.
#[derive(Debug, Clone, serde::Serialize)]
pub struct MergeSummary {
    pub chunks: usize,
    pub cameras: usize,
    pub pose_files: usize,
    pub tracklets: Option<usize>,
    pub descriptors: Option<usize>,
    /// Sum of the chunks' own wall times (detect + votes + describe), seconds.
    pub chunk_seconds: f64,
}

#[derive(Debug, thiserror::Error)]
pub enum MergeError {
    /// The chunks cannot be merged as given (the message names them and says what to do).
    #[error("{0}")]
    Refused(String),
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error("{0}")]
    Stage(String),
}

struct Chunk {
    dir: PathBuf,
    record: ShardRecord,
}

impl Chunk {
    fn name(&self) -> String {
        self.dir.display().to_string()
    }
}

/// Merges the chunk folders `dirs` into `out` (the scene is the one the chunks name, or
/// `scene_root` when the shared folder is mounted elsewhere here).
pub fn merge_shards(
    dirs: &[PathBuf],
    out: &Path,
    scene_root: Option<&Path>,
    job: &Job,
) -> Result<MergeSummary, MergeError> {
    if dirs.is_empty() {
        return Err(MergeError::Refused("no chunk folders to merge".into()));
    }
    let chunks: Vec<Chunk> = dirs
        .iter()
        .map(|d| Ok(Chunk { dir: d.clone(), record: read_record(d)? }))
        .collect::<Result<_, FormatError>>()?;
    check_alike(&chunks)?;
    let first = &chunks[0].record;
    // the merge records its artifacts under its own build's keys: they must be its own build's answers
    if first.build != crate::BUILD {
        return Err(MergeError::Refused(format!(
            "chunk {} was computed by troupe {}, this is troupe {}: merge with the build that computed the chunks, \
             or compute them again with this one",
            chunks[0].name(),
            first.build,
            crate::BUILD
        )));
    }
    let root = scene_root.map(Path::to_path_buf).unwrap_or_else(|| first.scene.clone());
    let mut scene = crate::ingest::open_scene(&root)?;
    let owners = coverage(&chunks, &scene)?;
    job.progress(0.05, "checked the chunks");

    let mut store = Store::open(out)?;
    let mut pose_files = 0;
    if let Some(detect) = &first.detect {
        let every = detect.params.get("every").and_then(|v| v.as_u64()).unwrap_or(1).max(1) as usize;
        let staging = out.join(".pose-merging");
        let _ = std::fs::remove_dir_all(&staging);
        let staged = stage_poses(&chunks, &scene, &owners, every, &staging);
        let staged = match staged {
            Ok(n) => n,
            Err(e) => {
                let _ = std::fs::remove_dir_all(&staging);
                return Err(e);
            }
        };
        pose_files = staged;
        // nothing below may look up to date while it is rewritten
        for name in ["detect", "tracklets", "describe"] {
            store.forget(name)?;
        }
        let cams: Vec<String> = owners.iter().map(|(c, _)| scene.cameras[*c].name.clone()).collect();
        swap_in(&staging, &out.join("pose"))?;
        let names: Vec<&str> = cams.iter().map(String::as_str).collect();
        crate::detect::cached::record_detect(&mut store, &names, detect.key.clone(), detect.params.clone())?;
        crate::ingest::attach_pose_folders(&mut scene, &out.join("pose"))?;
    } else {
        for name in ["tracklets", "describe"] {
            store.forget(name)?;
        }
    }
    job.progress(0.4, "poses merged");
    let params = first.options.params();

    let tracklets = if first.votes.is_some() {
        let t = link_from_votes(&chunks, &scene, &owners, &params)?;
        adopt(&scene, &mut store, &params, Adopted::Tracklets(&t)).map_err(|e| MergeError::Stage(e.to_string()))?;
        Some(t.len())
    } else {
        None
    };
    job.progress(0.8, "tracklets linked");

    let descriptors = if first.descriptors.is_some() {
        let d = concat_descriptors(&chunks, &scene)?;
        adopt(&scene, &mut store, &params, Adopted::Descriptors(&d)).map_err(|e| MergeError::Stage(e.to_string()))?;
        Some(d.index.len())
    } else {
        None
    };
    crate::pipeline::write_run_options(out, &first.options)
        .map_err(|e| FormatError::io(out.join(crate::pipeline::RUN_OPTIONS), e))?;
    job.progress(1.0, "merged");
    Ok(MergeSummary {
        chunks: chunks.len(),
        cameras: owners.len(),
        pose_files,
        tracklets,
        descriptors,
        chunk_seconds: chunks.iter().map(|c| c.record.seconds.values().sum::<f64>()).sum(),
    })
}

/// Every chunk computed alike: one build, one scene, the same options and the same parts.
fn check_alike(chunks: &[Chunk]) -> Result<(), MergeError> {
    let a = &chunks[0];
    for b in &chunks[1..] {
        let (ra, rb) = (&a.record, &b.record);
        let differs = |what: &str, x: String, y: String| {
            MergeError::Refused(format!(
                "chunks {} and {} were not computed alike: {what} differs ({x} vs {y}); compute every chunk \
                 with one build of troupe and the same options, then merge",
                a.name(),
                b.name()
            ))
        };
        if ra.build != rb.build {
            return Err(differs("the troupe build", ra.build.clone(), rb.build.clone()));
        }
        if ra.scene != rb.scene {
            return Err(differs("the scene", ra.scene.display().to_string(), rb.scene.display().to_string()));
        }
        if ra.options != rb.options {
            return Err(differs("the run options", ra.options.describe(), rb.options.describe()));
        }
        let part = |p: bool| if p { "computed" } else { "not computed" }.to_string();
        match (&ra.detect, &rb.detect) {
            (Some(x), Some(y)) if x.key != y.key => {
                let why = if x.params != y.params {
                    format!("{} vs {}", x.params, y.params)
                } else {
                    "the same options: another pose model file or other footage".into()
                };
                let short = |k: &str| k.get(..12).unwrap_or(k).to_string();
                return Err(differs(
                    "detection",
                    format!("key {}", short(&x.key)),
                    format!("key {} — {why}", short(&y.key)),
                ));
            }
            (x, y) if x.is_some() != y.is_some() => {
                return Err(differs("detection", part(x.is_some()), part(y.is_some())));
            }
            _ => {}
        }
        for (what, x, y) in
            [("the tracklets' votes", &ra.votes, &rb.votes), ("the descriptors", &ra.descriptors, &rb.descriptors)]
        {
            match (x, y) {
                (Some(x), Some(y)) if x.params != y.params => {
                    return Err(differs(what, x.params.to_string(), y.params.to_string()))
                }
                (x, y) if x.is_some() != y.is_some() => {
                    return Err(differs(what, part(x.is_some()), part(y.is_some())))
                }
                _ => {}
            }
        }
        for (cam, n) in &rb.take_frames {
            if let Some(m) = ra.take_frames.get(cam).filter(|m| *m != n) {
                return Err(differs(&format!("{cam}'s frame count"), m.to_string(), n.to_string()));
            }
        }
    }
    Ok(())
}

/// Per camera to merge: its chunks' own ranges in frame order, which must tile its take exactly.
type Owners = Vec<(usize, Vec<(Range<usize>, usize)>)>;

fn coverage(chunks: &[Chunk], scene: &Scene) -> Result<Owners, MergeError> {
    let mut per_cam: Vec<Vec<(Range<usize>, usize)>> = vec![Vec::new(); scene.cameras.len()];
    for (i, ch) in chunks.iter().enumerate() {
        for cam in &ch.record.cameras {
            let c = scene.camera_index(cam).ok_or_else(|| {
                MergeError::Refused(format!(
                    "chunk {} names camera {cam}, which scene {} does not have",
                    ch.name(),
                    scene.root.display()
                ))
            })?;
            let n = ch.record.take_frames.get(cam).copied().unwrap_or(0);
            if n != scene.frames[c] {
                return Err(MergeError::Refused(format!(
                    "chunk {} saw {cam} with {n} frames, the scene has {} now (footage changed since?): compute \
                     the chunks again",
                    ch.name(),
                    scene.frames[c]
                )));
            }
            let own = ch.record.own(cam);
            if !own.is_empty() {
                per_cam[c].push((own, i));
            }
        }
    }
    let first = &chunks[0].record;
    // the per-frame work needs pixels: every camera with footage must be there, whole
    let pixels = first.detect.is_some() || first.descriptors.is_some() || first.votes.is_some();
    let mut owners = Vec::new();
    for (c, mut list) in per_cam.into_iter().enumerate() {
        let cam = &scene.cameras[c].name;
        if list.is_empty() {
            if pixels && scene.media[c].is_some() {
                return Err(MergeError::Refused(format!(
                    "missing chunk: no chunk computed camera {cam} (frames 0..{}); compute it, then merge again",
                    scene.frames[c]
                )));
            }
            continue;
        }
        list.sort_by_key(|(r, _)| (r.start, r.end));
        let mut at = 0;
        for (k, (r, i)) in list.iter().enumerate() {
            if k > 0 {
                let (pr, pi) = &list[k - 1];
                if pr == r {
                    return Err(MergeError::Refused(format!(
                        "duplicated chunk: {} and {} both computed {cam} frames {}; merge one of them",
                        chunks[*pi].name(),
                        chunks[*i].name(),
                        show(r)
                    )));
                }
                if r.start < pr.end {
                    return Err(MergeError::Refused(format!(
                        "chunks {} and {} both computed {cam} frames {}..{} (overlapping ranges): plan chunks that \
                         meet end to start",
                        chunks[*pi].name(),
                        chunks[*i].name(),
                        r.start,
                        pr.end.min(r.end)
                    )));
                }
            }
            if r.start > at {
                return Err(MergeError::Refused(format!(
                    "missing chunk: no chunk computed {cam} frames {at}..{} (before {}); compute it, then merge again",
                    r.start,
                    chunks[*i].name()
                )));
            }
            at = r.end;
        }
        if at < scene.frames[c] {
            return Err(MergeError::Refused(format!(
                "missing chunk: no chunk computed {cam} frames {at}..{} (the end of its take); compute it, then merge \
                 again",
                scene.frames[c]
            )));
        }
        owners.push((c, list));
    }
    Ok(owners)
}

/// Copies every chunk's pose files of its own frames into `staging/<camera>_json/`, checking that
/// each frame expected is there and that the frame past a chunk's end, which it detected too, is
/// byte for byte what the next chunk detected. Returns the files staged.
fn stage_poses(
    chunks: &[Chunk],
    scene: &Scene,
    owners: &Owners,
    every: usize,
    staging: &Path,
) -> Result<usize, MergeError> {
    let mut n = 0;
    for (c, list) in owners {
        let cam = &scene.cameras[*c].name;
        let dir = staging.join(format!("{cam}_json"));
        std::fs::create_dir_all(&dir).map_err(|e| FormatError::io(&dir, e))?;
        for (k, (r, i)) in list.iter().enumerate() {
            let src = chunks[*i].dir.join("pose").join(format!("{cam}_json"));
            for f in r.clone() {
                let name = pose_file_name(cam, f);
                let (from, to) = (src.join(&name), dir.join(&name));
                // a hard link where the chunk is on the output's filesystem (an hour of 16 cameras is
                // 1.7 M pose files: links move no bytes), else a copy
                if from.is_file() && std::fs::hard_link(&from, &to).is_ok() {
                    n += 1;
                    continue;
                }
                match std::fs::read(&from) {
                    Ok(bytes) => {
                        write_atomic(&to, &bytes).map_err(|e| FormatError::io(&to, e))?;
                        n += 1;
                    }
                    Err(_) if f % every != 0 => {}
                    Err(e) => {
                        return Err(MergeError::Refused(format!(
                            "chunk {} lacks its pose file of {cam} frame {f} ({}: {e}); compute the chunk again",
                            chunks[*i].name(),
                            from.display()
                        )))
                    }
                }
            }
            // the overlap frame: detected by this chunk and by the next
            if let Some((next, j)) = list.get(k + 1) {
                if r.end % every != 0 {
                    continue;
                }
                let name = pose_file_name(cam, next.start);
                let mine = std::fs::read(src.join(&name)).ok();
                let theirs = std::fs::read(chunks[*j].dir.join("pose").join(format!("{cam}_json")).join(&name)).ok();
                if chunks[*i].record.votes.is_some() && mine != theirs {
                    return Err(MergeError::Refused(format!(
                        "chunks {} and {} disagree on {cam} frame {} (both detected it, differently{}): compute them \
                         with one build, model and options",
                        chunks[*i].name(),
                        chunks[*j].name(),
                        next.start,
                        if mine.is_none() { "; the first lacks its file" } else { "" }
                    )));
                }
            }
        }
    }
    Ok(n)
}

/// Puts the staged pose folder in place of the output's in one rename (every camera old or every
/// camera new; the old folder removed after).
fn swap_in(staging: &Path, pose: &Path) -> Result<(), MergeError> {
    let old = pose.with_file_name(format!(".pose-old-{}", std::process::id()));
    if pose.exists() {
        std::fs::rename(pose, &old).map_err(|e| FormatError::io(pose, e))?;
    }
    std::fs::rename(staging, pose).map_err(|e| FormatError::io(pose, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}

/// The tracklets of the whole take: every camera's votes gathered from its chunks, then linked as
/// one run links them.
fn link_from_votes(
    chunks: &[Chunk],
    scene: &Scene,
    owners: &Owners,
    params: &crate::pipeline::Params,
) -> Result<Vec<crate::io::truth_csv::Tracklet>, MergeError> {
    let mut votes: Vec<Option<Vec<Vec<[Vote; 3]>>>> = vec![None; scene.cameras.len()];
    if !params.tracklets.no_pixels {
        for (c, list) in owners {
            if scene.media[*c].is_none() {
                continue;
            }
            let cam = &scene.cameras[*c].name;
            let frames = &scene.poses[*c].frames;
            let mut v: Vec<Vec<[Vote; 3]>> = frames.iter().map(|d| vec![[Vote::Abstain; 3]; d.len()]).collect();
            for (r, i) in list {
                let path = chunks[*i].dir.join(format!("votes/{cam}.csv"));
                let seen = read_votes_csv(&path, &mut v)?;
                let missing = r.clone().find(|f| frames.get(*f).is_some_and(|d| !d.is_empty()) && !seen.contains(f));
                let outside = seen.iter().find(|f| !r.contains(f));
                if let Some(f) = missing.or(outside.copied()) {
                    return Err(MergeError::Refused(format!(
                        "chunk {}'s votes do not match the merged poses at {cam} frame {f} ({}): compute the chunk \
                         again",
                        chunks[*i].name(),
                        path.display()
                    )));
                }
            }
            votes[*c] = Some(v);
        }
    }
    let per_cam: Vec<Vec<crate::io::truth_csv::Tracklet>> = (0..scene.cameras.len())
        .into_par_iter()
        .map(|c| link_camera(c, &scene.poses[c], &params.tracklets.link, votes[c].as_deref()))
        .collect();
    Ok(per_cam.into_iter().flatten().collect())
}

/// Every chunk's descriptor rows, in the scene's `(camera, frame, detection)` order; each row must
/// be of the chunk's own cameras and frames.
fn concat_descriptors(chunks: &[Chunk], scene: &Scene) -> Result<crate::descriptor::Descriptors, MergeError> {
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    type Row<'a> = ((usize, usize, usize), &'a [f32]);
    let mut rows: Vec<Row> = Vec::new();
    let loaded: Vec<crate::descriptor::Descriptors> = chunks
        .iter()
        .map(|ch| crate::descriptor::load_descriptors(&ch.dir, &names, "pretrained"))
        .collect::<Result<_, _>>()?;
    let dims = loaded.iter().find(|d| !d.index.is_empty()).map(|d| d.dims).unwrap_or(0);
    for (ch, d) in chunks.iter().zip(&loaded) {
        if !d.index.is_empty() && d.dims != dims {
            return Err(MergeError::Refused(format!(
                "chunk {} has descriptors of {} dimensions, the others {dims}",
                ch.name(),
                d.dims
            )));
        }
        for (i, &(c, f, k)) in d.index.iter().enumerate() {
            if !ch.record.cameras.contains(&names[c]) || !ch.record.own(&names[c]).contains(&f) {
                return Err(MergeError::Refused(format!(
                    "chunk {} holds a descriptor of {} frame {f}, outside its own cameras and frames",
                    ch.name(),
                    names[c]
                )));
            }
            rows.push(((c, f, k), d.row(i)));
        }
    }
    rows.sort_by_key(|r| r.0);
    let mut out = crate::descriptor::Descriptors { dims, ..Default::default() };
    for (k, v) in rows {
        out.index.push(k);
        out.data.extend_from_slice(v);
    }
    Ok(out)
}
