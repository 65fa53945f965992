//! Self-calibration from the people themselves (paper §3.2's uncalibrated setting, issue #21):
//! once sync has placed uncalibrated cameras in time and matched their tracklets, every joint of
//! a person seen by two or more cameras at one instant is a calibration target. From those: the
//! best pair's relative pose from its essential matrix and a third camera by PnP, at the field of
//! view that fits the three best; every other camera by PnP against the points triangulated so far, then
//! bundle adjustment of all poses, focal lengths, principal points, radial distortion and points
//! under a robust loss, the worst observations dropped and adjusted again. Metric scale, up and
//! the floor come from the people's bodies ([`gauge`]). The result is written as a Pose2Sim TOML
//! the user can keep, with a report of what was assumed and how well it fits.
//!
//! Assumptions (stated in the report too): square pixels and no skew; the principal point at the
//! image centre (see [`bundle::CAM_PARAMS`]); the image size from the footage, or — JSON
//! only — the smallest common video size that holds every keypoint; static cameras; the
//! people's median stature 1.70 m.

pub mod bundle;
pub mod gauge;
pub mod init;
pub mod points;

use crate::io::truth_csv::Tracklet;
use crate::job::{Cancelled, Job};
use crate::scene::{Camera, Distortion, Extrinsics, Pose, Scene};
use bundle::{CamModel, Freedom, Obs, Positions};
use nalgebra::{Matrix3, Vector2, Vector3};
use std::collections::BTreeMap;

#[derive(Debug, Clone, serde::Serialize)]
pub struct SelfCalParams {
    /// The people's median stature (m), which sets the metric scale.
    pub assumed_height_m: f64,
    /// About how many multi-view points to calibrate from (instants are sampled to fit).
    pub budget: usize,
}

impl Default for SelfCalParams {
    fn default() -> Self {
        SelfCalParams { assumed_height_m: 1.70, budget: 20_000 }
    }
}

/// One camera's fit.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CameraFit {
    pub focal_px: f64,
    pub principal_px: [f64; 2],
    /// Radial distortion k1, k2 (OpenCV's model).
    pub distortion: [f64; 2],
    pub image_size: [u32; 2],
    /// True when the image size was guessed from the keypoints (no footage).
    pub image_size_guessed: bool,
    /// Observations kept in the final adjustment, and their median reprojection error (px).
    pub observations: usize,
    pub reprojection_px: f64,
}

/// `selfcal.json`: what self-calibration did, assumed and reached.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SelfCalReport {
    pub cameras: BTreeMap<String, CameraFit>,
    /// Cameras left uncalibrated, and why.
    pub left_out: BTreeMap<String, String>,
    /// Multi-view points the final adjustment used, and their median reprojection error (px).
    pub points: usize,
    pub reprojection_px: f64,
    pub assumed_height_m: f64,
    /// The people (matched-tracklet groups) whose limbs set the scale.
    pub people_measured: usize,
    /// How much the people's limbs vary in length over time (median relative spread; see
    /// [`gauge::Gauge::limb_spread`]).
    #[serde(default)]
    pub limb_spread: f64,
    /// Starts tried (from the best-matched pairs), and how many reached the chosen cameras
    /// (itself included): 1 of several is reported as unsure in `messages`.
    #[serde(default)]
    pub starts: usize,
    #[serde(default)]
    pub starts_agreeing: usize,
    pub messages: Vec<String>,
}

/// The scene's cameras with the self-calibrated ones filled in (`calibrated`), and the report.
#[derive(Debug, Clone)]
pub struct SelfCalibration {
    pub cameras: Vec<Camera>,
    pub report: SelfCalReport,
}

/// Common video sizes, smallest first, for JSON-only cameras (the keypoints' extent picks one).
const COMMON_SIZES: [(u32, u32); 9] = [
    (640, 360),
    (640, 480),
    (960, 540),
    (1024, 768),
    (1280, 720),
    (1440, 1080),
    (1920, 1080),
    (2560, 1440),
    (3840, 2160),
];

