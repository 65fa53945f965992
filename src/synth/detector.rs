//! 2D detections as a real detector makes them: pixel noise growing with distance, joints missing when
//! another body or a static occluder hides them or they leave the frame, whole people missed,
//! spurious detections, occasional left/right swaps, and the people of a frame in random order
//! (OpenPose gives no ids). With [`NoiseModel::openpose_studio`] also what real detectors do on a
//! crowded studio (figures in the datasets' `real-detector-errors.md`): joints dropped in runs
//! (wrists and elbows most), low-confidence joints with large errors and a heavy tail, duplicated
//! detections, half skeletons, swaps more frequent from behind, limbs taken from a neighbour.

use super::body::{pose_joints, Joints};
use super::motion::Person;
use super::rng::Rng;
use crate::geometry::project_pose;
use crate::scene::{Camera, Detection, Keypoint, Layout, Pose, PoseTrack};
use nalgebra::{Vector2, Vector3};

/// How imperfect the detector is.
#[derive(Debug, Clone)]
pub struct NoiseModel {
    /// Keypoint noise (px at 960 px width) at 0 m, and its growth per metre of depth…
    pub sigma_px: f64,
    pub sigma_per_m: f64,
    /// …at most this share of the person's height in the image. Noise growing with depth while
    /// the person shrinks made far people's joints err by 10–15 % of their height (a 33-person
    /// area, people 25 m from a camera); a real detector's error follows the person's size — real
    /// OpenPose's median joint error is 0.031 of the person's height (`real-detector-errors.md`),
    /// i.e. σ ≈ 0.026 of it per axis (median of a 2D error = 1.18 σ).
    pub max_sigma_of_height: f64,
    /// Chance a visible person is not detected at all.
    pub miss: f64,
    /// Expected spurious detections per frame.
    pub spurious: f64,
    /// Chance a detection has its left and right swapped.
    pub swap: f64,
    /// Chance an occluded joint is still reported (guessed, with low confidence and large error).
    pub hallucinate: f64,
    /// Scale of the joint dropouts that come in runs (1: the studio's rates — wrists ≈ 25 %,
    /// elbows ≈ 18 %, ankles 7 %, knees 4.5 %, hips and shoulders 3 % of detected people; 0: none).
    pub dropout: f64,
    /// Mean length of a dropout run (s).
    pub dropout_run_s: f64,
    /// Share of visible joints reported with a low confidence (0.05–0.6) and an error growing as it drops.
    pub low_confidence: f64,
    /// Share of visible joints far off (0.1–0.25 of the person's height), at a middling confidence.
    pub outlier: f64,
    /// Chance a detected person is detected twice (a second, partial skeleton).
    pub duplicate: f64,
    /// Chance a detection keeps only its upper or its lower half.
    pub half: f64,
    /// Chance a detection takes an arm or a leg (≥ 2 joints) from a person next to it in the image.
    pub neighbour_limb: f64,
    /// How much more often left and right are swapped when the person faces away than towards the
    /// camera (the rates average to `swap`).
    pub swap_from_behind: f64,
}

impl Default for NoiseModel {
    fn default() -> Self {
        NoiseModel {
            sigma_px: 0.8,
            sigma_per_m: 0.3,
            max_sigma_of_height: 0.026,
            miss: 0.02,
            spurious: 0.03,
            swap: 0.01,
            hallucinate: 0.3,
            dropout: 0.0,
            dropout_run_s: 0.7,
            low_confidence: 0.0,
            outlier: 0.0,
            duplicate: 0.0,
            half: 0.0,
            neighbour_limb: 0.0,
            swap_from_behind: 1.0,
        }
    }
}

