//! What the 3D viewport draws, built on the CPU: every person's skeleton at a frame as instanced
//! bones (cylinders) and joints (spheres) in their colour, the ground grid, camera frusta and the
//! paths of moving cameras as lines, and the orbit camera. The GUI uploads these once per frame and
//! draws them with instanced draws (shaders/mesh.wgsl, shaders/lines.wgsl); the counts here are
//! what it renders.

pub mod meshes;
mod orbit;

pub use orbit::Orbit;

use crate::io::truth_csv::SkeletonRow;
use crate::scene::{Layout, Scene};
use glam::{Mat4, Quat, Vec3};
use std::collections::BTreeMap;

/// One instance of a unit mesh: model matrix (column-major) and colour (linear RGBA).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Instance {
    pub model: [[f32; 4]; 4],
    pub colour: [f32; 4],
}

/// A line vertex: position and colour.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LineVertex {
    pub pos: [f32; 3],
    pub colour: [f32; 4],
}

/// One person's joints at one frame, in layout order (None: not reconstructed).
pub type Posed = (i64, Vec<Option<Vec3>>);

/// The 3D skeletons of `skeletons3d.csv`, by reference frame.
#[derive(Debug, Clone, Default)]
pub struct Skeletons {
    pub frames: BTreeMap<i64, Vec<Posed>>,
    /// (frame, person) → per joint: placed with a confidence under [`UNSURE_BELOW`].
    pub unsure: BTreeMap<(i64, i64), Vec<bool>>,
}

/// A joint is drawn as unsure below this confidence: on a synthetic matrix the joints at ≥ 0.5
/// were within 5 cm of the truth 97–99 % of the time, those under it 38–61 % (BENCHMARKS.md, "What
/// the confidence column means") — mostly joints the priors placed where one view or none saw them.
pub const UNSURE_BELOW: f64 = 0.5;

/// Unsure joints, and bones with an unsure end, are drawn in the person's colour this much darker.
pub const UNSURE_SHADE: f32 = 0.35;

impl Skeletons {
    pub fn from_rows(rows: &[SkeletonRow], layout: Layout) -> Skeletons {
        let mut frames: BTreeMap<i64, BTreeMap<i64, Vec<Option<Vec3>>>> = BTreeMap::new();
        let mut unsure: BTreeMap<(i64, i64), Vec<bool>> = BTreeMap::new();
        let n = layout.joint_count();
        for r in rows {
            let Some(j) = layout.joint_index(&r.joint) else { continue };
            let joints = frames.entry(r.frame).or_default().entry(r.person).or_insert_with(|| vec![None; n]);
            joints[j] = Some(Vec3::new(r.xyz[0] as f32, r.xyz[1] as f32, r.xyz[2] as f32));
            if r.support.is_some_and(|(_, c)| c < UNSURE_BELOW) {
                unsure.entry((r.frame, r.person)).or_insert_with(|| vec![false; n])[j] = true;
            }
        }
        let frames = frames.into_iter().map(|(f, people)| (f, people.into_iter().collect())).collect();
        Skeletons { frames, unsure }
    }

    /// Whether `person`'s joint `j` at reference frame `t` was placed with a low confidence.
    pub fn is_unsure(&self, t: f64, person: i64, j: usize) -> bool {
        self.unsure.get(&(t.round() as i64, person)).is_some_and(|u| u.get(j).copied().unwrap_or(false))
    }

    /// The skeletons at reference frame `t` (the nearest frame within 1).
    pub fn at(&self, t: f64) -> &[Posed] {
        let f = t.round() as i64;
        self.frames.get(&f).map(Vec::as_slice).unwrap_or(&[])
    }

    /// Every joint position over all frames (for frame-all).
    pub fn bounds(&self) -> Option<(Vec3, Vec3)> {
        let mut it = self.frames.values().flatten().flat_map(|(_, j)| j.iter().flatten());
        let first = *it.next()?;
        Some(it.fold((first, first), |(lo, hi), p| (lo.min(*p), hi.max(*p))))
    }

