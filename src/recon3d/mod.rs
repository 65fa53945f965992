//! 3D skeletons of every person (paper §5.2): per-frame RANSAC triangulation of each joint over the
//! person's detections in the synced cameras (the paper's baseline, and the initialisation), then the
//! spatiotemporal solve of E_I + E_L + E_S + E_M (`solve`), with the per-person statistics the paper
//! reports: bone-length and left/right symmetry deviation.

pub mod bvh;
pub mod fill;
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
    /// The median over every keypoint of the person's detections (robust to the outliers that the
    /// solve rejected, which the mean includes).
    pub median_reprojection_px: f64,
}

/// The reference frame a camera frame is paired with: offsets rounded to whole frames (a sub-frame
/// sync estimate pairs each frame with its nearest), and `None` for the frames of a faster camera
/// that fall between reference frames.
pub fn reference_frame(scene: &Scene, cam: usize, frame: usize) -> Option<i64> {
    let off = scene.timeline.offsets[cam]?.round();
    let t = frame as f64 * scene.timeline.reference_fps / scene.timeline.fps[cam] + off;
    ((t - t.round()).abs() <= 0.25).then_some(t.round() as i64)
}

/// Each person's presence: the (person, reference frame) pairs where they have a detection in a
/// synced camera, sorted and distinct.
pub fn presence(scene: &Scene, ids: &[IdentityRow]) -> Vec<(i64, i64)> {
    let mut v: Vec<(i64, i64)> = ids
        .iter()
        .filter(|r| r.person >= 0)
        .filter_map(|r| Some((r.person, reference_frame(scene, r.camera, r.frame)?)))
        .collect();
    v.sort_unstable();
    v.dedup();
    v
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
    // people in parallel: each one's frames are independent RANSAC triangulations
    use rayon::prelude::*;
    let seen: Vec<(i64, Seen)> = seen.into_iter().collect();
    seen.into_par_iter()
        .filter_map(|(person, frames)| {
            let track = triangulate_person(scene, layout, &frames, p);
            (!track.is_empty()).then_some((person, track))
        })
        .collect()
}

/// The people of `ids` that got no skeleton, each with why: one camera saw them (no depth), or
/// fewer than two of the cameras that saw them are synchronised and calibrated, or no two of those
/// saw them at the same moment.
pub fn without_skeletons<T>(scene: &Scene, ids: &[IdentityRow], solved: &BTreeMap<i64, T>) -> Vec<(i64, String)> {
    let mut cams: BTreeMap<i64, std::collections::BTreeSet<usize>> = BTreeMap::new();
    for r in ids.iter().filter(|r| r.person >= 0 && !solved.contains_key(&r.person)) {
        cams.entry(r.person).or_default().insert(r.camera);
    }
    let name = |c: usize| scene.cameras[c].name.as_str();
    cams.into_iter()
        .map(|(person, seen)| {
            let usable: Vec<usize> = seen
                .iter()
                .copied()
                .filter(|&c| scene.cameras[c].calibrated && scene.timeline.offsets[c].is_some())
                .collect();
            let why = if seen.len() == 1 {
                format!("seen by one camera only ({}), no depth", name(*seen.first().expect("one")))
            } else if usable.len() < 2 {
                let names: Vec<&str> = seen.iter().map(|&c| name(c)).collect();
                format!("seen by {}, fewer than two of them synchronised and calibrated", names.join(", "))
            } else {
                "never seen by two synchronised cameras at the same moment".to_string()
            };
            (person, why)
        })
        .collect()
}

