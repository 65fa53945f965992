//! Appearance descriptors per detection: an ONNX ReID backbone when the user gives one, else the
//! built-in pose-guided descriptor that needs no model — the "pretrained" descriptor that
//! adaptation starts from.

pub mod builtin;
pub mod reid;

use crate::io::error::Result;
use crate::io::frames;
use crate::job::{Cancelled, Job};
use crate::scene::Scene;
use rayon::prelude::*;

/// Descriptors of one scene: rows in `(camera, frame, detection)` order.
#[derive(Debug, Clone, Default)]
pub struct Descriptors {
    pub index: Vec<(usize, usize, usize)>,
    pub dims: usize,
    pub data: Vec<f32>,
}

impl Descriptors {
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dims..(i + 1) * self.dims]
    }

    /// Row of each described `(camera, frame, detection)`.
    pub fn lookup(&self) -> std::collections::HashMap<(usize, usize, usize), usize> {
        self.index.iter().enumerate().map(|(i, k)| (*k, i)).collect()
    }

    /// The unit mean of the given detections' descriptors and how many had one.
    pub fn unit_mean(
        &self,
        lookup: &std::collections::HashMap<(usize, usize, usize), usize>,
        detections: impl IntoIterator<Item = (usize, usize, usize)>,
    ) -> (Option<Vec<f32>>, usize) {
        let mut sum = vec![0.0f32; self.dims];
        let mut n = 0;
        for k in detections {
            if let Some(&i) = lookup.get(&k) {
                sum.iter_mut().zip(self.row(i)).for_each(|(s, v)| *s += v);
                n += 1;
            }
        }
        let norm = sum.iter().map(|v| v * v).sum::<f32>().sqrt();
        ((n > 0 && norm > 0.0).then(|| sum.into_iter().map(|v| v / norm).collect()), n)
    }
}

/// Streams each camera's footage once and describes its detections (cameras in parallel).
pub fn describe_scene(scene: &Scene, job: &Job) -> std::result::Result<Result<Descriptors>, Cancelled> {
    let cams: Vec<usize> = (0..scene.cameras.len()).collect();
    describe_chunk(scene, &cams, 0..usize::MAX, job)
}

/// The built-in descriptors of the detections in frames `frames` of cameras `cams` (one chunk of a
/// sharded run; rows in `(camera, frame, detection)` order, as the whole scene's).
pub fn describe_chunk(
    scene: &Scene,
    cams: &[usize],
    frames: std::ops::Range<usize>,
    job: &Job,
) -> std::result::Result<Result<Descriptors>, Cancelled> {
    let Some(layout) = scene.layout else { return Ok(Ok(Descriptors::default())) };
    let done = std::sync::atomic::AtomicUsize::new(0);
    let n = cams.len();
    type Rows = Vec<((usize, usize, usize), Vec<f32>)>;
    let per_cam: Vec<std::result::Result<Result<Rows>, Cancelled>> = cams
        .par_iter()
        .map(|&c| {
            let mut rows = Vec::new();
            let dets = &scene.poses[c].frames;
            if let Some(media) = &scene.media[c] {
                let mut next = match frames::stream(media, None, frames.start..frames.end.min(dets.len())) {
                    Ok(s) => s,
                    Err(e) => return Ok(Err(e)),
                };
                loop {
                    job.check()?;
                    match next() {
                        Ok(Some(fr)) => {
                            let (w, h) = (fr.width as usize, fr.height as usize);
                            for d in dets.get(fr.index).map(Vec::as_slice).unwrap_or(&[]) {
                                if let Some(v) = builtin::describe(layout, d, &fr.data, w, h) {
                                    rows.push(((c, fr.index, d.index), v));
                                }
                            }
                        }
                        Ok(None) => break,
                        Err(e) => return Ok(Err(e)),
                    }
                }
            }
            let k = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            job.progress(k as f64 / n.max(1) as f64, &format!("{k}/{n} cameras"));
            Ok(Ok(rows))
        })
        .collect();
    let mut out = Descriptors { dims: builtin::DIMS, ..Default::default() };
    for r in per_cam {
        match r? {
            Ok(rows) => {
                for (key, v) in rows {
                    out.index.push(key);
                    out.data.extend(v);
                }
            }
            Err(e) => return Ok(Err(e)),
        }
    }
    Ok(Ok(out))
}

/// Reads `<out>/descriptors/<set>.npy` (`pretrained` or `adapted`) and `descriptors/index.csv`
/// (`camera,frame,detection` per row). Errors name the file and line.
pub fn load_descriptors(
    out: &std::path::Path,
    names: &[String],
    set: &str,
) -> std::result::Result<Descriptors, crate::io::error::FormatError> {
    use crate::io::error::FormatError;
    let m = crate::io::npy::read_npy(&out.join(format!("descriptors/{set}.npy")))?;
    let path = out.join("descriptors/index.csv");
    let text = crate::io::error::read_text(&path)?;
    let mut index = Vec::with_capacity(m.rows);
    for (i, line) in text.lines().enumerate().skip(1) {
        if line.trim().is_empty() {
            continue;
        }
        let bad = |what: &str| FormatError::at(&path, format!("line {}", i + 1), format!("{what} in `{line}`"));
        let f: Vec<&str> = line.split(',').map(str::trim).collect();
        let c = names.iter().position(|n| Some(&n.as_str()) == f.first()).ok_or_else(|| bad("unknown camera"))?;
        let num = |k: usize| f.get(k).and_then(|s| s.parse::<usize>().ok()).ok_or_else(|| bad("not a number"));
        index.push((c, num(1)?, num(2)?));
    }
    if index.len() != m.rows {
        return Err(FormatError::new(&path, format!("{} index rows for {} vectors in {set}.npy", index.len(), m.rows)));
    }
    Ok(Descriptors { index, dims: m.cols, data: m.data })
}
