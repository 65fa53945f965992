//! The pixel trackers' opinions about each link from frame f to f+1: bidirectional LK of the
//! detection's keypoints, and bidirectional LK of DoG points inside its box. Each says which
//! detection of the next frame it went to, that it went to none (disagreement), or abstains.

use super::dog::dog_points;
use super::lk::{track_bidirectional, LkParams};
use super::pyramid::{pyramid, Grey, Level};
use crate::io::error::Result;
use crate::io::frames;
use crate::job::{Cancelled, Job};
use crate::scene::{BBox, Detection, Layout, MediaSource};
use std::ops::Range;

/// One tracker's opinion of where a detection went.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Vote {
    /// Too few points tracked to say.
    Abstain,
    /// Tracked, but to no single detection: the link must not be made.
    Nobody,
    To(usize),
}

#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct PixelParams {
    pub lk: LkParams,
    pub levels: usize,
    pub dog_points: usize,
    pub dog_threshold: f32,
    /// A tracked keypoint lands on the same joint of another detection within this share of its size.
    pub joint_radius: f32,
    /// A vote needs this share of the tracked points …
    pub majority: f32,
    /// … and at least this many of them.
    pub min_points: usize,
    /// The appearance tracker votes when its best match is this much closer than the second.
    pub appearance_ratio: f32,
}

impl Default for PixelParams {
    fn default() -> Self {
        PixelParams {
            lk: LkParams::default(),
            levels: 3,
            dog_points: 16,
            dog_threshold: 1.5,
            joint_radius: 0.12,
            majority: 0.5,
            min_points: 3,
            appearance_ratio: 0.1,
        }
    }
}

fn scale(d: &Detection) -> f32 {
    d.bbox().map(|b| b.height().max(b.width())).unwrap_or(0.0).max(30.0)
}

fn tally(counts: &[usize], tracked: usize, p: &PixelParams) -> Vote {
    if tracked < p.min_points {
        return Vote::Abstain;
    }
    let (best, &n) = counts.iter().enumerate().max_by_key(|(_, n)| **n).unwrap_or((0, &0));
    let second = counts.iter().enumerate().filter(|(j, _)| *j != best).map(|(_, n)| *n).max().unwrap_or(0);
    if n as f32 >= p.majority * tracked as f32 && n > second {
        Vote::To(best)
    } else {
        Vote::Nobody
    }
}

fn only_in(boxes: &[Option<BBox>], i: usize, x: f32, y: f32) -> bool {
    boxes[i].is_some_and(|b| b.contains(x, y))
        && boxes.iter().enumerate().all(|(k, b)| k == i || !b.is_some_and(|b| b.contains(x, y)))
}

/// [keypoint vote, DoG vote] for each detection of frame a, towards the detections of frame b.
pub fn frame_votes(
    ga: &Grey,
    pa: &[Level],
    pb: &[Level],
    da: &[Detection],
    db: &[Detection],
    p: &PixelParams,
) -> Vec<[Vote; 2]> {
    let boxes_a: Vec<Option<BBox>> = da.iter().map(|d| d.bbox()).collect();
    let boxes_b: Vec<Option<BBox>> = db.iter().map(|d| d.bbox()).collect();
    da.iter()
        .enumerate()
        .map(|(i, d)| {
            // keypoints: tracked joint lands on the same joint of detection j
            let r = p.joint_radius * scale(d);
            let mut counts = vec![0usize; db.len()];
            let mut tracked = 0;
            for (jn, k) in d.keypoints.iter().enumerate() {
                if !(k.visible() && k.c > 0.3) {
                    continue;
                }
                let Some((x, y)) = track_bidirectional(pa, pb, k.x, k.y, &p.lk) else { continue };
                tracked += 1;
                for (j, o) in db.iter().enumerate() {
                    if let Some(q) = o.keypoints.get(jn).filter(|q| q.visible()) {
                        if (q.x - x).powi(2) + (q.y - y).powi(2) < r * r {
                            counts[j] += 1;
                        }
                    }
                }
            }
            let kp = tally(&counts, tracked, p);
            // DoG points inside this box and no other: land inside one box of the next frame
            let mut counts = vec![0usize; db.len()];
            let mut tracked = 0;
            if let Some(b) = boxes_a[i] {
                for (x, y) in dog_points(ga, &b, p.dog_points, p.dog_threshold) {
                    if !only_in(&boxes_a, i, x, y) {
                        continue;
                    }
                    let Some((nx, ny)) = track_bidirectional(pa, pb, x, y, &p.lk) else { continue };
                    tracked += 1;
                    if let Some(j) = (0..db.len()).find(|&j| only_in(&boxes_b, j, nx, ny)) {
                        counts[j] += 1;
                    }
                }
            }
            [kp, tally(&counts, tracked, p)]
        })
        .collect()
}

