//! CMU Panoptic Studio calibration JSON (`calibration_<seq>.json`): per camera `name`, `type`
//! (hd / vga / kinect-color …), `resolution`, `K`, `distCoef` (k1 k2 p1 p2 k3), `R`, `t` in cm.
//! Also the 3D ground truth `body3DScene_*.json` (`bodies[].id`, `joints19` as x y z c in cm).

use super::error::{read_text, FormatError, Result};
use crate::scene::{Camera, Distortion, Extrinsics, Pose};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;
use std::path::Path;

#[derive(Deserialize)]
struct CalibFile {
    cameras: Vec<RawCam>,
}

#[derive(Deserialize)]
struct RawCam {
    name: String,
    #[serde(rename = "type", default)]
    kind: String,
    resolution: [u32; 2],
    #[serde(rename = "K")]
    k: [[f64; 3]; 3],
    #[serde(rename = "distCoef", default)]
    dist: Vec<f64>,
    #[serde(rename = "R")]
    r: [[f64; 3]; 3],
    t: Vec<Vec<f64>>,
}

/// Reads the cameras of a Panoptic calibration, keeping those whose `type` is in `kinds`
/// (all when empty). Units become metres.
pub fn read_panoptic_calibration(path: &Path, kinds: &[&str]) -> Result<Vec<Camera>> {
    let text = read_text(path)?;
    let file: CalibFile = serde_json::from_str(&text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.line()), format!("not a Panoptic calibration: {e}")))?;
    let mut cams = Vec::new();
    for raw in file.cameras {
        if !kinds.is_empty() && !kinds.contains(&raw.kind.as_str()) {
            continue;
        }
        let err = |m: String| FormatError::at(path, format!("camera {}", raw.name), m);
        let t: Vec<f64> = raw.t.iter().flatten().copied().collect();
        if t.len() != 3 {
            return Err(err(format!("`t` has {} values, expected 3", t.len())));
        }
        let k = Matrix3::from_fn(|i, j| raw.k[i][j]);
        let r = Matrix3::from_fn(|i, j| raw.r[i][j]);
        if k.iter().chain(r.iter()).chain(t.iter()).any(|v| !v.is_finite()) {
            return Err(err("non-finite value in K, R or t".into()));
        }
        let mut coeffs = [0.0; 5];
        for (i, c) in raw.dist.iter().take(5).enumerate() {
            coeffs[i] = *c;
        }
        cams.push(Camera {
            name: raw.name.clone(),
            width: raw.resolution[0],
            height: raw.resolution[1],
            fps: None,
            k,
            distortion: Distortion { coeffs, fisheye: false },
            extrinsics: Extrinsics::Static(Pose { r, t: Vector3::new(t[0], t[1], t[2]) / 100.0 }),
            calibrated: true,
        });
    }
    Ok(cams)
}

/// One person of a Panoptic 3D ground-truth frame: joints in metres, `None` where confidence ≤ 0.
#[derive(Debug, Clone)]
pub struct PanopticBody {
    pub id: i64,
    pub joints: Vec<Option<Vector3<f64>>>,
}

#[derive(Deserialize)]
struct BodyFile {
    bodies: Vec<RawBody>,
}
#[derive(Deserialize)]
struct RawBody {
    id: i64,
    joints19: Vec<f64>,
}

/// Joint names of Panoptic's `joints19` (coco19) order.
pub const PANOPTIC_COCO19: [&str; 19] = [
    "Neck",
    "Nose",
    "MidHip",
    "LShoulder",
    "LElbow",
    "LWrist",
    "LHip",
    "LKnee",
    "LAnkle",
    "RShoulder",
    "RElbow",
    "RWrist",
    "RHip",
    "RKnee",
    "RAnkle",
    "LEye",
    "LEar",
    "REye",
    "REar",
];

pub fn read_panoptic_bodies(path: &Path) -> Result<Vec<PanopticBody>> {
    let text = read_text(path)?;
    let file: BodyFile = serde_json::from_str(&text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.line()), format!("not a Panoptic body file: {e}")))?;
    file.bodies
        .into_iter()
        .map(|b| {
            if b.joints19.len() != 19 * 4 {
                return Err(FormatError::at(
                    path,
                    format!("body {}", b.id),
                    format!("{} values, expected 76", b.joints19.len()),
                ));
            }
            let joints =
                b.joints19.chunks(4).map(|j| (j[3] > 0.0).then(|| Vector3::new(j[0], j[1], j[2]) / 100.0)).collect();
            Ok(PanopticBody { id: b.id, joints })
        })
        .collect()
}
