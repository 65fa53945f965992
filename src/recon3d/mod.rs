//! 3D skeletons of every person (paper §5.2): per-frame RANSAC triangulation of each joint over the
//! person's detections in the synced cameras (the paper's baseline, and the initialisation), then the
//! spatiotemporal solve of E_I + E_L + E_S + E_M (`solve`), with the per-person statistics the paper
//! reports: bone-length and left/right symmetry deviation.

pub mod solve;
mod trc;

pub use trc::trc_text;

use crate::geometry::{triangulate_ransac, View};
use crate::io::truth_csv::{IdentityRow, SkeletonRow};
use crate::scene::{Layout, Scene};
use nalgebra::{Vector2, Vector3};
use serde::Serialize;
use std::collections::{BTreeMap, HashMap};

#[derive(Debug, Clone, Serialize)]
pub struct ReconParams {
    /// RANSAC inlier threshold in px at 960 px width.
    pub ransac_px: f64,
    pub min_confidence: f32,
    /// The paper's per-frame baseline instead of the spatiotemporal solve (its Table 7 comparison):
    /// triangulation refined per frame with left/right symmetry, no temporal term.
    pub baseline_only: bool,
    pub solve: solve::SolveParams,
}

impl Default for ReconParams {
    fn default() -> Self {
        ReconParams { ransac_px: 15.0, min_confidence: 0.3, baseline_only: false, solve: solve::SolveParams::default() }
    }
}

/// One person's skeleton over time: reference frame → joints (missing where not triangulated).
pub type Track3d = BTreeMap<i64, Vec<Option<Vector3<f64>>>>;

#[derive(Debug, Clone, Serialize)]
pub struct PersonStats {
    pub person: i64,
    pub frames: usize,
    /// Mean over limbs of the standard deviation of the limb's length over time (m).
    pub bone_length_deviation: f64,
    /// Mean over left/right limb pairs of |left − right| length (m).
    pub symmetry_deviation: f64,
    pub mean_reprojection_px: f64,
}

/// The reference frame a camera frame is paired with: offsets rounded to whole frames (a sub-frame
/// sync estimate pairs each frame with its nearest), and `None` for the frames of a faster camera
/// that fall between reference frames.
pub fn reference_frame(scene: &Scene, cam: usize, frame: usize) -> Option<i64> {
    let off = scene.timeline.offsets[cam]?.round();
    let t = frame as f64 * scene.timeline.reference_fps / scene.timeline.fps[cam] + off;
    ((t - t.round()).abs() <= 0.25).then_some(t.round() as i64)
}

/// Per-frame triangulation of every person with a known offset in ≥ 2 cameras.
pub fn triangulate_people(scene: &Scene, ids: &[IdentityRow], p: &ReconParams) -> BTreeMap<i64, Track3d> {
    let Some(layout) = scene.layout else { return BTreeMap::new() };
    // person → reference frame → [(camera, camera frame, detection)]
    type Seen = BTreeMap<i64, Vec<(usize, usize, usize)>>;
    let mut seen: HashMap<i64, Seen> = HashMap::new();
    for r in ids.iter().filter(|r| r.person >= 0) {
        let Some(t) = reference_frame(scene, r.camera, r.frame) else { continue };
        seen.entry(r.person).or_default().entry(t).or_default().push((r.camera, r.frame, r.detection));
    }
    let mut out = BTreeMap::new();
    for (person, frames) in seen {
        let mut track = Track3d::new();
        for (t, dets) in frames {
            if dets.len() < 2 {
                continue;
            }
            let joints: Vec<Option<Vector3<f64>>> = (0..layout.joint_count())
                .map(|j| {
                    let views: Vec<View> = dets
                        .iter()
                        .filter_map(|&(c, f, d)| {
                            let k = scene.poses[c].at(f).get(d)?.keypoints.get(j)?;
                            (k.visible() && k.c >= p.min_confidence).then(|| View {
                                camera: &scene.cameras[c],
                                pose: scene.cameras[c].pose(f),
                                pixel: Vector2::new(k.x as f64, k.y as f64),
                                weight: k.c as f64,
                            })
                        })
                        .collect();
                    let thr = p.ransac_px * views.first().map_or(960.0, |v| v.camera.width.max(1) as f64) / 960.0;
                    triangulate_ransac(&views, thr).map(|(x, _)| x)
                })
                .collect();
            if joints.iter().any(Option::is_some) {
                track.insert(t, joints);
            }
        }
        if !track.is_empty() {
            out.insert(person, track);
        }
    }
    out
}

/// The rows of `skeletons3d.csv`.
pub fn skeleton_rows(tracks: &BTreeMap<i64, Track3d>, layout: Layout) -> Vec<SkeletonRow> {
    let names = layout.spec().joints;
    let mut rows = Vec::new();
    for (person, track) in tracks {
        for (t, joints) in track {
            for (j, x) in joints.iter().enumerate() {
                if let Some(x) = x {
                    rows.push(SkeletonRow {
                        person: *person,
                        frame: *t,
                        joint: names[j].to_string(),
                        xyz: [x.x, x.y, x.z],
                    });
                }
            }
        }
    }
    rows
}

