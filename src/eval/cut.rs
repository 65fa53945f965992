//! Cut quality: camera switches, and the share of frames whose chosen camera really sees the person.

use crate::io::error::{read_text, FormatError, Result};
use serde::Serialize;
use std::collections::HashSet;
use std::path::Path;

#[derive(Debug, Serialize)]
pub struct CutMetrics {
    pub person: i64,
    pub frames: usize,
    pub switches: usize,
    /// % of frames where the chosen camera has a detection of the (matched) true person.
    pub visible_pct: f64,
    /// The median shot's length in seconds.
    pub median_shot_s: f64,
}

/// Rows of `cut/person_<P>.csv`: (reference frame, camera name).
pub fn read_cut(path: &Path) -> Result<Vec<(i64, String)>> {
    let text = read_text(path)?;
    let mut rows = Vec::new();
    for (i, line) in text.lines().enumerate() {
        if i == 0 && line.starts_with("frame") || line.trim().is_empty() {
            continue;
        }
        let f: Vec<&str> = line.split(',').collect();
        let frame = f.first().and_then(|s| s.trim().parse::<i64>().ok());
        match (frame, f.get(1)) {
            (Some(fr), Some(cam)) => rows.push((fr, cam.trim().to_string())),
            _ => return Err(FormatError::at(path, format!("line {}", i + 1), "expected frame,camera,cost,visible")),
        }
    }
    Ok(rows)
}

/// `seen` holds (camera, reference frame) where the true person is detected.
/// `fps`: the reference timeline's rate.
pub fn cut_metrics(person: i64, rows: &[(i64, String)], seen: &HashSet<(String, i64)>, fps: f64) -> CutMetrics {
    let switches = rows.windows(2).filter(|w| w[0].1 != w[1].1).count();
    let visible = rows.iter().filter(|(f, c)| seen.contains(&(c.clone(), *f))).count();
    let mut shots: Vec<usize> = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        if i == 0 || rows[i - 1].1 != r.1 {
            shots.push(0);
        }
        *shots.last_mut().expect("a shot") += 1;
    }
    shots.sort_unstable();
    let median_shot_s = shots.get(shots.len() / 2).map_or(0.0, |n| *n as f64 / fps.max(1e-9));
    CutMetrics {
        person,
        frames: rows.len(),
        switches,
        visible_pct: 100.0 * visible as f64 / rows.len().max(1) as f64,
        median_shot_s,
    }
}
