//! Seed corpora: real files from the data sets (when a data root is given) and files `troupe synth`
//! and the pipeline write, made once per process in a temporary folder.

use crate::cluster::edits::{Edit, TrackletRef};
use crate::io::truth_csv::{IdentityRow, Tracklet};
use crate::scene::Scene;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A small synthetic scene run through the pipeline: its folder holds the scene's inputs and
/// every artifact (`troupe/`).
pub struct SeedScene {
    _dir: tempfile::TempDir,
    pub root: PathBuf,
}

impl SeedScene {
    pub fn out(&self) -> PathBuf {
        self.root.join("troupe")
    }
}

/// Made on first use (a few seconds: synth, the pipeline through 3D, two tiny videos).
pub fn seed_scene() -> Result<&'static SeedScene, String> {
    static SCENE: OnceLock<Result<SeedScene, String>> = OnceLock::new();
    SCENE.get_or_init(make_seed_scene).as_ref().map_err(Clone::clone)
}

fn make_seed_scene() -> Result<SeedScene, String> {
    use crate::synth::{generate, write_scene, SynthParams};
    let dir = tempfile::tempdir().map_err(|e| e.to_string())?;
    let root = dir.path().join("scene");
    // two frame rates and a moving camera, so troupe.toml has camera tables and poses CSVs exist
    let p = SynthParams {
        seed: 11,
        people: 3,
        bystanders: 1,
        cameras: 3,
        frames: 45,
        max_offset: 6,
        fps: vec![30.0, 30.0, 25.0],
        moving: true,
        ..Default::default()
    };
    write_scene(&generate(&p), &root).map_err(|e| format!("synth: {e}"))?;
    let scene = crate::ingest::open_scene(&root).map_err(|e| e.to_string())?;
    let (tx, _rx) = std::sync::mpsc::channel();
    let cancel = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let params = crate::pipeline::Params::default();
    crate::pipeline::run(&scene, &root.join("troupe"), &[crate::pipeline::Stage::Reconstruct], &params, &tx, cancel)
        .map_err(|e| format!("pipeline on the seed scene: {e}"))?;
    let videos = root.join("clips");
    std::fs::create_dir_all(&videos).map_err(|e| e.to_string())?;
    for (name, w, h, fps, n) in [("a.mp4", 48, 32, 30.0, 8), ("b.mp4", 32, 24, 25.0, 5)] {
        write_clip(&videos.join(name), w, h, fps, n).map_err(|e| e.to_string())?;
    }
    Ok(SeedScene { _dir: dir, root })
}

/// A short clip of a moving gradient (an encoder's real output, as small as a seed should be).
fn write_clip(path: &Path, w: u32, h: u32, fps: f64, frames: usize) -> crate::io::Result<()> {
    let mut v = crate::io::video_writer::VideoWriter::create(path, w, h, fps, 1, Some(crate::synth::SYNTH_EPOCH))?;
    let mut rgb = vec![0u8; (w * h * 3) as usize];
    for f in 0..frames {
        for (i, px) in rgb.chunks_mut(3).enumerate() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            px.copy_from_slice(&[(x * 5 + f as u32 * 9) as u8, (y * 7) as u8, ((x + y) * 3) as u8]);
        }
        v.push_rgb(&rgb)?;
    }
    v.finish()
}

/// The review the edit-log target replays into: the seed scene with each true person's detections
/// per camera as two tracklets.
pub struct ReviewFixture {
    pub scene: Scene,
    pub tracklets: Vec<Tracklet>,
    pub identities: Vec<IdentityRow>,
}

