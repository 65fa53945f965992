//! A reconstruction from pixels alone is known up to a similarity: its scale, where up is and
//! where the origin sits come from the people. **Scale**: limb lengths are a stable fraction of
//! stature — thigh 0.245 H, shank 0.246 H, upper arm 0.186 H, forearm 0.146 H (Winter,
//! *Biomechanics and Motor Control of Human Movement*, 4th ed., Fig. 4.1) — and the people's
//! median stature is taken to be `assumed_height_m` (1.70 m by default: the mean adult stature
//! of most populations lies within ±5 % of it, so the scale is as uncertain). **Up**: the mean
//! direction from the ankles to the shoulders (people stand and walk upright). **Floor**: the
//! ankles' low quantile, less the ankle's height above the sole (0.039 H, Winter). **Origin**:
//! the people's median ground position; the first camera on the −y axis.

use super::median;
use super::points::Points;
use crate::scene::Layout;
use nalgebra::{Matrix3, Vector3};

/// Segments as (joint, joint, fraction of stature), both sides.
const SEGMENTS: [(&str, &str, f64); 8] = [
    ("LHip", "LKnee", 0.245),
    ("RHip", "RKnee", 0.245),
    ("LKnee", "LAnkle", 0.246),
    ("RKnee", "RAnkle", 0.246),
    ("LShoulder", "LElbow", 0.186),
    ("RShoulder", "RElbow", 0.186),
    ("LElbow", "LWrist", 0.146),
    ("RElbow", "RWrist", 0.146),
];

/// The ankle joint centre above the sole, as a fraction of stature (Winter).
const ANKLE_HEIGHT: f64 = 0.039;

/// The similarity x_world = s · R · x + t, and what it was measured from.
#[derive(Debug, Clone)]
pub struct Gauge {
    pub s: f64,
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
    /// Median stature of the people in reconstruction units, and how many people it is over.
    pub stature_units: f64,
    pub people: usize,
    /// How much a person's limb varies in length over time: the median over people and limbs
    /// of the robust relative spread (1.4826 × MAD / median). A body's limbs are rigid, so a
    /// right reconstruction shows only the keypoints' noise here; one distorted by wrong cameras
    /// stretches limbs as people move through it.
    pub limb_spread: f64,
}

/// `xs[i]`: the triangulated point of `points.points[i]`, if any. `None` when the people give no
/// limb to measure.
pub fn measure(
    points: &Points,
    xs: &[Option<Vector3<f64>>],
    layout: Layout,
    first_camera_centre: Vector3<f64>,
    assumed_height_m: f64,
) -> Option<Gauge> {
    // per instant, its joints
    let joints = layout.joint_count();
    let mut at: Vec<Vec<Option<Vector3<f64>>>> = vec![vec![None; joints]; points.instants.len()];
    for (p, x) in points.points.iter().zip(xs) {
        if let Some(x) = x {
            at[p.instant][p.joint] = Some(*x);
        }
    }
    let idx = |name: &str| layout.joint_index(name);
    // statures per group: each segment's median length over the group's instants
    let groups = points.instants.iter().map(|i| i.group).max().map_or(0, |g| g + 1);
    let mut lengths: Vec<Vec<Vec<f64>>> = vec![vec![Vec::new(); SEGMENTS.len()]; groups];
    for (inst, j) in points.instants.iter().zip(&at) {
        for (s, (a, b, _)) in SEGMENTS.iter().enumerate() {
            if let (Some(a), Some(b)) = (idx(a).and_then(|i| j[i]), idx(b).and_then(|i| j[i])) {
                lengths[inst.group][s].push((a - b).norm());
            }
        }
    }
    let mut spreads: Vec<f64> = Vec::new();
    for segs in &lengths {
        for v in segs.iter().filter(|v| v.len() >= 5) {
            let mut v = v.clone();
            let m = median(&mut v);
            let mut dev: Vec<f64> = v.iter().map(|x| (x - m).abs()).collect();
            if m > 0.0 {
                spreads.push(1.4826 * median(&mut dev) / m);
            }
        }
    }
    let limb_spread = if spreads.is_empty() { f64::NAN } else { median(&mut spreads) };
    let mut statures: Vec<f64> = lengths
        .iter_mut()
        .filter_map(|segs| {
            let (mut sum, mut frac) = (0.0, 0.0);
            for (s, v) in segs.iter_mut().enumerate() {
                // a segment seen in a handful of instants says little
                if v.len() >= 5 {
                    sum += median(v);
                    frac += SEGMENTS[s].2;
                }
            }
            (frac >= 0.4).then(|| sum / frac)
        })
        .collect();
    if statures.is_empty() {
        return None;
    }
    let people = statures.len();
    let stature_units = median(&mut statures);
    let s = assumed_height_m / stature_units;
    // up: ankles → shoulders, averaged over the instants that have both
    let mid = |j: &[Option<Vector3<f64>>], a: &str, b: &str| -> Option<Vector3<f64>> {
        Some((j[idx(a)?]? + j[idx(b)?]?) / 2.0)
    };
    let mut up = Vector3::zeros();
    for j in &at {
        if let (Some(hi), Some(lo)) = (mid(j, "LShoulder", "RShoulder"), mid(j, "LAnkle", "RAnkle")) {
            if let Some(d) = (hi - lo).try_normalize(1e-12) {
                up += d;
            }
        }
    }
    let up = up.try_normalize(1e-12)?;
    // the rotation taking `up` to +z and the first camera to −y
    let toward = first_camera_centre - up * up.dot(&first_camera_centre);
    let mut ground: Vec<Vector3<f64>> = at.iter().filter_map(|j| mid(j, "LHip", "RHip")).collect();
    let centre_of = |v: &mut Vec<Vector3<f64>>| -> Option<Vector3<f64>> {
        if v.is_empty() {
            return None;
        }
        let mut c = Vector3::zeros();
        for a in 0..3 {
            let mut vals: Vec<f64> = v.iter().map(|p| p[a]).collect();
            c[a] = median(&mut vals);
        }
        Some(c)
    };
    let centre = centre_of(&mut ground)?;
    let minus_y =
        (toward - (centre - up * up.dot(&centre))).try_normalize(1e-12).unwrap_or_else(|| any_perpendicular(&up));
    let y = -minus_y;
    let x = y.cross(&up);
    let r = Matrix3::from_rows(&[x.transpose(), y.transpose(), up.transpose()]);
    // floor: the lower ankle's 10th percentile along up, less the ankle height
    let mut low: Vec<f64> = at
        .iter()
        .filter_map(|j| {
            let l = idx("LAnkle").and_then(|i| j[i]).map(|p| up.dot(&p));
            let r = idx("RAnkle").and_then(|i| j[i]).map(|p| up.dot(&p));
            match (l, r) {
                (Some(a), Some(b)) => Some(a.min(b)),
                (a, b) => a.or(b),
            }
        })
        .collect();
    let floor = if low.is_empty() {
        up.dot(&centre) - 0.53 * stature_units
    } else {
        low.sort_by(f64::total_cmp);
        low[low.len() / 10] - ANKLE_HEIGHT * stature_units
    };
    // x_world = s R (x − o), o: the centre on the floor
    let o = centre - up * (up.dot(&centre) - floor);
    Some(Gauge { s, r, t: -(s * (r * o)), stature_units, people, limb_spread })
}

