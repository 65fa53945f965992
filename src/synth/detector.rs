//! 2D detections as a real detector makes them: pixel noise growing with distance, joints missing when
//! another body hides them or they leave the frame, whole people missed, spurious detections,
//! occasional left/right swaps, and the people of a frame in random order (OpenPose gives no ids).

use super::body::{pose_joints, Joints};
use super::motion::Person;
use super::rng::Rng;
use crate::geometry::project_pose;
use crate::scene::{Camera, Detection, Keypoint, Layout, Pose, PoseTrack};
use nalgebra::{Vector2, Vector3};

/// How imperfect the detector is.
#[derive(Debug, Clone)]
pub struct NoiseModel {
    /// Keypoint noise (px at 960 px width) at 0 m, and its growth per metre of depth.
    pub sigma_px: f64,
    pub sigma_per_m: f64,
    /// Chance a visible person is not detected at all.
    pub miss: f64,
    /// Expected spurious detections per frame.
    pub spurious: f64,
    /// Chance a detection has its left and right swapped.
    pub swap: f64,
    /// Chance an occluded joint is still reported (guessed, with low confidence and large error).
    pub hallucinate: f64,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel { sigma_px: 0.8, sigma_per_m: 0.3, miss: 0.02, spurious: 0.03, swap: 0.01, hallucinate: 0.3 }
    }
}

/// A body part as a capsule: the segment between two joints, with a radius (m).
pub const CAPSULES: [(&str, &str, f64); 13] = [
    ("Neck", "MidHip", 0.17),
    ("Neck", "Head", 0.11),
    ("LShoulder", "RShoulder", 0.08),
    ("LHip", "LKnee", 0.075),
    ("LKnee", "LAnkle", 0.06),
    ("RHip", "RKnee", 0.075),
    ("RKnee", "RAnkle", 0.06),
    ("LShoulder", "LElbow", 0.05),
    ("LElbow", "LWrist", 0.045),
    ("RShoulder", "RElbow", 0.05),
    ("RElbow", "RWrist", 0.045),
    ("LAnkle", "LBigToe", 0.045),
    ("RAnkle", "RBigToe", 0.045),
];

/// One projected capsule: image segment, radius in px, and camera depth (m).
#[derive(Debug, Clone, Copy)]
pub struct Capsule2d {
    pub a: Vector2<f64>,
    pub b: Vector2<f64>,
    pub radius: f64,
    pub depth: f64,
    /// Which of `CAPSULES` it is.
    pub part: usize,
}

impl Capsule2d {
    pub fn distance(&self, p: Vector2<f64>) -> f64 {
        let ab = self.b - self.a;
        let t = ((p - self.a).dot(&ab) / ab.norm_squared().max(1e-12)).clamp(0.0, 1.0);
        (self.a + ab * t - p).norm()
    }
}

/// The capsules of one person seen by a camera (those in front of it).
pub fn project_capsules(cam: &Camera, pose: &Pose, joints: &Joints) -> Vec<Capsule2d> {
    let f = cam.k[(0, 0)];
    CAPSULES
        .iter()
        .enumerate()
        .filter_map(|(part, (a, b, r))| {
            let (pa, pb) = (joints.get(a)?, joints.get(b)?);
            let (za, zb) = ((pose.r * pa + pose.t).z, (pose.r * pb + pose.t).z);
            if za < 0.2 || zb < 0.2 {
                return None;
            }
            let depth = 0.5 * (za + zb);
            Some(Capsule2d {
                a: project_pose(cam, pose, pa)?,
                b: project_pose(cam, pose, pb)?,
                radius: f * r / depth,
                depth,
                part,
            })
        })
        .collect()
}

/// One frame's detections and who each one really is (−1 for spurious).
pub struct FrameDetections {
    pub detections: Vec<Detection>,
    pub truth: Vec<i64>,
}

