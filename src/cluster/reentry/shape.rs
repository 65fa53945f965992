//! Body shape: bone lengths triangulated frame by frame, and robust estimates of them compared
//! in standard errors.

use super::super::trajectory::{median, Member};
use crate::geometry::{project_pose, triangulate_dlt, View};
use crate::scene::{Layout, Scene};
use nalgebra::{Vector2, Vector3};
use std::collections::{BTreeMap, HashMap};

/// Bones whose lengths make up a body's shape; left and right pooled (swaps do not matter). Only
/// rigid ones: neck to hips shortens as the hips drop in a run or the back bends.
pub(super) const BONES: [&[(&str, &str)]; 6] = [
    &[("LShoulder", "RShoulder")],
    &[("LHip", "RHip")],
    &[("LShoulder", "LElbow"), ("RShoulder", "RElbow")],
    &[("LElbow", "LWrist"), ("RElbow", "RWrist")],
    &[("LHip", "LKnee"), ("RHip", "RKnee")],
    &[("LKnee", "LAnkle"), ("RKnee", "RAnkle")],
];

/// A joint of the layout, or the middle of the hips where the layout has no MidHip.
#[derive(Clone, Copy)]
pub(super) enum Point {
    Joint(usize),
    Middle(usize, usize),
}

pub(super) fn point(layout: Layout, name: &str) -> Option<Point> {
    match (layout.joint_index(name), name) {
        (Some(j), _) => Some(Point::Joint(j)),
        (None, "MidHip") => Some(Point::Middle(layout.joint_index("LHip")?, layout.joint_index("RHip")?)),
        _ => None,
    }
}

/// One estimate per bone.
pub(super) type Shape = Vec<Option<Estimate>>;

/// A robust location and its standard error.
#[derive(Clone, Copy)]
pub(super) struct Estimate {
    pub(super) value: f64,
    pub(super) se: f64,
}

/// Median and its standard error (1.2533 σ/√n, σ from the median absolute deviation) of at least
/// five samples.
pub(super) fn estimate(samples: &[f64]) -> Option<Estimate> {
    if samples.len() < 5 {
        return None;
    }
    let m = median(samples.to_vec());
    let sigma = 1.4826 * median(samples.iter().map(|x| (x - m).abs()).collect());
    Some(Estimate { value: m, se: 1.2533 * sigma.max(1e-4) / (samples.len() as f64).sqrt() })
}

/// How far apart two shapes are in standard errors (`floor²` added per bone: the systematic part
/// the samples do not show): the root mean square over the bones both have, at least three.
pub(super) fn shape_distance(a: &[Option<Estimate>], b: &[Option<Estimate>], floor: &[f64]) -> Option<f64> {
    let z2: Vec<f64> = a
        .iter()
        .zip(b)
        .zip(floor)
        .filter_map(|((x, y), f)| {
            let (x, y) = (x.as_ref()?, y.as_ref()?);
            Some((x.value - y.value).powi(2) / (x.se.powi(2) + y.se.powi(2) + f * f))
        })
        .collect();
    (z2.len() >= 3).then(|| (z2.iter().sum::<f64>() / z2.len() as f64).sqrt())
}