    /// The person's mean joint position at `t`.
    pub fn centre_of(&self, t: f64, person: i64) -> Option<Vec3> {
        let (_, joints) = self.at(t).iter().find(|(p, _)| *p == person)?;
        let pts: Vec<Vec3> = joints.iter().flatten().copied().collect();
        (!pts.is_empty()).then(|| pts.iter().copied().sum::<Vec3>() / pts.len() as f32)
    }
}

/// Each person's trajectory over the `window` frames up to `t` (the mean of their joints), as line
/// segments in their colour.
pub fn trail_lines(skeletons: &Skeletons, t: f64, window: i64, colour: &dyn Fn(i64) -> [f32; 4]) -> Vec<LineVertex> {
    let end = t.round() as i64;
    let mut paths: BTreeMap<i64, Vec<Vec3>> = BTreeMap::new();
    for (_, people) in skeletons.frames.range(end - window..=end) {
        for (person, joints) in people {
            let pts: Vec<Vec3> = joints.iter().flatten().copied().collect();
            if !pts.is_empty() {
                let c = pts.iter().copied().sum::<Vec3>() / pts.len() as f32;
                paths.entry(*person).or_default().push(Vec3::new(c.x, c.y, 0.02));
            }
        }
    }
    let mut v = Vec::new();
    for (person, path) in paths {
        let c = colour(person);
        for w in path.windows(2) {
            v.push(LineVertex { pos: w[0].to_array(), colour: c });
            v.push(LineVertex { pos: w[1].to_array(), colour: c });
        }
    }
    v
}

/// Bone radius and joint radius, metres.
pub const BONE_RADIUS: f32 = 0.025;
pub const JOINT_RADIUS: f32 = 0.04;

/// Bones and joints of the skeletons at `t`. `colour(person)` gives linear RGBA; `highlight` people
/// are drawn thicker; joints `unsure(person, joint)` says the reconstruction was unsure of, and the
/// bones touching them, darker ([`UNSURE_SHADE`]).
pub fn skeleton_instances(
    skeletons: &[Posed],
    layout: Layout,
    colour: &dyn Fn(i64) -> [f32; 4],
    highlight: &[i64],
    unsure: &dyn Fn(i64, usize) -> bool,
) -> (Vec<Instance>, Vec<Instance>) {
    let mut bones = Vec::new();
    let mut joints = Vec::new();
    for (person, js) in skeletons {
        let c = colour(*person);
        let dark = [c[0] * UNSURE_SHADE, c[1] * UNSURE_SHADE, c[2] * UNSURE_SHADE, c[3]];
        let shade = |doubtful: bool| if doubtful { dark } else { c };
        let s = if highlight.contains(person) { 1.6 } else { 1.0 };
        for &(a, b) in &layout.spec().limbs {
            let (Some(pa), Some(pb)) = (js.get(a).copied().flatten(), js.get(b).copied().flatten()) else { continue };
            if let Some(m) = bone_matrix(pa, pb, BONE_RADIUS * s) {
                let colour = shade(unsure(*person, a) || unsure(*person, b));
                bones.push(Instance { model: m.to_cols_array_2d(), colour });
            }
        }
        for (j, p) in js.iter().enumerate().filter_map(|(j, p)| Some((j, (*p)?))) {
            let m = Mat4::from_scale_rotation_translation(Vec3::splat(JOINT_RADIUS * s), Quat::IDENTITY, p);
            joints.push(Instance { model: m.to_cols_array_2d(), colour: shade(unsure(*person, j)) });
        }
    }
    (bones, joints)
}

/// The unit cylinder (radius 1, z from 0 to 1) stretched from `a` to `b`.
fn bone_matrix(a: Vec3, b: Vec3, radius: f32) -> Option<Mat4> {
    let d = b - a;
    let len = d.length();
    if !len.is_finite() || len < 1e-6 {
        return None;
    }
    let rot = Quat::from_rotation_arc(Vec3::Z, d / len);
    Some(Mat4::from_scale_rotation_translation(Vec3::new(radius, radius, len), rot, a))
}

