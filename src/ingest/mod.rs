//! Opening a scene folder (Pose2Sim layout) as it is: calibration, footage and pose files matched by
//! camera name, with `troupe.toml` for what cannot be inferred.

mod calibration;
pub mod config;
mod names;

pub use calibration::find_calibration;
pub use config::{read_config, CameraConfig, SceneConfig, CONFIG_FILE};
pub use names::match_names;

use crate::io::error::{FormatError, Result};
use crate::io::{images, openpose, poses_csv, video};
use crate::scene::{Camera, Distortion, Extrinsics, Layout, MediaSource, Pose, PoseTrack, Scene, Timeline};
use nalgebra::Matrix3;
use rayon::prelude::*;
use std::path::{Path, PathBuf};

const VIDEO_EXTENSIONS: [&str; 6] = ["mp4", "mov", "avi", "mkv", "webm", "m4v"];
/// Frame rate assumed for pose-only cameras when neither footage nor troupe.toml gives one.
pub const DEFAULT_FPS: f64 = 30.0;

/// Opens a scene folder.
pub fn open_scene(root: &Path) -> Result<Scene> {
    if !root.is_dir() {
        return Err(FormatError::new(root, "not a folder (expected a scene folder in Pose2Sim layout)"));
    }
    let cfg = read_config(root)?;
    let mut warnings = Vec::new();
    let calib = find_calibration(root, &cfg, &mut warnings)?;
    let media = find_media(root, &cfg)?;
    let pose_dirs = find_pose_dirs(root, &cfg)?;

    // the scene's cameras: those troupe.toml names, else those with footage or poses, else the calibration's
    let mut names: Vec<String> = if !cfg.cameras.is_empty() {
        cfg.cameras.keys().cloned().collect()
    } else {
        let mut v: Vec<String> =
            media.iter().map(|m| m.0.clone()).chain(pose_dirs.iter().map(|p| p.0.clone())).collect();
        v.sort();
        v.dedup();
        v
    };
    // a video and a pose folder of one camera may be named differently (`cam01.mp4`, `cam_01_json`)
    names = merge_aliases(names, &media, &pose_dirs);
    if names.is_empty() {
        match &calib {
            Some((_, cams)) => names = cams.iter().map(|c| c.name.clone()).collect(),
            None => {
                return Err(FormatError::new(
                    root,
                    "no calibration/, videos/, images/ or pose/ folder: nothing to open",
                ))
            }
        }
    }

    let calib_names: Vec<String> =
        calib.as_ref().map(|(_, c)| c.iter().map(|c| c.name.clone()).collect()).unwrap_or_default();
    let wanted_calib: Vec<String> = names
        .iter()
        .map(|n| cfg.cameras.get(n).and_then(|c| c.calibration_name.clone()).unwrap_or_else(|| n.clone()))
        .collect();
    let calib_match = match_names(&wanted_calib, &calib_names);
    let media_names: Vec<String> = media.iter().map(|m| m.0.clone()).collect();
    let media_match = match_names(&names, &media_names);
    let pose_names: Vec<String> = pose_dirs.iter().map(|p| p.0.clone()).collect();
    let pose_match = match_names(&names, &pose_names);
    if let Some((j, _)) = pose_names.iter().enumerate().find(|(j, _)| !pose_match.contains(&Some(*j))) {
        return Err(FormatError::new(
            &pose_dirs[j].1,
            format!("pose folder of camera `{}` matches no camera of the scene ({})", pose_names[j], names.join(", ")),
        ));
    }

    let mut cameras = Vec::new();
    let mut sources = Vec::new();
    let mut pose_paths = Vec::new();
    for (i, name) in names.iter().enumerate() {
        let source = media_match[i].map(|j| media[j].1.clone());
        let pose_dir = pose_match[i].map(|j| pose_dirs[j].1.clone());
        let cam = match (&calib, calib_match[i]) {
            (Some((_, cams)), Some(j)) => Camera { name: name.clone(), ..cams[j].clone() },
            (Some((path, _)), None) => {
                let what =
                    pose_dir.clone().or_else(|| source.as_ref().map(source_path)).unwrap_or_else(|| root.to_path_buf());
                return Err(FormatError::new(
                    what,
                    format!(
                        "camera `{}` has no calibration in {} (cameras there: {}); name it in troupe.toml [cameras.{name}] calibration_name",
                        wanted_calib[i],
                        path.display(),
                        calib_names.join(", ")
                    ),
                ));
            }
            (None, _) => uncalibrated_camera(name),
        };
        cameras.push(cam);
        sources.push(source);
        pose_paths.push(pose_dir);
    }
    if calib.is_none() {
        warnings
            .push("no calibration found: cameras are uncalibrated (geometry will be estimated from keypoints)".into());
    }
    if let Some((path, cams)) = &calib {
        let unused: Vec<&str> =
            (0..cams.len()).filter(|j| !calib_match.contains(&Some(*j))).map(|j| cams[j].name.as_str()).collect();
        if !unused.is_empty() && unused.len() < 20 {
            warnings.push(format!("{}: cameras without footage or poses: {}", path.display(), unused.join(", ")));
        } else if !unused.is_empty() {
            warnings.push(format!("{}: {} cameras without footage or poses", path.display(), unused.len()));
        }
    }

    // footage: size, fps, frame count
    let mut frames = vec![0usize; cameras.len()];
    let mut fps: Vec<Option<f64>> = vec![None; cameras.len()];
    let mut start_times: Vec<Option<f64>> = vec![None; cameras.len()];
    for (i, src) in sources.iter().enumerate() {
        let (w, h) = match src {
            Some(MediaSource::Video(p)) => {
                let info = video::probe(p)?;
                fps[i] = Some(info.fps);
                start_times[i] = info.creation_time;
                frames[i] = info.frames;
                let (w, h) =
                    if info.rotation % 180 == 90 { (info.height, info.width) } else { (info.width, info.height) };
                if info.rotation != 0 {
                    warnings.push(format!("{}: displayed rotated by {}°", p.display(), info.rotation));
                }
                (w, h)
            }
            Some(MediaSource::Images(list)) => {
                frames[i] = list.len();
                match list.first() {
                    Some(first) => images::image_size(first)?,
                    None => continue,
                }
            }
            None => continue,
        };
        let c = &mut cameras[i];
        if c.width == 0 || !c.calibrated {
            (c.width, c.height) = (w, h);
            if !c.calibrated {
                c.k = guessed_k(w, h);
            }
        } else if (c.width, c.height) != (w, h) {
            warnings.push(format!(
                "camera {}: footage is {w}×{h} but the calibration says {}×{}",
                c.name, c.width, c.height
            ));
        }
    }

    // poses, in parallel: a long scene has thousands of JSON files per camera
    let given_layout = match &cfg.layout {
        Some(s) => Some(Layout::parse(s).ok_or_else(|| {
            FormatError::at(
                root.join(CONFIG_FILE),
                "layout",
                format!("`{s}` is not a layout (BODY_25, COCO_18, COCO_17, HALPE_26)"),
            )
        })?),
        None => None,
    };
    let read: Vec<Result<(PoseTrack, Option<Layout>)>> = pose_paths
        .par_iter()
        .map(|p| match p {
            Some(dir) => openpose::read_pose_folder(dir, given_layout),
            None => Ok((PoseTrack::default(), None)),
        })
        .collect();
    let mut layout = given_layout;
    let mut poses = Vec::new();
    for (i, r) in read.into_iter().enumerate() {
        let (track, l) = r?;
        if let (Some(a), Some(b)) = (layout, l) {
            if a != b {
                let dir = pose_paths[i].clone().unwrap_or_default();
                return Err(FormatError::new(
                    dir,
                    format!("poses are {b}, other cameras' are {a}; set `layout` in troupe.toml"),
                ));
            }
        }
        layout = layout.or(l);
        // pose files made from other footage (or another cut of it) disagree with it in length
        if sources[i].is_some() && frames[i] > 0 && !track.frames.is_empty() && track.frames.len() != frames[i] {
            let dir = pose_paths[i].clone().unwrap_or_default();
            warnings.push(format!(
                "camera {}: {} has pose files up to frame {} but the footage has {} frames — were they made from \
                 this footage? (frames past the shorter one have no detections; remove the pose folder to detect again)",
                cameras[i].name,
                dir.display(),
                track.frames.len(),
                frames[i]
            ));
        }
        frames[i] = frames[i].max(track.frames.len());
        poses.push(track);
    }

    // per-camera settings from troupe.toml
    for (i, c) in cameras.iter_mut().enumerate() {
        let cc = cfg.cameras.get(&c.name);
        if let Some(f) = cc.and_then(|c| c.fps) {
            fps[i] = Some(f);
        }
        if let Some(p) = cc.and_then(|c| c.poses.as_ref()) {
            let per_frame = poses_csv::read_poses_csv(&root.join(p))?;
            c.extrinsics = Extrinsics::PerFrame(per_frame);
        }
    }
    let fps: Vec<f64> = fps.iter().map(|f| f.or(cfg.fps).unwrap_or(DEFAULT_FPS)).collect();
    if sources.iter().any(Option::is_none) && cfg.fps.is_none() && cfg.cameras.values().all(|c| c.fps.is_none()) {
        warnings.push(format!("cameras without footage assume {DEFAULT_FPS} fps (set `fps` in troupe.toml)"));
    }
    for (c, f) in cameras.iter_mut().zip(&fps) {
        c.fps = Some(*f);
    }
    for (c, n) in cameras.iter().zip(&frames) {
        if *n == 0 {
            warnings.push(format!("camera {}: no frames (no footage and no pose files)", c.name));
        }
    }
    let timeline = Timeline {
        reference_fps: fps.first().copied().unwrap_or(DEFAULT_FPS),
        offsets: vec![None; cameras.len()],
        fps,
    };
    Ok(Scene {
        root: root.to_path_buf(),
        cameras,
        media: sources,
        frames,
        start_times,
        poses,
        layout,
        timeline,
        calibration_source: calib.map(|c| c.0),
        warnings,
    })
}

