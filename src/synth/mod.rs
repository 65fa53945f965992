//! Synthetic scenes with ground truth: the test bed of every stage, the benchmarks and the demo.
//! `generate` simulates people and cameras; `write_scene` lays the result out in the Pose2Sim layout
//! with `gt/` beside it, in the same formats the pipeline writes.

mod body;
mod corpus;
mod detector;
mod motion;
mod render;
mod rig;
mod rng;

pub use body::{pose_joints, Body, PoseState};
pub use corpus::write_labelled_corpus;
pub use detector::{project_capsules, visible_share, Capsule2d, NoiseModel, Occluder, CAPSULES};
pub use motion::{Absences, Person, Role};
pub use render::{background, render_frame, Look};
pub use rng::Rng;

use crate::io::truth_csv::{identities_csv, skeletons_csv, IdentityRow, SkeletonRow};
use crate::io::{calib_toml, openpose, poses_csv};
use crate::scene::{Camera, Layout, PoseTrack};
use rayon::prelude::*;
use std::fmt::Write as _;
use std::path::Path;

/// The wall-clock day synthetic recordings start on (2026-01-01T10:00:00Z).
pub const SYNTH_EPOCH: f64 = 1_767_261_600.0;

/// What `troupe synth` makes.
#[derive(Debug, Clone)]
pub struct SynthParams {
    pub seed: u64,
    pub people: usize,
    pub bystanders: usize,
    pub cameras: usize,
    pub frames: usize,
    /// Frame rate of each camera (one value: all the same).
    pub fps: Vec<f64>,
    /// Each camera starts up to this many reference frames after the earliest one.
    pub max_offset: usize,
    pub moving: bool,
    pub layout: Layout,
    pub width: u32,
    pub height: u32,
    pub noise: NoiseModel,
    /// Write `videos/<cam>.mp4` too.
    pub render: bool,
    /// Clothing kits shared by the actors (0: one per 3 actors).
    pub uniforms: usize,
    /// Large static occluders (shelves, pillars) in the area, hiding body parts from some cameras
    /// (in the detections and in the rendered footage; people still walk through them).
    pub occluders: usize,
    /// Actors leave every view this many times and come back elsewhere (`troupe synth --away`).
    pub absences: Absences,
}

impl Default for SynthParams {
    fn default() -> Self {
        SynthParams {
            seed: 1,
            people: 10,
            bystanders: 2,
            cameras: 6,
            frames: 300,
            fps: vec![30.0],
            max_offset: 0,
            moving: false,
            layout: Layout::Coco18,
            width: 960,
            height: 540,
            noise: NoiseModel::default(),
            render: false,
            uniforms: 0,
            occluders: 0,
            absences: Absences::NONE,
        }
    }
}

/// A generated scene and its truth.
pub struct SynthScene {
    pub params: SynthParams,
    pub cameras: Vec<Camera>,
    pub people: Vec<Person>,
    /// What each person wears (for rendering).
    pub looks: Vec<Look>,
    /// World time (s) of each camera's frame 0.
    pub starts: Vec<f64>,
    /// Offsets on the reference timeline (camera 0's frames): camera frame = t − offset.
    pub offsets: Vec<i64>,
    pub detections: Vec<PoseTrack>,
    pub occluders: Vec<Occluder>,
    /// Who each detection is (−1 spurious), `[camera][frame][detection]`.
    pub truth: Vec<Vec<Vec<i64>>>,
}

impl SynthScene {
    /// The true person of every detection (`gt/identities.csv`'s rows).
    pub fn truth_identities(&self) -> Vec<IdentityRow> {
        let mut rows = Vec::new();
        for (c, frames) in self.truth.iter().enumerate() {
            for (f, dets) in frames.iter().enumerate() {
                rows.extend(dets.iter().enumerate().map(|(d, &person)| IdentityRow {
                    camera: c,
                    frame: f,
                    detection: d,
                    person,
                }));
            }
        }
        rows
    }