/// Self-calibrates the synchronised cameras of `scene` (its timeline holds sync's offsets).
/// `links`: sync's tracklet matches (indices into `tracklets`, and the frames they agreed in).
/// Cameras that cannot be placed keep their given state and are named in the report.
pub fn self_calibrate(
    scene: &Scene,
    tracklets: &[Tracklet],
    links: &[(usize, usize, u32)],
    p: &SelfCalParams,
    job: &Job,
) -> Result<SelfCalibration, Cancelled> {
    let n = scene.cameras.len();
    let mut report = SelfCalReport { assumed_height_m: p.assumed_height_m, ..Default::default() };
    let mut cameras = scene.cameras.clone();
    let Some(layout) = scene.layout else {
        report.messages.push("no poses: nothing to calibrate from".into());
        return Ok(SelfCalibration { cameras, report });
    };
    job.progress(0.0, "multi-view points from the matched people");
    let pts = points::gather(scene, tracklets, links, p.budget);
    let sizes: Vec<(u32, u32, bool)> = (0..n).map(|c| image_size(scene, c)).collect();
    let principal: Vec<Vector2<f64>> = sizes.iter().map(|s| Vector2::new(s.0 as f64 / 2.0, s.1 as f64 / 2.0)).collect();
    let scale: Vec<f64> = sizes.iter().map(|s| s.0.max(s.1).max(1) as f64).collect();
    let cams: Vec<CamModel> =
        (0..n).map(|c| init::model(Matrix3::identity(), Vector3::zeros(), scale[c], principal[c])).collect();
    job.check()?;
    // observations and, per point, its observations
    let mut obs: Vec<Obs> = Vec::new();
    for (j, pt) in pts.points.iter().enumerate() {
        for &(c, px) in &pt.views {
            obs.push(Obs { cam: c, point: j, px });
        }
    }
    let pairs = best_pairs(&pts, n, MAX_STARTS);
    let synced: Vec<bool> = (0..n).map(|c| scene.timeline.offsets[c].is_some()).collect();
    if pairs.is_empty() {
        // say which is missing: time (sync placed too few cameras) or shared people
        let why = if synced.iter().filter(|s| **s).count() < 2 {
            "sync placed fewer than two cameras in time: nothing to match people across (sync.json says why)"
        } else {
            "no person matched in two synchronised cameras at once"
        };
        for cam in &scene.cameras {
            report.left_out.insert(cam.name.clone(), why.into());
        }
        return Ok(SelfCalibration { cameras, report });
    }
    // a start can end in a local minimum that fits the keypoints a little worse: each of the
    // best-matched pairs starts one, and the fit that leaves the smallest residual wins (among
    // those that place nearly as many cameras as the best); independent starts that reach the
    // same cameras confirm them, so while no other start agrees with the best, more are tried
    let mut attempts: Vec<Attempt> = Vec::new();
    let mut chosen = None;
    for (i, &pair) in pairs.iter().enumerate() {
        if i >= STARTS && chosen.is_some_and(|c| agreeing(&attempts, c) >= 2) {
            break;
        }
        job.progress(0.8 * i as f64 / pairs.len() as f64, &format!("start {} (pair {}–{})", i + 1, pair.0, pair.1));
        if let Some(a) = attempt(&cams, pair, &pts, &obs, &scale, &synced, job)? {
            attempts.push(a);
        }
        let most = attempts.iter().map(|a| a.placed().len()).max().unwrap_or(0);
        chosen = (0..attempts.len())
            .filter(|&i| attempts[i].placed().len() + 1 >= most)
            .min_by(|&x, &y| attempts[x].sigma.total_cmp(&attempts[y].sigma));
    }
    if let Some(i) = chosen {
        report.starts = attempts.len();
        report.starts_agreeing = agreeing(&attempts, i);
        if attempts.len() > 1 && report.starts_agreeing < 2 {
            report.messages.push(format!(
                "unsure: none of the other {} starts reached these cameras (they may be a local minimum)",
                attempts.len() - 1
            ));
        }
    }
    let Some(best) = chosen.map(|i| attempts.swap_remove(i)) else {
        for cam in &scene.cameras {
            report.left_out.insert(cam.name.clone(), "no three cameras could be placed together".into());
        }
        return Ok(SelfCalibration { cameras, report });
    };
    for (c, why) in &best.left_out {
        report.left_out.insert(scene.cameras[*c].name.clone(), why.clone());
    }
    let placed = best.placed();
    if placed.len() < 2 {
        report.messages.push("fewer than two cameras could be placed".into());
        return Ok(SelfCalibration { cameras, report });
    }
    let Attempt { cams, xs, registered, by_point, first: a, .. } = best;
    // metric scale, up and floor from the people
    let Some(g) = gauge::measure(&pts, &xs, layout, cams[a].centre(), p.assumed_height_m) else {
        report.messages.push("no limb seen well enough to measure the people: no metric scale".into());
        return Ok(SelfCalibration { cameras, report });
    };
    report.people_measured = g.people;
    report.limb_spread = g.limb_spread;
    let mut errors: Vec<f64> = Vec::new();
    for &c in &placed {
        let m = &cams[c];
        let mut e: Vec<f64> = by_point
            .iter()
            .enumerate()
            .flat_map(|(j, list)| list.iter().map(move |&k| (j, k)))
            .filter(|(_, k)| obs[*k].cam == c)
            .filter_map(|(j, k)| Some((m.project(&xs[j]?)? - obs[k].px).norm()))
            .collect();
        errors.extend(&e);
        let r = m.r * g.r.transpose();
        let pose = Pose { r, t: g.s * m.t - r * g.t };
        let (w, h, guessed) = sizes[c];
        cameras[c] = Camera {
            name: scene.cameras[c].name.clone(),
            width: w,
            height: h,
            fps: scene.cameras[c].fps,
            k: Matrix3::new(m.f, 0.0, m.c.x, 0.0, m.f, m.c.y, 0.0, 0.0, 1.0),
            distortion: Distortion { coeffs: [m.k[0], m.k[1], 0.0, 0.0, 0.0], fisheye: false },
            extrinsics: Extrinsics::Static(pose),
            calibrated: true,
        };
        report.cameras.insert(
            scene.cameras[c].name.clone(),
            CameraFit {
                focal_px: m.f,
                principal_px: [m.c.x, m.c.y],
                distortion: m.k,
                image_size: [w, h],
                image_size_guessed: guessed,
                observations: e.len(),
                reprojection_px: median(&mut e),
            },
        );
    }
    report.points = by_point.iter().filter(|l| l.len() >= 2).count();
    report.reprojection_px = median(&mut errors);
    for (c, cam) in scene.cameras.iter().enumerate() {
        if !registered[c] && !report.left_out.contains_key(&cam.name) {
            report.left_out.insert(cam.name.clone(), "not synchronised: no time to match its people at".into());
        }
    }
    job.progress(1.0, "done");
    Ok(SelfCalibration { cameras, report })
}

