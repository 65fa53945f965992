//! Detection over a scene's footage, pipelined (`job::pipelined`): one thread decodes (and
//! letterboxes) frames, a pool of workers — each with its own session — runs the model, and the
//! results are written in frame order as OpenPose JSON.

use super::decode::{iou, Person};
use super::letterbox::{resample, tiles, Letterbox};
use super::model::{ModelCard, PoseModel};
use crate::io::error::FormatError;
use crate::io::{frames, openpose};
use crate::job::{pipelined, Job};
use crate::onnx::OnnxError;
use crate::scene::{Detection, Keypoint, MediaSource, Scene};
use crate::store::write_atomic;
use serde::Serialize;
use std::ops::Range;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Serialize)]
pub struct DetectOptions {
    /// Run on every N-th frame (1 = all).
    pub every: usize,
    /// Inference workers (each its own session).
    pub workers: usize,
    /// ONNX Runtime threads per worker.
    pub threads: usize,
    /// Tiles per side for small people in large frames (1 = the whole frame only; more adds
    /// overlapping tiles to the whole-frame pass).
    pub tiles: u32,
    pub min_person_score: f32,
    /// Keypoints scoring below this are written as not detected.
    pub min_keypoint_score: f32,
}

impl Default for DetectOptions {
    fn default() -> Self {
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(2);
        DetectOptions {
            every: 1,
            // one single-threaded session per core beats one session with intra-op threads
            // (BENCHMARKS.md: 1.2× on 2 cores)
            workers: cores.min(8),
            threads: 1,
            tiles: 1,
            min_person_score: 0.25,
            min_keypoint_score: 0.2,
        }
    }
}

/// Detection's failures: the model's, the footage's, or a cancel.
pub use crate::onnx::RunError as DetectError;

/// Per camera: frames run and people found.
#[derive(Debug, Clone, Default, Serialize)]
pub struct CameraSummary {
    pub camera: String,
    pub frames: usize,
    pub people: usize,
    pub folder: PathBuf,
}

/// One frame ready for the model: its letterboxed inputs (whole frame first, then tiles).
struct Work {
    frame: usize,
    inputs: Vec<(Letterbox, Vec<u8>)>,
}

/// Opens the models of the pool (one per worker); fails before any decoding when the model is wrong.
pub fn open_pool(card: &ModelCard, opts: &DetectOptions) -> Result<Vec<PoseModel>, OnnxError> {
    (0..opts.workers.max(1)).map(|_| PoseModel::open(card, opts.threads)).collect()
}

/// Detects people in every camera with footage; writes `<pose_root>/<camera>_json/`.
pub fn detect_scene(
    scene: &Scene,
    card: &ModelCard,
    opts: &DetectOptions,
    pose_root: &Path,
    job: &Job,
) -> Result<Vec<CameraSummary>, DetectError> {
    let cams: Vec<usize> = (0..scene.cameras.len()).filter(|&c| scene.media[c].is_some()).collect();
    detect_chunk(scene, &cams, 0..usize::MAX, card, opts, pose_root, job)
}

/// Detects people in frames `frames` of cameras `cams` (one chunk of a sharded run, or the whole
/// take); writes their `<pose_root>/<camera>_json/<camera>_<frame>_keypoints.json`.
pub fn detect_chunk(
    scene: &Scene,
    cams: &[usize],
    frames: Range<usize>,
    card: &ModelCard,
    opts: &DetectOptions,
    pose_root: &Path,
    job: &Job,
) -> Result<Vec<CameraSummary>, DetectError> {
    let mut pool = open_pool(card, opts)?;
    if cams.is_empty() {
        return Err(FormatError::new(&scene.root, "no footage (videos/ or images/) to detect people in").into());
    }
    if let Some(&c) = cams.iter().find(|&&c| scene.media[c].is_none()) {
        let why = format!("camera {} has no footage (videos/ or images/) to detect people in", scene.cameras[c].name);
        return Err(FormatError::new(&scene.root, why).into());
    }
    let every = opts.every.max(1);
    let span = |c: usize| frames.start.min(scene.frames[c])..frames.end.min(scene.frames[c]);
    let total: usize = cams.iter().map(|&c| span(c).len().div_ceil(every)).sum::<usize>().max(1);
    let mut done = 0usize;
    let mut out = Vec::new();
    for &c in cams {
        let name = &scene.cameras[c].name;
        let dir = pose_root.join(format!("{name}_json"));
        std::fs::create_dir_all(&dir).map_err(|e| FormatError::io(&dir, e))?;
        let footage = Footage {
            media: scene.media[c].as_ref().expect("checked: every camera has footage"),
            size: (scene.cameras[c].width, scene.cameras[c].height),
            frames: frames.clone(),
        };
        let counted = detect_camera(footage, card, opts, &mut pool, job, |frame, dets| {
            let path = dir.join(openpose::pose_file_name(name, frame));
            write_atomic(&path, openpose::frame_json(dets).as_bytes()).map_err(|e| FormatError::io(&path, e))?;
            done += 1;
            job.progress(done as f64 / total as f64, &format!("{name} frame {frame}"));
            Ok(())
        })?;
        out.push(CameraSummary { camera: name.clone(), frames: counted.0, people: counted.1, folder: dir });
    }
    Ok(out)
}

