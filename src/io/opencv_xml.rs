//! OpenCV FileStorage XML (`<opencv_storage>` with `type_id="opencv-matrix"` nodes), as written by
//! `cv::FileStorage`; and the WILDTRACK / MultiviewX calibration pairs built on it
//! (`intr_<Cam>.xml`: camera_matrix, distortion_coefficients; `extr_<Cam>.xml`: rvec, tvec).

use super::error::{read_text, FormatError, Result};
use crate::geometry::rodrigues_checked;
use crate::scene::{Camera, Distortion, Extrinsics, Pose};
use nalgebra::{Matrix3, Vector3};
use std::collections::BTreeMap;
use std::path::Path;

/// A dense matrix read from FileStorage, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct CvMat {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

/// Every `opencv-matrix` node of a FileStorage XML file, by name.
pub fn read_opencv_matrices(path: &Path) -> Result<BTreeMap<String, CvMat>> {
    let text = read_text(path)?;
    let doc = roxmltree::Document::parse(&text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.pos().row), format!("not valid XML: {e}")))?;
    let mut out = BTreeMap::new();
    for node in doc.descendants().filter(|n| n.attribute("type_id") == Some("opencv-matrix")) {
        let name = node.tag_name().name().to_string();
        let err = |m: String| {
            let record = format!("<{name}> (line {})", doc.text_pos_at(node.range().start).row);
            FormatError::at(path, record, m)
        };
        let field = |tag: &str| {
            node.children()
                .find(|c| c.has_tag_name(tag))
                .and_then(|c| c.text())
                .map(str::trim)
                .ok_or_else(|| err(format!("missing <{tag}>")))
        };
        let rows: usize = field("rows")?.parse().map_err(|_| err("<rows> is not a count".into()))?;
        let cols: usize = field("cols")?.parse().map_err(|_| err("<cols> is not a count".into()))?;
        let data: Vec<f64> = field("data")?
            .split_whitespace()
            .map(|t| t.parse::<f64>().map_err(|_| err(format!("`{t}` in <data> is not a number"))))
            .collect::<Result<_>>()?;
        if rows.checked_mul(cols) != Some(data.len()) {
            return Err(err(format!("{} values for a {rows}×{cols} matrix", data.len())));
        }
        if let Some(v) = data.iter().find(|v| !v.is_finite()) {
            return Err(err(format!("value {v} is not finite")));
        }
        out.insert(name, CvMat { rows, cols, data });
    }
    Ok(out)
}

/// One camera from an intrinsic + extrinsic file pair. `world_scale` converts the extrinsics'
/// unit to metres (1 for MultiviewX, whose world is in metres; 0.01 for WILDTRACK's cm).
pub fn read_opencv_camera(name: &str, intr: &Path, extr: &Path, size: (u32, u32), world_scale: f64) -> Result<Camera> {
    let im = read_opencv_matrices(intr)?;
    let em = read_opencv_matrices(extr)?;
    let get = |m: &BTreeMap<String, CvMat>, p: &Path, key: &str, n: &[usize]| -> Result<Vec<f64>> {
        let v = m.get(key).ok_or_else(|| FormatError::new(p, format!("no `{key}` matrix")))?;
        if !n.contains(&v.data.len()) {
            return Err(FormatError::new(p, format!("`{key}` has {} values, expected {n:?}", v.data.len())));
        }
        Ok(v.data.clone())
    };
    let k = get(&im, intr, "camera_matrix", &[9])?;
    let d = get(&im, intr, "distortion_coefficients", &[4, 5, 8, 12, 14])?;
    let rvec = get(&em, extr, "rvec", &[3])?;
    let tvec = get(&em, extr, "tvec", &[3])?;
    let mut coeffs = [0.0; 5];
    for (i, c) in d.iter().take(5).enumerate() {
        coeffs[i] = *c;
    }
    let r = rodrigues_checked(Vector3::new(rvec[0], rvec[1], rvec[2])).map_err(|m| FormatError::at(extr, "rvec", m))?;
    Ok(Camera {
        name: name.to_string(),
        width: size.0,
        height: size.1,
        fps: None,
        k: Matrix3::from_row_slice(&k),
        distortion: Distortion { coeffs, fisheye: false },
        extrinsics: Extrinsics::Static(Pose { r, t: Vector3::new(tvec[0], tvec[1], tvec[2]) * world_scale }),
        calibrated: true,
    })
}

/// Cameras calibrated against a left-handed world (MultiviewX comes from Unity) fit their pixels with
/// the scene *behind* them: projection cannot tell (x, y, z) from (−x, −y, −z) in camera coordinates,
/// and only that point reflection makes a proper rotation out of a mirrored world. Detects it (the
/// ground below the cameras' mean centre lies behind most cameras) and mirrors the world's y axis so
/// that R' = −R·diag(1, −1, 1), t' = −t: the same pixels, a right-handed world, z still up.
/// Returns whether it did.
pub fn fix_mirrored_world(cams: &mut [Camera]) -> bool {
    if cams.len() < 2 {
        return false;
    }
    let centres: Vec<Vector3<f64>> = cams.iter().map(|c| c.pose(0).centre()).collect();
    let mut target = centres.iter().sum::<Vector3<f64>>() / cams.len() as f64;
    target.z = 0.0;
    let behind = cams.iter().filter(|c| (c.pose(0).r * target + c.pose(0).t).z < 0.0).count();
    if behind * 2 <= cams.len() {
        return false;
    }
    let d = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 1.0));
    for c in cams.iter_mut() {
        let p = *c.pose(0);
        c.extrinsics = Extrinsics::Static(Pose { r: -(p.r * d), t: -p.t });
    }
    true
}