/// Focal lengths tried, as multiples of the image's larger side: horizontal fields of view from
/// about 30° to 110°, in steps of about 12 %.
fn focal_grid() -> impl Iterator<Item = f64> {
    (0..15).map(|i| 0.35 * (1.9f64 / 0.35).powf(i as f64 / 14.0))
}

/// How many of the best-matched pairs start a calibration, and how many at most while no other
/// start reaches the best one's cameras.
const STARTS: usize = 3;
const MAX_STARTS: usize = 6;

/// How many attempts (itself included) reached the cameras of attempt `i`.
fn agreeing(attempts: &[Attempt], i: usize) -> usize {
    attempts.iter().filter(|b| same_cameras(&attempts[i], b)).count()
}

/// One calibration from one starting pair.
struct Attempt {
    cams: Vec<CamModel>,
    xs: Positions,
    registered: Vec<bool>,
    by_point: Vec<Vec<usize>>,
    /// The robust scale of the final residuals (px).
    sigma: f64,
    /// Cameras that could not be placed, and why.
    left_out: BTreeMap<usize, String>,
    /// The camera that fixes the gauge.
    first: usize,
}

impl Attempt {
    fn placed(&self) -> Vec<usize> {
        (0..self.registered.len()).filter(|&c| self.registered[c]).collect()
    }
}

