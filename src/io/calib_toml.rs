//! Pose2Sim / anipose calibration TOML: one `[cam_xx]` table per camera with `name`, `size`
//! (width, height), `matrix` (3×3 K), `distortions` (k1 k2 p1 p2 [k3], or k1..k4 when `fisheye`),
//! `rotation` (Rodrigues, world→camera), `translation` (metres) and `fisheye`.

use super::error::{line_of, read_text, FormatError, Result};
use crate::geometry::{matrix_to_rodrigues, rodrigues_checked};
use crate::scene::{Camera, Distortion, Extrinsics, Pose};
use nalgebra::{Matrix3, Vector3};
use std::fmt::Write as _;
use std::path::Path;

/// Reads every camera of a Pose2Sim calibration file, in file order.
pub fn read_calibration_toml(path: &Path) -> Result<Vec<Camera>> {
    let text = read_text(path)?;
    parse_calibration_toml(path, &text)
}

pub fn parse_calibration_toml(path: &Path, text: &str) -> Result<Vec<Camera>> {
    let doc: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        let line = e.span().map(|s| format!("line {}", line_of(text, s.start))).unwrap_or_else(|| "TOML".into());
        FormatError::at(path, line, e.message().to_string())
    })?;
    let mut cams = Vec::new();
    for (key, value) in &doc {
        if key == "metadata" {
            continue;
        }
        let Some(table) = value.as_table() else {
            continue;
        };
        // the line is looked up only for an error: searching it for every table made reading a
        // calibration of 10^5 cameras quadratic (minutes)
        let err = |m: String| {
            let record = match text.find(&format!("[{key}]")) {
                Some(off) => format!("[{key}] (line {})", line_of(text, off)),
                None => format!("[{key}]"),
            };
            FormatError::at(path, record, m)
        };
        let name = match table.get("name") {
            Some(v) => v.as_str().ok_or_else(|| err("`name` must be a string".into()))?.to_string(),
            None => key.clone(),
        };
        let size = numbers(table, "size", &err)?;
        if size.len() != 2 || size.iter().any(|v| !(1.0..=MAX_SIDE).contains(&v.round())) {
            return Err(err(format!("`size` must be [width, height] in pixels (1 to {MAX_SIDE}), found {size:?}")));
        }
        let m = numbers(table, "matrix", &err)?;
        if m.len() != 9 {
            return Err(err(format!("`matrix` must be a 3×3 intrinsic matrix, found {} values", m.len())));
        }
        let fisheye = table.get("fisheye").and_then(|v| v.as_bool()).unwrap_or(false);
        let d = match table.get("distortions") {
            Some(_) => numbers(table, "distortions", &err)?,
            None => vec![0.0; 4],
        };
        if !(4..=5).contains(&d.len()) {
            return Err(err(format!("`distortions` must have 4 or 5 values, found {}", d.len())));
        }
        let mut coeffs = [0.0; 5];
        coeffs[..d.len()].copy_from_slice(&d);
        let r = numbers(table, "rotation", &err)?;
        let t = numbers(table, "translation", &err)?;
        if r.len() != 3 || t.len() != 3 {
            return Err(err("`rotation` (Rodrigues) and `translation` must have 3 values each".into()));
        }
        let rotation =
            rodrigues_checked(Vector3::new(r[0], r[1], r[2])).map_err(|m| err(format!("`rotation`: {m}")))?;
        cams.push(Camera {
            name,
            width: size[0].round() as u32,
            height: size[1].round() as u32,
            fps: None,
            k: Matrix3::from_row_slice(&m),
            distortion: Distortion { coeffs, fisheye },
            extrinsics: Extrinsics::Static(Pose { r: rotation, t: Vector3::new(t[0], t[1], t[2]) }),
            calibrated: true,
        });
    }
    if cams.is_empty() {
        return Err(FormatError::new(path, "no camera tables (expected `[cam_01]` … with `matrix`, `rotation`, …)"));
    }
    Ok(cams)
}

/// Larger than any camera's image side (pixels).
const MAX_SIDE: f64 = 100_000.0;

/// A key's numbers, flattening nested arrays; every value must be a finite number.
fn numbers(table: &toml::Table, key: &str, err: &dyn Fn(String) -> FormatError) -> Result<Vec<f64>> {
    let v = table.get(key).ok_or_else(|| err(format!("missing `{key}`")))?;
    let mut out = Vec::new();
    flatten(v, &mut out).map_err(|m| err(format!("`{key}`: {m}")))?;
    if let Some(i) = out.iter().position(|x| !x.is_finite()) {
        return Err(err(format!("`{key}` value {} is {} (expected a finite number)", i + 1, out[i])));
    }
    Ok(out)
}

