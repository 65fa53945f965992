//! Past one machine: the per-frame stages (detection, the tracklets' pixel tracking, appearance
//! descriptors) computed in chunks — a camera × a frame range each, on whatever workers a cluster
//! engine gives (Ray, Slurm: `scripts/troupe_ray.py`, `troupe plan --slurm`) — and merged into
//! exactly the artifacts one run writes. The global stages (sync, clustering, 3D) stay on one box.
//!
//! A chunk's folder holds what it computed and `shard.json` (written last: a chunk without it did
//! not finish):
//! - `pose/<camera>_json/`: its detections, frames `A..B` and one frame past `B` (the next chunk's
//!   first: the link from the chunk's last frame to it is the chunk's to compute; the merge checks
//!   that both chunks detected it alike);
//! - `votes/<camera>.csv`: the pixel trackers' votes of every detection of frames `A..B` towards
//!   the next frame (`frame,detection,keypoints,dog,appearance`; a detection index, `x` = nobody,
//!   `-` = abstains). The merge links the whole take from them — linking is light, the pixels are
//!   the cost — so the tracklets are those of one run, across chunk edges too;
//! - `descriptors/index.csv` + `pretrained.npy`: the describe stage's rows of frames `A..B`.
//!
//! The requirement: every worker reads the scene (footage, models) at the path the chunk was
//! planned with and writes its chunk folder where the merge reads it — a shared filesystem.

pub mod compute;
pub mod merge;
pub mod plan;

pub use compute::{compute_chunk, ChunkRequest};
pub use merge::{merge_shards, MergeSummary};
pub use plan::{plan_chunks, slurm_scripts, PlannedChunk};

use crate::io::error::FormatError;
use crate::pipeline::RunOptions;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::ops::Range;
use std::path::{Path, PathBuf};

/// The chunk's record file.
pub const SHARD_FILE: &str = "shard.json";
const FORMAT: &str = "troupe-shard/1";

/// The record a finished chunk leaves: what it covers and how it was computed (the merge refuses
/// chunks that were not computed alike).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ShardRecord {
    pub format: String,
    /// The program's version and code (chunks of another build may compute other answers).
    pub build: String,
    /// The scene folder, as the chunk read it.
    pub scene: PathBuf,
    pub cameras: Vec<String>,
    /// The chunk's frames `[start, end)`, clipped to each camera's take below.
    pub frames: [usize; 2],
    /// Frames in each of the chunk's cameras' takes.
    pub take_frames: BTreeMap<String, usize>,
    /// Detection, when the chunk detected (else the scene's own pose files were used).
    pub detect: Option<DetectPart>,
    /// The tracklets stage's pixel votes, when computed.
    pub votes: Option<StagePart>,
    /// The describe stage's descriptors, when computed.
    pub descriptors: Option<StagePart>,
    /// The run's options (models, methods): the merge writes them as the output's `run_options.json`.
    pub options: RunOptions,
    /// Wall time of each part, seconds.
    pub seconds: BTreeMap<String, f64>,
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DetectPart {
    /// Detection's cache key (build, model hash, footage, options): equal in every chunk of one run.
    pub key: String,
    pub params: serde_json::Value,
    /// Frames of pose files written `[start, end)` (the chunk's own and the overlap frame).
    pub poses: [usize; 2],
}

#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct StagePart {
    /// The stage's parameters as they enter its cache key.
    pub params: serde_json::Value,
    /// Rows written.
    pub rows: usize,
}

impl ShardRecord {
    /// The chunk's own frames of one camera (its range clipped to that camera's take).
    pub fn own(&self, camera: &str) -> Range<usize> {
        let n = self.take_frames.get(camera).copied().unwrap_or(0);
        self.frames[0].min(n)..self.frames[1].min(n)
    }
}

/// Reads a chunk's `shard.json`; a folder without one is a chunk that did not finish.
pub fn read_record(dir: &Path) -> Result<ShardRecord, FormatError> {
    let path = dir.join(SHARD_FILE);
    if !path.is_file() {
        return Err(FormatError::new(
            dir,
            format!("no {SHARD_FILE}: not a chunk folder, or its chunk did not finish (run it again)"),
        ));
    }
    let text = crate::io::error::read_text(&path)?;
    let r: ShardRecord = serde_json::from_str(&text).map_err(|e| FormatError::new(&path, e.to_string()))?;
    if r.format != FORMAT {
        return Err(FormatError::new(&path, format!("format {:?}, this program reads {FORMAT:?}", r.format)));
    }
    if r.frames[0] >= r.frames[1] {
        return Err(FormatError::new(
            &path,
            format!("frames {:?}: not a range (the start must come before the end)", r.frames),
        ));
    }
    if let Some(c) = r.cameras.iter().find(|c| !r.take_frames.contains_key(*c)) {
        return Err(FormatError::new(&path, format!("camera {c} has no take_frames entry")));
    }
    if let Some(d) = r.detect.as_ref().filter(|d| d.poses[0] > d.poses[1]) {
        return Err(FormatError::new(&path, format!("detect.poses {:?}: not a range", d.poses)));
    }
    Ok(r)
}

/// `A..B` (B excluded) or `A..` (to the end of the take).
pub fn parse_frames(s: &str) -> Result<Range<usize>, String> {
    let bad = || format!("--frames {s}: expected A..B (frames A to B−1) or A.. (A to the end), e.g. 0..1800");
    let (a, b) = s.split_once("..").ok_or_else(bad)?;
    let a: usize = a.trim().parse().map_err(|_| bad())?;
    let b: usize = if b.trim().is_empty() { usize::MAX } else { b.trim().parse().map_err(|_| bad())? };
    if b <= a {
        return Err(format!("--frames {s}: the range is empty (B must be greater than A)"));
    }
    Ok(a..b)
}

/// Text of a frame range for messages: `40..50`, or `40..end`.
pub fn show(r: &Range<usize>) -> String {
    if r.end == usize::MAX {
        format!("{}..end", r.start)
    } else {
        format!("{}..{}", r.start, r.end)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_ranges_parse_and_refuse_what_they_cannot_mean() {
        assert_eq!(parse_frames("0..1800").unwrap(), 0..1800);
        assert_eq!(parse_frames(" 50.. ").unwrap(), 50..usize::MAX);
        for bad in ["10", "a..b", "5..5", "9..3", "..4"] {
            assert!(parse_frames(bad).is_err(), "{bad}");
        }
        assert_eq!(show(&(3..usize::MAX)), "3..end");
    }
}
