//! An ONNX person re-identification backbone: any model taking [B, 3, H, W] crops and returning
//! [B, D] features (OSNet, …). Crops are cut around each detection's keypoints, stretched to the
//! model's input (as ReID models are trained), normalised per the card, batched, and run on a pool
//! of sessions while one thread decodes (`job::pipelined`).

use crate::io::images;
use crate::job::{pipelined, Job};
use crate::onnx::{Element, Input, Model, OnnxError};
use crate::scene::{Detection, Scene};
use serde::{Deserialize, Serialize};
use std::path::PathBuf;

/// What a user says about a ReID model (troupe.toml `[reid]` or CLI flags).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReidCard {
    pub model: PathBuf,
    /// Input (width, height) when the model's is dynamic (default 128 × 256, the ReID convention).
    pub input: Option<[u32; 2]>,
    /// Per-channel mean and std on 0–1 RGB (default ImageNet's, as torchreid models expect).
    #[serde(default = "imagenet_mean")]
    pub mean: [f32; 3],
    #[serde(default = "imagenet_std")]
    pub std: [f32; 3],
    /// Which output holds the features (default: the only / first one).
    pub output: Option<String>,
}

fn imagenet_mean() -> [f32; 3] {
    [0.485, 0.456, 0.406]
}
fn imagenet_std() -> [f32; 3] {
    [0.229, 0.224, 0.225]
}

impl ReidCard {
    pub fn new(model: PathBuf) -> ReidCard {
        ReidCard { model, input: None, mean: imagenet_mean(), std: imagenet_std(), output: None }
    }
}

/// A ReID model checked against its card.
pub struct ReidModel {
    model: Model,
    /// (w, h) of a crop.
    pub input: (u32, u32),
    pub dims: usize,
    output: usize,
    mean: [f32; 3],
    std: [f32; 3],
    /// The model accepts any batch size.
    pub dynamic_batch: bool,
}

impl ReidModel {
    pub fn open(card: &ReidCard, threads: usize) -> Result<ReidModel, OnnxError> {
        let model = Model::open(&card.model, threads)?;
        let err = |m: String| OnnxError::Model { path: card.model.clone(), message: m };
        let found = || {
            let i: Vec<String> = model.inputs.iter().map(|s| s.to_string()).collect();
            let o: Vec<String> = model.outputs.iter().map(|s| s.to_string()).collect();
            format!("found inputs {} and outputs {}", i.join("; "), o.join("; "))
        };
        let input = match model.inputs.as_slice() {
            [i] if i.shape.len() == 4 && i.shape[1] == 3 && i.element == Element::F32 => i.clone(),
            _ => return Err(err(format!("not a ReID model: expected one input f32 [B, 3, H, W]; {}", found()))),
        };
        let (h, w) = (input.shape[2], input.shape[3]);
        let size = match (h > 0 && w > 0, card.input) {
            (true, Some([cw, ch])) if (cw as i64, ch as i64) != (w, h) => {
                return Err(err(format!("the card's input {cw}×{ch} does not fit the model's {w}×{h}")))
            }
            (true, _) => (w as u32, h as u32),
            (false, Some([cw, ch])) => (cw, ch),
            (false, None) => (128, 256),
        };
        let output = match &card.output {
            Some(name) => model
                .outputs
                .iter()
                .position(|o| &o.name == name)
                .ok_or_else(|| err(format!("no output named `{name}`; {}", found())))?,
            None => 0,
        };
        let o = model.outputs.get(output).ok_or_else(|| err(format!("no outputs; {}", found())))?;
        if o.shape.len() != 2 || o.element != Element::F32 || o.shape[1] <= 0 {
            return Err(err(format!("the features output is not f32 [B, D]; {}", found())));
        }
        let dims = o.shape[1] as usize;
        let dynamic_batch = input.shape[0] < 0;
        Ok(ReidModel { model, input: size, dims, output, mean: card.mean, std: card.std, dynamic_batch })
    }