/// From the pair (a, b): the first three cameras, every other camera by PnP against what is
/// triangulated (a camera that fails is not retried), then all adjusted together, intrinsics
/// too, and again without the observations the fit calls outliers (beyond 3 σ, σ measured).
fn attempt(
    cams0: &[CamModel],
    (a, b): (usize, usize),
    pts: &points::Points,
    obs: &[Obs],
    scale: &[f64],
    synced: &[bool],
    job: &Job,
) -> Result<Option<Attempt>, Cancelled> {
    let n = cams0.len();
    let mut cams = cams0.to_vec();
    let mut free = Freedom {
        pose_fixed: (0..n).map(|c| c == a).collect(),
        active: vec![false; n],
        intrinsics: false,
        distortion_sigma: 0.2,
        iterations: 12,
    };
    let Some((mut xs, mut registered)) = first_triple(&mut cams, (a, b), pts, obs, scale, &free, synced) else {
        return Ok(None);
    };
    job.check()?;
    free.active = registered.clone();
    free.intrinsics = true;
    bundle::adjust(&mut cams, &mut xs, obs, &index_by_point(obs, &registered, pts.points.len()), &free);
    let grid: Vec<f64> = focal_grid().collect();
    let mut allowed = synced.to_vec();
    let mut left_out = BTreeMap::new();
    loop {
        job.check()?;
        let next: Vec<bool> = (0..n).map(|c| allowed[c] && !registered[c]).collect();
        let Some((c, inliers, pose)) = place_next(&next, pts, &xs, &cams, scale, &grid, 7) else {
            break;
        };
        let Some((f, r, t)) = pose else {
            let seen =
                pts.points.iter().zip(&xs).filter(|(pt, x)| x.is_some() && pt.views.iter().any(|v| v.0 == c)).count();
            left_out.insert(
                c,
                format!(
                    "too few joints shared with the cameras placed so far ({inliers} of {seen} agree with one pose)"
                ),
            );
            allowed[c] = false;
            continue;
        };
        (cams[c].f, cams[c].r, cams[c].t) = (f, r, t);
        registered[c] = true;
        free.active = registered.clone();
        triangulate_new(&cams, &registered, pts, &mut xs);
        bundle::adjust(&mut cams, &mut xs, obs, &index_by_point(obs, &registered, pts.points.len()), &free);
    }
    free.iterations = 60;
    let mut by_point = index_by_point(obs, &registered, pts.points.len());
    bundle::adjust(&mut cams, &mut xs, obs, &by_point, &free);
    job.check()?;
    let mut sigma = f64::INFINITY;
    for _ in 0..2 {
        let s = bundle::robust_sigma(&cams, &xs, obs);
        let keep = |o: &Obs, x: &Vector3<f64>| cams[o.cam].project(x).is_some_and(|q| (q - o.px).norm() <= 3.0 * s);
        by_point = by_point
            .iter()
            .enumerate()
            .map(|(j, list)| match xs[j] {
                Some(x) => list.iter().copied().filter(|&k| keep(&obs[k], &x)).collect(),
                None => Vec::new(),
            })
            .collect();
        for (j, list) in by_point.iter().enumerate() {
            if list.len() < 2 {
                xs[j] = None;
            }
        }
        sigma = bundle::adjust(&mut cams, &mut xs, obs, &by_point, &free).sigma_px;
        job.check()?;
    }
    Ok(Some(Attempt { cams, xs, registered, by_point, sigma, left_out, first: a }))
}