fn std_dev(v: &[f64]) -> f64 {
    let n = v.len().max(1) as f64;
    let m = v.iter().sum::<f64>() / n;
    (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n).sqrt()
}

/// Bone-length and symmetry deviations (paper Table 7) and the mean reprojection error.
pub fn person_stats(scene: &Scene, ids: &[IdentityRow], person: i64, track: &Track3d, layout: Layout) -> PersonStats {
    let spec = layout.spec();
    let length = |joints: &[Option<Vector3<f64>>], (a, b): (usize, usize)| Some((joints[a]? - joints[b]?).norm());
    let per_limb: Vec<Vec<f64>> =
        spec.limbs.iter().map(|&l| track.values().filter_map(|j| length(j, l)).collect()).collect();
    let devs: Vec<f64> = per_limb.iter().filter(|v| v.len() >= 2).map(|v| std_dev(v)).collect();
    let mut sym = Vec::new();
    for j in track.values() {
        for &(l, r) in &spec.mirror_limbs {
            if let (Some(a), Some(b)) = (length(j, spec.limbs[l]), length(j, spec.limbs[r])) {
                sym.push((a - b).abs());
            }
        }
    }
    let (mut err, mut n) = (0.0, 0usize);
    for r in ids.iter().filter(|r| r.person == person) {
        let Some(t) = reference_frame(scene, r.camera, r.frame) else { continue };
        let (Some(joints), Some(det)) = (track.get(&t), scene.poses[r.camera].at(r.frame).get(r.detection)) else {
            continue;
        };
        for (k, x) in det.keypoints.iter().zip(joints) {
            if let (true, Some(x)) = (k.visible(), x) {
                if let Some(px) = crate::geometry::project(&scene.cameras[r.camera], r.frame, *x) {
                    err += ((px.x - k.x as f64).powi(2) + (px.y - k.y as f64).powi(2)).sqrt();
                    n += 1;
                }
            }
        }
    }
    PersonStats {
        person,
        frames: track.len(),
        bone_length_deviation: devs.iter().sum::<f64>() / devs.len().max(1) as f64,
        symmetry_deviation: sym.iter().sum::<f64>() / sym.len().max(1) as f64,
        mean_reprojection_px: err / n.max(1) as f64,
    }
}

/// The spatiotemporal solve for every person (in parallel) from the per-frame triangulation — or,
/// with `baseline_only`, the per-frame baseline refinement ([`solve::SolveParams::per_frame`]).
pub fn solve_people(
    scene: &Scene,
    ids: &[IdentityRow],
    init: &BTreeMap<i64, Track3d>,
    p: &ReconParams,
) -> BTreeMap<i64, Track3d> {
    use rayon::prelude::*;
    let people: Vec<(&i64, &Track3d)> = init.iter().collect();
    let p = &if p.baseline_only { ReconParams { solve: p.solve.per_frame(), ..p.clone() } } else { p.clone() };
    people
        .par_iter()
        .filter_map(|(person, track)| {
            let (mut prob, seen) = person_problem(scene, ids, **person, track, p)?;
            prob.solve(&p.solve);
            let mut out = prob.track();
            drop_far_joints(&mut out, &prob.observations, &seen);
            Some((**person, out))
        })
        .collect()
}

/// One person's problem: variables from the per-frame track, and every confident keypoint of the
/// person's detections as an observation; beside it the (reference frame, joint) of each observation.
pub fn person_problem<'a>(
    scene: &'a Scene,
    ids: &[IdentityRow],
    person: i64,
    track: &Track3d,
    p: &ReconParams,
) -> Option<(solve::Problem<'a>, Vec<(i64, usize)>)> {
    let layout = scene.layout?;
    let mut prob = solve::Problem::new(layout, track, scene.timeline.reference_fps, p.solve.max_gap);
    let mut seen: Vec<(i64, usize)> = Vec::new();
    for r in ids.iter().filter(|r| r.person == person) {
        let Some(t) = reference_frame(scene, r.camera, r.frame) else { continue };
        let Some(det) = scene.poses[r.camera].at(r.frame).get(r.detection) else { continue };
        for (j, k) in det.keypoints.iter().enumerate() {
            if let (true, Some(&var)) = (k.visible() && k.c >= p.min_confidence, prob.vars.get(&(t, j))) {
                prob.observations.push(solve::Observation {
                    var,
                    camera: &scene.cameras[r.camera],
                    frame: r.frame,
                    pixel: Vector2::new(k.x as f64, k.y as f64),
                    weight: k.c as f64,
                });
                seen.push((t, j));
            }
        }
    }
    Some((prob, seen))
}

