//! A pose model and its card: which family decodes its outputs, its layout, input size and
//! pre-processing. The card is checked against the model's actual inputs and outputs when it is
//! opened, so that a wrong model fails before any footage is decoded.

use super::decode::{self, Person};
use crate::onnx::{Element, Input, Model, OnnxError, TensorSpec};
use crate::scene::Layout;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    Movenet,
    YoloPose,
    Rtmo,
}

impl Family {
    pub fn parse(s: &str) -> Option<Family> {
        match s.to_ascii_lowercase().replace('_', "-").as_str() {
            "movenet" | "movenet-multipose" => Some(Family::Movenet),
            "yolo-pose" | "yolo" | "yolov8-pose" | "yolo11-pose" => Some(Family::YoloPose),
            "rtmo" => Some(Family::Rtmo),
            _ => None,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            Family::Movenet => "movenet",
            Family::YoloPose => "yolo-pose",
            Family::Rtmo => "rtmo",
        }
    }
    fn expects(self) -> &'static str {
        match self {
            Family::Movenet => "input i32 [1, H, W, 3] and one output f32 [1, P, 3K+5]",
            Family::YoloPose => "input f32 [1, 3, H, W] and one output f32 [1, 5+3K, N]",
            Family::Rtmo => "input f32 [1, 3, H, W] and outputs f32 [1, N, 5] (boxes) and [1, N, K, 3] (keypoints)",
        }
    }
    /// Pre-processing the family's exports expect (overridable in the card).
    fn defaults(self) -> Preprocess {
        match self {
            // int32 RGB 0–255 (models/README.md)
            Family::Movenet => Preprocess { bgr: false, pad: 0, mean: [0.0; 3], std: [1.0; 3] },
            // Ultralytics: RGB / 255, letterbox grey 114
            Family::YoloPose => Preprocess { bgr: false, pad: 114, mean: [0.0; 3], std: [255.0; 3] },
            // MMPose RTMO config: BGR, mean 0 / std 1, pad 114
            Family::Rtmo => Preprocess { bgr: true, pad: 114, mean: [0.0; 3], std: [1.0; 3] },
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Preprocess {
    pub bgr: bool,
    pub pad: u8,
    /// value = (pixel − mean) / std, per channel in the model's channel order.
    pub mean: [f32; 3],
    pub std: [f32; 3],
}

/// What a user says about a model (troupe.toml `[detect]` or CLI flags); what is left out is
/// inferred from the model.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModelCard {
    pub model: PathBuf,
    pub family: Option<Family>,
    /// Layout of the keypoints (only COCO_17 models exist in these families today).
    pub layout: Option<String>,
    /// Input (width, height) for models with a dynamic input; default: longer side 448.
    pub input: Option<[u32; 2]>,
    pub bgr: Option<bool>,
    pub mean: Option<[f32; 3]>,
    pub std: Option<[f32; 3]>,
}

/// A model opened and checked against its card.
pub struct PoseModel {
    model: Model,
    pub family: Family,
    pub layout: Layout,
    pub joints: usize,
    pub pre: Preprocess,
    /// The model's fixed input size (w, h), if not dynamic.
    pub fixed_input: Option<(u32, u32)>,
    pub input_element: Element,
    pub nchw: bool,
}

fn list(specs: &[TensorSpec]) -> String {
    specs.iter().map(|s| s.to_string()).collect::<Vec<_>>().join("; ")
}

fn mismatch(path: &Path, family: Family, m: &Model, why: &str) -> OnnxError {
    OnnxError::Model {
        path: path.to_path_buf(),
        message: format!(
            "does not look like a {} model ({why}): found inputs {} and outputs {}; expected {}",
            family.name(),
            list(&m.inputs),
            list(&m.outputs),
            family.expects()
        ),
    }
}

/// Which family a model's signature fits (`None`: none does).
pub fn infer_family(m: &Model) -> Option<Family> {
    [Family::Movenet, Family::YoloPose, Family::Rtmo].into_iter().find(|&f| signature(f, m).is_ok())
}

/// (joints, nchw, fixed input (w, h)) of a model that fits a family.
type Signature = (usize, bool, Option<(u32, u32)>);

/// The signature when the model fits the family, else why not.
fn signature(f: Family, m: &Model) -> Result<Signature, &'static str> {
    let [input] = m.inputs.as_slice() else { return Err("not exactly one input") };
    if input.shape.len() != 4 {
        return Err("the input is not rank 4");
    }
    let nchw = input.shape[1] == 3;
    if !nchw && input.shape[3] != 3 {
        return Err("the input has no 3-channel axis");
    }
    let (h, w) = if nchw { (input.shape[2], input.shape[3]) } else { (input.shape[1], input.shape[2]) };
    let fixed = (h > 0 && w > 0).then_some((w as u32, h as u32));
    let out = |i: usize| m.outputs.get(i).filter(|o| o.element == Element::F32);
    match f {
        Family::Movenet => {
            if input.element != Element::I32 || nchw {
                return Err("the input is not i32 NHWC");
            }
            let o = out(0).filter(|o| m.outputs.len() == 1 && o.shape.len() == 3).ok_or("not one rank-3 output")?;
            let c = o.shape[2];
            if c < 8 || (c - 5) % 3 != 0 {
                return Err("the last output dimension is not 3K+5");
            }
            Ok((((c - 5) / 3) as usize, false, fixed))
        }
        Family::YoloPose => {
            if input.element != Element::F32 {
                return Err("the input is not f32");
            }
            let o = out(0).filter(|o| m.outputs.len() == 1 && o.shape.len() == 3).ok_or("not one rank-3 output")?;
            let c = [o.shape[1], o.shape[2]]
                .into_iter()
                .find(|&c| c > 5 && (c - 5) % 3 == 0 && c < 200)
                .ok_or("no output dimension is 5+3K")?;
            Ok((((c - 5) / 3) as usize, nchw, fixed))
        }
        Family::Rtmo => {
            if input.element != Element::F32 {
                return Err("the input is not f32");
            }
            let (d, k) = match (out(0), out(1)) {
                (Some(a), Some(b)) if m.outputs.len() == 2 && a.shape.len() == 3 && b.shape.len() == 4 => (a, b),
                _ => return Err("not two outputs of rank 3 and 4"),
            };
            if d.shape[2] != 5 || k.shape[3] != 3 || k.shape[2] <= 0 {
                return Err("boxes are not [1, N, 5] or keypoints not [1, N, K, 3]");
            }
            Ok((k.shape[2] as usize, nchw, fixed))
        }
    }
}