/// The ground grid (z = 0, 1 m cells over `half` metres around the origin), each camera's frustum
/// (apex at its centre, the image corners at `depth` metres) and, for moving cameras, their path.
pub fn scene_lines(scene: &Scene, half: f32, depth: f32, camera_colour: &dyn Fn(usize) -> [f32; 4]) -> Vec<LineVertex> {
    let mut v = Vec::new();
    let grey = [0.35, 0.35, 0.38, 1.0];
    let n = half.ceil() as i32;
    for i in -n..=n {
        let x = i as f32;
        let c = if i == 0 { [0.55, 0.55, 0.6, 1.0] } else { grey };
        v.push(LineVertex { pos: [x, -half, 0.0], colour: c });
        v.push(LineVertex { pos: [x, half, 0.0], colour: c });
        v.push(LineVertex { pos: [-half, x, 0.0], colour: c });
        v.push(LineVertex { pos: [half, x, 0.0], colour: c });
    }
    for (ci, cam) in scene.cameras.iter().enumerate().filter(|(_, c)| c.calibrated) {
        let colour = camera_colour(ci);
        let pose = cam.pose(0);
        let to_world = |x: nalgebra::Vector3<f64>| {
            let w = pose.r.transpose() * (x - pose.t);
            Vec3::new(w.x as f32, w.y as f32, w.z as f32)
        };
        let kinv = cam.k.try_inverse().unwrap_or_else(nalgebra::Matrix3::identity);
        let apex = to_world(nalgebra::Vector3::zeros());
        let corners: Vec<Vec3> =
            [(0.0, 0.0), (cam.width as f64, 0.0), (cam.width as f64, cam.height as f64), (0.0, cam.height as f64)]
                .iter()
                .map(|&(u, w)| {
                    let ray = kinv * nalgebra::Vector3::new(u, w, 1.0);
                    to_world(ray / ray.z * depth as f64)
                })
                .collect();
        for k in 0..4 {
            for (a, b) in [(apex, corners[k]), (corners[k], corners[(k + 1) % 4])] {
                v.push(LineVertex { pos: a.to_array(), colour });
                v.push(LineVertex { pos: b.to_array(), colour });
            }
        }
        if let crate::scene::Extrinsics::PerFrame(poses) = &cam.extrinsics {
            let centres: Vec<Vec3> = poses
                .iter()
                .map(|p| {
                    let c = p.centre();
                    Vec3::new(c.x as f32, c.y as f32, c.z as f32)
                })
                .collect();
            for w in centres.windows(2) {
                v.push(LineVertex { pos: w[0].to_array(), colour });
                v.push(LineVertex { pos: w[1].to_array(), colour });
            }
        }
    }
    v
}

/// The person whose joint projects nearest to `pixel` (within `radius` px) under `view_proj`
/// onto a viewport of `size` pixels.
pub fn pick_person(skeletons: &[Posed], view_proj: Mat4, size: [f32; 2], pixel: [f32; 2], radius: f32) -> Option<i64> {
    let mut best: Option<(i64, f32)> = None;
    for (person, js) in skeletons {
        for p in js.iter().flatten() {
            let clip = view_proj * p.extend(1.0);
            if clip.w <= 0.0 {
                continue;
            }
            let ndc = clip.truncate() / clip.w;
            let sx = (ndc.x + 1.0) / 2.0 * size[0];
            let sy = (1.0 - ndc.y) / 2.0 * size[1];
            let d = ((sx - pixel[0]).powi(2) + (sy - pixel[1]).powi(2)).sqrt();
            if d < radius && best.is_none_or(|b| d < b.1) {
                best = Some((*person, d));
            }
        }
    }
    best.map(|b| b.0)
}

#[cfg(test)]
mod tests;
