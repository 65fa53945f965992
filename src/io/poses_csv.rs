//! Per-frame camera poses of a moving camera: CSV `frame,rx,ry,rz,tx,ty,tz` (Rodrigues world→camera,
//! metres), one row per camera frame from 0. `troupe.toml` points at one file per camera.

use super::error::{read_text, FormatError, Result};
use crate::geometry::{matrix_to_rodrigues, rodrigues_checked};
use crate::scene::Pose;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::path::Path;

pub const HEADER: &str = "frame,rx,ry,rz,tx,ty,tz";

pub fn read_poses_csv(path: &Path) -> Result<Vec<Pose>> {
    let text = read_text(path)?;
    let mut poses = Vec::new();
    for (i, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || (i == 0 && line.starts_with("frame")) {
            continue;
        }
        let err = |m: String| FormatError::at(path, format!("line {}", i + 1), m);
        let v: Vec<f64> = line
            .split(',')
            .map(|t| t.trim().parse::<f64>().map_err(|_| err(format!("`{t}` is not a number"))))
            .collect::<Result<_>>()?;
        if v.len() != 7 {
            return Err(err(format!("{} values, expected 7 ({HEADER})", v.len())));
        }
        if v.iter().any(|x| !x.is_finite()) {
            return Err(err("non-finite value".into()));
        }
        if v[0] as usize != poses.len() {
            return Err(err(format!("frame {} out of order (expected {})", v[0], poses.len())));
        }
        let r = rodrigues_checked(Vector3::new(v[1], v[2], v[3])).map_err(err)?;
        poses.push(Pose { r, t: Vector3::new(v[4], v[5], v[6]) });
    }
    if poses.is_empty() {
        return Err(FormatError::new(path, format!("no poses (expected rows of {HEADER})")));
    }
    Ok(poses)
}

pub fn poses_csv(poses: &[Pose]) -> String {
    let mut s = String::from(HEADER);
    s.push('\n');
    for (f, p) in poses.iter().enumerate() {
        let r = matrix_to_rodrigues(&p.r);
        let _ = writeln!(s, "{f},{:?},{:?},{:?},{:?},{:?},{:?}", r.x, r.y, r.z, p.t.x, p.t.y, p.t.z);
    }
    s
}