/// One camera's footage, its frame size and the frames to run.
struct Footage<'a> {
    media: &'a MediaSource,
    size: (u32, u32),
    frames: Range<usize>,
}

/// Runs one camera through the pipeline; `emit` gets each frame's detections in frame order.
/// Returns (frames, people).
fn detect_camera(
    footage: Footage,
    card: &ModelCard,
    opts: &DetectOptions,
    pool: &mut [PoseModel],
    job: &Job,
    mut emit: impl FnMut(usize, &[Detection]) -> Result<(), DetectError>,
) -> Result<(usize, usize), DetectError> {
    let Footage { media, size: frame_size, frames: range } = footage;
    let input = pool[0].input_size(card, frame_size);
    let pad = pool[0].pre.pad;
    // the whole frame, then tiles; the frame is decoded at the finest scale any of them needs
    let mut regions = vec![((0.0, 0.0), (frame_size.0 as f64, frame_size.1 as f64))];
    if opts.tiles > 1 {
        regions.extend(tiles(frame_size, opts.tiles, 0.2));
    }
    let boxes: Vec<Letterbox> = regions.iter().map(|&(o, r)| Letterbox::fit(o, r, input)).collect();
    let decode_scale = boxes.iter().map(|b| b.scale).fold(0.0, f64::max).min(1.0);
    let decoded = (
        ((frame_size.0 as f64 * decode_scale).round() as u32).max(1),
        ((frame_size.1 as f64 * decode_scale).round() as u32).max(1),
    );
    let every = opts.every.max(1);
    let (min_person, min_kp) = (opts.min_person_score, opts.min_keypoint_score);
    let (mut frames, mut people) = (0usize, 0usize);
    pipelined(
        pool,
        |send| {
            let mut next = frames::stream(media, Some(decoded), range)?;
            while let Some(f) = next()? {
                if f.index % every != 0 {
                    continue;
                }
                let inputs = boxes
                    .iter()
                    .map(|b| {
                        // the letterbox in decoded pixels
                        let d = Letterbox {
                            origin: (b.origin.0 * decode_scale, b.origin.1 * decode_scale),
                            scale: b.scale / decode_scale,
                            ..*b
                        };
                        (*b, resample(&f.data, (f.width, f.height), &d, pad))
                    })
                    .collect();
                if !send(Work { frame: f.index, inputs }) {
                    break; // the consumer stopped (cancelled or failed)
                }
            }
            Ok(())
        },
        |model, work| detect_frame(model, &work, frame_size, min_person, min_kp).map(|d| (work.frame, d)),
        |(frame, dets)| {
            job.check()?;
            frames += 1;
            people += dets.len();
            emit(frame, &dets)
        },
    )?;
    Ok((frames, people))
}