    /// Features of a batch of crops (each packed RGB8 of the input size), L2-normalised.
    pub fn features(&mut self, crops: &[Vec<u8>]) -> Result<Vec<Vec<f32>>, OnnxError> {
        let (w, h) = (self.input.0 as usize, self.input.1 as usize);
        let mut out = Vec::with_capacity(crops.len());
        let batch = if self.dynamic_batch { 32 } else { 1 };
        for chunk in crops.chunks(batch) {
            let mut data = Vec::with_capacity(chunk.len() * 3 * w * h);
            for crop in chunk {
                for c in 0..3 {
                    data.extend(crop.chunks_exact(3).map(|p| (p[c] as f32 / 255.0 - self.mean[c]) / self.std[c]));
                }
            }
            let r = self.model.run(&[chunk.len(), 3, h, w], Input::F32(&data))?;
            let f = &r[self.output];
            for i in 0..chunk.len() {
                let mut v = f.data[i * self.dims..(i + 1) * self.dims].to_vec();
                let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
                v.iter_mut().for_each(|x| *x /= n);
                out.push(v);
            }
        }
        Ok(out)
    }
}

/// The crop box of a detection: its keypoints' box widened by 15 % each side, 12 % above (the
/// head's top is above the eyes) and 8 % below (feet below the ankles); `None` when too small.
pub fn crop_box(d: &Detection, w: u32, h: u32) -> Option<[f32; 4]> {
    let b = d.bbox()?;
    let (bw, bh) = (b.width().max(1.0), b.height().max(1.0));
    let x0 = (b.left - 0.15 * bw).max(0.0);
    let x1 = (b.right + 0.15 * bw).min(w as f32);
    let y0 = (b.top - 0.12 * bh).max(0.0);
    let y1 = (b.bottom + 0.08 * bh).min(h as f32);
    (x1 - x0 >= 4.0 && y1 - y0 >= 8.0).then_some([x0, y0, x1, y1])
}

/// Bilinear resample of a box of a packed RGB8 frame to `out` (w, h), stretched.
pub fn crop_resize(rgb: &[u8], size: (u32, u32), b: [f32; 4], out: (u32, u32)) -> Vec<u8> {
    let (ow, oh) = (out.0 as usize, out.1 as usize);
    let step = ((b[2] - b[0]) as f64 / ow as f64, (b[3] - b[1]) as f64 / oh as f64);
    let mut v = vec![0u8; ow * oh * 3];
    images::resample_rgb(rgb, size, (b[0] as f64, b[1] as f64), step, (ow, oh), &mut v, ow);
    v
}

type Key = (usize, usize, usize);

/// ONNX descriptors of every detection with ≥ `min_keypoints` keypoints, cameras one after the
/// other, each decoded on one thread while `workers` sessions run batches.
pub fn describe_scene_onnx(
    scene: &Scene,
    card: &ReidCard,
    workers: usize,
    min_keypoints: usize,
    job: &Job,
) -> Result<super::Descriptors, ReidError> {
    let cams: Vec<usize> = (0..scene.cameras.len()).collect();
    describe_chunk_onnx(scene, card, &cams, 0..usize::MAX, workers, min_keypoints, job)
}

