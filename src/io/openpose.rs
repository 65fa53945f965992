//! OpenPose JSON, one file per frame: `<cam>_<frame:012>_keypoints.json` holding
//! `{"people": [{"pose_keypoints_2d": [x, y, c, …]}]}`. The layout is detected from the value count
//! or given by the scene.

use super::error::{read_text, FormatError, Result};
use crate::scene::{Detection, Keypoint, Layout, PoseTrack};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

#[derive(Deserialize)]
struct FrameFile {
    #[serde(default)]
    people: Vec<Person>,
}

#[derive(Deserialize, Serialize)]
struct Person {
    #[serde(default)]
    person_id: serde_json::Value,
    #[serde(default)]
    pose_keypoints_2d: Vec<f64>,
}

/// The frame number in an OpenPose file name: the run of digits that ends the stem (before
/// `_keypoints`) and stands alone after a separator — `cam01_000000000042` gives 42, `cam01` nothing.
pub fn frame_of_file_name(path: &Path) -> Option<usize> {
    let stem = path.file_name()?.to_str()?.strip_suffix(".json")?;
    let stem = stem.strip_suffix("_keypoints").unwrap_or(stem);
    let digits: String = stem.chars().rev().take_while(|c| c.is_ascii_digit()).collect();
    let before = stem[..stem.len() - digits.len()].chars().last();
    if digits.is_empty() || before.is_some_and(|c| c.is_ascii_alphanumeric()) {
        return None;
    }
    digits.chars().rev().collect::<String>().parse().ok()
}

/// The pose files of a folder, sorted by frame number.
pub fn list_pose_files(dir: &Path) -> Result<Vec<(usize, PathBuf)>> {
    let rd = std::fs::read_dir(dir).map_err(|e| FormatError::io(dir, e))?;
    let mut files = Vec::new();
    for entry in rd {
        let p = entry.map_err(|e| FormatError::io(dir, e))?.path();
        if p.extension().and_then(|e| e.to_str()) != Some("json") {
            continue;
        }
        let frame = frame_of_file_name(&p).ok_or_else(|| {
            FormatError::new(&p, "no frame number in the file name (expected <cam>_<frame:012>_keypoints.json)")
        })?;
        if frame > MAX_FRAME {
            // frames are held as a dense list: a number this large would allocate for every frame before it
            return Err(FormatError::new(
                &p,
                format!("frame {frame} in the file name (at most {MAX_FRAME} expected: 92 hours at 30 fps)"),
            ));
        }
        files.push((frame, p));
    }
    files.sort();
    if let Some(w) = files.windows(2).find(|w| w[0].0 == w[1].0) {
        return Err(FormatError::new(&w[1].1, format!("frame {} also in {}", w[1].0, w[0].1.display())));
    }
    Ok(files)
}

/// Reads one frame file; `layout` is the scene's (when known) and every person must fit it.
/// Returns the detections and the layout found.
pub fn read_frame(path: &Path, frame: usize, layout: Option<Layout>) -> Result<(Vec<Detection>, Option<Layout>)> {
    // one frame of 60 people in BODY_25 is ~50 KB: a file hundreds of MB large is not a pose file,
    // and reading it whole would hold all of it in memory
    let size = std::fs::metadata(path).map_err(|e| FormatError::io(path, e))?.len();
    if size > MAX_FRAME_FILE {
        return Err(FormatError::new(
            path,
            format!(
                "{size} bytes: more than a pose file of one frame can hold (at most {MAX_FRAME_FILE} bytes expected)"
            ),
        ));
    }
    let text = read_text(path)?;
    let file: FrameFile = serde_json::from_str(&text)
        .map_err(|e| FormatError::at(path, format!("line {}", e.line()), format!("not OpenPose JSON: {e}")))?;
    if file.people.len() > MAX_PEOPLE {
        return Err(FormatError::new(
            path,
            format!("{} people in one frame (at most {MAX_PEOPLE} expected)", file.people.len()),
        ));
    }
    let mut layout = layout;
    let mut dets = Vec::with_capacity(file.people.len());
    for (i, p) in file.people.iter().enumerate() {
        let n = p.pose_keypoints_2d.len();
        let found = Layout::from_value_count(n);
        let l = match (layout, found) {
            (Some(l), _) if l.joint_count() * 3 == n => l,
            (Some(l), _) => {
                return Err(FormatError::at(path, format!("person {i}"), {
                    let fits = found.map(|f| format!(" ({f})")).unwrap_or_default();
                    format!("has {n} values{fits}, the scene's {} needs {}", l, l.joint_count() * 3)
                }))
            }
            (None, Some(f)) => f,
            (None, None) => {
                return Err(FormatError::at(
                    path,
                    format!("person {i}"),
                    format!("has {n} values, which fits no layout (BODY_25 75, COCO_18 54, COCO_17 51, HALPE_26 78)"),
                ))
            }
        };
        layout = Some(l);
        let keypoints = p
            .pose_keypoints_2d
            .chunks(3)
            .map(|v| {
                let (x, y, c) = (v[0] as f32, v[1] as f32, v[2] as f32);
                // OpenPose writes 0,0,0 for a missing joint; NaN/negative confidence count as missing too
                if c.is_finite() && c > 0.0 && x.is_finite() && y.is_finite() {
                    Keypoint { x, y, c }
                } else {
                    Keypoint::default()
                }
            })
            .collect();
        dets.push(Detection { frame, index: i, keypoints });
    }
    Ok((dets, layout))
}