pub fn review_fixture() -> Result<&'static ReviewFixture, String> {
    static FIXTURE: OnceLock<Result<ReviewFixture, String>> = OnceLock::new();
    FIXTURE
        .get_or_init(|| {
            let s = seed_scene()?;
            let scene = crate::ingest::open_scene(&s.root).map_err(|e| e.to_string())?;
            let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
            let identities = crate::io::truth_csv::read_identities(&s.root.join("gt/identities.csv"), &names)
                .map_err(|e| e.to_string())?;
            let mut runs: std::collections::BTreeMap<(usize, i64), Vec<(usize, usize)>> = Default::default();
            for r in identities.iter().filter(|r| r.person >= 0) {
                runs.entry((r.camera, r.person)).or_default().push((r.frame, r.detection));
            }
            let mut tracklets: Vec<Tracklet> = Vec::new();
            for ((camera, _), members) in runs {
                let half = members.len() / 2;
                for part in [&members[..half], &members[half..]] {
                    let id = tracklets.iter().filter(|t| t.camera == camera).count();
                    tracklets.push(Tracklet { camera, id, members: part.to_vec() });
                }
            }
            Ok(ReviewFixture { scene, tracklets, identities })
        })
        .as_ref()
        .map_err(Clone::clone)
}

/// An edit log using every kind of edit on the fixture's tracklets.
fn edit_log_seed() -> Vec<u8> {
    let t = |camera: &str, tracklet| TrackletRef { camera: camera.into(), tracklet };
    let edits = vec![
        Edit::Merge { a: t("cam01", 0), b: t("cam02", 1) },
        Edit::Split { person: t("cam01", 0), tracklets: vec![t("cam03", 2)] },
        Edit::Assign { tracklet: t("cam02", 3), person: t("cam01", 2) },
        Edit::Spurious { tracklet: t("cam03", 5) },
        Edit::Apart { a: t("cam01", 4), b: t("cam02", 7) },
        Edit::Answer {
            decision: "member:cam02/7".into(),
            kind: "member".into(),
            p_wrong: 0.4,
            wrong: true,
            edit: Box::new(Edit::Apart { a: t("cam01", 4), b: t("cam02", 7) }),
        },
        Edit::SpuriousDetection { camera: "cam02".into(), frame: 12, detection: 1 },
        Edit::Lock { person: t("cam01", 2), id: 7, tracklets: vec![t("cam01", 2), t("cam02", 3)] },
        Edit::Unlock { person: t("cam01", 2) },
        Edit::Rename { person: t("cam01", 4), name: "Alice".into() },
        Edit::Pin { person: t("cam01", 4), from: 10, to: 30, camera: "cam03".into() },
        Edit::Offset { camera: "cam03".into(), reference: "cam01".into(), offset: Some(-4.0) },
        Edit::Batch {
            edits: vec![
                Edit::Assign { tracklet: t("cam03", 0), person: t("cam01", 0) },
                Edit::Assign { tracklet: t("cam03", 1), person: t("cam01", 0) },
            ],
        },
        Edit::Undo,
        Edit::Redo,
        Edit::Undo,
    ];
    edits.iter().map(|e| serde_json::to_string(e).expect("edits serialise") + "\n").collect::<String>().into_bytes()
}

fn read(p: &Path) -> Option<Vec<u8>> {
    std::fs::read(p).ok()
}

/// Files under `dir` (recursively) whose name ends with `suffix`, sorted, at most `n`.
fn files(dir: &Path, suffix: &str, n: usize) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut stack = vec![dir.to_path_buf()];
    while let Some(d) = stack.pop() {
        let Ok(rd) = std::fs::read_dir(&d) else { continue };
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if p.file_name().and_then(|f| f.to_str()).is_some_and(|f| f.ends_with(suffix)) {
                out.push(p);
            }
        }
    }
    out.sort();
    out.truncate(n);
    out
}