/// Two starts reached the same cameras: over the cameras both placed (at least three), after the
/// similarity that best maps one set of centres onto the other, every centre lies within 2 % of
/// the set's extent (the accuracy the calibration reaches is ten times better; a wrong minimum is
/// off by tens of percent).
fn same_cameras(x: &Attempt, y: &Attempt) -> bool {
    let both: Vec<usize> = (0..x.registered.len()).filter(|&c| x.registered[c] && y.registered[c]).collect();
    if both.len() < 3 {
        return false;
    }
    let a: Vec<Vector3<f64>> = both.iter().map(|&c| x.cams[c].centre()).collect();
    let b: Vec<Vector3<f64>> = both.iter().map(|&c| y.cams[c].centre()).collect();
    let Some((s, r, t)) = crate::geometry::similarity_fit(&a, &b) else { return false };
    let extent = b.iter().flat_map(|p| b.iter().map(move |q| (p - q).norm())).fold(0.0, f64::max);
    a.iter().zip(&b).all(|(p, q)| (s * (r * p) + t - q).norm() <= 0.02 * extent)
}

/// The first three cameras. Two views do not fix the focal length when the optical axes meet
/// (cameras that all look at the middle of the room: the classic degenerate configuration of
/// two-view self-calibration, Sturm 2001), three do: for each focal length of the search (one
/// field of view for all), the pair's relative pose from the essential matrix, its points
/// triangulated, the third camera by PnP, the three adjusted; the focal length whose fit leaves
/// the smallest robust residual wins. Returns the points and the cameras placed.
fn first_triple(
    cams: &mut [CamModel],
    (a, b): (usize, usize),
    pts: &points::Points,
    obs: &[Obs],
    scale: &[f64],
    free: &Freedom,
    candidates: &[bool],
) -> Option<(Positions, Vec<bool>)> {
    let n = cams.len();
    let mut best: Option<(f64, Vec<CamModel>, Positions, Vec<bool>)> = None;
    for m in focal_grid() {
        let mut trial = cams.to_vec();
        for (c, t) in trial.iter_mut().enumerate() {
            t.f = m * scale[c];
        }
        let (mut na, mut nb) = (Vec::new(), Vec::new());
        for pt in &pts.points {
            let pa = pt.views.iter().find(|v| v.0 == a);
            let pb = pt.views.iter().find(|v| v.0 == b);
            if let (Some(pa), Some(pb)) = (pa, pb) {
                na.push(trial[a].normalise(&pa.1));
                nb.push(trial[b].normalise(&pb.1));
            }
        }
        let Some((r, t, _)) = init::relative_pose(&na, &nb, 4.0 / trial[a].f.min(trial[b].f)) else { continue };
        trial[a].r = Matrix3::identity();
        trial[a].t = Vector3::zeros();
        trial[b].r = r;
        trial[b].t = t;
        let mut registered = vec![false; n];
        registered[a] = true;
        registered[b] = true;
        let mut xs = vec![None; pts.points.len()];
        triangulate_new(&trial, &registered, pts, &mut xs);
        let pair_free = Freedom { active: registered.clone(), intrinsics: false, iterations: 8, ..free.clone() };
        bundle::adjust(&mut trial, &mut xs, obs, &index_by_point(obs, &registered, pts.points.len()), &pair_free);
        let next: Vec<bool> = (0..n).map(|c| candidates[c] && !registered[c]).collect();
        let Some((c, _, Some((f, r, t)))) = place_next(&next, pts, &xs, &trial, scale, &[m], 1) else {
            continue;
        };
        (trial[c].f, trial[c].r, trial[c].t) = (f, r, t);
        registered[c] = true;
        triangulate_new(&trial, &registered, pts, &mut xs);
        let triple_free = Freedom { active: registered.clone(), ..pair_free };
        let fit =
            bundle::adjust(&mut trial, &mut xs, obs, &index_by_point(obs, &registered, pts.points.len()), &triple_free);
        if best.as_ref().is_none_or(|(s, ..)| fit.sigma_px < *s) {
            best = Some((fit.sigma_px, trial, xs, registered));
        }
    }
    let (_, trial, xs, registered) = best?;
    cams.copy_from_slice(&trial);
    Some((xs, registered))
}