/// A solved joint farther than this (px at 960 px width; the median over the detections it came
/// from) is a failed solve — a wrong fragment, a degenerate view pair — and becomes missing rather
/// than an invented point.
pub const FAR_JOINT_PX: f64 = 80.0;

fn drop_far_joints(track: &mut Track3d, obs: &[solve::Observation], seen: &[(i64, usize)]) {
    let mut errors: BTreeMap<(i64, usize), Vec<f64>> = BTreeMap::new();
    for (o, &(t, j)) in obs.iter().zip(seen) {
        let Some(Some(x)) = track.get(&t).map(|v| v[j]) else { continue };
        let scale = o.camera.width.max(1) as f64 / 960.0;
        let e = match crate::geometry::project(o.camera, o.frame, x) {
            Some(px) => (px - o.pixel).norm() / scale,
            None => f64::INFINITY, // behind the camera
        };
        errors.entry((t, j)).or_default().push(e);
    }
    for ((t, j), mut e) in errors {
        e.sort_by(f64::total_cmp);
        if e[e.len() / 2] > FAR_JOINT_PX {
            if let Some(v) = track.get_mut(&t) {
                v[j] = None;
            }
        }
    }
    track.retain(|_, v| v.iter().any(Option::is_some));
}

/// Tracks back from `skeletons3d.csv` rows (joints by name).
pub fn tracks_from_rows(rows: &[SkeletonRow], layout: Layout) -> BTreeMap<i64, Track3d> {
    let mut out: BTreeMap<i64, Track3d> = BTreeMap::new();
    for r in rows {
        if let Some(j) = layout.joint_index(&r.joint) {
            out.entry(r.person).or_default().entry(r.frame).or_insert_with(|| vec![None; layout.joint_count()])[j] =
                Some(Vector3::from(r.xyz));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene_with_truth(people: usize, frames: usize) -> (tempfile::TempDir, Scene, Vec<IdentityRow>) {
        let dir = tempfile::tempdir().unwrap();
        let p = crate::synth::SynthParams { seed: 3, people, bystanders: 0, cameras: 4, frames, ..Default::default() };
        let synth = crate::synth::generate(&p);
        crate::synth::write_scene(&synth, dir.path()).unwrap();
        let mut s = crate::ingest::open_scene(dir.path()).unwrap();
        s.timeline.offsets = synth.offsets.iter().map(|o| Some(*o as f64)).collect();
        let ids = synth.truth_identities();
        (dir, s, ids)
    }

    #[test]
    fn a_solved_joint_far_from_its_detections_becomes_missing() {
        let (_dir, scene, ids) = scene_with_truth(1, 20);
        let p = ReconParams::default();
        let init = triangulate_people(&scene, &ids, &p);
        let (mut prob, seen) = person_problem(&scene, &ids, 0, &init[&0], &p).unwrap();
        prob.solve(&p.solve);
        let mut track = prob.track();
        let before: usize = track.values().map(|v| v.iter().flatten().count()).sum();
        let t5 = *track.keys().nth(5).unwrap();
        // a joint thrown 1 m off (a wrong fragment's solve) and one behind every camera
        track.get_mut(&t5).unwrap()[0] = track[&t5][0].map(|x| x + Vector3::new(1.0, 0.0, 0.0));
        let centre = scene.cameras.iter().map(|c| c.pose(0).centre()).sum::<Vector3<f64>>() / 4.0;
        let far_behind = centre + (centre - scene.cameras[0].pose(0).centre()) * 1e3;
        track.get_mut(&t5).unwrap()[1] = Some(far_behind);
        drop_far_joints(&mut track, &prob.observations, &seen);
        let after: usize = track.values().map(|v| v.iter().flatten().count()).sum();
        assert!(track[&t5][0].is_none() && track[&t5][1].is_none(), "both bad joints dropped");
        assert_eq!(after, before - 2, "every good joint kept");
    }

    #[test]
    fn sub_frame_offsets_pair_with_the_nearest_frame() {
        let dir = tempfile::tempdir().unwrap();
        let p = crate::synth::SynthParams {
            seed: 2,
            people: 2,
            bystanders: 0,
            cameras: 2,
            frames: 10,
            fps: vec![30.0, 60.0],
            ..Default::default()
        };
        crate::synth::write_scene(&crate::synth::generate(&p), dir.path()).unwrap();
        let mut s = crate::ingest::open_scene(dir.path()).unwrap();
        s.timeline.offsets = vec![Some(0.0), Some(2.34)];
        assert_eq!(reference_frame(&s, 0, 5), Some(5));
        // camera 2 runs at 60 fps: its even frames land on reference frames, the odd ones between
        assert_eq!(reference_frame(&s, 1, 4), Some(4));
        assert_eq!(reference_frame(&s, 1, 5), None);
        s.timeline.offsets[1] = None;
        assert_eq!(reference_frame(&s, 1, 4), None);
    }
}