/// The ONNX descriptors of frames `frames` of cameras `cams` (one chunk of a sharded run).
pub fn describe_chunk_onnx(
    scene: &Scene,
    card: &ReidCard,
    cams: &[usize],
    range: std::ops::Range<usize>,
    workers: usize,
    min_keypoints: usize,
    job: &Job,
) -> Result<super::Descriptors, ReidError> {
    // open (and check) every session before decoding anything
    let mut pool: Vec<ReidModel> = (0..workers.max(1)).map(|_| ReidModel::open(card, 1)).collect::<Result<_, _>>()?;
    let (input, dims) = (pool[0].input, pool[0].dims);
    let span = |c: usize| {
        let n = scene.poses[c].frames.len();
        range.start.min(n)..range.end.min(n)
    };
    let total: usize = cams.iter().map(|&c| span(c).len()).sum::<usize>().max(1);
    let mut done = 0usize;
    let mut rows: Vec<(Key, Vec<f32>)> = Vec::new();
    for &c in cams {
        let Some(media) = &scene.media[c] else { continue };
        let frames = &scene.poses[c].frames;
        let name = &scene.cameras[c].name;
        pipelined::<_, _, _, ReidError>(
            &mut pool,
            |send| {
                let mut keys = Vec::new();
                let mut crops = Vec::new();
                // false once the consumer stopped
                let mut visit = |f: usize, w: u32, h: u32, rgb: &[u8]| -> bool {
                    for d in frames.get(f).map(Vec::as_slice).unwrap_or(&[]) {
                        if d.visible_count() < min_keypoints {
                            continue;
                        }
                        if let Some(b) = crop_box(d, w, h) {
                            keys.push((c, f, d.index));
                            crops.push(crop_resize(rgb, (w, h), b, input));
                        }
                    }
                    crops.len() < 32 || send((std::mem::take(&mut keys), std::mem::take(&mut crops)))
                };
                let mut next = crate::io::frames::stream(media, None, span(c))?;
                while let Some(fr) = next()? {
                    if !visit(fr.index, fr.width, fr.height, &fr.data) {
                        break;
                    }
                }
                if !crops.is_empty() {
                    send((keys, crops));
                }
                Ok(())
            },
            |m, (keys, crops): (Vec<Key>, Vec<Vec<u8>>)| Ok((keys, m.features(&crops)?)),
            |(keys, feats)| {
                job.check()?;
                let last = keys.last().map(|k| k.1).unwrap_or(0);
                rows.extend(keys.into_iter().zip(feats));
                let into = last.saturating_sub(span(c).start);
                job.progress((done + into) as f64 / total as f64, &format!("{name} frame {last}"));
                Ok(())
            },
        )?;
        done += span(c).len();
    }
    rows.sort_by_key(|r| r.0);
    let mut d = super::Descriptors { dims, ..Default::default() };
    for (k, v) in rows {
        d.index.push(k);
        d.data.extend(v);
    }
    Ok(d)
}

/// The ReID backbone's failures: the model's, the footage's, or a cancel.
pub use crate::onnx::RunError as ReidError;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::Keypoint;

    #[test]
    fn crop_box_widens_and_clips() {
        let kp = |x, y| Keypoint { x, y, c: 0.9 };
        let d = Detection { frame: 0, index: 0, keypoints: vec![kp(100.0, 100.0), kp(140.0, 300.0)] };
        let b = crop_box(&d, 1000, 310).unwrap();
        assert_eq!(b[0], 100.0 - 6.0);
        assert_eq!(b[2], 140.0 + 6.0);
        assert_eq!(b[1], 100.0 - 24.0);
        assert_eq!(b[3], 310.0, "clipped at the frame's bottom");
    }

    #[test]
    fn crop_resize_stretches_the_box() {
        // left half red, right half blue; a box over the middle keeps that split in the crop
        let (w, h) = (20u32, 10u32);
        let mut rgb = vec![0u8; (w * h * 3) as usize];
        for y in 0..h as usize {
            for x in 0..w as usize {
                rgb[(y * w as usize + x) * 3 + if x < 10 { 0 } else { 2 }] = 255;
            }
        }
        let c = crop_resize(&rgb, (w, h), [5.0, 0.0, 15.0, 10.0], (8, 16));
        assert_eq!(c.len(), 8 * 16 * 3);
        assert_eq!(&c[(8 * 8 + 1) * 3..(8 * 8 + 1) * 3 + 3], &[255, 0, 0]);
        assert_eq!(&c[(8 * 8 + 6) * 3..(8 * 8 + 6) * 3 + 3], &[0, 0, 255]);
    }
}