/// A camera's placement: focal length (px), R, t.
type Placement = (f64, Matrix3<f64>, Vector3<f64>);

/// The candidate camera (not placed yet, allowed) that sees the most triangulated points, the joints that agree with its
/// best pose by PnP at each of the focal multiples given (of its image's larger side), and that
/// pose (focal length, R, t) — `None` when fewer than 30 agree: six determine a pose exactly, so
/// fewer is a guess. `None` overall when no allowed camera is left.
fn place_next(
    candidates: &[bool],
    pts: &points::Points,
    xs: &[Option<Vector3<f64>>],
    cams: &[CamModel],
    scale: &[f64],
    multiples: &[f64],
    seed: u64,
) -> Option<(usize, usize, Option<Placement>)> {
    let n = cams.len();
    let mut best: Option<(usize, usize)> = None;
    for c in (0..n).filter(|&c| candidates[c]) {
        let k = pts.points.iter().zip(xs).filter(|(pt, x)| x.is_some() && pt.views.iter().any(|v| v.0 == c)).count();
        if best.is_none_or(|b| k > b.1) {
            best = Some((c, k));
        }
    }
    let (c, _) = best?;
    let (mut world, mut seen) = (Vec::new(), Vec::new());
    for (pt, x) in pts.points.iter().zip(xs) {
        if let (Some(x), Some(v)) = (x, pt.views.iter().find(|v| v.0 == c)) {
            world.push(*x);
            seen.push(v.1);
        }
    }
    let mut placed_at: Option<(usize, f64, Matrix3<f64>, Vector3<f64>)> = None;
    for &m in multiples {
        let model = CamModel { f: m * scale[c], ..cams[c] };
        let normalised: Vec<_> = seen.iter().map(|px| model.normalise(px)).collect();
        if let Some((r, t, mask)) = init::pose_from_points(&world, &normalised, 6.0 / model.f, seed + c as u64) {
            let k = mask.iter().filter(|b| **b).count();
            if placed_at.as_ref().is_none_or(|p| k > p.0) {
                placed_at = Some((k, model.f, r, t));
            }
        }
    }
    let inliers = placed_at.as_ref().map_or(0, |p| p.0);
    Some((c, inliers, placed_at.filter(|p| p.0 >= 30).map(|(_, f, r, t)| (f, r, t))))
}

/// The `k` pairs of cameras that see the most points together (at least 50), most first.
fn best_pairs(pts: &points::Points, n: usize, k: usize) -> Vec<(usize, usize)> {
    let mut count = vec![vec![0usize; n]; n];
    for pt in &pts.points {
        for (i, a) in pt.views.iter().enumerate() {
            for b in &pt.views[i + 1..] {
                count[a.0.min(b.0)][a.0.max(b.0)] += 1;
            }
        }
    }
    let mut pairs: Vec<(usize, usize, usize)> = (0..n)
        .flat_map(|a| ((a + 1)..n).map(move |b| (a, b)))
        .map(|(a, b)| (a, b, count[a][b]))
        .filter(|p| p.2 >= 50)
        .collect();
    pairs.sort_by(|x, y| y.2.cmp(&x.2).then((x.0, x.1).cmp(&(y.0, y.1))));
    pairs.into_iter().take(k).map(|(a, b, _)| (a, b)).collect()
}

/// Triangulates the points that have no position yet and two placed views.
fn triangulate_new(cams: &[CamModel], registered: &[bool], pts: &points::Points, xs: &mut [Option<Vector3<f64>>]) {
    for (pt, x) in pts.points.iter().zip(xs.iter_mut()) {
        if x.is_some() {
            continue;
        }
        let views: Vec<_> = pt
            .views
            .iter()
            .filter(|v| registered[v.0])
            .map(|v| (cams[v.0].r, cams[v.0].t, cams[v.0].normalise(&v.1)))
            .collect();
        if views.len() < 2 {
            continue;
        }
        if let Some(p) = init::triangulate(&views) {
            // in front of every view that placed it
            if views.iter().all(|(r, t, _)| (r * p + t).z > 0.0) {
                *x = Some(p);
            }
        }
    }
}