impl PoseModel {
    /// Opens the card's model and checks it fits the declared (or inferred) family.
    pub fn open(card: &ModelCard, threads: usize) -> Result<PoseModel, OnnxError> {
        let path = &card.model;
        let model = Model::open(path, threads)?;
        let family = match card.family {
            Some(f) => f,
            None => infer_family(&model).ok_or_else(|| OnnxError::Model {
                path: path.clone(),
                message: format!(
                    "fits no supported pose family (movenet, yolo-pose, rtmo): inputs {}, outputs {}",
                    list(&model.inputs),
                    list(&model.outputs)
                ),
            })?,
        };
        let (joints, nchw, fixed_input) =
            signature(family, &model).map_err(|why| mismatch(path, family, &model, why))?;
        let layout = match &card.layout {
            Some(s) => Layout::parse(s).ok_or_else(|| OnnxError::Model {
                path: path.clone(),
                message: format!("card layout `{s}` is not a layout (BODY_25, COCO_18, COCO_17, HALPE_26)"),
            })?,
            None if joints == 17 => Layout::Coco17,
            None => {
                return Err(OnnxError::Model {
                    path: path.clone(),
                    message: format!("the model has {joints} keypoints: say its `layout` in the card"),
                })
            }
        };
        if layout.joint_count() != joints {
            return Err(OnnxError::Model {
                path: path.clone(),
                message: format!("the card says {layout} ({} joints) but the model has {joints}", layout.joint_count()),
            });
        }
        let mut pre = family.defaults();
        pre.bgr = card.bgr.unwrap_or(pre.bgr);
        pre.mean = card.mean.unwrap_or(pre.mean);
        pre.std = card.std.unwrap_or(pre.std);
        let input_element = model.inputs[0].element;
        Ok(PoseModel { model, family, layout, joints, pre, fixed_input, input_element, nchw })
    }

    /// The input size (w, h) for frames of `frame` size.
    pub fn input_size(&self, card: &ModelCard, frame: (u32, u32)) -> (u32, u32) {
        self.fixed_input
            .or(card.input.map(|[w, h]| (w, h)))
            .unwrap_or_else(|| super::letterbox::dynamic_input_size(frame, 448, 32))
    }

    pub fn path(&self) -> &Path {
        &self.model.path
    }

    /// Runs on one padded RGB8 input of (w, h); people in input pixels.
    pub fn infer(&mut self, rgb: &[u8], size: (u32, u32), min_score: f32) -> Result<Vec<Person>, OnnxError> {
        let (w, h) = (size.0 as usize, size.1 as usize);
        let order: [usize; 3] = if self.pre.bgr { [2, 1, 0] } else { [0, 1, 2] };
        let shape = if self.nchw { [1, 3, h, w] } else { [1, h, w, 3] };
        let outputs = if self.input_element == Element::I32 {
            let data: Vec<i32> = if self.nchw {
                order.iter().flat_map(|&c| rgb.chunks_exact(3).map(move |p| p[c] as i32)).collect()
            } else {
                rgb.chunks_exact(3).flat_map(|p| order.map(|c| p[c] as i32)).collect()
            };
            self.model.run(&shape, Input::I32(&data))?
        } else {
            let (m, s) = (self.pre.mean, self.pre.std);
            let norm = |v: u8, i: usize| (v as f32 - m[i]) / s[i];
            let data: Vec<f32> = if self.nchw {
                (0..3).flat_map(|i| rgb.chunks_exact(3).map(move |p| norm(p[order[i]], i))).collect()
            } else {
                rgb.chunks_exact(3).flat_map(|p| [0, 1, 2].map(|i| norm(p[order[i]], i))).collect()
            };
            self.model.run(&shape, Input::F32(&data))?
        };
        let bad = |what: &str| OnnxError::Model { path: self.model.path.clone(), message: what.to_string() };
        Ok(match self.family {
            Family::Movenet => {
                let o = outputs.first().ok_or_else(|| bad("no output"))?;
                decode::movenet(o, size, min_score)
            }
            Family::YoloPose => {
                let o = outputs.first().ok_or_else(|| bad("no output"))?;
                decode::yolo_pose(o, self.joints, min_score, 0.65)
            }
            Family::Rtmo => match outputs.as_slice() {
                [d, k] => decode::rtmo(d, k, min_score),
                _ => return Err(bad("RTMO model returned other than two outputs")),
            },
        })
    }
}