fn source_path(s: &MediaSource) -> PathBuf {
    match s {
        MediaSource::Video(p) => p.clone(),
        MediaSource::Images(v) => v.first().and_then(|p| p.parent()).map(Path::to_path_buf).unwrap_or_default(),
    }
}

/// Folds names that `match_names` pairs (a video `cam01` and a pose folder `cam_01`) into one.
fn merge_aliases(names: Vec<String>, media: &[(String, MediaSource)], poses: &[(String, PathBuf)]) -> Vec<String> {
    if media.is_empty() || poses.is_empty() {
        return names;
    }
    let media_names: Vec<String> = media.iter().map(|m| m.0.clone()).collect();
    let pose_names: Vec<String> = poses.iter().map(|p| p.0.clone()).collect();
    let m = match_names(&pose_names, &media_names);
    names
        .into_iter()
        .filter(|n| match pose_names.iter().position(|p| p == n) {
            Some(i) => m[i].is_none_or(|j| media_names[j] == *n),
            None => true,
        })
        .collect()
}

fn uncalibrated_camera(name: &str) -> Camera {
    Camera {
        name: name.to_string(),
        width: 0,
        height: 0,
        fps: None,
        k: Matrix3::identity(),
        distortion: Distortion::none(),
        extrinsics: Extrinsics::Static(Pose::identity()),
        calibrated: false,
    }
}