impl NoiseModel {
    /// OpenPose BODY_25 on a crowded 5-camera studio (`real-detector-errors.md`): 5 % of people in
    /// view missed, joints dropped in runs, 14 % of joints below confidence 0.6, 1.8 % duplicates,
    /// 1.4 % swaps (4× as often from behind), 0.7 % limbs of a neighbour.
    pub fn openpose_studio() -> NoiseModel {
        NoiseModel {
            miss: 0.05,
            swap: 0.014,
            dropout: 1.0,
            low_confidence: 0.14,
            outlier: 0.01,
            duplicate: 0.018,
            half: 0.02,
            neighbour_limb: 0.007,
            swap_from_behind: 4.0,
            ..NoiseModel::default()
        }
    }

    /// The stationary share of frames in which a joint is dropped (before `dropout` scales it).
    fn dropout_rate(joint: &str) -> f64 {
        let part = joint.trim_start_matches(['L', 'R']);
        match part {
            "Wrist" => 0.25,
            "Elbow" => 0.18,
            "Ankle" | "BigToe" | "SmallToe" | "Heel" => 0.07,
            "Knee" => 0.045,
            "Hip" | "Shoulder" => 0.03,
            _ => 0.02,
        }
    }
}

/// A vertical box that hides what is behind it (a shelf, a pillar): centre on the ground, half
/// extents (m), turned by `yaw` about the vertical.
#[derive(Debug, Clone, Copy)]
pub struct Occluder {
    pub centre: Vector3<f64>,
    pub half: Vector3<f64>,
    pub yaw: f64,
}

impl Occluder {
    /// The ray `origin + t·dir` in the box's slabs: the interval of t inside the box (unbounded
    /// before clipping) and the axis (0, 1, 2, in the box's own frame) of the face it enters by;
    /// `None` when it misses.
    fn slabs(&self, origin: Vector3<f64>, dir: Vector3<f64>) -> Option<(f64, f64, usize)> {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let d0 = origin - self.centre;
        let p = Vector3::new(c * d0.x + s * d0.y, -s * d0.x + c * d0.y, d0.z - self.half.z);
        let d = Vector3::new(c * dir.x + s * dir.y, -s * dir.x + c * dir.y, dir.z);
        let (mut lo, mut hi, mut axis) = (f64::NEG_INFINITY, f64::INFINITY, 0);
        for k in 0..3 {
            if d[k].abs() < 1e-12 {
                if p[k].abs() > self.half[k] {
                    return None;
                }
                continue;
            }
            let (t0, t1) = ((-self.half[k] - p[k]) / d[k], (self.half[k] - p[k]) / d[k]);
            if t0.min(t1) > lo {
                lo = t0.min(t1);
                axis = k;
            }
            hi = hi.min(t0.max(t1));
        }
        (lo <= hi).then_some((lo, hi, axis))
    }

    /// Where a ray `origin + t·dir` (t > 0) enters the box: `t` and the axis of the face it
    /// enters by; `None` when it misses (or starts inside).
    pub fn entry(&self, origin: Vector3<f64>, dir: Vector3<f64>) -> Option<(f64, usize)> {
        self.slabs(origin, dir).filter(|(lo, _, _)| *lo > 0.0).map(|(lo, _, axis)| (lo, axis))
    }

    /// Whether the segment from `a` to `b` passes through the box.
    pub fn blocks(&self, a: Vector3<f64>, b: Vector3<f64>) -> bool {
        self.slabs(a, b - a).is_some_and(|(lo, hi, _)| lo.max(0.0) <= hi.min(1.0))
    }
}

/// What a camera's detector remembers from frame to frame: which joints of whom are in a dropout.
pub struct DetectorState {
    dropped: Vec<Vec<bool>>,
}

impl DetectorState {
    pub fn new(people: usize, layout: Layout) -> DetectorState {
        DetectorState { dropped: vec![vec![false; layout.joint_count()]; people] }
    }