    pub fn fps(&self, cam: usize) -> f64 {
        self.params.fps[cam.min(self.params.fps.len() - 1)]
    }

    /// Reference frames covered by any camera.
    pub fn reference_range(&self) -> (i64, i64) {
        let f0 = self.fps(0);
        let lo = self.offsets.iter().copied().min().unwrap_or(0);
        let hi = (0..self.cameras.len())
            .map(|c| self.offsets[c] + ((self.params.frames as f64 - 1.0) * f0 / self.fps(c)).floor() as i64)
            .max()
            .unwrap_or(0);
        (lo, hi)
    }

    /// The truth of how well camera `cam` sees person `p` at its frame `f`: the share of their
    /// joints in the frame and hidden by nobody and nothing (0 while they are away).
    pub fn seen_share(&self, cam: usize, f: usize, p: usize) -> f64 {
        let t = self.starts[cam] + f as f64 / self.fps(cam);
        let c = &self.cameras[cam];
        visible_share(c, c.pose(f), &self.people, &self.occluders, t, p, self.params.layout)
    }

    /// Whether person `p` turns their front (the torso's normal) towards camera `cam` at its frame `f`.
    pub fn faces(&self, cam: usize, f: usize, p: usize) -> bool {
        let t = self.starts[cam] + f as f64 / self.fps(cam);
        let layout = self.params.layout;
        let j = pose_joints(&self.people[p].body, &self.people[p].at(t)).for_layout(layout);
        let at = |n: &str| layout.joint_index(n).map(|i| j[i]);
        let (Some(ls), Some(rs), Some(lh), Some(rh)) = (at("LShoulder"), at("RShoulder"), at("LHip"), at("RHip"))
        else {
            return false;
        };
        let up = (ls + rs) / 2.0 - (lh + rh) / 2.0;
        let normal = (ls - rs).cross(&up);
        let centre = (ls + rs + lh + rh) / 4.0;
        normal.dot(&(self.cameras[cam].pose(f).centre() - centre)) > 0.0
    }

    /// World time of a reference frame.
    pub fn reference_time(&self, t: i64) -> f64 {
        self.starts[0] + t as f64 / self.fps(0)
    }
}

/// Simulates a scene.
pub fn generate(params: &SynthParams) -> SynthScene {
    let root = Rng::new(params.seed);
    let mut rng = root.fork(1);
    let n_cams = params.cameras.max(1);
    let fps: Vec<f64> = (0..n_cams).map(|c| params.fps[c.min(params.fps.len() - 1)]).collect();
    let area_radius = 2.5 + 0.18 * params.people as f64;
    // unknown start offsets, whole reference frames
    let ks: Vec<i64> = (0..n_cams).map(|_| rng.below(params.max_offset + 1) as i64).collect();
    let starts: Vec<f64> = ks.iter().map(|k| *k as f64 / fps[0]).collect();
    let offsets: Vec<i64> = ks.iter().map(|k| k - ks[0]).collect();
    let duration =
        params.max_offset as f64 / fps[0] + fps.iter().map(|f| params.frames as f64 / f).fold(0.0, f64::max) + 1.0;
    let frames = vec![params.frames; n_cams];
    let rig = rig::RigParams {
        cameras: n_cams,
        width: params.width,
        height: params.height,
        area_radius,
        moving: params.moving,
    };
    let cameras = rig::make_rig(&mut root.fork(2), &rig, &frames, &fps);
    // bystanders stand beside the cameras, between them and the area
    let spots: Vec<(f64, f64)> = (0..params.bystanders)
        .map(|b| {
            let c = cameras[b % n_cams].pose(0).centre();
            let side = if b / n_cams % 2 == 0 { 0.9 } else { -0.9 };
            let (r, a) = ((c.x * c.x + c.y * c.y).sqrt() - 1.2, c.y.atan2(c.x) + side / area_radius);
            (r * a.cos(), r * a.sin())
        })
        .collect();
    let people = motion::simulate(
        &mut root.fork(3),
        params.people,
        &spots,
        area_radius,
        duration,
        &params.absences,
        &mut root.fork(6),
    );
    let occluders = make_occluders(&mut root.fork(5), params.occluders, area_radius);
    let per_cam: Vec<detector::CameraDetections> = (0..n_cams)
        .into_par_iter()
        .map(|c| {
            let mut r = root.fork(100 + c as u64);
            detector::detect_camera(
                &mut r,
                &cameras[c],
                &people,
                &occluders,
                starts[c],
                params.frames,
                params.layout,
                &params.noise,
            )
        })
        .collect();
    let (detections, truth) = per_cam.into_iter().map(|d| (d.track, d.truth)).unzip();
    let uniforms = if params.uniforms > 0 { params.uniforms } else { params.people.div_ceil(3).max(1) };
    let looks = render::make_looks(&mut root.fork(4), params.people, params.bystanders, uniforms);
    SynthScene { params: params.clone(), cameras, people, looks, starts, offsets, detections, occluders, truth }
}