/// Triangulated bone lengths of one cluster, frame by frame (a joint needs two cameras whose rays
/// it reprojects onto within 25 px at 960 wide; a wrongly paired detection does not).
pub(super) fn bone_lengths(scene: &Scene, members: &[Member]) -> Vec<Vec<(i64, f64)>> {
    let Some(layout) = scene.layout else { return vec![Vec::new(); BONES.len()] };
    let mut by_frame: BTreeMap<i64, Vec<Member>> = BTreeMap::new();
    for &(c, f, d) in members {
        if let Some(t) = scene.timeline.reference_frame(c, f as f64) {
            by_frame.entry(t.round() as i64).or_default().push((c, f, d));
        }
    }
    let bones: Vec<Vec<(Point, Point)>> = BONES
        .iter()
        .map(|sides| sides.iter().filter_map(|(a, b)| Some((point(layout, a)?, point(layout, b)?))).collect())
        .collect();
    let mut out = vec![Vec::new(); BONES.len()];
    for (&t, ms) in &by_frame {
        let mut cams: Vec<usize> = ms.iter().map(|m| m.0).collect();
        cams.sort_unstable();
        cams.dedup();
        if cams.len() < 2 {
            continue;
        }
        let mut cache: HashMap<usize, Option<Vector3<f64>>> = HashMap::new();
        let mut joint = |j: usize| -> Option<Vector3<f64>> {
            *cache.entry(j).or_insert_with(|| {
                // one view per camera: its most confident detection of the joint
                let mut best: HashMap<usize, View> = HashMap::new();
                for &(c, f, d) in ms {
                    let Some(k) = scene.poses[c].at(f).get(d).and_then(|det| det.keypoints.get(j)) else {
                        continue;
                    };
                    if !(k.visible() && k.c > 0.3) {
                        continue;
                    }
                    let v = View {
                        camera: &scene.cameras[c],
                        pose: scene.cameras[c].pose(f),
                        pixel: Vector2::new(k.x as f64, k.y as f64),
                        weight: k.c as f64,
                    };
                    if best.get(&c).is_none_or(|b| b.weight < v.weight) {
                        best.insert(c, v);
                    }
                }
                let views: Vec<View> = best.into_values().collect();
                let x = triangulate_dlt(&views)?;
                let ok = views.iter().all(|v| {
                    let tol = 25.0 * v.camera.width as f64 / 960.0;
                    project_pose(v.camera, v.pose, x).is_some_and(|p| (p - v.pixel).norm() < tol)
                });
                ok.then_some(x)
            })
        };
        let mut at = |p: Point| match p {
            Point::Joint(j) => joint(j),
            Point::Middle(a, b) => Some(0.5 * (joint(a)? + joint(b)?)),
        };
        for (k, sides) in bones.iter().enumerate() {
            let ls: Vec<f64> = sides.iter().filter_map(|&(a, b)| Some((at(a)? - at(b)?).norm())).collect();
            if !ls.is_empty() {
                out[k].push((t, ls.iter().sum::<f64>() / ls.len() as f64));
            }
        }
    }
    out
}

/// How much people differ in each bone: the spread of the bodies' estimates beyond their own
/// errors (1.4826 × the median absolute deviation, squared, less the median squared standard
/// error; robust to the few mixed-up clusters among them). None where fewer than five bodies have
/// it: too few to say how people differ.
pub(super) fn population_spread(shapes: &[&Shape]) -> Vec<Option<f64>> {
    (0..BONES.len())
        .map(|k| {
            let est: Vec<Estimate> = shapes.iter().filter_map(|s| s.get(k).copied().flatten()).collect();
            if est.len() < 5 {
                return None;
            }
            let values: Vec<f64> = est.iter().map(|e| e.value).collect();
            let m = median(values.clone());
            let sd = 1.4826 * median(values.iter().map(|v| (v - m).abs()).collect());
            let se2 = median(est.iter().map(|e| e.se * e.se).collect());
            Some((sd * sd - se2).max(0.0).sqrt())
        })
        .collect()
}

/// The body-shape log-likelihood ratio one person : two that the precision of the two shapes
/// allows, under Gaussian bones (per bone, the difference has the variance s² = both standard
/// errors² + `floor`² if one person, s² + 2τ² if two people drawn from a population of spread τ):
/// Σ ½ ln((s² + 2τ²)/s²) − ½ d² (1/s² − 1/(s² + 2τ²)). Two precise shapes can carry a lot of
/// evidence, a shape measured to a few centimetres hardly any — however close its value: the
/// distance in standard errors alone makes a body seen for two seconds agree with everyone, and
/// a 70-detection mixed-up cluster became everybody's runner-up across the gaps. Only bones whose
/// spread is measured count; None with fewer than three.
pub(super) fn precision_llr(
    a: &[Option<Estimate>],
    b: &[Option<Estimate>],
    floor: &[f64],
    spread: &[Option<f64>],
) -> Option<f64> {
    let terms: Vec<f64> = a
        .iter()
        .zip(b)
        .zip(floor.iter().zip(spread))
        .filter_map(|((x, y), (f, t))| {
            let (x, y, t) = (x.as_ref()?, y.as_ref()?, t.as_ref()?);
            let s2 = x.se.powi(2) + y.se.powi(2) + f * f;
            let d2 = (x.value - y.value).powi(2);
            let apart = s2 + 2.0 * t * t;
            Some(0.5 * (apart / s2).ln() - 0.5 * d2 * (1.0 / s2 - 1.0 / apart))
        })
        .collect();
    (terms.len() >= 3).then(|| terms.iter().sum())
}