/// A pinhole guess for an uncalibrated camera: focal length ≈ the larger image side, centred.
fn guessed_k(w: u32, h: u32) -> Matrix3<f64> {
    let f = w.max(h) as f64;
    Matrix3::new(f, 0.0, w as f64 / 2.0, 0.0, f, h as f64 / 2.0, 0.0, 0.0, 1.0)
}

/// `videos/<cam>.<ext>` and `images/<cam>/`, plus what troupe.toml names.
fn find_media(root: &Path, cfg: &SceneConfig) -> Result<Vec<(String, MediaSource)>> {
    let mut out = Vec::new();
    for (name, c) in &cfg.cameras {
        if let Some(v) = &c.video {
            let p = root.join(v);
            if !p.is_file() {
                return Err(FormatError::at(
                    root.join(CONFIG_FILE),
                    format!("[cameras.{name}] video"),
                    format!("{} does not exist", p.display()),
                ));
            }
            out.push((name.clone(), MediaSource::Video(p)));
        } else if let Some(d) = &c.images {
            out.push((name.clone(), MediaSource::Images(images::list_images(&root.join(d))?)));
        }
    }
    if !cfg.cameras.is_empty() && !out.is_empty() {
        return Ok(out);
    }
    let videos = root.join("videos");
    if videos.is_dir() {
        for e in std::fs::read_dir(&videos).map_err(|e| FormatError::io(&videos, e))? {
            let p = e.map_err(|e| FormatError::io(&videos, e))?.path();
            let ext = p.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase);
            if p.is_file() && ext.is_some_and(|e| VIDEO_EXTENSIONS.contains(&e.as_str())) {
                let stem = p.file_stem().and_then(|s| s.to_str()).unwrap_or_default().to_string();
                out.push((stem, MediaSource::Video(p)));
            }
        }
    }
    let imgs = root.join("images");
    if imgs.is_dir() {
        for e in std::fs::read_dir(&imgs).map_err(|e| FormatError::io(&imgs, e))? {
            let p = e.map_err(|e| FormatError::io(&imgs, e))?.path();
            if p.is_dir() {
                let list = images::list_images(&p)?;
                if !list.is_empty() {
                    let name = p.file_name().and_then(|s| s.to_str()).unwrap_or_default().to_string();
                    out.push((name, MediaSource::Images(list)));
                }
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(out)
}

/// `pose/<cam>_json/` folders (or `pose/<cam>/`), plus what troupe.toml names.
fn find_pose_dirs(root: &Path, cfg: &SceneConfig) -> Result<Vec<(String, PathBuf)>> {
    let mut out: Vec<(String, PathBuf)> =
        cfg.cameras.iter().filter_map(|(n, c)| c.pose.as_ref().map(|p| (n.clone(), root.join(p)))).collect();
    if !out.is_empty() {
        return Ok(out);
    }
    let pose = root.join("pose");
    if pose.is_dir() {
        for e in std::fs::read_dir(&pose).map_err(|e| FormatError::io(&pose, e))? {
            let p = e.map_err(|e| FormatError::io(&pose, e))?.path();
            if p.is_dir() {
                let dir = p.file_name().and_then(|s| s.to_str()).unwrap_or_default();
                let name = dir.strip_suffix("_json").unwrap_or(dir).to_string();
                out.push((name, p));
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Opens a scene as the pipeline saw it: when the scene folder has no poses of its own but
/// `<out>/pose/` holds detected ones (`troupe detect`, `troupe run --pose-model`), those.
pub fn open_scene_with_detections(root: &Path, out: &Path) -> Result<Scene> {
    let mut scene = open_scene(root)?;
    let pose_root = out.join("pose");
    if scene.poses.iter().all(|t| t.detection_count() == 0) && pose_root.is_dir() {
        attach_pose_folders(&mut scene, &pose_root)?;
    }
    Ok(scene)
}

/// Replaces the scene's poses with those in `<pose_root>/<camera>_json/` (detected by `troupe
/// detect`); cameras without such a folder keep theirs.
pub fn attach_pose_folders(scene: &mut Scene, pose_root: &Path) -> Result<()> {
    type Read = Option<Result<(PoseTrack, Option<Layout>)>>;
    let read: Vec<Read> = scene
        .cameras
        .par_iter()
        .map(|c| {
            let dir = pose_root.join(format!("{}_json", c.name));
            dir.is_dir().then(|| openpose::read_pose_folder(&dir, None))
        })
        .collect();
    for (i, r) in read.into_iter().enumerate() {
        let Some(r) = r else { continue };
        let (track, layout) = r?;
        if let (Some(a), Some(b)) = (scene.layout, layout) {
            if a != b && scene.poses.iter().enumerate().any(|(j, t)| j != i && t.detection_count() > 0) {
                return Err(FormatError::new(
                    pose_root,
                    format!("detected poses are {b}, the scene's imported ones {a}: detect every camera or none"),
                ));
            }
        }
        scene.layout = layout.or(scene.layout);
        scene.frames[i] = scene.frames[i].max(track.frames.len());
        scene.poses[i] = track;
    }
    Ok(())
}