/// Shelves (1.8 m wide, 0.5 m deep, 1.8 m high) and pillars (0.5 m square, 2.5 m high), alternately,
/// at random places inside the area.
fn make_occluders(rng: &mut Rng, n: usize, area_radius: f64) -> Vec<Occluder> {
    (0..n)
        .map(|i| {
            let (r, a) = (area_radius * rng.range(0.3, 0.8), rng.range(0.0, std::f64::consts::TAU));
            let half = if i % 2 == 0 {
                nalgebra::Vector3::new(0.9, 0.25, 0.9)
            } else {
                nalgebra::Vector3::new(0.25, 0.25, 1.25)
            };
            Occluder {
                centre: nalgebra::Vector3::new(r * a.cos(), r * a.sin(), 0.0),
                half,
                yaw: rng.range(0.0, std::f64::consts::PI),
            }
        })
        .collect()
}

/// Writes the scene folder: calibration, troupe.toml, pose JSON, gt/.
pub fn write_scene(scene: &SynthScene, dir: &Path) -> std::io::Result<()> {
    let p = &scene.params;
    std::fs::create_dir_all(dir.join("calibration"))?;
    std::fs::create_dir_all(dir.join("gt"))?;
    std::fs::write(dir.join("calibration/Calib_synth.toml"), calib_toml::calibration_toml(&scene.cameras))?;
    let mut cfg = format!(
        "# troupe synth --seed {} --people {} --bystanders {} --cams {} --frames {}\nfps = {:?}\nlayout = \"{}\"\n",
        p.seed,
        p.people,
        p.bystanders,
        p.cameras,
        p.frames,
        scene.fps(0),
        p.layout.name()
    );
    let mixed_fps = (0..scene.cameras.len()).any(|c| scene.fps(c) != scene.fps(0));
    for (c, cam) in scene.cameras.iter().enumerate() {
        if !(mixed_fps || p.moving) {
            break;
        }
        let _ = writeln!(cfg, "\n[cameras.{}]\npose = \"pose/{}_json\"", cam.name, cam.name);
        if mixed_fps {
            let _ = writeln!(cfg, "fps = {:?}", scene.fps(c));
        }
        if let crate::scene::Extrinsics::PerFrame(poses) = &cam.extrinsics {
            let rel = format!("calibration/{}_poses.csv", cam.name);
            std::fs::write(dir.join(&rel), poses_csv::poses_csv(poses))?;
            let _ = writeln!(cfg, "poses = \"{rel}\"");
        }
    }
    std::fs::write(dir.join("troupe.toml"), cfg)?;
    scene.cameras.par_iter().zip(&scene.detections).try_for_each(|(cam, track)| {
        let pd = dir.join(format!("pose/{}_json", cam.name));
        std::fs::create_dir_all(&pd)?;
        for (f, dets) in track.frames.iter().enumerate() {
            std::fs::write(pd.join(openpose::pose_file_name(&cam.name, f)), openpose::frame_json(dets))?;
        }
        Ok::<(), std::io::Error>(())
    })?;
    write_truth(scene, &dir.join("gt"))?;
    if p.render {
        write_videos(scene, &dir.join("videos"))?;
    }
    Ok(())
}