/// Bounds of one frame's pose file: far above any real frame (the paper's largest scene has 60
/// people), far below what would exhaust memory.
pub const MAX_FRAME_FILE: u64 = 64 << 20;
pub const MAX_PEOPLE: usize = 10_000;
pub const MAX_FRAME: usize = 10_000_000;

/// Reads a whole `pose/<cam>_json/` folder.
pub fn read_pose_folder(dir: &Path, layout: Option<Layout>) -> Result<(PoseTrack, Option<Layout>)> {
    let mut track = PoseTrack::default();
    let mut layout = layout;
    for (frame, path) in list_pose_files(dir)? {
        let (dets, l) = read_frame(&path, frame, layout)?;
        layout = l;
        if track.frames.len() <= frame {
            track.frames.resize_with(frame + 1, Vec::new);
        }
        track.frames[frame] = dets;
    }
    Ok((track, layout))
}

/// File name of a frame's pose file.
pub fn pose_file_name(camera: &str, frame: usize) -> String {
    format!("{camera}_{frame:012}_keypoints.json")
}

/// Serialises one frame's detections as OpenPose JSON (missing joints as 0, 0, 0).
pub fn frame_json(dets: &[Detection]) -> String {
    let people: Vec<Person> = dets
        .iter()
        .map(|d| Person {
            person_id: serde_json::json!([-1]),
            pose_keypoints_2d: d
                .keypoints
                .iter()
                .flat_map(|k| if k.visible() { [round2(k.x), round2(k.y), round3(k.c)] } else { [0.0; 3] })
                .collect(),
        })
        .collect();
    serde_json::json!({ "version": 1.3, "people": people }).to_string()
}

fn round2(v: f32) -> f64 {
    (v as f64 * 100.0).round() / 100.0
}
fn round3(v: f32) -> f64 {
    (v as f64 * 1000.0).round() / 1000.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_numbers_from_names() {
        assert_eq!(frame_of_file_name(Path::new("cam01_000000000042_keypoints.json")), Some(42));
        assert_eq!(frame_of_file_name(Path::new("a/b/cam_3.000012_keypoints.json")), Some(12));
        assert_eq!(frame_of_file_name(Path::new("cam01_keypoints.json")), None);
    }

    #[test]
    fn json_round_trip_keeps_missing_joints_missing() {
        let mut kp = vec![Keypoint { x: 10.5, y: 20.25, c: 0.9 }; 17];
        kp[3] = Keypoint::default();
        let d = Detection { frame: 7, index: 0, keypoints: kp };
        let dir = std::env::temp_dir().join(format!("troupe-op-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join(pose_file_name("cam01", 7));
        std::fs::write(&p, frame_json(std::slice::from_ref(&d))).unwrap();
        let (back, layout) = read_frame(&p, 7, None).unwrap();
        assert_eq!(layout, Some(Layout::Coco17));
        assert_eq!(back[0].keypoints[0], Keypoint { x: 10.5, y: 20.25, c: 0.9 });
        assert!(!back[0].keypoints[3].visible());
        std::fs::remove_dir_all(dir).ok();
    }

    #[test]
    fn a_negative_confidence_is_a_missing_joint_and_a_nan_is_a_clear_error() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join(pose_file_name("cam01", 0));
        let mut values = [100.0f64, 50.0, 0.9].repeat(17);
        values[2] = -0.5; // negative confidence
        values[5] = 0.7;
        let text = format!(
            "{{\"people\": [{{\"pose_keypoints_2d\": [{}]}}]}}",
            values.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",")
        );
        std::fs::write(&p, text).unwrap();
        let (dets, _) = read_frame(&p, 0, None).unwrap();
        assert!(!dets[0].keypoints[0].visible(), "a negative confidence is a missing joint");
        assert!(dets[0].keypoints[1].visible());
        std::fs::write(&p, "{\"people\": [{\"pose_keypoints_2d\": [NaN, 1, 1]}]}").unwrap();
        let e = read_frame(&p, 0, None).unwrap_err().to_string();
        assert!(e.contains("not OpenPose JSON"), "{e}");
    }
}
