//! Finding and reading a scene's calibration, whatever format it is in.

use super::config::SceneConfig;
use crate::io::error::{FormatError, Result};
use crate::io::{calib_toml, opencv_xml, panoptic, qualisys};
use crate::scene::Camera;
use std::path::{Path, PathBuf};

/// The calibration file of a scene and its cameras: `troupe.toml`'s `calibration`, else the first
/// of `calibration/*.toml`, `*.qca.txt`, `intr_*.xml` + `extr_*.xml` pairs, Panoptic `*.json`.
pub fn find_calibration(
    root: &Path,
    cfg: &SceneConfig,
    warnings: &mut Vec<String>,
) -> Result<Option<(PathBuf, Vec<Camera>)>> {
    if let Some(p) = &cfg.calibration {
        let p = root.join(p);
        return read_any(&p, warnings).map(|c| Some((p, c)));
    }
    let dir = root.join("calibration");
    if !dir.is_dir() {
        return Ok(None);
    }
    let files = list(&dir)?;
    let pick = |pred: &dyn Fn(&str) -> bool| -> Vec<PathBuf> {
        files.iter().filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(pred)).cloned().collect()
    };
    let tomls = pick(&|n| n.ends_with(".toml"));
    let qcas = pick(&|n| n.ends_with(".qca.txt"));
    let jsons = pick(&|n| n.ends_with(".json"));
    for group in [&tomls, &qcas] {
        if let Some(first) = group.first() {
            if group.len() > 1 {
                warnings.push(format!(
                    "several calibration files, using {} (set `calibration` in troupe.toml)",
                    first.display()
                ));
            }
            return read_any(first, warnings).map(|c| Some((first.clone(), c)));
        }
    }
    if let Some(cams) = read_xml_pairs(&dir, warnings)? {
        return Ok(Some((dir, cams)));
    }
    if let Some(first) = jsons.first() {
        return panoptic::read_panoptic_calibration(first, &["hd"]).map(|c| Some((first.clone(), c)));
    }
    Ok(None)
}

fn list(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| FormatError::io(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    v.sort();
    Ok(v)
}

fn read_any(p: &Path, warnings: &mut Vec<String>) -> Result<Vec<Camera>> {
    let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
    if name.ends_with(".toml") {
        calib_toml::read_calibration_toml(p)
    } else if name.ends_with(".qca.txt") {
        qualisys::read_qualisys(p)
    } else if name.ends_with(".json") {
        panoptic::read_panoptic_calibration(p, &["hd"])
    } else if p.is_dir() {
        read_xml_pairs(p, warnings)?.ok_or_else(|| FormatError::new(p, "no intr_*.xml / extr_*.xml pairs"))
    } else {
        Err(FormatError::new(
            p,
            "unknown calibration format (expected .toml, .qca.txt, Panoptic .json or a folder of OpenCV XML)",
        ))
    }
}

/// WILDTRACK / MultiviewX: `intr_<Cam>.xml` and `extr_<Cam>.xml`, flat or in `intrinsic/` and
/// `extrinsic/`. Their world is in metres (MultiviewX) — WILDTRACK's cm scenes set their scale by
/// a `.cm` marker file (`calibration/.cm`). The image size comes from the footage.
fn read_xml_pairs(dir: &Path, warnings: &mut Vec<String>) -> Result<Option<Vec<Camera>>> {
    let intr_dir = if dir.join("intrinsic").is_dir() { dir.join("intrinsic") } else { dir.to_path_buf() };
    let extr_dir = if dir.join("extrinsic").is_dir() { dir.join("extrinsic") } else { dir.to_path_buf() };
    let scale = if dir.join(".cm").exists() { 0.01 } else { 1.0 };
    let mut cams = Vec::new();
    for p in list(&intr_dir)? {
        let Some(name) = p
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_prefix("intr_"))
            .and_then(|n| n.strip_suffix(".xml"))
        else {
            continue;
        };
        let extr = extr_dir.join(format!("extr_{name}.xml"));
        if !extr.is_file() {
            return Err(FormatError::new(&p, format!("no matching {}", extr.display())));
        }
        cams.push(opencv_xml::read_opencv_camera(name, &p, &extr, (0, 0), scale)?);
    }
    if opencv_xml::fix_mirrored_world(&mut cams) {
        warnings.push(format!(
            "{}: the calibration's world is left-handed (e.g. Unity's); read with its y axis mirrored",
            dir.display()
        ));
    }
    Ok((!cams.is_empty()).then_some(cams))
}