    /// One frame of each joint's two-state chain: runs of mean length `run` frames, dropped for
    /// the joint's share of the frames.
    fn step(&mut self, rng: &mut Rng, layout: Layout, noise: &NoiseModel, run: f64) {
        if noise.dropout <= 0.0 {
            return;
        }
        let names = layout.spec().joints;
        for person in &mut self.dropped {
            for (j, d) in person.iter_mut().enumerate() {
                let r = (noise.dropout * NoiseModel::dropout_rate(names[j])).clamp(0.0, 0.9);
                let off = 1.0 / run.max(1.0);
                let on = off * r / (1.0 - r);
                *d = if *d { !rng.chance(off) } else { rng.chance(on) };
            }
        }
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

/// Whether a joint of person `pi` (world `x`, at `depth` from the camera centred at `centre`, seen
/// at pixel `px`) is hidden by a nearer body or a static occluder.
fn joint_hidden(
    capsules: &[Vec<Capsule2d>],
    occluders: &[Occluder],
    centre: Vector3<f64>,
    pi: usize,
    depth: f64,
    px: Vector2<f64>,
    x: Vector3<f64>,
) -> bool {
    capsules
        .iter()
        .enumerate()
        .any(|(qi, caps)| qi != pi && caps.iter().any(|c| c.depth < depth - 0.15 && c.distance(px) < c.radius))
        || occluders.iter().any(|o| o.blocks(centre, x))
}

/// The truth of "this camera sees person `pi`" at world time `t`: the share of their joints that
/// are in front of the camera, inside the frame and hidden by no nearer body and no occluder (the
/// detector's own test, without its errors). 0 while they are away.
#[allow(clippy::too_many_arguments)]
pub fn visible_share(
    cam: &Camera,
    pose: &Pose,
    people: &[Person],
    occluders: &[Occluder],
    t: f64,
    pi: usize,
    layout: Layout,
) -> f64 {
    if !people[pi].present(t) {
        return 0.0;
    }
    let capsules: Vec<Vec<Capsule2d>> = people
        .iter()
        .map(|p| if p.present(t) { project_capsules(cam, pose, &pose_joints(&p.body, &p.at(t))) } else { Vec::new() })
        .collect();
    let pts = pose_joints(&people[pi].body, &people[pi].at(t)).for_layout(layout);
    let centre = pose.centre();
    let seen = pts
        .iter()
        .filter(|x| {
            let depth = (pose.r * *x + pose.t).z;
            let Some(px) = project_pose(cam, pose, **x).filter(|_| depth > 0.3) else { return false };
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < cam.width as f64 && px.y < cam.height as f64;
            inside && !joint_hidden(&capsules, occluders, centre, pi, depth, px, **x)
        })
        .count();
    seen as f64 / pts.len().max(1) as f64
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
    occluders: &[Occluder],
    t: f64,
    frame: usize,
    layout: Layout,
    noise: &NoiseModel,
    state: &mut DetectorState,
) -> FrameDetections {
    let scale = cam.width as f64 / 960.0;
    let states: Vec<super::body::PoseState> = people.iter().map(|p| p.at(t)).collect();
    let joints: Vec<Joints> = people.iter().zip(&states).map(|(p, s)| pose_joints(&p.body, s)).collect();
    let present: Vec<bool> = people.iter().map(|p| p.present(t)).collect();
    // people away from the area neither show nor hide anyone
    let capsules: Vec<Vec<Capsule2d>> = joints
        .iter()
        .zip(&present)
        .map(|(j, &here)| if here { project_capsules(cam, pose, j) } else { Vec::new() })
        .collect();
    let spec = layout.spec();
    let centre = pose.centre();
    state.step(rng, layout, noise, noise.dropout_run_s * cam.fps.unwrap_or(30.0));
    // each person's true pixels (for the limbs a detection takes from a neighbour)
    let pixels: Vec<Vec<Option<Vector2<f64>>>> = joints
        .iter()
        .zip(&present)
        .map(|(j, &here)| {
            j.for_layout(layout)
                .iter()
                .map(|x| project_pose(cam, pose, *x).filter(|_| here && (pose.r * x + pose.t).z > 0.3))
                .collect()
        })
        .collect();
    let mut out: Vec<(Detection, i64)> = Vec::new();
    for (pi, j) in joints.iter().enumerate() {
        if !present[pi] {
            continue;
        }
        let pts = j.for_layout(layout);
        // the person's height in the image, for errors measured in heights
        let ys: Vec<f64> = pixels[pi].iter().flatten().map(|p| p.y).collect();
        let height_px = ys.iter().copied().fold(f64::MIN, f64::max) - ys.iter().copied().fold(f64::MAX, f64::min);
        let mut kps = Vec::with_capacity(pts.len());
        let mut visible = 0;
        for (ji, x) in pts.iter().enumerate() {
            let depth = (pose.r * x + pose.t).z;
            let Some(px) = project_pose(cam, pose, *x).filter(|_| depth > 0.3) else {
                kps.push(Keypoint::default());
                continue;
            };
            let inside = px.x >= 0.0 && px.y >= 0.0 && px.x < cam.width as f64 && px.y < cam.height as f64;
            let hidden = joint_hidden(&capsules, occluders, centre, pi, depth, px, *x);
            let sigma = ((noise.sigma_px + noise.sigma_per_m * depth) * scale)
                .min(noise.max_sigma_of_height * height_px.max(10.0));
            if !inside {
                kps.push(Keypoint::default());
            } else if hidden {
                if rng.chance(noise.hallucinate) {
                    let e = Vector2::new(rng.normal(), rng.normal()) * 4.0 * sigma;
                    kps.push(keypoint(px + e, rng.range(0.1, 0.35)));
                } else {
                    kps.push(Keypoint::default());
                }
            } else if state.dropped[pi][ji] {
                visible += 1; // seen, but the detector lost it
                kps.push(Keypoint::default());
            } else {
                visible += 1;
                // (no draw when these are off: the scenes of the default model stay as they were)
                let u = if noise.outlier + noise.low_confidence > 0.0 { rng.f64() } else { 1.0 };
                if u < noise.outlier {
                    // far off: a tenth to a quarter of the person's height
                    let a = rng.range(0.0, std::f64::consts::TAU);
                    let e = Vector2::new(a.cos(), a.sin()) * rng.range(0.1, 0.25) * height_px.max(10.0);
                    kps.push(keypoint(px + e, rng.range(0.1, 0.5)));
                } else if u < noise.outlier + noise.low_confidence {
                    // low confidence, error growing as it drops (2.5× the base at 0.05)
                    let c = rng.range(0.05, 0.6);
                    let grow = 1.0 + 2.7 * (0.6 - c) / 0.55;
                    let e = Vector2::new(rng.normal(), rng.normal()) * sigma * grow;
                    kps.push(keypoint(px + e, c));
                } else {
                    let e = Vector2::new(rng.normal(), rng.normal()) * sigma;
                    let c = (0.92 - 0.025 * depth + 0.05 * rng.normal()).clamp(0.3, 1.0);
                    kps.push(keypoint(px + e, c));
                }
            }
        }
        // a detector misses people it barely sees, and now and then one it sees well
        if visible < 4 || rng.chance(noise.miss) {
            continue;
        }
        // swaps: more often from behind, where the two sides look alike
        let facing = {
            let s = &states[pi];
            let to_cam = Vector2::new(centre.x - s.x, centre.y - s.y);
            Vector2::new(s.heading.cos(), s.heading.sin()).dot(&to_cam) > 0.0
        };
        let k = noise.swap_from_behind.max(1e-9);
        let swap = noise.swap * 2.0 * if facing { 1.0 / (1.0 + k) } else { k / (1.0 + k) };
        if rng.chance(swap) {
            for &(l, r) in &spec.mirror_joints {
                kps.swap(l, r);
            }
        }
        if noise.half > 0.0 && rng.chance(noise.half) {
            let upper = rng.chance(0.5);
            for (ji, k) in kps.iter_mut().enumerate() {
                let low = pts[ji].z < 0.55 * j.get("Neck").map_or(1.4, |n| n.z);
                if low == upper {
                    *k = Keypoint::default();
                }
            }
        }
        if noise.neighbour_limb > 0.0 && rng.chance(noise.neighbour_limb) {
            take_neighbour_limb(rng, &mut kps, pi, &pixels, layout, height_px);
        }
        let dup = (noise.duplicate > 0.0 && rng.chance(noise.duplicate)).then(|| {
            // a second, partial skeleton of the same person, a little off
            let shift = Vector2::new(rng.normal(), rng.normal()) * 0.03 * height_px.max(10.0);
            let keypoints: Vec<Keypoint> = kps
                .iter()
                .map(|k| {
                    if k.visible() && rng.chance(0.6) {
                        keypoint(Vector2::new(k.x as f64, k.y as f64) + shift, k.c as f64 * rng.range(0.4, 0.8))
                    } else {
                        Keypoint::default()
                    }
                })
                .collect();
            Detection { frame, index: 0, keypoints }
        });
        out.push((Detection { frame, index: 0, keypoints: kps }, pi as i64));
        if let Some(d) = dup.filter(|d| d.keypoints.iter().filter(|k| k.visible()).count() >= 4) {
            out.push((d, pi as i64));
        }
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

/// Replaces an arm or a leg (its two or three outer joints) by the same limb of the nearest other
/// person in the image, when one is within a body height.
fn take_neighbour_limb(
    rng: &mut Rng,
    kps: &mut [Keypoint],
    me: usize,
    pixels: &[Vec<Option<Vector2<f64>>>],
    layout: Layout,
    height_px: f64,
) {
    let mean = |v: &[Option<Vector2<f64>>]| {
        let p: Vec<Vector2<f64>> = v.iter().flatten().copied().collect();
        (!p.is_empty()).then(|| p.iter().sum::<Vector2<f64>>() / p.len() as f64)
    };
    let Some(c) = mean(&pixels[me]) else { return };
    let Some((other, d)) = pixels
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != me)
        .filter_map(|(i, v)| Some((i, (mean(v)? - c).norm())))
        .min_by(|a, b| a.1.total_cmp(&b.1))
    else {
        return;
    };
    if d > height_px.max(10.0) {
        return;
    }
    let limbs: [&[&str]; 4] =
        [&["RElbow", "RWrist"], &["LElbow", "LWrist"], &["RKnee", "RAnkle"], &["LKnee", "LAnkle"]];
    let limb = limbs[rng.below(limbs.len())];
    for name in limb {
        if let Some(j) = layout.joint_index(name) {
            if let Some(p) = pixels[other].get(j).copied().flatten() {
                kps[j] = keypoint(p + Vector2::new(rng.normal(), rng.normal()) * 2.0, rng.range(0.3, 0.8));
            }
        }
    }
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

#[allow(clippy::too_many_arguments)]
pub fn detect_camera(
    rng: &mut Rng,
    cam: &Camera,
    people: &[Person],
    occluders: &[Occluder],
    start: f64,
    frames: usize,
    layout: Layout,
    noise: &NoiseModel,
) -> CameraDetections {
    let fps = cam.fps.unwrap_or(30.0);
    let mut track = PoseTrack { frames: Vec::with_capacity(frames) };
    let mut truth = Vec::with_capacity(frames);
    let mut state = DetectorState::new(people.len(), layout);
    for f in 0..frames {
        let fd = detect_frame(
            rng,
            cam,
            cam.pose(f),
            people,
            occluders,
            start + f as f64 / fps,
            f,
            layout,
            noise,
            &mut state,
        );
        track.frames.push(fd.detections);
        truth.push(fd.truth);
    }
    CameraDetections { track, truth }
}