fn flatten(v: &toml::Value, out: &mut Vec<f64>) -> std::result::Result<(), String> {
    match v {
        toml::Value::Float(f) => out.push(*f),
        toml::Value::Integer(i) => out.push(*i as f64),
        toml::Value::Array(a) => a.iter().try_for_each(|x| flatten(x, out))?,
        other => return Err(format!("expected numbers, found {}", other.type_str())),
    }
    Ok(())
}

/// Writes cameras as a Pose2Sim calibration file (moving cameras write their first pose).
pub fn calibration_toml(cameras: &[Camera]) -> String {
    let mut s = String::new();
    for (i, c) in cameras.iter().enumerate() {
        let p = c.pose(0);
        let r = matrix_to_rodrigues(&p.r);
        let k = &c.k;
        let d = &c.distortion.coeffs;
        let _ = writeln!(s, "[cam_{:02}]", i + 1);
        let _ = writeln!(s, "name = \"{}\"", c.name);
        let _ = writeln!(s, "size = [ {:.1}, {:.1}]", c.width as f64, c.height as f64);
        let _ = writeln!(
            s,
            "matrix = [ [ {:?}, {:?}, {:?}], [ {:?}, {:?}, {:?}], [ {:?}, {:?}, {:?}]]",
            k[(0, 0)],
            k[(0, 1)],
            k[(0, 2)],
            k[(1, 0)],
            k[(1, 1)],
            k[(1, 2)],
            k[(2, 0)],
            k[(2, 1)],
            k[(2, 2)]
        );
        if d[4] != 0.0 && !c.distortion.fisheye {
            let _ = writeln!(s, "distortions = [ {:?}, {:?}, {:?}, {:?}, {:?}]", d[0], d[1], d[2], d[3], d[4]);
        } else {
            let _ = writeln!(s, "distortions = [ {:?}, {:?}, {:?}, {:?}]", d[0], d[1], d[2], d[3]);
        }
        let _ = writeln!(s, "rotation = [ {:?}, {:?}, {:?}]", r.x, r.y, r.z);
        let _ = writeln!(s, "translation = [ {:?}, {:?}, {:?}]", p.t.x, p.t.y, p.t.z);
        let _ = writeln!(s, "fisheye = {}\n", c.distortion.fisheye);
    }
    s.push_str("[metadata]\nadjusted = false\nerror = 0.0\n");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONE: &str = r#"
[cam_01]
name = "cam01"
size = [ 1088.0, 1920.0]
matrix = [ [ 1681.2, 0.0, 532.9], [ 0.0, 1681.0, 948.1], [ 0.0, 0.0, 1.0]]
distortions = [ -0.046, 0.14, 0.0006, 0.0007]
rotation = [ 1.2, -1.1, 1.1]
translation = [ 0.5, 0.2, 3.1]
fisheye = false

[metadata]
adjusted = false
error = 0.0
"#;

    #[test]
    fn reads_and_round_trips() {
        let p = Path::new("Calib.toml");
        let cams = parse_calibration_toml(p, ONE).unwrap();
        assert_eq!(cams.len(), 1);
        let c = &cams[0];
        assert_eq!((c.name.as_str(), c.width, c.height), ("cam01", 1088, 1920));
        assert_eq!(c.k[(0, 2)], 532.9);
        assert_eq!(c.distortion.coeffs, [-0.046, 0.14, 0.0006, 0.0007, 0.0]);
        let again = parse_calibration_toml(p, &calibration_toml(&cams)).unwrap();
        assert_eq!(again[0].k, c.k);
        assert!((again[0].pose(0).r - c.pose(0).r).norm() < 1e-12);
        assert_eq!(again[0].pose(0).t, c.pose(0).t);
    }

    #[test]
    fn missing_matrix_names_camera_and_line() {
        let text = ONE.replace("matrix = [ [ 1681.2, 0.0, 532.9], [ 0.0, 1681.0, 948.1], [ 0.0, 0.0, 1.0]]\n", "");
        let e = parse_calibration_toml(Path::new("calibration/Calib.toml"), &text).unwrap_err().to_string();
        assert!(
            e.contains("calibration/Calib.toml") && e.contains("[cam_01] (line 2)") && e.contains("missing `matrix`"),
            "{e}"
        );
    }

    #[test]
    fn nan_rotation_is_refused() {
        let text = ONE.replace("rotation = [ 1.2,", "rotation = [ nan,");
        let e = parse_calibration_toml(Path::new("c.toml"), &text).unwrap_err().to_string();
        assert!(e.contains("`rotation` value 1 is NaN"), "{e}");
    }

    #[test]
    fn syntax_error_has_a_line() {
        let e = parse_calibration_toml(Path::new("c.toml"), "[cam_01]\nname = \n").unwrap_err().to_string();
        assert!(e.contains("c.toml: line 2"), "{e}");
    }
}
