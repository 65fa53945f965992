//! One chunk: detection, pixel votes and descriptors of some cameras over a frame range, written
//! into the chunk's own folder with its `shard.json`.

use super::{DetectPart, ShardRecord, StagePart, FORMAT, SHARD_FILE};
use crate::detect::{DetectOptions, ModelCard};
use crate::io::error::FormatError;
use crate::job::{Cancelled, Job};
use crate::pipeline::{stage_params, write_descriptors, RunOptions, Stage};
use crate::scene::Scene;
use crate::store::{write_atomic, Store};
use crate::track2d::{votes_and_descriptors, Vote};
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::Path;
use std::time::Instant;

/// What one chunk computes.
pub struct ChunkRequest<'a> {
    /// The chunk's cameras (indices into the scene's).
    pub cameras: Vec<usize>,
    pub frames: Range<usize>,
    /// Detect with this model and options (else the scene's pose files are the detections).
    pub detect: Option<(&'a ModelCard, &'a DetectOptions)>,
    /// The tracklets stage's pixel votes.
    pub votes: bool,
    /// The describe stage's descriptors.
    pub describe: bool,
    pub options: &'a RunOptions,
}

#[derive(Debug, thiserror::Error)]
pub enum ChunkError {
    #[error(transparent)]
    Cancelled(#[from] Cancelled),
    #[error(transparent)]
    Format(#[from] FormatError),
    #[error(transparent)]
    Store(#[from] crate::store::StoreError),
    #[error("{0}")]
    Stage(String),
}

/// Computes one chunk into `out` (its own folder) and writes its `shard.json` last.
pub fn compute_chunk(mut scene: Scene, req: &ChunkRequest, out: &Path, job: &Job) -> Result<ShardRecord, ChunkError> {
    let store = Store::open(out)?;
    // a folder reused for another chunk must not keep the old record while the new one computes
    let _ = std::fs::remove_file(out.join(SHARD_FILE));
    let params = req.options.params();
    let take_frames: BTreeMap<String, usize> =
        req.cameras.iter().map(|&c| (scene.cameras[c].name.clone(), scene.frames[c])).collect();
    let mut seconds = BTreeMap::new();
    let parts = (req.detect.is_some() as usize + req.votes as usize + req.describe as usize).max(1) as f64;
    let mut part = 0.0;
    let mut next_part = |name: &str, t0: Instant| {
        seconds.insert(name.to_string(), t0.elapsed().as_secs_f64());
        part += 1.0;
        job.part(part / parts, (part + 1.0) / parts)
    };

    let mut sub = job.part(0.0, 1.0 / parts);
    let detect = match req.detect {
        Some((card, opts)) => {
            let t0 = Instant::now();
            let d = detect_part(&mut scene, req, card, opts, out, &sub)?;
            sub = next_part("detect", t0);
            Some(d)
        }
        None => None,
    };
    // the built-in descriptors are the appearance tracker's: with the votes, one decode gives both
    let reuse = req.votes && req.describe && params.reid.is_none() && !params.tracklets.no_pixels;
    let mut described = Vec::new();
    let votes = if req.votes {
        let t0 = Instant::now();
        let rows = votes_part(&scene, req, &params, reuse, &store, &mut described, &sub)?;
        sub = next_part("votes", t0);
        Some(StagePart { params: stage_params(Stage::Tracklets, &store, &params).map_err(stage_err)?, rows })
    } else {
        None
    };
    let descriptors = if req.describe {
        let t0 = Instant::now();
        let d = if reuse { built_in_of(&scene, described) } else { describe_part(&scene, req, &params, &sub)? };
        let all: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
        write_descriptors(&store, &all, &d)?;
        next_part("describe", t0);
        let sp = stage_params(Stage::Describe, &store, &params).map_err(stage_err)?;
        Some(StagePart { params: sp, rows: d.index.len() })
    } else {
        None
    };

    let record = ShardRecord {
        format: FORMAT.to_string(),
        build: crate::BUILD.to_string(),
        // (absolute: the merge may run elsewhere in the shared filesystem's tree)
        scene: std::path::absolute(&scene.root).unwrap_or_else(|_| scene.root.clone()),
        cameras: req.cameras.iter().map(|&c| scene.cameras[c].name.clone()).collect(),
        frames: [req.frames.start, req.frames.end],
        take_frames,
        detect,
        votes,
        descriptors,
        options: req.options.clone(),
        seconds,
    };
    let path = out.join(SHARD_FILE);
    let text = serde_json::to_vec_pretty(&record).expect("shard record serialises");
    write_atomic(&path, &text).map_err(|e| FormatError::io(&path, e))?;
    Ok(record)
}

/// Detection of the chunk's frames — and of the frame after them when it links: the link into the
/// next chunk is this one's to compute — then the scene takes those poses.
fn detect_part(
    scene: &mut Scene,
    req: &ChunkRequest,
    card: &ModelCard,
    opts: &DetectOptions,
    out: &Path,
    job: &Job,
) -> Result<DetectPart, ChunkError> {
    let (key, params) = crate::detect::cached::detect_key(scene, card, opts).map_err(stage_err)?;
    let end = if req.votes { req.frames.end.saturating_add(1) } else { req.frames.end };
    let range = req.frames.start..end;
    let pose = out.join("pose");
    crate::detect::run::detect_chunk(scene, &req.cameras, range.clone(), card, opts, &pose, job).map_err(run_err)?;
    crate::ingest::attach_pose_folders(scene, &pose)?;
    let take = req.cameras.iter().map(|&c| scene.frames[c]).max().unwrap_or(0);
    Ok(DetectPart { key, params, poses: [range.start.min(take), range.end.min(take)] })
}

/// The pixel votes of each camera's frames, written as `votes/<camera>.csv`; with `keep` the
/// built-in descriptors the appearance tracker computed go to `described`. Returns the rows written.
fn votes_part(
    scene: &Scene,
    req: &ChunkRequest,
    params: &crate::pipeline::Params,
    keep: bool,
    store: &Store,
    described: &mut DescriptorRows,
    job: &Job,
) -> Result<usize, ChunkError> {
    let p = &params.tracklets;
    let mut rows = 0;
    if p.no_pixels {
        return Ok(0);
    }
    for (i, &c) in req.cameras.iter().enumerate() {
        let Some(media) = &scene.media[c] else { continue };
        let frames = &scene.poses[c].frames;
        let cam = job.part(i as f64 / req.cameras.len() as f64, (i + 1) as f64 / req.cameras.len() as f64);
        let range = req.frames.clone();
        let (v, kept) = votes_and_descriptors(media, frames, scene.layout, range, &p.pixels, keep, &cam)??;
        described.extend(kept.into_iter().map(|(f, k, v)| ((c, f, k), v)));
        let text = votes_csv(&v, req.frames.clone());
        rows += text.lines().count() - 1;
        store.write_file(&format!("votes/{}.csv", scene.cameras[c].name), text.as_bytes())?;
    }
    Ok(rows)
}

/// Descriptors by `(camera, frame, detection)`, in no particular order.
type DescriptorRows = Vec<((usize, usize, usize), Vec<f32>)>;

/// The built-in descriptors the votes pass kept, in the scene's row order.
fn built_in_of(scene: &Scene, mut described: Vec<((usize, usize, usize), Vec<f32>)>) -> crate::descriptor::Descriptors {
    described.sort_by_key(|r| r.0);
    let mut d = crate::descriptor::Descriptors::default();
    if scene.layout.is_some() {
        d.dims = crate::descriptor::builtin::DIMS;
        for (k, v) in described {
            d.index.push(k);
            d.data.extend(v);
        }
    }
    d
}

/// The describe stage's descriptors of the chunk: the ONNX backbone's, or the built-in ones.
fn describe_part(
    scene: &Scene,
    req: &ChunkRequest,
    params: &crate::pipeline::Params,
    job: &Job,
) -> Result<crate::descriptor::Descriptors, ChunkError> {
    Ok(match &params.reid {
        Some(card) => {
            let workers = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2).min(8);
            let min_kp = crate::descriptor::builtin::MIN_KEYPOINTS;
            crate::descriptor::reid::describe_chunk_onnx(
                scene,
                card,
                &req.cameras,
                req.frames.clone(),
                workers,
                min_kp,
                job,
            )
            .map_err(run_err)?
        }
        None => crate::descriptor::describe_chunk(scene, &req.cameras, req.frames.clone(), job)??,
    })
}

fn run_err(e: crate::onnx::RunError) -> ChunkError {
    match e {
        crate::onnx::RunError::Cancelled(c) => ChunkError::Cancelled(c),
        e => ChunkError::Stage(e.to_string()),
    }
}

fn stage_err(e: impl std::fmt::Display) -> ChunkError {
    ChunkError::Stage(e.to_string())
}

fn vote_text(v: Vote) -> String {
    match v {
        Vote::Abstain => "-".into(),
        Vote::Nobody => "x".into(),
        Vote::To(j) => j.to_string(),
    }
}

/// The votes of the detections of frames `range` (every detection of those frames, one row each).
pub fn votes_csv(votes: &[Vec<[Vote; 3]>], range: Range<usize>) -> String {
    let mut s = String::from("frame,detection,keypoints,dog,appearance\n");
    for f in range.start..range.end.min(votes.len()) {
        for (i, v) in votes[f].iter().enumerate() {
            s.push_str(&format!("{f},{i},{},{},{}\n", vote_text(v[0]), vote_text(v[1]), vote_text(v[2])));
        }
    }
    s
}

/// Reads a chunk's votes file into `votes` (`[frame][detection]`, sized from the detections);
/// every row must name a detection that exists. Returns the frames it held rows for.
pub fn read_votes_csv(
    path: &Path,
    votes: &mut [Vec<[Vote; 3]>],
) -> Result<std::collections::BTreeSet<usize>, FormatError> {
    let text = crate::io::error::read_text(path)?;
    let mut frames = std::collections::BTreeSet::new();
    let parse = |s: &str| -> Option<Vote> {
        match s.trim() {
            "-" => Some(Vote::Abstain),
            "x" => Some(Vote::Nobody),
            n => n.parse().ok().map(Vote::To),
        }
    };
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |why: &str| FormatError::new(path, format!("line {}: {why}: {line:?}", i + 1));
        let cols: Vec<&str> = line.split(',').collect();
        if cols.len() != 5 {
            return Err(bad("expected frame,detection,keypoints,dog,appearance"));
        }
        let f: usize = cols[0].trim().parse().map_err(|_| bad("frame is not a number"))?;
        let d: usize = cols[1].trim().parse().map_err(|_| bad("detection is not a number"))?;
        let v = [parse(cols[2]), parse(cols[3]), parse(cols[4])];
        let [Some(a), Some(b), Some(c)] = v else { return Err(bad("a vote is not a detection index, x or -")) };
        let slot = votes
            .get_mut(f)
            .and_then(|r| r.get_mut(d))
            .ok_or_else(|| bad("no such detection in the merged poses (computed on other detections?)"))?;
        *slot = [a, b, c];
        frames.insert(f);
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn votes_round_trip_and_a_vote_for_a_missing_detection_is_refused() {
        let votes = vec![
            vec![[Vote::To(1), Vote::Nobody, Vote::Abstain]],
            vec![],
            vec![[Vote::Abstain; 3], [Vote::To(0), Vote::To(0), Vote::To(2)]],
        ];
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("v.csv");
        std::fs::write(&p, votes_csv(&votes, 0..3)).unwrap();
        let mut back: Vec<Vec<[Vote; 3]>> = votes.iter().map(|r| vec![[Vote::Abstain; 3]; r.len()]).collect();
        let frames = read_votes_csv(&p, &mut back).unwrap();
        assert_eq!(back, votes);
        assert_eq!(frames.into_iter().collect::<Vec<_>>(), vec![0, 2]);
        // (a chunk's votes against other detections: frame 1 has none)
        std::fs::write(&p, "frame,detection,keypoints,dog,appearance\n1,0,-,-,-\n").unwrap();
        let e = read_votes_csv(&p, &mut back).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("no such detection"), "{e}");
    }
}