/// The descriptor tracker: the next frame's detection that looks most like this one, when it is
/// clearly the most alike (distance ratio test); otherwise it abstains — looking alike is not
/// evidence against a link, several people may share a uniform.
fn appearance_vote(this: Option<&Option<Vec<f32>>>, next: &[Option<Vec<f32>>], p: &PixelParams) -> Vote {
    let Some(Some(a)) = this else { return Vote::Abstain };
    let mut d: Vec<(f32, usize)> = next
        .iter()
        .enumerate()
        .filter_map(|(j, b)| b.as_ref().map(|b| (1.0 - a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>(), j)))
        .collect();
    d.sort_by(|x, y| x.0.total_cmp(&y.0));
    match d.as_slice() {
        [(best, j), (second, _), ..] if *best <= p.appearance_ratio * *second => Vote::To(*j),
        [(_, j)] => Vote::To(*j),
        _ => Vote::Abstain,
    }
}

/// Streams a camera's frames once, in order, keeping only the previous frame's pyramid, and returns
/// the votes of every frame of `range` towards the next: `[frame][detection]` (frames outside the
/// range abstain). A chunk of a sharded run gives its own range and streams one frame past it — the
/// link from its last frame to the next chunk's first is its to compute.
///
/// Three trackers vote: LK of the keypoints, LK of DoG points, and (with `layout`) the built-in
/// appearance descriptor matched between the two frames.
pub fn camera_votes(
    source: &MediaSource,
    frames: &[Vec<Detection>],
    layout: Option<Layout>,
    range: Range<usize>,
    p: &PixelParams,
    job: &Job,
) -> std::result::Result<Result<Vec<Vec<[Vote; 3]>>>, Cancelled> {
    Ok(votes_and_descriptors(source, frames, layout, range, p, false, job)?.map(|(v, _)| v))
}

/// The built-in descriptor of each detection of a frame range: `(frame, detection, descriptor)`.
pub type Described = Vec<(usize, usize, Vec<f32>)>;

/// Votes `[frame][detection]` (keypoints, DoG, appearance).
pub type Votes = Vec<Vec<[Vote; 3]>>;

/// [`camera_votes`], and with `keep` the built-in descriptors of the range's detections too —
/// the appearance tracker computes them anyway, so a chunk that needs both decodes its frames once.
pub fn votes_and_descriptors(
    source: &MediaSource,
    frames: &[Vec<Detection>],
    layout: Option<Layout>,
    range: Range<usize>,
    p: &PixelParams,
    keep: bool,
    job: &Job,
) -> std::result::Result<Result<(Votes, Described)>, Cancelled> {
    let mut kept: Described = Vec::new();
    let mut votes: Vec<Vec<[Vote; 3]>> = frames.iter().map(|d| vec![[Vote::Abstain; 3]; d.len()]).collect();
    type OfFrame = Vec<Option<Vec<f32>>>;
    let mut prev: Option<(usize, Grey, Vec<Level>, OfFrame)> = None;
    let mut visit = |idx: usize, w: usize, h: usize, rgb: &[u8]| {
        let g = Grey::from_rgb(w, h, rgb);
        let pyr = pyramid(&g, p.levels);
        let described: OfFrame = match (layout, frames.get(idx)) {
            (Some(l), Some(dets)) => {
                dets.iter().map(|d| crate::descriptor::builtin::describe(l, d, rgb, w, h)).collect()
            }
            _ => Vec::new(),
        };
        if keep && range.contains(&idx) {
            for (d, v) in frames[idx].iter().zip(&described) {
                if let Some(v) = v {
                    kept.push((idx, d.index, v.clone()));
                }
            }
        }
        if let Some((pi, pg, ppyr, pdesc)) = &prev {
            if *pi + 1 == idx && idx < frames.len() && !frames[*pi].is_empty() && !frames[idx].is_empty() {
                let pix = frame_votes(pg, ppyr, &pyr, &frames[*pi], &frames[idx], p);
                votes[*pi] = pix
                    .iter()
                    .enumerate()
                    .map(|(i, v)| [v[0], v[1], appearance_vote(pdesc.get(i), &described, p)])
                    .collect();
            }
        }
        prev = Some((idx, g, pyr, described));
    };
    let n = frames.len();
    let streamed = range.start.min(n)..range.end.saturating_add(1).min(n);
    let mut next = match frames::stream(source, None, streamed) {
        Ok(s) => s,
        Err(e) => return Ok(Err(e)),
    };
    loop {
        job.check()?;
        match next() {
            Ok(Some(f)) => visit(f.index, f.width as usize, f.height as usize, &f.data),
            Ok(None) => break,
            Err(e) => return Ok(Err(e)),
        }
    }
    Ok(Ok((votes, kept)))
}