fn index_by_point(obs: &[Obs], registered: &[bool], points: usize) -> Vec<Vec<usize>> {
    let mut by = vec![Vec::new(); points];
    for (k, o) in obs.iter().enumerate() {
        if registered[o.cam] {
            by[o.point].push(k);
        }
    }
    by
}

/// The camera's image size: from its footage, else (JSON only) the smallest common size that
/// holds 99.5 % of the keypoints (a detector extrapolates a few joints of people cut by the
/// frame's edge beyond it), else that extent itself. The flag says it was guessed.
fn image_size(scene: &Scene, c: usize) -> (u32, u32, bool) {
    let cam = &scene.cameras[c];
    if cam.width > 0 && cam.height > 0 {
        return (cam.width, cam.height, false);
    }
    let (mut xs, mut ys): (Vec<f32>, Vec<f32>) = (Vec::new(), Vec::new());
    for det in scene.poses[c].iter() {
        for k in det.keypoints.iter().filter(|k| k.visible()) {
            xs.push(k.x);
            ys.push(k.y);
        }
    }
    let high = |v: &mut Vec<f32>| {
        if v.is_empty() {
            return 0.0;
        }
        v.sort_by(f32::total_cmp);
        v[((v.len() - 1) as f64 * 0.995) as usize]
    };
    let (w, h) = (high(&mut xs), high(&mut ys));
    let fit = COMMON_SIZES.iter().find(|(cw, ch)| *cw as f32 >= w && *ch as f32 >= h);
    match fit {
        Some(&(cw, ch)) => (cw, ch, true),
        None => (w.ceil().max(1.0) as u32, h.ceil().max(1.0) as u32, true),
    }
}

/// The median (of an even count, the mean of the middle two; NaN of none).
fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => v[n / 2],
        n => 0.5 * (v[n / 2 - 1] + v[n / 2]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::{look_at, rodrigues_to_matrix};

    fn attempt_with(centres: &[Vector3<f64>]) -> Attempt {
        let cams = centres
            .iter()
            .map(|c| {
                let p = look_at(*c, Vector3::new(0.0, 0.0, 1.0), 0.0);
                CamModel { r: p.r, t: p.t, f: 600.0, c: Vector2::new(480.0, 270.0), k: [0.0; 2] }
            })
            .collect();
        Attempt {
            cams,
            xs: Vec::new(),
            registered: vec![true; centres.len()],
            by_point: Vec::new(),
            sigma: 1.0,
            left_out: BTreeMap::new(),
            first: 0,
        }
    }

    #[test]
    fn starts_agree_up_to_a_similarity_and_not_when_a_camera_moved() {
        let ring: Vec<Vector3<f64>> =
            (0..5).map(|i| Vector3::new(6.0 * (1.3 * i as f64).cos(), 6.0 * (1.3 * i as f64).sin(), 1.6)).collect();
        let r = rodrigues_to_matrix(Vector3::new(0.4, 1.1, -0.3));
        let moved: Vec<Vector3<f64>> = ring.iter().map(|c| 0.3 * (r * c) + Vector3::new(1.0, 2.0, -3.0)).collect();
        assert!(same_cameras(&attempt_with(&ring), &attempt_with(&moved)));
        let mut wrong = moved.clone();
        wrong[2] += Vector3::new(0.4, 0.0, 0.0); // 10 % of that rig's extent
        assert!(!same_cameras(&attempt_with(&ring), &attempt_with(&wrong)));
        assert_eq!(agreeing(&[attempt_with(&ring), attempt_with(&moved), attempt_with(&wrong)], 0), 2);
    }
}