fn any_perpendicular(v: &Vector3<f64>) -> Vector3<f64> {
    let a = if v.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
    v.cross(&a).normalize()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::selfcal::points::{Instant, Point};
    use crate::synth::{pose_joints, Body, PoseState};

    #[test]
    fn scale_up_and_floor_come_back_from_the_people_of_a_similar_copy() {
        let layout = Layout::Coco17;
        // people of 1.70 m (the assumption), walking about; the reconstruction is the world
        // rotated, shifted and shrunk to 0.4
        let (r0, t0, k0) =
            (crate::geometry::rodrigues_to_matrix(Vector3::new(0.7, -0.4, 1.9)), Vector3::new(3.0, -1.0, 8.0), 0.4);
        let mut pts = Points::default();
        let mut xs = Vec::new();
        for g in 0..5 {
            let h = 1.70;
            let body = Body {
                height: h,
                thigh: 0.245 * h,
                shin: 0.246 * h,
                upper_arm: 0.186 * h,
                forearm: 0.146 * h,
                shoulder_half: 0.105 * h,
                hip_half: 0.058 * h,
                girth: 0.16,
            };
            for k in 0..20 {
                let s = PoseState {
                    x: g as f64 - 2.0 + 0.1 * k as f64,
                    y: (k as f64 * 0.3).sin(),
                    heading: 0.3 * g as f64 + 0.05 * k as f64,
                    speed: 1.2,
                    phase: 0.7 * k as f64,
                };
                let instant = pts.instants.len();
                pts.instants.push(Instant { group: g, reference_frame: k as f64 });
                for (j, x) in pose_joints(&body, &s).for_layout(layout).into_iter().enumerate() {
                    pts.points.push(Point { views: Vec::new(), instant, joint: j });
                    xs.push(Some(k0 * (r0 * x + t0)));
                }
            }
        }
        let camera = k0 * (r0 * Vector3::new(0.0, -7.0, 1.6) + t0);
        let g = measure(&pts, &xs, layout, camera, 1.70).expect("a gauge");
        assert!((g.s * k0 - 1.0).abs() < 0.02, "scale {} (want {})", g.s, 1.0 / k0);
        let up = g.r * r0 * Vector3::z();
        assert!(up.z > 0.995, "up {up}");
        // the ankles stand just above the floor (their centre 0.039 H above the sole)
        let ankle = layout.joint_index("LAnkle").unwrap();
        let lowest = pts
            .points
            .iter()
            .zip(&xs)
            .filter(|(p, _)| p.joint == ankle)
            .map(|(_, x)| (g.s * (g.r * x.unwrap()) + g.t).z)
            .fold(f64::INFINITY, f64::min);
        assert!((0.0..0.12).contains(&lowest), "lowest ankle at {lowest} m");
        assert!(g.limb_spread < 0.01, "rigid limbs spread {}", g.limb_spread);
        // the first camera on the −y axis
        let c = g.s * (g.r * camera) + g.t;
        assert!(c.y < 0.0 && c.x.abs() < 1e-6 * c.y.abs().max(1.0), "camera at {c}");
    }
}
