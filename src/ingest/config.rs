//! `troupe.toml`: what a scene folder cannot say by itself.
//!
//! ```toml
//! fps = 30                 # for cameras whose footage has no frame rate (JSON-only scenes)
//! layout = "COCO_18"       # skeleton layout of the pose files
//! calibration = "calibration/Calib.toml"   # which calibration file, when there are several
//!
//! [cameras.cam01]
//! video = "videos/GOPR0042.mp4"  # or images = "images/left"
//! pose = "pose/left_json"
//! calibration_name = "cam_01"    # the camera's name in the calibration file
//! fps = 59.94
//! poses = "calibration/cam01_poses.csv"  # per-frame poses of a moving camera
//!
//! [detect]                       # the pose model for footage without pose files
//! model = "/models/movenet_multipose_lightning.onnx"   # relative paths: from the scene folder
//! family = "movenet"             # movenet | yolo-pose | rtmo (default: from the model's outputs)
//! input = [256, 448]             # width, height for models with a dynamic input
//!
//! [reid]                         # an ONNX ReID backbone for the appearance descriptors
//! model = "/models/osnet_x0_25_msmt17.onnx"
//! # input = [128, 256]; mean = [0.485, 0.456, 0.406]; std = [0.229, 0.224, 0.225]; output = "features"
//! [adapt]                        # a labelled person corpus for the multitask term α·E_SM
//! labelled = "market1501/bounding_box_train"
//! ```

use crate::io::error::{line_of, read_text, FormatError, Result};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneConfig {
    pub fps: Option<f64>,
    pub layout: Option<String>,
    pub calibration: Option<PathBuf>,
    #[serde(default)]
    pub cameras: BTreeMap<String, CameraConfig>,
    pub detect: Option<crate::detect::ModelCard>,
    pub reid: Option<crate::descriptor::reid::ReidCard>,
    pub adapt: Option<AdaptConfig>,
}

/// `[adapt]`: the labelled person corpus for the multitask term (relative to the scene folder).
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptConfig {
    pub labelled: Option<PathBuf>,
}

#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    pub video: Option<PathBuf>,
    pub images: Option<PathBuf>,
    pub pose: Option<PathBuf>,
    pub calibration_name: Option<String>,
    pub fps: Option<f64>,
    pub poses: Option<PathBuf>,
}

pub const CONFIG_FILE: &str = "troupe.toml";

/// Reads `<root>/troupe.toml`, or the defaults when there is none.
pub fn read_config(root: &Path) -> Result<SceneConfig> {
    let path = root.join(CONFIG_FILE);
    if !path.exists() {
        return Ok(SceneConfig::default());
    }
    let text = read_text(&path)?;
    let cfg: SceneConfig = toml::from_str(&text).map_err(|e| {
        let line = e.span().map(|s| format!("line {}", line_of(&text, s.start))).unwrap_or_else(|| "TOML".into());
        FormatError::at(&path, line, e.message().to_string())
    })?;
    if let Some(f) = cfg.fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
        return Err(FormatError::at(&path, "fps", format!("{f} is not a frame rate")));
    }
    for (name, c) in &cfg.cameras {
        if let Some(f) = c.fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
            return Err(FormatError::at(&path, format!("[cameras.{name}] fps"), format!("{f} is not a frame rate")));
        }
        if c.video.is_some() && c.images.is_some() {
            return Err(FormatError::at(&path, format!("[cameras.{name}]"), "give `video` or `images`, not both"));
        }
    }
    let mut cfg = cfg;
    if let Some(card) = &mut cfg.detect {
        // the model path is relative to the scene folder
        card.model = root.join(&card.model);
    }
    if let Some(card) = &mut cfg.reid {
        card.model = root.join(&card.model);
    }
    if let Some(dir) = cfg.adapt.as_mut().and_then(|a| a.labelled.as_mut()) {
        *dir = root.join(&*dir);
    }
    Ok(cfg)
}
