//! Qualisys Track Manager calibration export (`.qca.txt`, XML).
//!
//! Conversion as Pose2Sim does it (`calibration.py`, `read_qca`): intrinsics are in sensor units of
//! 1/64 pixel, the image is the `fov_video` window (principal point shifted by its top-left), the
//! camera pose is camera→world (rows r11…r33) with its position in mm, and Qualisys cameras look
//! down −z with y up, hence the 180° turn about x: R = diag(1, −1, −1)·M, t = −R·C/1000.

use super::error::{read_text, FormatError, Result};
use crate::scene::{Camera, Distortion, Extrinsics, Pose};
use nalgebra::{Matrix3, Vector3};
use std::path::Path;

pub fn read_qualisys(path: &Path) -> Result<Vec<Camera>> {
    let text = read_text(path)?;
    parse_qualisys(path, &text)
}

pub fn parse_qualisys(path: &Path, text: &str) -> Result<Vec<Camera>> {
    let doc = roxmltree::Document::parse(text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.pos().row), format!("not valid XML: {e}")))?;
    let mut cams = Vec::new();
    for (i, node) in doc.descendants().filter(|n| n.has_tag_name("camera")).enumerate() {
        let name = node.attribute("serial").map(str::to_string).unwrap_or_else(|| format!("cam{:02}", i + 1));
        // (the line is found only for an error: finding it per camera is a scan from the start)
        let err = |m: String| {
            let line = doc.text_pos_at(node.range().start).row;
            FormatError::at(path, format!("camera {name} (line {line})"), m)
        };
        if node.attribute("active") == Some("0") {
            continue;
        }
        let view_rotation = node.attribute("viewrotation").unwrap_or("0");
        if view_rotation != "0" {
            return Err(err(format!("viewrotation=\"{view_rotation}\" is not supported (expected 0)")));
        }
        let child =
            |tag: &str| node.children().find(|c| c.has_tag_name(tag)).ok_or_else(|| err(format!("missing <{tag}>")));
        let num = |n: roxmltree::Node, attr: &str| -> Result<f64> {
            let raw = n.attribute(attr).ok_or_else(|| err(format!("<{}> has no `{attr}`", n.tag_name().name())))?;
            let v: f64 = raw.trim().parse().map_err(|_| err(format!("`{attr}`=\"{raw}\" is not a number")))?;
            if !v.is_finite() {
                return Err(err(format!("`{attr}` is {v} (expected a finite number)")));
            }
            Ok(v)
        };
        let fov = child("fov_video")?;
        let (left, top) = (num(fov, "left")?, num(fov, "top")?);
        let (right, bottom) = (num(fov, "right")?, num(fov, "bottom")?);
        let tr = child("transform")?;
        let mut m = [0.0; 9];
        for (k, slot) in m.iter_mut().enumerate() {
            *slot = num(tr, &format!("r{}{}", k / 3 + 1, k % 3 + 1))?;
        }
        let m = Matrix3::from_row_slice(&m);
        let c = Vector3::new(num(tr, "x")?, num(tr, "y")?, num(tr, "z")?) / 1000.0;
        let r = Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)) * m;
        if (r.determinant() - 1.0).abs() > 1e-3 {
            return Err(err(format!("transform is not a rotation (det = {:.4})", m.determinant())));
        }
        let intr = child("intrinsic")?;
        let fx = num(intr, "focalLengthU")? / 64.0;
        let fy = num(intr, "focalLengthV")? / 64.0;
        let cx = num(intr, "centerPointU")? / 64.0 - left;
        let cy = num(intr, "centerPointV")? / 64.0 - top;
        let opt = |a: &str| num(intr, a).unwrap_or(0.0);
        let coeffs = [
            opt("radialDistortion1"),
            opt("radialDistortion2"),
            opt("tangentalDistortion1"),
            opt("tangentalDistortion2"),
            opt("radialDistortion3"),
        ];
        cams.push(Camera {
            name,
            width: (right - left + 1.0).round() as u32,
            height: (bottom - top + 1.0).round() as u32,
            fps: None,
            k: Matrix3::new(fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0),
            distortion: Distortion { coeffs, fisheye: false },
            extrinsics: Extrinsics::Static(Pose { r, t: -(r * c) }),
            calibrated: true,
        });
    }
    if cams.is_empty() {
        return Err(FormatError::new(path, "no active <camera> elements (expected a Qualisys .qca.txt export)"));
    }
    Ok(cams)
}