/// One person's per-frame triangulation from their detections (reference frame → [(camera, camera
/// frame, detection)]): the frames that two cameras see, each joint by RANSAC over its views.
fn triangulate_person(
    scene: &Scene,
    layout: Layout,
    frames: &BTreeMap<i64, Vec<(usize, usize, usize)>>,
    p: &ReconParams,
) -> Track3d {
    let mut track = Track3d::new();
    for (&t, dets) in frames {
        let mut cams: Vec<usize> = dets.iter().map(|d| d.0).collect();
        cams.sort_unstable();
        cams.dedup();
        if cams.len() < 2 {
            continue; // one camera (twice, if its detector duplicated the person) gives no depth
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
    track
}

/// The rows of `skeletons3d.csv` (with each joint's support).
pub fn skeleton_rows(skeletons: &BTreeMap<i64, Skeleton>, layout: Layout) -> Vec<SkeletonRow> {
    let names = layout.spec().joints;
    let mut rows = Vec::new();
    for (person, s) in skeletons {
        for (t, joints) in &s.track {
            for (j, x) in joints.iter().enumerate() {
                if let Some(x) = x {
                    let support = s.support.get(t).and_then(|v| v[j]).map(|s| (s.views, s.confidence));
                    rows.push(SkeletonRow {
                        person: *person,
                        frame: *t,
                        joint: names[j].to_string(),
                        xyz: [x.x, x.y, x.z],
                        support,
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
    let mut errors = Vec::new();
    for r in ids.iter().filter(|r| r.person == person) {
        let Some(t) = reference_frame(scene, r.camera, r.frame) else { continue };
        let (Some(joints), Some(det)) = (track.get(&t), scene.poses[r.camera].at(r.frame).get(r.detection)) else {
            continue;
        };
        for (k, x) in det.keypoints.iter().zip(joints) {
            if let (true, Some(x)) = (k.visible(), x) {
                if let Some(px) = crate::geometry::project(&scene.cameras[r.camera], r.frame, *x) {
                    errors.push(((px.x - k.x as f64).powi(2) + (px.y - k.y as f64).powi(2)).sqrt());
                }
            }
        }
    }
    PersonStats {
        person,
        frames: track.len(),
        bone_length_deviation: devs.iter().sum::<f64>() / devs.len().max(1) as f64,
        symmetry_deviation: sym.iter().sum::<f64>() / sym.len().max(1) as f64,
        mean_reprojection_px: errors.iter().sum::<f64>() / errors.len().max(1) as f64,
        median_reprojection_px: {
            errors.sort_by(f64::total_cmp);
            errors.get(errors.len() / 2).copied().unwrap_or(0.0)
        },
    }
}

/// The spatiotemporal solve for every person (in parallel) from the per-frame triangulation — or,
/// with `baseline_only`, the per-frame baseline refinement ([`solve::SolveParams::per_frame`]).
/// Complete (the default): every joint of every frame of each person's presence; observations the
/// solve cannot explain are removed and their joints re-solved from the priors. The baseline drops
/// such joints instead. Long presences are solved in overlapping windows (`SolveParams::window_s`).
pub fn solve_people(
    scene: &Scene,
    ids: &[IdentityRow],
    init: &BTreeMap<i64, Track3d>,
    p: &ReconParams,
) -> BTreeMap<i64, Skeleton> {
    solve_people_with(scene, ids, init, p, &crate::job::Job::default()).expect("a job nobody can cancel")
}

/// [`solve_people`] reporting each solved window to `job` and stopping between windows when it is
/// cancelled.
pub fn solve_people_with(
    scene: &Scene,
    ids: &[IdentityRow],
    init: &BTreeMap<i64, Track3d>,
    p: &ReconParams,
    job: &crate::job::Job,
) -> Result<BTreeMap<i64, Skeleton>, crate::job::Cancelled> {
    use rayon::prelude::*;
    let fps = scene.timeline.reference_fps;
    // each person's detections by reference frame, sorted, found once for all their windows
    let mut mine: HashMap<i64, Vec<(i64, &IdentityRow)>> = HashMap::new();
    for r in ids.iter().filter(|r| init.contains_key(&r.person)) {
        if let Some(t) = reference_frame(scene, r.camera, r.frame) {
            mine.entry(r.person).or_default().push((t, r));
        }
    }
    for v in mine.values_mut() {
        v.sort_by_key(|(t, r)| (*t, r.camera, r.frame, r.detection));
    }
    let p = &if p.baseline_only { ReconParams { solve: p.solve.per_frame(), ..p.clone() } } else { p.clone() };
    let (len, overlap) = ((p.solve.window_s * fps).round() as i64, (p.solve.overlap_s * fps).round() as i64);
    // the work: (person, window) — windows of different people and of one person are independent
    let jobs: Vec<(i64, Window)> = init
        .keys()
        .filter_map(|person| {
            let v = mine.get(person)?;
            let (first, last) = (v.first()?.0, v.last()?.0);
            Some(windows(first, last, len, overlap).into_iter().map(move |w| (*person, w)))
        })
        .flatten()
        .collect();
    // as many jobs as threads: one per thread, each factorisation sequential (nesting them
    // measured ~7 % slower on 4 people over 2 threads)
    let inner = if jobs.len() >= rayon::current_num_threads() { faer::Par::Seq } else { faer::Par::rayon(0) };
    let done = std::sync::atomic::AtomicUsize::new(0);
    let solved: Vec<Option<(i64, Window, Skeleton)>> = jobs
        .par_iter()
        .map(|&(person, (lo, hi))| {
            job.check()?;
            let v = &mine[&person];
            let rows = &v[v.partition_point(|(t, _)| *t < lo)..v.partition_point(|(t, _)| *t <= hi)];
            let part: Track3d = init[&person].range(lo..=hi).map(|(t, x)| (*t, x.clone())).collect();
            let skeleton = solve_window(scene, rows, person, &part, p, inner, fps);
            let n = done.fetch_add(1, std::sync::atomic::Ordering::Relaxed) + 1;
            job.progress(n as f64 / jobs.len() as f64, "spatiotemporal solve");
            Ok(skeleton.map(|s| (person, (lo, hi), s)))
        })
        .collect::<Result<_, crate::job::Cancelled>>()?;
    let mut by_person: BTreeMap<i64, Vec<(Window, Skeleton)>> = BTreeMap::new();
    for (person, w, s) in solved.into_iter().flatten() {
        by_person.entry(person).or_default().push((w, s));
    }
    Ok(by_person
        .into_iter()
        .filter_map(|(person, parts)| {
            let s = stitch(parts);
            (!s.track.is_empty()).then_some((person, s))
        })
        .collect())
}

/// A window of a presence: first and last reference frame, inclusive.
type Window = (i64, i64);

/// The windows (first, last frame, inclusive) that cover `first..=last`: one when it is no longer
/// than `len`, else as few as cover it with consecutive ones sharing `overlap` frames, all of one
/// length (no short last window with too little to measure the limbs by).
fn windows(first: i64, last: i64, len: i64, overlap: i64) -> Vec<Window> {
    let span = last - first + 1;
    let overlap = overlap.max(0);
    if span <= len || len <= overlap {
        return vec![(first, last)];
    }
    let n = (span - overlap + (len - overlap) - 1) / (len - overlap);
    // n windows of length w with n − 1 overlaps cover n·w − (n − 1)·overlap ≥ span
    let w = (span + (n - 1) * overlap + n - 1) / n;
    (0..n)
        .map(|k| {
            let lo = first + k * (w - overlap);
            (lo, (lo + w - 1).min(last))
        })
        .collect()
}

/// One window of one person's presence solved: `rows` are their detections in it (reference frame,
/// row), `track` the per-frame triangulation there.
fn solve_window(
    scene: &Scene,
    rows: &[(i64, &IdentityRow)],
    person: i64,
    track: &Track3d,
    p: &ReconParams,
    parallelism: faer::Par,
    fps: f64,
) -> Option<Skeleton> {
    let t0 = std::time::Instant::now();
    let (mut prob, mut seen) = window_problem(scene, rows, track, p)?;
    prob.parallelism = parallelism;
    let t1 = t0.elapsed().as_secs_f64();
    let first = prob.solve(&p.solve).len() - 1;
    let t2 = t0.elapsed().as_secs_f64();
    let inlier = p.ransac_px;
    let skeleton = if p.solve.complete {
        let removed = reject_far_observations(&mut prob, &mut seen);
        let second = if removed > 0 { prob.solve(&p.solve).len() - 1 } else { 0 };
        if std::env::var_os("TROUPE_DEBUG").is_some() {
            eprintln!(
                "person {person}: {} joints, {} observations; setup {t1:.3} s, {first} steps {:.3} s, {removed} removed, {second} steps {:.3} s",
                prob.x.len(),
                prob.observations.len(),
                t2 - t1,
                t0.elapsed().as_secs_f64() - t2
            );
        }
        joint_support(&prob, &seen, inlier, fps)
    } else {
        let mut s = joint_support(&prob, &seen, inlier, fps);
        drop_far_joints(&mut s.track, &prob.observations, &seen);
        s.support.retain(|t, _| s.track.contains_key(t));
        for (t, v) in s.support.iter_mut() {
            for (j, x) in v.iter_mut().enumerate() {
                if s.track[t][j].is_none() {
                    *x = None;
                }
            }
        }
        s
    };
    (!skeleton.track.is_empty()).then_some(skeleton)
}

/// One person's skeleton from the solutions of their windows (sorted, consecutive ones sharing
/// frames): where two overlap, each joint cross-faded linearly from the earlier to the later
/// (no step at the seam), its support from the nearer; the limb lengths are the windows' mean
/// weighted by their frames.
fn stitch(mut parts: Vec<(Window, Skeleton)>) -> Skeleton {
    if parts.len() == 1 {
        return parts.pop().expect("one").1;
    }
    parts.sort_by_key(|(w, _)| *w);
    let mut out = Skeleton::default();
    let frames: f64 = parts.iter().map(|(_, s)| s.track.len() as f64).sum();
    let nl = parts.iter().map(|(_, s)| s.lengths.len()).max().unwrap_or(0);
    out.lengths = (0..nl)
        .map(|q| {
            parts.iter().map(|(_, s)| s.lengths.get(q).copied().unwrap_or(0.0) * s.track.len() as f64).sum::<f64>()
                / frames.max(1.0)
        })
        .collect();
    for (k, (_, s)) in parts.iter().enumerate() {
        // the shared frames with the next window, if any
        let next = parts.get(k + 1).map(|((lo, _), n)| (*lo, n));
        let prev = k.checked_sub(1).map(|i| &parts[i].1);
        for (&t, joints) in &s.track {
            if prev.is_some_and(|p| p.track.contains_key(&t)) {
                continue; // the earlier window wrote this frame (and blended it)
            }
            let support = s.support.get(&t).cloned().unwrap_or_else(|| vec![None; joints.len()]);
            let later =
                next.filter(|(lo, _)| t >= *lo).and_then(|(lo, n)| Some((lo, n.track.get(&t)?, n.support.get(&t))));
            let (x, sup) = match later {
                None => (joints.clone(), support),
                Some((lo, other, other_support)) => {
                    let hi = s.track.keys().next_back().copied().unwrap_or(t).max(t);
                    let f = (t - lo + 1) as f64 / (hi - lo + 2) as f64;
                    let x = joints
                        .iter()
                        .zip(other)
                        .map(|(a, b)| match (a, b) {
                            (Some(a), Some(b)) => Some(a + (b - a) * f),
                            (a, b) => a.or(*b),
                        })
                        .collect();
                    let sup = match (f < 0.5, other_support) {
                        (false, Some(o)) => o.clone(),
                        _ => support,
                    };
                    (x, sup)
                }
            };
            out.track.insert(t, x);
            out.support.insert(t, sup);
        }
    }
    out
}

/// One person's problem: variables from the per-frame track (complete: every joint of every frame
/// of the person's presence, gaps of up to `max_gap_s` bridged), and every confident keypoint of the
/// person's detections as an observation; beside it the (reference frame, joint) of each observation.
pub fn person_problem<'a>(
    scene: &'a Scene,
    ids: &[IdentityRow],
    person: i64,
    track: &Track3d,
    p: &ReconParams,
) -> Option<(solve::Problem<'a>, Vec<(i64, usize)>)> {
    let mine: Vec<(i64, &IdentityRow)> = ids
        .iter()
        .filter(|r| r.person == person)
        .filter_map(|r| Some((reference_frame(scene, r.camera, r.frame)?, r)))
        .collect();
    window_problem(scene, &mine, track, p)
}

/// [`person_problem`] from the person's detections (reference frame, row) — of their whole
/// presence or of one window of it.
fn window_problem<'a>(
    scene: &'a Scene,
    mine: &[(i64, &IdentityRow)],
    track: &Track3d,
    p: &ReconParams,
) -> Option<(solve::Problem<'a>, Vec<(i64, usize)>)> {
    let layout = scene.layout?;
    let fps = scene.timeline.reference_fps;
    let mut prob = if p.solve.complete {
        let mut present: Vec<i64> = mine.iter().map(|(t, _)| *t).collect();
        present.sort_unstable();
        present.dedup();
        let max_gap = (p.solve.max_gap_s * fps).round() as i64;
        let mut guess = BTreeMap::new();
        for (lo, hi) in fill::presence_runs(&present, max_gap) {
            // a run that no triangulation reaches (one camera only) cannot be placed in depth
            if let Some(g) = fill::initial_guess(layout, track, lo, hi) {
                guess.extend(g);
            }
        }
        solve::Problem::complete(layout, track, &guess, fps)
    } else {
        solve::Problem::new(layout, track, fps, p.solve.max_gap)
    };
    let mut seen: Vec<(i64, usize)> = Vec::new();
    for &(t, r) in mine {
        let Some(det) = scene.poses[r.camera].at(r.frame).get(r.detection) else { continue };
        for (j, k) in det.keypoints.iter().enumerate().take(layout.joint_count()) {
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
    if p.solve.complete {
        place_single_views(&mut prob, layout);
    }
    Some((prob, seen))
}

/// A joint that one camera sees and the triangulation did not find starts on that camera's ray,
/// a limb's length from its parent (the ray–sphere intersection nearer to its first guess; the
/// ray's point nearest the parent when the ray misses): the observation fixes two of its three
/// coordinates and E_L the third up to front/back, which the guess from its neighbours in time
/// decides. Parents before children, so that an arm seen by one camera is placed joint by joint.
fn place_single_views(prob: &mut solve::Problem, layout: Layout) {
    let h = bvh::hierarchy(layout);
    let spec = layout.spec();
    let mut order = vec![h.root];
    let mut i = 0;
    while i < order.len() {
        order.extend(h.children[order[i]].iter().copied());
        i += 1;
    }
    let anchored: HashMap<usize, usize> = prob.anchors.iter().enumerate().map(|(k, (v, _))| (*v, k)).collect();
    // each anchored variable's observations: the one camera, else nothing to place it by
    let mut single: HashMap<usize, Option<usize>> = HashMap::new();
    for (k, o) in prob.observations.iter().enumerate() {
        if !anchored.contains_key(&o.var) {
            continue;
        }
        single
            .entry(o.var)
            .and_modify(|s| {
                if s.is_some_and(|first| !std::ptr::eq(prob.observations[first].camera, o.camera)) {
                    *s = None;
                }
            })
            .or_insert(Some(k));
    }
    let frames: Vec<i64> =
        prob.vars.keys().map(|k| k.0).collect::<std::collections::BTreeSet<_>>().into_iter().collect();
    for &j in &order {
        let Some(parent) = h.parent[j] else { continue };
        let Some(q) = spec.limbs.iter().position(|&(a, b)| (a, b) == (parent, j) || (a, b) == (j, parent)) else {
            continue;
        };
        let length = prob.lengths[q];
        for &t in &frames {
            let (Some(&v), Some(&pv)) = (prob.vars.get(&(t, j)), prob.vars.get(&(t, parent))) else { continue };
            let Some(Some(k)) = single.get(&v).copied() else { continue };
            let o = &prob.observations[k];
            let pose = o.camera.pose(o.frame);
            let n = crate::geometry::undistort_pixel(o.camera, o.pixel);
            let (c, d) = (pose.centre(), (pose.r.transpose() * Vector3::new(n.x, n.y, 1.0)).normalize());
            let (centre, guess) = (prob.x[pv], prob.x[v]);
            let m = c - centre;
            let (b, cc) = (d.dot(&m), m.norm_squared() - length * length);
            let disc = b * b - cc;
            let point = if disc >= 0.0 {
                [-b - disc.sqrt(), -b + disc.sqrt()]
                    .into_iter()
                    .filter(|s| *s > 0.0)
                    .map(|s| c + d * s)
                    .min_by(|x, y| (x - guess).norm().total_cmp(&(y - guess).norm()))
            } else {
                Some(c + d * (-b).max(0.0))
            };
            if let Some(x) = point {
                prob.x[v] = x;
                prob.anchors[anchored[&v]].1 = x;
            }
        }
    }
}

/// How a solved joint is supported: by how many cameras (within the inlier distance; 0 = inferred
/// from the priors alone) and a confidence in [0, 1] — see [`joint_support`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSupport {
    pub views: u32,
    pub confidence: f64,
}

/// A person's solved skeleton and the support of each joint (same frames and joints as `track`).
#[derive(Debug, Clone, Default)]
pub struct Skeleton {
    pub track: Track3d,
    pub support: BTreeMap<i64, Vec<Option<JointSupport>>>,
    /// The person's limb lengths (m, the layout's limb order): E_L's L̄.
    pub lengths: Vec<f64>,
}

/// Reprojection error (px at 960 px width) of each observation at the current estimate.
fn observation_errors(prob: &solve::Problem) -> Vec<f64> {
    prob.observations
        .iter()
        .map(|o| {
            let scale = o.camera.width.max(1) as f64 / 960.0;
            match crate::geometry::project(o.camera, o.frame, prob.x[o.var]) {
                Some(px) => (px - o.pixel).norm() / scale,
                None => f64::INFINITY, // behind the camera
            }
        })
        .collect()
}

/// Removes the observations that the solve could not explain (farther than [`FAR_JOINT_PX`]): of a
/// joint whose median observation is that far, all of them (a wrong fragment, a swapped limb — the
/// joint is then re-solved from the priors and anchored where its neighbours in time put it), else
/// each one alone. Returns how many were removed.
fn reject_far_observations(prob: &mut solve::Problem, seen: &mut Vec<(i64, usize)>) -> usize {
    let errors = observation_errors(prob);
    let mut by_joint: BTreeMap<usize, Vec<f64>> = BTreeMap::new();
    for (o, e) in prob.observations.iter().zip(&errors) {
        by_joint.entry(o.var).or_default().push(*e);
    }
    let lost: std::collections::BTreeSet<usize> = by_joint
        .into_iter()
        .filter_map(|(v, mut e)| {
            e.sort_by(f64::total_cmp);
            (e[e.len() / 2] > FAR_JOINT_PX).then_some(v)
        })
        .collect();
    let before = prob.observations.len();
    let keep: Vec<bool> = errors.iter().map(|e| *e <= FAR_JOINT_PX).collect();
    let mut i = 0;
    prob.observations.retain(|_| {
        i += 1;
        keep[i - 1]
    });
    let mut i = 0;
    seen.retain(|_| {
        i += 1;
        keep[i - 1]
    });
    // a joint that lost every view starts again between its neighbours in time, held there by E_P
    let var_of: BTreeMap<usize, (i64, usize)> = prob.vars.iter().map(|(k, v)| (*v, *k)).collect();
    for v in lost {
        let (t, j) = var_of[&v];
        let near: Vec<Vector3<f64>> =
            [t - 1, t + 1].iter().filter_map(|s| prob.vars.get(&(*s, j))).map(|&w| prob.x[w]).collect();
        let g = if near.is_empty() { prob.x[v] } else { near.iter().sum::<Vector3<f64>>() / near.len() as f64 };
        prob.x[v] = g;
        match prob.anchors.iter_mut().find(|(w, _)| *w == v) {
            Some(a) => a.1 = g,
            None => prob.anchors.push((v, g)),
        }
    }
    before - prob.observations.len()
}

/// Each solved joint's support. `views`: the cameras whose keypoint lies within the inlier
/// distance (`ransac_px`) of the joint's projection. `confidence`, a score (not a calibrated
/// probability): the mean keypoint confidence of those views with two or more; half the keypoint's
/// with one (depth from the priors); with none, 0.25 halving every second away from the nearest
/// frame where the joint was seen.
pub fn joint_support(prob: &solve::Problem, seen: &[(i64, usize)], inlier_px: f64, fps: f64) -> Skeleton {
    let errors = observation_errors(prob);
    let mut support: BTreeMap<(i64, usize), (Vec<usize>, f64)> = BTreeMap::new();
    for ((o, e), key) in prob.observations.iter().zip(&errors).zip(seen) {
        if *e <= inlier_px {
            let cam = o.camera as *const crate::scene::Camera as usize;
            let s = support.entry(*key).or_default();
            if !s.0.contains(&cam) {
                s.0.push(cam);
                s.1 += o.weight;
            }
        }
    }
    let track = prob.track();
    let nj = prob.layout.joint_count();
    let mut out = BTreeMap::new();
    for j in 0..nj {
        let frames: Vec<i64> = track.iter().filter(|(_, v)| v[j].is_some()).map(|(t, _)| *t).collect();
        let seen_at: Vec<i64> = frames.iter().copied().filter(|t| support.contains_key(&(*t, j))).collect();
        for t in frames {
            let s = match support.get(&(t, j)) {
                Some((cams, sum)) if cams.len() >= 2 => {
                    JointSupport { views: cams.len() as u32, confidence: sum / cams.len() as f64 }
                }
                Some((_, sum)) => JointSupport { views: 1, confidence: 0.5 * sum },
                None => {
                    let i = seen_at.partition_point(|s| *s < t);
                    let d = [i.checked_sub(1).map(|k| seen_at[k]), seen_at.get(i).copied()]
                        .into_iter()
                        .flatten()
                        .map(|s| (s - t).abs())
                        .min();
                    let confidence = d.map_or(0.0, |d| 0.25 * 0.5f64.powf(d as f64 / fps.max(1.0)));
                    JointSupport { views: 0, confidence }
                }
            };
            out.entry(t).or_insert_with(|| vec![None; nj])[j] = Some(s);
        }
    }
    Skeleton { track, support: out, lengths: prob.lengths.clone() }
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
    use super::solve::SolveParams;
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
    fn windows_cover_a_presence_with_equal_windows_sharing_the_overlap() {
        assert_eq!(windows(10, 500, 1800, 120), vec![(10, 500)], "short: one window");
        for (first, last) in [(0, 9_999), (7, 54_006), (100, 1_920), (0, 1_800)] {
            let w = windows(first, last, 1800, 120);
            assert!(w.len() >= 2, "{first}..{last}: {w:?}");
            assert_eq!((w[0].0, w[w.len() - 1].1), (first, last), "{w:?}");
            let len = w[0].1 - w[0].0 + 1;
            assert!(len <= 1800, "{w:?}");
            for p in w.windows(2) {
                assert_eq!(p[0].1 - p[1].0 + 1, 120, "consecutive windows share the overlap: {w:?}");
                assert_eq!(p[0].1 - p[0].0 + 1, len, "one length: {w:?}");
            }
            // the last may be clipped, but never to less than half a window
            let tail = w[w.len() - 1].1 - w[w.len() - 1].0 + 1;
            assert!(2 * tail >= len, "{w:?}");
        }
    }

    #[test]
    fn a_presence_solved_in_windows_is_the_whole_solve_without_a_seam() {
        let (_dir, scene, ids) = scene_with_truth(1, 240);
        let whole = ReconParams::default();
        // 3 s windows sharing 1.5 s: four windows over 8 s
        let windowed = ReconParams {
            solve: SolveParams { window_s: 3.0, overlap_s: 1.5, ..whole.solve.clone() },
            ..whole.clone()
        };
        let init = triangulate_people(&scene, &ids, &whole);
        let a = &solve_people(&scene, &ids, &init, &whole)[&0];
        let b = &solve_people(&scene, &ids, &init, &windowed)[&0];
        assert_eq!(a.track.keys().collect::<Vec<_>>(), b.track.keys().collect::<Vec<_>>(), "every frame, once");
        assert_eq!(b.support.len(), b.track.len());
        let mut apart: Vec<f64> = Vec::new();
        for (t, joints) in &a.track {
            for (x, y) in joints.iter().zip(&b.track[t]) {
                apart.push((x.expect("complete") - y.expect("complete")).norm());
            }
        }
        apart.sort_by(f64::total_cmp);
        let (median, p99) = (apart[apart.len() / 2], apart[apart.len() * 99 / 100]);
        // a seam off by one frame would move a walking person's joints by ~5 cm in a tenth of
        // the frames (the overlaps)
        assert!(median < 0.002 && p99 < 0.01, "windowed vs whole solve: median {median:.4} m, p99 {p99:.4} m apart");
        let step = |s: &Skeleton| -> f64 {
            let ts: Vec<&i64> = s.track.keys().collect();
            ts.windows(2)
                .flat_map(|w| s.track[w[0]].iter().zip(&s.track[w[1]]).map(|(x, y)| (x.unwrap() - y.unwrap()).norm()))
                .fold(0.0, f64::max)
        };
        assert!(step(b) < step(a) + 0.01, "no jump at a seam: {:.3} vs {:.3} m", step(b), step(a));
        assert_eq!(a.lengths.len(), b.lengths.len());
        for (x, y) in a.lengths.iter().zip(&b.lengths) {
            assert!((x - y).abs() < 0.005, "limb lengths {x:.4} vs {y:.4}");
        }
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