/// The seed inputs of a target: from the seed scene, plus the real files under `data` (a
/// `TROUPE_TEST_DATA`-style root) when given.
pub fn corpus(target: &str, data: Option<&Path>) -> Result<Vec<Vec<u8>>, String> {
    let s = seed_scene()?;
    let (root, out) = (&s.root, s.out());
    let mut paths: Vec<PathBuf> = Vec::new();
    let mut extra: Vec<Vec<u8>> = Vec::new();
    let real = |sub: &str, suffix: &str, n: usize| data.map(|d| files(&d.join(sub), suffix, n)).unwrap_or_default();
    match target {
        "openpose_json" => {
            paths.extend(files(&root.join("pose"), "_keypoints.json", 4));
            paths.extend(real("pose2sim_demo_multiperson/pose_frame30_movenet", ".json", 4));
        }
        "calib_toml" => paths.extend(files(&root.join("calibration"), ".toml", 2)),
        "qualisys_xml" => {
            paths.extend(real("pose2sim_demo_multiperson/calibration", ".qca.txt", 1));
            extra.push(QUALISYS_MINIMAL.as_bytes().to_vec());
        }
        "opencv_xml" => {
            paths.extend(real("multiviewx_sample/calibrations", ".xml", 4));
            extra.push(OPENCV_MINIMAL.as_bytes().to_vec());
        }
        "panoptic_json" => {
            paths.extend(real("panoptic_mmpose/160906_band1", "calibration_160906_band1.json", 1));
            paths.extend(real("panoptic_mmpose/160906_band1/hdPose3d_stage1_coco19", ".json", 2));
            paths.extend(real("panoptic_mmpose/demo", "camera_parameters.json", 1));
            extra.push(PANOPTIC_MINIMAL.as_bytes().to_vec());
        }
        "wildtrack_json" => {
            paths.extend(real("multiviewx_sample/annotations_positions", ".json", 1));
            extra.push(WILDTRACK_MINIMAL.as_bytes().to_vec());
        }
        "troupe_toml" => {
            paths.push(root.join("troupe.toml"));
            extra.push(TROUPE_TOML_FULL.as_bytes().to_vec());
        }
        "poses_csv" => paths.extend(files(&root.join("calibration"), "_poses.csv", 1)),
        "npy" => {
            paths.extend(files(&out, ".npy", 2));
            // the repository's own sample (present when run from a checkout)
            paths.extend(files(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data"), ".npy", 1));
            let m = crate::io::npy::Matrix { rows: 3, cols: 2, data: vec![1.0, -2.0, 0.5, 3.0, 1e-3, 7.0] };
            extra.push(crate::io::npy::npy_bytes(&m));
        }
        "identities_csv" => paths.extend([out.join("identities.csv"), root.join("gt/identities.csv")]),
        "tracklets_csv" => paths.push(out.join("tracklets.csv")),
        "skeletons_csv" => paths.extend([out.join("skeletons3d.csv"), root.join("gt/skeletons3d.csv")]),
        "sync_json" => paths.extend([out.join("sync.json"), root.join("gt/offsets.json")]),
        "manifest_json" => paths.push(out.join(crate::store::MANIFEST_FILE)),
        "edit_log" => extra.push(edit_log_seed()),
        "video" => paths.extend(files(&root.join("clips"), ".mp4", 2)),
        "shard_json" => extra.push(SHARD_JSON.as_bytes().to_vec()),
        "votes_csv" => extra.push(VOTES_CSV.as_bytes().to_vec()),
        other => return Err(format!("no fuzz target `{other}`")),
    }
    let mut seeds: Vec<Vec<u8>> = paths.iter().filter_map(|p| read(p)).collect();
    // big seeds (a 1 MB CSV) make slow inputs: their head is enough to exercise the format
    for s in &mut seeds {
        if s.len() > 64 * 1024 && !target.starts_with("video") {
            let cut = s[..64 * 1024].iter().rposition(|b| *b == b'\n').unwrap_or(64 * 1024);
            s.truncate(cut + 1);
        }
    }
    seeds.extend(extra);
    if seeds.is_empty() {
        return Err(format!("no seeds for `{target}`"));
    }
    Ok(seeds)
}

/// A chunk's record as `troupe run … --cameras cam01 --frames 0..50` writes it.
const SHARD_JSON: &str = r#"{
  "format": "troupe-shard/1",
  "build": "0.1.0+0123456789ab",
  "scene": "/data/scene",
  "cameras": ["cam01"],
  "frames": [0, 50],
  "take_frames": {"cam01": 100},
  "detect": {"key": "9f2c", "params": {"every": 1, "tiles": 1}, "poses": [0, 51]},
  "votes": {"params": {"no_pixels": false}, "rows": 120},
  "descriptors": {"params": {"builtin": 150}, "rows": 118},
  "options": {"people": null, "cluster": "auto", "baseline_3d": false},
  "seconds": {"detect": 1.8, "votes": 2.2}
}"#;

/// A chunk's votes of the fuzz target's shape (5 frames of 2, 0, 3, 1, 2 detections).
const VOTES_CSV: &str =
    "frame,detection,keypoints,dog,appearance\n0,0,1,1,-\n0,1,x,0,0\n2,0,-,-,-\n2,1,0,x,0\n2,2,0,0,0\n3,0,1,1,1\n";

/// Minimal well-formed examples of formats the seed scene cannot write (used with or without the
/// real data sets), after the structure of the real files.
const QUALISYS_MINIMAL: &str = r#"<?xml version="1.0" encoding="UTF-8"?>
<calibration>
 <cameras>
  <camera active="1" serial="26580" model="Miqus Video" viewrotation="0">
   <fov_video left="0" top="0" right="1919" bottom="1087"/>
   <transform x="-2543.2" y="3119.9" z="1497.7" r11="0.78" r12="-0.02" r13="-0.62" r21="-0.62" r22="-0.02" r23="-0.78" r31="0.00" r32="0.99" r33="-0.03"/>
   <intrinsic focallength="4.5" sensorMinU="0" sensorMaxU="122816" sensorMinV="0" sensorMaxV="69568" focalLengthU="100000" focalLengthV="100000" centerPointU="61408" centerPointV="34784" skew="0" radialDistortion1="-0.05" radialDistortion2="0.01" radialDistortion3="0" tangentalDistortion1="0" tangentalDistortion2="0"/>
  </camera>
 </cameras>
</calibration>
"#;

const OPENCV_MINIMAL: &str = r#"<?xml version="1.0"?>
<opencv_storage>
<camera_matrix type_id="opencv-matrix"><rows>3</rows><cols>3</cols><dt>d</dt>
  <data>1000. 0. 960. 0. 1000. 540. 0. 0. 1.</data></camera_matrix>
<distortion_coefficients type_id="opencv-matrix"><rows>1</rows><cols>5</cols><dt>d</dt>
  <data>0. 0. 0. 0. 0.</data></distortion_coefficients>
<rvec type_id="opencv-matrix"><rows>3</rows><cols>1</cols><dt>d</dt><data>1.2 0.1 -0.3</data></rvec>
<tvec type_id="opencv-matrix"><rows>3</rows><cols>1</cols><dt>d</dt><data>-100. 200. 3000.</data></tvec>
</opencv_storage>
"#;

const PANOPTIC_MINIMAL: &str = r#"{"calibDataSource": "x", "cameras": [{"name": "00_03", "type": "hd", "resolution": [1920, 1080],
 "panel": 0, "node": 3, "K": [[1400, 0, 960], [0, 1400, 540], [0, 0, 1]], "distCoef": [-0.2, 0.1, 0, 0, 0],
 "R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]], "t": [[0], [100], [300]]}],
 "version": 0.7, "univTime": 1.0, "fpsType": "hd_29_97", "bodies": [{"id": 0, "joints19": [0, 0, 0, 0.9, 1, 1, 1, 0.8]}]}
"#;

const WILDTRACK_MINIMAL: &str = r#"[{"personID": 0, "positionID": 123456, "views": [{"viewNum": 0, "xmax": 200, "xmin": 100, "ymax": 400, "ymin": 100}, {"viewNum": 1, "xmax": -1, "xmin": -1, "ymax": -1, "ymin": -1}]}]
"#;

const TROUPE_TOML_FULL: &str = r#"fps = 29.97
layout = "BODY_25"
calibration = "calibration/Calib.toml"

[cameras.cam01]
pose = "pose/cam01_json"
video = "videos/cam01.mp4"
fps = 30.0

[cameras.cam02]
poses = "calibration/cam02_poses.csv"

[cameras.cam03]
images = "images/right"
calibration_name = "cam_03"

[detect]
model = "models/movenet.onnx"
family = "movenet"
input = [256, 448]

[reid]
model = "models/osnet.onnx"

[adapt]
labelled = "market1501/bounding_box_train"
"#;