/// Renders every camera to `videos/<cam>.mp4` (cameras in parallel, one encoder thread each so that
/// a seed gives the same bytes).
pub fn write_videos(scene: &SynthScene, dir: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let to_io = |e: crate::io::FormatError| std::io::Error::other(e.to_string());
    (0..scene.cameras.len()).into_par_iter().try_for_each(|c| {
        let cam = &scene.cameras[c];
        let path = dir.join(format!("{}.mp4", cam.name));
        // the camera's recording start as its file's creation time (a fixed, arbitrary day)
        let created = SYNTH_EPOCH + scene.starts[c];
        let mut w =
            crate::io::video_writer::VideoWriter::create(&path, cam.width, cam.height, scene.fps(c), 1, Some(created))
                .map_err(to_io)?;
        let mut rgb = vec![0u8; cam.width as usize * cam.height as usize * 3];
        let still = background(cam, cam.pose(0), scene.params.seed);
        for f in 0..scene.params.frames {
            let moving_bg;
            let bg = if cam.is_moving() {
                moving_bg = background(cam, cam.pose(f), scene.params.seed);
                &moving_bg
            } else {
                &still
            };
            render_frame(scene, c, f, bg, &mut rgb, None);
            w.push_rgb(&rgb).map_err(to_io)?;
        }
        w.finish().map_err(to_io)
    })
}

fn write_truth(scene: &SynthScene, gt: &Path) -> std::io::Result<()> {
    let names: Vec<String> = scene.cameras.iter().map(|c| c.name.clone()).collect();
    std::fs::write(gt.join("identities.csv"), identities_csv(&names, &scene.truth_identities()))?;
    let offsets: serde_json::Map<String, serde_json::Value> =
        names.iter().zip(&scene.offsets).map(|(n, o)| (n.clone(), serde_json::json!(o))).collect();
    std::fs::write(
        gt.join("offsets.json"),
        serde_json::to_string_pretty(&serde_json::json!({ "offsets": offsets }))? + "\n",
    )?;
    let layout = scene.params.layout;
    let joint_names = layout.spec().joints;
    let (lo, hi) = scene.reference_range();
    let mut sk = Vec::new();
    for (pi, person) in scene.people.iter().enumerate() {
        for t in lo..=hi {
            if !person.present(scene.reference_time(t)) {
                continue;
            }
            let j = pose_joints(&person.body, &person.at(scene.reference_time(t))).for_layout(layout);
            for (name, x) in joint_names.iter().zip(j) {
                sk.push(SkeletonRow {
                    person: pi as i64,
                    frame: t,
                    joint: name.to_string(),
                    xyz: [x.x, x.y, x.z],
                    support: None,
                });
            }
        }
    }
    std::fs::write(gt.join("skeletons3d.csv"), skeletons_csv(&sk))?;
    let roles: Vec<serde_json::Value> = scene
        .people
        .iter()
        .enumerate()
        .map(|(i, p)| {
            // absences on the reference timeline (frames), where there are any
            let away: Vec<[f64; 2]> = p
                .away
                .iter()
                .map(|&(a, b)| [(a - scene.starts[0]) * scene.fps(0), (b - scene.starts[0]) * scene.fps(0)])
                .collect();
            serde_json::json!({"person": i, "role": if p.role == Role::Actor { "actor" } else { "bystander" }, "height": p.body.height, "away_frames": away})
        })
        .collect();
    std::fs::write(gt.join("people.json"), serde_json::to_string_pretty(&roles)? + "\n")?;
    let occluders: Vec<serde_json::Value> = scene
        .occluders
        .iter()
        .map(|o| serde_json::json!({"centre": [o.centre.x, o.centre.y, o.centre.z], "half_extents": [o.half.x, o.half.y, o.half.z], "yaw": o.yaw}))
        .collect();
    std::fs::write(gt.join("occluders.json"), serde_json::to_string_pretty(&occluders)? + "\n")
}