/// The model on every input of a frame, people mapped to frame pixels, tile duplicates merged.
fn detect_frame(
    model: &mut PoseModel,
    work: &Work,
    frame_size: (u32, u32),
    min_person: f32,
    min_kp: f32,
) -> Result<Vec<Detection>, DetectError> {
    let mut found: Vec<Person> = Vec::new();
    for (lb, rgb) in &work.inputs {
        for mut p in model.infer(rgb, lb.input, min_person)? {
            let map = |x: f32, y: f32| {
                let (fx, fy) = lb.to_frame(x as f64, y as f64);
                (fx as f32, fy as f32)
            };
            let (x0, y0) = map(p.bbox[0], p.bbox[1]);
            let (x1, y1) = map(p.bbox[2], p.bbox[3]);
            p.bbox = [x0, y0, x1, y1];
            for k in &mut p.keypoints {
                let (x, y) = map(k[0], k[1]);
                (k[0], k[1]) = (x, y);
            }
            found.push(p);
        }
    }
    if work.inputs.len() > 1 {
        found = merge_tiles(found, min_kp);
    }
    let (w, h) = (frame_size.0 as f32, frame_size.1 as f32);
    Ok(found
        .into_iter()
        .enumerate()
        .map(|(index, p)| Detection {
            frame: work.frame,
            index,
            keypoints: p
                .keypoints
                .iter()
                .map(|&[x, y, c]| {
                    let inside = x >= 0.0 && y >= 0.0 && x < w && y < h;
                    if c >= min_kp && inside {
                        Keypoint { x, y, c }
                    } else {
                        Keypoint::default()
                    }
                })
                .collect(),
        })
        .collect())
}

/// Merges one person seen by the whole-frame pass and by tiles (or cut by a tile border): two
/// detections are one person when their boxes nearly coincide or the keypoints both saw lie within
/// 10 % of the smaller box's diagonal of each other (people who overlap on screen keep apart: their
/// keypoints differ).
fn merge_tiles(mut people: Vec<Person>, min_kp: f32) -> Vec<Person> {
    people.sort_by(|a, b| b.score.total_cmp(&a.score));
    let diag = |b: &[f32; 4]| ((b[2] - b[0]).powi(2) + (b[3] - b[1]).powi(2)).sqrt();
    let same = |p: &Person, q: &Person| {
        if iou(&p.bbox, &q.bbox) > 0.7 {
            return true;
        }
        let mut d: Vec<f32> = p
            .keypoints
            .iter()
            .zip(&q.keypoints)
            .filter(|(a, b)| a[2] >= min_kp && b[2] >= min_kp)
            .map(|(a, b)| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt())
            .collect();
        if d.len() < 4 {
            return false;
        }
        d.sort_by(f32::total_cmp);
        d[d.len() / 2] < 0.1 * diag(&p.bbox).min(diag(&q.bbox))
    };
    let mut kept: Vec<Person> = Vec::new();
    for p in people {
        if !kept.iter().any(|q| same(&p, q)) {
            kept.push(p);
        }
    }
    kept
}

#[cfg(test)]
mod tests {
    use super::*;

    fn person(x: f32, y: f32, w: f32, score: f32) -> Person {
        // a vertical line of joints inside a w × 2w box
        let keypoints = (0..17).map(|j| [x + w / 2.0, y + j as f32 * 2.0 * w / 17.0, 0.9]).collect();
        Person { bbox: [x, y, x + w, y + 2.0 * w], score, keypoints }
    }

    #[test]
    fn tile_duplicates_merge_but_overlapping_people_stay() {
        let whole = person(100.0, 100.0, 100.0, 0.8);
        // the same person from a tile: a slightly different box and keypoints
        let mut tile = person(102.0, 98.0, 96.0, 0.9);
        // cut by the tile border: only the upper joints seen
        let mut cut = person(100.0, 100.0, 100.0, 0.5);
        cut.bbox[3] = 180.0;
        for k in cut.keypoints.iter_mut().skip(7) {
            k[2] = 0.0;
        }
        tile.keypoints[0][0] += 3.0;
        // another person half hidden behind the first: boxes overlap, keypoints do not
        let behind = person(150.0, 110.0, 100.0, 0.6);
        let kept = merge_tiles(vec![whole, tile, cut, behind], 0.2);
        assert_eq!(kept.len(), 2, "{kept:?}");
        assert_eq!(kept[0].score, 0.9, "the better-scoring duplicate is kept");
        assert_eq!(kept[1].score, 0.6);
    }
}