/// Detects the people of one camera frame at world time `t`.
#[allow(clippy::too_many_arguments)]
pub fn detect_frame(
    rng: &mut Rng,
    cam: &Camera,
    pose: &Pose,
    people: &[Person],
    t: f64,
    frame: usize,
    layout: Layout,
    noise: &NoiseModel,
) -> FrameDetections {
    let scale = cam.width as f64 / 960.0;
    let joints: Vec<Joints> = people.iter().map(|p| pose_joints(&p.body, &p.at(t))).collect();
    let capsules: Vec<Vec<Capsule2d>> = joints.iter().map(|j| project_capsules(cam, pose, j)).collect();
    let spec = layout.spec();
    let mut out: Vec<(Detection, i64)> = Vec::new();
    for (pi, j) in joints.iter().enumerate() {
        let pts = j.for_layout(layout);
        let mut kps = Vec::with_capacity(pts.len());
        let mut visible = 0;
        for x in &pts {
            let depth = (pose.r * x + pose.t).z;
            let Some(px) = project_pose(cam, pose, *x).filter(|_| depth > 0.3) else {
                kps.push(Keypoint::default());
                continue;
            };
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < cam.width as f64 && px.y < cam.height as f64;
            let hidden = capsules
                .iter()
                .enumerate()
                .any(|(qi, caps)| qi != pi && caps.iter().any(|c| c.depth < depth - 0.15 && c.distance(px) < c.radius));
            let sigma = (noise.sigma_px + noise.sigma_per_m * depth) * scale;
            if !inside {
                kps.push(Keypoint::default());
            } else if hidden {
                if rng.chance(noise.hallucinate) {
                    let e = Vector2::new(rng.normal(), rng.normal()) * 4.0 * sigma;
                    kps.push(keypoint(px + e, rng.range(0.1, 0.35)));
                } else {
                    kps.push(Keypoint::default());
                }
            } else {
                visible += 1;
                let e = Vector2::new(rng.normal(), rng.normal()) * sigma;
                let c = (0.92 - 0.025 * depth + 0.05 * rng.normal()).clamp(0.3, 1.0);
                kps.push(keypoint(px + e, c));
            }
        }
        // a detector misses people it barely sees, and now and then one it sees well
        if visible < 4 || rng.chance(noise.miss) {
            continue;
        }
        if rng.chance(noise.swap) {
            for &(l, r) in &spec.mirror_joints {
                kps.swap(l, r);
            }
        }
        out.push((Detection { frame, index: 0, keypoints: kps }, pi as i64));
    }
    let mut spurious = 0;
    while rng.chance(noise.spurious / (1.0 + noise.spurious)) && spurious < 3 {
        spurious += 1;
        out.push((spurious_detection(rng, cam, layout, frame), -1));
    }
    rng.shuffle(&mut out);
    let truth = out.iter().map(|(_, p)| *p).collect();
    let detections = out.into_iter().enumerate().map(|(i, (mut d, _))| {
        d.index = i;
        d
    });
    FrameDetections { detections: detections.collect(), truth }
}

fn keypoint(p: Vector2<f64>, c: f64) -> Keypoint {
    Keypoint { x: p.x as f32, y: p.y as f32, c: c as f32 }
}

/// A fragment of a person-shaped thing where there is none: a few joints of an upright template at a
/// random place and size, low confidence.
fn spurious_detection(rng: &mut Rng, cam: &Camera, layout: Layout, frame: usize) -> Detection {
    let body = super::body::Body::random(rng);
    let state = super::body::PoseState {
        x: 0.0,
        y: 0.0,
        heading: rng.range(0.0, std::f64::consts::TAU),
        speed: 0.0,
        phase: 0.0,
    };
    let template = pose_joints(&body, &state).for_layout(layout);
    let size = rng.range(40.0, 160.0) * cam.width as f64 / 960.0;
    let centre = Vector2::new(rng.range(0.05, 0.95) * cam.width as f64, rng.range(0.2, 0.9) * cam.height as f64);
    let keep = rng.range(0.3, 0.7);
    let keypoints = template
        .iter()
        .map(|x: &Vector3<f64>| {
            if rng.chance(keep) {
                let p = centre
                    + Vector2::new(x.y, -(x.z - 0.9)) * (size / body.height)
                    + Vector2::new(rng.normal(), rng.normal()) * 3.0;
                keypoint(p, rng.range(0.1, 0.45))
            } else {
                Keypoint::default()
            }
        })
        .collect();
    Detection { frame, index: 0, keypoints }
}

/// Detections of a whole camera and their truth, frame by frame.
pub struct CameraDetections {
    pub track: PoseTrack,
    pub truth: Vec<Vec<i64>>,
}

pub fn detect_camera(
    rng: &mut Rng,
    cam: &Camera,
    people: &[Person],
    start: f64,
    frames: usize,
    layout: Layout,
    noise: &NoiseModel,
) -> CameraDetections {
    let fps = cam.fps.unwrap_or(30.0);
    let mut track = PoseTrack { frames: Vec::with_capacity(frames) };
    let mut truth = Vec::with_capacity(frames);
    for f in 0..frames {
        let fd = detect_frame(rng, cam, cam.pose(f), people, start + f as f64 / fps, f, layout, noise);
        track.frames.push(fd.detections);
        truth.push(fd.truth);
    }
    CameraDetections { track, truth }
}
